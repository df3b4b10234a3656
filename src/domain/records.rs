//! The records heatflex keeps: buildings, D-prognoses, FlexRequests with their answers, offers and
//! orders. The service makes them, the store keeps them, each face renders them in its own wire
//! format. Powers are W; in flexibility records they are deviations from the baseline (positive =
//! more consumption), as in UFTP.

use std::collections::BTreeMap;

use chrono::{DateTime, FixedOffset, NaiveDate};
use serde::{Deserialize, Serialize};

fn one() -> i64 {
    1
}

fn default_weather_location() -> String {
    super::weather::SHIPPED_LOCATION.to_owned()
}

fn default_zone() -> String {
    super::signals::DEFAULT_BIDDING_ZONE.to_owned()
}

fn comfort_min() -> f64 {
    DEFAULT_COMFORT_BAND_C.0
}

fn comfort_max() -> f64 {
    DEFAULT_COMFORT_BAND_C.1
}

/// The comfort band of a building registered without one (°C): the study's 20–22 °C band around
/// its 21 °C setpoint (SPEC §4).
pub const DEFAULT_COMFORT_BAND_C: (f64, f64) = (20.0, 22.0);

/// A house heatflex keeps a twin of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Building {
    pub id: String,
    pub name: String,
    pub congestion_point: String,
    pub time_zone: String,
    /// The day-ahead bidding zone its household buys in (`SE1`..`SE4`).
    #[serde(default = "default_zone")]
    pub bidding_zone: String,
    /// The weather location its twin reads forecasts and observations of
    /// (`domain::weather`).
    #[serde(default = "default_weather_location")]
    pub weather_location: String,
    /// Every house parameter the twin uses.
    pub parameters: BTreeMap<String, f64>,
    /// The parameters set at registration.
    pub overrides: BTreeMap<String, f64>,
    /// The household's chosen policy (`None`: the service's default flexibility policy).
    #[serde(default)]
    pub policy: Option<String>,
    /// The indoor temperatures the household accepts while delivering flexibility (°C).
    #[serde(default = "comfort_min")]
    pub comfort_min_c: f64,
    #[serde(default = "comfort_max")]
    pub comfort_max_c: f64,
    /// Its metering point's id (an 18-digit GSRN, [`super::metering::Gsrn`]), for UFTP Metering.
    #[serde(default)]
    pub ean: Option<String>,
    pub created_at: String,
}

impl Building {
    /// The house parameters of the twin.
    pub fn house(&self) -> Result<heatflex_house::HouseParams, heatflex_house::ParamError> {
        let mut p = heatflex_house::HouseParams::default();
        for (k, v) in &self.parameters {
            p.set(k, *v)?;
        }
        Ok(p)
    }
}

/// `duration` ISPs from number `start` (1-based) at one power.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Isp {
    pub start: i64,
    #[serde(default = "one")]
    pub duration: i64,
    /// W.
    pub power: i64,
}

/// Where a D-prognosis came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PrognosisSource {
    /// A controller's run without requests on the twin.
    Generated,
    /// The aggregator's own.
    Aggregator,
}

impl PrognosisSource {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Generated => "generated",
            Self::Aggregator => "aggregator",
        }
    }
}

/// Where the outside signals of a simulated day came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SignalSources {
    pub weather: String,
    pub price: String,
    pub co2: String,
}

/// The baseline demand of a building (or of a congestion point's buildings) per ISP of a day.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DPrognosis {
    pub id: String,
    pub building_id: String,
    pub congestion_point: String,
    pub period: NaiveDate,
    pub isp_duration: String,
    pub time_zone: String,
    pub source: PrognosisSource,
    pub policy: Option<String>,
    /// One entry per ISP (duration 1).
    pub isps: Vec<Isp>,
    /// For a generated prognosis: where its weather, prices and CO₂ came from.
    #[serde(default)]
    pub signals: Option<SignalSources>,
    /// For a generated prognosis: the state its twin started the day from.
    #[serde(default)]
    pub twin_start: Option<String>,
    /// A congestion point's D-prognosis sums its buildings' D-prognoses: their ids (empty for a
    /// building's own; `building_id` is then the first of those buildings).
    #[serde(default)]
    pub parts: Vec<String>,
    pub created_at: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Disposition {
    Requested,
    Available,
}

/// One ISP range of a FlexRequest with its bounds (W, deviation from the baseline).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlexRequestIsp {
    pub disposition: Disposition,
    pub min_power: i64,
    pub max_power: i64,
    pub start: i64,
    #[serde(default = "one")]
    pub duration: i64,
}

