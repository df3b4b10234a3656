//! The controllers the service can run, by name: the rule-based benchmark and every policy of
//! the shipped manifest. An ONNX Runtime session is built (and its file checked) once: a run
//! takes an idle session of its policy, or builds one when all are busy, and gives it back when
//! it ends, so a busy server keeps about one session per policy per concurrent run. The
//! perfect-foresight optima (`optimum-cost`, `optimum-energy`) are controllers of the command
//! line's runs only, solved for each run's house, weather and period. The MPC (`mpc`,
//! `mpc-energy`) plans for each run too, and runs a building in the service as well (answering
//! requests inside the delivery guard); the transitions it plans on are computed once per house
//! and kept for the [`MPC_HOUSES_KEPT`] houses used last.

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use heatflex_env::{
    Action, BatchController, CongestionSchedule, Controller, ControllerError, EachRun, Mode,
    MpcController, MpcSettings, Objective, Observation, OptimumController, OptimumPlan,
    OptimumSettings, Period, PlanCache, Rbc, Transitions, mpc::mpc_objective,
};
use heatflex_house::{HouseParams, Signals, WeatherSeries};
use heatflex_policy::{Manifest, OnnxPolicy, PolicyError, manifest};

/// The controllers available to this process.
#[derive(Debug, Clone)]
pub struct Controllers {
    manifest: Option<Manifest>,
    sessions: Arc<SessionPool>,
    mpc_transitions: Arc<TransitionsKept>,
    mpc_plans: Arc<PlanCache>,
}

impl Default for Controllers {
    /// The RBC and the controllers solved per run, with no policies.
    fn default() -> Self {
        Self {
            manifest: None,
            sessions: Arc::default(),
            mpc_transitions: Arc::default(),
            mpc_plans: Arc::new(PlanCache::new(MPC_PLANS_KEPT)),
        }
    }
}

/// The controller names of the MPC: controllers of the command line's runs and of buildings in
/// the service, planned per run.
pub const MPC_CONTROLLERS: [&str; 2] = ["mpc", "mpc-energy"];

/// Houses whose MPC transitions are kept (about 3.6 MB per outdoor-temperature row used, 10–20
/// rows for a winter: `docs/controllers.md`, "The MPC in the service").
pub const MPC_HOUSES_KEPT: usize = 8;

/// MPC plans kept, process-wide (5–7 MB each: a day's plan and the one made at 13:00 to the end
/// of the next): an MPC building's warm-up, its run without requests and each dispatch to the
/// house plan the same day alike.
pub const MPC_PLANS_KEPT: usize = 8;

/// The MPC's transitions of the houses used last, by their parameters, the last used at the end.
#[derive(Debug, Default)]
struct TransitionsKept {
    houses: Mutex<Vec<(String, Arc<Transitions>)>>,
}

impl TransitionsKept {
    fn of(
        &self,
        objective: Objective,
        settings: &MpcSettings,
        params: HouseParams,
    ) -> Result<Arc<Transitions>, ControllerError> {
        let key = format!("{params:?}");
        let mut houses = self.houses.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = houses.iter().position(|(k, _)| *k == key) {
            let kept = houses.remove(i);
            let transitions = Arc::clone(&kept.1);
            houses.push(kept);
            return Ok(transitions);
        }
        let transitions = Arc::new(MpcController::transitions_for(objective, settings, params)?);
        if houses.len() >= MPC_HOUSES_KEPT {
            houses.remove(0);
        }
        houses.push((key, Arc::clone(&transitions)));
        Ok(transitions)
    }
}

