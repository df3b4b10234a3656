//! What an order delivers, per ISP and per house: the baseline (the D-prognosis the offer refers
//! to), the ordered power, the target, what the houses' twins plan (re-synchronised to their
//! latest telemetry) and what their telemetry measured, and whether each house followed.
//! `docs/api.md` ("Dispatch") has the rules.

use std::sync::Arc;

use chrono::{DateTime, Duration, Utc};

use super::gateway::{Planned, dispatch_day};
use super::prognoses::expand_prognosis;
use super::{ServiceError, ServiceResult, Services};
use crate::domain::Owner;
use crate::domain::dispatch::{
    GatewayMode, InstructionStatus, OptionDispatch, instruction_id, redispatch,
};
use crate::domain::records::Disposition;
use crate::domain::settlement::delivered_w;

/// A requested ISP counts as delivered at this share of its ordered power (sthlmflex/NODES
/// validate at 80 %; the tracking goal).
pub const DELIVERED_SHARE: f64 = 0.8;

/// A house's measured power is off its expected power when the difference exceeds this share of
/// the expected power …
pub const OFF_SHARE: f64 = 0.3;
/// … and this many watts (the larger of the two) …
pub const OFF_FLOOR_W: f64 = 500.0;
/// … for this many control steps in a row.
pub const OFF_STEPS: usize = 2;

/// One ISP of an order's delivery (W; positive = consumption, as UFTP).
#[derive(Debug, Clone, PartialEq)]
pub struct DeliveryIsp {
    /// ISP number of the day (1-based).
    pub start: i64,
    /// Whether the FlexRequest asked for this ISP (the rest are the option's pre-heating and
    /// rebound ISPs).
    pub requested: bool,
    pub baseline_w: f64,
    pub ordered_w: f64,
    pub target_w: f64,
    /// The houses' expected mean power: of each step, what the last plan served for it expected,
    /// else the twins' run from their latest telemetry.
    pub planned_w: f64,
    /// The houses' measured mean power, when every house has telemetry in the ISP.
    pub measured_w: Option<f64>,
    /// The part of measured − baseline in the ordered direction, at most the ordered power.
    pub delivered_w: Option<f64>,
}

/// Whether a house followed its instructions during the order, and why not.
#[derive(Debug, Clone, PartialEq)]
pub struct HouseDelivery {
    pub building_id: String,
    pub followed: bool,
    pub reason: Option<String>,
    /// Telemetry samples received during the order's run so far.
    pub samples: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct OrderDelivery {
    pub order_id: String,
    pub congestion_point: String,
    pub isps: Vec<DeliveryIsp>,
    pub houses: Vec<HouseDelivery>,
    /// The share of requested ISPs measured to deliver at least [`DELIVERED_SHARE`] of their
    /// ordered power.
    pub isps_delivered_share: f64,
    /// The same with the plan standing in for the ISPs not measured yet.
    pub projected_isps_delivered_share: f64,
    /// Whether the option's run (its last rebound step) is past.
    pub complete: bool,
}

fn delivered_enough(delivered_w: f64, ordered_w: f64) -> bool {
    ordered_w != 0.0 && delivered_w.abs() >= DELIVERED_SHARE * ordered_w.abs() - 1e-9
}

const STEP_S: i64 = heatflex_env::period::CONTROL_STEP_S as i64;

/// Whether each house of an order follows (by building id), as of one control step: every
/// house's plan reads it, so it is worked out once per order and step.
#[derive(Debug, Default)]
pub struct FollowingCache {
    by_order: std::sync::Mutex<std::collections::HashMap<String, StepFollowing>>,
}

/// The control step (from the order's day's start) and whether each house followed as of it.
type StepFollowing = (i64, Arc<Vec<bool>>);

/// Orders whose following houses the cache keeps at most: a bound, not a working set.
const FOLLOWING_CACHE_ORDERS: usize = 10_000;

impl FollowingCache {
    fn get(&self, order_id: &str, step: i64) -> Option<Arc<Vec<bool>>> {
        let map = self.by_order.lock().unwrap_or_else(|e| e.into_inner());
        map.get(order_id)
            .filter(|(s, _)| *s == step)
            .map(|(_, f)| Arc::clone(f))
    }

    /// Whether every house of the order is known to follow as of `step`.
    pub fn all_follow(&self, order_id: &str, step: i64) -> bool {
        self.get(order_id, step)
            .is_some_and(|f| f.iter().all(|f| *f))
    }

