//! The perfect-foresight optimum on the twin: dynamic programming over the indoor and tank
//! temperatures (and whether the compressor runs), backwards over every control step of the
//! period with the weather and prices known in advance, in the controllers' own action space
//! (heating-curve offset and pump modulation, so the heat pump's PI loop, its dead band and its
//! COP's dependence on tank temperature and speed are what the optimum works with).
//!
//! Transitions come from the plant itself ([`NativePlant`], one control step from each grid
//! state under each action, on a grid of outdoor temperatures; the sun's heat is added to the
//! indoor temperature). The controller then acts on the real twin closed-loop: at each step it
//! simulates every action one control step from the state it observes, on the true weather,
//! and takes the one whose cost plus the value of where it lands is least. Grids, margins and
//! the penalty are [`OptimumSettings`]; how close this gets to the optimum: `docs/policies.md`.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

use sha2::{Digest, Sha256};

use heatflex_house::{
    HouseParams, NativePlant, Plant, PlantInput, Signals, WeatherSeries, heating_curve_c,
};

use crate::action::Action;
use crate::controller::{Controller, ControllerError};
use crate::flex::CongestionSchedule;
use crate::observation::Observation;
use crate::period::{COMMUNICATION_STEP_S, CONTROL_STEP_S, Period, STEPS_PER_CONTROL};

/// What the optimum minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// The heat pump's electricity cost (SEK) at the hour's spot price (the KPI
    /// `total_cost_sek`).
    Cost,
    /// The heat pump's electricity (kWh, the KPI `total_electricity_kwh`).
    Energy,
}

impl Objective {
    /// The controller name of each objective.
    pub const NAMES: [&'static str; 2] = ["optimum-cost", "optimum-energy"];

    pub fn from_controller_name(name: &str) -> Option<Self> {
        match name {
            "optimum-cost" => Some(Self::Cost),
            "optimum-energy" => Some(Self::Energy),
            _ => None,
        }
    }

    pub fn controller_name(self) -> &'static str {
        match self {
            Self::Cost => Self::NAMES[0],
            Self::Energy => Self::NAMES[1],
        }
    }
}

/// An evenly spaced grid `lo, lo + step, …` of `n` points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    pub lo: f64,
    pub step: f64,
    pub n: usize,
}

impl Axis {
    fn at(self, i: usize) -> f64 {
        self.lo + self.step * i as f64
    }

    /// The cell `x` lies in and its place in it (0..=1), clamped to the grid.
    #[inline]
    fn locate(self, x: f64) -> (usize, f64) {
        let u = ((x - self.lo) / self.step).clamp(0.0, (self.n - 1) as f64);
        let i = (u as usize).min(self.n - 2);
        (i, u - i as f64)
    }
}

/// The optimiser's named choices (`docs/policies.md`, "The optimum").
#[derive(Debug, Clone, PartialEq)]
pub struct OptimumSettings {
    /// Indoor temperature grid (°C): the band and a margin either side for the penalty to act on.
    pub indoor_c: Axis,
    /// Tank temperature grid (°C): from below the lowest heating-curve setpoint to the heat
    /// pump's highest.
    pub tank_c: Axis,
    /// Outdoor temperatures the transitions are computed at (°C), interpolated between.
    pub outdoor_c: Axis,
    /// Levels of the running compressor's PI integral part (speed) the values are kept at: what
    /// the PI loop has wound up to decides the speed, and the speed the COP.
    pub integral_levels: usize,
    /// Pump modulations the optimum chooses from (tenths); the offsets are all seven.
    pub pump_tenths: Vec<u8>,
    /// The comfort band the indoor temperature must stay in (°C).
    pub band_c: (f64, f64),
    /// Objective units per kelvin outside the band per control step: large enough that leaving
    /// the band never pays (an hour 0.1 K outside costs 12 kWh or SEK).
    pub band_penalty_per_k_step: f64,
    /// Objective units per kWh outside a flexibility request's bounds (a plan that answers
    /// requests): 20 times the energy objective's weight and above every 2024 SE3 hourly price
    /// (the highest is 8.14 SEK/kWh), so the plan delivers unless that costs more than about
    /// 0.17 K·h outside the band per kWh (an hour 0.1 K outside costs 12).
    pub request_penalty_per_kwh: f64,
}

