//! Handlers of the JSON API. Validation here, simulation in `crate::flex` on blocking threads,
//! storage in `crate::store`.

use std::collections::BTreeMap;
use std::sync::Arc;

use axum::Json;
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::IntoResponse;
use chrono::{DateTime, FixedOffset, Utc};
use heatflex_house::HouseParams;

use super::AppState;
use super::extract::ValidJson;
use super::problem::{AppError, Problem};
use super::wire::*;
use crate::flex::offers::{self, RequestedIsp};
use crate::flex::time::{self, IspDay, SUPPORTED_DURATIONS};
use crate::flex::twin::Twin;
use crate::store::{FlexRequestRecords, Inserted, PrognosisRecord};

type Result<T> = std::result::Result<T, AppError>;

const DEFAULT_TIME_ZONE: &str = "Europe/Stockholm";

fn new_id() -> String {
    uuid::Uuid::new_v4().to_string()
}

fn created<T: serde::Serialize>(location: String, body: T) -> impl IntoResponse {
    let mut headers = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(&location) {
        headers.insert(header::LOCATION, v);
    }
    (StatusCode::CREATED, headers, Json(body))
}

fn decode<T: serde::de::DeserializeOwned>(body: serde_json::Value) -> Result<T> {
    serde_json::from_value(body).map_err(AppError::internal)
}

/// A stored record as the response, or 404 naming what was looked for.
fn found<T: serde::de::DeserializeOwned>(
    body: Option<serde_json::Value>,
    what: &'static str,
    id: String,
) -> Result<Json<T>> {
    match body {
        Some(b) => Ok(Json(decode(b)?)),
        None => Err(AppError::NotFound {
            what,
            id,
            field: None,
        }),
    }
}

/// Runs CPU work (simulation, inference) off the async runtime.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> anyhow::Result<T> + Send + 'static,
) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(AppError::internal)?
        .map_err(|e| AppError::internal(format!("{e:#}")))
}

/// UFTP EntityAddress of a congestion point.
pub fn valid_congestion_point(s: &str) -> bool {
    if let Some(digits) = s.strip_prefix("ean.") {
        return (12..=34).contains(&digits.len()) && digits.bytes().all(|b| b.is_ascii_digit());
    }
    if let Some(rest) = s.strip_prefix("ea1.") {
        let b = rest.as_bytes();
        return b.len() > 9
            && b[..4].iter().all(u8::is_ascii_digit)
            && b[4] == b'-'
            && b[5..7].iter().all(u8::is_ascii_digit)
            && b[7] == b'.'
            && rest[8..].contains(':');
    }
    false
}

fn day_of(
    period: chrono::NaiveDate,
    isp_duration: &str,
    time_zone: &str,
    tz_field: &str,
) -> Result<IspDay> {
    let isp_s = time::parse_isp_duration(isp_duration).ok_or_else(|| {
        AppError::invalid(
            "isp_duration",
            format!(
                "ISP duration `{isp_duration}` is not supported (use one of {})",
                SUPPORTED_DURATIONS.join(", ")
            ),
        )
        .reason("ISP Duration Rejected")
    })?;
    let tz = time::parse_time_zone(time_zone).ok_or_else(|| {
        AppError::invalid(
            tz_field,
            format!(
                "time zone `{time_zone}` is not supported (an IANA zone such as Europe/Stockholm)"
            ),
        )
        .reason("TimeZone Rejected")
    })?;
    let day = IspDay::new(period, tz, isp_s).ok_or_else(|| {
        AppError::invalid(
            "period",
            format!("{period} has no single local midnight in {time_zone}"),
        )
        .reason("Period Out Of Bounds")
    })?;
    if !day.inside_data() {
        return Err(AppError::invalid(
            "period",
            format!(
                "period {period} lies outside the data (local days of 2024 in the simulation calendar)"
            ),
        )
        .reason("Period Out Of Bounds"));
    }
    Ok(day)
}

async fn building_of(state: &AppState, id: &str, field: Option<&str>) -> Result<Building> {
    match state.store.building(id).await? {
        Some(b) => decode(b),
        None => Err(AppError::NotFound {
            what: "building",
            id: id.to_owned(),
            field: field.map(str::to_owned),
        }),
    }
}

