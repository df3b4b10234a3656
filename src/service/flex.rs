//! Answering a FlexRequest: validation, the D-prognosis the deviations refer to, one option per
//! flexibility policy simulated on the twin, and every record stored in one transaction. The JSON
//! API and the UFTP agent both answer through [`Services::answer_flex_request`].

use std::sync::Arc;

use chrono::{DateTime, FixedOffset, Utc};

use super::prognoses::{NewPrognosis, Origin, day_of, expand_prognosis, isp_numbers};
use super::{ServiceError, ServiceResult, Services, blocking, new_id};
use crate::domain::records::{
    Building, DPrognosis, Disposition, FlexOffer, FlexRequest, FlexRequestAnswer, FlexRequestIsp,
    FlexRequestResponse, Isp, OfferOption, SignalSources, StoredFlexRequest,
};
use crate::domain::{EntityAddress, IspDay, IspDuration, Owner, RejectionReason, UftpId, Watts};
use crate::flex::offers::{self, ComputedOption, RequestedIsp};
use crate::flex::signals::day_signals;
use crate::flex::twin::{Twin, TwinInputs};
use crate::store::{FlexRequestRecords, Inserted};

/// How a FlexRequest was answered.
pub enum Answered {
    /// Computed and stored now.
    New(FlexRequestAnswer),
    /// The stored answer of a message already received (or its Duplicate Identifier rejection).
    Replay(FlexRequestAnswer),
}

impl Answered {
    pub fn answer(self) -> FlexRequestAnswer {
        match self {
            Answered::New(a) | Answered::Replay(a) => a,
        }
    }
}

/// Structural checks of a FlexRequest's ISPs; returns the requested ISPs one by one, in order.
fn requested_isps(isps: &[FlexRequestIsp], count: usize) -> ServiceResult<Vec<RequestedIsp>> {
    if isps.is_empty() {
        return Err(ServiceError::invalid(
            "isps",
            "a FlexRequest needs at least one ISP",
        ));
    }
    let mut seen = vec![false; count];
    let mut requested = Vec::new();
    for (i, isp) in isps.iter().enumerate() {
        let field = format!("isps[{i}]");
        let numbers = isp_numbers(&field, isp.start, isp.duration, count)?;
        if isp.min_power > isp.max_power {
            return Err(ServiceError::invalid(
                format!("{field}.min_power"),
                format!(
                    "min_power {} is above max_power {}",
                    isp.min_power, isp.max_power
                ),
            ));
        }
        let is_requested = isp.disposition == Disposition::Requested;
        if is_requested && isp.min_power < 0 && isp.max_power > 0 {
            return Err(ServiceError::invalid(
                field,
                format!(
                    "a Requested ISP needs a direction: min_power {} < 0 < max_power {} (Requested Power discrepancy)",
                    isp.min_power, isp.max_power
                ),
            )
            .reason(RejectionReason::RequestedPowerDiscrepancy));
        }
        for n in numbers {
            if std::mem::replace(&mut seen[n as usize - 1], true) {
                return Err(ServiceError::invalid(
                    field,
                    format!("ISP {n} is addressed twice (ISP conflict)"),
                )
                .reason(RejectionReason::IspConflict));
            }
            if is_requested {
                requested.push(RequestedIsp {
                    number: n as usize,
                    min_power_w: isp.min_power as f64,
                    max_power_w: isp.max_power as f64,
                });
            }
        }
    }
    if requested.is_empty() {
        return Err(ServiceError::invalid(
            "isps",
            "at least one ISP must have disposition Requested",
        ));
    }
    requested.sort_by_key(|r| r.number);
    Ok(requested)
}

/// What a FlexRequest asks, once its fields have been checked.
struct Checked {
    day: IspDay,
    isp: IspDuration,
    requested: Vec<RequestedIsp>,
    now: DateTime<FixedOffset>,
}

