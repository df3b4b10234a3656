//! The fit: which parameters, their scaled coordinates, the residuals of a twin's run against the
//! history, Nelder–Mead over them, and the Gauss–Newton covariance at the optimum.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use heatflex_house::{Dataset, HouseParams, WeatherSeries};
use serde::Serialize;

use crate::domain::history::MeterInterval;

use super::{
    FIT_BLOCK_S, INDOOR_SCALE_K, MIN_BLOCK_COVERAGE, Prepared, Thermostat, TwinHour, WARMUP_DAYS,
    WATER_SCALE_K, run_day_by_day, run_twin, stats,
};

/// An energy residual's unit: this share of the mean measured block energy (a block 10 % off
/// weighs as much as one 0.5 K off indoors).
pub const ENERGY_SCALE_SHARE: f64 = 0.1;
/// Nelder–Mead stops after this many iterations, or when the simplex's costs agree to
/// [`SIMPLEX_SD_TOLERANCE`].
pub const MAX_ITERATIONS: u64 = 250;
pub const SIMPLEX_SD_TOLERANCE: f64 = 1e-3;
/// Step of the central differences of the Jacobian, in the scaled coordinates (5 %, or 0.25 K of
/// the curve level).
pub const JACOBIAN_STEP: f64 = 0.05;
/// Flags: a correlation above this is reported; a relative standard error above
/// [`UNIDENTIFIABLE_RELATIVE_SE`] (or a singular information matrix) means the data do not pin
/// the parameter down.
pub const CORRELATION_FLAG: f64 = 0.95;
pub const UNIDENTIFIABLE_RELATIVE_SE: f64 = 0.5;

/// A parameter the calibration may fit, with what it stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fitted {
    /// `transmission_w_per_k`: the envelope's conductance to outdoors (W/K), ventilation
    /// included where the house has no separate air change.
    Transmission,
    /// `heat_capacity_j_per_k`: the lumped heat capacity of the building's mass (J/K).
    HeatCapacity,
    /// One factor scaling the four `window_area_*_m2` (the solar aperture), the orientations'
    /// proportions kept.
    SolarAperture,
    /// `hp_carnot_efficiency`: the heat pump's COP as a share of the Carnot COP (needs heat).
    CarnotEfficiency,
    /// `curve_supply_at_0c_c`: the heating curve's supply temperature at 0 °C outdoors (°C).
    CurveLevel,
}

impl Fitted {
    pub const ALL: [Fitted; 5] = [
        Fitted::Transmission,
        Fitted::HeatCapacity,
        Fitted::SolarAperture,
        Fitted::CarnotEfficiency,
        Fitted::CurveLevel,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Transmission => "transmission_w_per_k",
            Self::HeatCapacity => "heat_capacity_j_per_k",
            Self::SolarAperture => "solar_aperture_factor",
            Self::CarnotEfficiency => "hp_carnot_efficiency",
            Self::CurveLevel => "curve_supply_at_0c_c",
        }
    }

    /// The range the fit searches (in the parameter's unit): wide Swedish single-family ranges.
    pub fn bounds(self) -> (f64, f64) {
        match self {
            Self::Transmission => (20.0, 600.0),
            Self::HeatCapacity => (2e6, 1.5e8),
            Self::SolarAperture => (0.05, 4.0),
            Self::CarnotEfficiency => (0.3, 0.65),
            Self::CurveLevel => (25.0, 60.0),
        }
    }

    /// The parameter's value at scaled coordinate `x` around `base`: a log ratio for the
    /// multiplicative ones, 5 K per unit for the curve level.
    fn value(self, base: &HouseParams, x: f64) -> f64 {
        match self {
            Self::Transmission => base.transmission_w_per_k * x.exp(),
            Self::HeatCapacity => base.heat_capacity_j_per_k * x.exp(),
            Self::SolarAperture => x.exp(),
            Self::CarnotEfficiency => base.hp_carnot_efficiency * x.exp(),
            Self::CurveLevel => base.curve_supply_at_0c_c + 5.0 * x,
        }
    }

    /// d value / d x at `value` (for standard errors in the parameter's unit).
    fn slope(self, value: f64) -> f64 {
        match self {
            Self::CurveLevel => 5.0,
            _ => value,
        }
    }

    fn set(self, p: &mut HouseParams, base: &HouseParams, value: f64) {
        match self {
            Self::Transmission => p.transmission_w_per_k = value,
            Self::HeatCapacity => p.heat_capacity_j_per_k = value,
            Self::SolarAperture => {
                p.window_area_south_m2 = base.window_area_south_m2 * value;
                p.window_area_east_m2 = base.window_area_east_m2 * value;
                p.window_area_west_m2 = base.window_area_west_m2 * value;
                p.window_area_north_m2 = base.window_area_north_m2 * value;
            }
            Self::CarnotEfficiency => p.hp_carnot_efficiency = value,
            Self::CurveLevel => p.curve_supply_at_0c_c = value,
        }
    }
}