/// A FlexRequest as received (from the JSON API or a UFTP DSO), with heatflex's routing fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlexRequest {
    pub message_id: String,
    pub conversation_id: String,
    #[serde(default)]
    pub sender_domain: Option<String>,
    pub period: NaiveDate,
    pub isp_duration: String,
    pub time_zone: String,
    pub congestion_point: String,
    pub revision: i64,
    pub expiration_date_time: DateTime<FixedOffset>,
    pub isps: Vec<FlexRequestIsp>,
    /// The building asked about; `None`: every building of the account on the congestion point.
    #[serde(default)]
    pub building_id: Option<String>,
    #[serde(default)]
    pub d_prognosis_id: Option<String>,
    #[serde(default)]
    pub policies: Option<Vec<String>>,
}

/// What providing an option costs the household, against the same policy's run without requests.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Tradeoffs {
    pub delta_mean_indoor_k: f64,
    pub delta_avg_setpoint_deviation_k: f64,
    pub delta_avg_abs_setpoint_deviation_k: f64,
    pub min_indoor_c: f64,
    pub baseline_min_indoor_c: f64,
    pub delta_discomfort_kh: f64,
    pub delta_energy_window_kwh: f64,
    pub delta_energy_horizon_kwh: f64,
    pub delta_cost_sek: f64,
    pub delta_co2_kg: f64,
    pub requested_isps: usize,
    pub delivered_isps: usize,
    pub delivered_share: f64,
    pub horizon_hours: f64,
    /// Electric energy in the requested window with the option, and in the D-prognosis (kWh).
    #[serde(default)]
    pub window_energy_kwh: f64,
    #[serde(default)]
    pub prognosis_window_energy_kwh: f64,
    /// Flexibility delivered: |deviation| summed over the ISPs delivered inside the bounds (kWh).
    #[serde(default)]
    pub delivered_kwh: f64,
    /// Control steps whose action the delivery guard changed.
    #[serde(default)]
    pub guard_interventions: usize,
    /// Where the horizon ends against the run without requests, and the value of the heat still
    /// borrowed there (already in `delta_cost_sek` and `delta_co2_kg`).
    #[serde(default)]
    pub end_state: EndState,
}

/// The state an option leaves the house in at its horizon's end, against the same policy's run
/// without requests, and what restoring it takes. Temperatures and stored heat are averaged over
/// the horizon's last `prognosis_averaging_s` (a cycling compressor keeps two runs' instantaneous
/// tank temperatures out of phase).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EndState {
    pub delta_indoor_k: f64,
    pub delta_tank_k: f64,
    /// C·ΔT_indoor + C_tank·ΔT_tank (kWh of heat; negative: heat borrowed from the house).
    pub delta_stored_heat_kwh: f64,
    /// Whether the difference had fallen within the tolerance (the horizon ended there), or the
    /// horizon reached its maximum first.
    pub settled: bool,
    /// The stored heat's difference at the horizon's last instant (kWh): what is valued, since it
    /// pairs with the electricity metered up to that instant (a tank charged just before the end
    /// has cost electricity its heat returns).
    #[serde(default)]
    pub valued_heat_kwh: f64,
    /// The COP the heat is restored at: the run without requests' over the horizon.
    pub cop: f64,
    /// Electricity the household spends restoring the borrowed heat, −ΔQ / COP (kWh; negative:
    /// stored heat it will not have to buy).
    pub restore_electricity_kwh: f64,
    /// That electricity at the mean price and CO₂ intensity of the 24 h after the horizon.
    pub restore_cost_sek: f64,
    pub restore_co2_kg: f64,
}

/// What an option changes after the period's end, which a FlexOffer for the day cannot carry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AfterPeriod {
    /// Net electric energy of the deviations from the period's end to the horizon's (kWh).
    pub energy_kwh: f64,
    /// The largest deviation there (W, signed; positive: more consumption).
    pub peak_w: i64,
    /// The end of the last ISP whose deviation exceeds the listing threshold.
    pub ends_at: DateTime<FixedOffset>,
}

/// How an option keeps the request's Available bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shaping {
    /// It kept them without the guard acting on an Available ISP.
    #[default]
    None,
    /// The delivery guard capped (or, for a lower bound, raised) the heat pump's power in
    /// Available ISPs, which spreads the recovery over more ISPs.
    Capped,
}

