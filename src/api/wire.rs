//! Wire types of the JSON API (`/v1`), kept apart from the handlers. They generate the OpenAPI
//! document. Powers are W; in flexibility messages they are deviations from the baseline
//! (positive = more consumption), as in UFTP.

use std::collections::BTreeMap;

use chrono::{DateTime, FixedOffset, NaiveDate};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use crate::flex::offers::Tradeoffs;

fn one() -> i64 {
    1
}

/// A building to register.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewBuilding {
    pub name: String,
    /// UFTP EntityAddress of its congestion point, e.g. `ean.871685900012636543`.
    pub congestion_point: String,
    /// IANA time zone of its ISPs (default `Europe/Stockholm`).
    #[serde(default)]
    pub time_zone: Option<String>,
    /// Overrides of house parameters by name (see docs/model.md), checked against physical ranges.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Building {
    pub id: String,
    pub name: String,
    pub congestion_point: String,
    pub time_zone: String,
    /// Every house parameter the twin uses.
    pub parameters: BTreeMap<String, f64>,
    /// The parameters set at registration.
    pub overrides: BTreeMap<String, f64>,
    pub created_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct BuildingPage {
    pub items: Vec<Building>,
    pub total: i64,
    pub limit: i64,
    pub offset: i64,
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct Pagination {
    /// Page size, 1..100 (default 20).
    pub limit: Option<i64>,
    /// Items to skip (default 0).
    pub offset: Option<i64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct PolicyInfo {
    pub name: String,
    /// `rule-based` or `onnx`.
    pub kind: String,
    pub mode: String,
    /// Curriculum stage (0 for the rule-based benchmark).
    pub stage: u8,
    /// Whether it answers flexibility requests (stage 3).
    pub flexibility: bool,
}

/// One ISP of a D-prognosis or an offer: `duration` ISPs from number `start` (1-based).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Isp {
    pub start: i64,
    #[serde(default = "one")]
    pub duration: i64,
    /// W.
    pub power: i64,
}

/// Generate a D-prognosis (`policy`) or submit the aggregator's own (`isps`).
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewDPrognosis {
    /// The local day (YYYY-MM-DD) in the building's time zone.
    #[schema(value_type = String, format = Date)]
    pub period: NaiveDate,
    /// `PT15M`, `PT30M` or `PT60M`.
    pub isp_duration: String,
    /// Controller whose run without requests makes the prognosis (default `rbc`).
    #[serde(default)]
    pub policy: Option<String>,
    /// The aggregator's own prognosis, covering every ISP of the day.
    #[serde(default)]
    pub isps: Option<Vec<Isp>>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct DPrognosis {
    pub id: String,
    pub building_id: String,
    pub congestion_point: String,
    #[schema(value_type = String, format = Date)]
    pub period: NaiveDate,
    pub isp_duration: String,
    pub time_zone: String,
    /// `generated` or `aggregator`.
    pub source: String,
    pub policy: Option<String>,
    /// One entry per ISP (duration 1).
    pub isps: Vec<Isp>,
    pub created_at: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub enum Disposition {
    Requested,
    Available,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FlexRequestIsp {
    pub disposition: Disposition,
    /// W, deviation from the baseline.
    pub min_power: i64,
    pub max_power: i64,
    pub start: i64,
    #[serde(default = "one")]
    pub duration: i64,
}

/// The UFTP FlexRequest content plus heatflex's routing fields.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewFlexRequest {
    /// UUID, unique per sender.
    pub message_id: String,
    pub conversation_id: String,
    /// The DSO that sent it (default `dso`); message ids are unique per sender.
    #[serde(default)]
    pub sender_domain: Option<String>,
    #[schema(value_type = String, format = Date)]
    pub period: NaiveDate,
    pub isp_duration: String,
    pub time_zone: String,
    pub congestion_point: String,
    pub revision: i64,
    #[schema(value_type = String, format = DateTime)]
    pub expiration_date_time: DateTime<FixedOffset>,
    pub isps: Vec<FlexRequestIsp>,
    pub building_id: String,
    /// The D-prognosis the requested deviations refer to; generated when absent.
    #[serde(default)]
    pub d_prognosis_id: Option<String>,
    /// Flexibility policies to offer with (default: all of them).
    #[serde(default)]
    pub policies: Option<Vec<String>>,
}

/// The UFTP FlexRequestResponse.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct FlexRequestResponse {
    /// `Accepted` or `Rejected`.
    pub result: String,
    pub rejection_reason: Option<String>,
    pub flex_request_message_id: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct OfferOption {
    pub option_reference: String,
    pub policy: String,
    /// SEK, 4 decimals: the household's cost of providing the option.
    pub price: f64,
    pub min_activation_factor: f64,
    /// Offered power deviation per requested ISP (W).
    pub isps: Vec<Isp>,
    pub tradeoffs: Tradeoffs,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct FlexOffer {
    pub id: String,
    pub flex_request_id: String,
    pub flex_request_message_id: String,
    pub d_prognosis_id: String,
    pub building_id: String,
    pub congestion_point: String,
    #[schema(value_type = String, format = Date)]
    pub period: NaiveDate,
    pub isp_duration: String,
    pub time_zone: String,
    #[schema(value_type = String, format = DateTime)]
    pub expiration_date_time: DateTime<FixedOffset>,
    pub currency: String,
    pub options: Vec<OfferOption>,
}

/// The answer to a FlexRequest.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct FlexRequestAnswer {
    pub id: String,
    pub response: FlexRequestResponse,
    /// The D-prognosis used (generated or given); null when rejected.
    pub d_prognosis_id: Option<String>,
    /// Null when rejected.
    pub offer: Option<FlexOffer>,
}

/// A stored FlexRequest and what was answered.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct StoredFlexRequest {
    pub id: String,
    pub request: NewFlexRequest,
    pub answer: FlexRequestAnswer,
}

#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewFlexOrder {
    pub flex_offer_id: String,
    pub option_reference: String,
    pub order_reference: String,
    /// Share of the option ordered, at least its `min_activation_factor` (default 1).
    #[serde(default)]
    pub activation_factor: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct FlexOrder {
    pub id: String,
    pub flex_offer_id: String,
    pub option_reference: String,
    pub order_reference: String,
    pub policy: String,
    pub activation_factor: f64,
    /// SEK: the option's price times the activation factor.
    pub price: f64,
    pub currency: String,
    /// The offer's ISPs scaled by the activation factor (W).
    pub isps: Vec<Isp>,
    pub created_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Health {
    pub status: String,
    pub version: String,
    pub policies: usize,
}