impl Default for OptimumSettings {
    fn default() -> Self {
        Self {
            indoor_c: Axis {
                lo: 19.6,
                step: 0.1,
                n: 29,
            },
            tank_c: Axis {
                lo: 15.0,
                step: 1.0,
                n: 49,
            },
            outdoor_c: Axis {
                lo: -34.0,
                step: 2.0,
                n: 28,
            },
            integral_levels: 2,
            pump_tenths: vec![0, 2, 4, 6, 8, 10],
            band_c: (20.0, 22.0),
            band_penalty_per_k_step: 10.0,
            request_penalty_per_kwh: 20.0,
        }
    }
}

/// Where one action takes one grid state in one control step.
#[derive(Debug, Clone, Copy, Default)]
struct Transition {
    indoor_c: f32,
    tank_c: f32,
    electricity_kwh: f32,
    running: bool,
    integral: f32,
}

/// What a control step of the period brings: its outdoor row and the objective's weight.
#[derive(Debug, Clone, Copy)]
struct StageInputs {
    row: usize,
    row_frac: f64,
    /// Indoor warming by the sun over the step (K).
    solar_k: f64,
    /// Objective units per kWh (the price for cost, 1 for energy).
    weight: f64,
    /// The step's share of a requested ISP's energy bounds (kWh), when it lies in one.
    requested_kwh: Option<(f64, f64)>,
}

impl StageInputs {
    /// What `kwh` of the heat pump's electricity in this step costs: its weight, and the
    /// request's penalty on what lies outside the step's share of the requested bounds.
    #[inline]
    fn electricity_cost(&self, kwh: f64, request_penalty_per_kwh: f64) -> f64 {
        let outside = self
            .requested_kwh
            .map_or(0.0, |(lo, hi)| (kwh - hi).max(0.0) + (lo - kwh).max(0.0));
        kwh * self.weight + request_penalty_per_kwh * outside
    }
}

/// The share of a requested ISP's bounds of the control step starting at `t` (s), if it lies in
/// a requested ISP of `requests`: the bounds spread evenly over the ISP's control steps (the
/// programme keeps no energy per ISP in its state; the delivery guard holds the ISP's sum).
fn requested_step_kwh(requests: Option<&CongestionSchedule>, t: f64) -> Option<(f64, f64)> {
    let r = requests?;
    let since = t - r.start_s as f64;
    if since < 0.0 {
        return None;
    }
    let index = (since / r.ptu_s as f64).floor() as usize;
    let isp = r.congested.iter().find(|c| c.index == index)?;
    let share = CONTROL_STEP_S / r.ptu_s as f64;
    Some((isp.min_energy_kwh * share, isp.max_energy_kwh * share))
}

/// Stages per stored value function: the values in between are recomputed when needed.
const STAGES_PER_CHECKPOINT: usize = 12;

/// The longest plan whose every stage's values are kept (control steps; 7 MB for 35 h): an MPC's
/// plans then need no recomputation as they are followed, a season's keep checkpoints only.
const STAGES_KEPT_WHOLE: usize = 600;

/// Where every action takes every grid state in one control step, per outdoor temperature of
/// the grid (a row, computed the first time a plan needs it): the house's dynamics as the
/// optimiser sees them, shared by every plan of the same house and settings.
pub struct Transitions {
    params: HouseParams,
    settings: OptimumSettings,
    actions: Vec<Action>,
    rows: Vec<OnceLock<Vec<Transition>>>,
}

impl std::fmt::Debug for Transitions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Transitions")
            .field("settings", &self.settings)
            .field("actions", &self.actions.len())
            .finish()
    }
}