    fn put(&self, order_id: &str, step: i64, following: Arc<Vec<bool>>) {
        let mut map = self.by_order.lock().unwrap_or_else(|e| e.into_inner());
        if map.len() >= FOLLOWING_CACHE_ORDERS {
            map.retain(|_, (s, _)| *s >= step);
        }
        map.insert(order_id.to_owned(), (step, following));
    }
}

impl Services {
    /// What an order has delivered so far, and what its plan projects for the rest.
    pub async fn order_delivery(&self, owner: &Owner, id: &str) -> ServiceResult<OrderDelivery> {
        let order = self.order(owner, id).await?;
        let offer = self
            .db
            .offer(owner, &order.flex_offer_id)
            .await?
            .ok_or_else(|| ServiceError::not_found("FlexOffer", &order.flex_offer_id, None))?;
        let option = offer
            .options
            .iter()
            .find(|o| o.option_reference == order.option_reference)
            .ok_or_else(|| {
                ServiceError::internal(anyhow::anyhow!(
                    "order {id}: offer {} has no option {}",
                    offer.id,
                    order.option_reference
                ))
            })?;
        if option.dispatch.is_empty() {
            return Err(ServiceError::conflict(
                None,
                format!("order {id} was placed on an offer made before dispatch existed"),
            ));
        }
        let request = self.flex_request(owner, &offer.flex_request_id).await?;
        let prognosis = self
            .db
            .prognosis(owner, &offer.d_prognosis_id)
            .await?
            .ok_or_else(|| ServiceError::not_found("D-prognosis", &offer.d_prognosis_id, None))?;
        let day = dispatch_day(&option.dispatch[0])?;
        let isp_s = day.isp_s;
        let baseline = expand_prognosis(&prognosis.isps, day.count())?;
        let requested: Vec<i64> = request
            .request
            .isps
            .iter()
            .filter(|i| i.disposition == Disposition::Requested)
            .flat_map(|i| i.start..i.start + i.duration)
            .collect();
        let day_start = day.instant_of(day.start_s);
        let now = self.settings.clock.now();
        let ends_at = option
            .dispatch
            .iter()
            .map(|d| d.ends_at)
            .max()
            .unwrap_or(day_start);
        // Each house's twin over the whole run, from its latest telemetry, and its samples.
        let mut planned_w = vec![0.0; order.isps.len()];
        let mut measured: Vec<Option<f64>> = vec![Some(0.0); order.isps.len()];
        let mut houses = Vec::new();
        let dispatches = self
            .redispatched(owner, id, option.dispatch.clone(), now)
            .await?;
        for d in &dispatches {
            let building = self.building(owner, &d.building_id, None).await?;
            let end_s = day.sim_s_of(d.ends_at);
            let steps = ((end_s - day.start_s) / STEP_S) as usize;
            let current =
                ((now - day_start).num_seconds().div_euclid(STEP_S)).clamp(0, steps as i64);
            let timers = self
                .db
                .gateway(owner, &building.id)
                .await?
                .map(|g| g.timers())
                .unwrap_or_default();
            let (_, resync) = self
                .resync_point(owner, &building, (day_start, now), current as usize, timers)
                .await?;
            let planned = Planned::Order(id.to_owned(), Box::new(d.clone()));
            let (run, _) = self
                .planned_run(
                    owner,
                    &building,
                    day,
                    &planned,
                    end_s,
                    (resync, timers),
                    0..steps,
                )
                .await?;
            // What each step was expected to draw: as the last plan served for it said, else as
            // the twin's run from the latest telemetry says.
            let expected_w: Vec<f64> = run.iter().map(|r| r.expected_power_w).collect();
            let (expected_w, samples, house) = self
                .observed(owner, d, (day_start, now), expected_w)
                .await?;
            for (k, isp) in order.isps.iter().enumerate() {
                let from = (isp.start - 1) * isp_s / STEP_S;
                let to = from + isp_s / STEP_S;
                let expected: Vec<f64> = expected_w
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| (from..to).contains(&(*k as i64)))
                    .map(|(_, w)| *w)
                    .collect();
                // A sample's power is the mean over the time before its instant: the ISP's are
                // those in (start, end].
                let isp_start = day_start + Duration::seconds((isp.start - 1) * isp_s);
                let isp_end = isp_start + Duration::seconds(isp_s);
                // A house that does not follow is expected to run its D-prognosis in the ISPs
                // still to come (as the re-dispatch takes it), whatever its plans said.
                let forecast_w = d
                    .forecast_kwh
                    .get((isp.start - 1) as usize)
                    .filter(|_| !house.followed && isp_end > now)
                    .map(|kwh| kwh * 3.6e6 / isp_s as f64);
                if let Some(w) = forecast_w {
                    planned_w[k] += w;
                } else if !expected.is_empty() {
                    planned_w[k] += expected.iter().sum::<f64>() / expected.len() as f64;
                }
                let powers: Vec<f64> = samples
                    .iter()
                    .filter(|s| s.measured_at > isp_start && s.measured_at <= isp_end)
                    .map(|s| s.power_w)
                    .collect();
                measured[k] = match (measured[k], powers.is_empty() || isp_end > now) {
                    (Some(sum), false) => {
                        Some(sum + powers.iter().sum::<f64>() / powers.len() as f64)
                    }
                    _ => None,
                };
            }
            houses.push(house);
        }
        let isps: Vec<DeliveryIsp> = order
            .isps
            .iter()
            .zip(planned_w)
            .zip(measured)
            .map(|((isp, planned_w), measured_w)| {
                let baseline_w = baseline[(isp.start - 1) as usize] as f64;
                let ordered_w = isp.power as f64;
                DeliveryIsp {
                    start: isp.start,
                    requested: requested.contains(&isp.start),
                    baseline_w,
                    ordered_w,
                    target_w: baseline_w + ordered_w,
                    planned_w: planned_w.round(),
                    measured_w: measured_w.map(f64::round),
                    delivered_w: measured_w.map(|a| delivered_w(a, baseline_w, ordered_w).round()),
                }
            })
            .collect();
        let counted: Vec<&DeliveryIsp> = isps
            .iter()
            .filter(|i| i.requested && i.ordered_w != 0.0)
            .collect();
        let share = |n: usize| {
            if counted.is_empty() {
                0.0
            } else {
                n as f64 / counted.len() as f64
            }
        };
        let delivered = counted
            .iter()
            .filter(|i| {
                i.delivered_w
                    .is_some_and(|d| delivered_enough(d, i.ordered_w))
            })
            .count();
        let projected = counted
            .iter()
            .filter(|i| {
                let d = i
                    .delivered_w
                    .unwrap_or_else(|| delivered_w(i.planned_w, i.baseline_w, i.ordered_w));
                delivered_enough(d, i.ordered_w)
            })
            .count();
        let (isps_delivered_share, projected_isps_delivered_share) =
            (share(delivered), share(projected));
        let delivery = OrderDelivery {
            order_id: order.id.clone(),
            congestion_point: offer.congestion_point.clone(),
            isps,
            houses,
            isps_delivered_share,
            projected_isps_delivered_share,
            complete: now >= ends_at,
        };
        if delivery.projected_isps_delivered_share < DELIVERED_SHARE && !delivery.complete {
            crate::telemetry::delivery_at_risk();
            tracing::warn!(
                order = %order.id,
                congestion_point = %offer.congestion_point,
                projected = delivery.projected_isps_delivered_share,
                "an order's projected delivery is under 80 % of its requested ISPs: tell the DSO"
            );
        }
        Ok(delivery)
    }

