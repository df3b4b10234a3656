//! The plant: the `Plant` interface that controllers and environments drive, and the native Rust
//! model of the reference house behind it.
//!
//! Heat flows (all W):
//! ```text
//!  heat pump ──q_hp──▶ tank ──q_load──▶ radiator ──▶ indoor node ──q_env──▶ outdoors
//!                        └──q_tank_loss────────────▶ indoor node ◀── q_solar + q_internal
//! ```
//! Two thermal states: the indoor node (air and the effective building mass, one capacity) and the
//! fully mixed buffer tank. Explicit Euler on fixed sub-steps of the communication step; every
//! flow leaves one ledger entry and enters another, so the energy balance closes exactly.

use std::sync::Arc;

use serde::Serialize;

use crate::params::{HouseParams, ParamError};
use crate::weather::WeatherSeries;

/// The two control inputs of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlantInput {
    /// `hpSet`: supply-temperature setpoint of the heat pump (°C).
    pub hp_set_c: f64,
    /// `loaCirPumMod`: load-side circulation pump modulation (0..1).
    pub pump_modulation: f64,
}

/// What the plant reports after a communication step. Temperatures are at the end of the step;
/// powers are averages over the step; energies are cumulative since the plant was created.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Measurements {
    pub time_s: f64,
    pub indoor_c: f64,
    pub tank_c: f64,
    /// Radiator supply temperature (= tank temperature, the tank is fully mixed).
    pub supply_c: f64,
    /// Radiator return temperature (= supply when the pump stands still).
    pub return_c: f64,
    pub outdoor_c: f64,
    pub ghi_w_m2: f64,
    pub hp_electric_w: f64,
    pub pump_electric_w: f64,
    pub hp_heat_w: f64,
    /// Heat delivered to the load (the radiator).
    pub load_heat_w: f64,
    /// Share of the step during which the compressor ran (0..1).
    pub hp_on_fraction: f64,
    /// Coefficient of performance over the step (heat / electricity; 0 when the compressor was off).
    pub cop: f64,
    /// Carnot COP between the condenser's leaving water and the source's leaving water, the
    /// physical upper limit for the same streams (harmonic mean over the running sub-steps).
    pub carnot_cop: f64,
    pub hp_electric_energy_j: f64,
    pub load_heat_energy_j: f64,
}

/// A plant failed to step (an FMU error, invalid inputs).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error("invalid plant input `{field}` = {value}: {reason}")]
    InvalidInput {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error("{0}")]
    Failed(String),
}

/// Anything that can be stepped as the house: the native model or an FMU.
pub trait Plant {
    /// Simulation time (s on the simulation calendar) at the end of the last step.
    fn time_s(&self) -> f64;
    /// The measurements of the last step (or the initial state).
    fn measurements(&self) -> Measurements;
    /// Advances the plant by one communication step of `dt_s` seconds with inputs held constant.
    fn step(&mut self, input: PlantInput, dt_s: f64) -> Result<Measurements, PlantError>;

    /// Steps every plant of `plants` `steps` times by `dt_s`, each with its own input held
    /// constant, and appends the measurements to `out` plant by plant (`steps` for the first
    /// plant, then the second's): the same as [`Plant::step`] on each in turn, which is what this
    /// default does; a model may interleave the plants' work. On an error the plants may stand at
    /// different times.
    fn step_each(
        plants: &mut [&mut Self],
        inputs: &[PlantInput],
        dt_s: f64,
        steps: usize,
        out: &mut Vec<Measurements>,
    ) -> Result<(), PlantError>
    where
        Self: Sized,
    {
        for (plant, input) in plants.iter_mut().zip(inputs) {
            for _ in 0..steps {
                out.push(plant.step(*input, dt_s)?);
            }
        }
        Ok(())
    }
}

impl<P: Plant + ?Sized> Plant for &mut P {
    fn time_s(&self) -> f64 {
        (**self).time_s()
    }
    fn measurements(&self) -> Measurements {
        (**self).measurements()
    }
    fn step(&mut self, input: PlantInput, dt_s: f64) -> Result<Measurements, PlantError> {
        (**self).step(input, dt_s)
    }
}

impl<P: Plant + ?Sized> Plant for Box<P> {
    fn time_s(&self) -> f64 {
        (**self).time_s()
    }
    fn measurements(&self) -> Measurements {
        (**self).measurements()
    }
    fn step(&mut self, input: PlantInput, dt_s: f64) -> Result<Measurements, PlantError> {
        (**self).step(input, dt_s)
    }
}

/// Cumulative energy flows of the native model (J), for balances and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct EnergyLedger {
    pub hp_heat_j: f64,
    pub hp_electric_j: f64,
    pub pump_electric_j: f64,
    pub load_heat_j: f64,
    pub tank_loss_j: f64,
    pub envelope_loss_j: f64,
    pub solar_gain_j: f64,
    pub internal_gain_j: f64,
}

/// Quantities derived once from the parameters.
#[derive(Debug, Clone, Copy)]
struct Derived {
    envelope_w_per_k: f64,
    tank_capacity_j_per_k: f64,
    radiator_k: f64,
    solar_aperture_m2: [f64; 4],
    internal_gains_w: f64,
    evaporating_k: f64,
    source_outlet_k: f64,
}

const KELVIN: f64 = 273.15;

impl Derived {
    fn new(p: &HouseParams) -> Self {
        let dt_in = p.radiator_nominal_supply_c - p.radiator_nominal_room_c;
        let dt_out = p.radiator_nominal_return_c - p.radiator_nominal_room_c;
        let reduction = p.window_g_value
            * (1.0 - p.window_frame_fraction)
            * p.window_shading_factor
            * p.window_non_perpendicular_factor;
        Self {
            envelope_w_per_k: p.transmission_w_per_k
                + p.air_change_rate_per_h * p.air_volume_m3 * p.air_heat_capacity_j_per_m3_k
                    / 3600.0,
            tank_capacity_j_per_k: p.tank_volume_m3
                * p.water_density_kg_per_m3
                * p.water_specific_heat_j_per_kg_k,
            radiator_k: p.radiator_nominal_w / log_mean(dt_in, dt_out).powf(p.radiator_exponent),
            solar_aperture_m2: [
                p.window_area_south_m2 * reduction,
                p.window_area_east_m2 * reduction,
                p.window_area_west_m2 * reduction,
                p.window_area_north_m2 * reduction,
            ],
            internal_gains_w: p.internal_gains_w_per_m2 * p.floor_area_m2,
            evaporating_k: p.source_outlet_c - p.hp_evaporator_approach_k + KELVIN,
            source_outlet_k: p.source_outlet_c + KELVIN,
        }
    }
}

/// Logarithmic mean of two positive temperature differences.
fn log_mean(a: f64, b: f64) -> f64 {
    if (a - b).abs() <= 1e-9 * a.abs().max(b.abs()) {
        a
    } else {
        (a - b) / (a / b).ln()
    }
}