impl Transitions {
    pub fn new(params: HouseParams, settings: OptimumSettings) -> Result<Self, String> {
        params.validate().map_err(|e| e.to_string())?;
        let actions = (-3..=3)
            .flat_map(|offset| {
                settings
                    .pump_tenths
                    .iter()
                    .map(move |&tenths| Action::from_offset_and_tenths(offset, tenths))
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| e.to_string())?;
        Ok(Self {
            rows: (0..settings.outdoor_c.n).map(|_| OnceLock::new()).collect(),
            params,
            settings,
            actions,
        })
    }

    /// Computes the rows not computed yet among `rows`, side by side.
    fn ensure(&self, rows: &[usize]) -> Result<(), String> {
        let missing: Vec<usize> = rows
            .iter()
            .copied()
            .filter(|&r| self.rows[r].get().is_none())
            .collect();
        let tables = std::thread::scope(|scope| {
            let handles: Vec<_> = missing
                .iter()
                .map(|&row| {
                    scope.spawn(move || (row, self.row_table(self.settings.outdoor_c.at(row))))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a transition table's thread panicked"))
                .collect::<Vec<_>>()
        });
        for (row, table) in tables {
            let _ = self.rows[row].set(table?);
        }
        Ok(())
    }

    fn row(&self, row: usize) -> &[Transition] {
        self.rows[row]
            .get()
            .expect("the rows of every stage are computed before its values")
    }

    /// Compressor layers: off, then running at each integral level.
    fn layers(&self) -> usize {
        1 + self.settings.integral_levels
    }

    fn state_count(&self) -> usize {
        self.layers() * self.settings.indoor_c.n * self.settings.tank_c.n
    }

    fn state_index(&self, layer: usize, indoor: usize, tank: usize) -> usize {
        (layer * self.settings.indoor_c.n + indoor) * self.settings.tank_c.n + tank
    }

    /// The integral levels' axis, from the minimum speed to full speed.
    fn integral_axis(&self) -> Axis {
        let lo = self.params.hp_min_speed;
        let n = self.settings.integral_levels.max(2);
        Axis {
            lo,
            step: (1.0 - lo) / (n - 1) as f64,
            n,
        }
    }

    /// Every grid state under every action for one control step at a constant `outdoor_c`
    /// without sun, by the plant.
    fn row_table(&self, outdoor_c: f64) -> Result<Vec<Transition>, String> {
        let s = &self.settings;
        let weather = Arc::new(WeatherSeries::constant(outdoor_c, 0.0, [0.0; 4]));
        let base = NativePlant::new(self.params, weather, 0.0).map_err(|e| e.to_string())?;
        let mut table = vec![Transition::default(); self.state_count() * self.actions.len()];
        let integral = self.integral_axis();
        for layer in 0..self.layers() {
            for i in 0..s.indoor_c.n {
                for j in 0..s.tank_c.n {
                    let state = self.state_index(layer, i, j);
                    for (a, action) in self.actions.iter().enumerate() {
                        let mut plant = base.clone();
                        plant.set_state(s.indoor_c.at(i), s.tank_c.at(j), layer > 0);
                        if layer > 0 {
                            plant.set_compressor_integral(integral.at(layer - 1));
                        }
                        let (transition, _) =
                            control_step(&mut plant, &self.params, outdoor_c, *action)?;
                        table[state * self.actions.len() + a] = transition;
                    }
                }
            }
        }
        Ok(table)
    }

    /// The penalty of ending a step at `indoor_c`.
    #[inline]
    fn penalty(&self, indoor_c: f64) -> f64 {
        let (lo, hi) = self.settings.band_c;
        self.settings.band_penalty_per_k_step
            * ((lo - indoor_c).max(0.0) + (indoor_c - hi).max(0.0))
    }

    /// `values` (by state) at an off-grid point, bilinear in the two temperatures and, for a
    /// running compressor `(running, integral)`, linear in the integral.
    #[inline]
    fn value_at(
        &self,
        values: &[f32],
        indoor_c: f64,
        tank_c: f64,
        (running, integral): (bool, f64),
    ) -> f64 {
        let s = &self.settings;
        let (i, fi) = s.indoor_c.locate(indoor_c);
        let (j, fj) = s.tank_c.locate(tank_c);
        let plane = |layer| {
            let at = |i, j| values[self.state_index(layer, i, j)] as f64;
            let low = at(i, j) * (1.0 - fj) + at(i, j + 1) * fj;
            let high = at(i + 1, j) * (1.0 - fj) + at(i + 1, j + 1) * fj;
            low * (1.0 - fi) + high * fi
        };
        if !running {
            return plane(0);
        }
        let (l, fl) = self.integral_axis().locate(integral);
        plane(1 + l) * (1.0 - fl) + plane(2 + l) * fl
    }
}

/// Solved plans kept for reuse, the last used at the back, by a digest of everything a plan is
/// made of: the MPC of one house plans the same day alike for its warm-up, its run without
/// requests, each dispatch to the house and each option of a request (`MpcController`).
#[derive(Debug)]
pub struct PlanCache {
    capacity: usize,
    plans: Mutex<VecDeque<([u8; 32], Arc<OptimumPlan>)>>,
    solved: AtomicUsize,
}

impl PlanCache {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity: capacity.max(1),
            plans: Mutex::default(),
            solved: AtomicUsize::new(0),
        }
    }

    /// Plans held.
    pub fn len(&self) -> usize {
        self.plans.lock().map_or(0, |p| p.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Plans solved and kept here so far.
    pub fn solved(&self) -> usize {
        self.solved.load(Ordering::Relaxed)
    }

    fn get(&self, key: &[u8; 32]) -> Option<Arc<OptimumPlan>> {
        let mut plans = self.plans.lock().ok()?;
        let i = plans.iter().position(|(k, _)| k == key)?;
        let entry = plans.remove(i)?;
        let plan = Arc::clone(&entry.1);
        plans.push_back(entry);
        Some(plan)
    }

    fn put(&self, key: [u8; 32], plan: Arc<OptimumPlan>) {
        self.solved.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut plans) = self.plans.lock() {
            if plans.len() >= self.capacity {
                plans.pop_front();
            }
            plans.push_back((key, plan));
        }
    }
}

/// SHA-256 of a plan's inputs: the house and settings, objective and period, each hour's weather
/// over the period (what the controller's look-ahead steps on) and every stage's inputs.
fn plan_key(plan: &OptimumPlan) -> [u8; 32] {
    let (transitions, period) = (&plan.transitions, plan.period);
    let mut hash = Sha256::new();
    hash.update(format!(
        "{:?}|{:?}|{:?}|{period:?}",
        transitions.params, transitions.settings, plan.objective
    ));
    let mut number = |x: f64| hash.update(x.to_bits().to_le_bytes());
    let (first_hour, last_hour) = (period.start_s / 3600, (period.end_s + 3599) / 3600);
    for h in first_hour..=last_hour {
        let t = (h * 3600) as f64;
        number(plan.weather.temperature_c(t));
        number(plan.weather.ghi_w_m2(t + 1800.0));
        for f in plan.weather.facade_w_m2(t + 1800.0) {
            number(f);
        }
    }
    for stage in &plan.stages {
        number(stage.row as f64);
        number(stage.row_frac);
        number(stage.solar_k);
        number(stage.weight);
        let (lo, hi) = stage.requested_kwh.unwrap_or((f64::NAN, f64::NAN));
        number(lo);
        number(hi);
    }
    hash.finalize().into()
}

/// The solved optimum of one house over one period, for one objective, on one weather (the true
/// one, or a forecast).
pub struct OptimumPlan {
    objective: Objective,
    transitions: Arc<Transitions>,
    weather: Arc<WeatherSeries>,
    period: Period,
    stages: Vec<StageInputs>,
    /// Stages from one stored value function to the next: 1, or [`STAGES_PER_CHECKPOINT`] for a
    /// plan longer than [`STAGES_KEPT_WHOLE`].
    stride: usize,
    /// Value functions at every `stride`-th stage and at the end.
    checkpoints: Vec<Vec<f32>>,
    /// The values at the first stage, by state.
    start_values: Vec<f32>,
}

impl std::fmt::Debug for OptimumPlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OptimumPlan")
            .field("objective", &self.objective)
            .field("period", &self.period)
            .field("stages", &self.stages.len())
            .finish()
    }
}