    /// An order's houses (`houses`, as they were ordered) re-planned for those that do not
    /// follow as of `now` ([`redispatch`]): from the current ISP on, the houses that follow hold
    /// what the others leave. Whether a house follows is read from the plans served to it (what
    /// each step was expected to draw), its telemetry and its instructions' statuses, once per
    /// order and control step.
    pub(super) async fn redispatched(
        &self,
        owner: &Owner,
        order_id: &str,
        mut houses: Vec<OptionDispatch>,
        now: DateTime<Utc>,
    ) -> ServiceResult<Vec<OptionDispatch>> {
        let Some(first) = houses.first() else {
            return Ok(houses);
        };
        let day = dispatch_day(first)?;
        let day_start = day.instant_of(day.start_s);
        let step = (now - day_start).num_seconds().div_euclid(STEP_S);
        let following = match self.following.get(order_id, step) {
            Some(f) if f.len() == houses.len() => f,
            _ => {
                let mut following = Vec::with_capacity(houses.len());
                for d in &houses {
                    following.push(self.follows(owner, d, day_start, now).await?);
                }
                let following = Arc::new(following);
                self.following.put(order_id, step, Arc::clone(&following));
                following
            }
        };
        if following.iter().all(|f| *f) {
            return Ok(houses);
        }
        let current_isp = ((now - day_start).num_seconds().div_euclid(day.isp_s)).max(0) as usize;
        redispatch(&mut houses, &following, current_isp);
        Ok(houses)
    }

