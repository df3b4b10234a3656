//! Wire types of the JSON API (`/v1`), kept apart from the handlers and from the domain's
//! records: this is the JSON API's format, and they generate its OpenAPI document. Conversions to
//! and from the domain are at the end. Powers are W; in flexibility messages they are deviations
//! from the baseline (positive = more consumption), as in UFTP.

use std::collections::BTreeMap;

use chrono::{DateTime, FixedOffset, NaiveDate};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use crate::domain::records as domain;

fn one() -> i64 {
    1
}

/// What providing an option costs the household, against the same policy's run without requests.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Tradeoffs {
    /// Change of the mean indoor temperature over the horizon (K).
    pub delta_mean_indoor_k: f64,
    /// Change of the average (signed) deviation from the 21 °C setpoint (K).
    pub delta_avg_setpoint_deviation_k: f64,
    /// Change of the mean absolute deviation from the 21 °C setpoint (K).
    pub delta_avg_abs_setpoint_deviation_k: f64,
    /// Lowest indoor temperature with the option, and without (°C).
    pub min_indoor_c: f64,
    pub baseline_min_indoor_c: f64,
    /// Change of the discomfort outside 20–22 °C (K·h).
    pub delta_discomfort_kh: f64,
    /// Change of the electric energy in the requested window (first to last requested ISP) (kWh).
    pub delta_energy_window_kwh: f64,
    /// Change of the electric energy over the whole horizon (day and rebound window) (kWh).
    pub delta_energy_horizon_kwh: f64,
    /// Change of the electricity cost (SEK) and of the CO₂ emissions (kg) over the horizon, with
    /// the heat still borrowed at its end valued (`end_state`).
    pub delta_cost_sek: f64,
    pub delta_co2_kg: f64,
    /// Requested ISPs, and those delivered inside the requested bounds.
    pub requested_isps: usize,
    pub delivered_isps: usize,
    pub delivered_share: f64,
    /// End of the simulated horizon (hours after the day's start): at least `rebound_s` after
    /// the last requested ISP, then on until the heat the option borrowed is back, at most
    /// `max_horizon_s` after it.
    pub horizon_hours: f64,
    /// Electric energy in the requested window with the option, and in the D-prognosis (kWh).
    pub window_energy_kwh: f64,
    pub prognosis_window_energy_kwh: f64,
    /// Flexibility delivered: |deviation| summed over the ISPs delivered inside the bounds (kWh).
    pub delivered_kwh: f64,
    /// Control steps (5 min) whose heating-curve offset the delivery guard changed.
    pub guard_interventions: usize,
    pub end_state: EndState,
}

/// The state an option leaves the house in at its horizon's end, against the same policy's run
/// without requests, and what restoring it takes. Temperatures and stored heat are averaged over
/// the horizon's last `prognosis_averaging_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct EndState {
    /// Indoor and tank temperature against the run without requests (K).
    pub delta_indoor_k: f64,
    pub delta_tank_k: f64,
    /// Heat stored in envelope and tank against it, C·ΔT_indoor + C_tank·ΔT_tank (kWh;
    /// negative: heat borrowed from the house).
    pub delta_stored_heat_kwh: f64,
    /// True when that was within the tolerance (the horizon ended there); false when the
    /// horizon reached its maximum first.
    pub settled: bool,
    /// The stored heat's difference at the horizon's last instant (kWh): what is valued, since
    /// it pairs with the electricity metered up to that instant.
    pub valued_heat_kwh: f64,
    /// The COP the heat is restored at: the run without requests' over the horizon.
    pub cop: f64,
    /// Electricity that restores the borrowed heat, −ΔQ / COP (kWh; negative: stored heat the
    /// household will not have to buy).
    pub restore_electricity_kwh: f64,
    /// That electricity at the mean price and CO₂ intensity of the 24 h after the horizon (SEK,
    /// kg): included in `delta_cost_sek`, `delta_co2_kg` and the price.
    pub restore_cost_sek: f64,
    pub restore_co2_kg: f64,
}