impl OptimumPlan {
    /// Solves the optimum of `objective` for the house `params` on `weather` and `signals` over
    /// `period`.
    pub fn solve(
        objective: Objective,
        settings: OptimumSettings,
        params: HouseParams,
        weather: Arc<WeatherSeries>,
        signals: &Signals,
        period: Period,
    ) -> Result<Self, ControllerError> {
        let transitions = Transitions::new(params, settings).map_err(|reason| ControllerError {
            controller: objective.controller_name().to_owned(),
            reason,
        })?;
        Self::solve_on(
            Arc::new(transitions),
            objective,
            weather,
            (signals, None),
            period,
        )
    }

    /// [`OptimumPlan::solve`] with the house's transitions at hand (computing the rows it lacks),
    /// answering `requests` when given (their bounds in the objective, at
    /// [`OptimumSettings::request_penalty_per_kwh`]).
    pub fn solve_on(
        transitions: Arc<Transitions>,
        objective: Objective,
        weather: Arc<WeatherSeries>,
        inputs: (&Signals, Option<&CongestionSchedule>),
        period: Period,
    ) -> Result<Self, ControllerError> {
        Self::unsolved(transitions, objective, weather, inputs, period)?.solved()
    }

    /// [`OptimumPlan::solve_on`], taken from `kept` when a plan of the same inputs (house,
    /// settings, objective, period, and every step's weather, weight and requested bounds) was
    /// solved before, and kept there when solved here.
    pub fn solve_kept(
        kept: &PlanCache,
        transitions: Arc<Transitions>,
        objective: Objective,
        weather: Arc<WeatherSeries>,
        inputs: (&Signals, Option<&CongestionSchedule>),
        period: Period,
    ) -> Result<Arc<Self>, ControllerError> {
        let plan = Self::unsolved(transitions, objective, weather, inputs, period)?;
        let key = plan_key(&plan);
        if let Some(solved) = kept.get(&key) {
            return Ok(solved);
        }
        let solved = Arc::new(plan.solved()?);
        kept.put(key, Arc::clone(&solved));
        Ok(solved)
    }

