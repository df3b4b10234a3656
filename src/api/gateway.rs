//! A house's gateway (`/v1/buildings/{id}/gateway`, `…/telemetry`, `…/dispatch`,
//! `…/instructions/{instruction_id}/status`): what the device accepts, telemetry in and the plan
//! out, and the instructions' statuses. A `gateway` token reaches only its own building.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderName, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::caller::GatewayCaller;
use super::wire::{all, same_fields};
use crate::domain::dispatch::{
    self as domain, ControlForms, DispatchPlan, GatewayRegistration, TelemetrySample,
};
use crate::http::extract::{ValidJson, ValidQuery};
use crate::http::problem::{AppError, Problem};
use crate::service::delivery as delivered;
use crate::service::gateway::NewRegistration;

/// An object field read only from a JSON object: serde's derive would also read a struct from an
/// array of its fields in order, which the schema does not allow.
fn object<'de, D: serde::Deserializer<'de>, T: serde::de::DeserializeOwned>(
    d: D,
) -> Result<T, D::Error> {
    use serde::de::Error;
    match serde_json::Value::deserialize(d)? {
        v @ serde_json::Value::Object(_) => serde_json::from_value(v).map_err(D::Error::custom),
        other => Err(D::Error::custom(format!("expected an object, not {other}"))),
    }
}

/// [`object`] for an optional field (`null` or left out: none).
fn optional_object<'de, D: serde::Deserializer<'de>, T: serde::de::DeserializeOwned>(
    d: D,
) -> Result<Option<T>, D::Error> {
    use serde::de::Error;
    match serde_json::Value::deserialize(d)? {
        serde_json::Value::Null => Ok(None),
        v @ serde_json::Value::Object(_) => serde_json::from_value(v)
            .map(Some)
            .map_err(D::Error::custom),
        other => Err(D::Error::custom(format!("expected an object, not {other}"))),
    }
}

/// The forms of control a heat pump accepts (at least one).
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct Accepts {
    /// Heating-curve offset steps (−3..+3).
    #[serde(default)]
    pub curve_offset: bool,
    /// An absolute supply-temperature setpoint (°C).
    #[serde(default)]
    pub supply_setpoint: bool,
    /// SG Ready's four states.
    #[serde(default)]
    pub sg_ready: bool,
    /// An electric power limit (W), as EEBus LPC.
    #[serde(default)]
    pub power_limit: bool,
}

/// What a building's gateway registers.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewGateway {
    #[serde(deserialize_with = "object")]
    pub accepts: Accepts,
    /// The compressor's minimum run time once started, s (0..7200).
    #[serde(default)]
    #[schema(minimum = 0, maximum = 7200)]
    pub min_on_s: i64,
    /// The compressor's minimum standstill once stopped, s (0..7200).
    #[serde(default)]
    #[schema(minimum = 0, maximum = 7200)]
    pub min_off_s: i64,
    /// The band the device keeps whatever it is told, °C (0..40, at least 1 K wide).
    #[schema(minimum = 0, maximum = 40)]
    pub comfort_min_c: f64,
    #[schema(minimum = 0, maximum = 40)]
    pub comfort_max_c: f64,
}

/// A building's gateway registration; before one is made, what the plans assume (every form,
/// no timers, the building's comfort band) with `registered` false.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Gateway {
    pub building_id: String,
    pub registered: bool,
    pub accepts: Accepts,
    pub min_on_s: i64,
    pub min_off_s: i64,
    pub comfort_min_c: f64,
    pub comfort_max_c: f64,
    pub updated_at: Option<String>,
}

impl Gateway {
    fn of(building_id: &str, (r, registered): (GatewayRegistration, bool)) -> Self {
        let a = r.accepts;
        Self {
            building_id: building_id.to_owned(),
            registered,
            accepts: Accepts {
                curve_offset: a.curve_offset,
                supply_setpoint: a.supply_setpoint,
                sg_ready: a.sg_ready,
                power_limit: a.power_limit,
            },
            min_on_s: r.min_on_s,
            min_off_s: r.min_off_s,
            comfort_min_c: r.comfort_min_c,
            comfort_max_c: r.comfort_max_c,
            updated_at: registered.then_some(r.updated_at),
        }
    }
}

/// What a gateway reports it is doing.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum GatewayMode {
    Following,
    Local,
    UserOverride,
    Fault,
}