/// What a run's controller may be solved for: the house, its weather and prices, the period, and
/// the flexibility requests it answers (an MPC plans with them).
#[derive(Debug, Clone, Copy)]
pub struct RunSetting<'a> {
    pub params: &'a HouseParams,
    pub weather: &'a Arc<WeatherSeries>,
    pub signals: &'a Arc<Signals>,
    pub period: Period,
    pub requests: Option<&'a CongestionSchedule>,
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
            ..Self::default()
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

    /// The installed flexibility (stage-3) policies.
    pub fn flex_policies(&self) -> Vec<String> {
        self.manifest
            .as_ref()
            .map(|m| {
                m.policies
                    .iter()
                    .filter(|p| p.flexibility)
                    .map(|p| p.name.clone())
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The one rule for which controllers may run a building and answer its requests: the RBC
    /// (the household's own heating curve, its offset moved by the delivery guard), the
    /// installed flexibility policies and the MPC (planning with the request's bounds, inside the
    /// delivery guard too); a later controller joins here when it can answer requests.
    pub fn answering(&self) -> Vec<String> {
        std::iter::once("rbc".to_owned())
            .chain(self.flex_policies())
            .chain(MPC_CONTROLLERS.map(str::to_owned))
            .collect()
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
        if let Some(mpc) = self.mpc_for(name, setting)? {
            return Ok(Box::new(mpc));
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

    /// The MPC of `name` for a run in `setting`, if `name` is an MPC's.
    fn mpc_for(
        &self,
        name: &str,
        setting: RunSetting<'_>,
    ) -> Result<Option<MpcController>, ControllerLookupError> {
        let Some(objective) = mpc_objective(name) else {
            return Ok(None);
        };
        let settings = MpcSettings::default();
        let transitions = self
            .mpc_transitions
            .of(objective, &settings, *setting.params)?;
        let mpc = MpcController::on(
            objective,
            settings,
            transitions,
            Arc::clone(setting.weather),
            Arc::clone(setting.signals),
            setting.period.start_s,
        )
        .keeping_plans_in(Arc::clone(&self.mpc_plans));
        Ok(Some(match setting.requests {
            Some(requests) => mpc.answering(requests.clone()),
            None => mpc,
        }))
    }

    /// [`Self::batch`] for `runs` runs in one `setting`: an MPC's runs are siblings that plan
    /// once for all ([`MpcController::sibling`]).
    pub fn batch_for_run(
        &self,
        name: &str,
        runs: usize,
        setting: RunSetting<'_>,
    ) -> Result<Box<dyn BatchController>, ControllerLookupError> {
        let Some(first) = self.mpc_for(name, setting)? else {
            return self.batch(name, runs);
        };
        let mut each: Vec<Box<dyn Controller>> = (1..runs)
            .map(|_| Box::new(first.sibling()) as Box<dyn Controller>)
            .collect();
        each.insert(0, Box::new(first));
        Ok(Box::new(EachRun(each)))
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

    /// Two MPCs of one house, weather, prices and requests plan a period once; other requests
    /// are another plan.
    #[test]
    fn mpcs_of_the_same_setting_plan_once_and_other_requests_plan_again() {
        let controllers = Controllers::default();
        let data = heatflex_house::Dataset::embedded().unwrap();
        let date = |s: &str| s.parse().unwrap();
        let period = Period::from_dates(date("2024-01-09"), date("2024-01-10")).unwrap();
        let params = HouseParams::default();
        let mut requests = CongestionSchedule::none(period.start_s, period.end_s, 3600);
        let first_action = |requests: &CongestionSchedule| {
            let setting = RunSetting {
                params: &params,
                weather: &data.weather,
                signals: &data.signals,
                period,
                requests: Some(requests),
            };
            let mut mpc = controllers.build_for_run("mpc-energy", setting).unwrap();
            let observation = Observation {
                temp_indoor: 21.5,
                temp_tank: 35.0,
                temp_outdoor: data.weather.temperature_c(period.start_s as f64),
                ..Observation::default()
            };
            mpc.act(&observation).unwrap()
        };
        let plans = || controllers.mpc_plans.solved();
        let first = first_action(&requests);
        assert_eq!(plans(), 1);
        assert_eq!(
            first_action(&requests),
            first,
            "the same plan, the same action"
        );
        assert_eq!(plans(), 1, "taken from the cache");
        requests.congested.push(heatflex_env::flex::CongestedPtu {
            index: 17,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.1,
        });
        first_action(&requests);
        assert_eq!(plans(), 2, "another request, another plan");
    }
}