    fn fail(objective: Objective, reason: String) -> ControllerError {
        ControllerError {
            controller: objective.controller_name().to_owned(),
            reason,
        }
    }

    /// The plan's stages (each control step's outdoor row, sun, weight and requested bounds), its
    /// values not yet solved.
    fn unsolved(
        transitions: Arc<Transitions>,
        objective: Objective,
        weather: Arc<WeatherSeries>,
        (signals, requests): (&Signals, Option<&CongestionSchedule>),
        period: Period,
    ) -> Result<Self, ControllerError> {
        let fail = |reason: String| Self::fail(objective, reason);
        let params = transitions.params;
        let probe = NativePlant::new(params, Arc::clone(&weather), period.start_s as f64)
            .map_err(|e| fail(e.to_string()))?;
        let n = period.control_steps();
        if !n.is_multiple_of(STAGES_PER_CHECKPOINT) {
            return Err(fail(format!(
                "a period of whole hours is needed ({n} control steps)"
            )));
        }
        let outdoor = transitions.settings.outdoor_c;
        let stages: Vec<StageInputs> = (0..n)
            .map(|k| {
                let t = period.start_s as f64 + k as f64 * CONTROL_STEP_S;
                let (row, row_frac) = outdoor.locate(weather.temperature_c(t));
                let solar_w = probe.solar_gain_w(t + 0.5 * CONTROL_STEP_S);
                StageInputs {
                    row,
                    row_frac,
                    solar_k: solar_w * CONTROL_STEP_S / params.heat_capacity_j_per_k,
                    weight: match objective {
                        Objective::Cost => signals.price_sek_per_kwh(t),
                        Objective::Energy => 1.0,
                    },
                    requested_kwh: requested_step_kwh(requests, t),
                }
            })
            .collect();
        Ok(Self {
            objective,
            transitions,
            weather,
            period,
            stages,
            stride: if n <= STAGES_KEPT_WHOLE {
                1
            } else {
                STAGES_PER_CHECKPOINT
            },
            checkpoints: Vec::new(),
            start_values: Vec::new(),
        })
    }

