//! Settlement: an order's settlement from the history (`/v1/flex-orders/{id}/settlement`), a
//! month's statement as JSON or CSV (`/v1/settlements`), and a DSO's settlement contract
//! (`/v1/participants/{role}/{domain}/settlement-contract`, operators only, as the registry).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::caller::{Caller, Operator};
use crate::domain::settlement as domain;
use crate::http::extract::{ValidJson, ValidQuery};
use crate::http::problem::{AppError, Problem};
use crate::service::settlements as service;

type Result<T> = std::result::Result<T, AppError>;

/// Which meter orders are settled on: `heat_pump`, its sub-meter (the only boundary heatflex's
/// twin and history count).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum MeterBoundary {
    #[default]
    HeatPump,
}

/// `lump_sum`: the order's price, paid when the delivered energy share reaches the threshold;
/// `per_delivered`: a fee per delivered MWh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum PriceMode {
    #[default]
    LumpSum,
    PerDelivered,
}

fn default_threshold() -> f64 {
    domain::Contract::default().delivery_threshold
}

/// A DSO's settlement contract. Fields left out take their defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SettlementContract {
    #[serde(default)]
    pub meter_boundary: MeterBoundary,
    #[serde(default)]
    pub price_mode: PriceMode,
    /// `lump_sum`: the delivered energy share at which the price is paid (default 0.8, as
    /// NODES/sthlmflex; SWITCH uses 0.75).
    #[serde(default = "default_threshold")]
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub delivery_threshold: f64,
    /// `per_delivered`: the fee per MWh delivered, in the order's currency.
    #[serde(default)]
    #[schema(minimum = 0.0, maximum = 10000000.0)]
    pub fee_per_mwh: f64,
    /// The penalty per MWh of deficiency (0: none).
    #[serde(default)]
    #[schema(minimum = 0.0, maximum = 10000000.0)]
    pub penalty_per_mwh: f64,
    /// A FlexSettlement's power agrees with heatflex's within the larger of this share of the
    /// ISP's ordered power (default 0.05) …
    #[serde(default = "default_tolerance_share")]
    #[schema(minimum = 0.0, maximum = 1.0)]
    pub tolerance_share: f64,
    /// … and this many watts (default 50).
    #[serde(default = "default_tolerance_floor_w")]
    #[schema(minimum = 0.0, maximum = 1000000.0)]
    pub tolerance_floor_w: f64,
    /// The DSO's programme asks for a UFTP Metering message per connection (a building with an
    /// `ean` on one of the DSO's congestion points) and day, sent once the day is metered and
    /// again as a new revision after a correction (default false).
    #[serde(default)]
    pub metering_messages: bool,
    /// The ISP length of the Metering messages in minutes: 15, 30 or 60 (default 15).
    #[serde(default = "default_metering_isp_minutes")]
    #[schema(minimum = 15, maximum = 60)]
    pub metering_isp_minutes: u32,
}

fn default_metering_isp_minutes() -> u32 {
    domain::Contract::default().metering_isp_minutes
}

fn default_tolerance_share() -> f64 {
    domain::Contract::default().tolerance_share
}

fn default_tolerance_floor_w() -> f64 {
    domain::Contract::default().tolerance_floor_w
}

impl From<SettlementContract> for domain::Contract {
    fn from(c: SettlementContract) -> Self {
        Self {
            meter_boundary: match c.meter_boundary {
                MeterBoundary::HeatPump => domain::MeterBoundary::HeatPump,
            },
            price_mode: match c.price_mode {
                PriceMode::LumpSum => domain::PriceMode::LumpSum,
                PriceMode::PerDelivered => domain::PriceMode::PerDelivered,
            },
            delivery_threshold: c.delivery_threshold,
            fee_per_mwh: c.fee_per_mwh,
            penalty_per_mwh: c.penalty_per_mwh,
            tolerance_share: c.tolerance_share,
            tolerance_floor_w: c.tolerance_floor_w,
            metering_messages: c.metering_messages,
            metering_isp_minutes: c.metering_isp_minutes,
        }
    }
}