/// SG Ready's operating states: 1 `BLOCKED`, 2 `NORMAL`, 3 `BOOST`, 4 `FORCED_ON`.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum SgReady {
    Blocked,
    Normal,
    Boost,
    ForcedOn,
}

/// What the house applied when it took the sample.
#[derive(Debug, Clone, Deserialize, Serialize, ToSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct Applied {
    #[serde(default)]
    pub instruction_id: Option<String>,
    #[serde(default)]
    #[schema(minimum = -3, maximum = 3)]
    pub curve_offset_steps: Option<i32>,
    #[serde(default)]
    pub supply_setpoint_c: Option<f64>,
    #[serde(default)]
    pub sg_ready: Option<SgReady>,
    #[serde(default)]
    pub power_limit_w: Option<f64>,
}

/// One telemetry sample.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Sample {
    #[schema(value_type = String, format = DateTime)]
    pub measured_at: DateTime<Utc>,
    /// °C, 0..40.
    #[schema(minimum = 0, maximum = 40)]
    pub indoor_c: f64,
    /// °C, 5..95.
    #[schema(minimum = 5, maximum = 95)]
    pub tank_c: f64,
    /// °C, −50..45.
    #[serde(default)]
    #[schema(minimum = -50, maximum = 45)]
    pub outdoor_c: Option<f64>,
    /// The heat pump's electric power at the instant, W (0..30000).
    #[schema(minimum = 0, maximum = 30000)]
    pub power_w: f64,
    pub mode: GatewayMode,
    #[serde(default, deserialize_with = "optional_object")]
    pub applied: Option<Applied>,
}

/// A batch of telemetry (1..1000 samples).
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Telemetry {
    pub samples: Vec<Sample>,
}

/// An instruction's status as its gateway reported it.
#[derive(Debug, Clone, Copy, Deserialize, Serialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum InstructionStatus {
    Accepted,
    Rejected,
    Started,
    Succeeded,
    Aborted,
}

/// One instruction: a 5-minute control step, in every form the device accepts.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Instruction {
    /// Stable for the step: `{building}-{YYYYMMDDTHHMMZ}`.
    pub id: String,
    #[schema(value_type = String, format = DateTime)]
    pub execution_time: DateTime<Utc>,
    pub duration_s: i64,
    /// Set when the device accepts curve offsets.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub curve_offset_steps: Option<i32>,
    /// Set when the device accepts a supply setpoint, °C.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub supply_setpoint_c: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sg_ready: Option<SgReady>,
    /// Set when the device accepts a power limit, W.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub power_limit_w: Option<f64>,
    /// The circulation pump's modulation the twin ran, 0..1.
    pub pump_modulation: f64,
    /// The heat pump's mean electric power the twin expects over the step, W.
    pub expected_power_w: f64,
    /// The indoor temperature the twin expects at the step's end, °C.
    pub expected_indoor_c: f64,
    /// The last status the gateway reported, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<InstructionStatus>,
}

/// The plan a gateway runs: the next steps' instructions and what to do when they run out.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Plan {
    pub building_id: String,
    #[schema(value_type = String, format = DateTime)]
    pub generated_at: DateTime<Utc>,
    /// The controller whose run the instructions are.
    pub controller: String,
    /// The order being delivered (none: the building's learned policy runs the day).
    pub order_id: Option<String>,
    /// The telemetry instant the twin was re-synchronised to.
    #[schema(value_type = Option<String>, format = DateTime)]
    pub resynced_to: Option<DateTime<Utc>>,
    /// After this instant the plan holds nothing: hand back to the local curve.
    #[schema(value_type = String, format = DateTime)]
    pub valid_until: DateTime<Utc>,
    /// Without a fresh plan for this long, hand back to the local curve, s.
    pub heartbeat_timeout_s: i64,
    /// `LOCAL_CURVE`: the house's own heating curve.
    pub on_expiry: String,
    pub instructions: Vec<Instruction>,
}

fn sg_ready_wire(s: domain::SgReady) -> SgReady {
    match s {
        domain::SgReady::Blocked => SgReady::Blocked,
        domain::SgReady::Normal => SgReady::Normal,
        domain::SgReady::Boost => SgReady::Boost,
        domain::SgReady::ForcedOn => SgReady::ForcedOn,
    }
}

