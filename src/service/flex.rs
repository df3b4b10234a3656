//! Answering a FlexRequest: validation, the buildings that answer (the one named, or the account's
//! buildings on the congestion point), the D-prognosis the deviations refer to, the options of each
//! building's policy simulated on its twin inside the delivery guard (summed over the buildings),
//! and every record stored in one transaction. The JSON API and the UFTP agent both answer through
//! [`Services::answer_flex_request`].

use std::sync::Arc;

use chrono::{DateTime, FixedOffset};

use super::prognoses::{day_of, expand_prognosis, isp_numbers};
use super::references::References;
use super::{DayInputs, ServiceError, ServiceResult, Services, new_id};
use crate::domain::dispatch::OptionDispatch;
use crate::domain::records::{
    AfterPeriod, Building, Disposition, FlexOffer, FlexRequest, FlexRequestAnswer, FlexRequestIsp,
    FlexRequestResponse, Isp, OfferOption, OptionPart, Shaping, SignalSources, StoredFlexRequest,
};
use crate::domain::{EntityAddress, IspDay, IspDuration, Owner, RejectionReason, UftpId, Watts};
use crate::flex::offers::{self, ComputedOption, OptionRules, RequestBounds, RequestedIsp};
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

/// Structural checks of a FlexRequest's ISPs; returns its requested and its available ISPs one by
/// one, each in order.
pub(super) fn request_bounds(
    isps: &[FlexRequestIsp],
    count: usize,
) -> ServiceResult<RequestBounds> {
    if isps.is_empty() {
        return Err(ServiceError::invalid(
            "isps",
            "a FlexRequest needs at least one ISP",
        ));
    }
    let mut seen = vec![false; count];
    let mut bounds = RequestBounds::default();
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
            let bounded = RequestedIsp {
                number: n as usize,
                min_power_w: isp.min_power as f64,
                max_power_w: isp.max_power as f64,
            };
            if is_requested {
                bounds.requested.push(bounded);
            } else {
                bounds.available.push(bounded);
            }
        }
    }
    if bounds.requested.is_empty() {
        return Err(ServiceError::invalid(
            "isps",
            "at least one ISP must have disposition Requested",
        ));
    }
    bounds.requested.sort_by_key(|r| r.number);
    bounds.available.sort_by_key(|r| r.number);
    Ok(bounds)
}

/// What a FlexRequest asks, once its fields have been checked.
struct Checked {
    day: IspDay,
    isp: IspDuration,
    bounds: RequestBounds,
    now: DateTime<FixedOffset>,
    /// When an order could first be dispatched to the houses (simulation seconds of the day's
    /// twin): nothing of an option may change before it.
    earliest_s: i64,
}

fn check_request(
    body: &FlexRequest,
    now: DateTime<FixedOffset>,
    lead: chrono::Duration,
) -> ServiceResult<Checked> {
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
    let bounds = request_bounds(&body.isps, day.count())?;
    let earliest = check_not_past(body, &day, now.with_timezone(&chrono::Utc), lead)?;
    let isp = IspDuration::parse(&body.isp_duration)
        .ok_or_else(|| ServiceError::internal("the ISP duration was checked with the day"))?;
    Ok(Checked {
        day,
        isp,
        bounds,
        now,
        earliest_s: day.sim_s_of(earliest),
    })
}

