//! A practical model-predictive controller: the optimum's dynamic programme over a rolling
//! horizon, knowing only what a real controller knows. Prices are known once published (the
//! day-ahead auction's, for the next day, at `prices_published_h` local time the day before), so
//! each day at that hour it plans to the end of the next day (35 h), and at the start of a run to
//! the end of the day; the weather is a forecast issued at the planning time (the typical year
//! plus [`ForecastErrorModel`]). Between plans it acts as the optimum does, from the observed
//! state, on the forecast. Settings and their rationale: `docs/controllers.md`, "The MPC".

use std::sync::Arc;

use heatflex_house::calendar::SECONDS;
use heatflex_house::{HouseParams, Signals, WeatherSeries};

use crate::action::Action;
use crate::controller::{Controller, ControllerError};
use crate::flex::{CongestionSchedule, SplitMix64};
use crate::observation::Observation;
use crate::optimum::{Lookahead, Objective, OptimumPlan, OptimumSettings, PlanCache, Transitions};
use crate::period::{CONTROL_STEP_S, Period};

/// The outdoor temperature forecast's error: zero at the issue time, growing with the lead time
/// as a stationary first-order autoregression of hourly steps with standard deviation `sigma_k`
/// and correlation time `correlation_h`, drawn anew for every issue (seeded by `seed` and the
/// issue hour, so runs repeat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForecastErrorModel {
    pub sigma_k: f64,
    pub correlation_h: f64,
    pub seed: u64,
}

impl ForecastErrorModel {
    /// The errors of the hourly samples from the issue hour on (`hours` of them).
    pub fn errors(&self, issue_hour: usize, hours: usize) -> Vec<f64> {
        let mut rng = SplitMix64(self.seed ^ (issue_hour as u64).wrapping_mul(0x9e37_79b9));
        let phi = (-1.0 / self.correlation_h).exp();
        let innovation = self.sigma_k * (1.0 - phi * phi).sqrt();
        let mut error = 0.0;
        (0..hours)
            .map(|h| {
                if h > 0 {
                    error = phi * error + innovation * standard_normal(&mut rng);
                }
                error
            })
            .collect()
    }
}

/// A standard normal draw (Box–Muller).
fn standard_normal(rng: &mut SplitMix64) -> f64 {
    let uniform =
        |rng: &mut SplitMix64| ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let (u1, u2) = (uniform(rng), uniform(rng));
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// The MPC's named choices.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSettings {
    /// The dynamic programme's grids, with the comfort band the MPC holds.
    pub optimum: OptimumSettings,
    /// Local hour at which the next day's prices are known (h after 00:00 UTC+01:00).
    pub prices_published_h: f64,
    pub forecast: ForecastErrorModel,
}

impl Default for MpcSettings {
    fn default() -> Self {
        Self {
            optimum: OptimumSettings {
                // Never below the study's setpoint: the MPC buys no savings with a cooler house.
                band_c: (21.0, 22.0),
                ..OptimumSettings::default()
            },
            prices_published_h: 13.0,
            forecast: ForecastErrorModel {
                sigma_k: 1.5,
                correlation_h: 12.0,
                seed: 20_240_101,
            },
        }
    }
}

/// The controller names of the MPC by objective.
pub fn mpc_name(objective: Objective) -> &'static str {
    match objective {
        Objective::Cost => "mpc",
        Objective::Energy => "mpc-energy",
    }
}

/// The objective of an MPC controller name.
pub fn mpc_objective(name: &str) -> Option<Objective> {
    match name {
        "mpc" => Some(Objective::Cost),
        "mpc-energy" => Some(Objective::Energy),
        _ => None,
    }
}

/// Plans an MPC keeps by itself (the one it follows and the one before), when it is not given a
/// cache to share ([`MpcController::keeping_plans_in`]).
const OWN_PLANS_KEPT: usize = 2;

/// The MPC on one run.
pub struct MpcController {
    objective: Objective,
    settings: MpcSettings,
    transitions: Arc<Transitions>,
    truth: Arc<WeatherSeries>,
    signals: Arc<Signals>,
    requests: Option<Arc<CongestionSchedule>>,
    start_s: i64,
    steps_done: usize,
    plan: Option<(Arc<OptimumPlan>, usize)>,
    next_plan_s: f64,
    lookahead: Lookahead,
    kept: Arc<PlanCache>,
}

impl MpcController {
    /// An MPC for the house `params` on a run from `start_s`; the typical year `truth` is what
    /// its forecasts are made of.
    pub fn new(
        objective: Objective,
        settings: MpcSettings,
        params: HouseParams,
        truth: Arc<WeatherSeries>,
        signals: Arc<Signals>,
        start_s: i64,
    ) -> Result<Self, ControllerError> {
        let transitions = Self::transitions_for(objective, &settings, params)?;
        Ok(Self::on(
            objective,
            settings,
            Arc::new(transitions),
            truth,
            signals,
            start_s,
        ))
    }