fn sg_ready_domain(s: SgReady) -> domain::SgReady {
    match s {
        SgReady::Blocked => domain::SgReady::Blocked,
        SgReady::Normal => domain::SgReady::Normal,
        SgReady::Boost => domain::SgReady::Boost,
        SgReady::ForcedOn => domain::SgReady::ForcedOn,
    }
}

fn status_wire(s: domain::InstructionStatus) -> InstructionStatus {
    match s {
        domain::InstructionStatus::Accepted => InstructionStatus::Accepted,
        domain::InstructionStatus::Rejected => InstructionStatus::Rejected,
        domain::InstructionStatus::Started => InstructionStatus::Started,
        domain::InstructionStatus::Succeeded => InstructionStatus::Succeeded,
        domain::InstructionStatus::Aborted => InstructionStatus::Aborted,
    }
}

fn status_domain(s: InstructionStatus) -> domain::InstructionStatus {
    match s {
        InstructionStatus::Accepted => domain::InstructionStatus::Accepted,
        InstructionStatus::Rejected => domain::InstructionStatus::Rejected,
        InstructionStatus::Started => domain::InstructionStatus::Started,
        InstructionStatus::Succeeded => domain::InstructionStatus::Succeeded,
        InstructionStatus::Aborted => domain::InstructionStatus::Aborted,
    }
}

impl From<DispatchPlan> for Plan {
    fn from(p: DispatchPlan) -> Self {
        Self {
            building_id: p.building_id,
            generated_at: p.generated_at,
            controller: p.controller,
            order_id: p.order_id,
            resynced_to: p.resynced_to,
            valid_until: p.valid_until,
            heartbeat_timeout_s: p.heartbeat_timeout_s,
            on_expiry: p.on_expiry.to_owned(),
            instructions: p
                .instructions
                .into_iter()
                .map(|i| Instruction {
                    id: i.id,
                    execution_time: i.execution_time,
                    duration_s: i.duration_s,
                    curve_offset_steps: i.curve_offset_steps,
                    supply_setpoint_c: i.supply_setpoint_c,
                    sg_ready: i.sg_ready.map(sg_ready_wire),
                    power_limit_w: i.power_limit_w,
                    pump_modulation: i.pump_modulation,
                    expected_power_w: i.expected_power_w,
                    expected_indoor_c: i.expected_indoor_c,
                    status: i.status.map(status_wire),
                })
                .collect(),
        }
    }
}

fn sample_domain(s: Sample) -> TelemetrySample {
    TelemetrySample {
        measured_at: s.measured_at,
        indoor_c: s.indoor_c,
        tank_c: s.tank_c,
        outdoor_c: s.outdoor_c,
        power_w: s.power_w,
        mode: match s.mode {
            GatewayMode::Following => domain::GatewayMode::Following,
            GatewayMode::Local => domain::GatewayMode::Local,
            GatewayMode::UserOverride => domain::GatewayMode::UserOverride,
            GatewayMode::Fault => domain::GatewayMode::Fault,
        },
        applied: s.applied.map(|a| domain::Applied {
            instruction_id: a.instruction_id,
            curve_offset_steps: a.curve_offset_steps,
            supply_setpoint_c: a.supply_setpoint_c,
            sg_ready: a.sg_ready.map(sg_ready_domain),
            power_limit_w: a.power_limit_w,
        }),
    }
}

/// The plan as the answer: 200 with it, or 204 when there is nothing to instruct.
fn plan_response(plan: Option<DispatchPlan>, headers: HeaderMap) -> Response {
    match plan {
        Some(p) => (StatusCode::OK, headers, Json(Plan::from(p))).into_response(),
        None => (StatusCode::NO_CONTENT, headers).into_response(),
    }
}