/// Refuses a request heatflex cannot honour in time: a period that is over ("Period Out Of
/// Bounds"), or a requested ISP that begins before an order could be placed and dispatched,
/// `lead` from now ("ISPs Out Of Bounds"). Returns that earliest instant.
fn check_not_past(
    body: &FlexRequest,
    day: &IspDay,
    now: DateTime<chrono::Utc>,
    lead: chrono::Duration,
) -> ServiceResult<DateTime<chrono::Utc>> {
    let day_end = day.instant_of(day.end_s);
    if day_end <= now {
        return Err(ServiceError::invalid(
            "period",
            format!(
                "period {} ended at {}: there is nothing left to offer (Period Out Of Bounds)",
                body.period,
                day_end.to_rfc3339()
            ),
        )
        .reason(RejectionReason::PeriodOutOfBounds));
    }
    let earliest = now + lead;
    let requested = body
        .isps
        .iter()
        .enumerate()
        .filter(|(_, isp)| isp.disposition == Disposition::Requested);
    for (i, isp) in requested {
        let begins = day.instant_of(day.isp_start_s(isp.start as usize));
        if begins < earliest {
            return Err(ServiceError::invalid(
                format!("isps[{i}].start"),
                format!(
                    "requested ISP {} begins at {}, before an order could be placed and dispatched ({} min from now, {}) (ISPs Out Of Bounds)",
                    isp.start,
                    begins.to_rfc3339(),
                    lead.num_minutes(),
                    earliest.to_rfc3339()
                ),
            )
            .reason(RejectionReason::IspsOutOfBounds));
        }
    }
    Ok(earliest)
}

/// One building's answer: its candidate options (in the same order for every building) and what
/// its twin ran on.
struct BuildingAnswer {
    options: Vec<ComputedOption>,
    sources: SignalSources,
    twin_start: String,
}

impl Services {
    /// Answers a FlexRequest and stores the request with its answer (see the module doc).
    pub async fn answer_flex_request(
        &self,
        owner: &Owner,
        body: FlexRequest,
    ) -> ServiceResult<Answered> {
        let answered = self.answer_and_store(owner, body).await;
        match &answered {
            Ok(Answered::Replay(_)) => crate::telemetry::flex_request("replay", None),
            Ok(Answered::New(a)) if !a.accepted() => {
                crate::telemetry::flex_request("rejected", a.response.rejection_reason.as_deref())
            }
            Ok(Answered::New(a)) if a.offer.is_some() => {
                crate::telemetry::flex_request("offered", None)
            }
            Ok(Answered::New(_)) => crate::telemetry::flex_request("no_offer", None),
            Err(e) => {
                crate::telemetry::flex_request("invalid", Some(e.rejection_reason().as_str()))
            }
        }
        answered
    }

    async fn answer_and_store(&self, owner: &Owner, body: FlexRequest) -> ServiceResult<Answered> {
        let sender = body.sender_domain.clone().unwrap_or_else(|| "dso".into());
        // Idempotency first: the same message again gets the same answer.
        if let Some(existing) = self
            .db
            .request_by_message(owner, &sender, &body.message_id)
            .await?
        {
            return Ok(Answered::Replay(replay(existing, &body)));
        }
        let lead = chrono::Duration::minutes(self.settings.dispatch_lead_minutes);
        let checked = check_request(&body, self.settings.clock.now().fixed_offset(), lead)?;
        let buildings = self.answering_buildings(owner, &body).await?;
        let request_id = new_id();
        let filed_under = buildings[0].id.clone();
        let mismatch = buildings
            .iter()
            .any(|b| b.congestion_point != body.congestion_point);
        let (answer, new_prognoses) = if mismatch {
            let reason = RejectionReason::InvalidCongestionPoint;
            let answer = FlexRequestAnswer::rejected(request_id, &body.message_id, reason);
            (answer, Vec::new())
        } else {
            let references = self
                .references(owner, &body, buildings, checked.day)
                .await?;
            let answer = self
                .offer_for(owner, &body, &references, &checked, request_id)
                .await?;
            (answer, references.new)
        };
        let records = FlexRequestRecords {
            sender,
            building_id: filed_under,
            request: body,
            answer,
            new_prognoses,
        };
        match self.db.insert_flex_request(owner, &records).await? {
            Inserted::New => Ok(Answered::New(records.answer)),
            // A concurrent copy of the same message won the race: answer as a replay would.
            Inserted::Duplicate(existing) => {
                Ok(Answered::Replay(replay(*existing, &records.request)))
            }
        }
    }

