//! Rewards of the three modes and the stage-3 flexibility reward (SPEC §3). The study gives the
//! intent; the shaping below is ours and every term and weight is listed in `docs/env.md`.

use serde::{Deserialize, Serialize};

use crate::observation::{FlexInputs, Observation};

/// Operating mode (the `mode` observation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Comfort = 1,
    Economy = 2,
    Environment = 3,
}

impl Mode {
    pub fn parse(s: &str) -> Option<Mode> {
        match s {
            "comfort" => Some(Mode::Comfort),
            "economy" => Some(Mode::Economy),
            "environment" => Some(Mode::Environment),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Mode::Comfort => "comfort",
            Mode::Economy => "economy",
            Mode::Environment => "environment",
        }
    }
}

/// Weights and scales of the reward terms.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RewardWeights {
    /// Setpoint tracking: `w_deviation · (1 − |T − T_set| / deviation_scale_k)`.
    pub w_deviation: f64,
    pub deviation_scale_k: f64,
    /// Leaving the band [band_low_c, band_high_c]: `−w_band · K outside`.
    pub w_band: f64,
    pub band_low_c: f64,
    pub band_high_c: f64,
    /// Pump agreeing with heat demand: `w_pump · tanh((T_set − T)/pump_scale_k) · (2·pump − 1)`.
    pub w_pump: f64,
    pub pump_scale_k: f64,
    /// Modes 2–3: distributing heat from a tank below `hpSet`:
    /// `−w_cold_tank · pump · clamp((hpSet − T_tank)/cold_tank_scale_k, 0, 1)`.
    pub w_cold_tank: f64,
    pub cold_tank_scale_k: f64,
    /// Consumption change against the signal's change: `−w_change · tanh(Δdemand/change_scale_kw)
    /// · tanh(Δsignal/signal_change_scale)`.
    pub w_change: f64,
    pub change_scale_kw: f64,
    /// Demand level against the signal level: `w_level · tanh((signal − base)/level_scale) ·
    /// (benchmark_share − demand/demand_nom)`.
    pub w_level: f64,
    pub benchmark_share: f64,
    /// Direct cost (or emission) pressure: `−w_cost · (demand/demand_nom) · signal/base`.
    pub w_cost: f64,
    /// Signal scales: price (SEK/kWh) for economy, intensity (g/kWh) for environment.
    pub price_change_scale: f64,
    pub price_level_scale: f64,
    pub co2_change_scale: f64,
    pub co2_level_scale: f64,
    /// Stage 3, requested PTU: `+w_flex_inside` when `forecast_diff` lies inside the bounds
    /// (scaled by the elapsed share of the PTU), else `−w_flex_outside · distance/flex_scale_kwh`.
    pub w_flex_inside: f64,
    pub w_flex_outside: f64,
    pub flex_scale_kwh: f64,
    /// Stage 3, no request: `−w_flex_track · |forecast_diff| / flex_scale_kwh`.
    pub w_flex_track: f64,
    /// Every mode, the step's electricity itself: `−w_electricity · elec_demand/demand_nom`. Zero
    /// in the study's setup (and then left out of the weights' serialisation, so the training
    /// hash of the shipped curriculum stays what it was).
    #[serde(skip_serializing_if = "is_zero")]
    pub w_electricity: f64,
}

fn is_zero(w: &f64) -> bool {
    *w == 0.0
}

impl Default for RewardWeights {
    fn default() -> Self {
        Self {
            w_deviation: 1.0,
            deviation_scale_k: 1.0,
            w_band: 2.0,
            band_low_c: 20.0,
            band_high_c: 22.0,
            w_pump: 0.2,
            pump_scale_k: 0.5,
            w_cold_tank: 0.2,
            cold_tank_scale_k: 3.0,
            w_change: 0.2,
            change_scale_kw: 1.0,
            w_level: 0.5,
            benchmark_share: 0.5,
            w_cost: 0.5,
            price_change_scale: 0.05,
            price_level_scale: 0.2,
            co2_change_scale: 2.0,
            co2_level_scale: 5.0,
            w_flex_inside: 1.0,
            w_flex_outside: 1.0,
            flex_scale_kwh: 0.5,
            w_flex_track: 0.2,
            w_electricity: 0.0,
        }
    }
}