fn params_of(b: &Building) -> Result<HouseParams> {
    let mut p = HouseParams::default();
    for (k, v) in &b.parameters {
        p.set(k, *v).map_err(AppError::internal)?;
    }
    Ok(p)
}

/// Liveness and what is loaded.
#[utoipa::path(get, path = "/health", tag = "ops", responses((status = 200, body = Health)))]
pub async fn health(State(state): State<AppState>) -> Json<Health> {
    Json(Health {
        status: "ok".into(),
        version: env!("CARGO_PKG_VERSION").into(),
        policies: state.controllers.available().len(),
    })
}

/// Register a building (a house with its congestion point and parameter overrides).
#[utoipa::path(post, path = "/v1/buildings", tag = "buildings", request_body = NewBuilding,
    responses((status = 201, body = Building), (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(name = %body.name))]
pub async fn create_building(
    State(state): State<AppState>,
    ValidJson(body): ValidJson<NewBuilding>,
) -> Result<impl IntoResponse> {
    if body.name.trim().is_empty() || body.name.len() > 200 {
        return Err(AppError::invalid(
            "name",
            "`name` must be 1..200 characters",
        ));
    }
    if !valid_congestion_point(&body.congestion_point) {
        return Err(AppError::invalid(
            "congestion_point",
            format!(
                "`{}` is not a UFTP EntityAddress (ean. + 12..34 digits, or ea1.YYYY-MM.domain:id)",
                body.congestion_point
            ),
        ));
    }
    let time_zone = body
        .time_zone
        .clone()
        .unwrap_or_else(|| DEFAULT_TIME_ZONE.into());
    if time::parse_time_zone(&time_zone).is_none() {
        return Err(AppError::invalid(
            "time_zone",
            format!("time zone `{time_zone}` is not supported"),
        ));
    }
    let mut params = HouseParams::default();
    for (name, value) in &body.parameters {
        params
            .set(name, *value)
            .map_err(|e| AppError::invalid(format!("parameters.{name}"), e.to_string()))?;
    }
    params
        .validate()
        .map_err(|e| AppError::invalid(format!("parameters.{}", e.field()), e.to_string()))?;
    let parameters: BTreeMap<String, f64> = HouseParams::NAMES
        .iter()
        .map(|n| (n.to_string(), params.get(n).unwrap_or_default()))
        .collect();
    let building = Building {
        id: new_id(),
        name: body.name.trim().to_owned(),
        congestion_point: body.congestion_point,
        time_zone,
        parameters,
        overrides: body.parameters,
        created_at: Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
    };
    let json = serde_json::to_value(&building).map_err(AppError::internal)?;
    let overrides = serde_json::to_value(&building.overrides).map_err(AppError::internal)?;
    state
        .store
        .insert_building(&building.id, &json, &overrides)
        .await?;
    Ok(created(format!("/v1/buildings/{}", building.id), building))
}