    /// Whether the house of `d` follows so far: [`Services::house_followed`] against what the
    /// plans served to it expected (a step no plan was served for tells nothing).
    async fn follows(
        &self,
        owner: &Owner,
        d: &OptionDispatch,
        day_start: DateTime<Utc>,
        now: DateTime<Utc>,
    ) -> ServiceResult<bool> {
        let steps = ((d.ends_at - day_start).num_seconds().div_euclid(STEP_S)).max(0) as usize;
        let (_, _, house) = self
            .observed(owner, d, (day_start, now), vec![f64::NAN; steps])
            .await?;
        Ok(house.followed)
    }

    /// What is known of the house of `d` during its order by `now`: each step's expected power
    /// (`expected_w`, per step from the day's start, overwritten by what the last plan served for
    /// the step expected), its telemetry samples, and whether it followed. A rejection of a step
    /// still to come counts too: that step will not be run.
    async fn observed(
        &self,
        owner: &Owner,
        d: &OptionDispatch,
        (day_start, now): (DateTime<Utc>, DateTime<Utc>),
        mut expected_w: Vec<f64>,
    ) -> ServiceResult<(
        Vec<f64>,
        Vec<crate::domain::dispatch::TelemetrySample>,
        HouseDelivery,
    )> {
        let served = self
            .db
            .served_between(owner, &d.building_id, d.starts_at, d.ends_at)
            .await?;
        for (at, power) in served {
            if let Some(slot) = usize::try_from((at - day_start).num_seconds().div_euclid(STEP_S))
                .ok()
                .and_then(|k| expected_w.get_mut(k))
            {
                *slot = power;
            }
        }
        let samples = self
            .db
            .telemetry_between(
                owner,
                &d.building_id,
                d.starts_at,
                d.ends_at.min(now) + Duration::seconds(1),
            )
            .await?;
        let house = self
            .house_followed(
                owner,
                &d.building_id,
                d.starts_at,
                d.ends_at,
                &expected_w,
                day_start,
                &samples,
            )
            .await?;
        Ok((expected_w, samples, house))
    }

    /// Whether a house followed: it rejected none of its instructions of `from..to`, reported
    /// no other mode than `FOLLOWING`, and its measured power was never off the twin's expected
    /// power by more than max([`OFF_SHARE`], [`OFF_FLOOR_W`]) for [`OFF_STEPS`] steps in a row.
    #[allow(clippy::too_many_arguments)]
    async fn house_followed(
        &self,
        owner: &Owner,
        building_id: &str,
        from: DateTime<Utc>,
        to: DateTime<Utc>,
        expected_w: &[f64],
        day_start: DateTime<Utc>,
        samples: &[crate::domain::dispatch::TelemetrySample],
    ) -> ServiceResult<HouseDelivery> {
        let statuses = self
            .db
            .instruction_statuses(
                owner,
                building_id,
                &instruction_id(building_id, from),
                &instruction_id(building_id, to),
            )
            .await?;
        let mut reason = statuses
            .iter()
            .find(|(_, s, _)| *s == InstructionStatus::Rejected)
            .map(|(i, _, why)| {
                format!(
                    "rejected {i}: {}",
                    why.as_deref().unwrap_or("no reason given")
                )
            });
        if reason.is_none() {
            reason = samples
                .iter()
                .find(|s| s.mode != GatewayMode::Following)
                .map(|s| {
                    format!(
                        "reported {} at {}",
                        s.mode.as_str(),
                        s.measured_at.to_rfc3339()
                    )
                });
        }
        if reason.is_none() {
            let mut off_in_a_row = 0;
            for s in samples {
                // The sample's power is the mean of the step that ended at its instant.
                let step = ((s.measured_at - day_start).num_seconds() - 1).div_euclid(STEP_S);
                // A step no plan was served for (NaN) tells nothing.
                let Some(&expected) = usize::try_from(step)
                    .ok()
                    .and_then(|k| expected_w.get(k))
                    .filter(|w| w.is_finite())
                else {
                    continue;
                };
                let allowed = (OFF_SHARE * expected).max(OFF_FLOOR_W);
                if (s.power_w - expected).abs() > allowed {
                    off_in_a_row += 1;
                    if off_in_a_row >= OFF_STEPS {
                        reason = Some(format!(
                            "measured {:.0} W against {:.0} W expected at {}",
                            s.power_w,
                            expected,
                            s.measured_at.to_rfc3339()
                        ));
                        break;
                    }
                } else {
                    off_in_a_row = 0;
                }
            }
        }
        Ok(HouseDelivery {
            building_id: building_id.to_owned(),
            followed: reason.is_none(),
            reason,
            samples: samples.len(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_isp_counts_as_delivered_from_80_percent_of_its_order() {
        assert!(delivered_enough(-1600.0, -2000.0));
        assert!(!delivered_enough(-1599.0, -2000.0));
        assert!(!delivered_enough(0.0, 0.0));
    }
}