/// The house's envelope loss coefficient (transmission + ventilation, W/K).
pub fn envelope_loss_coefficient(p: &HouseParams) -> f64 {
    Derived::new(p).envelope_w_per_k
}

/// The heat stored in the indoor node and the tank at these temperatures, relative to 0 °C (J):
/// the envelope's effective heat capacity and the tank water's.
pub fn stored_heat_j(p: &HouseParams, indoor_c: f64, tank_c: f64) -> f64 {
    p.heat_capacity_j_per_k * indoor_c + Derived::new(p).tank_capacity_j_per_k * tank_c
}

/// Relative change of the log-mean ratio below which the radiator's Newton solve stops: the
/// quadratic convergence puts the remaining error near 1e-14, machine precision for the output.
const RADIATOR_NEWTON_STEP: f64 = 1e-7;
/// Upper bound on Newton iterations (never reached in practice: 2 warm, 3–4 cold).
const RADIATOR_MAX_ITERATIONS: u32 = 30;
/// Starting guess of the log-mean ratio ΔT_lm/ΔT_in when there is no earlier solution.
const RADIATOR_COLD_RATIO: f64 = 0.8;

/// A radiator operating point: output, supply, the water's capacity flow ṁc (0 when idle) and
/// where the next solve at the same flow starts (`None` when the radiator is idle: the previous
/// start stays).
#[derive(Debug, Clone, Copy, PartialEq)]
struct RadiatorPoint {
    heat_w: f64,
    supply_c: f64,
    capacity_flow_w_per_k: f64,
    next: Option<RadiatorGuess>,
}

impl RadiatorPoint {
    /// The radiator with the water standing or no excess: no heat, the supply returns.
    fn idle(supply_c: f64) -> Self {
        Self {
            heat_w: 0.0,
            supply_c,
            capacity_flow_w_per_k: 0.0,
            next: None,
        }
    }

    /// The return temperature (°C; the supply when the water stands). Taken once per step, for
    /// its last sub-step: the only one a step reports.
    fn return_c(&self) -> f64 {
        if self.capacity_flow_w_per_k > 0.0 {
            self.supply_c - self.heat_w / self.capacity_flow_w_per_k
        } else {
            self.supply_c
        }
    }
}

/// Where the radiator's next Newton solve starts: the last solution. At a given flow the ratio r = ΔT_lm/ΔT_in is a
/// smooth function of the inlet excess ΔT_in alone, so the last solution and its derivative
/// dr/dΔT_in (from the solve's own slope) predict the next one to first order: the tank and the
/// room move the excess by a few 10⁻⁴ of it in a sub-step, and the solve usually stops after
/// one iteration. At another flow the last ratio is the start, with none the cold ratio. Carried
/// from step to step: only where the solve starts depends on it, not where it ends (the Newton
/// tolerance bounds the difference near 1e-14 of the output).
#[derive(Debug, Clone, Copy, PartialEq)]
struct RadiatorGuess {
    flow_kg_per_s: f64,
    ratio: f64,
    dt_in_k: f64,
    ratio_per_k: f64,
}

impl RadiatorGuess {
    /// The starting ratio for a solve at `flow` and inlet excess `dt_in`.
    fn start(guess: Option<Self>, flow: f64, dt_in: f64) -> f64 {
        match guess {
            Some(g) if g.flow_kg_per_s == flow => {
                (g.ratio + g.ratio_per_k * (dt_in - g.dt_in_k)).clamp(1e-9, 1.0)
            }
            Some(g) => g.ratio,
            None => RADIATOR_COLD_RATIO,
        }
    }
}

/// Radiator output (W) and return temperature for a supply temperature, room temperature and
/// mass flow. EN 442 characteristic Q = K·ΔT_lm^n with the water-side balance
/// Q = ṁ·c·(T_s − T_r), solved as a heat exchanger whose conductance K·ΔT_lm^(n−1) depends on
/// its own log-mean excess. With r = ΔT_lm/ΔT_in and x = K·ΔT_lm^(n−1)/(ṁc) (the transfer
/// units) the outlet excess is ΔT_in·e^(−x), so r = (1 − e^(−x))/x: Newton's method on that
/// equation from where `guess` says, converged to machine precision (deterministic, no
/// allocation).
#[inline(always)]
fn radiator(solve: RadiatorSolve) -> RadiatorPoint {
    let Some(mut newton) = RadiatorNewton::start(solve) else {
        return RadiatorPoint::idle(solve.supply_c);
    };
    newton.power();
    for _ in 0..RADIATOR_MAX_ITERATIONS {
        if !newton.exponential() {
            return RadiatorPoint::idle(solve.supply_c);
        }
        if newton.converged_step() {
            break;
        }
        newton.power();
    }
    newton.point()
}

/// [`radiator`] for `L` independent radiators (of `L` plants stepped together), stage by stage
/// across them: each lane makes exactly the scalar solve's calls in its order, so the results
/// are the same to the bit, but the lanes' `pow` and `exp`, whose latency is most of a solve,
/// stand next to each other and the processor overlaps them (two independent chains of `pow`
/// run in 0.56 of the time of one chain twice as long on the project's machines).
#[inline(always)]
fn radiators<const L: usize>(solves: &[RadiatorSolve; L]) -> [RadiatorPoint; L] {
    let mut out = [RadiatorPoint::idle(0.0); L];
    let mut lanes = [None; L];
    for l in 0..L {
        out[l] = RadiatorPoint::idle(solves[l].supply_c);
        lanes[l] = RadiatorNewton::start(solves[l]);
        if let Some(newton) = &mut lanes[l] {
            newton.power();
        }
    }
    for _ in 0..RADIATOR_MAX_ITERATIONS {
        for lane in &mut lanes {
            if lane.as_mut().is_some_and(|newton| !newton.exponential()) {
                *lane = None;
            }
        }
        for (lane, point) in lanes.iter_mut().zip(&mut out) {
            if let Some(newton) = lane
                && newton.converged_step()
            {
                *point = newton.point();
                *lane = None;
            }
        }
        if lanes.iter().all(Option::is_none) {
            return out;
        }
        for newton in lanes.iter_mut().flatten() {
            newton.power();
        }
    }
    for (lane, point) in lanes.iter().zip(&mut out) {
        if let Some(newton) = lane {
            *point = newton.point();
        }
    }
    out
}

/// What a radiator's solve takes from the pump's flow, the same in every sub-step of a step.
#[derive(Debug, Clone, Copy)]
struct RadiatorFlow {
    flow_kg_per_s: f64,
    /// ṁc (W/K).
    capacity_flow_w_per_k: f64,
    /// a = K/(ṁc), so that the transfer units are x = a·ΔT_lm^m.
    transfer_per_power: f64,
    /// m = n − 1.
    exponent_m: f64,
}