    /// This plan with its values: backwards from nothing owed at the end, keeping every
    /// checkpoint's.
    fn solved(mut self) -> Result<Self, ControllerError> {
        let mut needed: Vec<usize> = self
            .stages
            .iter()
            .flat_map(|s| [s.row, s.row + 1])
            .collect();
        needed.sort_unstable();
        needed.dedup();
        self.transitions
            .ensure(&needed)
            .map_err(|reason| Self::fail(self.objective, reason))?;
        let n = self.stages.len();
        let stride = self.stride;
        let mut values = vec![0.0f32; self.transitions.state_count()];
        let mut checkpoints = vec![Vec::new(); n / stride + 1];
        checkpoints[n / stride] = values.clone();
        for k in (0..n).rev() {
            values = self.backward_step(k, &values);
            if k.is_multiple_of(stride) {
                checkpoints[k / stride] = values.clone();
            }
        }
        self.start_values = values;
        self.checkpoints = checkpoints;
        Ok(self)
    }

    pub fn objective(&self) -> Objective {
        self.objective
    }

    /// The objective the optimum expects from `indoor_c`, `tank_c` (compressor off) at the start.
    pub fn expected_from_start(&self, indoor_c: f64, tank_c: f64) -> f64 {
        self.transitions
            .value_at(&self.start_values, indoor_c, tank_c, (false, 0.0))
    }

    /// The values at stage `k` from those at `k + 1`.
    fn backward_step(&self, k: usize, next: &[f32]) -> Vec<f32> {
        let stage = self.stages[k];
        let tr = &*self.transitions;
        let (low, high) = (tr.row(stage.row), tr.row(stage.row + 1));
        let actions = tr.actions.len();
        let states = tr.state_count();
        let request_penalty = tr.settings.request_penalty_per_kwh;
        let mut values = vec![0.0f32; states];
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        let chunk = states.div_ceil(threads);
        std::thread::scope(|scope| {
            for (c, out) in values.chunks_mut(chunk).enumerate() {
                scope.spawn(move || {
                    for (o, value) in out.iter_mut().enumerate() {
                        let state = c * chunk + o;
                        let mut best = f64::INFINITY;
                        for a in 0..actions {
                            let (l, h) = (low[state * actions + a], high[state * actions + a]);
                            let f = stage.row_frac;
                            let lerp = |x: f32, y: f32| x as f64 * (1.0 - f) + y as f64 * f;
                            let indoor = lerp(l.indoor_c, h.indoor_c) + stage.solar_k;
                            let tank = lerp(l.tank_c, h.tank_c);
                            let near = if f < 0.5 { l } else { h };
                            let compressor = (near.running, near.integral as f64);
                            let kwh = lerp(l.electricity_kwh, h.electricity_kwh);
                            let cost = stage.electricity_cost(kwh, request_penalty)
                                + tr.penalty(indoor)
                                + tr.value_at(next, indoor, tank, compressor);
                            best = best.min(cost);
                        }
                        *value = best as f32;
                    }
                });
            }
        });
        values
    }

    /// The values at stages `first + 1 ..= first + stride` of checkpoint block
    /// `block` (`first` its first stage), recomputed backwards from the next checkpoint.
    fn block_values(&self, block: usize) -> Vec<Vec<f32>> {
        let stride = self.stride;
        let first = block * stride;
        let mut out = vec![Vec::new(); stride];
        out[stride - 1] = self.checkpoints[block + 1].clone();
        for m in (0..stride - 1).rev() {
            out[m] = self.backward_step(first + 1 + m, &out[m + 1]);
        }
        out
    }
}

/// One control step of `plant` under `action` (the env's communication steps); where it ends.
fn control_step(
    plant: &mut NativePlant,
    params: &HouseParams,
    outdoor_c: f64,
    action: Action,
) -> Result<(Transition, f64), String> {
    let input = PlantInput {
        hp_set_c: heating_curve_c(params, outdoor_c, action.offset_steps()),
        pump_modulation: action.pump_modulation(),
    };
    let start = plant.ledger();
    let mut m = plant.measurements();
    for _ in 0..STEPS_PER_CONTROL {
        m = plant
            .step(input, COMMUNICATION_STEP_S)
            .map_err(|e| e.to_string())?;
    }
    let end = plant.ledger();
    let (running, integral) = plant.compressor();
    // The heat pump's electricity, as the KPIs count it (the circulation pump's is apart).
    let electricity_j = end.hp_electric_j - start.hp_electric_j;
    let kwh = electricity_j / 3.6e6;
    Ok((
        Transition {
            indoor_c: m.indoor_c as f32,
            tank_c: m.tank_c as f32,
            electricity_kwh: kwh as f32,
            running,
            integral: integral as f32,
        },
        kwh,
    ))
}

