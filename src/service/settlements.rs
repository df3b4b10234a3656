//! Settling orders from the buildings' history: an order's settlement per ISP (against the frozen
//! D-prognosis its offer refers to, under the contract of the DSO that asked), a month's
//! statement, and the DSOs' settlement contracts. The formulas are `domain::settlement`'s;
//! `docs/settlement.md` has the rules.

use chrono::{DateTime, Datelike, Duration, NaiveDate, Utc};

use super::prognoses::expand_prognosis;
use super::{ServiceError, ServiceResult, Services};
use crate::domain::Owner;
use crate::domain::records::{FlexOffer, FlexOrder};
use crate::domain::settlement::{
    ActualSource, Contract, IspInput, Settlement, congestion_direction, isp_average_power, settle,
};

/// The most state samples read per building and day (a day has 288 control steps).
const SAMPLES_PER_DAY: i64 = 10_000;

/// One settled ISP with where its actual power came from (`None`: not covered).
#[derive(Debug, Clone, PartialEq)]
pub struct SettlementIsp {
    pub settled: crate::domain::settlement::SettledIsp,
    /// The least direct source among the buildings (telemetry when any building's came from
    /// samples).
    pub source: Option<ActualSource>,
}

/// An order settled.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderSettlement {
    pub order_id: String,
    pub order_reference: String,
    pub flex_offer_id: String,
    pub d_prognosis_id: String,
    pub congestion_point: String,
    pub period: NaiveDate,
    pub isp_duration: String,
    pub currency: String,
    /// The DSO whose contract applies (none: the defaults).
    pub dso: Option<String>,
    pub contract: Contract,
    pub buildings: Vec<String>,
    pub isps: Vec<SettlementIsp>,
    pub totals: Settlement,
    /// Every ISP is past and covered by the history: the figures no longer move unless the
    /// history is corrected.
    pub complete: bool,
    /// Once the day is over (read one order at a time; `None` in statements and before).
    pub explanation: Option<Explanation>,
}

/// Where a building's ex-post baseline came from.
#[derive(Debug, Clone, PartialEq)]
pub struct ExPostInputs {
    pub building_id: String,
    pub policy: String,
    /// The weather its re-run read (observed, forecast or the typical year's, per hour).
    pub weather: String,
    /// The state it started the day from (a measurement, else a simulated warm-up).
    pub start_state: String,
}

/// An order's shortfall against its frozen baseline, split with the ex-post baseline into the
/// baseline's forecast error and non-delivery (for explanation: the money uses the frozen one).
#[derive(Debug, Clone, PartialEq)]
pub struct Explanation {
    pub isps: Vec<crate::domain::settlement::ExplainedIsp>,
    /// Over the covered ordered ISPs (kWh, in the ordered direction as the ISPs).
    pub shortfall_kwh: f64,
    pub forecast_error_kwh: f64,
    pub non_delivery_kwh: f64,
    pub frozen_baseline_kwh: f64,
    pub ex_post_baseline_kwh: f64,
    pub inputs: Vec<ExPostInputs>,
}

/// A month's settlements.
#[derive(Debug, Clone, PartialEq)]
pub struct Statement {
    /// `YYYY-MM`.
    pub month: String,
    pub orders: Vec<OrderSettlement>,
}

/// A month `YYYY-MM`: its first day and the next month's.
pub fn month_days(month: &str) -> ServiceResult<(NaiveDate, NaiveDate)> {
    let bad = || {
        ServiceError::invalid(
            "month",
            format!("`{month}` is not a month as YYYY-MM (2024-01)"),
        )
    };
    let first = NaiveDate::parse_from_str(&format!("{month}-01"), "%Y-%m-%d").map_err(|_| bad())?;
    if month.len() != 7 {
        return Err(bad());
    }
    let next = if first.month() == 12 {
        NaiveDate::from_ymd_opt(first.year() + 1, 1, 1)
    } else {
        NaiveDate::from_ymd_opt(first.year(), first.month() + 1, 1)
    }
    .ok_or_else(bad)?;
    Ok((first, next))
}