impl RadiatorFlow {
    fn new(p: &HouseParams, k: f64, flow_kg_per_s: f64) -> Self {
        let capacity_flow_w_per_k = flow_kg_per_s * p.water_specific_heat_j_per_kg_k;
        Self {
            flow_kg_per_s,
            capacity_flow_w_per_k,
            transfer_per_power: k / capacity_flow_w_per_k,
            exponent_m: p.radiator_exponent - 1.0,
        }
    }
}

/// One radiator solve's inputs: the flow, supply and room temperatures (°C) and where the solve
/// starts.
#[derive(Debug, Clone, Copy)]
struct RadiatorSolve {
    flow: RadiatorFlow,
    supply_c: f64,
    room_c: f64,
    guess: Option<RadiatorGuess>,
}

/// A radiator's Newton solve in progress (one lane of [`radiators`], or [`radiator`]'s).
#[derive(Debug, Clone, Copy)]
struct RadiatorNewton {
    solve: RadiatorSolve,
    dt_in: f64,
    /// The ratio r and the transfer units x at it.
    r: f64,
    x: f64,
    /// e^(−x), 1/x and 1/r of the last evaluation.
    e: f64,
    inverse_x: f64,
    inverse_r: f64,
    /// dr/dΔT_in at the solution, −(∂residual/∂ΔT_in)/(∂residual/∂r) (0 until converged).
    ratio_per_k: f64,
}

impl RadiatorNewton {
    /// The solve from the guess's start (`None` when the radiator is idle: no flow or no excess).
    #[inline(always)]
    fn start(solve: RadiatorSolve) -> Option<Self> {
        let dt_in = solve.supply_c - solve.room_c;
        if solve.flow.flow_kg_per_s <= 0.0 || dt_in <= 0.0 {
            return None;
        }
        Some(Self {
            solve,
            dt_in,
            r: RadiatorGuess::start(solve.guess, solve.flow.flow_kg_per_s, dt_in),
            x: 0.0,
            e: 0.0,
            inverse_x: 0.0,
            inverse_r: 0.0,
            ratio_per_k: 0.0,
        })
    }

    /// The transfer units at the current ratio (the bound on iterations is never reached).
    #[inline(always)]
    fn power(&mut self) {
        let f = &self.solve.flow;
        self.x = f.transfer_per_power * (self.r * self.dt_in).powf(f.exponent_m);
    }

    /// The exponential (and the reciprocals, which depend on x and r alone, so the processor
    /// computes them beside it: one division is left on the solve's path instead of five);
    /// false when x has no meaning (the radiator is then idle).
    #[inline(always)]
    fn exponential(&mut self) -> bool {
        if !(self.x > 0.0 && self.x.is_finite()) {
            return false;
        }
        (self.inverse_x, self.inverse_r) = (1.0 / self.x, 1.0 / self.r);
        self.e = (-self.x).exp();
        true
    }

    /// One Newton step; true when it converged (x then follows the last step to first order).
    #[inline(always)]
    fn converged_step(&mut self) -> bool {
        let (r, x, e, m) = (self.r, self.x, self.e, self.solve.flow.exponent_m);
        let residual = r - (1.0 - e) * self.inverse_x;
        // d/dr of the residual: 1 − φ'(x)·m·x/r with φ'(x) = (e^(−x)(1 + x) − 1)/x² < 0, i.e.
        // 1 − (e^(−x)(1 + x) − 1)·m/(x·r); d/dΔT_in of it: the same term with ΔT_in in place
        // of r.
        let curvature = (e * (1.0 + x) - 1.0) * m * self.inverse_x;
        let slope = 1.0 - curvature * self.inverse_r;
        let next = (r - residual / slope).clamp(1e-9, 1.0);
        let step = next - r;
        self.r = next;
        if step.abs() > RADIATOR_NEWTON_STEP {
            return false;
        }
        // x at the new ratio to first order in the last step (relative to the ratio before it),
        // whose square is below the precision of the result: no further power or exponential.
        self.x *= 1.0 + m * step * self.inverse_r;
        self.ratio_per_k = curvature / (self.dt_in * slope);
        true
    }

    /// The operating point at the current ratio and transfer units.
    #[inline(always)]
    fn point(&self) -> RadiatorPoint {
        let mcp = self.solve.flow.capacity_flow_w_per_k;
        RadiatorPoint {
            // Q = ṁc·ΔT_in·(1 − e^(−x)) = ṁc·ΔT_in·r·x at the solution.
            heat_w: mcp * self.dt_in * self.r * self.x,
            supply_c: self.solve.supply_c,
            capacity_flow_w_per_k: mcp,
            next: Some(RadiatorGuess {
                flow_kg_per_s: self.solve.flow.flow_kg_per_s,
                ratio: self.r,
                dt_in_k: self.dt_in,
                ratio_per_k: self.ratio_per_k,
            }),
        }
    }
}

/// Nominal electric power of the heat pump (W): its capacity over its COP with the tank at 35 °C
/// (the usual W35 rating point of water-to-water heat pumps, EN 14511).
pub fn nominal_electric_power_w(p: &HouseParams) -> f64 {
    full_speed_electric_power_w(p, 35.0)
}

/// Electric power of the compressor at full speed with the tank at `tank_c` (W): the capacity over
/// the COP the plant's step computes for that tank temperature.
pub fn full_speed_electric_power_w(p: &HouseParams, tank_c: f64) -> f64 {
    let d = Derived::new(p);
    let leaving_c = tank_c
        + p.hp_heating_capacity_w
            / (p.hp_condenser_flow_kg_per_s * p.water_specific_heat_j_per_kg_k);
    let condensing_k = leaving_c + p.hp_condenser_approach_k + KELVIN;
    let cop = p.hp_carnot_efficiency * condensing_k / (condensing_k - d.evaporating_k);
    p.hp_heating_capacity_w / cop
}

/// Supply-temperature setpoint `hpSet` (°C) from the heating curve at an outdoor temperature and
/// an offset in steps: linear through `curve_supply_at_0c_c` at 0 °C with slope
/// `curve_slope_k_per_k`, shifted by `offset_steps × curve_offset_step_k`, and clamped to
/// [`curve_min_supply_c`, `hp_max_setpoint_c`].
pub fn heating_curve_c(p: &HouseParams, outdoor_c: f64, offset_steps: i32) -> f64 {
    let base = p.curve_supply_at_0c_c - p.curve_slope_k_per_k * outdoor_c;
    (base + offset_steps as f64 * p.curve_offset_step_k)
        .clamp(p.curve_min_supply_c, p.hp_max_setpoint_c)
}

/// The compressor's controller: the supply-temperature setpoint `hpSet` is tracked on the tank
/// sensor by a variable-speed compressor under a PI loop (the Modelica Buildings scroll
/// water-to-water heat pump takes a speed signal `y`, 1 at full load, when
/// `enable_variable_speed`, its default). Below the minimum speed the heat still exceeds the
/// load, so the compressor cycles on a dead band of ± `hp_hysteresis_half_width_k` around
/// `hpSet`. Parameters and rationale: `docs/model.md`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Compressor {
    running: bool,
    /// The PI loop's integral part (speed, 0..1).
    integral: f64,
    /// How long the compressor has been in its present state, running or not (s); infinite when
    /// unknown (a state set from outside), which leaves it free to switch.
    in_state_s: f64,
}

