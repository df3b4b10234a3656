//! KPIs of a run (SPEC §5) plus BOPTEST-style core KPIs. Every formula is stated in
//! `docs/kpis.md`; samples are the plant's 60 s communication steps.

use heatflex_house::Measurements;
use serde::{Deserialize, Serialize};

/// Constants that define the KPIs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct KpiSettings {
    /// Indoor setpoint for the setpoint deviation (°C).
    pub setpoint_c: f64,
    /// Comfort band for `tdis_tot` and the time-in-band share (°C).
    pub band_low_c: f64,
    pub band_high_c: f64,
    /// Conditioned floor area for the per-m² KPIs (m²).
    pub floor_area_m2: f64,
    /// Window for the peak electric power (s): BOPTEST's 15 minutes.
    pub peak_window_s: f64,
}

impl Default for KpiSettings {
    fn default() -> Self {
        Self {
            setpoint_c: 21.0,
            band_low_c: 20.0,
            band_high_c: 22.0,
            floor_area_m2: 106.2,
            peak_window_s: 900.0,
        }
    }
}

/// The KPIs of one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Kpis {
    pub hours: f64,
    /// The study's average setpoint deviation: the signed time mean of (T_in − setpoint).
    pub avg_setpoint_deviation_k: f64,
    /// The time mean of |T_in − setpoint|.
    pub avg_abs_setpoint_deviation_k: f64,
    pub central_range_90_k: f64,
    pub indoor_p5_c: f64,
    pub indoor_p95_c: f64,
    pub indoor_mean_c: f64,
    pub indoor_min_c: f64,
    pub indoor_max_c: f64,
    pub time_in_band_share: f64,
    pub total_cost_sek: f64,
    pub effective_rate_sek_per_kwh: f64,
    pub total_electricity_kwh: f64,
    pub co2_kg: f64,
    pub effective_co2_g_per_kwh: f64,
    pub tdis_tot_kh: f64,
    pub ener_tot_kwh_per_m2: f64,
    pub cost_tot_sek_per_m2: f64,
    pub emis_tot_kg_per_m2: f64,
    pub pele_tot_kw: f64,
    pub pele_tot_kw_per_m2: f64,
    pub heat_delivered_kwh: f64,
    pub heat_pump_heat_kwh: f64,
    pub seasonal_cop: f64,
    pub pump_electricity_kwh: f64,
    /// Flexibility KPIs, present when the run had requests (`flex::FlexKpis`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flex_response_rate: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flex_activated_kwh: Option<f64>,
}

/// Accumulates the KPIs step by step. Memory for the indoor samples is reserved up front.
#[derive(Debug, Clone)]
pub struct KpiAccumulator {
    settings: KpiSettings,
    indoor_samples: Vec<f64>,
    duration_s: f64,
    deviation_ks: f64,
    abs_deviation_ks: f64,
    in_band_s: f64,
    discomfort_ks: f64,
    indoor_integral: f64,
    electricity_j: f64,
    cost_sek: f64,
    co2_g: f64,
    heat_delivered_j: f64,
    hp_heat_j: f64,
    pump_j: f64,
    window: i64,
    window_energy_j: f64,
    peak_w: f64,
}

impl KpiAccumulator {
    pub fn new(settings: KpiSettings, expected_steps: usize) -> Self {
        Self {
            settings,
            indoor_samples: Vec::with_capacity(expected_steps),
            duration_s: 0.0,
            deviation_ks: 0.0,
            abs_deviation_ks: 0.0,
            in_band_s: 0.0,
            discomfort_ks: 0.0,
            indoor_integral: 0.0,
            electricity_j: 0.0,
            cost_sek: 0.0,
            co2_g: 0.0,
            heat_delivered_j: 0.0,
            hp_heat_j: 0.0,
            pump_j: 0.0,
            window: i64::MIN,
            window_energy_j: 0.0,
            peak_w: 0.0,
        }
    }