impl Services {
    /// Sets a DSO's settlement contract.
    pub async fn put_settlement_contract(
        &self,
        domain: &str,
        role: &str,
        contract: Contract,
    ) -> ServiceResult<Contract> {
        if role != "DSO" {
            return Err(ServiceError::invalid(
                "role",
                format!("settlement contracts are a DSO's; `{role}` is not DSO"),
            ));
        }
        let contract = contract
            .checked()
            .map_err(|e| ServiceError::invalid(e.field, format!("`{}` {}", e.field, e.reason)))?;
        let json = serde_json::to_string(&contract)
            .map_err(|e| ServiceError::internal(anyhow::Error::from(e)))?;
        if !self.db.set_settlement_contract(domain, role, &json).await? {
            return Err(ServiceError::not_found(
                "participant",
                format!("{role} {domain}"),
                None,
            ));
        }
        self.history_changed.send_replace(());
        Ok(contract)
    }

    /// A DSO's settlement contract (the defaults when none was set).
    pub async fn settlement_contract(&self, domain: &str, role: &str) -> ServiceResult<Contract> {
        let participant = self.participant(domain, role).await?;
        self.stored_contract(&participant.domain, &participant.role)
            .await
    }

    pub(super) async fn stored_contract(
        &self,
        domain: &str,
        role: &str,
    ) -> ServiceResult<Contract> {
        match self.db.settlement_contract(domain, role).await? {
            Some(json) => serde_json::from_str(&json).map_err(|e| {
                ServiceError::internal(anyhow::anyhow!("{role} {domain}: stored contract: {e}"))
            }),
            None => Ok(Contract::default()),
        }
    }

    /// The DSO an offer answered and its contract: the UFTP sender of the FlexRequest, else the
    /// DSO registered for the congestion point, else none (the default contract).
    async fn contract_of(
        &self,
        sender: Option<&str>,
        congestion_point: &str,
    ) -> ServiceResult<(Option<String>, Contract)> {
        let dso = match sender {
            Some(domain) => Some(domain.to_owned()),
            None => self
                .db
                .participants()
                .await?
                .into_iter()
                .find(|p| {
                    p.role == "DSO" && p.congestion_points.iter().any(|c| c == congestion_point)
                })
                .map(|p| p.domain),
        };
        match dso {
            Some(domain) => {
                let contract = self.stored_contract(&domain, "DSO").await?;
                Ok((Some(domain), contract))
            }
            None => Ok((None, Contract::default())),
        }
    }

    /// An order's settlement from its buildings' history as it stands.
    pub async fn order_settlement(
        &self,
        owner: &Owner,
        id: &str,
    ) -> ServiceResult<OrderSettlement> {
        let order = self.order(owner, id).await?;
        self.settled(owner, order, true).await
    }

    /// The settlements of the orders of a month's local days (each order's day is its UFTP
    /// Period, a date in the DSO's time zone).
    pub async fn statement(&self, owner: &Owner, month: &str) -> ServiceResult<Statement> {
        let (from, to) = month_days(month)?;
        let mut orders = Vec::new();
        for order in self.db.orders_of_days(owner, from, to).await? {
            orders.push(self.settled(owner, order, false).await?);
        }
        Ok(Statement {
            month: month.to_owned(),
            orders,
        })
    }

    /// The orders of a DSO (its contract applies: it asked for them) of the local days
    /// `from..=to`, settled.
    pub async fn dso_settlements(
        &self,
        owner: &Owner,
        dso: &str,
        (from, to): (NaiveDate, NaiveDate),
    ) -> ServiceResult<Vec<OrderSettlement>> {
        let Some(after) = to.succ_opt() else {
            return Ok(Vec::new());
        };
        let mut settled = Vec::new();
        for order in self.db.orders_of_days(owner, from, after).await? {
            let s = self.settled(owner, order, false).await?;
            if s.dso.as_deref() == Some(dso) {
                settled.push(s);
            }
        }
        Ok(settled)
    }