/// What an option changes after the period's end, which a FlexOffer for the day cannot carry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AfterPeriod {
    /// Net electric energy of the deviations from the period's end to the horizon's (kWh).
    pub energy_kwh: f64,
    /// The largest deviation there (W, signed; positive: more consumption).
    pub peak_w: i64,
    /// The end of the last ISP whose deviation exceeds the listing threshold.
    #[schema(value_type = String, format = DateTime)]
    pub ends_at: DateTime<FixedOffset>,
}

/// How an option keeps the request's Available bounds: `none`, by itself; `capped`, the delivery
/// guard capped (or, for a lower bound, raised) the heat pump's power in `shaped_isps`, which
/// spreads the recovery over more ISPs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Shaping {
    None,
    Capped,
}

/// How an option's price is made up (SEK): price = margin + max(0, household_cost +
/// borrowed_heat + comfort + co2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PriceComponents {
    /// The aggregator's margin on the delivered kWh.
    pub margin_sek: f64,
    /// The household's extra electricity cost over the horizon (negative: it saves).
    pub household_cost_sek: f64,
    /// The value of the heat still borrowed at the horizon's end (`end_state.restore_cost_sek`).
    pub borrowed_heat_sek: f64,
    /// The compensation for extra discomfort.
    pub comfort_sek: f64,
    /// The value of the extra CO₂.
    pub co2_sek: f64,
}

/// One building's part of a congestion point's option.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct OptionPart {
    pub building_id: String,
    /// The building's D-prognosis its deviations refer to.
    pub d_prognosis_id: String,
    /// SEK: the building's own price of its part.
    pub price: f64,
    /// The building's deviation per requested ISP (W).
    pub isps: Vec<Isp>,
    pub tradeoffs: Tradeoffs,
}

/// A building to register.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewBuilding {
    #[schema(min_length = 1, max_length = 200)]
    pub name: String,
    /// UFTP EntityAddress of its congestion point, e.g. `ean.871685900012636543`.
    #[schema(pattern = r"^(ean\.[0-9]{12,34}|ea1\.[0-9]{4}-[0-9]{2}\..+:.*)$")]
    pub congestion_point: String,
    /// IANA time zone of its ISPs (default `Europe/Stockholm`).
    #[serde(default)]
    pub time_zone: Option<String>,
    /// Day-ahead bidding zone of its household, `SE1`..`SE4` (default `SE3`): submitted prices
    /// and CO₂ of that zone apply to it.
    #[serde(default)]
    #[schema(pattern = "^SE[1-4]$")]
    pub bidding_zone: Option<String>,
    /// Overrides of house parameters by name (see docs/model.md), checked against physical ranges.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
    /// The weather location whose forecasts and observations its twin reads (default
    /// `stockholm-arlanda`; see `PUT /v1/weather-locations/{name}`).
    #[serde(default)]
    #[schema(pattern = "^[a-z0-9][a-z0-9-]{0,63}$")]
    pub weather_location: Option<String>,
    /// The controller that runs its heat pump: a flexibility policy (`GET /v1/policies`), `rbc`
    /// (its own heating curve) or the MPC (`mpc-energy`, `mpc`); default the first flexibility
    /// policy installed.
    #[serde(default)]
    pub policy: Option<String>,
    /// The comfort band the household accepts while delivering flexibility (°C, default 20–22).
    #[serde(default)]
    #[schema(minimum = 15, maximum = 26)]
    pub comfort_min_c: Option<f64>,
    #[serde(default)]
    #[schema(minimum = 15, maximum = 26)]
    pub comfort_max_c: Option<f64>,
    /// Its metering point's id, for UFTP Metering: 18 digits (a GSRN) ending in the GS1 check
    /// digit, unique within the account.
    #[serde(default)]
    #[schema(pattern = "^[0-9]{18}$")]
    pub ean: Option<String>,
}