/// How an option's price is made up (SEK): the aggregator's margin on the delivered kWh, plus the
/// household's compensation (extra electricity cost, extra discomfort and extra CO₂) when that is
/// positive.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PriceComponents {
    pub margin_sek: f64,
    /// The extra electricity cost over the horizon.
    pub household_cost_sek: f64,
    /// The value of the heat still borrowed at the horizon's end (`EndState::restore_cost_sek`).
    #[serde(default)]
    pub borrowed_heat_sek: f64,
    pub comfort_sek: f64,
    pub co2_sek: f64,
}

/// One option of an offer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OfferOption {
    pub option_reference: String,
    pub policy: String,
    /// SEK, 4 decimals.
    pub price: f64,
    pub min_activation_factor: f64,
    pub isps: Vec<Isp>,
    pub tradeoffs: Tradeoffs,
    /// The share of the household's comfort band the delivery guard let this option use (1 =
    /// all of it); `None`: the policy without the guard.
    #[serde(default)]
    pub band_share: Option<f64>,
    /// Hours the delivery guard pre-heated the house and tank before the first requested ISP (0:
    /// none; offers made before pre-heating existed have none).
    #[serde(default)]
    pub preheat_hours: f64,
    #[serde(default)]
    pub price_components: PriceComponents,
    /// On a congestion point with several buildings: each building's part of the option.
    #[serde(default)]
    pub parts: Vec<OptionPart>,
    /// What the house does per ISP with this option and without requests (offers made before
    /// profiles were kept have none).
    #[serde(default)]
    pub profile: Option<OptionProfile>,
    /// What the option changes after the period's end (none: nothing above the threshold).
    #[serde(default)]
    pub after_period: Option<AfterPeriod>,
    /// How it keeps the request's Available bounds, and the ISPs where the guard shaped it.
    #[serde(default)]
    pub shaping: Shaping,
    #[serde(default)]
    pub shaped_isps: Vec<i64>,
    /// How each building runs the option, frozen when it is offered: what an order of it
    /// dispatches (offers made before dispatch existed have none).
    #[serde(default)]
    pub dispatch: Vec<crate::domain::dispatch::OptionDispatch>,
}

/// What the house does per ISP of an option's horizon (from the day's first ISP): with the option,
/// and with the same policy without requests. On a congestion point energies are the buildings'
/// sums, temperatures and the comfort band their means.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct OptionProfile {
    /// Electric energy per ISP with the option (kWh).
    pub energy_kwh: Vec<f64>,
    /// Indoor temperature per ISP with the option: the mean at the ends of its control steps (°C).
    pub indoor_c: Vec<f64>,
    /// The same without requests.
    pub baseline_energy_kwh: Vec<f64>,
    pub baseline_indoor_c: Vec<f64>,
    /// The household's comfort band (°C).
    pub comfort_min_c: f64,
    pub comfort_max_c: f64,
}

impl OptionProfile {
    /// Rounded for storage: 0.1 Wh and 1 mK, far below what the model resolves.
    pub fn rounded(mut self) -> Self {
        let round = |v: &mut Vec<f64>, scale: f64| {
            v.iter_mut().for_each(|x| *x = (*x * scale).round() / scale)
        };
        round(&mut self.energy_kwh, 1e4);
        round(&mut self.baseline_energy_kwh, 1e4);
        round(&mut self.indoor_c, 1e3);
        round(&mut self.baseline_indoor_c, 1e3);
        self
    }
}

/// One building's part of a congestion point's option.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptionPart {
    pub building_id: String,
    /// The building's D-prognosis its deviations refer to.
    pub d_prognosis_id: String,
    pub price: f64,
    pub isps: Vec<Isp>,
    pub tradeoffs: Tradeoffs,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlexOffer {
    pub id: String,
    pub flex_request_id: String,
    pub flex_request_message_id: String,
    pub d_prognosis_id: String,
    /// The building answering (the first of them on a congestion point).
    pub building_id: String,
    /// Every building whose twin answered (the options are their sums).
    #[serde(default)]
    pub buildings: Vec<String>,
    pub congestion_point: String,
    pub period: NaiveDate,
    pub isp_duration: String,
    pub time_zone: String,
    pub expiration_date_time: DateTime<FixedOffset>,
    pub currency: String,
    pub options: Vec<OfferOption>,
    /// Where the weather, prices and CO₂ of the options' runs came from.
    #[serde(default)]
    pub signals: Option<SignalSources>,
    /// The state the options' twins started the day from.
    #[serde(default)]
    pub twin_start: Option<String>,
}