/// A heat pump's anti-short-cycle timers: once started the compressor runs at least
/// `min_on_s`, once stopped it stays off at least `min_off_s` (s). The study's model has none
/// (both 0, the default); a gateway registers its device's (`docs/api.md`, "Dispatch").
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CompressorTimers {
    pub min_on_s: f64,
    pub min_off_s: f64,
}

impl Compressor {
    /// A compressor that is (or is not) running, at its minimum speed, free to switch.
    fn started(running: bool, p: &HouseParams) -> Self {
        Self {
            running,
            integral: p.hp_min_speed,
            in_state_s: f64::INFINITY,
        }
    }

    /// The speed (0 = off, else `hp_min_speed..=1`) for the next `h` seconds with the tank at
    /// `tank_c` and the setpoint `hp_set_c`; the dead band switches it only once `timers` allow.
    fn speed(
        &mut self,
        p: &HouseParams,
        timers: CompressorTimers,
        hp_set_c: f64,
        tank_c: f64,
        h: f64,
    ) -> f64 {
        let error = hp_set_c - tank_c;
        if self.running
            && error <= -p.hp_hysteresis_half_width_k
            && self.in_state_s >= timers.min_on_s
        {
            self.running = false;
            self.in_state_s = 0.0;
        } else if !self.running
            && error >= p.hp_hysteresis_half_width_k
            && self.in_state_s >= timers.min_off_s
        {
            *self = Self::started(true, p);
            self.in_state_s = 0.0;
        }
        self.in_state_s += h;
        if !self.running {
            return 0.0;
        }
        // Integral clamped to the speed range: no wind-up while saturated or cycling.
        let gain = p.hp_pi_gain_per_k;
        self.integral =
            (self.integral + gain * error * h / p.hp_pi_integral_time_s).clamp(p.hp_min_speed, 1.0);
        (gain * error + self.integral).clamp(p.hp_min_speed, 1.0)
    }
}

/// The layout of [`NativePlant::state_bytes`] (its first word) and its length in f64 words.
const STATE_FORMAT: f64 = 1.0;
const STATE_WORDS: usize = 38;

/// The native Rust model of the reference house.
#[derive(Debug, Clone)]
pub struct NativePlant {
    params: HouseParams,
    derived: Derived,
    weather: Arc<WeatherSeries>,
    time_s: f64,
    indoor_c: f64,
    tank_c: f64,
    compressor: Compressor,
    timers: CompressorTimers,
    /// Where the radiator's next solve starts (`None`: cold).
    radiator_guess: Option<RadiatorGuess>,
    ledger: EnergyLedger,
    last: Measurements,
}

impl NativePlant {
    /// A house at its initial state at simulation time `start_s`.
    pub fn new(
        params: HouseParams,
        weather: Arc<WeatherSeries>,
        start_s: f64,
    ) -> Result<Self, ParamError> {
        params.validate()?;
        let derived = Derived::new(&params);
        let mut plant = Self {
            params,
            derived,
            weather,
            time_s: start_s,
            indoor_c: params.initial_indoor_c,
            tank_c: params.initial_tank_c,
            compressor: Compressor {
                in_state_s: f64::INFINITY,
                ..Compressor::default()
            },
            timers: CompressorTimers::default(),
            radiator_guess: None,
            ledger: EnergyLedger::default(),
            last: Measurements::default(),
        };
        plant.last = Measurements {
            time_s: start_s,
            indoor_c: plant.indoor_c,
            tank_c: plant.tank_c,
            supply_c: plant.tank_c,
            return_c: plant.tank_c,
            outdoor_c: plant.weather.temperature_c(start_s),
            ghi_w_m2: plant.weather.ghi_w_m2(start_s),
            ..Measurements::default()
        };
        Ok(plant)
    }

    pub fn params(&self) -> &HouseParams {
        &self.params
    }

    /// The plant's clock (simulation seconds).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The plant's whole state as bytes (what a twin's day start is persisted as): the clock, the
    /// thermal state, the compressor's, the radiator solve's starting point, the energy ledger and
    /// the last measurements, each f64 bit for bit. [`NativePlant::from_state_bytes`] with the
    /// same parameters and weather gives a plant that steps exactly as this one.
    pub fn state_bytes(&self) -> Vec<u8> {
        let c = &self.compressor;
        let g = self.radiator_guess;
        let l = &self.ledger;
        let m = &self.last;
        let words = [
            STATE_FORMAT,
            self.time_s,
            self.indoor_c,
            self.tank_c,
            f64::from(u8::from(c.running)),
            c.integral,
            c.in_state_s,
            self.timers.min_on_s,
            self.timers.min_off_s,
            f64::from(u8::from(g.is_some())),
            g.map_or(0.0, |g| g.flow_kg_per_s),
            g.map_or(0.0, |g| g.ratio),
            g.map_or(0.0, |g| g.dt_in_k),
            g.map_or(0.0, |g| g.ratio_per_k),
            l.hp_heat_j,
            l.hp_electric_j,
            l.pump_electric_j,
            l.load_heat_j,
            l.tank_loss_j,
            l.envelope_loss_j,
            l.solar_gain_j,
            l.internal_gain_j,
            m.time_s,
            m.indoor_c,
            m.tank_c,
            m.supply_c,
            m.return_c,
            m.outdoor_c,
            m.ghi_w_m2,
            m.hp_electric_w,
            m.pump_electric_w,
            m.hp_heat_w,
            m.load_heat_w,
            m.hp_on_fraction,
            m.cop,
            m.carnot_cop,
            m.hp_electric_energy_j,
            m.load_heat_energy_j,
        ];
        words
            .iter()
            .flat_map(|w| w.to_bits().to_le_bytes())
            .collect()
    }

