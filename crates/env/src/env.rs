//! `BuildingEnv`: the house as a reinforcement-learning environment (SPEC §3). One episode is a
//! period of the plant; one step is one 5-minute control step (five 60 s communication steps).
//! Training (through the Python bindings) and serving (the season runner, the API) both go
//! through this type, so a policy sees in service exactly what it saw in training.

use std::sync::Arc;

use heatflex_house::{
    HouseParams, Measurements, Plant, PlantError, PlantInput, Signals, heating_curve_c,
    nominal_electric_power_w,
};
use serde::Serialize;

use crate::action::Action;
use crate::flex::{CongestedPtu, CongestionSchedule, FlexKpis, FlexTracker, Forecast, PtuOutcome};
use crate::kpi::{KpiAccumulator, KpiSettings, Kpis};
use crate::observation::{Observation, ObservationBuilder, ObservationSettings};
use crate::period::{COMMUNICATION_STEP_S, CONTROL_STEP_S, Period, STEPS_PER_CONTROL};
use crate::reward::{Mode, RewardBreakdown, RewardWeights, reward};
use crate::trace::TraceRow;

/// Which congestion schedule an episode runs with.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum ScheduleSpec {
    /// No requests.
    None,
    /// The study's daily 15:00–22:00, 0–500 Wh/h window.
    Study,
    /// A random schedule, drawn anew at every reset from the episode's seed.
    Random,
    /// A given schedule (must start at the period's start).
    Fixed(CongestionSchedule),
}

/// Everything that defines an environment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnvConfig {
    pub mode: Mode,
    /// Stage 3: add the flexibility reward.
    pub flex_rewards: bool,
    pub period: Period,
    pub params: HouseParams,
    pub weights: RewardWeights,
    pub schedule: ScheduleSpec,
    /// The D-prognosis the requests refer to (hourly energies from the period's start).
    pub forecast: Option<Forecast>,
    pub base_price_sek_per_kwh: f64,
    pub base_co2_g_per_kwh: f64,
    pub keep_trace: bool,
}

impl EnvConfig {
    /// A comfort-mode environment without requests over `period` with the default house.
    pub fn new(mode: Mode, period: Period) -> Self {
        Self {
            mode,
            flex_rewards: false,
            period,
            params: HouseParams::default(),
            weights: RewardWeights::default(),
            schedule: ScheduleSpec::None,
            forecast: None,
            base_price_sek_per_kwh: 0.40,
            base_co2_g_per_kwh: 25.0,
            keep_trace: false,
        }
    }

    fn observation_settings(&self) -> ObservationSettings {
        ObservationSettings {
            mode: self.mode as u8,
            temp_set_c: self.params.indoor_setpoint_c,
            elec_demand_nom_kw: nominal_electric_power_w(&self.params) / 1000.0,
            base_price_sek_per_kwh: self.base_price_sek_per_kwh,
            base_co2_g_per_kwh: self.base_co2_g_per_kwh,
        }
    }

    fn kpi_settings(&self) -> KpiSettings {
        KpiSettings {
            setpoint_c: self.params.indoor_setpoint_c,
            floor_area_m2: self.params.floor_area_m2,
            ..KpiSettings::default()
        }
    }

    fn congestion(&self, seed: u64) -> CongestionSchedule {
        let (start, end) = (self.period.start_s, self.period.end_s);
        match &self.schedule {
            ScheduleSpec::None => CongestionSchedule::none(start, end, 3600),
            ScheduleSpec::Study => CongestionSchedule::study(start, end),
            ScheduleSpec::Random => CongestionSchedule::random(start, end, seed),
            ScheduleSpec::Fixed(s) => s.clone(),
        }
    }
}

/// An environment that cannot start or step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    #[error("plant failed at simulation time {time_s} s: {source}")]
    Plant { time_s: f64, source: PlantError },
    #[error("the episode is over: reset first")]
    EpisodeOver,
    #[error("the plant stands at {plant_s} s, the period starts at {period_s} s")]
    Misaligned { plant_s: f64, period_s: i64 },
    #[error("this environment was built on one plant and cannot be reset to a new episode")]
    NoPlantFactory,
    #[error("{0}")]
    Config(String),
}

/// Makes a fresh plant at a simulation time (for resets).
pub type PlantFactory<P> = Box<dyn FnMut(f64) -> Result<P, PlantError> + Send + Sync>;

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Step {
    pub observation: Observation,
    pub reward: RewardBreakdown,
    /// The period is over (a time limit: truncation in Gymnasium's terms).
    pub done: bool,
    pub time_s: f64,
}

