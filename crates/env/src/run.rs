//! The season runner: drives a `Plant` with a `Controller` at the study's time steps, records the
//! KPIs and (optionally) a trace of every control step.

use std::ops::ControlFlow;
use std::sync::Arc;

use heatflex_house::{HouseParams, Plant, Signals};
use serde::Serialize;

use crate::action::Action;
use crate::controller::{BatchController, Controller, ControllerError};
use crate::env::{BuildingEnv, EnvConfig, EnvError, ScheduleSpec};
use crate::flex::{CongestedPtu, FlexKpis, Forecast, PtuOutcome};
use crate::guard::GuardRule;
use crate::kpi::Kpis;
use crate::observation::Observation;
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
    /// The caller asked the runs to stop (a cancelled job).
    #[error("stopped after {steps_done} control steps")]
    Stopped { steps_done: usize },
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
    RunState::start(plant, signals, params, period, options)?.finish(controller)
}

/// A run in progress: the environment on its plant and the observation of the coming control
/// step. [`run`] drives one from start to end; on a plant that can be copied, a run can be taken
/// part-way, forked ([`RunState::fork`], with requests added that have not begun) and each copy
/// finished with its own controller: what the runs have in common is simulated once.
pub struct RunState<P: Plant> {
    env: BuildingEnv<P>,
    observation: Observation,
}

impl<P: Plant> RunState<P> {
    /// A run of `period` on `plant`, which must stand at the period's start.
    pub fn start(
        plant: P,
        signals: &Arc<Signals>,
        params: &HouseParams,
        period: Period,
        options: RunOptions,
    ) -> Result<Self, RunError> {
        let config = EnvConfig {
            params: *params,
            schedule: options.schedule,
            forecast: options.forecast,
            keep_trace: options.keep_trace,
            ..EnvConfig::new(options.mode, period)
        };
        let mut env = BuildingEnv::on_plant(config, Arc::clone(signals), plant)?;
        let observation = env.reset(None)?;
        Ok(Self { env, observation })
    }

    /// The period the run covers.
    pub fn period(&self) -> Period {
        self.env.config().period
    }

    /// Control steps taken so far.
    pub fn steps_done(&self) -> usize {
        self.env.steps_done()
    }

    /// The plant where the run stands.
    pub fn plant(&self) -> &P {
        self.env.plant().expect("a run is started on a plant")
    }

    /// The plant as the run left it: where it stands, to be taken on by another run.
    pub fn into_plant(self) -> P {
        self.env.into_plant().expect("a run is started on a plant")
    }

    /// The observation of the coming control step: the state the run stands in.
    pub fn observation(&self) -> &Observation {
        &self.observation
    }

    /// Takes control steps with `controller` until `steps` are done (or the run ends).
    pub fn advance(
        &mut self,
        controller: &mut dyn Controller,
        steps: usize,
    ) -> Result<(), RunError> {
        let until = steps.min(self.env.episode_steps());
        while self.env.steps_done() < until {
            let action =
                controller
                    .act(&self.observation)
                    .map_err(|source| RunError::Controller {
                        time_s: observation_time(&self.env),
                        source,
                    })?;
            self.observation = self.env.step(action)?.observation;
        }
        Ok(())
    }

    /// Puts a measured state into the run's plant before the coming control step
    /// ([`BuildingEnv::resync`]).
    pub fn resync(&mut self, set: impl FnOnce(&mut P)) -> Result<(), RunError> {
        self.env.resync(set)?;
        self.observation = *self.env.observation();
        Ok(())
    }

    /// Whether every control step of the period has been taken.
    pub fn is_done(&self) -> bool {
        self.env.steps_done() >= self.env.episode_steps()
    }

    /// Runs to the end with `controller` and returns the outcome of the whole run.
    pub fn finish(mut self, controller: &mut dyn Controller) -> Result<RunOutcome, RunError> {
        self.advance(controller, usize::MAX)?;
        Ok(self.outcome())
    }

    /// The outcome of the run so far (of the whole run once it is done).
    pub fn outcome(mut self) -> RunOutcome {
        let summary = self.env.summary();
        let had_requests = summary.flex.flex_requested_ptus > 0;
        RunOutcome {
            kpis: summary.kpis,
            control_steps: summary.control_steps,
            communication_steps: summary.control_steps * STEPS_PER_CONTROL,
            flex: had_requests.then_some(summary.flex),
            realised: summary.realised,
            ptu_outcomes: summary.ptu_outcomes,
            trace: summary.trace,
        }
    }
}