/// Which parameters these data can identify, and why the others are held at the base's value.
pub fn choose(prepared: &Prepared) -> (Vec<Fitted>, Vec<(Fitted, String)>) {
    let mut fitted = vec![
        Fitted::Transmission,
        Fitted::HeatCapacity,
        Fitted::SolarAperture,
    ];
    let mut held = Vec::new();
    if prepared.has_heat {
        fitted.push(Fitted::CarnotEfficiency);
    } else {
        held.push((
            Fitted::CarnotEfficiency,
            "held at the base value: without a heat meter the COP scale and the transmission coefficient are confounded (both scale the electricity alike)".to_owned(),
        ));
    }
    if prepared.has_water || prepared.has_indoor {
        fitted.push(Fitted::CurveLevel);
    } else {
        held.push((
            Fitted::CurveLevel,
            "held at the base value: the history has neither water nor indoor temperatures"
                .to_owned(),
        ));
    }
    (fitted, held)
}

/// The house at scaled coordinates `x` of `fitted` (values clamped to their bounds) and how far
/// outside them `x` lay (for a penalty).
pub fn house_at(base: &HouseParams, fitted: &[Fitted], x: &[f64]) -> (HouseParams, f64) {
    let mut p = *base;
    let mut outside = 0.0;
    for (f, xi) in fitted.iter().zip(x) {
        let (lo, hi) = f.bounds();
        let v = f.value(base, *xi);
        let clamped = v.clamp(lo, hi);
        outside += ((v - clamped) / (hi - lo)).powi(2);
        f.set(&mut p, base, clamped);
    }
    (p, outside)
}

/// The blocks of the fit (after the warm-up, before the validation days) and the measured means
/// that scale the energy residuals.
struct Blocks {
    blocks: Vec<std::ops::Range<usize>>,
    energy_scale_kwh: f64,
    heat_scale_kwh: f64,
}

fn blocks(prepared: &Prepared) -> Blocks {
    let per_block = (FIT_BLOCK_S / 3600) as usize;
    let first = (WARMUP_DAYS * 24) as usize;
    let last = (prepared.validation_start_s() / 3600) as usize;
    let blocks: Vec<_> = (first..last)
        .step_by(per_block)
        .map(|s| s..(s + per_block).min(last))
        .filter(|r| {
            let covered: f64 = prepared.hours[r.clone()]
                .iter()
                .map(|h| h.map_or(0.0, |h| h.coverage))
                .sum();
            covered >= MIN_BLOCK_COVERAGE * r.len() as f64
        })
        .collect();
    let mean = |f: &dyn Fn(&MeterInterval) -> Option<f64>| {
        let v: Vec<f64> = blocks
            .iter()
            .map(|r| {
                prepared.hours[r.clone()]
                    .iter()
                    .flatten()
                    .filter_map(|a| f(&a.values))
                    .sum()
            })
            .collect();
        (v.iter().sum::<f64>() / v.len().max(1) as f64).max(1e-6)
    };
    Blocks {
        energy_scale_kwh: ENERGY_SCALE_SHARE * mean(&|h| Some(h.electricity_kwh)),
        heat_scale_kwh: ENERGY_SCALE_SHARE * mean(&|h| h.heat_kwh),
        blocks,
    }
}

/// The scaled residuals of a twin's hours against the history over the fit's blocks.
fn residuals(prepared: &Prepared, b: &Blocks, twin: &[TwinHour]) -> Vec<f64> {
    let mut r = Vec::with_capacity(b.blocks.len() * 3);
    for block in &b.blocks {
        let (mut e_sim, mut e_meas, mut q_sim, mut q_meas, mut heat_n) = (0.0, 0.0, 0.0, 0.0, 0);
        let mut temps: [(f64, usize); 3] = [(0.0, 0); 3];
        for h in block.clone() {
            let Some(m) = prepared.hours[h] else { continue };
            let s = twin[h];
            e_sim += s.electricity_kwh * m.coverage;
            e_meas += m.values.electricity_kwh;
            if let Some(q) = m.values.heat_kwh {
                q_sim += s.heat_kwh * m.coverage;
                q_meas += q;
                heat_n += 1;
            }
            for (slot, (measured, simulated, scale)) in temps.iter_mut().zip([
                (m.values.indoor_c, s.indoor_c, INDOOR_SCALE_K),
                (m.values.tank_c, s.tank_c, WATER_SCALE_K),
                (m.values.supply_c, s.supply_c, WATER_SCALE_K),
            ]) {
                if let Some(v) = measured {
                    slot.0 += (simulated - v) / scale;
                    slot.1 += 1;
                }
            }
        }
        r.push((e_sim - e_meas) / b.energy_scale_kwh);
        if heat_n > 0 {
            r.push((q_sim - q_meas) / b.heat_scale_kwh);
        }
        for (sum, n) in temps {
            if n > 0 {
                r.push(sum / n as f64);
            }
        }
    }
    r
}