#[utoipa::path(get, path = "/v1/buildings/{id}", tag = "buildings", params(("id" = String, Path)),
    responses((status = 200, body = Building), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_building(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Building>> {
    Ok(Json(building_of(&state, &id, None).await?))
}

#[utoipa::path(get, path = "/v1/buildings", tag = "buildings", params(Pagination),
    responses((status = 200, body = BuildingPage), (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn list_buildings(
    State(state): State<AppState>,
    Query(page): Query<Pagination>,
) -> Result<Json<BuildingPage>> {
    let limit = page.limit.unwrap_or(20);
    let offset = page.offset.unwrap_or(0);
    if !(1..=100).contains(&limit) {
        return Err(AppError::invalid("limit", "`limit` must be 1..100"));
    }
    if offset < 0 {
        return Err(AppError::invalid("offset", "`offset` must not be negative"));
    }
    let (rows, total) = state.store.buildings(limit, offset).await?;
    let items = rows.into_iter().map(decode).collect::<Result<_>>()?;
    Ok(Json(BuildingPage {
        items,
        total,
        limit,
        offset,
    }))
}

/// The controllers: the rule-based benchmark and the shipped ONNX policies.
#[utoipa::path(get, path = "/v1/policies", tag = "policies", responses((status = 200, body = [PolicyInfo])))]
pub async fn list_policies(State(state): State<AppState>) -> Json<Vec<PolicyInfo>> {
    let mut out = vec![PolicyInfo {
        name: "rbc".into(),
        kind: "rule-based".into(),
        mode: "comfort".into(),
        stage: 0,
        flexibility: false,
    }];
    if let Some(m) = state.controllers.manifest() {
        out.extend(m.policies.iter().map(|p| PolicyInfo {
            name: p.name.clone(),
            kind: "onnx".into(),
            mode: p.mode.clone(),
            stage: p.stage,
            flexibility: p.flexibility,
        }));
    }
    Json(out)
}

fn check_controller(state: &AppState, name: &str, field: &str) -> Result<()> {
    if state.controllers.available().iter().any(|n| n == name) {
        Ok(())
    } else {
        Err(AppError::invalid(
            field,
            format!(
                "unknown policy `{name}` (available: {})",
                state.controllers.available().join(", ")
            ),
        ))
    }
}

fn flex_policies(state: &AppState) -> Vec<String> {
    state
        .controllers
        .manifest()
        .map(|m| {
            m.policies
                .iter()
                .filter(|p| p.flexibility)
                .map(|p| p.name.clone())
                .collect()
        })
        .unwrap_or_default()
}

/// Generates the D-prognosis of a controller's run without requests (CPU work).
async fn generate_prognosis(
    state: &AppState,
    building: &Building,
    day: IspDay,
    policy: String,
) -> Result<Vec<i64>> {
    let params = params_of(building)?;
    let (data, controllers, settings) = (
        Arc::clone(&state.data),
        Arc::clone(&state.controllers),
        state.config.twin,
    );
    blocking(move || {
        let twin = Twin::warm_up(&data, &controllers, params, &policy, day, &settings)?;
        offers::prognosis(&twin)
    })
    .await
}

fn prognosis_isps(powers: &[i64]) -> Vec<Isp> {
    powers
        .iter()
        .enumerate()
        .map(|(i, p)| Isp {
            start: i as i64 + 1,
            duration: 1,
            power: *p,
        })
        .collect()
}

/// Checks that `duration` ISPs from number `start` lie inside a day of `count` ISPs.
fn isp_numbers(
    field: &str,
    start: i64,
    duration: i64,
    count: usize,
) -> Result<std::ops::Range<i64>> {
    if start < 1 || start as usize > count {
        return Err(AppError::invalid(
            format!("{field}.start"),
            format!("ISP {start} is outside 1..{count} of this day"),
        )
        .reason("ISPs Out Of Bounds"));
    }
    if duration < 1 || (start + duration - 1) as usize > count {
        return Err(AppError::invalid(
            format!("{field}.duration"),
            format!(
                "ISPs {start}..{} run past the day's {count} ISPs",
                start + duration - 1
            ),
        )
        .reason("ISPs Out Of Bounds"));
    }
    Ok(start..start + duration)
}

/// Checks an aggregator's prognosis: every ISP of the day exactly once; returns power per ISP.
fn expand_prognosis(isps: &[Isp], count: usize) -> Result<Vec<i64>> {
    let mut powers: Vec<Option<i64>> = vec![None; count];
    for (i, isp) in isps.iter().enumerate() {
        let field = format!("isps[{i}]");
        isp_numbers(&field, isp.start, isp.duration, count)?;
        for n in isp.start..isp.start + isp.duration {
            let slot = &mut powers[n as usize - 1];
            if slot.is_some() {
                return Err(AppError::invalid(
                    field,
                    format!("ISP {n} is given twice (ISP conflict)"),
                )
                .reason("ISP Conflict"));
            }
            *slot = Some(isp.power);
        }
    }
    match powers.iter().position(Option::is_none) {
        Some(missing) => Err(AppError::invalid(
            "isps",
            format!(
                "the prognosis must cover every ISP of the day: ISP {} is missing",
                missing + 1
            ),
        )),
        None => Ok(powers.into_iter().flatten().collect()),
    }
}

/// Generate a D-prognosis for a day (`policy`) or submit the aggregator's own (`isps`).
#[utoipa::path(post, path = "/v1/buildings/{id}/d-prognoses", tag = "d-prognoses", params(("id" = String, Path)), request_body = NewDPrognosis,
    responses((status = 201, body = DPrognosis), (status = 404, body = Problem, content_type = "application/problem+json"), (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn create_prognosis(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ValidJson(body): ValidJson<NewDPrognosis>,
) -> Result<impl IntoResponse> {
    let building = building_of(&state, &id, None).await?;
    let day = day_of(
        body.period,
        &body.isp_duration,
        &building.time_zone,
        "time_zone",
    )?;
    let (powers, source, policy) = match (&body.isps, &body.policy) {
        (Some(_), Some(_)) => {
            return Err(AppError::invalid(
                "policy",
                "give either `policy` (generate) or `isps` (submit), not both",
            ));
        }
        (Some(isps), None) => (expand_prognosis(isps, day.count())?, "aggregator", None),
        (None, policy) => {
            let policy = policy.clone().unwrap_or_else(|| "rbc".into());
            check_controller(&state, &policy, "policy")?;
            (
                generate_prognosis(&state, &building, day, policy.clone()).await?,
                "generated",
                Some(policy),
            )
        }
    };
    let prognosis = DPrognosis {
        id: new_id(),
        building_id: building.id.clone(),
        congestion_point: building.congestion_point.clone(),
        period: body.period,
        isp_duration: body.isp_duration.clone(),
        time_zone: building.time_zone.clone(),
        source: source.into(),
        policy,
        isps: prognosis_isps(&powers),
        created_at: Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
    };
    state
        .store
        .insert_prognosis(&prognosis_record(&prognosis, source)?)
        .await?;
    Ok(created(
        format!("/v1/d-prognoses/{}", prognosis.id),
        prognosis,
    ))
}

fn prognosis_record(p: &DPrognosis, source: &'static str) -> Result<PrognosisRecord> {
    Ok(PrognosisRecord {
        id: p.id.clone(),
        building_id: p.building_id.clone(),
        period: p.period.to_string(),
        isp_duration: p.isp_duration.clone(),
        time_zone: p.time_zone.clone(),
        source,
        policy: p.policy.clone(),
        body: serde_json::to_value(p).map_err(AppError::internal)?,
    })
}

#[utoipa::path(get, path = "/v1/d-prognoses/{id}", tag = "d-prognoses", params(("id" = String, Path)),
    responses((status = 200, body = DPrognosis), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_prognosis(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<DPrognosis>> {
    found(state.store.prognosis(&id).await?, "D-prognosis", id)
}

/// Structural checks of a FlexRequest's ISPs; returns the requested ISPs one by one.
fn requested_isps(isps: &[FlexRequestIsp], count: usize) -> Result<Vec<RequestedIsp>> {
    if isps.is_empty() {
        return Err(AppError::invalid(
            "isps",
            "a FlexRequest needs at least one ISP",
        ));
    }
    let mut seen = vec![false; count];
    let mut requested = Vec::new();
    for (i, isp) in isps.iter().enumerate() {
        let field = format!("isps[{i}]");
        isp_numbers(&field, isp.start, isp.duration, count)?;
        if isp.min_power > isp.max_power {
            return Err(AppError::invalid(
                format!("{field}.min_power"),
                format!(
                    "min_power {} is above max_power {}",
                    isp.min_power, isp.max_power
                ),
            ));
        }
        if isp.disposition == Disposition::Requested && isp.min_power < 0 && isp.max_power > 0 {
            return Err(AppError::invalid(
                field,
                format!(
                    "a Requested ISP needs a direction: min_power {} < 0 < max_power {} (Requested Power discrepancy)",
                    isp.min_power, isp.max_power
                ),
            )
            .reason("Requested Power Discrepancy"));
        }
        for n in isp.start..isp.start + isp.duration {
            if std::mem::replace(&mut seen[n as usize - 1], true) {
                return Err(AppError::invalid(
                    field,
                    format!("ISP {n} is addressed twice (ISP conflict)"),
                )
                .reason("ISP Conflict"));
            }
            if isp.disposition == Disposition::Requested {
                requested.push(RequestedIsp {
                    number: n as usize,
                    min_power_w: isp.min_power as f64,
                    max_power_w: isp.max_power as f64,
                });
            }
        }
    }
    if requested.is_empty() {
        return Err(AppError::invalid(
            "isps",
            "at least one ISP must have disposition Requested",
        ));
    }
    requested.sort_by_key(|r| r.number);
    Ok(requested)
}

fn rejected(message_id: &str, reason: &str) -> FlexRequestResponse {
    FlexRequestResponse {
        result: "Rejected".into(),
        rejection_reason: Some(reason.into()),
        flex_request_message_id: message_id.into(),
    }
}

/// Answer a UFTP FlexRequest with a FlexOffer: one option per flexibility policy, each with its
/// trade-offs against the baseline.
#[utoipa::path(post, path = "/v1/flex-requests", tag = "flexibility", request_body = NewFlexRequest,
    responses((status = 201, description = "Accepted (with an offer) or Rejected with the UFTP reason", body = FlexRequestAnswer),
              (status = 200, description = "A replay of a request already answered", body = FlexRequestAnswer),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(message_id = %body.message_id))]
pub async fn create_flex_request(
    State(state): State<AppState>,
    ValidJson(body): ValidJson<NewFlexRequest>,
) -> Result<axum::response::Response> {
    Ok(match answer_flex_request(&state, body).await? {
        Answered::New(answer) => {
            created(format!("/v1/flex-requests/{}", answer.id), answer).into_response()
        }
        Answered::Replay(answer) => (StatusCode::OK, Json(answer)).into_response(),
    })
}

/// How a FlexRequest was answered.
pub enum Answered {
    /// Computed and stored now.
    New(FlexRequestAnswer),
    /// The stored answer of a message already received (or its Duplicate Identifier rejection).
    Replay(FlexRequestAnswer),
}

/// Answers a FlexRequest: validation, the D-prognosis, one option per flexibility policy
/// simulated on the twin, and every record stored in one transaction. The JSON API and the
/// native UFTP endpoint both answer through this function.
pub async fn answer_flex_request(state: &AppState, body: NewFlexRequest) -> Result<Answered> {
    let state = state.clone();
    let sender = body.sender_domain.clone().unwrap_or_else(|| "dso".into());
    let canonical = serde_json::to_value(&body).map_err(AppError::internal)?;
    // Idempotency first: the same message again gets the same answer.
    if let Some(existing) = state
        .store
        .request_by_message(&sender, &body.message_id)
        .await?
    {
        if existing.request == canonical {
            return Ok(Answered::Replay(decode(existing.answer)?));
        }
        let answer = FlexRequestAnswer {
            id: existing.id,
            response: rejected(&body.message_id, "Duplicate Identifier"),
            d_prognosis_id: None,
            offer: None,
        };
        return Ok(Answered::Replay(answer));
    }
    if !crate::uftp::xml::is_uuid(&body.message_id) {
        return Err(AppError::invalid(
            "message_id",
            "`message_id` must be a UUID",
        ));
    }
    if !crate::uftp::xml::is_uuid(&body.conversation_id) {
        return Err(AppError::invalid(
            "conversation_id",
            "`conversation_id` must be a UUID",
        ));
    }
    if !valid_congestion_point(&body.congestion_point) {
        return Err(AppError::invalid(
            "congestion_point",
            format!("`{}` is not a UFTP EntityAddress", body.congestion_point),
        ));
    }
    let day = day_of(
        body.period,
        &body.isp_duration,
        &body.time_zone,
        "time_zone",
    )?;
    let now: DateTime<FixedOffset> = Utc::now().fixed_offset();
    if body.expiration_date_time <= now {
        return Err(AppError::invalid(
            "expiration_date_time",
            format!(
                "the request expired at {}",
                body.expiration_date_time.to_rfc3339()
            ),
        )
        .reason("Reference Message Expired"));
    }
    let requested = requested_isps(&body.isps, day.count())?;
    let building = building_of(&state, &body.building_id, Some("building_id")).await?;
    let policies = match &body.policies {
        Some(list) if list.is_empty() => {
            return Err(AppError::invalid(
                "policies",
                "give at least one policy, or leave `policies` out",
            ));
        }
        Some(list) => {
            let flex = flex_policies(&state);
            for (i, p) in list.iter().enumerate() {
                if !flex.contains(p) {
                    return Err(AppError::invalid(
                        format!("policies[{i}]"),
                        format!(
                            "`{p}` is not a flexibility policy (available: {})",
                            flex.join(", ")
                        ),
                    ));
                }
            }
            list.clone()
        }
        None => flex_policies(&state),
    };
    if policies.is_empty() {
        return Err(AppError::Conflict {
            field: None,
            detail: "no flexibility policies are installed".into(),
        });
    }
    let request_id = new_id();
    let mut records = FlexRequestRecords {
        request_id: request_id.clone(),
        sender,
        message_id: body.message_id.clone(),
        building_id: building.id.clone(),
        request: canonical,
        answer: serde_json::Value::Null,
        result: "Rejected".into(),
        generated_prognosis: None,
        offer: None,
    };
    let mismatch = if building.congestion_point != body.congestion_point {
        Some("Invalid Congestion Point")
    } else if building.time_zone != body.time_zone {
        Some("TimeZone Rejected")
    } else {
        None
    };
    let answer = if let Some(reason) = mismatch {
        FlexRequestAnswer {
            id: request_id.clone(),
            response: rejected(&body.message_id, reason),
            d_prognosis_id: None,
            offer: None,
        }
    } else {
        // The D-prognosis the deviations refer to.
        let prognosis: DPrognosis = match &body.d_prognosis_id {
            Some(pid) => {
                let p: DPrognosis = match state.store.prognosis(pid).await? {
                    Some(b) => decode(b)?,
                    None => {
                        return Err(AppError::NotFound {
                            what: "D-prognosis",
                            id: pid.clone(),
                            field: Some("d_prognosis_id".into()),
                        });
                    }
                };
                if p.building_id != building.id
                    || p.period != body.period
                    || p.isp_duration != body.isp_duration
                {
                    return Err(AppError::invalid(
                        "d_prognosis_id",
                        "the D-prognosis is for another building, period or ISP duration",
                    ));
                }
                p
            }
            None => {
                let powers =
                    generate_prognosis(&state, &building, day, policies[0].clone()).await?;
                let p = DPrognosis {
                    id: new_id(),
                    building_id: building.id.clone(),
                    congestion_point: building.congestion_point.clone(),
                    period: body.period,
                    isp_duration: body.isp_duration.clone(),
                    time_zone: building.time_zone.clone(),
                    source: "generated".into(),
                    policy: Some(policies[0].clone()),
                    isps: prognosis_isps(&powers),
                    created_at: Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
                };
                records.generated_prognosis = Some(prognosis_record(&p, "generated")?);
                p
            }
        };
        let hours = day.isp_s as f64 / 3600.0;
        let prognosis_kwh: Vec<f64> = expand_prognosis(&prognosis.isps, day.count())?
            .iter()
            .map(|w| *w as f64 / 1000.0 * hours)
            .collect();
        let params = params_of(&building)?;
        let (data, controllers, config) = (
            Arc::clone(&state.data),
            Arc::clone(&state.controllers),
            state.config,
        );
        let requested_for_sim = requested.clone();
        let computed = blocking(move || {
            policies
                .iter()
                .map(|p| {
                    let twin = Twin::warm_up(&data, &controllers, params, p, day, &config.twin)?;
                    offers::compute_option(
                        &twin,
                        &requested_for_sim,
                        &prognosis_kwh,
                        &config.twin,
                        &config.pricing,
                    )
                })
                .collect::<anyhow::Result<Vec<_>>>()
        })
        .await?;
        let validity = chrono::Duration::minutes(config.offer_validity_minutes);
        let expiration = body.expiration_date_time.min(now + validity);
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
            expiration_date_time: expiration,
            currency: "SEK".into(),
            options: computed
                .into_iter()
                .enumerate()
                .map(|(i, o)| OfferOption {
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
                })
                .collect(),
        };
        records.offer = Some((
            offer.id.clone(),
            prognosis.id.clone(),
            expiration.to_rfc3339(),
            serde_json::to_value(&offer).map_err(AppError::internal)?,
        ));
        records.result = "Accepted".into();
        FlexRequestAnswer {
            id: request_id.clone(),
            response: FlexRequestResponse {
                result: "Accepted".into(),
                rejection_reason: None,
                flex_request_message_id: body.message_id.clone(),
            },
            d_prognosis_id: Some(prognosis.id),
            offer: Some(offer),
        }
    };
    records.answer = serde_json::to_value(&answer).map_err(AppError::internal)?;
    match state.store.insert_flex_request(&records).await? {
        Inserted::New => Ok(Answered::New(answer)),
        // A concurrent copy of the same message won the race: answer as a replay would.
        Inserted::Duplicate(existing) if existing.request == records.request => {
            Ok(Answered::Replay(decode(existing.answer)?))
        }
        Inserted::Duplicate(existing) => Ok(Answered::Replay(FlexRequestAnswer {
            id: existing.id,
            response: rejected(&body.message_id, "Duplicate Identifier"),
            d_prognosis_id: None,
            offer: None,
        })),
    }
}

#[utoipa::path(get, path = "/v1/flex-requests/{id}", tag = "flexibility", params(("id" = String, Path)),
    responses((status = 200, body = StoredFlexRequest), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_flex_request(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<StoredFlexRequest>> {
    found(state.store.flex_request(&id).await?, "FlexRequest", id)
}

#[utoipa::path(get, path = "/v1/flex-offers/{id}", tag = "flexibility", params(("id" = String, Path)),
    responses((status = 200, body = FlexOffer), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_offer(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<FlexOffer>> {
    found(state.store.offer(&id).await?, "FlexOffer", id)
}

/// Order one option of an offer.
#[utoipa::path(post, path = "/v1/flex-orders", tag = "flexibility", request_body = NewFlexOrder,
    responses((status = 201, body = FlexOrder), (status = 409, body = Problem, content_type = "application/problem+json"), (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(offer = %body.flex_offer_id))]
pub async fn create_order(
    State(state): State<AppState>,
    ValidJson(body): ValidJson<NewFlexOrder>,
) -> Result<impl IntoResponse> {
    let order = place_order(&state, body).await?;
    Ok(created(format!("/v1/flex-orders/{}", order.id), order))
}

/// Orders one option of an offer and stores the order (JSON API and UFTP FlexOrder alike).
pub async fn place_order(state: &AppState, body: NewFlexOrder) -> Result<FlexOrder> {
    let offer: FlexOffer = match state.store.offer(&body.flex_offer_id).await? {
        Some(b) => decode(b)?,
        None => {
            return Err(AppError::NotFound {
                what: "FlexOffer",
                id: body.flex_offer_id.clone(),
                field: Some("flex_offer_id".into()),
            }
            .reason("Unknown Reference"));
        }
    };
    if body.order_reference.trim().is_empty() {
        return Err(AppError::invalid(
            "order_reference",
            "`order_reference` must not be empty",
        ));
    }
    let option = offer
        .options
        .iter()
        .find(|o| o.option_reference == body.option_reference)
        .ok_or_else(|| {
            AppError::invalid(
                "option_reference",
                format!(
                    "offer {} has no option `{}`",
                    offer.id, body.option_reference
                ),
            )
            .reason("Unknown Reference")
        })?;
    let factor = body.activation_factor.unwrap_or(1.0);
    if !(option.min_activation_factor..=1.0).contains(&factor) {
        return Err(AppError::invalid(
            "activation_factor",
            format!(
                "activation_factor {factor} must be in {}..1",
                option.min_activation_factor
            ),
        ));
    }
    if Utc::now().fixed_offset() > offer.expiration_date_time {
        return Err(AppError::Conflict {
            field: Some("flex_offer_id".into()),
            detail: format!(
                "offer {} expired at {} (Reference Message Expired)",
                offer.id,
                offer.expiration_date_time.to_rfc3339()
            ),
        }
        .reason("Reference Message Expired"));
    }
    let order = FlexOrder {
        id: new_id(),
        flex_offer_id: offer.id.clone(),
        option_reference: option.option_reference.clone(),
        order_reference: body.order_reference.clone(),
        policy: option.policy.clone(),
        activation_factor: factor,
        price: (option.price * factor * 10_000.0).round() / 10_000.0,
        currency: offer.currency.clone(),
        isps: option
            .isps
            .iter()
            .map(|i| Isp {
                power: (i.power as f64 * factor).round() as i64,
                ..*i
            })
            .collect(),
        created_at: Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true),
    };
    let json = serde_json::to_value(&order).map_err(AppError::internal)?;
    if !state
        .store
        .insert_order(
            &order.id,
            &offer.id,
            &order.option_reference,
            &order.order_reference,
            factor,
            &json,
        )
        .await?
    {
        return Err(AppError::Conflict {
            field: Some("flex_offer_id".into()),
            detail: format!("offer {} was already ordered (Already Submitted)", offer.id),
        }
        .reason("Already Submitted"));
    }
    Ok(order)
}

#[utoipa::path(get, path = "/v1/flex-orders/{id}", tag = "flexibility", params(("id" = String, Path)),
    responses((status = 200, body = FlexOrder), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_order(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<FlexOrder>> {
    found(state.store.order(&id).await?, "FlexOrder", id)
}