/// A change of a building's policy, comfort band, weather location or metering point id (fields
/// left out keep their value).
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BuildingSettings {
    #[serde(default)]
    pub policy: Option<String>,
    #[serde(default)]
    #[schema(pattern = "^[a-z0-9][a-z0-9-]{0,63}$")]
    pub weather_location: Option<String>,
    #[serde(default)]
    #[schema(minimum = 15, maximum = 26)]
    pub comfort_min_c: Option<f64>,
    #[serde(default)]
    #[schema(minimum = 15, maximum = 26)]
    pub comfort_max_c: Option<f64>,
    /// Its metering point's id, for UFTP Metering: 18 digits (a GSRN) ending in the GS1 check
    /// digit, unique within the account.
    #[serde(default)]
    #[schema(pattern = "^[0-9]{18}$")]
    pub ean: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Building {
    pub id: String,
    pub name: String,
    pub congestion_point: String,
    pub time_zone: String,
    pub bidding_zone: String,
    /// The weather location its twin reads.
    pub weather_location: String,
    /// Every house parameter the twin uses.
    pub parameters: BTreeMap<String, f64>,
    /// The parameters set at registration.
    pub overrides: BTreeMap<String, f64>,
    /// The household's chosen controller: a flexibility policy, `rbc` or the MPC (null: the first
    /// flexibility policy installed).
    pub policy: Option<String>,
    /// The comfort band the delivery guard keeps (°C).
    pub comfort_min_c: f64,
    pub comfort_max_c: f64,
    /// Its metering point's id (a GSRN), if set.
    pub ean: Option<String>,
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
    #[param(minimum = 1, maximum = 100)]
    pub limit: Option<i64>,
    /// Items to skip (default 0).
    #[param(minimum = 0)]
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
    /// Controller whose run without requests makes the prognosis (default: the building's
    /// policy).
    #[serde(default)]
    pub policy: Option<String>,
    /// The aggregator's own prognosis, covering every ISP of the day.
    #[serde(default)]
    pub isps: Option<Vec<Isp>>,
}

/// A day to make a congestion point's D-prognoses for.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewPointPrognoses {
    /// The local day (YYYY-MM-DD) in the buildings' time zone.
    #[schema(value_type = String, format = Date)]
    pub period: NaiveDate,
    /// `PT15M`, `PT30M` or `PT60M`.
    pub isp_duration: String,
}

/// A congestion point's D-prognoses of a day: each building's, and their sum.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct PointPrognoses {
    pub congestion_point: String,
    /// The sum over the buildings (the building's own when there is one), which FlexRequests
    /// for the point then refer to.
    pub sum: DPrognosis,
    pub parts: Vec<DPrognosis>,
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
    /// For a generated prognosis: where its weather, prices and CO₂ came from.
    pub signals: Option<SignalSources>,
    /// For a generated prognosis: the state its twin started the day from (a measurement, or the
    /// simulated warm-up and why).
    pub twin_start: Option<String>,
    /// A congestion point's D-prognosis sums its buildings' D-prognoses: their ids (empty for a
    /// building's own; `building_id` is then the first of those buildings).
    pub parts: Vec<String>,
    pub created_at: String,
}