/// The fit's problem: runs of the twin at scaled coordinates, counted for progress.
pub struct Problem<'a> {
    pub prepared: &'a Prepared,
    pub base: HouseParams,
    pub fitted: Vec<Fitted>,
    pub weather: Arc<WeatherSeries>,
    pub data: &'a Dataset,
    pub watch: &'a super::Watch,
    blocks: Blocks,
    /// The thermostat the twin runs with while fitting.
    pub thermostat: Thermostat,
}

impl<'a> Problem<'a> {
    pub fn new(
        prepared: &'a Prepared,
        base: HouseParams,
        fitted: Vec<Fitted>,
        weather: Arc<WeatherSeries>,
        (data, watch): (&'a Dataset, &'a super::Watch),
    ) -> Self {
        Self {
            blocks: blocks(prepared),
            prepared,
            base,
            fitted,
            weather,
            data,
            watch,
            thermostat: Thermostat::Hysteresis,
        }
    }

    /// Blocks of the fit.
    pub fn block_count(&self) -> usize {
        self.blocks.blocks.len()
    }

    /// The scaled residuals at `x`, and the penalty for lying outside the bounds.
    pub fn residuals_at(&self, x: &[f64]) -> anyhow::Result<(Vec<f64>, f64)> {
        if self.watch.cancelled.load(Ordering::Relaxed) {
            anyhow::bail!("the calibration was cancelled");
        }
        let (house, outside) = house_at(&self.base, &self.fitted, x);
        self.watch.runs.fetch_add(1, Ordering::Relaxed);
        let twin = run_twin(
            self.prepared,
            &house,
            (&self.weather, self.data),
            self.thermostat,
        )?;
        Ok((residuals(self.prepared, &self.blocks, &twin), outside))
    }
}

impl CostFunction for Problem<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, x: &Self::Param) -> Result<f64, argmin::core::Error> {
        let (r, outside) = self.residuals_at(x)?;
        Ok(r.iter().map(|v| v * v).sum::<f64>() + 1e4 * outside)
    }
}

/// A fitted value with its standard error and flags.
#[derive(Debug, Clone, Serialize)]
pub struct FittedValue {
    pub name: &'static str,
    pub meaning: Fitted,
    pub value: f64,
    pub base: f64,
    /// Standard error in the parameter's unit (`None`: the information matrix is singular).
    pub standard_error: Option<f64>,
    pub at_bound: bool,
    /// The other fitted parameters correlated above [`CORRELATION_FLAG`] with this one.
    pub correlated_with: Vec<&'static str>,
    pub identifiable: bool,
}

/// The optimum: scaled coordinates, cost, iterations, and the fitted values with their errors.
pub struct Optimum {
    pub x: Vec<f64>,
    pub cost: f64,
    pub iterations: u64,
    pub residual_count: usize,
    pub values: Vec<FittedValue>,
    /// Correlation matrix of the fitted parameters (rows and columns in `values` order).
    pub correlation: Vec<Vec<f64>>,
}

/// Nelder–Mead from the base house with the problem's thermostat: the best point, its cost, the
/// iterations, and the problem back.
fn nelder_mead(problem: Problem<'_>) -> anyhow::Result<(Vec<f64>, f64, u64, Problem<'_>)> {
    let n = problem.fitted.len();
    let mut simplex = vec![vec![0.0; n]];
    for i in 0..n {
        let mut v = vec![0.0; n];
        v[i] = 0.2;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex).with_sd_tolerance(SIMPLEX_SD_TOLERANCE)?;
    let mut result = Executor::new(problem, solver)
        .configure(|state| state.max_iters(MAX_ITERATIONS))
        .run()?;
    let state = result.state();
    let x = state
        .get_best_param()
        .cloned()
        .ok_or_else(|| anyhow::anyhow!("the optimiser returned no parameters"))?;
    let (cost, iterations) = (state.get_best_cost(), state.get_iter());
    let problem = result
        .problem
        .problem
        .take()
        .expect("the problem is returned");
    Ok((x, cost, iterations, problem))
}