/// Everything an episode produced.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeSummary {
    pub kpis: Kpis,
    pub flex: FlexKpis,
    /// Requested PTUs with their outcome.
    pub ptu_outcomes: Vec<PtuOutcome>,
    /// Hourly energy of this episode: the D-prognosis a run without requests makes.
    pub realised: Forecast,
    pub control_steps: usize,
    pub reward_sum: f64,
    #[serde(skip)]
    pub trace: Vec<TraceRow>,
}

/// The environment.
pub struct BuildingEnv<P: Plant> {
    config: EnvConfig,
    signals: Arc<Signals>,
    factory: Option<PlantFactory<P>>,
    plant: Option<P>,
    builder: ObservationBuilder,
    flex: FlexTracker,
    kpis: KpiAccumulator,
    applied: PlantInput,
    last: Measurements,
    observation: Observation,
    steps_done: usize,
    total_steps: usize,
    reward_sum: f64,
    trace: Vec<TraceRow>,
    episodes: u64,
    started: bool,
}

impl<P: Plant> BuildingEnv<P> {
    /// An environment that makes a new plant for every episode.
    pub fn new(
        config: EnvConfig,
        signals: Arc<Signals>,
        factory: PlantFactory<P>,
    ) -> Result<Self, EnvError> {
        Self::build(config, signals, Some(factory), None)
    }

    /// An environment for one episode on a plant standing at the period's start.
    pub fn on_plant(config: EnvConfig, signals: Arc<Signals>, plant: P) -> Result<Self, EnvError> {
        if (plant.time_s() - config.period.start_s as f64).abs() > 1e-6 {
            return Err(EnvError::Misaligned {
                plant_s: plant.time_s(),
                period_s: config.period.start_s,
            });
        }
        Self::build(config, signals, None, Some(plant))
    }

    fn build(
        config: EnvConfig,
        signals: Arc<Signals>,
        factory: Option<PlantFactory<P>>,
        plant: Option<P>,
    ) -> Result<Self, EnvError> {
        config
            .params
            .validate()
            .map_err(|e| EnvError::Config(e.to_string()))?;
        let ptu_s = match &config.schedule {
            ScheduleSpec::Fixed(s) => s.ptu_s,
            _ => 3600,
        };
        if let Some(f) = &config.forecast
            && (f.start_s != config.period.start_s || f.ptu_s != ptu_s)
        {
            return Err(EnvError::Config(format!(
                "the forecast must have the schedule's {ptu_s} s PTUs from the period's start"
            )));
        }
        let total_steps = config.period.control_steps();
        let flex = FlexTracker::new(config.congestion(0), config.forecast.clone());
        Ok(Self {
            builder: ObservationBuilder::new(config.observation_settings()),
            kpis: KpiAccumulator::new(config.kpi_settings(), 0),
            flex,
            signals,
            factory,
            plant,
            applied: PlantInput {
                hp_set_c: 0.0,
                pump_modulation: 0.0,
            },
            last: Measurements::default(),
            observation: Observation::default(),
            steps_done: 0,
            total_steps,
            reward_sum: 0.0,
            trace: Vec::new(),
            episodes: 0,
            started: false,
            config,
        })
    }

    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// Starts an episode: a fresh plant at the period's start (the given one for the first episode
    /// of an `on_plant` environment), a new random schedule from `seed` where the config asks
    /// for one. Returns the first observation.
    pub fn reset(&mut self, seed: Option<u64>) -> Result<Observation, EnvError> {
        let start = self.config.period.start_s as f64;
        let fresh = match (&mut self.factory, self.started) {
            (Some(factory), _) => Some(factory(start).map_err(|source| EnvError::Plant {
                time_s: start,
                source,
            })?),
            (None, false) => None,
            (None, true) => return Err(EnvError::NoPlantFactory),
        };
        if let Some(p) = fresh {
            self.plant = Some(p);
        }
        let plant = self.plant.as_ref().ok_or(EnvError::NoPlantFactory)?;
        self.started = true;
        let episode_seed = seed.unwrap_or(self.episodes);
        self.episodes += 1;
        self.flex = FlexTracker::new(
            self.config.congestion(episode_seed),
            self.config.forecast.clone(),
        );
        self.kpis = KpiAccumulator::new(
            self.config.kpi_settings(),
            self.total_steps * STEPS_PER_CONTROL,
        );
        self.builder = ObservationBuilder::new(self.config.observation_settings());
        self.trace = Vec::with_capacity(if self.config.keep_trace {
            self.total_steps
        } else {
            0
        });
        self.steps_done = 0;
        self.reward_sum = 0.0;
        self.last = plant.measurements();
        self.flex.start(self.last.hp_electric_energy_j);
        self.applied = PlantInput {
            hp_set_c: heating_curve_c(&self.config.params, self.last.outdoor_c, 0),
            pump_modulation: 0.0,
        };
        let flex = self.flex.observe(start, self.last.hp_electric_energy_j);
        self.observation = self.builder.observe(
            &self.last,
            self.applied.hp_set_c,
            self.applied.pump_modulation,
            &self.signals,
            flex,
        );
        Ok(self.observation)
    }