impl From<domain::Contract> for SettlementContract {
    fn from(c: domain::Contract) -> Self {
        Self {
            meter_boundary: match c.meter_boundary {
                domain::MeterBoundary::HeatPump => MeterBoundary::HeatPump,
            },
            price_mode: match c.price_mode {
                domain::PriceMode::LumpSum => PriceMode::LumpSum,
                domain::PriceMode::PerDelivered => PriceMode::PerDelivered,
            },
            delivery_threshold: c.delivery_threshold,
            fee_per_mwh: c.fee_per_mwh,
            penalty_per_mwh: c.penalty_per_mwh,
            tolerance_share: c.tolerance_share,
            tolerance_floor_w: c.tolerance_floor_w,
            metering_messages: c.metering_messages,
            metering_isp_minutes: c.metering_isp_minutes,
        }
    }
}

/// Where an ISP's actual power came from: `meter` (intervals that tile it) or `telemetry` (a
/// gateway sample for each control step).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ActualSource {
    Meter,
    Telemetry,
}

/// One settled ISP (W; positive = consumption, as UFTP).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SettlementIsp {
    /// ISP number of the day (from 1).
    pub start: i64,
    /// B: the D-prognosis the order's offer refers to, as it was when the order was made.
    pub baseline_w: f64,
    /// F: the ordered power (scaled by the activation factor).
    pub ordered_w: f64,
    /// A: the buildings' average power in the ISP from their history (none: not covered).
    pub actual_w: Option<f64>,
    /// The part of A − B in the direction of F, at most |F| (0 where not covered).
    pub delivered_w: f64,
    /// How far A exceeds B + F in the congesting direction (0 where not covered).
    pub deficiency_w: f64,
    pub source: Option<ActualSource>,
}

/// An order's totals (energies in kWh, money in the order's currency).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SettlementTotals {
    pub ordered_kwh: f64,
    pub delivered_kwh: f64,
    /// Delivered over ordered energy.
    pub delivered_energy_share: f64,
    pub deficiency_kwh: f64,
    pub price: f64,
    pub penalty: f64,
    /// Price − penalty.
    pub net: f64,
    /// The share of the order's ISPs the history covers.
    pub coverage: f64,
    /// Every ISP is past and covered: the figures move only if the history is corrected.
    pub complete: bool,
}

/// One ISP's shortfall against the frozen target, explained (W, in the ordered direction:
/// positive is less of the ordered move than agreed).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ExplainedIsp {
    pub start: i64,
    /// E: the building's controller re-run over the day from the measured state on the
    /// observed weather.
    pub ex_post_baseline_w: f64,
    /// s·(B + F − A), s the sign of F.
    pub shortfall_w: f64,
    /// s·(B − E): the frozen baseline's forecast error (frozen minus ex-post).
    pub forecast_error_w: f64,
    /// s·(E + F − A): the ordered move the house did not make from where it would have been.
    pub non_delivery_w: f64,
}

/// What a building's ex-post baseline was run on.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ExPostInputs {
    pub building_id: String,
    pub policy: String,
    pub weather: String,
    pub start_state: String,
}

/// The frozen-baseline shortfall split into forecast error and non-delivery, for explanation
/// (price and penalty use the frozen baseline alone). kWh over the covered ordered ISPs.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Explanation {
    pub shortfall_kwh: f64,
    pub forecast_error_kwh: f64,
    pub non_delivery_kwh: f64,
    pub frozen_baseline_kwh: f64,
    pub ex_post_baseline_kwh: f64,
    pub isps: Vec<ExplainedIsp>,
    pub inputs: Vec<ExPostInputs>,
}

