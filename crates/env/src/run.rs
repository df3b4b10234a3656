//! The season runner: drives a `Plant` with a `Controller` at the study's time steps, records the
//! KPIs and (optionally) a trace of every control step.

use std::sync::Arc;

use heatflex_house::{HouseParams, Plant, Signals};
use serde::Serialize;

use crate::controller::{Controller, ControllerError};
use crate::env::{BuildingEnv, EnvConfig, EnvError, ScheduleSpec};
use crate::flex::{FlexKpis, Forecast, PtuOutcome};
use crate::kpi::Kpis;
use crate::period::{CONTROL_STEP_S, Period, STEPS_PER_CONTROL};
use crate::reward::Mode;
use crate::trace::TraceRow;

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
