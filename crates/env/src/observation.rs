//! The 28 observations of SPEC §3, in the study's order, and the builder that computes them
//! (including the augmented states) from the plant's measurements and the exogenous series.
//! Units are listed in `docs/env.md`.

use heatflex_house::{Measurements, Signals};
use serde::Serialize;

/// Names of the observations, in the order of the policy input vector.
pub const OBSERVATION_NAMES: [&str; 28] = [
    "day_sin",
    "day_cos",
    "year_sin",
    "year_cos",
    "temp_tank",
    "temp_indoor",
    "temp_indoor_dt",
    "load_sup_ener_dt",
    "elec_demand",
    "elec_demand_h",
    "elcons_change",
    "elec_price",
    "price_change",
    "co2_val",
    "co2_change",
    "temp_outdoor",
    "irradiance_ghi",
    "flex_req_signal",
    "flex_limit_min",
    "flex_limit_max",
    "forecast_diff",
    "load_circ",
    "temp_set_tank",
    "mode",
    "temp_set",
    "elec_demand_nom",
    "base_price",
    "base_co2",
];

/// One observation, field names as in the study.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Observation {
    pub day_sin: f64,
    pub day_cos: f64,
    pub year_sin: f64,
    pub year_cos: f64,
    /// Tank temperature (°C).
    pub temp_tank: f64,
    /// Indoor temperature (°C).
    pub temp_indoor: f64,
    /// Change of the indoor temperature over the last control step (K).
    pub temp_indoor_dt: f64,
    /// Heat delivered to the load during the last control step (kWh).
    pub load_sup_ener_dt: f64,
    /// Heat-pump electric power, mean over the last control step (kW).
    pub elec_demand: f64,
    /// Heat-pump electric energy since the start of the current hour (kWh).
    pub elec_demand_h: f64,
    /// Change of `elec_demand` against the control step before (kW).
    pub elcons_change: f64,
    /// Day-ahead price of the current hour (SEK/kWh).
    pub elec_price: f64,
    /// Price of the current hour minus the price of the previous hour (SEK/kWh).
    pub price_change: f64,
    /// Grid carbon intensity of the current hour (gCO₂eq/kWh).
    pub co2_val: f64,
    /// Intensity of the current hour minus that of the previous hour (gCO₂eq/kWh).
    pub co2_change: f64,
    /// Outdoor temperature (°C).
    pub temp_outdoor: f64,
    /// Global horizontal irradiance (W/m²).
    pub irradiance_ghi: f64,
    /// 1 in a congested PTU, else 0.
    pub flex_req_signal: f64,
    /// Allowed deviation from the forecast, lower bound (kWh in the PTU).
    pub flex_limit_min: f64,
    /// Allowed deviation from the forecast, upper bound (kWh in the PTU).
    pub flex_limit_max: f64,
    /// Forecast cumulative energy of the PTU minus the actual cumulative energy (kWh).
    pub forecast_diff: f64,
    /// Current pump modulation `loaCirPumMod` (0..1).
    pub load_circ: f64,
    /// Current supply setpoint `hpSet` (°C).
    pub temp_set_tank: f64,
    /// Operating mode: 1 comfort, 2 economy, 3 environment.
    pub mode: f64,
    /// Indoor setpoint (°C).
    pub temp_set: f64,
    /// Nominal electric power of the heat pump (kW).
    pub elec_demand_nom: f64,
    /// Reference price (SEK/kWh).
    pub base_price: f64,
    /// Reference grid intensity (gCO₂eq/kWh).
    pub base_co2: f64,
}

impl Observation {
    /// Sets the flexibility group.
    pub fn set_flex(&mut self, flex: FlexInputs) {
        self.flex_req_signal = if flex.request { 1.0 } else { 0.0 };
        self.flex_limit_min = flex.limit_min_kwh;
        self.flex_limit_max = flex.limit_max_kwh;
        self.forecast_diff = flex.forecast_diff_kwh;
    }