    /// The transitions an MPC of `settings` plans on for the house `params` (shared by every
    /// MPC of that house: [`MpcController::on`]).
    pub fn transitions_for(
        objective: Objective,
        settings: &MpcSettings,
        params: HouseParams,
    ) -> Result<Transitions, ControllerError> {
        Transitions::new(params, settings.optimum.clone()).map_err(|reason| ControllerError {
            controller: mpc_name(objective).to_owned(),
            reason,
        })
    }

    /// [`MpcController::new`] on transitions at hand (their house's).
    pub fn on(
        objective: Objective,
        settings: MpcSettings,
        transitions: Arc<Transitions>,
        truth: Arc<WeatherSeries>,
        signals: Arc<Signals>,
        start_s: i64,
    ) -> Self {
        Self {
            objective,
            settings,
            transitions,
            truth,
            signals,
            requests: None,
            start_s,
            steps_done: 0,
            plan: None,
            next_plan_s: f64::NEG_INFINITY,
            lookahead: Lookahead::default(),
            kept: Arc::new(PlanCache::new(OWN_PLANS_KEPT)),
        }
    }

    /// This MPC taking its plans from `kept` and keeping them there: MPCs of the same house,
    /// weather, prices and requests then plan each period once.
    pub fn keeping_plans_in(self, kept: Arc<PlanCache>) -> Self {
        Self { kept, ..self }
    }

    /// This MPC answering the flexibility requests of `requests`: their bounds enter every
    /// plan's objective ([`crate::OptimumSettings::request_penalty_per_kwh`]), as the request
    /// is known from its arrival, before the run starts.
    pub fn answering(self, requests: CongestionSchedule) -> Self {
        Self {
            requests: (!requests.congested.is_empty()).then(|| Arc::new(requests)),
            ..self
        }
    }

    /// A fresh MPC for another run of the same setting (house, weather, prices, requests and
    /// start), keeping its plans where this one does: runs of options that differ only in their
    /// delivery guards plan once.
    pub fn sibling(&self) -> Self {
        Self {
            plan: None,
            steps_done: 0,
            next_plan_s: f64::NEG_INFINITY,
            lookahead: Lookahead::default(),
            transitions: Arc::clone(&self.transitions),
            truth: Arc::clone(&self.truth),
            signals: Arc::clone(&self.signals),
            requests: self.requests.clone(),
            kept: Arc::clone(&self.kept),
            settings: self.settings.clone(),
            ..*self
        }
    }

    /// Plans at `t`: to the end of the prices known then, on the forecast issued then.
    fn plan_at(&mut self, t: f64) -> Result<(), String> {
        let day_s = 86_400.0;
        let day_start = (t / day_s).floor() * day_s;
        let published = day_start + self.settings.prices_published_h * 3600.0;
        let (end, next) = if t >= published {
            (day_start + 2.0 * day_s, published + day_s)
        } else {
            (day_start + day_s, published)
        };
        let end = end.min(SECONDS as f64);
        let issue_hour = (t / 3600.0).floor() as usize;
        let hours = ((end - issue_hour as f64 * 3600.0) / 3600.0).ceil() as usize + 1;
        let forecast = Arc::new(self.truth.with_temperature_errors(
            issue_hour,
            &self.settings.forecast.errors(issue_hour, hours),
        ));
        let period = Period::new(t as i64, end as i64)?;
        let plan = OptimumPlan::solve_kept(
            &self.kept,
            Arc::clone(&self.transitions),
            self.objective,
            forecast,
            (&self.signals, self.requests.as_deref()),
            period,
        )
        .map_err(|e| e.reason)?;
        self.plan = Some((plan, self.steps_done));
        self.next_plan_s = next;
        self.lookahead.new_plan();
        Ok(())
    }
}

impl Controller for MpcController {
    fn name(&self) -> &str {
        mpc_name(self.objective)
    }

    fn act(&mut self, obs: &Observation) -> Result<Action, ControllerError> {
        let t = self.start_s as f64 + self.steps_done as f64 * CONTROL_STEP_S;
        let objective = self.objective;
        let fail = |reason: String| ControllerError {
            controller: mpc_name(objective).to_owned(),
            reason,
        };
        if self.plan.is_none() || t >= self.next_plan_s {
            self.plan_at(t).map_err(fail)?;
        }
        let (plan, first_step) = self.plan.as_ref().expect("just planned");
        let action = self
            .lookahead
            .choose(plan, self.steps_done - first_step, t, obs)
            .map_err(fail)?;
        self.steps_done += 1;
        Ok(action)
    }
}