impl From<service::Explanation> for Explanation {
    fn from(x: service::Explanation) -> Self {
        let kwh = domain::four_decimals;
        Self {
            shortfall_kwh: kwh(x.shortfall_kwh),
            forecast_error_kwh: kwh(x.forecast_error_kwh),
            non_delivery_kwh: kwh(x.non_delivery_kwh),
            frozen_baseline_kwh: kwh(x.frozen_baseline_kwh),
            ex_post_baseline_kwh: kwh(x.ex_post_baseline_kwh),
            isps: x
                .isps
                .iter()
                .map(|i| ExplainedIsp {
                    start: i.start,
                    ex_post_baseline_w: i.ex_post_baseline_w.round(),
                    shortfall_w: i.shortfall_w.round(),
                    forecast_error_w: i.forecast_error_w.round(),
                    non_delivery_w: i.non_delivery_w.round(),
                })
                .collect(),
            inputs: x
                .inputs
                .into_iter()
                .map(|i| ExPostInputs {
                    building_id: i.building_id,
                    policy: i.policy,
                    weather: i.weather,
                    start_state: i.start_state,
                })
                .collect(),
        }
    }
}

/// An order settled from its buildings' history as it stands (recomputed on every read).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct OrderSettlement {
    pub order_id: String,
    pub order_reference: String,
    pub flex_offer_id: String,
    /// The baseline's D-prognosis.
    pub d_prognosis_id: String,
    pub congestion_point: String,
    /// The local day (UFTP Period).
    #[schema(value_type = String, format = Date)]
    pub period: String,
    pub isp_duration: String,
    pub currency: String,
    /// The DSO whose contract applies (none: the default contract).
    pub dso: Option<String>,
    pub contract: SettlementContract,
    pub buildings: Vec<String>,
    pub isps: Vec<SettlementIsp>,
    pub totals: SettlementTotals,
    /// Once the order's day is over: the shortfall split into the frozen baseline's forecast
    /// error and non-delivery (null before, and in statements).
    pub explanation: Option<Explanation>,
}

impl From<service::OrderSettlement> for OrderSettlement {
    fn from(s: service::OrderSettlement) -> Self {
        let t = &s.totals;
        let kwh = domain::four_decimals;
        Self {
            totals: SettlementTotals {
                ordered_kwh: kwh(t.ordered_kwh),
                delivered_kwh: kwh(t.delivered_kwh),
                delivered_energy_share: kwh(t.delivered_energy_share),
                deficiency_kwh: kwh(t.deficiency_kwh),
                price: t.price,
                penalty: t.penalty,
                net: t.net,
                coverage: kwh(t.coverage),
                complete: s.complete,
            },
            isps: s
                .isps
                .iter()
                .map(|i| {
                    let w = i.settled.in_whole_watts();
                    SettlementIsp {
                        start: w.start,
                        baseline_w: w.baseline_w,
                        ordered_w: w.ordered_w,
                        actual_w: w.actual_w,
                        delivered_w: w.delivered_w,
                        deficiency_w: w.deficiency_w,
                        source: i.source.map(|s| match s {
                            domain::ActualSource::Meter => ActualSource::Meter,
                            domain::ActualSource::Telemetry => ActualSource::Telemetry,
                        }),
                    }
                })
                .collect(),
            order_id: s.order_id,
            order_reference: s.order_reference,
            flex_offer_id: s.flex_offer_id,
            d_prognosis_id: s.d_prognosis_id,
            congestion_point: s.congestion_point,
            period: s.period.to_string(),
            isp_duration: s.isp_duration,
            currency: s.currency,
            dso: s.dso,
            contract: s.contract.into(),
            buildings: s.buildings,
            explanation: s.explanation.map(Into::into),
        }
    }
}

/// An order's settlement, per ISP and in total, from its buildings' history as it stands:
/// baseline (the frozen D-prognosis), ordered, actual, delivered and deficiency, and the price,
/// penalty and net under the DSO's contract.
#[utoipa::path(get, path = "/v1/flex-orders/{id}/settlement", tag = "settlement", params(("id" = String, Path)),
    responses((status = 200, body = OrderSettlement),
              (status = 404, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(order = %id))]