    /// Records one communication step of `dt_s` that ended with `m`, priced at `price_sek_per_kwh`
    /// and weighted with `co2_g_per_kwh` (both of the hour the step lies in).
    pub fn record(
        &mut self,
        m: &Measurements,
        dt_s: f64,
        price_sek_per_kwh: f64,
        co2_g_per_kwh: f64,
    ) {
        let s = &self.settings;
        let t = m.indoor_c;
        self.indoor_samples.push(t);
        self.duration_s += dt_s;
        self.indoor_integral += t * dt_s;
        self.deviation_ks += (t - s.setpoint_c) * dt_s;
        self.abs_deviation_ks += (t - s.setpoint_c).abs() * dt_s;
        if (s.band_low_c..=s.band_high_c).contains(&t) {
            self.in_band_s += dt_s;
        }
        self.discomfort_ks += ((s.band_low_c - t).max(0.0) + (t - s.band_high_c).max(0.0)) * dt_s;
        let e_j = m.hp_electric_w * dt_s;
        let e_kwh = e_j / 3.6e6;
        self.electricity_j += e_j;
        self.cost_sek += e_kwh * price_sek_per_kwh;
        self.co2_g += e_kwh * co2_g_per_kwh;
        self.heat_delivered_j += m.load_heat_w * dt_s;
        self.hp_heat_j += m.hp_heat_w * dt_s;
        self.pump_j += m.pump_electric_w * dt_s;

        let step_start = m.time_s - dt_s;
        let window = (step_start / s.peak_window_s).floor() as i64;
        if window != self.window {
            self.close_window();
            self.window = window;
        }
        self.window_energy_j += e_j;
    }

    fn close_window(&mut self) {
        if self.window != i64::MIN {
            self.peak_w = self
                .peak_w
                .max(self.window_energy_j / self.settings.peak_window_s);
        }
        self.window_energy_j = 0.0;
    }

    /// The KPIs of everything recorded so far.
    pub fn finish(&mut self) -> Kpis {
        self.close_window();
        self.window = i64::MIN;
        let s = self.settings;
        let d = self.duration_s.max(f64::MIN_POSITIVE);
        let kwh = self.electricity_j / 3.6e6;
        let mut samples = self.indoor_samples.clone();
        let p5 = select_percentile(&mut samples, 0.05);
        let p95 = select_percentile(&mut samples, 0.95);
        let (min, max) = (
            samples.iter().copied().min_by(f64::total_cmp),
            samples.iter().copied().max_by(f64::total_cmp),
        );
        let ratio = |num: f64, den: f64| if den > 0.0 { num / den } else { 0.0 };
        Kpis {
            hours: self.duration_s / 3600.0,
            avg_setpoint_deviation_k: self.deviation_ks / d,
            avg_abs_setpoint_deviation_k: self.abs_deviation_ks / d,
            central_range_90_k: p95 - p5,
            indoor_p5_c: p5,
            indoor_p95_c: p95,
            indoor_mean_c: self.indoor_integral / d,
            indoor_min_c: min.unwrap_or(f64::NAN),
            indoor_max_c: max.unwrap_or(f64::NAN),
            time_in_band_share: self.in_band_s / d,
            total_cost_sek: self.cost_sek,
            effective_rate_sek_per_kwh: ratio(self.cost_sek, kwh),
            total_electricity_kwh: kwh,
            co2_kg: self.co2_g / 1000.0,
            effective_co2_g_per_kwh: ratio(self.co2_g, kwh),
            tdis_tot_kh: self.discomfort_ks / 3600.0,
            ener_tot_kwh_per_m2: kwh / s.floor_area_m2,
            cost_tot_sek_per_m2: self.cost_sek / s.floor_area_m2,
            emis_tot_kg_per_m2: self.co2_g / 1000.0 / s.floor_area_m2,
            pele_tot_kw: self.peak_w / 1000.0,
            pele_tot_kw_per_m2: self.peak_w / 1000.0 / s.floor_area_m2,
            heat_delivered_kwh: self.heat_delivered_j / 3.6e6,
            heat_pump_heat_kwh: self.hp_heat_j / 3.6e6,
            seasonal_cop: ratio(self.hp_heat_j, self.electricity_j),
            pump_electricity_kwh: self.pump_j / 3.6e6,
            flex_response_rate: None,
            flex_activated_kwh: None,
        }
    }
}