    /// The plant of `params` under `weather` in the state [`NativePlant::state_bytes`] gave;
    /// `None` when the bytes are not such a state (another format, or cut short).
    pub fn from_state_bytes(
        params: HouseParams,
        weather: Arc<WeatherSeries>,
        bytes: &[u8],
    ) -> Option<Self> {
        if bytes.len() != STATE_WORDS * 8 {
            return None;
        }
        let w: Vec<f64> = bytes
            .chunks_exact(8)
            .map(|b| f64::from_bits(u64::from_le_bytes(b.try_into().expect("8 bytes"))))
            .collect();
        if w[0] != STATE_FORMAT {
            return None;
        }
        let mut plant = Self::new(params, weather, w[1]).ok()?;
        plant.indoor_c = w[2];
        plant.tank_c = w[3];
        plant.compressor = Compressor {
            running: w[4] != 0.0,
            integral: w[5],
            in_state_s: w[6],
        };
        plant.timers = CompressorTimers {
            min_on_s: w[7],
            min_off_s: w[8],
        };
        plant.radiator_guess = (w[9] != 0.0).then_some(RadiatorGuess {
            flow_kg_per_s: w[10],
            ratio: w[11],
            dt_in_k: w[12],
            ratio_per_k: w[13],
        });
        plant.ledger = EnergyLedger {
            hp_heat_j: w[14],
            hp_electric_j: w[15],
            pump_electric_j: w[16],
            load_heat_j: w[17],
            tank_loss_j: w[18],
            envelope_loss_j: w[19],
            solar_gain_j: w[20],
            internal_gain_j: w[21],
        };
        plant.last = Measurements {
            time_s: w[22],
            indoor_c: w[23],
            tank_c: w[24],
            supply_c: w[25],
            return_c: w[26],
            outdoor_c: w[27],
            ghi_w_m2: w[28],
            hp_electric_w: w[29],
            pump_electric_w: w[30],
            hp_heat_w: w[31],
            load_heat_w: w[32],
            hp_on_fraction: w[33],
            cop: w[34],
            carnot_cop: w[35],
            hp_electric_energy_j: w[36],
            load_heat_energy_j: w[37],
        };
        Some(plant)
    }

    /// Cumulative energy flows since creation.
    pub fn ledger(&self) -> EnergyLedger {
        self.ledger
    }

    /// Heat stored in the indoor node and the tank relative to 0 °C (J).
    pub fn stored_heat_j(&self) -> (f64, f64) {
        (
            self.params.heat_capacity_j_per_k * self.indoor_c,
            self.derived.tank_capacity_j_per_k * self.tank_c,
        )
    }

    /// Whether the compressor is running (it may still stop at the next sub-step's dead band),
    /// and its PI loop's integral part (speed, `hp_min_speed..=1`).
    pub fn compressor(&self) -> (bool, f64) {
        (self.compressor.running, self.compressor.integral)
    }

    /// Sets the compressor's PI integral part (clamped to the speed range), after
    /// [`NativePlant::set_state`] started it at its minimum speed.
    pub fn set_compressor_integral(&mut self, integral: f64) {
        self.compressor.integral = integral.clamp(self.params.hp_min_speed, 1.0);
    }

    /// The sun's heat into the house at `t_s` (W): the facades' irradiance through the windows'
    /// apertures, as a sub-step at that instant takes it.
    pub fn solar_gain_w(&self, t_s: f64) -> f64 {
        let facade = self.weather.facade_w_m2(t_s);
        (0..4)
            .map(|j| self.derived.solar_aperture_m2[j] * facade[j])
            .sum()
    }

    /// Sets the indoor and tank temperatures (a controller's copy of the twin following the
    /// measured house), leaving the compressor's PI state as it is.
    pub fn set_temperatures(&mut self, indoor_c: f64, tank_c: f64) {
        self.indoor_c = indoor_c;
        self.tank_c = tank_c;
        self.last.indoor_c = indoor_c;
        self.last.tank_c = tank_c;
    }

    /// The same house and state on other weather from now on (a forecast replacing another).
    pub fn set_weather(&mut self, weather: Arc<WeatherSeries>) {
        self.weather = weather;
    }

    /// Overrides the thermal state (used to start from a warmed-up state); a running compressor
    /// restarts at its minimum speed.
    pub fn set_state(&mut self, indoor_c: f64, tank_c: f64, hp_on: bool) {
        self.indoor_c = indoor_c;
        self.tank_c = tank_c;
        self.compressor = Compressor::started(hp_on, &self.params);
        self.radiator_guess = None;
        self.last.indoor_c = indoor_c;
        self.last.tank_c = tank_c;
        self.last.supply_c = tank_c;
        self.last.return_c = tank_c;
    }

    /// Says how long the compressor has been in its present state (s), as a house's measured
    /// history tells it, so its timers count from there; after [`NativePlant::set_state`] it
    /// is free to switch.
    pub fn set_compressor_in_state_s(&mut self, in_state_s: f64) {
        self.compressor.in_state_s = in_state_s;
    }

    /// Makes the compressor keep `timers` from now on (the study's model has none).
    pub fn set_timers(&mut self, timers: CompressorTimers) {
        self.timers = timers;
    }

    fn check(input: PlantInput, dt_s: f64) -> Result<(), PlantError> {
        if !input.hp_set_c.is_finite() || !(0.0..=100.0).contains(&input.hp_set_c) {
            return Err(PlantError::InvalidInput {
                field: "hpSet",
                value: input.hp_set_c,
                reason: "must be a temperature in 0..100 degC",
            });
        }
        if !input.pump_modulation.is_finite() || !(0.0..=1.0).contains(&input.pump_modulation) {
            return Err(PlantError::InvalidInput {
                field: "loaCirPumMod",
                value: input.pump_modulation,
                reason: "must be in 0..1",
            });
        }
        if !dt_s.is_finite() || dt_s <= 0.0 {
            return Err(PlantError::InvalidInput {
                field: "communication step",
                value: dt_s,
                reason: "must be positive",
            });
        }
        Ok(())
    }
}

impl Plant for NativePlant {
    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn measurements(&self) -> Measurements {
        self.last
    }

    fn step(&mut self, input: PlantInput, dt_s: f64) -> Result<Measurements, PlantError> {
        let mut frame = self.begin_step(input, dt_s)?;
        for i in 0..frame.substeps {
            self.substep(&mut frame, i);
        }
        Ok(self.finish_step(&frame))
    }

    /// Sub-step by sub-step across the plants, [`PLANT_LANES`] of them side by side
    /// ([`NativePlant::substeps`]) and the rest one by one: each plant does exactly what
    /// [`Plant::step`] does (the same operations in the same order, so the same results to the
    /// bit), but the independent dependency chains of neighbouring plants stand next to each
    /// other in the instruction stream, and the processor overlaps one plant's latency (a
    /// sub-step is a chain through a `pow` and an `exp`) with the others' work. Every input is
    /// checked before any plant moves.
    fn step_each(
        plants: &mut [&mut Self],
        inputs: &[PlantInput],
        dt_s: f64,
        steps: usize,
        out: &mut Vec<Measurements>,
    ) -> Result<(), PlantError> {
        if plants.len() != inputs.len() {
            return Err(PlantError::Failed(format!(
                "{} inputs for {} plants",
                inputs.len(),
                plants.len()
            )));
        }
        let mut frames = Vec::with_capacity(plants.len());
        for (plant, input) in plants.iter().zip(inputs) {
            frames.push(plant.begin_step(*input, dt_s)?);
        }
        let first = out.len();
        out.resize(first + plants.len() * steps, Measurements::default());
        for step in 0..steps {
            if step > 0 {
                for ((plant, frame), input) in plants.iter().zip(frames.iter_mut()).zip(inputs) {
                    *frame = plant.begin_step(*input, dt_s)?;
                }
            }
            // Plants of another sub-step count run their sub-steps after the common ones.
            let common = frames.iter().map(|f| f.substeps).min().unwrap_or(0);
            let (plant_lanes, plants_left) = plants.as_chunks_mut::<PLANT_LANES>();
            let (frame_lanes, frames_left) = frames.as_chunks_mut::<PLANT_LANES>();
            for i in 0..common {
                for (lane_plants, lane_frames) in plant_lanes.iter_mut().zip(frame_lanes.iter_mut())
                {
                    Self::substeps(lane_plants, lane_frames, i);
                }
                for (plant, frame) in plants_left.iter_mut().zip(frames_left.iter_mut()) {
                    plant.substep(frame, i);
                }
            }
            for (k, (plant, frame)) in plants.iter_mut().zip(frames.iter_mut()).enumerate() {
                for i in common..frame.substeps {
                    plant.substep(frame, i);
                }
                out[first + k * steps + step] = plant.finish_step(frame);
            }
        }
        Ok(())
    }
}