pub async fn get_settlement(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<OrderSettlement>> {
    Ok(Json(
        state.services.order_settlement(&owner, &id).await?.into(),
    ))
}

/// `json` (default) or `csv`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, ToSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum StatementFormat {
    #[default]
    Json,
    Csv,
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct StatementQuery {
    /// The month, `YYYY-MM`: the orders of its local days (each order's UFTP Period, a date in
    /// the DSO's time zone).
    #[param(pattern = r"^[0-9]{4}-(0[1-9]|1[0-2])$")]
    pub month: String,
    /// `json` (default) or `csv` (one line per order).
    #[param(inline)]
    pub format: Option<StatementFormat>,
}

/// One order of a month's statement.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct StatementLine {
    pub order_id: String,
    pub order_reference: String,
    pub congestion_point: String,
    #[schema(value_type = String, format = Date)]
    pub period: String,
    pub dso: Option<String>,
    pub currency: String,
    pub price_mode: PriceMode,
    pub totals: SettlementTotals,
}

/// A currency's sums over a statement.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct StatementTotal {
    pub currency: String,
    pub orders: usize,
    pub price: f64,
    pub penalty: f64,
    pub net: f64,
}

/// A month's settlements.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Statement {
    pub month: String,
    pub orders: Vec<StatementLine>,
    pub totals: Vec<StatementTotal>,
}

impl From<service::Statement> for Statement {
    fn from(s: service::Statement) -> Self {
        let orders: Vec<StatementLine> = s
            .orders
            .into_iter()
            .map(|o| {
                let o = OrderSettlement::from(o);
                StatementLine {
                    order_id: o.order_id,
                    order_reference: o.order_reference,
                    congestion_point: o.congestion_point,
                    period: o.period,
                    dso: o.dso,
                    currency: o.currency,
                    price_mode: o.contract.price_mode,
                    totals: o.totals,
                }
            })
            .collect();
        let mut totals: Vec<StatementTotal> = Vec::new();
        for o in &orders {
            let at = match totals.iter().position(|t| t.currency == o.currency) {
                Some(at) => at,
                None => {
                    totals.push(StatementTotal {
                        currency: o.currency.clone(),
                        orders: 0,
                        price: 0.0,
                        penalty: 0.0,
                        net: 0.0,
                    });
                    totals.len() - 1
                }
            };
            let t = &mut totals[at];
            t.orders += 1;
            t.price += o.totals.price;
            t.penalty += o.totals.penalty;
            t.net += o.totals.net;
        }
        for t in &mut totals {
            let money = domain::four_decimals;
            (t.price, t.penalty, t.net) = (money(t.price), money(t.penalty), money(t.net));
        }
        Self {
            month: s.month,
            orders,
            totals,
        }
    }
}

/// The statement as CSV: a header, then one line per order.
fn statement_csv(s: &Statement) -> std::result::Result<String, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "order_id",
        "order_reference",
        "congestion_point",
        "period",
        "dso",
        "currency",
        "price_mode",
        "ordered_kwh",
        "delivered_kwh",
        "delivered_energy_share",
        "deficiency_kwh",
        "price",
        "penalty",
        "net",
        "coverage",
        "complete",
    ])?;
    for o in &s.orders {
        let t = &o.totals;
        let mode = match o.price_mode {
            PriceMode::LumpSum => "lump_sum",
            PriceMode::PerDelivered => "per_delivered",
        };
        w.write_record([
            o.order_id.clone(),
            o.order_reference.clone(),
            o.congestion_point.clone(),
            o.period.clone(),
            o.dso.clone().unwrap_or_default(),
            o.currency.clone(),
            mode.to_owned(),
            t.ordered_kwh.to_string(),
            t.delivered_kwh.to_string(),
            t.delivered_energy_share.to_string(),
            t.deficiency_kwh.to_string(),
            t.price.to_string(),
            t.penalty.to_string(),
            t.net.to_string(),
            t.coverage.to_string(),
            t.complete.to_string(),
        ])?;
    }
    let bytes = w.into_inner().map_err(|e| e.into_error())?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// A month's settlements: every order of the month's local days, settled from the history as it
/// stands, with sums per currency; `format=csv` for one line per order.
#[utoipa::path(get, path = "/v1/settlements", tag = "settlement", params(StatementQuery),
    responses((status = 200, description = "JSON, or CSV with format=csv",
               content((Statement = "application/json"), (String = "text/csv"))),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(month = %query.0.month))]