/// Takes `runs` through their periods together, one control step at a time, `controller`
/// choosing every run's action in one call per step. The runs must cover periods of the same
/// length (they stand at the same step throughout). `after_step` is told the steps done and says
/// whether to go on: [`ControlFlow::Break`] stops the runs where they stand ([`RunError::Stopped`]).
pub fn run_together<P: Plant>(
    runs: &mut [RunState<P>],
    controller: &mut dyn BatchController,
    mut after_step: impl FnMut(usize) -> ControlFlow<()>,
) -> Result<(), RunError> {
    let mut stopped = None;
    run_together_until(runs, controller, |runs| {
        let steps_done = runs[0].steps_done();
        let stop = after_step(steps_done).is_break();
        if stop {
            stopped = Some(steps_done);
        }
        stop
    })?;
    match stopped {
        Some(steps_done) => Err(RunError::Stopped { steps_done }),
        None => Ok(()),
    }
}

/// [`run_together`] until the runs are done or `enough`, asked after every control step with the
/// runs as they stand, says they have gone far enough: the runs then stand there, to be taken on
/// or ended ([`RunState::outcome`]).
pub fn run_together_until<P: Plant>(
    runs: &mut [RunState<P>],
    controller: &mut dyn BatchController,
    mut enough: impl FnMut(&[RunState<P>]) -> bool,
) -> Result<(), RunError> {
    let Some(first) = runs.first() else {
        return Ok(());
    };
    let steps = first.env.episode_steps();
    if let Some(other) = runs.iter().find(|r| r.env.episode_steps() != steps) {
        return Err(RunError::Env(EnvError::Config(format!(
            "runs of {} and {} control steps cannot go together",
            steps,
            other.env.episode_steps()
        ))));
    }
    let mut observations = Vec::with_capacity(runs.len());
    let mut actions = Vec::with_capacity(runs.len());
    let mut measurements = Vec::new();
    while !runs[0].is_done() {
        observations.clear();
        observations.extend(runs.iter().map(|r| r.observation));
        controller
            .act_batch(&observations, &mut actions)
            .map_err(|source| RunError::Controller {
                time_s: observation_time(&runs[0].env),
                source,
            })?;
        if actions.len() != runs.len() {
            return Err(RunError::Controller {
                time_s: observation_time(&runs[0].env),
                source: ControllerError {
                    controller: controller.name().to_owned(),
                    reason: format!("{} actions for {} runs", actions.len(), runs.len()),
                },
            });
        }
        {
            let mut envs: Vec<&mut BuildingEnv<P>> = runs.iter_mut().map(|r| &mut r.env).collect();
            BuildingEnv::step_together(&mut envs, &actions, &mut measurements)?;
        }
        for run in runs.iter_mut() {
            run.observation = *run.env.observation();
        }
        if enough(runs) {
            break;
        }
    }
    Ok(())
}

/// Runs of one house that go together (its options, or one run), each run with its own delivery
/// guard or none, their actions chosen by `controllers[controller]` ([`run_groups_until`]).
pub struct RunGroup<P: Plant> {
    pub runs: Vec<RunState<P>>,
    pub controller: usize,
    /// One entry per run; empty: no guard on any run.
    pub rules: Vec<Option<GuardRule>>,
}