    /// An order settled; with `explain`, and once its day is over, with the ex-post baseline's
    /// explanation (a controller run per building: left out of statements).
    async fn settled(
        &self,
        owner: &Owner,
        order: FlexOrder,
        explain: bool,
    ) -> ServiceResult<OrderSettlement> {
        let offer = self
            .db
            .offer(owner, &order.flex_offer_id)
            .await?
            .ok_or_else(|| ServiceError::not_found("FlexOffer", &order.flex_offer_id, None))?;
        let request = self.flex_request(owner, &offer.flex_request_id).await?;
        // The baseline is the D-prognosis the offer refers to, by id: D-prognoses are never
        // revised in place (the store refuses it), so a later revision leaves it as it was.
        let prognosis = self
            .db
            .prognosis(owner, &offer.d_prognosis_id)
            .await?
            .ok_or_else(|| ServiceError::not_found("D-prognosis", &offer.d_prognosis_id, None))?;
        let (day_start, isp_s, count) = day_of(&offer)?;
        let baseline = expand_prognosis(&prognosis.isps, count)?;
        let (dso, contract) = self
            .contract_of(
                request.request.sender_domain.as_deref(),
                &offer.congestion_point,
            )
            .await?;
        let buildings = if offer.buildings.is_empty() {
            vec![offer.building_id.clone()]
        } else {
            offer.buildings.clone()
        };
        let day_end = day_start + Duration::seconds(isp_s * count as i64);
        let mut histories = Vec::with_capacity(buildings.len());
        for b in &buildings {
            let intervals = self.db.intervals(owner, b, (day_start, day_end)).await?;
            // A sample's power is the mean of the step before it: the day's last ISP takes the
            // sample at midnight.
            let samples = self
                .db
                .measurements(
                    owner,
                    b,
                    (day_start, day_end + Duration::seconds(1)),
                    SAMPLES_PER_DAY,
                )
                .await?;
            histories.push((intervals, samples));
        }
        let mut inputs = Vec::new();
        let mut sources = Vec::new();
        for isp in &order.isps {
            for n in isp.start..isp.start + isp.duration.max(1) {
                let Some(&b) = baseline.get((n - 1) as usize) else {
                    return Err(ServiceError::internal(anyhow::anyhow!(
                        "order {}: ISP {n} lies outside its day of {count} ISPs",
                        order.id
                    )));
                };
                let start = day_start + Duration::seconds((n - 1) * isp_s);
                let mut actual = Some(0.0);
                let mut source = Some(ActualSource::Meter);
                for (intervals, samples) in &histories {
                    match isp_average_power(intervals, samples, start, isp_s) {
                        Some((w, s)) => {
                            actual = actual.map(|a| a + w);
                            if s == ActualSource::Telemetry {
                                source = source.map(|_| ActualSource::Telemetry);
                            }
                        }
                        None => (actual, source) = (None, None),
                    }
                }
                inputs.push(IspInput {
                    start: n,
                    baseline_w: b as f64,
                    ordered_w: isp.power as f64,
                    actual_w: actual,
                });
                sources.push(source);
            }
        }
        let totals = settle(
            &inputs,
            isp_s,
            congestion_direction(&request.request.isps),
            order.price,
            &contract,
        );
        let last_end = inputs
            .iter()
            .map(|i| day_start + Duration::seconds(i.start * isp_s))
            .max()
            .unwrap_or(day_start);
        let complete = totals.coverage >= 1.0 && self.settings.clock.now() >= last_end;
        let explanation = if explain && self.settings.clock.now() >= day_end {
            Some(
                self.explanation(owner, &offer, &buildings, &totals, isp_s)
                    .await?,
            )
        } else {
            None
        };
        let isps = totals
            .isps
            .iter()
            .zip(sources)
            .map(|(settled, source)| SettlementIsp {
                settled: *settled,
                source,
            })
            .collect();
        Ok(OrderSettlement {
            order_id: order.id,
            order_reference: order.order_reference,
            flex_offer_id: offer.id.clone(),
            d_prognosis_id: offer.d_prognosis_id.clone(),
            congestion_point: offer.congestion_point.clone(),
            period: offer.period,
            isp_duration: offer.isp_duration.clone(),
            currency: order.currency,
            dso,
            contract,
            buildings,
            isps,
            totals,
            complete,
            explanation,
        })
    }

