//! The season runner: drives a `Plant` with a `Controller` at the study's time steps, records the
//! KPIs and (optionally) a trace of every control step.

use std::sync::Arc;

use chrono::NaiveDate;
use heatflex_house::{HouseParams, Plant, Signals, calendar};
use serde::Serialize;

use crate::controller::{Controller, ControllerError};
use crate::env::{BuildingEnv, EnvConfig, EnvError, ScheduleSpec};
use crate::flex::{FlexKpis, Forecast, PtuOutcome};
use crate::kpi::Kpis;
use crate::reward::Mode;

/// The plant's communication step (s), as in the study.
pub const COMMUNICATION_STEP_S: f64 = 60.0;
/// The controller's step (s), as in the study.
pub const CONTROL_STEP_S: f64 = 300.0;
/// Communication steps per control step.
pub const STEPS_PER_CONTROL: usize = 5;

/// A simulation period on the calendar: whole days, end exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Period {
    pub start_s: i64,
    pub end_s: i64,
}

/// A period that cannot be simulated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PeriodError {
    #[error("end {end} is not after start {start}")]
    EndNotAfterStart { start: NaiveDate, end: NaiveDate },
    #[error(
        "period {start} .. {end} lies outside the data, which cover 2024-01-01 .. 2025-01-01 (end exclusive)"
    )]
    OutsideData { start: NaiveDate, end: NaiveDate },
}

impl Period {
    /// The days `start` up to (not including) `end`, in the simulation calendar (UTC+01:00).
    pub fn from_dates(start: NaiveDate, end: NaiveDate) -> Result<Self, PeriodError> {
        if end <= start {
            return Err(PeriodError::EndNotAfterStart { start, end });
        }
        let (start_s, end_s) = (
            calendar::seconds_of_date(start),
            calendar::seconds_of_date(end),
        );
        if start_s < 0 || end_s > calendar::SECONDS {
            return Err(PeriodError::OutsideData { start, end });
        }
        Ok(Self { start_s, end_s })
    }

    /// A period of whole control steps between two simulation times, inside the data.
    pub fn new(start_s: i64, end_s: i64) -> Result<Self, String> {
        let step = CONTROL_STEP_S as i64;
        if start_s % step != 0 || end_s % step != 0 {
            return Err(format!(
                "period {start_s}..{end_s} s is not aligned to {step} s control steps"
            ));
        }
        if end_s <= start_s {
            return Err(format!(
                "period end {end_s} s is not after its start {start_s} s"
            ));
        }
        if start_s < 0 || end_s > calendar::SECONDS {
            return Err(format!(
                "period {start_s}..{end_s} s lies outside the data (0..{} s)",
                calendar::SECONDS
            ));
        }
        Ok(Self { start_s, end_s })
    }

    /// Number of control steps in the period.
    pub fn control_steps(&self) -> usize {
        ((self.end_s - self.start_s) as f64 / CONTROL_STEP_S) as usize
    }
}

/// A run failed part-way.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("at simulation time {time_s} s: {source}")]
    Controller {
        time_s: f64,
        source: ControllerError,
    },
}

/// One row of the trace: the state at the end of a control step and what happened during it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TraceRow {
    /// Start of the control step (simulation seconds).
    pub time_s: f64,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub supply_c: f64,
    pub hp_set_c: f64,
    pub pump_modulation: f64,
    /// Mean over the control step.
    pub hp_electric_w: f64,
    /// Mean heat delivered to the load over the control step.
    pub heat_delivered_w: f64,
    pub outdoor_c: f64,
    pub ghi_w_m2: f64,
    pub price_sek_per_kwh: f64,
    pub co2_g_per_kwh: f64,
}

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunOutcome {
    pub kpis: Kpis,
    pub control_steps: usize,
    pub communication_steps: usize,
    /// Flexibility outcomes when the run had requests.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flex: Option<FlexKpis>,
    /// Hourly electric energy of the run (the D-prognosis it makes).
    #[serde(skip)]
    pub realised: Forecast,
    #[serde(skip)]
    pub ptu_outcomes: Vec<PtuOutcome>,
    #[serde(skip)]
    pub trace: Vec<TraceRow>,
}

/// Options of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    pub mode: Mode,
    pub schedule: ScheduleSpec,
    pub forecast: Option<Forecast>,
    pub keep_trace: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            mode: Mode::Comfort,
            schedule: ScheduleSpec::None,
            forecast: None,
            keep_trace: false,
        }
    }
}

/// Runs `controller` on `plant` over `period` through `BuildingEnv` (the same observations and
/// action mapping as in training). The plant must stand at the period's start.
pub fn run(
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    signals: &Arc<Signals>,
    params: &HouseParams,
    period: Period,
    options: RunOptions,
) -> Result<RunOutcome, RunError> {
    let config = EnvConfig {
        params: *params,
        schedule: options.schedule,
        forecast: options.forecast,
        keep_trace: options.keep_trace,
        ..EnvConfig::new(options.mode, period)
    };
    let mut env = BuildingEnv::on_plant(config, Arc::clone(signals), plant)?;
    let mut observation = env.reset(None)?;
    let mut done = env.episode_steps() == 0;
    while !done {
        let action = controller
            .act(&observation)
            .map_err(|source| RunError::Controller {
                time_s: observation_time(&env),
                source,
            })?;
        let step = env.step(action)?;
        observation = step.observation;
        done = step.done;
    }
    let summary = env.summary();
    let had_requests = summary.flex.flex_requested_ptus > 0;
    Ok(RunOutcome {
        kpis: summary.kpis,
        control_steps: summary.control_steps,
        communication_steps: summary.control_steps * STEPS_PER_CONTROL,
        flex: had_requests.then_some(summary.flex),
        realised: summary.realised,
        ptu_outcomes: summary.ptu_outcomes,
        trace: summary.trace,
    })
}

fn observation_time<P: Plant>(env: &BuildingEnv<P>) -> f64 {
    env.config().period.start_s as f64 + env.steps_done() as f64 * CONTROL_STEP_S
}

/// Writes the trace as CSV (one row per control step, times in the calendar's UTC+01:00).
pub fn write_trace_csv(rows: &[TraceRow], out: &mut dyn std::io::Write) -> std::io::Result<()> {
    writeln!(
        out,
        "time,indoor_c,tank_c,supply_c,hp_set_c,pump_modulation,hp_electric_w,heat_delivered_w,outdoor_c,ghi_w_m2,price_sek_per_kwh,co2_g_per_kwh"
    )?;
    for r in rows {
        writeln!(
            out,
            "{},{:.4},{:.4},{:.4},{:.2},{:.1},{:.2},{:.2},{:.3},{:.1},{:.5},{:.2}",
            calendar::display_time(r.time_s.round() as i64).to_rfc3339(),
            r.indoor_c,
            r.tank_c,
            r.supply_c,
            r.hp_set_c,
            r.pump_modulation,
            r.hp_electric_w,
            r.heat_delivered_w,
            r.outdoor_c,
            r.ghi_w_m2,
            r.price_sek_per_kwh,
            r.co2_g_per_kwh,
        )?;
    }
    Ok(())
}