/// Takes the runs of many houses on together, one control step at a time, every plant stepped
/// in one [`Plant::step_each`] (lanes across houses) and each controller asked once per step for
/// the runs of every group it serves. Each group goes on until its runs are done or `enough`,
/// asked after each of the group's steps with its index and runs, says it has gone far enough;
/// the group then stands there and the others go on. A group's runs move exactly as
/// [`run_together_until`] moves them alone, with a [`crate::GuardedBatch`] of its rules: a controller
/// serving several groups must be memoryless (its actions then depend on each observation alone,
/// whatever else is in the batch). The groups may stand at different steps.
pub fn run_groups_until<P: Plant>(
    groups: &mut [RunGroup<P>],
    controllers: &mut [Box<dyn BatchController>],
    mut enough: impl FnMut(usize, &[RunState<P>]) -> bool,
) -> Result<(), RunError> {
    let config = |reason: String| RunError::Env(EnvError::Config(reason));
    let mut served = vec![0usize; controllers.len()];
    for (g, group) in groups.iter().enumerate() {
        let Some(c) = controllers.get(group.controller) else {
            return Err(config(format!(
                "group {g} names controller {} of {}",
                group.controller,
                controllers.len()
            )));
        };
        served[group.controller] += 1;
        if served[group.controller] > 1 && !c.memoryless() {
            return Err(config(format!(
                "controller `{}` keeps state between steps: it cannot serve two groups",
                c.name()
            )));
        }
        if !group.rules.is_empty() && group.rules.len() != group.runs.len() {
            return Err(config(format!(
                "group {g}: {} guards for {} runs",
                group.rules.len(),
                group.runs.len()
            )));
        }
        let Some(first) = group.runs.first() else {
            return Err(config(format!("group {g} has no runs")));
        };
        let (steps, done) = (first.env.episode_steps(), first.steps_done());
        if group
            .runs
            .iter()
            .any(|r| r.env.episode_steps() != steps || r.steps_done() != done)
        {
            return Err(config(format!(
                "group {g}: its runs must cover the same steps and stand at the same step"
            )));
        }
    }
    let mut active: Vec<bool> = groups.iter().map(|g| !g.runs[0].is_done()).collect();
    let mut actions: Vec<Vec<Action>> = vec![Vec::new(); groups.len()];
    let (mut observations, mut proposed, mut measurements) = (Vec::new(), Vec::new(), Vec::new());
    let (mut asking, mut stepped) = (Vec::new(), Vec::new());
    while active.iter().any(|a| *a) {
        for (c, controller) in controllers.iter_mut().enumerate() {
            asking.clear();
            asking.extend((0..groups.len()).filter(|&g| active[g] && groups[g].controller == c));
            observations.clear();
            for &g in &asking {
                observations.extend(groups[g].runs.iter().map(|r| r.observation));
            }
            if observations.is_empty() {
                continue;
            }
            let time_s = || observation_time(&groups[asking[0]].runs[0].env);
            controller
                .act_batch(&observations, &mut proposed)
                .map_err(|source| RunError::Controller {
                    time_s: time_s(),
                    source,
                })?;
            if proposed.len() != observations.len() {
                return Err(RunError::Controller {
                    time_s: time_s(),
                    source: ControllerError {
                        controller: controller.name().to_owned(),
                        reason: format!(
                            "{} actions for {} runs",
                            proposed.len(),
                            observations.len()
                        ),
                    },
                });
            }
            let mut next = proposed.iter();
            for &g in &asking {
                let group = &mut groups[g];
                actions[g].clear();
                for (k, run) in group.runs.iter().enumerate() {
                    let action = *next.next().expect("one action per run");
                    let action = match group.rules.get_mut(k) {
                        Some(Some(rule)) => rule
                            .adjust(&run.observation, action, controller.name())
                            .map_err(|source| RunError::Controller {
                                time_s: observation_time(&run.env),
                                source,
                            })?,
                        _ => action,
                    };
                    actions[g].push(action);
                }
            }
        }
        {
            // The envs borrow the groups for one step; the actions' buffer is kept.
            let mut envs = Vec::with_capacity(stepped.capacity());
            stepped.clear();
            for (g, group) in groups.iter_mut().enumerate() {
                if active[g] {
                    envs.extend(group.runs.iter_mut().map(|r| &mut r.env));
                    stepped.extend_from_slice(&actions[g]);
                }
            }
            BuildingEnv::step_together(&mut envs, &stepped, &mut measurements)?;
        }
        for (g, group) in groups.iter_mut().enumerate() {
            if !active[g] {
                continue;
            }
            for run in group.runs.iter_mut() {
                run.observation = *run.env.observation();
            }
            if enough(g, &group.runs) || group.runs[0].is_done() {
                active[g] = false;
            }
        }
    }
    Ok(())
}

impl<P: Plant + Clone> RunState<P> {
    /// A copy of the run as it stands with `requests` added, each for a PTU that starts now or
    /// later ([`BuildingEnv::fork`]).
    pub fn fork(&self, requests: &[CongestedPtu]) -> Result<Self, RunError> {
        let env = self.env.fork(requests)?;
        let observation = *env.observation();
        Ok(Self { env, observation })
    }
}

fn observation_time<P: Plant>(env: &BuildingEnv<P>) -> f64 {
    env.config().period.start_s as f64 + env.steps_done() as f64 * CONTROL_STEP_S
}