/// One communication step in progress: the inputs resolved once, the sub-steps' tallies.
#[derive(Debug, Clone, Copy)]
struct StepFrame {
    dt_s: f64,
    hp_set_c: f64,
    pump_w: f64,
    substeps: u32,
    h: f64,
    h_over_tank_capacity: f64,
    h_over_house_capacity: f64,
    ledger_at_start: EnergyLedger,
    on_substeps: u32,
    inverse_carnot_sum: f64,
    radiator: RadiatorFlow,
    /// The last sub-step's radiator.
    last_radiator: RadiatorPoint,
}

/// A sub-step's heat sources before the radiator is solved.
#[derive(Debug, Clone, Copy, Default)]
struct Sources {
    outdoor_c: f64,
    solar_w: f64,
    hp_heat_w: f64,
    hp_electric_w: f64,
}

/// Plants whose sub-steps [`Plant::step_each`] runs side by side ([`radiators`]); measured with
/// `cargo bench -p heatflex-house --bench plant_lanes`.
const PLANT_LANES: usize = 4;

impl NativePlant {
    fn begin_step(&self, input: PlantInput, dt_s: f64) -> Result<StepFrame, PlantError> {
        Self::check(input, dt_s)?;
        let p = &self.params;
        let n = p.substeps_per_step;
        let h = dt_s / n as f64;
        let flow_kg_per_s = input.pump_modulation * p.pump_nominal_flow_kg_per_s;
        Ok(StepFrame {
            dt_s,
            hp_set_c: input.hp_set_c.min(p.hp_max_setpoint_c),
            pump_w: p.pump_full_power_w * input.pump_modulation.powi(3),
            substeps: n,
            h,
            h_over_tank_capacity: h / self.derived.tank_capacity_j_per_k,
            h_over_house_capacity: h / p.heat_capacity_j_per_k,
            ledger_at_start: self.ledger,
            on_substeps: 0,
            inverse_carnot_sum: 0.0,
            radiator: RadiatorFlow::new(p, self.derived.radiator_k, flow_kg_per_s),
            last_radiator: RadiatorPoint::idle(self.tank_c),
        })
    }

    /// Sub-step `i` of the step `frame` describes (explicit Euler over `frame.h`).
    #[inline(always)]
    fn substep(&mut self, frame: &mut StepFrame, i: u32) {
        let sources = self.sources(frame, i);
        let point = radiator(self.radiator_solve(frame));
        self.apply(frame, sources, point);
    }

    /// Sub-step `i` of `L` plants side by side: the heat sources of every plant, then their
    /// radiators together ([`radiators`]), then every plant's state and ledger; each plant ends
    /// where [`NativePlant::substep`] takes it, to the bit.
    #[inline(always)]
    fn substeps<const L: usize>(
        plants: &mut [&mut NativePlant; L],
        frames: &mut [StepFrame; L],
        i: u32,
    ) {
        let mut sources = [Sources::default(); L];
        for l in 0..L {
            sources[l] = plants[l].sources(&mut frames[l], i);
        }
        let mut solves = [plants[0].radiator_solve(&frames[0]); L];
        for l in 1..L {
            solves[l] = plants[l].radiator_solve(&frames[l]);
        }
        let points = radiators(&solves);
        for l in 0..L {
            plants[l].apply(&mut frames[l], sources[l], points[l]);
        }
    }

    /// The radiator's solve in the coming sub-step.
    #[inline(always)]
    fn radiator_solve(&self, frame: &StepFrame) -> RadiatorSolve {
        RadiatorSolve {
            flow: frame.radiator,
            supply_c: self.tank_c,
            room_c: self.indoor_c,
            guess: self.radiator_guess,
        }
    }

    /// The weather's and the heat pump's part of sub-step `i`.
    #[inline(always)]
    fn sources(&mut self, frame: &mut StepFrame, i: u32) -> Sources {
        let p = &self.params;
        let d = &self.derived;
        let cp = p.water_specific_heat_j_per_kg_k;
        let h = frame.h;
        let t = self.time_s + i as f64 * h;
        let outdoor_c = self.weather.temperature_c(t);
        let solar_w = self.solar_gain_w(t);

        let speed = self
            .compressor
            .speed(p, self.timers, frame.hp_set_c, self.tank_c, h);
        let (hp_heat_w, hp_electric_w) = if speed > 0.0 {
            let q = speed * p.hp_heating_capacity_w;
            let leaving_c = self.tank_c + q / (p.hp_condenser_flow_kg_per_s * cp);
            let condensing_k = leaving_c + p.hp_condenser_approach_k + KELVIN;
            let cop = p.hp_carnot_efficiency * condensing_k / (condensing_k - d.evaporating_k);
            let leaving_k = leaving_c + KELVIN;
            frame.on_substeps += 1;
            frame.inverse_carnot_sum += (leaving_k - d.source_outlet_k) / leaving_k;
            (q, q / cop)
        } else {
            (0.0, 0.0)
        };
        Sources {
            outdoor_c,
            solar_w,
            hp_heat_w,
            hp_electric_w,
        }
    }

    /// The rest of a sub-step once its radiator is solved: the two states and the ledger.
    #[inline(always)]
    fn apply(&mut self, frame: &mut StepFrame, sources: Sources, point: RadiatorPoint) {
        let p = &self.params;
        let d = &self.derived;
        let h = frame.h;
        self.radiator_guess = point.next.or(self.radiator_guess);
        let q_load = point.heat_w;
        frame.last_radiator = point;
        let q_hp = sources.hp_heat_w;
        let solar = sources.solar_w;
        let q_tank_loss = p.tank_loss_w_per_k * (self.tank_c - self.indoor_c);
        let q_env = d.envelope_w_per_k * (self.indoor_c - sources.outdoor_c);

        self.tank_c += (q_hp - q_load - q_tank_loss) * frame.h_over_tank_capacity;
        self.indoor_c += (q_load + q_tank_loss + solar + d.internal_gains_w - q_env)
            * frame.h_over_house_capacity;

        let l = &mut self.ledger;
        l.hp_heat_j += h * q_hp;
        l.hp_electric_j += h * sources.hp_electric_w;
        l.pump_electric_j += h * frame.pump_w;
        l.load_heat_j += h * q_load;
        l.tank_loss_j += h * q_tank_loss;
        l.envelope_loss_j += h * q_env;
        l.solar_gain_j += h * solar;
        l.internal_gain_j += h * d.internal_gains_w;
    }