    /// Applies an action for one control step.
    pub fn step(&mut self, action: Action) -> Result<Step, EnvError> {
        let (t0, start) = self.begin_control_step(action)?;
        for _ in 0..STEPS_PER_CONTROL {
            let plant = self.plant.as_mut().ok_or(EnvError::NoPlantFactory)?;
            let t = plant.time_s();
            let measurements = plant
                .step(self.applied, COMMUNICATION_STEP_S)
                .map_err(|source| EnvError::Plant { time_s: t, source })?;
            self.record_communication_step(t, measurements);
        }
        self.end_control_step(t0, start)
    }

    /// Takes one control step in each of `envs`, each with its own action: what
    /// [`BuildingEnv::step`] does on each in turn, with the plants stepped together by
    /// [`Plant::step_each`] (which a model may interleave). The new observations are each env's
    /// [`BuildingEnv::observation`]. `measurements` is scratch space kept by the caller.
    pub fn step_together(
        envs: &mut [&mut Self],
        actions: &[Action],
        measurements: &mut Vec<Measurements>,
    ) -> Result<(), EnvError> {
        if envs.len() != actions.len() {
            return Err(EnvError::Config(format!(
                "{} actions for {} environments",
                actions.len(),
                envs.len()
            )));
        }
        let mut starts = Vec::with_capacity(envs.len());
        for (env, action) in envs.iter_mut().zip(actions) {
            starts.push(env.begin_control_step(*action)?);
        }
        let inputs: Vec<PlantInput> = envs.iter().map(|env| env.applied).collect();
        measurements.clear();
        {
            let mut plants = envs
                .iter_mut()
                .map(|env| env.plant.as_mut().ok_or(EnvError::NoPlantFactory))
                .collect::<Result<Vec<&mut P>, _>>()?;
            P::step_each(
                &mut plants,
                &inputs,
                COMMUNICATION_STEP_S,
                STEPS_PER_CONTROL,
                measurements,
            )
            .map_err(|source| EnvError::Plant {
                time_s: starts.first().map_or(0.0, |(t0, _)| *t0),
                source,
            })?;
        }
        let per_env = measurements.chunks_exact(STEPS_PER_CONTROL);
        for ((env, (t0, start)), steps) in envs.iter_mut().zip(starts).zip(per_env) {
            let mut t = t0;
            for m in steps {
                env.record_communication_step(t, *m);
                t = m.time_s;
            }
            env.end_control_step(t0, start)?;
        }
        Ok(())
    }

    /// Applies `action` for the coming control step: the time it starts at and the measurements
    /// it starts from.
    fn begin_control_step(&mut self, action: Action) -> Result<(f64, Measurements), EnvError> {
        if !self.started || self.steps_done >= self.total_steps {
            return Err(EnvError::EpisodeOver);
        }
        let plant = self.plant.as_ref().ok_or(EnvError::NoPlantFactory)?;
        let t0 = plant.time_s();
        self.applied = PlantInput {
            hp_set_c: heating_curve_c(
                &self.config.params,
                self.last.outdoor_c,
                action.offset_steps(),
            ),
            pump_modulation: action.pump_modulation(),
        };
        Ok((t0, self.last))
    }

    /// Books one communication step that started at `t`.
    fn record_communication_step(&mut self, t: f64, measurements: Measurements) {
        self.last = measurements;
        self.kpis.record(
            &self.last,
            COMMUNICATION_STEP_S,
            self.signals.price_sek_per_kwh(t),
            self.signals.co2_g_per_kwh(t),
        );
    }