    /// The buildings that answer: the one the request names, or every building of the account on
    /// its congestion point (in registration order).
    async fn answering_buildings(
        &self,
        owner: &Owner,
        body: &FlexRequest,
    ) -> ServiceResult<Vec<Building>> {
        if let Some(id) = &body.building_id {
            return Ok(vec![self.building(owner, id, Some("building_id")).await?]);
        }
        let on_point = self
            .db
            .buildings_on_congestion_point(owner, &body.congestion_point)
            .await?;
        if on_point.is_empty() {
            return Err(ServiceError::invalid(
                "congestion_point",
                format!(
                    "no building of this account is on {} (name one with `building_id`)",
                    body.congestion_point
                ),
            )
            .reason(RejectionReason::InvalidCongestionPoint));
        }
        let cap = self.settings.max_buildings_per_point;
        if on_point.len() > cap {
            return Err(ServiceError::invalid(
                "congestion_point",
                format!(
                    "{} has {} buildings of this account; a FlexRequest simulates at most {cap} \
                     (setting `max_buildings_per_point`)",
                    body.congestion_point,
                    on_point.len()
                ),
            ));
        }
        Ok(on_point)
    }

    /// The controllers a building's options are made with: those the request names (each one
    /// that can answer requests, [`Services::answering_controllers`], and each once), or the
    /// building's own.
    fn offering_policies(
        &self,
        body: &FlexRequest,
        building: &Building,
    ) -> ServiceResult<Vec<String>> {
        match &body.policies {
            Some(list) => {
                Self::check_controller_list(
                    list,
                    &self.answering_controllers(),
                    "policies",
                    "cannot answer flexibility requests",
                )?;
                Ok(list.clone())
            }
            None => Ok(vec![self.policy_of(building)?]),
        }
    }

    /// Simulates the options of every answering building and assembles the accepted answer: with
    /// an offer of the options that deliver, or with the reason there is none.
    async fn offer_for(
        &self,
        owner: &Owner,
        body: &FlexRequest,
        references: &References,
        checked: &Checked,
        request_id: String,
    ) -> ServiceResult<FlexRequestAnswer> {
        let hours = checked.day.isp_s as f64 / 3600.0;
        let prognoses_kwh = references
            .parts
            .iter()
            .map(|(_, p)| {
                Ok(expand_prognosis(&p.isps, checked.day.count())?
                    .iter()
                    .map(|w| Watts(*w).over(checked.isp).0)
                    .collect::<Vec<f64>>())
            })
            .collect::<ServiceResult<Vec<_>>>()?;
        let full_power: Vec<f64> = references
            .parts
            .iter()
            .map(|(b, _)| b.house().map(|h| offers::full_power_w(&h)))
            .collect::<Result<_, _>>()
            .map_err(ServiceError::internal)?;
        let bounds = &checked.bounds;
        let split =
            |isps: &[RequestedIsp]| offers::split_bounds(isps, &prognoses_kwh, &full_power, hours);
        let shares = split(&bounds.requested)
            .into_iter()
            .zip(split(&bounds.available))
            .map(|(requested, available)| RequestBounds {
                requested,
                available,
            });
        let settings =
            self.settings
                .offers
                .for_request(&bounds.requested, &checked.day, checked.earliest_s);
        let mut houses = Vec::with_capacity(references.parts.len());
        for (((building, _), kwh), share) in references.parts.iter().zip(&prognoses_kwh).zip(shares)
        {
            houses.push(PointShare {
                building: building.clone(),
                policies: self.offering_policies(body, building)?,
                bounds: share,
                prognosis_kwh: kwh.clone(),
            });
        }
        let answers = self
            .simulate_point(owner, checked.day, houses, settings)
            .await?;
        let candidates = combine(
            &answers,
            references,
            &bounds.requested,
            &checked.day,
            &self.settings.pricing,
        )?;
        let prognosis_id = references.reference.id.clone();
        let response = FlexRequestResponse {
            result: "Accepted".into(),
            rejection_reason: None,
            flex_request_message_id: body.message_id.clone(),
        };
        let qualified = offers::qualifying(
            candidates,
            |(o, _)| o,
            &self.settings.offers,
            &bounds.available,
            hours,
        );
        let options = match qualified {
            Ok(options) => options,
            Err(reason) => {
                return Ok(FlexRequestAnswer {
                    id: request_id,
                    response,
                    d_prognosis_id: Some(prognosis_id),
                    offer: None,
                    no_offer_reason: Some(reason),
                });
            }
        };
        let validity = chrono::Duration::minutes(self.settings.offer_validity_minutes);
        let lead = &references.parts[0].0;
        let offer = FlexOffer {
            id: new_id(),
            flex_request_id: request_id.clone(),
            flex_request_message_id: body.message_id.clone(),
            d_prognosis_id: prognosis_id.clone(),
            building_id: lead.id.clone(),
            buildings: references.parts.iter().map(|(b, _)| b.id.clone()).collect(),
            congestion_point: lead.congestion_point.clone(),
            period: body.period,
            isp_duration: body.isp_duration.clone(),
            time_zone: body.time_zone.clone(),
            expiration_date_time: body.expiration_date_time.min(checked.now + validity),
            currency: "SEK".into(),
            options: options
                .into_iter()
                .enumerate()
                .map(|option| {
                    let buildings = references.parts.iter().map(|(b, _)| b.id.as_str());
                    offer_option(option, buildings, &checked.day, &body.time_zone)
                })
                .collect(),
            signals: Some(answers[0].sources.clone()),
            twin_start: Some(twin_starts(&answers, references)),
        };
        Ok(FlexRequestAnswer {
            id: request_id,
            response,
            d_prognosis_id: Some(prognosis_id),
            offer: Some(offer),
            no_offer_reason: None,
        })
    }