fn check_request(body: &FlexRequest) -> ServiceResult<Checked> {
    let uuid = |field: &str, value: &str| {
        value
            .parse::<UftpId>()
            .map_err(|_| ServiceError::invalid(field, format!("`{field}` must be a UUID")))
    };
    uuid("message_id", &body.message_id)?;
    uuid("conversation_id", &body.conversation_id)?;
    body.congestion_point
        .parse::<EntityAddress>()
        .map_err(|e| ServiceError::invalid("congestion_point", e.to_string()))?;
    let day = day_of(
        body.period,
        &body.isp_duration,
        &body.time_zone,
        "time_zone",
    )?;
    let now = Utc::now().fixed_offset();
    if body.expiration_date_time <= now {
        return Err(ServiceError::invalid(
            "expiration_date_time",
            format!(
                "the request expired at {}",
                body.expiration_date_time.to_rfc3339()
            ),
        )
        .reason(RejectionReason::ReferenceMessageExpired));
    }
    let requested = requested_isps(&body.isps, day.count())?;
    let isp = IspDuration::parse(&body.isp_duration)
        .ok_or_else(|| ServiceError::internal("the ISP duration was checked with the day"))?;
    Ok(Checked {
        day,
        isp,
        requested,
        now,
    })
}

impl Services {
    /// Answers a FlexRequest and stores the request with its answer (see the module doc).
    pub async fn answer_flex_request(
        &self,
        owner: &Owner,
        body: FlexRequest,
    ) -> ServiceResult<Answered> {
        let sender = body.sender_domain.clone().unwrap_or_else(|| "dso".into());
        // Idempotency first: the same message again gets the same answer.
        if let Some(existing) = self
            .db
            .request_by_message(owner, &sender, &body.message_id)
            .await?
        {
            return Ok(Answered::Replay(replay(existing, &body)));
        }
        let checked = check_request(&body)?;
        let building = self
            .building(owner, &body.building_id, Some("building_id"))
            .await?;
        let policies = self.offering_policies(&body)?;
        let request_id = new_id();
        // Any zone UFTP admits: the request's ISPs are the instants of its period in its zone.
        let mismatch = (building.congestion_point != body.congestion_point)
            .then_some(RejectionReason::InvalidCongestionPoint);
        let (answer, generated_prognosis) = match mismatch {
            Some(reason) => (
                FlexRequestAnswer::rejected(request_id, &body.message_id, reason),
                None,
            ),
            None => {
                self.offer_for(owner, &body, &building, &checked, &policies, request_id)
                    .await?
            }
        };
        let records = FlexRequestRecords {
            sender,
            request: body,
            answer,
            generated_prognosis,
        };
        match self.db.insert_flex_request(owner, &records).await? {
            Inserted::New => Ok(Answered::New(records.answer)),
            // A concurrent copy of the same message won the race: answer as a replay would.
            Inserted::Duplicate(existing) => {
                Ok(Answered::Replay(replay(*existing, &records.request)))
            }
        }
    }

    /// The policies that make options: those named in the request, or every flexibility policy.
    fn offering_policies(&self, body: &FlexRequest) -> ServiceResult<Vec<String>> {
        let flex = self.flex_policies();
        let policies = match &body.policies {
            Some(list) if list.is_empty() => {
                return Err(ServiceError::invalid(
                    "policies",
                    "give at least one policy, or leave `policies` out",
                ));
            }
            Some(list) => {
                if let Some((i, p)) = list.iter().enumerate().find(|(_, p)| !flex.contains(p)) {
                    return Err(ServiceError::invalid(
                        format!("policies[{i}]"),
                        format!(
                            "`{p}` is not a flexibility policy (available: {})",
                            flex.join(", ")
                        ),
                    ));
                }
                list.clone()
            }
            None => flex,
        };
        if policies.is_empty() {
            return Err(ServiceError::conflict(
                None,
                "no flexibility policies are installed",
            ));
        }
        Ok(policies)
    }