/// Register what the building's gateway accepts (201), or replace the registration (200).
#[utoipa::path(put, path = "/v1/buildings/{id}/gateway", tag = "gateways", params(("id" = String, Path)),
    request_body = NewGateway,
    responses((status = 201, body = Gateway), (status = 200, body = Gateway),
              (status = 403, body = Problem, content_type = "application/problem+json"),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn put_gateway(
    State(state): State<AppState>,
    caller: GatewayCaller,
    Path(id): Path<String>,
    ValidJson(body): ValidJson<NewGateway>,
) -> Result<impl IntoResponse, AppError> {
    let a = body.accepts;
    let (registration, new) = state
        .services
        .register_gateway(
            caller.access(),
            &id,
            NewRegistration {
                accepts: ControlForms {
                    curve_offset: a.curve_offset,
                    supply_setpoint: a.supply_setpoint,
                    sg_ready: a.sg_ready,
                    power_limit: a.power_limit,
                },
                min_on_s: body.min_on_s,
                min_off_s: body.min_off_s,
                comfort_min_c: body.comfort_min_c,
                comfort_max_c: body.comfort_max_c,
            },
        )
        .await?;
    Ok((
        super::upserted(new),
        Json(Gateway::of(&id, (registration, true))),
    ))
}

/// What the building's gateway registered (before a registration: what plans assume, with
/// `registered` false).
#[utoipa::path(get, path = "/v1/buildings/{id}/gateway", tag = "gateways", params(("id" = String, Path)),
    responses((status = 200, body = Gateway),
              (status = 403, body = Problem, content_type = "application/problem+json"),
              (status = 404, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn get_gateway(
    State(state): State<AppState>,
    caller: GatewayCaller,
    Path(id): Path<String>,
) -> Result<Json<Gateway>, AppError> {
    let registration = state.services.gateway(caller.access(), &id).await?;
    Ok(Json(Gateway::of(&id, registration)))
}

const SAMPLES_NEW: HeaderName = HeaderName::from_static("heatflex-samples-new");
const SAMPLES_REPLACED: HeaderName = HeaderName::from_static("heatflex-samples-replaced");

/// Send telemetry and get the plan to run: 200 with it, or 204 when there is nothing to instruct
/// (the house runs its own curve). The samples are stored as state samples of the building's
/// history, a sample of a stored instant replacing it; the headers `Heatflex-Samples-New` and
/// `Heatflex-Samples-Replaced` count them. A bad sample stores none of the request.
#[utoipa::path(post, path = "/v1/buildings/{id}/telemetry", tag = "gateways", params(("id" = String, Path)),
    request_body = Telemetry,
    responses((status = 200, body = Plan), (status = 204, description = "nothing to instruct: run the house's own curve"),
              (status = 403, body = Problem, content_type = "application/problem+json"),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn post_telemetry(
    State(state): State<AppState>,
    caller: GatewayCaller,
    Path(id): Path<String>,
    ValidJson(body): ValidJson<Telemetry>,
) -> Result<Response, AppError> {
    let samples = body.samples.into_iter().map(sample_domain).collect();
    let answer = state
        .services
        .record_telemetry(caller.access(), &id, samples)
        .await?;
    let mut headers = HeaderMap::new();
    headers.insert(SAMPLES_NEW, HeaderValue::from(answer.stored.new));
    headers.insert(SAMPLES_REPLACED, HeaderValue::from(answer.stored.replaced));
    Ok(plan_response(answer.plan, headers))
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct DispatchQuery {
    /// Long-poll: when there is nothing to instruct, wait up to this long for a plan, s (0..60).
    #[param(minimum = 0, maximum = 60)]
    pub wait_s: Option<u64>,
}

/// The longest long-poll (s).
const MAX_WAIT_S: u64 = 60;

/// The plan to run now, for gateways that poll: 200 with it, or 204 when there is nothing to
/// instruct. With `wait_s`, a 204 waits up to that long for a plan to appear.
#[utoipa::path(get, path = "/v1/buildings/{id}/dispatch", tag = "gateways", params(("id" = String, Path), DispatchQuery),
    responses((status = 200, body = Plan), (status = 204, description = "nothing to instruct: run the house's own curve"),
              (status = 403, body = Problem, content_type = "application/problem+json"),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn get_dispatch(
    State(state): State<AppState>,
    caller: GatewayCaller,
    Path(id): Path<String>,
    ValidQuery(query): ValidQuery<DispatchQuery>,
) -> Result<Response, AppError> {
    let wait_s = query.wait_s.unwrap_or(0);
    if wait_s > MAX_WAIT_S {
        return Err(AppError::invalid(
            "wait_s",
            format!("`wait_s` is at most {MAX_WAIT_S} s"),
        ));
    }
    let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(wait_s);
    loop {
        let plan = state.services.dispatch_plan(caller.access(), &id).await?;
        if plan.is_some() || tokio::time::Instant::now() >= deadline {
            return Ok(plan_response(plan, HeaderMap::new()));
        }
        tokio::time::sleep(std::time::Duration::from_secs(1)).await;
    }
}

/// An instruction's status.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewInstructionStatus {
    pub status: InstructionStatus,
    /// Why, for `REJECTED` (required) and `ABORTED`; at most 500 characters.
    #[serde(default)]
    pub reason: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct InstructionStatusReport {
    pub instruction_id: String,
    pub status: InstructionStatus,
    /// The status it had before (none: the first report).
    pub previous: Option<InstructionStatus>,
}

/// Report an instruction's status: `ACCEPTED` or `REJECTED` (with a reason), then `STARTED`, then
/// `SUCCEEDED` or `ABORTED`; the same status again is a retry, a status that cannot follow the
/// stored one is 409.
#[utoipa::path(post, path = "/v1/buildings/{id}/instructions/{instruction_id}/status", tag = "gateways",
    params(("id" = String, Path), ("instruction_id" = String, Path)),
    request_body = NewInstructionStatus,
    responses((status = 200, body = InstructionStatusReport),
              (status = 403, body = Problem, content_type = "application/problem+json"),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 409, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id, instruction = %instruction_id))]
pub async fn post_instruction_status(
    State(state): State<AppState>,
    caller: GatewayCaller,
    Path((id, instruction_id)): Path<(String, String)>,
    ValidJson(body): ValidJson<NewInstructionStatus>,
) -> Result<Json<InstructionStatusReport>, AppError> {
    let previous = state
        .services
        .report_instruction_status(
            caller.access(),
            &id,
            &instruction_id,
            status_domain(body.status),
            body.reason,
        )
        .await?;
    Ok(Json(InstructionStatusReport {
        instruction_id,
        status: body.status,
        previous: previous.map(status_wire),
    }))
}

/// One ISP of an order's delivery (W; positive = consumption).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct DeliveryIsp {
    /// ISP number of the day (from 1).
    pub start: i64,
    /// Whether the FlexRequest asked for it (the others are pre-heating and rebound ISPs).
    pub requested: bool,
    /// The D-prognosis the offer refers to.
    pub baseline_w: f64,
    pub ordered_w: f64,
    /// Baseline plus ordered.
    pub target_w: f64,
    /// The houses' twins' expected mean power, re-synchronised to their latest telemetry.
    pub planned_w: f64,
    /// The houses' measured mean power (none until every house has telemetry in the ISP and the
    /// ISP is past).
    pub measured_w: Option<f64>,
    /// The part of measured − baseline in the ordered direction, at most the ordered power.
    pub delivered_w: Option<f64>,
}

/// Whether a house followed its instructions.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct HouseDelivery {
    pub building_id: String,
    pub followed: bool,
    pub reason: Option<String>,
    pub samples: usize,
}

/// What an order has delivered so far and what its plan projects.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Delivery {
    pub order_id: String,
    pub congestion_point: String,
    pub isps: Vec<DeliveryIsp>,
    pub houses: Vec<HouseDelivery>,
    /// Requested ISPs measured to deliver at least 80 % of the ordered power, as a share of all
    /// requested ISPs.
    pub isps_delivered_share: f64,
    /// The same with the plan standing in for ISPs not measured yet.
    pub projected_isps_delivered_share: f64,
    /// The option's last step is past.
    pub complete: bool,
}

/// What an order has delivered, per ISP and per house, and what its plan projects for the rest.
#[utoipa::path(get, path = "/v1/flex-orders/{id}/delivery", tag = "gateways", params(("id" = String, Path)),
    responses((status = 200, body = Delivery),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 409, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(order = %id))]
pub async fn get_delivery(
    State(state): State<AppState>,
    super::caller::Caller(owner): super::caller::Caller,
    Path(id): Path<String>,
) -> Result<Json<Delivery>, AppError> {
    Ok(Json(
        state.services.order_delivery(&owner, &id).await?.into(),
    ))
}

same_fields!(delivered::DeliveryIsp => DeliveryIsp {
    start, requested, baseline_w, ordered_w, target_w, planned_w, measured_w, delivered_w
});
same_fields!(delivered::HouseDelivery => HouseDelivery { building_id, followed, reason, samples });
same_fields!(delivered::OrderDelivery => Delivery {
    order_id, congestion_point, isps_delivered_share, projected_isps_delivered_share, complete;
    lists: isps, houses
});
