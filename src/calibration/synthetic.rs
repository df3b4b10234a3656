//! Synthetic houses to test the calibration on: parameters drawn over Swedish single-family
//! ranges, run by their own controller under the typical year, and metered with a mismatch the
//! fit cannot absorb exactly.
//!
//! What the aggregator is taken to know (the base house): the nameplate — tank volume, heat-pump
//! capacity and its condenser flow, radiator output at nominal conditions (from the installation
//! survey). What is fitted: transmission, heat capacity, solar aperture, Carnot efficiency (with a
//! heat meter), heating-curve level. What is wrong on purpose and not fitted: the radiator exponent
//! (drawn 1.1–1.5, the twin keeps 1.3), the indoor sensor's fixed bias (±0.3 K) and noise
//! (σ 0.1 K), meter rounding (10 Wh, 0.1 K), gaps (one 8-hour outage, 1 % of intervals lost),
//! and outdoor temperatures reported as interval means (the twin rebuilds hourly samples from
//! them).

use std::sync::Arc;

use chrono::{DateTime, Utc};
use heatflex_env::period::CONTROL_STEP_S;
use heatflex_house::{Dataset, GivenHour, HouseParams, WeatherSeries};

use crate::domain::history::{MeterInterval, StoredInterval};

/// The meter's interval (s).
pub const INTERVAL_S: i64 = 900;
/// Days the true house runs before its history starts, so that the history opens on a settled
/// state.
const LEAD_DAYS: i64 = 3;

/// SplitMix64 (Steele, Lea & Flood 2014): a small, seedable generator, enough for test houses.
struct Draw(u64);