    /// The D-prognosis the request's deviations refer to: the one it names, or one generated with
    /// the first offering policy (returned as well, to be stored with the request).
    async fn reference_prognosis(
        &self,
        owner: &Owner,
        body: &FlexRequest,
        building: &Building,
        day: IspDay,
        policy: &str,
    ) -> ServiceResult<(DPrognosis, Option<DPrognosis>)> {
        if let Some(id) = &body.d_prognosis_id {
            let p = self.prognosis(owner, id, Some("d_prognosis_id")).await?;
            let same_instants = day_of(p.period, &p.isp_duration, &p.time_zone, "d_prognosis_id")
                .is_ok_and(|d| {
                    (d.start_s, d.end_s, d.shift_days) == (day.start_s, day.end_s, day.shift_days)
                });
            if p.building_id != building.id
                || p.period != body.period
                || p.isp_duration != body.isp_duration
                || !same_instants
            {
                return Err(ServiceError::invalid(
                    "d_prognosis_id",
                    "the D-prognosis is for another building, period, ISP duration or other instants (time zone)",
                ));
            }
            return Ok((p, None));
        }
        let (powers, sources, twin_start) = self
            .generate_prognosis(owner, building, day, policy)
            .await?;
        let day_request = NewPrognosis {
            period: body.period,
            isp_duration: body.isp_duration.clone(),
            policy: None,
            isps: None,
        };
        let p = self.prognosis_record(
            building,
            &body.time_zone,
            &day_request,
            Origin::Generated {
                policy: policy.to_owned(),
                signals: sources,
                twin_start,
            },
            &powers,
        );
        Ok((p.clone(), Some(p)))
    }

    /// Simulates one option per policy and assembles the accepted answer with its offer.
    async fn offer_for(
        &self,
        owner: &Owner,
        body: &FlexRequest,
        building: &Building,
        checked: &Checked,
        policies: &[String],
        request_id: String,
    ) -> ServiceResult<(FlexRequestAnswer, Option<DPrognosis>)> {
        let (prognosis, generated) = self
            .reference_prognosis(owner, body, building, checked.day, &policies[0])
            .await?;
        let prognosis_kwh: Vec<f64> = expand_prognosis(&prognosis.isps, checked.day.count())?
            .iter()
            .map(|w| Watts(*w).over(checked.isp).0)
            .collect();
        let (computed, sources, twin_start) = self
            .simulate_options(owner, building, checked, policies, prognosis_kwh)
            .await?;
        let validity = chrono::Duration::minutes(self.settings.offer_validity_minutes);
        let offer = FlexOffer {
            id: new_id(),
            flex_request_id: request_id.clone(),
            flex_request_message_id: body.message_id.clone(),
            d_prognosis_id: prognosis.id.clone(),
            building_id: building.id.clone(),
            congestion_point: building.congestion_point.clone(),
            period: body.period,
            isp_duration: body.isp_duration.clone(),
            time_zone: body.time_zone.clone(),
            expiration_date_time: body.expiration_date_time.min(checked.now + validity),
            currency: "SEK".into(),
            options: computed.into_iter().enumerate().map(offer_option).collect(),
            signals: Some(sources),
            twin_start: Some(twin_start),
        };
        let answer = FlexRequestAnswer {
            id: request_id,
            response: FlexRequestResponse {
                result: "Accepted".into(),
                rejection_reason: None,
                flex_request_message_id: body.message_id.clone(),
            },
            d_prognosis_id: Some(prognosis.id),
            offer: Some(offer),
        };
        Ok((answer, generated))
    }