    fn finish_step(&mut self, frame: &StepFrame) -> Measurements {
        let dt_s = frame.dt_s;
        self.time_s += dt_s;
        let (l, start) = (self.ledger, frame.ledger_at_start);
        let hp_heat = l.hp_heat_j - start.hp_heat_j;
        let hp_el = l.hp_electric_j - start.hp_electric_j;
        self.last = Measurements {
            time_s: self.time_s,
            indoor_c: self.indoor_c,
            tank_c: self.tank_c,
            supply_c: self.tank_c,
            return_c: frame.last_radiator.return_c(),
            outdoor_c: self.weather.temperature_c(self.time_s),
            ghi_w_m2: self.weather.ghi_w_m2(self.time_s - 0.5 * dt_s),
            hp_electric_w: hp_el / dt_s,
            pump_electric_w: frame.pump_w,
            hp_heat_w: hp_heat / dt_s,
            load_heat_w: (l.load_heat_j - start.load_heat_j) / dt_s,
            hp_on_fraction: frame.on_substeps as f64 / frame.substeps as f64,
            cop: if hp_el > 0.0 { hp_heat / hp_el } else { 0.0 },
            carnot_cop: if frame.on_substeps > 0 {
                frame.on_substeps as f64 / frame.inverse_carnot_sum
            } else {
                0.0
            },
            hp_electric_energy_j: l.hp_electric_j,
            load_heat_energy_j: l.load_heat_j,
        };
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plant restored from its state bytes steps bit for bit as the original, from a running
    /// compressor with its timers and a warm radiator solve; other bytes are refused.
    #[test]
    fn a_plant_restored_from_its_state_bytes_steps_as_the_original() {
        let weather = Arc::new(WeatherSeries::constant(-5.0, 50.0, [20.0, 10.0, 10.0, 5.0]));
        let params = HouseParams::default();
        let mut plant = NativePlant::new(params, Arc::clone(&weather), 86_400.0).unwrap();
        plant.set_timers(CompressorTimers {
            min_on_s: 600.0,
            min_off_s: 300.0,
        });
        let heat = PlantInput {
            hp_set_c: 45.0,
            pump_modulation: 0.7,
        };
        for _ in 0..37 {
            plant.step(heat, 60.0).unwrap();
        }
        let bytes = plant.state_bytes();
        let mut restored =
            NativePlant::from_state_bytes(params, Arc::clone(&weather), &bytes).unwrap();
        for i in 0..200 {
            let input = PlantInput {
                hp_set_c: if i % 50 < 25 { 30.0 } else { 50.0 },
                pump_modulation: 0.5,
            };
            assert_eq!(
                plant.step(input, 60.0),
                restored.step(input, 60.0),
                "step {i}"
            );
        }
        assert_eq!(plant.ledger(), restored.ledger());
        assert!(NativePlant::from_state_bytes(params, Arc::clone(&weather), &bytes[8..]).is_none());
        let mut other = bytes.clone();
        other[..8].copy_from_slice(&2.0f64.to_bits().to_le_bytes());
        assert!(NativePlant::from_state_bytes(params, weather, &other).is_none());
    }

    /// The solve at (supply °C, room °C, mass flow kg/s) from `guess`.
    fn radiator_at(
        p: &HouseParams,
        k: f64,
        (supply_c, room_c, flow): (f64, f64, f64),
        guess: Option<RadiatorGuess>,
    ) -> RadiatorPoint {
        radiator(RadiatorSolve {
            flow: RadiatorFlow::new(p, k, flow),
            supply_c,
            room_c,
            guess,
        })
    }

    #[test]
    fn radiator_gives_nominal_output_at_nominal_conditions() {
        let p = HouseParams::default();
        let d = Derived::new(&p);
        let flow = p.pump_nominal_flow_kg_per_s;
        let nominal = radiator_at(&p, d.radiator_k, (55.0, 20.0, flow), None);
        let (q, t_ret) = (nominal.heat_w, nominal.return_c());
        assert!((q - 7000.0).abs() < 7.0, "{q}");
        assert!((t_ret - 45.0).abs() < 0.02, "{t_ret}");
        // No flow, no heat; half the excess temperature gives (1/2)^1.3 of the output roughly.
        assert_eq!(
            radiator_at(&p, d.radiator_k, (55.0, 20.0, 0.0), None).heat_w,
            0.0
        );
        let q_low = radiator_at(&p, d.radiator_k, (37.5, 20.0, flow), None).heat_w;
        assert!(q_low < 0.5 * q && q_low > 0.3 * q, "{q_low}");
    }

    /// The solve meets both of its equations, Q = K·ΔT_lm^n and Q = ṁc·(T_s − T_r) with the
    /// log-mean of the inlet and outlet excesses, to near machine precision, from a cold and from
    /// a warm start, over the pump's range.
    #[test]
    fn radiator_solution_satisfies_both_equations() {
        let p = HouseParams::default();
        let d = Derived::new(&p);
        for modulation in [0.1, 0.2, 0.5, 1.0] {
            let flow = modulation * p.pump_nominal_flow_kg_per_s;
            let mcp = flow * p.water_specific_heat_j_per_kg_k;
            for supply in [21.0, 25.0, 35.0, 45.0, 60.0] {
                let cold = radiator_at(&p, d.radiator_k, (supply, 20.0, flow), None);
                let warm = radiator_at(&p, d.radiator_k, (supply * 1.001, 20.0, flow), cold.next);
                for (point, s) in [(cold, supply), (warm, supply * 1.001)] {
                    let dt_lm = log_mean(s - 20.0, point.return_c() - 20.0);
                    let characteristic = d.radiator_k * dt_lm.powf(p.radiator_exponent);
                    let water = mcp * (s - point.return_c());
                    let q = point.heat_w;
                    assert!(
                        (characteristic - q).abs() <= 1e-9 * q,
                        "{modulation} {s}: {q}"
                    );
                    assert!((water - q).abs() <= 1e-9 * q, "{modulation} {s}: {q}");
                }
            }
        }
    }

    /// The carried start of the radiator's solve changes where it starts, not where it ends: a
    /// day of steps with the guess carried stays within 1e-12 of the same day solved cold in
    /// every step (pump levels and setpoints changing, the compressor cycling).
    #[test]
    fn carried_radiator_guess_only_moves_the_start() {
        let w = Arc::new(WeatherSeries::constant(-5.0, 50.0, [20.0, 10.0, 10.0, 5.0]));
        let p = HouseParams::default();
        let mut carried = NativePlant::new(p, Arc::clone(&w), 0.0).unwrap();
        let mut cold = carried.clone();
        for i in 0..1440u32 {
            let input = PlantInput {
                hp_set_c: 35.0 + f64::from((i / 30) % 9),
                pump_modulation: [1.0, 0.4, 0.1, 0.0][((i / 45) % 4) as usize],
            };
            cold.radiator_guess = None;
            let (a, b) = (
                carried.step(input, 60.0).unwrap(),
                cold.step(input, 60.0).unwrap(),
            );
            for (x, y) in [
                (a.indoor_c, b.indoor_c),
                (a.tank_c, b.tank_c),
                (a.load_heat_w, b.load_heat_w),
            ] {
                assert!(
                    (x - y).abs() <= 1e-12 * y.abs().max(1.0),
                    "step {i}: {x} against {y}"
                );
            }
        }
        assert!(carried.radiator_guess.is_some());
        carried.set_state(20.0, 40.0, false);
        assert_eq!(
            carried.radiator_guess, None,
            "a new state starts the solve cold"
        );
    }

    /// Plants stepped together, side by side in lanes and after them one by one, end where each
    /// stepped alone ends, to the bit, sub-step counts differing; an invalid input moves none.
    #[test]
    fn plants_stepped_together_step_as_they_do_alone() {
        let w = Arc::new(WeatherSeries::constant(-5.0, 50.0, [20.0, 10.0, 10.0, 5.0]));
        let mut fine = HouseParams::default();
        fine.set("substeps_per_step", 9.0).unwrap();
        fine.set("tank_volume_m3", 0.3).unwrap();
        let mut small = HouseParams::default();
        small.set("tank_volume_m3", 0.2).unwrap();
        small.set("transmission_w_per_k", 150.0).unwrap();
        // Six: a full set of lanes and two plants after it.
        let params = [
            HouseParams::default(),
            fine,
            small,
            HouseParams::default(),
            small,
            HouseParams::default(),
        ];
        let mut together: Vec<NativePlant> = params
            .iter()
            .map(|p| NativePlant::new(*p, Arc::clone(&w), 0.0).unwrap())
            .collect();
        let mut alone = together.clone();
        let mut out = Vec::new();
        for i in 0..600u32 {
            let inputs: Vec<PlantInput> = (0..6u32)
                .map(|k| PlantInput {
                    hp_set_c: 35.0 + f64::from((i / 20 + k) % 9),
                    pump_modulation: [1.0, 0.4, 0.1, 0.0][((i / 30 + k) % 4) as usize],
                })
                .collect();
            out.clear();
            let mut refs: Vec<&mut NativePlant> = together.iter_mut().collect();
            NativePlant::step_each(&mut refs, &inputs, 60.0, 2, &mut out).unwrap();
            for (k, (plant, input)) in alone.iter_mut().zip(&inputs).enumerate() {
                for s in 0..2 {
                    assert_eq!(out[k * 2 + s], plant.step(*input, 60.0).unwrap(), "{i} {k}");
                }
            }
        }
        for (a, b) in together.iter().zip(&alone) {
            assert_eq!(a.ledger(), b.ledger());
        }
        let mut refs: Vec<&mut NativePlant> = together.iter_mut().collect();
        let mut bad = [PlantInput {
            hp_set_c: 40.0,
            pump_modulation: 0.5,
        }; 6];
        bad[4].pump_modulation = 2.0;
        let err = NativePlant::step_each(&mut refs, &bad, 60.0, 1, &mut out).unwrap_err();
        assert!(err.to_string().contains("loaCirPumMod"), "{err}");
        assert!(together.iter().all(|p| p.time_s() == 1200.0 * 60.0));
    }

    #[test]
    fn heating_curve_is_centred_at_40c() {
        let p = HouseParams::default();
        assert_eq!(heating_curve_c(&p, 0.0, 0), 40.0);
        assert_eq!(heating_curve_c(&p, 0.0, -1), 37.0);
        assert_eq!(heating_curve_c(&p, 0.0, 3), 49.0);
        assert!((heating_curve_c(&p, -10.0, 0) - 46.0).abs() < 1e-12);
        assert_eq!(heating_curve_c(&p, -40.0, 3), p.hp_max_setpoint_c);
    }

    #[test]
    fn invalid_inputs_are_refused() {
        let w = Arc::new(WeatherSeries::constant(0.0, 0.0, [0.0; 4]));
        let mut plant = NativePlant::new(HouseParams::default(), w, 0.0).unwrap();
        let bad = PlantInput {
            hp_set_c: 40.0,
            pump_modulation: 1.5,
        };
        let err = plant.step(bad, 60.0).unwrap_err();
        assert!(err.to_string().contains("loaCirPumMod"), "{err}");
        assert_eq!(plant.time_s(), 0.0, "a refused step must not advance time");
    }

    /// The compressor's run and stop lengths (s) of a plant stepped a minute at a time under a
    /// setpoint that swings around the tank, the first and last (cut by the run's ends) left out.
    fn cycle_lengths(timers: CompressorTimers) -> (Vec<f64>, Vec<f64>) {
        let w = Arc::new(WeatherSeries::constant(-5.0, 0.0, [0.0; 4]));
        let mut plant = NativePlant::new(HouseParams::default(), w, 0.0).unwrap();
        plant.set_timers(timers);
        let (mut on, mut off, mut run, mut was) = (Vec::new(), Vec::new(), 0.0, None);
        for i in 0..600u32 {
            // Five minutes above the tank, five below: a dead band crossed every five minutes.
            let tank = plant.measurements().tank_c;
            let hp_set_c = if (i / 5) % 2 == 0 {
                tank + 3.0
            } else {
                tank - 3.0
            };
            let m = plant
                .step(
                    PlantInput {
                        hp_set_c,
                        pump_modulation: 1.0,
                    },
                    60.0,
                )
                .unwrap();
            let running = m.hp_on_fraction > 0.0;
            if was.is_some_and(|w| w != running) {
                if was == Some(true) {
                    on.push(run)
                } else {
                    off.push(run)
                }
                run = 0.0;
            }
            was = Some(running);
            run += 60.0;
        }
        (
            on.split_off(1.min(on.len())),
            off.split_off(1.min(off.len())),
        )
    }

    #[test]
    fn the_compressor_keeps_its_timers() {
        let (on, off) = cycle_lengths(CompressorTimers::default());
        assert!(
            on.iter().chain(&off).any(|&s| s < 900.0),
            "without timers the compressor follows the five-minute swings: {on:?} {off:?}"
        );
        let timers = CompressorTimers {
            min_on_s: 1200.0,
            min_off_s: 900.0,
        };
        let (on, off) = cycle_lengths(timers);
        assert!(on.len() > 3 && off.len() > 3, "{on:?} {off:?}");
        assert!(on.iter().all(|&s| s >= 1200.0), "runs {on:?}");
        assert!(off.iter().all(|&s| s >= 900.0), "stops {off:?}");
    }
}