impl Draw {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    /// A standard normal draw (Box–Muller).
    fn normal(&mut self) -> f64 {
        let u = self.next().max(1e-12);
        let v = self.next();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// A synthetic house: the truth, what the aggregator knows of it, and how it is metered.
#[derive(Debug, Clone)]
pub struct House {
    pub seed: u64,
    pub truth: HouseParams,
    pub base: HouseParams,
    pub heat_meter: bool,
    pub tank_sensor: bool,
    pub indoor_bias_k: f64,
}

impl House {
    /// House `seed`: a heat meter on odd seeds, a tank sensor unless the seed is a multiple of 3.
    pub fn new(seed: u64) -> Self {
        let mut d = Draw(seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ 0x5DEE_CE66);
        let mut truth = HouseParams::default();
        let default = HouseParams::default();
        truth.transmission_w_per_k = d.between(75.0, 210.0);
        truth.heat_capacity_j_per_k = d.between(9e6, 32e6);
        truth.tank_volume_m3 = d.between(0.3, 1.0);
        truth.hp_heating_capacity_w = d.between(8_000.0, 16_000.0);
        truth.hp_carnot_efficiency = d.between(0.40, 0.55);
        // A house's own curve, set by its installer within ±3 K of the default (its radiators
        // are sized to the house, below, so the default curve keeps it warm).
        truth.curve_supply_at_0c_c = d.between(37.0, 43.0);
        truth.radiator_exponent = d.between(1.1, 1.5);
        let aperture = d.between(0.6, 1.5);
        truth.window_area_south_m2 *= aperture;
        truth.window_area_east_m2 *= aperture;
        truth.window_area_west_m2 *= aperture;
        truth.window_area_north_m2 *= aperture;
        // Radiators sized to the house as the study's are to its own (7 kW for 113 W/K).
        truth.radiator_nominal_w = default.radiator_nominal_w * truth.transmission_w_per_k / 113.0;
        truth.pump_nominal_flow_kg_per_s = truth.radiator_nominal_w / (4186.0 * 10.0);
        truth.hp_condenser_flow_kg_per_s = truth.hp_heating_capacity_w / (4186.0 * 5.0);
        let indoor_bias_k = d.between(-0.3, 0.3);
        let mut base = default;
        base.tank_volume_m3 = truth.tank_volume_m3;
        base.hp_heating_capacity_w = truth.hp_heating_capacity_w;
        base.hp_condenser_flow_kg_per_s = truth.hp_condenser_flow_kg_per_s;
        base.radiator_nominal_w = truth.radiator_nominal_w;
        base.pump_nominal_flow_kg_per_s = truth.pump_nominal_flow_kg_per_s;
        Self {
            seed,
            truth,
            base,
            heat_meter: seed % 2 == 1,
            tank_sensor: !seed.is_multiple_of(3),
            indoor_bias_k,
        }
    }

    /// The history of `days` days from `start` (a midnight): the true house run under the
    /// typical year of those dates, metered every 15 minutes with the mismatch of this module.
    pub fn history(
        &self,
        data: &Dataset,
        start: DateTime<Utc>,
        days: i64,
    ) -> anyhow::Result<Vec<StoredInterval>> {
        let lead_start = start - chrono::Duration::days(LEAD_DAYS);
        let weather = typical_weather(data, lead_start, (LEAD_DAYS + days) as usize * 24);
        let span = (0, (LEAD_DAYS + days) * 86_400);
        let trace = super::controller_trace(
            &self.truth,
            (&weather, data),
            span,
            (None, super::Thermostat::Hysteresis),
        )?;
        let mut d = Draw(self.seed ^ 0xA5A5_A5A5);
        let per_interval = (INTERVAL_S as f64 / CONTROL_STEP_S) as usize;
        let lead_rows = (LEAD_DAYS * 86_400) as usize / CONTROL_STEP_S as usize;
        let outage_start = (d.between(2.0, days as f64 - 9.0) * 96.0) as usize;
        let round = |v: f64, step: f64| (v / step).round() * step;
        let mut rows = Vec::new();
        for (i, chunk) in trace[lead_rows..].chunks(per_interval).enumerate() {
            let lost = (outage_start..outage_start + 32).contains(&i) || d.next() < 0.01;
            let noise = d.normal();
            let tank_noise = d.normal();
            if lost || chunk.len() < per_interval {
                continue;
            }
            let n = chunk.len() as f64;
            let mean =
                |f: fn(&heatflex_env::trace::TraceRow) -> f64| chunk.iter().map(f).sum::<f64>() / n;
            let kwh = |w: f64| w * INTERVAL_S as f64 / 3.6e6;
            rows.push(StoredInterval {
                interval_s: INTERVAL_S,
                row: MeterInterval {
                    start: start + chrono::Duration::seconds(i as i64 * INTERVAL_S),
                    electricity_kwh: round(kwh(mean(|r| r.hp_electric_w)), 0.01),
                    indoor_c: Some(round(
                        mean(|r| r.indoor_c) + self.indoor_bias_k + 0.1 * noise,
                        0.1,
                    )),
                    outdoor_c: Some(round(mean(|r| r.outdoor_c), 0.1)),
                    tank_c: self
                        .tank_sensor
                        .then(|| round(mean(|r| r.tank_c) + 0.3 * tank_noise, 0.1)),
                    supply_c: None,
                    heat_kwh: self
                        .heat_meter
                        .then(|| round(kwh(mean(|r| r.heat_delivered_w)), 0.01)),
                },
            });
        }
        Ok(rows)
    }
}

/// The typical year's weather laid on a run that starts at `start` (sim 0): each hour takes the
/// typical year's temperature and irradiance of the same month, day and hour.
fn typical_weather(data: &Dataset, start: DateTime<Utc>, hours: usize) -> Arc<WeatherSeries> {
    let typical = &data.weather;
    let site = (
        crate::domain::weather::SHIPPED_LATITUDE_DEG,
        crate::domain::weather::SHIPPED_LONGITUDE_DEG,
    );
    Arc::new(typical.with_given_hours(site, |h| {
        (h <= hours).then(|| {
            let instant = start + chrono::Duration::hours(h as i64);
            let s = super::typical_seconds(instant) as f64;
            let hour = GivenHour {
                temperature_c: typical.temperature_c(s),
                ghi_w_m2: typical.ghi_w_m2(s + 1800.0),
                beam_diffuse_w_m2: None,
            };
            (instant + chrono::Duration::minutes(30), hour)
        })
    }))
}

/// A history as the CSV `POST /v1/buildings/{id}/history` and `heatflex calibrate` take.
pub fn to_csv(rows: &[StoredInterval]) -> String {
    let cell = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.2}"));
    let mut text = String::from("time,electricity_kwh,indoor_c,outdoor_c,tank_c,heat_kwh\n");
    for s in rows {
        let r = &s.row;
        text.push_str(&format!(
            "{},{:.2},{},{},{},{}\n",
            r.start.to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
            r.electricity_kwh,
            cell(r.indoor_c),
            cell(r.outdoor_c),
            cell(r.tank_c),
            cell(r.heat_kwh)
        ));
    }
    text
}