/// The UFTP FlexRequestResponse.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlexRequestResponse {
    /// `Accepted` or `Rejected`.
    pub result: String,
    pub rejection_reason: Option<String>,
    pub flex_request_message_id: String,
}

/// The answer to a FlexRequest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlexRequestAnswer {
    pub id: String,
    pub response: FlexRequestResponse,
    pub d_prognosis_id: Option<String>,
    pub offer: Option<FlexOffer>,
    /// Why an accepted request has no offer (no option delivers enough of it).
    #[serde(default)]
    pub no_offer_reason: Option<String>,
}

impl FlexRequestAnswer {
    /// A rejection of message `message_id` stored (or to be stored) as request `id`.
    pub fn rejected(id: String, message_id: &str, reason: super::RejectionReason) -> Self {
        Self {
            id,
            response: FlexRequestResponse {
                result: "Rejected".into(),
                rejection_reason: Some(reason.as_str().into()),
                flex_request_message_id: message_id.into(),
            },
            d_prognosis_id: None,
            offer: None,
            no_offer_reason: None,
        }
    }

    pub fn accepted(&self) -> bool {
        self.response.result == "Accepted"
    }

    /// This answer without its offer: what is stored with the request, the offer being stored
    /// once on its own (a point's offer carries every building's part, megabytes for hundreds of
    /// houses) and put back when the request is read.
    pub fn without_offer(&self) -> Self {
        Self {
            id: self.id.clone(),
            response: self.response.clone(),
            d_prognosis_id: self.d_prognosis_id.clone(),
            offer: None,
            no_offer_reason: self.no_offer_reason.clone(),
        }
    }
}

/// A stored FlexRequest and what was answered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredFlexRequest {
    pub id: String,
    pub request: FlexRequest,
    pub answer: FlexRequestAnswer,
}

/// An ordered option.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    /// The option's ISPs scaled by the activation factor (W).
    pub isps: Vec<Isp>,
    pub created_at: String,
}

impl OfferOption {
    /// The price of ordering `factor` of this option (SEK, 4 decimals): the one rule both faces
    /// use.
    pub fn price_for(&self, factor: f64) -> f64 {
        (self.price * factor * 10_000.0).round() / 10_000.0
    }

    /// The ISPs of ordering `factor` of this option (W, rounded).
    pub fn isps_for(&self, factor: f64) -> Vec<Isp> {
        self.isps
            .iter()
            .map(|i| Isp {
                power: (i.power as f64 * factor).round() as i64,
                ..*i
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn option() -> OfferOption {
        OfferOption {
            option_reference: "option-1".into(),
            policy: "economy-flex".into(),
            price: 1.23456,
            min_activation_factor: 0.5,
            isps: vec![Isp {
                start: 69,
                duration: 1,
                power: -1001,
            }],
            tradeoffs: Tradeoffs {
                min_indoor_c: 20.0,
                baseline_min_indoor_c: 20.0,
                requested_isps: 1,
                delivered_isps: 1,
                delivered_share: 1.0,
                horizon_hours: 24.0,
                ..Tradeoffs::default()
            },
            band_share: Some(1.0),
            preheat_hours: 0.0,
            price_components: PriceComponents::default(),
            parts: Vec::new(),
            profile: None,
            after_period: None,
            dispatch: Vec::new(),
            shaping: Shaping::None,
            shaped_isps: Vec::new(),
        }
    }

    #[test]
    fn an_order_scales_price_and_power_by_its_factor() {
        let o = option();
        assert_eq!(o.price_for(1.0), 1.2346);
        assert_eq!(o.price_for(0.5), 0.6173);
        assert_eq!(
            o.isps_for(0.5)[0].power,
            -501,
            "rounded half away from zero"
        );
        assert_eq!(o.isps_for(1.0)[0], o.isps[0]);
    }

    #[test]
    fn records_serialise_as_the_store_keeps_them() {
        let p = PrognosisSource::Aggregator;
        assert_eq!(serde_json::to_value(p).unwrap(), "aggregator");
        assert_eq!(p.as_str(), "aggregator");
        let isp: Isp = serde_json::from_str(r#"{"start": 3, "power": 10}"#).unwrap();
        assert_eq!(isp.duration, 1, "duration defaults to one ISP");
    }
}