    /// The values in `OBSERVATION_NAMES` order, as a policy reads them.
    pub fn to_array(&self) -> [f32; 28] {
        [
            self.day_sin,
            self.day_cos,
            self.year_sin,
            self.year_cos,
            self.temp_tank,
            self.temp_indoor,
            self.temp_indoor_dt,
            self.load_sup_ener_dt,
            self.elec_demand,
            self.elec_demand_h,
            self.elcons_change,
            self.elec_price,
            self.price_change,
            self.co2_val,
            self.co2_change,
            self.temp_outdoor,
            self.irradiance_ghi,
            self.flex_req_signal,
            self.flex_limit_min,
            self.flex_limit_max,
            self.forecast_diff,
            self.load_circ,
            self.temp_set_tank,
            self.mode,
            self.temp_set,
            self.elec_demand_nom,
            self.base_price,
            self.base_co2,
        ]
        .map(|v| v as f32)
    }
}

/// The settings-and-benchmarks group of the observation (constant over a run).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ObservationSettings {
    pub mode: u8,
    pub temp_set_c: f64,
    pub elec_demand_nom_kw: f64,
    pub base_price_sek_per_kwh: f64,
    pub base_co2_g_per_kwh: f64,
}

impl Default for ObservationSettings {
    fn default() -> Self {
        Self {
            mode: 1,
            temp_set_c: 21.0,
            elec_demand_nom_kw: 3.0,
            base_price_sek_per_kwh: 0.40,
            base_co2_g_per_kwh: 25.0,
        }
    }
}

/// The flexibility group of the observation for the current control step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlexInputs {
    pub request: bool,
    pub limit_min_kwh: f64,
    pub limit_max_kwh: f64,
    pub forecast_diff_kwh: f64,
    /// Share of the current PTU elapsed (not observed; the flexibility reward scales its bounds
    /// with it).
    pub ptu_fraction: f64,
}

/// Computes observations step by step; keeps what the augmented states need.
#[derive(Debug, Clone)]
pub struct ObservationBuilder {
    settings: ObservationSettings,
    previous: Option<Measurements>,
    previous_elec_demand_kw: f64,
    hour_start_energy_j: f64,
    hour: i64,
}

const YEAR_S: f64 = 365.25 * 86_400.0;

impl ObservationBuilder {
    /// Replaces the indoor and tank temperature the last observation was built from (a measured
    /// state put into the plant between control steps): the next step's changes count from them.
    pub fn resync(&mut self, indoor_c: f64, tank_c: f64) {
        if let Some(previous) = &mut self.previous {
            previous.indoor_c = indoor_c;
            previous.tank_c = tank_c;
        }
    }

    pub fn new(settings: ObservationSettings) -> Self {
        Self {
            settings,
            previous: None,
            previous_elec_demand_kw: 0.0,
            hour_start_energy_j: 0.0,
            hour: i64::MIN,
        }
    }