/// The reward of one control step, by term group.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct RewardBreakdown {
    pub comfort: f64,
    pub economy: f64,
    pub environment: f64,
    pub flexibility: f64,
    pub electricity: f64,
    pub total: f64,
}

/// The step's electric power as a share of the nominal.
fn demand_share(obs: &Observation) -> f64 {
    if obs.elec_demand_nom > 0.0 {
        obs.elec_demand / obs.elec_demand_nom
    } else {
        0.0
    }
}

/// The signal-following terms shared by economy (price) and environment (CO₂).
fn signal_terms(
    w: &RewardWeights,
    obs: &Observation,
    signal: f64,
    change: f64,
    base: f64,
    change_scale: f64,
    level_scale: f64,
) -> f64 {
    let share = demand_share(obs);
    let opposite_change =
        -(obs.elcons_change / w.change_scale_kw).tanh() * (change / change_scale).tanh();
    let level = ((signal - base) / level_scale).tanh() * (w.benchmark_share - share);
    let cost = share * if base > 0.0 { signal / base } else { 0.0 };
    w.w_change * opposite_change + w.w_level * level - w.w_cost * cost
}

/// The reward for the control step that ended with observation `obs`, whose flexibility status at
/// its end is `flex` (with `ptu_fraction` the elapsed share of the PTU it lay in).
pub fn reward(
    mode: Mode,
    flex_rewards: bool,
    w: &RewardWeights,
    obs: &Observation,
    flex: &FlexInputs,
) -> RewardBreakdown {
    let t = obs.temp_indoor;
    let deviation = (t - obs.temp_set).abs();
    let outside = (w.band_low_c - t).max(0.0) + (t - w.band_high_c).max(0.0);
    let demand = ((obs.temp_set - t) / w.pump_scale_k).tanh();
    let mut comfort = w.w_deviation * (1.0 - deviation / w.deviation_scale_k) - w.w_band * outside
        + w.w_pump * demand * (2.0 * obs.load_circ - 1.0);
    if mode != Mode::Comfort {
        let cold = ((obs.temp_set_tank - obs.temp_tank) / w.cold_tank_scale_k).clamp(0.0, 1.0);
        comfort -= w.w_cold_tank * obs.load_circ * cold;
    }
    let economy = if mode == Mode::Economy {
        signal_terms(
            w,
            obs,
            obs.elec_price,
            obs.price_change,
            obs.base_price,
            w.price_change_scale,
            w.price_level_scale,
        )
    } else {
        0.0
    };
    let environment = if mode == Mode::Environment {
        signal_terms(
            w,
            obs,
            obs.co2_val,
            obs.co2_change,
            obs.base_co2,
            w.co2_change_scale,
            w.co2_level_scale,
        )
    } else {
        0.0
    };
    let flexibility = if !flex_rewards {
        0.0
    } else if flex.request {
        let f = flex.ptu_fraction;
        let (lo, hi) = (flex.limit_min_kwh * f, flex.limit_max_kwh * f);
        let d = flex.forecast_diff_kwh;
        let distance = (lo - d).max(0.0) + (d - hi).max(0.0);
        if distance <= 0.0 {
            w.w_flex_inside
        } else {
            -w.w_flex_outside * distance / w.flex_scale_kwh
        }
    } else {
        -w.w_flex_track * flex.forecast_diff_kwh.abs() / w.flex_scale_kwh
    };
    let electricity = -w.w_electricity * demand_share(obs);
    RewardBreakdown {
        comfort,
        economy,
        environment,
        flexibility,
        electricity,
        total: comfort + economy + environment + flexibility + electricity,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs() -> Observation {
        Observation {
            temp_indoor: 21.0,
            temp_set: 21.0,
            temp_tank: 40.0,
            temp_set_tank: 40.0,
            load_circ: 0.5,
            elec_demand_nom: 3.0,
            base_price: 0.4,
            base_co2: 25.0,
            ..Observation::default()
        }
    }

    #[test]
    fn comfort_terms() {
        let w = RewardWeights::default();
        let none = FlexInputs::default();
        let r = reward(Mode::Comfort, false, &w, &obs(), &none);
        assert!(
            (r.total - 1.0).abs() < 1e-12,
            "at the setpoint, pump neutral: {r:?}"
        );
        let cold = Observation {
            temp_indoor: 19.5,
            load_circ: 1.0,
            ..obs()
        };
        let r = reward(Mode::Comfort, false, &w, &cold, &none);
        // 1 − 1.5 − 2·0.5 + 0.2·tanh(3)·1
        let expected = 1.0 - 1.5 - 1.0 + 0.2 * 3.0f64.tanh();
        assert!((r.comfort - expected).abs() < 1e-12, "{r:?}");
    }

    #[test]
    fn economy_rewards_low_demand_at_high_prices() {
        let w = RewardWeights::default();
        let none = FlexInputs::default();
        let high = |demand| Observation {
            elec_price: 1.2,
            elec_demand: demand,
            ..obs()
        };
        let low_use = reward(Mode::Economy, false, &w, &high(0.0), &none);
        let high_use = reward(Mode::Economy, false, &w, &high(3.0), &none);
        assert!(low_use.economy > 0.0 && high_use.economy < low_use.economy);
        assert_eq!(low_use.environment, 0.0);
    }

    #[test]
    fn the_electricity_term_costs_the_step_power_in_every_mode_and_is_off_by_default() {
        let none = FlexInputs::default();
        let running = Observation {
            elec_demand: 1.5,
            ..obs()
        };
        let off = reward(
            Mode::Comfort,
            false,
            &RewardWeights::default(),
            &running,
            &none,
        );
        assert_eq!(off.electricity, 0.0);
        let w = RewardWeights {
            w_electricity: 1.0,
            ..RewardWeights::default()
        };
        for mode in [Mode::Comfort, Mode::Economy, Mode::Environment] {
            let on = reward(mode, false, &w, &running, &none);
            let without = reward(mode, false, &RewardWeights::default(), &running, &none);
            assert!((on.electricity + 0.5).abs() < 1e-12, "1.5 of 3 kW: {on:?}");
            assert!((on.total - without.total + 0.5).abs() < 1e-12);
        }
        let default_json = serde_json::to_value(RewardWeights::default()).unwrap();
        assert!(default_json.get("w_electricity").is_none());
        assert_eq!(serde_json::to_value(w).unwrap()["w_electricity"], 1.0);
    }

    #[test]
    fn flexibility_inside_and_outside() {
        let w = RewardWeights::default();
        let o = obs();
        let mut f = FlexInputs {
            request: true,
            limit_min_kwh: 0.5,
            limit_max_kwh: 1.0,
            forecast_diff_kwh: 0.4,
            ptu_fraction: 0.5,
        };
        // Half-way: bounds 0.25..0.5; 0.4 is inside.
        assert_eq!(reward(Mode::Comfort, true, &w, &o, &f).flexibility, 1.0);
        f.forecast_diff_kwh = 0.0;
        assert!((reward(Mode::Comfort, true, &w, &o, &f).flexibility + 0.5).abs() < 1e-12);
        assert_eq!(reward(Mode::Comfort, false, &w, &o, &f).flexibility, 0.0);
        f.request = false;
        f.forecast_diff_kwh = -0.25;
        assert!((reward(Mode::Comfort, true, &w, &o, &f).flexibility + 0.1).abs() < 1e-12);
    }
}
