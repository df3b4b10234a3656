//! The controllers the service can run, by name: the rule-based benchmark and every policy of
//! the shipped manifest. An ONNX Runtime session is built (and its file checked) once: a run
//! takes an idle session of its policy, or builds one when all are busy, and gives it back when
//! it ends, so a busy server keeps about one session per policy per concurrent run. The
//! perfect-foresight optima (`optimum-cost`, `optimum-energy`) and the MPC (`mpc`, `mpc-energy`)
//! are controllers of the command line's runs only: each is solved (the MPC plans) for its house,
//! weather and period.

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use heatflex_env::{
    Action, BatchController, Controller, ControllerError, EachRun, Mode, MpcController,
    MpcSettings, Objective, Observation, OptimumController, OptimumPlan, OptimumSettings, Period,
    Rbc, mpc::mpc_objective,
};
use heatflex_house::{HouseParams, Signals, WeatherSeries};
use heatflex_policy::{Manifest, OnnxPolicy, PolicyError, manifest};

/// The controllers available to this process.
#[derive(Debug, Clone, Default)]
pub struct Controllers {
    manifest: Option<Manifest>,
    sessions: Arc<SessionPool>,
}

/// What a run's controller may be solved for: the house, its weather and prices, the period.
#[derive(Debug, Clone, Copy)]
pub struct RunSetting<'a> {
    pub params: &'a HouseParams,
    pub weather: &'a Arc<WeatherSeries>,
    pub signals: &'a Arc<Signals>,
    pub period: Period,
}

/// Idle ONNX policies by name, ready for the next run.
#[derive(Debug, Default)]
struct SessionPool {
    idle: Mutex<HashMap<String, Vec<OnnxPolicy>>>,
}

/// Idle sessions kept per policy: more concurrent runs than this build their own and drop them.
const MAX_IDLE_PER_POLICY: usize = 16;

impl SessionPool {
    fn take(&self, name: &str) -> Option<OnnxPolicy> {
        self.idle
            .lock()
            .ok()
            .and_then(|mut idle| idle.get_mut(name).and_then(Vec::pop))
    }

    fn give_back(&self, policy: OnnxPolicy) {
        if let Ok(mut idle) = self.idle.lock() {
            let list = idle.entry(policy.name().to_owned()).or_default();
            if list.len() < MAX_IDLE_PER_POLICY {
                list.push(policy);
            }
        }
    }
}

/// An ONNX policy borrowed from the pool for one run (returned when dropped). The policy has no
/// state between steps, so the next run gets it as good as new.
struct PooledPolicy {
    policy: Option<OnnxPolicy>,
    pool: Arc<SessionPool>,
}

impl Controller for PooledPolicy {
    fn name(&self) -> &str {
        self.policy.as_ref().map_or("", |p| p.name())
    }

    fn act(&mut self, observation: &Observation) -> Result<Action, ControllerError> {
        self.policy()?.act(observation)
    }

    fn memoryless(&self) -> bool {
        self.policy.as_ref().is_some_and(Controller::memoryless)
    }
}

impl BatchController for PooledPolicy {
    fn name(&self) -> &str {
        Controller::name(self)
    }

    fn act_batch(
        &mut self,
        observations: &[Observation],
        actions: &mut Vec<Action>,
    ) -> Result<(), ControllerError> {
        self.policy()?.act_batch(observations, actions)
    }

    fn memoryless(&self) -> bool {
        Controller::memoryless(self)
    }
}

impl PooledPolicy {
    fn policy(&mut self) -> Result<&mut OnnxPolicy, ControllerError> {
        self.policy.as_mut().ok_or_else(|| ControllerError {
            controller: String::new(),
            reason: "the policy was returned".into(),
        })
    }
}

impl Drop for PooledPolicy {
    fn drop(&mut self) {
        if let Some(p) = self.policy.take() {
            self.pool.give_back(p);
        }
    }
}

/// A controller that cannot be had.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerLookupError {
    #[error("unknown controller `{name}` (available: {available})")]
    Unknown { name: String, available: String },
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error(transparent)]
    Optimum(#[from] ControllerError),
}

impl Controllers {
    /// The RBC plus the policies in `dir` (or the discovered `policies/` folder, if any).
    pub fn discover(dir: Option<&Path>) -> Result<Self, PolicyError> {
        let dir = match dir {
            Some(d) => Some(d.to_path_buf()),
            None => manifest::find_policies_dir(),
        };
        let manifest = match dir {
            Some(d) if d.join(manifest::MANIFEST_FILE).is_file() => Some(Manifest::load(&d)?),
            Some(d) if std::env::var_os("HEATFLEX_POLICIES").is_some() => {
                return Err(PolicyError::Manifest {
                    path: d.join(manifest::MANIFEST_FILE).display().to_string(),
                    problem: "no such file".into(),
                });
            }
            _ => None,
        };
        Ok(Self {
            manifest,
            sessions: Arc::default(),
        })
    }