    /// The candidate options of each building of the request for its share, per policy (CPU work,
    /// off the async runtime). The buildings go in pieces of `point_batch_buildings`, each on a
    /// blocking thread as a core frees up ([`Services::in_parts`]); a piece's runs go together
    /// ([`offers::compute_point_options`]: one plant step and one policy call per control step
    /// for all of them), so a building's options are the same whatever the batch.
    async fn simulate_point(
        &self,
        owner: &Owner,
        day: IspDay,
        houses: Vec<PointShare>,
        settings: offers::OfferSettings,
    ) -> ServiceResult<Vec<BuildingAnswer>> {
        let buildings: Vec<&Building> = houses.iter().map(|h| &h.building).collect();
        let inputs = self.day_inputs_of(owner, &buildings, day).await?;
        let fresh: Vec<_> = inputs.iter().map(|i| Arc::clone(&i.fresh_starts)).collect();
        let batch = self.settings.point_batch_buildings.max(1);
        let (data, controllers) = (self.data.clone(), self.controllers.clone());
        let twin_cache = Arc::clone(&self.twin_cache);
        let option_cache = Arc::clone(&self.option_cache);
        let (twin, pricing) = (self.settings.twin, self.settings.pricing);
        let part_work = move |part: Vec<(PointShare, DayInputs)>| {
            let rules: Vec<OptionRules> = part
                .iter()
                .map(|(house, _)| OptionRules {
                    twin,
                    offers: settings,
                    pricing,
                    guard: super::buildings::guard_settings(&house.building),
                })
                .collect();
            let outside: Vec<_> = part
                .iter()
                .map(|(_, inputs)| inputs.signals(&data, &twin))
                .collect();
            let with = (data.as_ref(), controllers.as_ref());
            // One twin per building and policy, in the buildings' order.
            let mut options: Vec<Vec<ComputedOption>> = Vec::new();
            let wanted: Vec<_> = part
                .iter()
                .zip(&outside)
                .zip(&rules)
                .flat_map(|(((house, inputs), (outside, _)), rules)| {
                    house
                        .policies
                        .iter()
                        .map(move |policy| (house, inputs, policy.as_str(), outside, rules))
                })
                .collect();
            for chunk in wanted.chunks(batch) {
                let items: Vec<_> = chunk
                    .iter()
                    .map(|&(_, inputs, policy, outside, _)| (inputs, policy, outside))
                    .collect();
                let twins = DayInputs::twins(&items, with, &twin_cache, &twin)?;
                let point: Vec<offers::PointHouse<'_, '_, '_>> = chunk
                    .iter()
                    .zip(&twins)
                    .map(|(&(house, _, _, _, rules), twin)| offers::PointHouse {
                        twin,
                        bounds: &house.bounds,
                        prognosis_kwh: &house.prognosis_kwh,
                        rules,
                    })
                    .collect();
                options.extend(offers::compute_point_options(&point, &option_cache)?);
            }
            let mut options = options.into_iter();
            Ok(part
                .iter()
                .zip(outside)
                .map(|((house, inputs), (_, sources))| BuildingAnswer {
                    options: options
                        .by_ref()
                        .take(house.policies.len())
                        .flatten()
                        .collect(),
                    sources,
                    twin_start: inputs.twin_start.clone(),
                })
                .collect())
        };
        let answers = self
            .in_parts(
                owner,
                houses.into_iter().zip(inputs).collect(),
                batch,
                part_work,
            )
            .await;
        self.persist_day_starts(owner, &fresh).await;
        answers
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

/// A building's part of a request: the policies it offers with (each with the request's option
/// settings, the same for every building of a congestion point, so their options line up), its
/// share of the bounds and its D-prognosis (energy per ISP of the day).
struct PointShare {
    building: Building,
    policies: Vec<String>,
    bounds: RequestBounds,
    prognosis_kwh: Vec<f64>,
}

/// The options of the request: one building's candidates as they are, or, on a congestion point,
/// the sum of each building's candidate at the same place, with every building's part.
fn combine(
    answers: &[BuildingAnswer],
    references: &References,
    requested: &[RequestedIsp],
    day: &IspDay,
    pricing: &offers::Pricing,
) -> ServiceResult<Vec<(ComputedOption, Vec<OptionPart>)>> {
    if answers.len() == 1 {
        return Ok(answers[0]
            .options
            .iter()
            .cloned()
            .map(|o| (o, Vec::new()))
            .collect());
    }
    let counts: Vec<usize> = answers.iter().map(|a| a.options.len()).collect();
    if counts.windows(2).any(|w| w[0] != w[1]) {
        return Err(ServiceError::internal(anyhow::anyhow!(
            "the buildings of a congestion point computed {counts:?} options: they must line up"
        )));
    }
    Ok((0..counts[0])
        .map(|k| {
            let parts: Vec<&ComputedOption> = answers.iter().map(|a| &a.options[k]).collect();
            let sum = offers::aggregate(&parts, requested, day, pricing);
            // Each building's part in the ISPs the sum lists, so the parts add up to it.
            let hours = day.isp_s as f64 / 3600.0;
            let split = parts
                .iter()
                .zip(&references.parts)
                .map(|(o, (b, p))| OptionPart {
                    building_id: b.id.clone(),
                    d_prognosis_id: p.id.clone(),
                    price: o.price_sek,
                    isps: sum
                        .isps
                        .iter()
                        .map(|&(n, _)| Isp {
                            start: n as i64,
                            duration: 1,
                            power: o
                                .deviation_kwh
                                .get(n - 1)
                                .map_or(0, |d| (d * 1000.0 / hours).round() as i64),
                        })
                        .collect(),
                    tradeoffs: o.tradeoffs,
                })
                .collect();
            (sum, split)
        })
        .collect())
}

/// What the twins started from: the one building's, or each building's in turn.
fn twin_starts(answers: &[BuildingAnswer], references: &References) -> String {
    if answers.len() == 1 {
        return answers[0].twin_start.clone();
    }
    answers
        .iter()
        .zip(&references.parts)
        .map(|(a, (b, _))| format!("{}: {}", b.id, a.twin_start))
        .collect::<Vec<_>>()
        .join("; ")
}

/// The answer to a message already received: the same answer for the same request, a Duplicate
/// Identifier rejection for a different one under the same id. The same request is the same
/// message (every field its sender sent); the D-prognosis it names may also be the one the first
/// answer chose (a UFTP FlexRequest processed again after a crash names the D-Prognosis its first
/// processing sent).
fn replay(existing: StoredFlexRequest, body: &FlexRequest) -> FlexRequestAnswer {
    let reference_ok = body.d_prognosis_id.is_none()
        || body.d_prognosis_id == existing.request.d_prognosis_id
        || body.d_prognosis_id == existing.answer.d_prognosis_id;
    let sent = |r: &FlexRequest| FlexRequest {
        d_prognosis_id: None,
        ..r.clone()
    };
    if reference_ok && sent(&existing.request) == sent(body) {
        existing.answer
    } else {
        FlexRequestAnswer::rejected(
            existing.id,
            &body.message_id,
            RejectionReason::DuplicateIdentifier,
        )
    }
}

fn isps_of(o: &ComputedOption) -> Vec<Isp> {
    o.isps
        .iter()
        .map(|(n, w)| Isp {
            start: *n as i64,
            duration: 1,
            power: *w,
        })
        .collect()
}

fn offer_option<'b>(
    (i, (o, parts)): (usize, (ComputedOption, Vec<OptionPart>)),
    buildings: impl Iterator<Item = &'b str>,
    day: &IspDay,
    time_zone: &str,
) -> OfferOption {
    let dispatch = buildings
        .zip(&o.house_runs)
        .map(|(building_id, run)| OptionDispatch {
            building_id: building_id.to_owned(),
            date: day.date,
            time_zone: time_zone.to_owned(),
            isp_s: day.isp_s,
            policy: o.policy.clone(),
            guard: run.guard.clone(),
            congested: run.congested.clone(),
            forecast_kwh: run.forecast_kwh.clone(),
            starts_at: day.instant_of(run.changes_from_s),
            ends_at: day.instant_of(run.ends_s),
        })
        .collect();
    let local = |sim_s: i64| {
        let instant = day.instant_of(sim_s);
        match crate::domain::time::parse_time_zone(time_zone) {
            Some(tz) => instant.with_timezone(&tz).fixed_offset(),
            None => instant.fixed_offset(),
        }
    };
    let after_period = o.after_period.map(|a| AfterPeriod {
        energy_kwh: (a.energy_kwh * 10_000.0).round() / 10_000.0,
        peak_w: a.peak_w,
        ends_at: local(a.ends_s),
    });
    let shaping = if o.shaped_isps.is_empty() {
        Shaping::None
    } else {
        Shaping::Capped
    };
    OfferOption {
        after_period,
        shaping,
        shaped_isps: o.shaped_isps.iter().map(|n| *n as i64).collect(),
        option_reference: format!("option-{}", i + 1),
        isps: isps_of(&o),
        policy: o.policy,
        price: o.price_sek,
        min_activation_factor: 1.0,
        tradeoffs: o.tradeoffs,
        band_share: o.band_share,
        preheat_hours: o.preheat_hours,
        price_components: o.price_components,
        parts,
        profile: Some(o.profile),
        dispatch,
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
        let r = request_bounds(
            &[
                isp(Disposition::Requested, 5, -3000, -500),
                isp(Disposition::Available, 1, 0, 0),
                isp(Disposition::Requested, 3, 0, 1000),
            ],
            96,
        )
        .unwrap();
        assert_eq!(
            r.requested.iter().map(|r| r.number).collect::<Vec<_>>(),
            vec![3, 4, 5, 6]
        );
        assert_eq!(
            r.available.iter().map(|r| r.number).collect::<Vec<_>>(),
            vec![1, 2]
        );
        let both_ways = request_bounds(&[isp(Disposition::Requested, 1, -10, 10)], 96);
        assert_eq!(
            both_ways.unwrap_err().rejection_reason(),
            RejectionReason::RequestedPowerDiscrepancy
        );
        let overlap = request_bounds(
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
        let none = request_bounds(&[isp(Disposition::Available, 1, 0, 10)], 96).unwrap_err();
        assert_eq!(none.field(), Some("isps"));
        let inverted = request_bounds(&[isp(Disposition::Requested, 1, 10, 0)], 96).unwrap_err();
        assert_eq!(inverted.field(), Some("isps[0].min_power"));
    }
}