/// How a plan's controller chooses each step: every action one control step ahead of its copy
/// of the twin, on the plan's weather, and the value of where it lands. The copy is stepped with
/// the actions chosen, so the compressor's PI state it looks ahead from is the twin's; each step
/// it takes the observed temperatures (on the native twin with the true weather they agree to
/// the bit), and it starts from the observation when it has none.
#[derive(Default)]
pub(crate) struct Lookahead {
    block: Option<(usize, Vec<Vec<f32>>)>,
    twin: Option<NativePlant>,
}

impl Lookahead {
    /// The action for stage `k` of `plan`, observing `obs` at simulation time `t`.
    pub(crate) fn choose(
        &mut self,
        plan: &OptimumPlan,
        k: usize,
        t: f64,
        obs: &Observation,
    ) -> Result<Action, String> {
        if k >= plan.stages.len() {
            return Err(format!(
                "the plan covers {} control steps, not step {k}",
                plan.stages.len()
            ));
        }
        let block = k / plan.stride;
        if self.block.as_ref().is_none_or(|(b, _)| *b != block) {
            self.block = Some((block, plan.block_values(block)));
        }
        let next = &self.block.as_ref().expect("just set").1[k % plan.stride];
        let twin = match self.twin.take() {
            Some(mut twin) if twin.time_s() == t => {
                twin.set_temperatures(obs.temp_indoor, obs.temp_tank);
                twin.set_weather(Arc::clone(&plan.weather));
                twin
            }
            _ => {
                let tr = &plan.transitions;
                let mut twin = NativePlant::new(tr.params, Arc::clone(&plan.weather), t)
                    .map_err(|e| e.to_string())?;
                // Whether the compressor ran in the last step is all the observation says of it.
                twin.set_state(obs.temp_indoor, obs.temp_tank, obs.elec_demand > 0.0);
                twin
            }
        };
        let tr = &*plan.transitions;
        let stage = plan.stages[k];
        let mut best: Option<(f64, Action, NativePlant)> = None;
        for action in &tr.actions {
            let mut plant = twin.clone();
            let (to, kwh) = control_step(&mut plant, &tr.params, obs.temp_outdoor, *action)?;
            let cost = stage.electricity_cost(kwh, tr.settings.request_penalty_per_kwh)
                + tr.penalty(to.indoor_c as f64)
                + tr.value_at(
                    next,
                    to.indoor_c as f64,
                    to.tank_c as f64,
                    (to.running, to.integral as f64),
                );
            if best.as_ref().is_none_or(|(b, _, _)| cost < *b) {
                best = Some((cost, *action, plant));
            }
        }
        let (_, action, after) = best.ok_or("no action to choose from")?;
        self.twin = Some(after);
        Ok(action)
    }

    /// Forgets the plan's values (a new plan replaces it).
    pub(crate) fn new_plan(&mut self) {
        self.block = None;
    }
}

/// The perfect-foresight optimum acting on a run ([`Lookahead`] on the true weather).
pub struct OptimumController {
    plan: Arc<OptimumPlan>,
    steps_done: usize,
    lookahead: Lookahead,
}

impl OptimumController {
    pub fn new(plan: Arc<OptimumPlan>) -> Self {
        Self {
            plan,
            steps_done: 0,
            lookahead: Lookahead::default(),
        }
    }
}

impl Controller for OptimumController {
    fn name(&self) -> &str {
        self.plan.objective.controller_name()
    }

    fn act(&mut self, obs: &Observation) -> Result<Action, ControllerError> {
        let k = self.steps_done;
        let t = self.plan.period.start_s as f64 + k as f64 * CONTROL_STEP_S;
        let action = self
            .lookahead
            .choose(&self.plan, k, t, obs)
            .map_err(|reason| ControllerError {
                controller: self.plan.objective.controller_name().to_owned(),
                reason,
            })?;
        self.steps_done += 1;
        Ok(action)
    }
}