    pub fn manifest(&self) -> Option<&Manifest> {
        self.manifest.as_ref()
    }

    /// Names of the available controllers: `rbc` first, then the policies.
    pub fn available(&self) -> Vec<String> {
        let mut names = vec!["rbc".to_owned()];
        if let Some(m) = &self.manifest {
            names.extend(m.names().into_iter().map(str::to_owned));
        }
        names
    }

    /// The operating mode a controller's observations carry (the RBC's is irrelevant to it).
    pub fn mode_of(&self, name: &str) -> Mode {
        self.manifest
            .as_ref()
            .and_then(|m| m.entry(name))
            .and_then(|e| Mode::parse(&e.mode))
            .unwrap_or(Mode::Comfort)
    }

    /// A controller of the given name for one run: a fresh RBC, or an ONNX policy from the pool.
    pub fn build(&self, name: &str) -> Result<Box<dyn Controller>, ControllerLookupError> {
        if name == "rbc" {
            return Ok(Box::new(Rbc::default()));
        }
        Ok(Box::new(self.pooled(name)?))
    }

    /// Whether `name` is a controller a command-line run can have: one of [`Self::available`], a
    /// perfect-foresight optimum or an MPC.
    pub fn runs_controller(&self, name: &str) -> Result<(), ControllerLookupError> {
        if Self::solved_per_run(name) {
            return Ok(());
        }
        self.build(name).map(drop)
    }

    /// Whether `name` is solved for each run's house, weather and period (an optimum or an
    /// MPC): such a controller runs house by house, through [`Self::build_for_run`] only.
    pub fn solved_per_run(name: &str) -> bool {
        Objective::from_controller_name(name).is_some() || mpc_objective(name).is_some()
    }

    /// [`Self::build`] for one run in `setting`; an optimum is solved for it first (minutes for a
    /// season, once per setting in this process).
    pub fn build_for_run(
        &self,
        name: &str,
        setting: RunSetting<'_>,
    ) -> Result<Box<dyn Controller>, ControllerLookupError> {
        if let Some(objective) = mpc_objective(name) {
            return Ok(Box::new(MpcController::new(
                objective,
                MpcSettings::default(),
                *setting.params,
                Arc::clone(setting.weather),
                Arc::clone(setting.signals),
                setting.period.start_s,
            )?));
        }
        let Some(objective) = Objective::from_controller_name(name) else {
            return self.build(name);
        };
        let plan = OptimumPlan::solve(
            objective,
            OptimumSettings::default(),
            *setting.params,
            Arc::clone(setting.weather),
            setting.signals,
            setting.period,
        )?;
        Ok(Box::new(OptimumController::new(Arc::new(plan))))
    }

    /// An ONNX policy of the manifest from the pool (or a new session when all are busy).
    fn pooled(&self, name: &str) -> Result<PooledPolicy, ControllerLookupError> {
        match &self.manifest {
            Some(m) if m.entry(name).is_some() => {
                let policy = match self.sessions.take(name) {
                    Some(p) => p,
                    None => m.open(name)?,
                };
                Ok(PooledPolicy {
                    policy: Some(policy),
                    pool: Arc::clone(&self.sessions),
                })
            }
            _ => Err(self.unknown(name)),
        }
    }

    /// A controller of the given name for `runs` runs taken together: one RBC per run, or one
    /// ONNX Runtime session of the policy (from the pool) asked once per step for all runs.
    pub fn batch(
        &self,
        name: &str,
        runs: usize,
    ) -> Result<Box<dyn BatchController>, ControllerLookupError> {
        if name == "rbc" {
            let each = (0..runs)
                .map(|_| Box::new(Rbc::default()) as Box<dyn Controller>)
                .collect();
            return Ok(Box::new(EachRun(each)));
        }
        Ok(Box::new(self.pooled(name)?))
    }

    fn unknown(&self, name: &str) -> ControllerLookupError {
        ControllerLookupError::Unknown {
            name: name.to_owned(),
            available: self.available().join(", "),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_onnx_session_is_built_once_and_reused_run_after_run() {
        let controllers = Controllers::discover(None).unwrap();
        let idle = || {
            controllers
                .sessions
                .idle
                .lock()
                .unwrap()
                .get("comfort")
                .map_or(0, Vec::len)
        };
        assert_eq!(idle(), 0);
        let first = controllers.build("comfort").unwrap();
        let second = controllers.build("comfort").unwrap();
        assert_eq!(idle(), 0, "both runs hold one");
        drop(first);
        drop(second);
        assert_eq!(idle(), 2, "given back when the runs end");
        let mut again = controllers.build("comfort").unwrap();
        assert_eq!(idle(), 1, "taken from the pool, not built");
        let action = again.act(&Observation::default()).unwrap();
        assert!(action.offset_steps().abs() <= 3);
        assert_eq!(again.name(), "comfort");
    }
}