/// Where the outside signals of a simulated day came from: the typical-year weather of the same
/// month and day, and day-ahead prices and CO₂ intensities (submitted, or the reference year's of
/// the same ISO weekday and week).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct SignalSources {
    pub weather: String,
    pub price: String,
    pub co2: String,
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
    /// The building asked about; left out, every building of the account on `congestion_point`
    /// answers and the offer is their sum.
    #[serde(default)]
    pub building_id: Option<String>,
    /// The D-prognosis the requested deviations refer to; absent, the building's latest for the
    /// day (generated with its policy when there is none).
    #[serde(default)]
    pub d_prognosis_id: Option<String>,
    /// Flexibility policies to offer with (default: each building's own policy).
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
    /// SEK, 4 decimals: the aggregator's margin on the delivered kWh plus the household's
    /// compensation (see `price_components`).
    pub price: f64,
    pub min_activation_factor: f64,
    /// Offered power deviation (W) per ISP the option changes: every requested ISP, and every
    /// other ISP of the day from its first change on (its pre-heating, its recovery) whose
    /// deviation from the D-prognosis exceeds `listed_deviation_w` per building.
    pub isps: Vec<Isp>,
    pub tradeoffs: Tradeoffs,
    /// The share of the building's comfort band the delivery guard let this option use (1: all
    /// of it, down to its lower edge when holding the heat pump off); null: the policy without the
    /// guard.
    pub band_share: Option<f64>,
    /// Hours the delivery guard pre-heated house and tank before the first requested ISP (0:
    /// none): compressor and circulation pump at full while the house is below the band's upper
    /// edge (inside the request's Available bounds). Its ISPs are in `isps`.
    pub preheat_hours: f64,
    pub price_components: PriceComponents,
    /// On a congestion point with several buildings: each building's part (empty for one).
    pub parts: Vec<OptionPart>,
    /// What the house does per ISP with this option and without requests (what
    /// `/v1/flex-offers/{id}/plot.svg` draws); null on offers made before profiles were kept.
    pub profile: Option<OptionProfile>,
    /// What the option changes after the period's end (null: nothing above the threshold).
    pub after_period: Option<AfterPeriod>,
    pub shaping: Shaping,
    /// The Available ISPs in which the delivery guard shaped the power.
    pub shaped_isps: Vec<i64>,
}

/// Per ISP of the option's horizon, from the day's first ISP (the horizon runs past the last
/// requested ISP into the rebound window). On a congestion point: energies summed over its
/// buildings, temperatures and the comfort band their means.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct OptionProfile {
    /// Electric energy per ISP with the option (kWh).
    pub energy_kwh: Vec<f64>,
    /// Indoor temperature per ISP with the option (°C): the mean at the ends of its control steps.
    pub indoor_c: Vec<f64>,
    /// Electric energy per ISP of the same policy without requests (kWh).
    pub baseline_energy_kwh: Vec<f64>,
    /// Indoor temperature per ISP of the same policy without requests (°C).
    pub baseline_indoor_c: Vec<f64>,
    /// The household's comfort band (°C).
    pub comfort_min_c: f64,
    pub comfort_max_c: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct FlexOffer {
    pub id: String,
    pub flex_request_id: String,
    pub flex_request_message_id: String,
    pub d_prognosis_id: String,
    /// The building answering (the first of them on a congestion point).
    pub building_id: String,
    /// Every building whose twin answered: the options are their sums.
    pub buildings: Vec<String>,
    pub congestion_point: String,
    #[schema(value_type = String, format = Date)]
    pub period: NaiveDate,
    pub isp_duration: String,
    pub time_zone: String,
    #[schema(value_type = String, format = DateTime)]
    pub expiration_date_time: DateTime<FixedOffset>,
    pub currency: String,
    pub options: Vec<OfferOption>,
    /// Where the weather, prices and CO₂ of the options' runs came from.
    pub signals: Option<SignalSources>,
    /// The state the options' twins started the day from (a measurement, or the simulated
    /// warm-up and why).
    pub twin_start: Option<String>,
}

/// The answer to a FlexRequest.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct FlexRequestAnswer {
    pub id: String,
    pub response: FlexRequestResponse,
    /// The D-prognosis used (generated or given); null when rejected.
    pub d_prognosis_id: Option<String>,
    /// Null when rejected, or when no option delivers enough (see `no_offer_reason`).
    pub offer: Option<FlexOffer>,
    /// Why an accepted request has no offer.
    pub no_offer_reason: Option<String>,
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
    /// What the service's clock reads (a gateway or a house emulator follows it).
    #[schema(value_type = String, format = DateTime)]
    pub clock: chrono::DateTime<chrono::Utc>,
    /// Clock seconds per real second (1: real time).
    pub clock_speed: f64,
}

// --- conversions between this face's wire format and the domain -----------------------------