/// How a fit was chosen: each thermostat's fit scored on the fitting days, predicted day by day
/// with the house's own (hysteresis) thermostat as the validation days are.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Selection {
    pub thermostat: Thermostat,
    /// Daily electricity CV(RMSE) on the fitting days, predicted day by day, of the fit on the
    /// hysteresis (%).
    pub hysteresis_fit_daily_cv_rmse_pct: f64,
    /// The same of the fit on the band-proportional thermostat (%).
    pub band_proportional_fit_daily_cv_rmse_pct: f64,
}

/// Two fits from the base house, one with the twin on the house's own hysteresis thermostat and
/// one on the band-proportional thermostat; the one whose twin predicts the fitting days better
/// day by day (daily electricity CV(RMSE), the twin on the hysteresis) is kept, and the
/// covariance is taken at its optimum.
pub fn optimise(problem: Problem<'_>) -> anyhow::Result<(Optimum, Selection)> {
    let (hysteresis, hysteresis_cost, hysteresis_iterations, mut problem) = nelder_mead(problem)?;
    problem.thermostat = Thermostat::BandProportional;
    let (proportional, proportional_cost, proportional_iterations, mut problem) =
        nelder_mead(problem)?;
    let fit_days = WARMUP_DAYS..problem.prepared.days - problem.prepared.validate_days;
    let score = |x: &[f64]| -> anyhow::Result<f64> {
        let (house, _) = house_at(&problem.base, &problem.fitted, x);
        let inputs = (&problem.weather, problem.data);
        let (hours, _) = run_day_by_day(problem.prepared, &house, inputs, fit_days.clone())?;
        Ok(stats::over_days(problem.prepared, &hours, fit_days.clone()).daily_cv_rmse_pct)
    };
    let (hysteresis_score, proportional_score) = (score(&hysteresis)?, score(&proportional)?);
    let (thermostat, x, cost) = if proportional_score < hysteresis_score {
        (
            Thermostat::BandProportional,
            proportional,
            proportional_cost,
        )
    } else {
        (Thermostat::Hysteresis, hysteresis, hysteresis_cost)
    };
    problem.thermostat = thermostat;
    let iterations = hysteresis_iterations + proportional_iterations;
    let optimum = covariance(&problem, x, cost, iterations)?;
    let selection = Selection {
        thermostat,
        hysteresis_fit_daily_cv_rmse_pct: hysteresis_score,
        band_proportional_fit_daily_cv_rmse_pct: proportional_score,
    };
    Ok((optimum, selection))
}

fn covariance(
    problem: &Problem<'_>,
    x: Vec<f64>,
    cost: f64,
    iterations: u64,
) -> anyhow::Result<Optimum> {
    let n = x.len();
    let (r0, _) = problem.residuals_at(&x)?;
    let m = r0.len();
    let mut jacobian = vec![vec![0.0; n]; m];
    for j in 0..n {
        let mut plus = x.clone();
        let mut minus = x.clone();
        plus[j] += JACOBIAN_STEP;
        minus[j] -= JACOBIAN_STEP;
        let (rp, _) = problem.residuals_at(&plus)?;
        let (rm, _) = problem.residuals_at(&minus)?;
        for i in 0..m {
            jacobian[i][j] = (rp[i] - rm[i]) / (2.0 * JACOBIAN_STEP);
        }
    }
    let mut jtj = vec![vec![0.0; n]; n];
    for row in &jacobian {
        for a in 0..n {
            for b in 0..n {
                jtj[a][b] += row[a] * row[b];
            }
        }
    }
    let ssr: f64 = r0.iter().map(|v| v * v).sum();
    let s2 = ssr / (m.saturating_sub(n)).max(1) as f64;
    let inverse = invert(&jtj);
    let (house, _) = house_at(&problem.base, &problem.fitted, &x);
    let mut correlation = vec![vec![f64::NAN; n]; n];
    if let Some(inv) = &inverse {
        for a in 0..n {
            for b in 0..n {
                correlation[a][b] = inv[a][b] / (inv[a][a] * inv[b][b]).sqrt();
            }
        }
    }
    let values = problem
        .fitted
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let value = value_of(*f, &house, &problem.base);
            let base = value_of(*f, &problem.base, &problem.base);
            let standard_error = inverse
                .as_ref()
                .map(|inv| (s2 * inv[i][i]).max(0.0).sqrt() * f.slope(value));
            let (lo, hi) = f.bounds();
            let at_bound =
                (value - lo).abs() < 0.01 * (hi - lo) || (hi - value).abs() < 0.01 * (hi - lo);
            let correlated_with = (0..n)
                .filter(|j| *j != i && correlation[i][*j].abs() > CORRELATION_FLAG)
                .map(|j| problem.fitted[j].name())
                .collect();
            let relative = standard_error.map(|se| match f {
                Fitted::CurveLevel => se / 10.0,
                _ => se / value.abs().max(1e-12),
            });
            FittedValue {
                name: f.name(),
                meaning: *f,
                value,
                base,
                standard_error,
                at_bound,
                correlated_with,
                identifiable: relative
                    .is_some_and(|r| r.is_finite() && r <= UNIDENTIFIABLE_RELATIVE_SE),
            }
        })
        .collect();
    Ok(Optimum {
        x,
        cost,
        iterations,
        residual_count: m,
        values,
        correlation,
    })
}