    /// The observation at the end of a control step whose last measurements are `now`, with the
    /// inputs that were applied during it.
    pub fn observe(
        &mut self,
        now: &Measurements,
        applied_hp_set_c: f64,
        applied_pump_modulation: f64,
        signals: &Signals,
        flex: FlexInputs,
    ) -> Observation {
        let t = now.time_s;
        let prev = self.previous.unwrap_or(*now);
        let dt = (t - prev.time_s).max(0.0);
        let hour = (t / 3600.0).floor() as i64;
        if hour != self.hour {
            self.hour = hour;
            // Energy used so far in this hour counts from the hour's start; a control step that
            // straddles the hour boundary is split pro rata.
            let step_j = now.hp_electric_energy_j - prev.hp_electric_energy_j;
            let into_hour = (t - hour as f64 * 3600.0).min(dt);
            let share = if dt > 0.0 { into_hour / dt } else { 0.0 };
            self.hour_start_energy_j = now.hp_electric_energy_j - step_j * share;
        }
        let elec_demand_kw = if dt > 0.0 {
            (now.hp_electric_energy_j - prev.hp_electric_energy_j) / dt / 1000.0
        } else {
            0.0
        };
        // Simulation days start at t = 0 mod 86 400 s (00:00 in the calendar's UTC+01:00).
        let day_angle = 2.0 * std::f64::consts::PI * (t.rem_euclid(86_400.0) / 86_400.0);
        let year_angle = 2.0 * std::f64::consts::PI * (t / YEAR_S);
        let price = signals.price_sek_per_kwh(t);
        let co2 = signals.co2_g_per_kwh(t);
        let s = self.settings;
        let mut obs = Observation {
            day_sin: day_angle.sin(),
            day_cos: day_angle.cos(),
            year_sin: year_angle.sin(),
            year_cos: year_angle.cos(),
            temp_tank: now.tank_c,
            temp_indoor: now.indoor_c,
            temp_indoor_dt: now.indoor_c - prev.indoor_c,
            load_sup_ener_dt: (now.load_heat_energy_j - prev.load_heat_energy_j) / 3.6e6,
            elec_demand: elec_demand_kw,
            elec_demand_h: (now.hp_electric_energy_j - self.hour_start_energy_j) / 3.6e6,
            elcons_change: elec_demand_kw - self.previous_elec_demand_kw,
            elec_price: price,
            price_change: price - signals.price_sek_per_kwh(t - 3600.0),
            co2_val: co2,
            co2_change: co2 - signals.co2_g_per_kwh(t - 3600.0),
            temp_outdoor: now.outdoor_c,
            irradiance_ghi: now.ghi_w_m2,
            flex_req_signal: 0.0,
            flex_limit_min: 0.0,
            flex_limit_max: 0.0,
            forecast_diff: 0.0,
            load_circ: applied_pump_modulation,
            temp_set_tank: applied_hp_set_c,
            mode: s.mode as f64,
            temp_set: s.temp_set_c,
            elec_demand_nom: s.elec_demand_nom_kw,
            base_price: s.base_price_sek_per_kwh,
            base_co2: s.base_co2_g_per_kwh,
        };
        obs.set_flex(flex);
        self.previous = Some(*now);
        self.previous_elec_demand_kw = elec_demand_kw;
        obs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heatflex_house::Dataset;

    fn m(time_s: f64, indoor: f64, el_j: f64, heat_j: f64) -> Measurements {
        Measurements {
            time_s,
            indoor_c: indoor,
            tank_c: 41.0,
            outdoor_c: -2.0,
            ghi_w_m2: 80.0,
            hp_electric_energy_j: el_j,
            load_heat_energy_j: heat_j,
            ..Measurements::default()
        }
    }

    /// Each augmented state against a hand computation, over three control steps that cross an
    /// hour boundary (10:50 → 10:55 → 11:00 → 11:05 on 8 January).
    #[test]
    fn augmented_states_by_hand() {
        let data = Dataset::embedded().unwrap();
        let s = &data.signals;
        let t0 = 7.0 * 86_400.0 + 10.0 * 3600.0 + 50.0 * 60.0;
        let mut b = ObservationBuilder::new(ObservationSettings::default());
        let o0 = b.observe(&m(t0, 21.00, 0.0, 0.0), 40.0, 0.0, s, FlexInputs::default());
        assert_eq!(o0.temp_indoor_dt, 0.0);
        assert_eq!(o0.elec_demand_h, 0.0);

        // 10:50–10:55: 0.25 kWh electric (3 kW), 0.9 kWh heat, indoor +0.05 K.
        let e1 = 0.25 * 3.6e6;
        let o1 = b.observe(
            &m(t0 + 300.0, 21.05, e1, 0.9 * 3.6e6),
            43.0,
            0.7,
            s,
            FlexInputs::default(),
        );
        assert!((o1.temp_indoor_dt - 0.05).abs() < 1e-12);
        assert!((o1.load_sup_ener_dt - 0.9).abs() < 1e-12);
        assert!((o1.elec_demand - 3.0).abs() < 1e-12);
        assert!((o1.elcons_change - 3.0).abs() < 1e-12);
        // Energy since 10:00 as the builder saw it: it started at 10:50 with zero.
        assert!((o1.elec_demand_h - 0.25).abs() < 1e-12);
        assert_eq!((o1.load_circ, o1.temp_set_tank), (0.7, 43.0));

        // 10:55–11:00: 0.1 kWh (1.2 kW). The step ends exactly on the hour: the new hour starts
        // with nothing used yet.
        let e2 = e1 + 0.1 * 3.6e6;
        let o2 = b.observe(
            &m(t0 + 600.0, 21.02, e2, 0.9 * 3.6e6),
            43.0,
            0.7,
            s,
            FlexInputs::default(),
        );
        assert!((o2.elec_demand - 1.2).abs() < 1e-12);
        assert!((o2.elcons_change - (1.2 - 3.0)).abs() < 1e-12);
        assert!(o2.elec_demand_h.abs() < 1e-12, "{}", o2.elec_demand_h);
        assert!((o2.temp_indoor_dt + 0.03).abs() < 1e-12);

        // 11:00–11:05: 0.2 kWh → elec_demand_h = 0.2.
        let o3 = b.observe(
            &m(t0 + 900.0, 21.0, e2 + 0.2 * 3.6e6, 0.9 * 3.6e6),
            43.0,
            0.7,
            s,
            FlexInputs::default(),
        );
        assert!((o3.elec_demand_h - 0.2).abs() < 1e-12);

        // Price and CO₂ changes: current hour (11:00) minus the previous hour (10:00).
        let t = t0 + 900.0;
        assert_eq!(o3.elec_price, s.price_sek_per_kwh(t));
        assert!(
            (o3.price_change - (s.price_sek_per_kwh(t) - s.price_sek_per_kwh(t - 3600.0))).abs()
                < 1e-12
        );
        assert!((o3.co2_change - (s.co2_g_per_kwh(t) - s.co2_g_per_kwh(t - 3600.0))).abs() < 1e-12);
        assert!(
            o3.price_change != 0.0,
            "the hour's price differs from the previous one here"
        );

        // Time of day: 11:05 → angle 2π·(11 + 5/60)/24.
        let angle = 2.0 * std::f64::consts::PI * (11.0 + 5.0 / 60.0) / 24.0;
        assert!((o3.day_sin - angle.sin()).abs() < 1e-12);
        assert!((o3.day_cos - angle.cos()).abs() < 1e-12);
        let year = 2.0 * std::f64::consts::PI * t / (365.25 * 86_400.0);
        assert!((o3.year_sin - year.sin()).abs() < 1e-12);
        assert_eq!((o3.temp_outdoor, o3.irradiance_ghi), (-2.0, 80.0));
    }

    /// A control step that straddles an hour boundary splits its energy pro rata.
    #[test]
    fn energy_since_the_hour_splits_a_straddling_step() {
        let data = Dataset::embedded().unwrap();
        let mut b = ObservationBuilder::new(ObservationSettings::default());
        let t0 = 3600.0 - 120.0; // 00:58
        b.observe(
            &m(t0, 21.0, 0.0, 0.0),
            40.0,
            0.0,
            &data.signals,
            FlexInputs::default(),
        );
        // 00:58–01:03 with 0.5 kWh: 3 of the 5 minutes lie in the new hour.
        let o = b.observe(
            &m(t0 + 300.0, 21.0, 0.5 * 3.6e6, 0.0),
            40.0,
            0.0,
            &data.signals,
            FlexInputs::default(),
        );
        assert!((o.elec_demand_h - 0.3).abs() < 1e-12, "{}", o.elec_demand_h);
    }

    #[test]
    fn array_follows_the_names() {
        let o = Observation {
            temp_tank: 1.0,
            forecast_diff: 2.0,
            base_co2: 3.0,
            ..Observation::default()
        };
        let a = o.to_array();
        let at = |name: &str| a[OBSERVATION_NAMES.iter().position(|n| *n == name).unwrap()];
        assert_eq!(
            (at("temp_tank"), at("forecast_diff"), at("base_co2")),
            (1.0, 2.0, 3.0)
        );
        assert_eq!(OBSERVATION_NAMES.len(), 28);
    }
}