    /// Closes the control step that started at `t0` from `start`: flexibility, observation,
    /// reward and trace.
    fn end_control_step(&mut self, t0: f64, start: Measurements) -> Result<Step, EnvError> {
        let t_end = self
            .plant
            .as_ref()
            .ok_or(EnvError::NoPlantFactory)?
            .time_s();
        let energy = self.last.hp_electric_energy_j;
        let status = self.flex.step_status(t0, t_end, energy);
        let next_flex = self.flex.observe(t_end, energy);
        self.observation = self.builder.observe(
            &self.last,
            self.applied.hp_set_c,
            self.applied.pump_modulation,
            &self.signals,
            next_flex,
        );
        let r = reward(
            self.config.mode,
            self.config.flex_rewards,
            &self.config.weights,
            &self.observation,
            &status,
        );
        self.reward_sum += r.total;
        if self.config.keep_trace {
            self.trace.push(TraceRow {
                time_s: t0,
                indoor_c: self.last.indoor_c,
                tank_c: self.last.tank_c,
                supply_c: self.last.supply_c,
                hp_set_c: self.applied.hp_set_c,
                pump_modulation: self.applied.pump_modulation,
                hp_electric_w: (self.last.hp_electric_energy_j - start.hp_electric_energy_j)
                    / CONTROL_STEP_S,
                heat_delivered_w: (self.last.load_heat_energy_j - start.load_heat_energy_j)
                    / CONTROL_STEP_S,
                outdoor_c: self.last.outdoor_c,
                ghi_w_m2: self.last.ghi_w_m2,
                price_sek_per_kwh: self.signals.price_sek_per_kwh(t0),
                co2_g_per_kwh: self.signals.co2_g_per_kwh(t0),
            });
        }
        self.steps_done += 1;
        Ok(Step {
            observation: self.observation,
            reward: r,
            done: self.steps_done >= self.total_steps,
            time_s: t_end,
        })
    }

    /// The current observation.
    pub fn observation(&self) -> &Observation {
        &self.observation
    }

    /// Control steps in an episode.
    pub fn episode_steps(&self) -> usize {
        self.total_steps
    }

    /// Control steps taken in this episode.
    pub fn steps_done(&self) -> usize {
        self.steps_done
    }

    /// KPIs and flexibility outcomes of the episode so far.
    pub fn summary(&mut self) -> EpisodeSummary {
        let mut kpis = self.kpis.finish();
        let flex = self.flex.kpis();
        if !self.flex.schedule().congested.is_empty() {
            kpis.flex_response_rate = Some(flex.flex_response_rate);
            kpis.flex_activated_kwh = Some(flex.flex_activated_kwh);
        }
        EpisodeSummary {
            kpis,
            flex,
            ptu_outcomes: self.flex.outcomes().to_vec(),
            realised: self.flex.realised(),
            control_steps: self.steps_done,
            reward_sum: self.reward_sum,
            trace: std::mem::take(&mut self.trace),
        }
    }

    /// A copy of this episode as it stands, with `requests` added for PTUs that have not begun:
    /// continued with the same actions it gives what this one would, and with other actions the
    /// run that would have had those requests from the start. A fork goes on with its episode and
    /// cannot start another (it has no plant factory).
    pub fn fork(&self, requests: &[CongestedPtu]) -> Result<Self, EnvError>
    where
        P: Clone,
    {
        let mut flex = self.flex.clone();
        let plant = self.plant.as_ref().ok_or(EnvError::NoPlantFactory)?;
        let now_s = plant.time_s();
        flex.add_requests(requests, now_s)
            .map_err(EnvError::Config)?;
        let mut config = self.config.clone();
        config.schedule = ScheduleSpec::Fixed(flex.schedule().clone());
        // The observation of the coming step sees a request that starts now.
        let mut observation = self.observation;
        observation.set_flex(flex.observe(now_s, self.last.hp_electric_energy_j));
        Ok(Self {
            config,
            signals: Arc::clone(&self.signals),
            factory: None,
            plant: Some(plant.clone()),
            builder: self.builder.clone(),
            flex,
            kpis: self.kpis.clone(),
            applied: self.applied,
            last: self.last,
            observation,
            steps_done: self.steps_done,
            total_steps: self.total_steps,
            reward_sum: self.reward_sum,
            trace: self.trace.clone(),
            episodes: self.episodes,
            started: self.started,
        })
    }

    /// Puts a measured state into the plant between control steps (a house's telemetry): `set`
    /// changes the plant, and the coming observation, the last measurements and the observation
    /// builder's memory read the plant's new indoor and tank temperatures. The energy ledger and
    /// the requests' accounting go on as they stood.
    pub fn resync(&mut self, set: impl FnOnce(&mut P)) -> Result<(), EnvError> {
        let plant = self.plant.as_mut().ok_or(EnvError::NoPlantFactory)?;
        set(plant);
        let now = plant.measurements();
        self.last.indoor_c = now.indoor_c;
        self.last.tank_c = now.tank_c;
        self.last.supply_c = now.supply_c;
        self.last.return_c = now.return_c;
        self.observation.temp_indoor = now.indoor_c;
        self.observation.temp_tank = now.tank_c;
        self.builder.resync(now.indoor_c, now.tank_c);
        Ok(())
    }

    /// The plant where it stands.
    pub fn plant(&self) -> Option<&P> {
        self.plant.as_ref()
    }

    /// The plant (after an episode, for its energy ledger, say).
    pub fn into_plant(self) -> Option<P> {
        self.plant
    }
}