pub async fn get_statement(
    State(state): State<AppState>,
    Caller(owner): Caller,
    query: ValidQuery<StatementQuery>,
) -> Result<Response> {
    let ValidQuery(query) = query;
    let statement = Statement::from(state.services.statement(&owner, &query.month).await?);
    Ok(match query.format.unwrap_or_default() {
        StatementFormat::Json => Json(statement).into_response(),
        StatementFormat::Csv => {
            let text = statement_csv(&statement).map_err(AppError::internal)?;
            ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], text).into_response()
        }
    })
}

/// Set a DSO's settlement contract: the meter boundary, the price mode and threshold or fee, and
/// the penalty. Its orders are settled under it from then on (a settlement is recomputed on
/// every read).
#[utoipa::path(put, path = "/v1/participants/{role}/{domain}/settlement-contract", tag = "settlement",
    params(("role" = String, Path, description = "DSO", pattern = "^(AGR|CRO|DSO)$"), ("domain" = String, Path)),
    request_body = SettlementContract,
    responses((status = 200, body = SettlementContract),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(%role, %domain))]
pub async fn put_contract(
    State(state): State<AppState>,
    _operator: Operator,
    Path((role, domain)): Path<(String, String)>,
    ValidJson(body): ValidJson<SettlementContract>,
) -> Result<Json<SettlementContract>> {
    let contract = state
        .services
        .put_settlement_contract(&domain, &role, body.into())
        .await?;
    Ok(Json(contract.into()))
}

/// A DSO's settlement contract (the defaults until one is set).
#[utoipa::path(get, path = "/v1/participants/{role}/{domain}/settlement-contract", tag = "settlement",
    params(("role" = String, Path), ("domain" = String, Path)),
    responses((status = 200, body = SettlementContract),
              (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_contract(
    State(state): State<AppState>,
    _operator: Operator,
    Path((role, domain)): Path<(String, String)>,
) -> Result<Json<SettlementContract>> {
    Ok(Json(
        state
            .services
            .settlement_contract(&domain, &role)
            .await?
            .into(),
    ))
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct MonthQuery {
    /// The month, `YYYY-MM`, of the local days.
    #[param(pattern = r"^[0-9]{4}-(0[1-9]|1[0-2])$")]
    pub month: String,
}

/// One revision of a UFTP Metering message heatflex sent for a building's day.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct MeteringRevision {
    pub dso: String,
    /// The metering point's id (the message's `EAN` is `E` and these digits).
    pub ean: String,
    /// The local day (UFTP Period).
    #[schema(value_type = String, format = Date)]
    pub period: String,
    pub revision: i64,
    pub message_id: String,
    /// When it was queued, on the service's clock.
    pub queued_at: String,
    /// The DSO's MeteringResponse (`Accepted` or `Rejected`); none until it answered.
    pub result: Option<String>,
    pub rejection_reason: Option<String>,
}

/// The Metering messages sent for a building's days of a month, every revision (a new one
/// after each correction of a day's meter data), with the DSOs' answers.
#[utoipa::path(get, path = "/v1/buildings/{id}/metering", tag = "settlement",
    params(("id" = String, Path), MonthQuery),
    responses((status = 200, body = Vec<MeteringRevision>),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn get_metering(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    ValidQuery(query): ValidQuery<MonthQuery>,
) -> Result<Json<Vec<MeteringRevision>>> {
    let (from, next) = service::month_days(&query.month)?;
    let last = next.pred_opt().unwrap_or(next);
    let sent = state
        .services
        .meterings_sent(&owner, &id, (from, last))
        .await?;
    Ok(Json(
        sent.into_iter()
            .map(|s| MeteringRevision {
                dso: s.dso_domain,
                ean: s.ean,
                period: s.period,
                revision: s.revision,
                message_id: s.message_id,
                queued_at: s.created_at,
                result: s.result,
                rejection_reason: s.rejection_reason,
            })
            .collect(),
    ))
}