/// Same fields, same names: the JSON API shows the domain's records as they are. Fields after
/// `into:` are converted themselves, lists after `lists:` element by element.
macro_rules! same_fields {
    ($from:ty => $to:ty {
        $($field:ident),* $(,)?
        $(; into: $($conv:ident),* $(,)?)?
        $(; lists: $($list:ident),* $(,)?)?
        $(; options: $($opt:ident),* $(,)?)?
    }) => {
        impl From<$from> for $to {
            fn from(v: $from) -> Self {
                Self {
                    $($field: v.$field,)*
                    $($($conv: v.$conv.into(),)*)?
                    $($($list: all(v.$list),)*)?
                    $($($opt: v.$opt.map(Into::into),)*)?
                }
            }
        }
    };
}
pub(super) use same_fields;

same_fields!(domain::Building => Building {
    id, name, congestion_point, time_zone, bidding_zone, weather_location, parameters, overrides, policy,
    comfort_min_c, comfort_max_c, ean, created_at
});
same_fields!(domain::Isp => Isp { start, duration, power });
same_fields!(Isp => domain::Isp { start, duration, power });
same_fields!(domain::Tradeoffs => Tradeoffs {
    delta_mean_indoor_k, delta_avg_setpoint_deviation_k, delta_avg_abs_setpoint_deviation_k,
    min_indoor_c, baseline_min_indoor_c, delta_discomfort_kh, delta_energy_window_kwh,
    delta_energy_horizon_kwh, delta_cost_sek, delta_co2_kg, requested_isps, delivered_isps,
    delivered_share, horizon_hours, window_energy_kwh, prognosis_window_energy_kwh, delivered_kwh,
    guard_interventions;
    into: end_state
});
same_fields!(domain::EndState => EndState {
    delta_indoor_k, delta_tank_k, delta_stored_heat_kwh, settled, valued_heat_kwh, cop,
    restore_electricity_kwh,
    restore_cost_sek, restore_co2_kg
});
same_fields!(domain::AfterPeriod => AfterPeriod { energy_kwh, peak_w, ends_at });
same_fields!(domain::PriceComponents => PriceComponents {
    margin_sek, household_cost_sek, borrowed_heat_sek, comfort_sek, co2_sek
});

impl From<domain::Shaping> for Shaping {
    fn from(s: domain::Shaping) -> Self {
        match s {
            domain::Shaping::None => Self::None,
            domain::Shaping::Capped => Self::Capped,
        }
    }
}
same_fields!(domain::OptionPart => OptionPart {
    building_id, d_prognosis_id, price;
    into: tradeoffs;
    lists: isps
});
same_fields!(domain::FlexRequestResponse => FlexRequestResponse {
    result, rejection_reason, flex_request_message_id
});
same_fields!(FlexRequestIsp => domain::FlexRequestIsp {
    min_power, max_power, start, duration; into: disposition
});
same_fields!(domain::FlexRequestIsp => FlexRequestIsp {
    min_power, max_power, start, duration; into: disposition
});

impl From<Disposition> for domain::Disposition {
    fn from(d: Disposition) -> Self {
        match d {
            Disposition::Requested => Self::Requested,
            Disposition::Available => Self::Available,
        }
    }
}

impl From<domain::Disposition> for Disposition {
    fn from(d: domain::Disposition) -> Self {
        match d {
            domain::Disposition::Requested => Self::Requested,
            domain::Disposition::Available => Self::Available,
        }
    }
}

/// A list converted element by element.
pub(super) fn all<A, B: From<A>>(items: Vec<A>) -> Vec<B> {
    items.into_iter().map(B::from).collect()
}

same_fields!(domain::FlexOrder => FlexOrder {
    id, flex_offer_id, option_reference, order_reference, policy, activation_factor, price,
    currency, created_at;
    lists: isps
});
same_fields!(domain::OfferOption => OfferOption {
    option_reference, policy, price, min_activation_factor, band_share, preheat_hours,
    shaped_isps;
    into: tradeoffs, price_components, shaping;
    lists: isps, parts;
    options: profile, after_period
});
same_fields!(domain::OptionProfile => OptionProfile {
    energy_kwh, indoor_c, baseline_energy_kwh, baseline_indoor_c, comfort_min_c, comfort_max_c
});
same_fields!(domain::FlexOffer => FlexOffer {
    id, flex_request_id, flex_request_message_id, d_prognosis_id, building_id, buildings,
    congestion_point, period, isp_duration, time_zone, expiration_date_time, currency, twin_start;
    lists: options;
    options: signals
});
same_fields!(domain::SignalSources => SignalSources { weather, price, co2 });
same_fields!(domain::StoredFlexRequest => StoredFlexRequest { id; into: request, answer });
same_fields!(NewFlexRequest => domain::FlexRequest {
    message_id, conversation_id, sender_domain, period, isp_duration, time_zone,
    congestion_point, revision, expiration_date_time, building_id, d_prognosis_id, policies;
    lists: isps
});
same_fields!(domain::FlexRequest => NewFlexRequest {
    message_id, conversation_id, sender_domain, period, isp_duration, time_zone,
    congestion_point, revision, expiration_date_time, building_id, d_prognosis_id, policies;
    lists: isps
});