    /// The ex-post baseline of an order's day: each building's controller re-run over the day
    /// as a D-prognosis is made now, that is from the latest measurement before the day (else a
    /// warm-up) on the weather submitted for it (the observation where there is one), summed.
    async fn explanation(
        &self,
        owner: &Owner,
        offer: &FlexOffer,
        buildings: &[String],
        totals: &Settlement,
        isp_s: i64,
    ) -> ServiceResult<Explanation> {
        let day = super::prognoses::day_of(
            offer.period,
            &offer.isp_duration,
            &offer.time_zone,
            "time_zone",
        )?;
        let mut ex_post = vec![0.0; day.count()];
        let mut inputs = Vec::with_capacity(buildings.len());
        for id in buildings {
            let building = self.building(owner, id, None).await?;
            let policy = self.policy_of(&building)?;
            let (powers, sources, start_state) = self
                .generate_prognosis(owner, &building, day, &policy)
                .await?;
            for (sum, p) in ex_post.iter_mut().zip(&powers) {
                *sum += *p as f64;
            }
            inputs.push(ExPostInputs {
                building_id: building.id,
                policy,
                weather: sources.weather,
                start_state,
            });
        }
        let isps: Vec<_> = totals
            .isps
            .iter()
            .filter_map(|i| {
                let e = *ex_post.get((i.start - 1) as usize)?;
                crate::domain::settlement::explain(i, e)
            })
            .collect();
        let kwh = |w: f64| w * isp_s as f64 / 3.6e6;
        let sum = |f: &dyn Fn(&crate::domain::settlement::ExplainedIsp) -> f64| {
            isps.iter().map(|i| kwh(f(i))).sum::<f64>()
        };
        let frozen_baseline_kwh = totals
            .isps
            .iter()
            .filter(|i| i.actual_w.is_some())
            .map(|i| kwh(i.baseline_w))
            .sum();
        Ok(Explanation {
            shortfall_kwh: sum(&|i| i.shortfall_w),
            forecast_error_kwh: sum(&|i| i.forecast_error_w),
            non_delivery_kwh: sum(&|i| i.non_delivery_w),
            ex_post_baseline_kwh: sum(&|i| i.ex_post_baseline_w),
            frozen_baseline_kwh,
            isps,
            inputs,
        })
    }
}

/// An offer's day: the instant its first ISP starts, the ISP length (s) and the number of ISPs.
fn day_of(offer: &FlexOffer) -> ServiceResult<(DateTime<Utc>, i64, usize)> {
    let broken = |what: &str| {
        ServiceError::internal(anyhow::anyhow!(
            "offer {}: {what} ({} in {}, {})",
            offer.id,
            offer.period,
            offer.time_zone,
            offer.isp_duration
        ))
    };
    let tz = crate::domain::time::parse_time_zone(&offer.time_zone)
        .ok_or_else(|| broken("unknown time zone"))?;
    let isp_s = crate::domain::time::parse_isp_duration(&offer.isp_duration)
        .ok_or_else(|| broken("unknown ISP duration"))?;
    let local = |d: NaiveDate| crate::domain::time::local_midnight(tz, d);
    let start = local(offer.period).ok_or_else(|| broken("no local midnight"))?;
    let end = offer
        .period
        .succ_opt()
        .and_then(local)
        .ok_or_else(|| broken("no next local midnight"))?;
    Ok((start, isp_s, ((end - start).num_seconds() / isp_s) as usize))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_month_is_yyyy_mm_and_runs_to_the_next_months_first_day() {
        let d = |y, m, day| NaiveDate::from_ymd_opt(y, m, day).unwrap();
        assert_eq!(
            month_days("2024-01").unwrap(),
            (d(2024, 1, 1), d(2024, 2, 1))
        );
        assert_eq!(
            month_days("2024-12").unwrap(),
            (d(2024, 12, 1), d(2025, 1, 1))
        );
        for bad in ["2024-13", "2024-1", "2024-01-05", "january", ""] {
            assert!(month_days(bad).is_err(), "{bad}");
        }
    }
}