/// The value of `f` in a house (the aperture as a factor on `base`'s windows).
pub fn value_of(f: Fitted, house: &HouseParams, base: &HouseParams) -> f64 {
    match f {
        Fitted::Transmission => house.transmission_w_per_k,
        Fitted::HeatCapacity => house.heat_capacity_j_per_k,
        Fitted::SolarAperture => {
            let total = |p: &HouseParams| {
                p.window_area_south_m2
                    + p.window_area_east_m2
                    + p.window_area_west_m2
                    + p.window_area_north_m2
            };
            total(house) / total(base).max(1e-12)
        }
        Fitted::CarnotEfficiency => house.hp_carnot_efficiency,
        Fitted::CurveLevel => house.curve_supply_at_0c_c,
    }
}

/// The inverse of a small symmetric matrix by Gauss–Jordan elimination with partial pivoting;
/// `None` when it is singular (relative to its largest diagonal entry).
fn invert(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let scale = (0..n).map(|i| a[i][i].abs()).fold(0.0, f64::max);
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    let mut m: Vec<Vec<f64>> = a
        .iter()
        .enumerate()
        .map(|(i, row)| {
            let mut r = row.clone();
            r.extend((0..n).map(|j| if i == j { 1.0 } else { 0.0 }));
            r
        })
        .collect();
    for col in 0..n {
        let pivot = (col..n).max_by(|x, y| m[*x][col].abs().total_cmp(&m[*y][col].abs()))?;
        if m[pivot][col].abs() < 1e-12 * scale {
            return None;
        }
        m.swap(col, pivot);
        let p = m[col][col];
        for v in m[col].iter_mut() {
            *v /= p;
        }
        for row in 0..n {
            if row != col {
                let factor = m[row][col];
                if factor != 0.0 {
                    let pivot_row = m[col].clone();
                    for (v, pv) in m[row].iter_mut().zip(pivot_row) {
                        *v -= factor * pv;
                    }
                }
            }
        }
    }
    Some(m.into_iter().map(|r| r[n..].to_vec()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_inverse_inverts_and_a_singular_matrix_has_none() {
        let a = vec![
            vec![4.0, 1.0, 0.5],
            vec![1.0, 3.0, 0.2],
            vec![0.5, 0.2, 2.0],
        ];
        let inv = invert(&a).unwrap();
        for (i, row) in a.iter().enumerate() {
            for j in 0..3 {
                let v: f64 = row.iter().zip(&inv).map(|(x, r)| x * r[j]).sum();
                assert!(
                    (v - if i == j { 1.0 } else { 0.0 }).abs() < 1e-12,
                    "{i}{j}: {v}"
                );
            }
        }
        assert!(invert(&[vec![1.0, 2.0], vec![2.0, 4.0]]).is_none());
    }

    #[test]
    fn coordinates_map_to_values_within_bounds() {
        let base = HouseParams::default();
        let fitted = Fitted::ALL.to_vec();
        let (p, outside) = house_at(&base, &fitted, &[0.0; 5]);
        assert_eq!(p, base);
        assert_eq!(outside, 0.0);
        let (p, outside) = house_at(&base, &fitted, &[10.0, 0.0, 0.0, 0.0, 2.0]);
        assert_eq!(p.transmission_w_per_k, 600.0);
        assert_eq!(p.curve_supply_at_0c_c, 50.0);
        assert!(outside > 0.0);
        let (p, _) = house_at(&base, &[Fitted::SolarAperture], &[2f64.ln()]);
        assert!((value_of(Fitted::SolarAperture, &p, &base) - 2.0).abs() < 1e-12);
        assert!((p.window_area_south_m2 - 2.0 * base.window_area_south_m2).abs() < 1e-12);
    }
}