/// `percentile` of the samples as if sorted, by selection (linear time, where a season's
/// 131,040 samples took most of `finish` to sort); reorders them. The same value as sorting
/// first: the two closest ranks are the same order statistics.
pub fn select_percentile(samples: &mut [f64], q: f64) -> f64 {
    match samples.len() {
        0 => f64::NAN,
        1 => samples[0],
        n => {
            let (lo, weight) = closest_ranks(n, q);
            let (_, &mut low, above) = samples.select_nth_unstable_by(lo, f64::total_cmp);
            // The next order statistic is the smallest of those above (none: the last rank).
            let high = above.iter().copied().min_by(f64::total_cmp).unwrap_or(low);
            low + (high - low) * weight
        }
    }
}

/// Percentile of sorted samples with linear interpolation between closest ranks (the default
/// of NumPy's `percentile`).
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let (lo, weight) = closest_ranks(n, q);
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (sorted[hi] - sorted[lo]) * weight
        }
    }
}

/// The lower of the two ranks closest to the `q`-quantile among `n` ≥ 2 sorted samples, and the
/// weight of the rank above it.
fn closest_ranks(n: usize, q: f64) -> (usize, f64) {
    let rank = q.clamp(0.0, 1.0) * (n - 1) as f64;
    let lo = rank.floor() as usize;
    (lo, rank - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn selected_percentiles_are_the_sorted_ones() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for n in [1usize, 2, 3, 10, 101, 1000] {
            let samples: Vec<f64> = (0..n)
                .map(|i| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    // Repeated values too, as a thermostat's samples have.
                    ((state % 400) as f64) / 20.0 + if i % 3 == 0 { 0.0 } else { 1e-3 }
                })
                .collect();
            let mut sorted = samples.clone();
            sorted.sort_by(f64::total_cmp);
            for q in [0.0, 0.05, 0.5, 0.95, 1.0] {
                let mut work = samples.clone();
                assert_eq!(
                    select_percentile(&mut work, q),
                    percentile(&sorted, q),
                    "{n} {q}"
                );
            }
        }
    }

    fn step(t_s: f64, indoor: f64, el_w: f64) -> Measurements {
        Measurements {
            time_s: t_s,
            indoor_c: indoor,
            hp_electric_w: el_w,
            ..Measurements::default()
        }
    }

    #[test]
    fn hand_computed_kpis() {
        let mut acc = KpiAccumulator::new(KpiSettings::default(), 4);
        // One hour in four 15-minute steps: 19, 21, 23, 21 °C; 2, 0, 4, 2 kW.
        for (i, (t, p)) in [(19.0, 2000.0), (21.0, 0.0), (23.0, 4000.0), (21.0, 2000.0)]
            .into_iter()
            .enumerate()
        {
            acc.record(&step((i + 1) as f64 * 900.0, t, p), 900.0, 0.5, 20.0);
        }
        let k = acc.finish();
        // Deviations −2, 0, +2, 0 K: signed mean 0, absolute mean 1.
        assert!(k.avg_setpoint_deviation_k.abs() < 1e-12);
        assert!((k.avg_abs_setpoint_deviation_k - 1.0).abs() < 1e-12);
        assert!((k.tdis_tot_kh - 0.5).abs() < 1e-12, "1 K for 15 min twice");
        assert!((k.total_electricity_kwh - 2.0).abs() < 1e-12);
        assert!((k.total_cost_sek - 1.0).abs() < 1e-12);
        assert!((k.co2_kg - 0.04).abs() < 1e-12);
        assert!((k.effective_rate_sek_per_kwh - 0.5).abs() < 1e-12);
        assert!((k.pele_tot_kw - 4.0).abs() < 1e-12);
        assert!((k.time_in_band_share - 0.5).abs() < 1e-12);
        // Sorted 19, 21, 21, 23: p5 = 19 + 0.15·2 = 19.3, p95 = 21 + 0.85·2 = 22.7.
        assert!((k.central_range_90_k - 3.4).abs() < 1e-12);
    }
}