    /// Each policy's option, simulated on the twin (CPU work, off the async runtime).
    async fn simulate_options(
        &self,
        owner: &Owner,
        building: &Building,
        checked: &Checked,
        policies: &[String],
        prognosis_kwh: Vec<f64>,
    ) -> ServiceResult<(Vec<ComputedOption>, SignalSources, String)> {
        let params = building.house().map_err(ServiceError::internal)?;
        let submitted = self.submitted_for(owner, building, &checked.day).await?;
        let (measurement, twin_start) = self
            .start_measurement(owner, building, &checked.day)
            .await?;
        let zone = building.bidding_zone.clone();
        let (data, controllers, settings) = (
            Arc::clone(&self.data),
            Arc::clone(&self.controllers),
            self.settings,
        );
        let (day, requested, policies) =
            (checked.day, checked.requested.clone(), policies.to_vec());
        blocking(move || {
            let (signals, sources) = day_signals(&data, &day, &settings.twin, &zone, &submitted);
            let options = policies
                .iter()
                .map(|p| {
                    let inputs = TwinInputs {
                        data: &data,
                        signals: &signals,
                        controllers: &controllers,
                        measurement: measurement.as_ref(),
                    };
                    let twin = Twin::warm_up(inputs, params, p, day, &settings.twin)?;
                    offers::compute_option(
                        &twin,
                        &requested,
                        &prognosis_kwh,
                        &settings.twin,
                        &settings.pricing,
                    )
                })
                .collect::<anyhow::Result<Vec<_>>>()?;
            Ok((options, sources, twin_start))
        })
        .await
    }

    /// A stored FlexRequest with its answer.
    pub async fn flex_request(&self, owner: &Owner, id: &str) -> ServiceResult<StoredFlexRequest> {
        self.db
            .flex_request(owner, id)
            .await?
            .ok_or_else(|| ServiceError::not_found("FlexRequest", id, None))
    }

    /// A stored offer; `field` names the request field that referred to it, if any.
    pub async fn offer(
        &self,
        owner: &Owner,
        id: &str,
        field: Option<&str>,
    ) -> ServiceResult<FlexOffer> {
        self.db
            .offer(owner, id)
            .await?
            .ok_or_else(|| ServiceError::not_found("FlexOffer", id, field))
    }
}

/// The answer to a message already received: the same answer for the same request, a Duplicate
/// Identifier rejection for a different one under the same id.
fn replay(existing: StoredFlexRequest, body: &FlexRequest) -> FlexRequestAnswer {
    if &existing.request == body {
        existing.answer
    } else {
        FlexRequestAnswer::rejected(
            existing.id,
            &body.message_id,
            RejectionReason::DuplicateIdentifier,
        )
    }
}

fn offer_option((i, o): (usize, ComputedOption)) -> OfferOption {
    OfferOption {
        option_reference: format!("option-{}", i + 1),
        policy: o.policy,
        price: o.price_sek,
        min_activation_factor: 1.0,
        isps: o
            .isps
            .iter()
            .map(|(n, w)| Isp {
                start: *n as i64,
                duration: 1,
                power: *w,
            })
            .collect(),
        tradeoffs: o.tradeoffs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn isp(disposition: Disposition, start: i64, min: i64, max: i64) -> FlexRequestIsp {
        FlexRequestIsp {
            disposition,
            min_power: min,
            max_power: max,
            start,
            duration: 2,
        }
    }

    #[test]
    fn requested_isps_are_expanded_in_order_and_checked() {
        let r = requested_isps(
            &[
                isp(Disposition::Requested, 5, -3000, -500),
                isp(Disposition::Available, 1, 0, 0),
                isp(Disposition::Requested, 3, 0, 1000),
            ],
            96,
        )
        .unwrap();
        assert_eq!(
            r.iter().map(|r| r.number).collect::<Vec<_>>(),
            vec![3, 4, 5, 6]
        );
        let both_ways = requested_isps(&[isp(Disposition::Requested, 1, -10, 10)], 96);
        assert_eq!(
            both_ways.unwrap_err().rejection_reason(),
            RejectionReason::RequestedPowerDiscrepancy
        );
        let overlap = requested_isps(
            &[
                isp(Disposition::Requested, 1, 0, 10),
                isp(Disposition::Available, 2, 0, 10),
            ],
            96,
        );
        assert_eq!(
            overlap.unwrap_err().rejection_reason(),
            RejectionReason::IspConflict
        );
        let none = requested_isps(&[isp(Disposition::Available, 1, 0, 10)], 96).unwrap_err();
        assert_eq!(none.field(), Some("isps"));
        let inverted = requested_isps(&[isp(Disposition::Requested, 1, 10, 0)], 96).unwrap_err();
        assert_eq!(inverted.field(), Some("isps[0].min_power"));
    }
}