impl From<domain::DPrognosis> for DPrognosis {
    fn from(p: domain::DPrognosis) -> Self {
        Self {
            id: p.id,
            building_id: p.building_id,
            congestion_point: p.congestion_point,
            period: p.period,
            isp_duration: p.isp_duration,
            time_zone: p.time_zone,
            source: p.source.as_str().into(),
            policy: p.policy,
            isps: all(p.isps),
            signals: p.signals.map(Into::into),
            twin_start: p.twin_start,
            parts: p.parts,
            created_at: p.created_at,
        }
    }
}

impl From<domain::FlexRequestAnswer> for FlexRequestAnswer {
    fn from(a: domain::FlexRequestAnswer) -> Self {
        Self {
            id: a.id,
            response: a.response.into(),
            d_prognosis_id: a.d_prognosis_id,
            offer: a.offer.map(Into::into),
            no_offer_reason: a.no_offer_reason,
        }
    }
}

/// A participant heatflex trades with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, ToSchema)]
pub struct Participant {
    pub domain: String,
    /// `AGR`, `CRO` or `DSO`.
    pub role: String,
    /// Base64 Ed25519 public key (32 bytes).
    pub public_key: String,
    /// URL their messages are POSTed to.
    pub endpoint: String,
    /// For a DSO: the congestion points (UFTP EntityAddresses) it may send FlexRequests for.
    pub congestion_points: Vec<String>,
    /// For a DSO: its market's IANA time zone, in which its day-ahead D-Prognoses are made.
    pub time_zone: String,
    /// For a DSO: the ISP length of its day-ahead D-Prognoses.
    pub isp_duration: String,
    pub created_at: String,
    pub updated_at: String,
}

/// A UFTP message received or sent, with its delivery and answer.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct UftpMessage {
    pub seq: i64,
    /// `in` or `out`.
    pub direction: String,
    pub peer_domain: String,
    pub peer_role: String,
    pub message_type: String,
    pub message_id: String,
    pub conversation_id: String,
    /// The message this one answers or refers to.
    pub reference_message_id: Option<String>,
    /// heatflex's record: the D-prognosis, offer or order id.
    pub record_id: Option<String>,
    pub congestion_point: Option<String>,
    pub period: Option<String>,
    pub isp_duration: Option<String>,
    /// The inner payload exactly as signed.
    pub xml: String,
    /// in: `received`, `processed`; out: `pending`, `delivered`, `failed`.
    pub status: String,
    /// in: heatflex's answer; out: the peer's answer.
    pub result: Option<String>,
    pub rejection_reason: Option<String>,
    pub attempts: i64,
    pub next_attempt_at: Option<String>,
    pub last_error: Option<String>,
    pub created_at: String,
    pub delivered_at: Option<String>,
}

same_fields!(crate::domain::uftp_log::Participant => Participant {
    domain, role, public_key, endpoint, congestion_points, time_zone, isp_duration, created_at,
    updated_at
});
same_fields!(crate::domain::uftp_log::UftpMessage => UftpMessage {
    seq, direction, peer_domain, peer_role, message_type, message_id, conversation_id,
    reference_message_id, record_id, congestion_point, period, isp_duration, xml, status, result,
    rejection_reason, attempts, next_attempt_at, last_error, created_at, delivered_at
});
