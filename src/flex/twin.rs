//! The simulated twin of a building for one local day: a warm-up to the day's start, then runs of
//! a controller over the day (and a rebound window after it) with or without requests. Pure CPU
//! work: callers run it on a blocking thread.

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;

use heatflex_env::flex::{CongestedPtu, PtuOutcome};
use heatflex_env::{
    BatchController, CongestionSchedule, DeliveryGuard, Forecast, GuardRule, Kpis, Period,
    RunGroup, RunOptions, RunOutcome, RunState, ScheduleSpec, TraceRow, run_groups_until,
};
use heatflex_house::{CompressorTimers, Dataset, HouseParams, NativePlant, Plant, Signals};
use serde::Serialize;

use crate::controllers::{ControllerLookupError, Controllers, RunSetting};
use crate::domain::IspDay;
pub use crate::domain::dispatch::GuardPlan;
use crate::domain::measurement::Measurement;
use crate::flex::bounded::Bounded;

/// How the twin is set up (documented in `docs/api.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TwinSettings {
    /// Days simulated before the requested day, with the same controller and no requests, to
    /// reach a realistic state at local midnight (shortened at the start of the data).
    pub warmup_days: i64,
    /// Simulated time after the last requested ISP, to capture the rebound, at least (s).
    pub rebound_s: i64,
    /// Simulated time after the last requested ISP at most (s): the options' runs go on past
    /// `rebound_s` until the heat they borrowed from the house is back.
    pub max_horizon_s: i64,
    /// An option's stored heat (envelope and tank, averaged over `prognosis_averaging_s`) within
    /// this of the run without requests counts as back (kWh per building).
    pub stored_heat_tolerance_kwh: f64,
    /// A measurement older than this at the day's start is ignored (s).
    pub measurement_max_age_s: i64,
    /// A generated D-prognosis gives each ISP the twin's mean demand over this window centred on
    /// it (s): longer than the compressor's on/off cycle, whose phase a day ahead is unknown.
    pub prognosis_averaging_s: i64,
}

impl Default for TwinSettings {
    fn default() -> Self {
        Self {
            warmup_days: 3,
            rebound_s: 6 * 3600,
            // Half a day after the window: a policy that holds its setpoint repays a hold
            // within hours, and what is left is valued (within 10 % of the repayment a 48-hour
            // run measures, `borrowed_heat_is_valued_within_ten_per_cent_of_its_repayment`). A
            // day cost a third more time per request, and 8 of the 13 latency bench days with an
            // offer still ended at it (docs/performance.md).
            max_horizon_s: 12 * 3600,
            // 0.1 kWh of heat is 0.02 K of the reference envelope (17.2 MJ/K), the scale of a
            // policy's own setpoint noise, or 0.12 K of its tank.
            stored_heat_tolerance_kwh: 0.1,
            // The envelope forgets its temperature with C/H ≈ 42 h; a day-old measurement still
            // says where the house stands, an older one mostly reflects a controller state that
            // no longer holds.
            measurement_max_age_s: 24 * 3600,
            // The shipped policies start the compressor 11–20 times a winter day (cycles of
            // 72–130 min on the January–March days measured in docs/api.md): two hours is about
            // one cycle.
            prognosis_averaging_s: 2 * 3600,
        }
    }
}

/// One run of the twin over a horizon that starts at the day's start.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinRun {
    pub horizon: Period,
    /// Electric energy of each ISP of the horizon (kWh).
    pub isp_energy_kwh: Vec<f64>,
    /// Indoor temperature of each ISP of the horizon: the mean at the ends of its control steps
    /// (°C).
    pub isp_indoor_c: Vec<f64>,
    pub kpis: Kpis,
    /// Requested ISPs with their outcome (empty without requests).
    pub outcomes: Vec<PtuOutcome>,
    /// Control steps whose action the delivery guard changed (0 without a guard).
    pub guard_interventions: usize,
    /// The ISPs (indices from the day's first) in which the delivery guard changed an action.
    pub guard_isps: Vec<usize>,
    /// Indoor and tank temperature at the end of each control step (°C).
    pub step_states: Vec<(f64, f64)>,
}

/// How far the runs of a request's options go (simulation seconds): at least to `min_end_s`, at
/// most to `max_end_s`, and in between to the first ISP boundary where every option's stored
/// heat, averaged over the last `averaging_s`, is within `tolerance_j` of the baseline's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunHorizon {
    pub min_end_s: i64,
    pub max_end_s: i64,
    pub averaging_s: i64,
    pub tolerance_j: f64,
}

/// Where an option's run ends against the run without requests: the differences of indoor and
/// tank temperature, and of the heat stored in envelope and tank (C·ΔT_indoor + C_tank·ΔT_tank),
/// each averaged over the horizon's last `RunHorizon::averaging_s` (a cycling compressor keeps
/// the instantaneous tank temperatures of two runs out of phase), and the stored heat's
/// difference at the horizon's last instant, which pairs with the electricity metered up to it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EndDifference {
    pub indoor_k: f64,
    pub tank_k: f64,
    pub stored_heat_j: f64,
    pub stored_heat_at_end_j: f64,
}

/// The runs of a request's options over one horizon, with the run without requests over the same
/// horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct OptionRuns {
    pub baseline: TwinRun,
    pub options: Vec<TwinRun>,
    pub ends: Vec<EndDifference>,
}

/// What a dispatched run answers: the delivery guard (none: the controller alone) and the
/// request as the controller sees it, against the energy per ISP from the day's start.
#[derive(Debug, Clone, Copy, Default)]
pub struct DispatchInputs<'a> {
    pub guard: Option<&'a GuardPlan>,
    pub congested: &'a [CongestedPtu],
    pub forecast_kwh: Option<&'a [f64]>,
    /// The house's compressor timers, which the twin's compressor keeps (none: the study's).
    pub timers: CompressorTimers,
}

/// A measured state put into a dispatched run before a control step (counted from the day's
/// start).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resync {
    pub step: usize,
    pub indoor_c: f64,
    pub tank_c: f64,
    /// Whether the house's compressor was running (from its measured power), if known: the
    /// compressor's hysteresis then starts from the house's state, not the twin's.
    pub compressor_on: Option<bool>,
    /// How long it had been so (s), as the telemetry before tells it: the compressor's timers
    /// count from there (none: free to switch).
    pub compressor_in_state_s: Option<f64>,
}

/// One control step of a dispatched run: its action and what the twin expects of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DispatchStep {
    /// From the day's start.
    pub step: usize,
    pub action: heatflex_env::Action,
    /// Mean electric power over the step (W).
    pub expected_power_w: f64,
    /// The supply setpoint the action gives (°C).
    pub supply_setpoint_c: f64,
    /// Indoor and tank temperature at the step's end (°C).
    pub indoor_c: f64,
    pub tank_c: f64,
}

/// The part of the warm-up a controller that plans (the MPC) runs, the heating curve running the
/// days before it (s): the twin's state is the indoor and tank temperatures and the compressor's,
/// which the MPC drives into its band within hours from wherever the curve leaves them, while each
/// warm-up day costs it two plans (`docs/controllers.md`, "The MPC in the service").
pub const PLANNED_WARMUP_S: i64 = 86_400;

/// A controller that keeps the actions it passes on.
struct Recording<'c> {
    inner: &'c mut dyn heatflex_env::Controller,
    actions: Vec<heatflex_env::Action>,
}

impl heatflex_env::Controller for Recording<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn act(
        &mut self,
        observation: &heatflex_env::Observation,
    ) -> Result<heatflex_env::Action, heatflex_env::ControllerError> {
        let action = self.inner.act(observation)?;
        self.actions.push(action);
        Ok(action)
    }
}

/// What a twin's day is simulated with besides the house: the data, the day's signals, the
/// controllers, and the measurement it starts from (if any).
#[derive(Clone, Copy)]
pub struct TwinInputs<'a> {
    pub data: &'a Dataset,
    pub signals: &'a Arc<Signals>,
    /// The day's weather (`crate::flex::signals::day_weather`).
    pub weather: &'a Arc<heatflex_house::WeatherSeries>,
    pub controllers: &'a Controllers,
    pub measurement: Option<&'a Measurement>,
}

/// A building's twin on one day, warmed up for one controller.
pub struct Twin<'a> {
    pub data: &'a Dataset,
    /// The day's prices and CO₂ intensities (`crate::flex::signals`).
    pub signals: &'a Arc<Signals>,
    pub controllers: &'a Controllers,
    /// The day's weather, what a controller that plans forecasts from.
    weather: &'a Arc<heatflex_house::WeatherSeries>,
    pub params: HouseParams,
    pub controller: String,
    pub day: IspDay,
    start_state: NativePlant,
    /// The cache this twin's start state is kept in, and its key: baseline runs are kept there too.
    reuse: Option<(&'a TwinCache, String)>,
    /// What names its continued start and its day's end ([`continuation_digest`]): set for a
    /// twin from [`Twin::warm_ups_stored`], whose ends are stored.
    lineage: Option<String>,
}

/// Persisted starts a twin may begin from ([`Twin::warm_up_stored`]), as
/// [`NativePlant::state_bytes`]: restored only when the process's cache does not hold the start.
#[derive(Default)]
pub struct StoredStarts<'s> {
    /// The day's own start, persisted under the same key.
    pub exact: Option<&'s [u8]>,
    /// The latest persisted start of the same house before the day, within the warm-up.
    pub earlier: Option<&'s [u8]>,
    /// The house's persisted states at the day's start under other names (key digest, state):
    /// among them, perhaps, the end of the day before's run from `earlier`
    /// ([`continuation_digest`]).
    pub at_day_start: Vec<(&'s str, &'s [u8])>,
}

/// What twins computed that later requests reuse, per process: warmed-up start states, and the
/// baseline runs (the policy without requests) from them. The key names everything a warm-up
/// depends on (the caller builds it: building and its parameters, policy, the day's instants, the
/// measurement and the signals used); a baseline run adds its horizon's end. Both are
/// deterministic functions of those, so a hit is what the computation would give, and a changed
/// input is a different key. The options of a request share their run up to the first
/// requested ISP (the policy with the D-prognosis, no request yet): that run's state there is kept
/// too, under the key, the horizon, the D-prognosis and the ISP. Bounded; the oldest entries go
/// first.
#[derive(Debug)]
pub struct TwinCache {
    starts: Bounded<NativePlant>,
    baselines: Bounded<TwinRun>,
    forks: Bounded<Arc<RunState<NativePlant>>>,
}

/// How many entries each of a [`TwinCache`]'s parts keeps (settings: `--twin-cache-*`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TwinCacheSizes {
    /// Start states (about a kilobyte each): one per building and day that plans run for, so
    /// that the houses under orders of a large fleet (`benches/gateway_load.rs`: a thousand) are
    /// not warmed up again at every telemetry post.
    pub starts: usize,
    /// Baseline runs (a run is a few kB).
    pub baselines: usize,
    /// Fork points (each holds a run's state with its trace so far: up to about 40 kB).
    pub forks: usize,
    /// The candidate options of one house for one request (`crate::flex::offers::OptionCache`:
    /// about 65 kB each, six options of a day and its rebound).
    pub options: usize,
}

impl Default for TwinCacheSizes {
    fn default() -> Self {
        Self {
            starts: 16_384,
            baselines: 512,
            forks: 128,
            options: 512,
        }
    }
}

impl Default for TwinCache {
    fn default() -> Self {
        Self::with_sizes(TwinCacheSizes::default())
    }
}

impl TwinCache {
    pub fn with_sizes(sizes: TwinCacheSizes) -> Self {
        Self {
            starts: Bounded::with_capacity(sizes.starts.max(1)),
            baselines: Bounded::with_capacity(sizes.baselines.max(1)),
            forks: Bounded::with_capacity(sizes.forks.max(1)),
        }
    }

    /// Start states held.
    pub fn len(&self) -> usize {
        self.starts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Baseline runs held.
    pub fn baselines(&self) -> usize {
        self.baselines.len()
    }

    /// Fork points held.
    pub fn forks(&self) -> usize {
        self.forks.len()
    }
}

impl<'a> Twin<'a> {
    /// [`Twin::warm_up`], or the start state `cache` holds under `key` (stored there after a
    /// warm-up).
    pub fn warm_up_cached(
        inputs: TwinInputs<'a>,
        params: HouseParams,
        controller: &str,
        day: IspDay,
        settings: &TwinSettings,
        (cache, key): (&'a TwinCache, &str),
    ) -> anyhow::Result<Self> {
        Self::warm_up_stored(
            inputs,
            (params, controller, day, settings),
            (cache, key),
            StoredStarts::default(),
        )
        .map(|(twin, _)| twin)
    }

    /// The twin's start from, in turn: `cache` under `key`; the day's persisted start
    /// (`stored.exact`, then kept in `cache`); the end of the day before's run from
    /// `stored.earlier` when one of `stored.at_day_start` is named as the warm-up from it would
    /// be ([`continuation_digest`]: the state that warm-up reaches, without running it); a
    /// warm-up from the latest persisted start before the day (`stored.earlier`) or the full
    /// [`Twin::warm_up`]. A start warmed up here is kept in `cache` and returned as state bytes
    /// too, to be persisted as the day's; a continued one is kept in `cache` only (every later
    /// twin of the day finds the stored end as this one did). [`Twin::warm_ups_stored`] for one
    /// twin (the [`StoredStart::lineage`] is the key's digest).
    pub fn warm_up_stored(
        inputs: TwinInputs<'a>,
        (params, controller, day, settings): (HouseParams, &str, IspDay, &TwinSettings),
        (cache, key): (&'a TwinCache, &str),
        stored: StoredStarts<'_>,
    ) -> anyhow::Result<(Self, Option<Vec<u8>>)> {
        let start = StoredStart {
            inputs,
            params,
            controller: controller.to_owned(),
            day,
            key: key.to_owned(),
            lineage: text_digest(key),
            stored,
        };
        Ok(Self::warm_ups_stored(vec![start], settings, cache)?.remove(0))
    }

    /// [`Twin::warm_up_stored`] of many twins: those neither `cache` nor their persisted starts
    /// hold are warmed up together ([`Twin::warm_ups_together`]).
    pub fn warm_ups_stored(
        items: Vec<StoredStart<'a, '_>>,
        settings: &TwinSettings,
        cache: &'a TwinCache,
    ) -> anyhow::Result<Vec<(Self, Option<Vec<u8>>)>> {
        let mut found: Vec<Option<(Self, Option<Vec<u8>>)>> = items.iter().map(|_| None).collect();
        let (mut warm, mut warm_keys) = (Vec::new(), Vec::new());
        for (i, item) in items.into_iter().enumerate() {
            let StoredStart {
                inputs,
                params,
                controller,
                day,
                key,
                lineage,
                stored,
            } = item;
            let cached = cache.starts.lookup(&key, "warm_start");
            let restore = |bytes: &[u8]| {
                NativePlant::from_state_bytes(params, Arc::clone(inputs.weather), bytes)
            };
            // In turn: the process's cache, the day's stored start, and the day before's stored
            // end that the warm-up from the latest stored start would reach.
            let from_cache = cached.is_some();
            let mut earlier = None;
            let start = cached.or_else(|| {
                let persisted = stored
                    .exact
                    .and_then(restore)
                    .filter(|p| p.time_s() == day.start_s as f64);
                crate::telemetry::cache_lookup("persisted_day_start", persisted.is_some());
                persisted.or_else(|| {
                    earlier = stored
                        .earlier
                        .and_then(restore)
                        .filter(|p| usable_earlier(p, &day, settings));
                    let continued = earlier.as_ref().and_then(|from| {
                        let from_s = from.time_s() as i64;
                        let plain_run = !Controllers::solved_per_run(&controller)
                            && measured_step(&day, inputs.measurement, from_s, settings).is_none()
                            && from_s < day.start_s;
                        let name = plain_run.then(|| {
                            continuation_digest(
                                &lineage,
                                from,
                                day.start_s,
                                (inputs.signals, inputs.weather),
                            )
                        })?;
                        stored
                            .at_day_start
                            .iter()
                            .find(|(digest, _)| *digest == name)
                            .and_then(|(_, bytes)| restore(bytes))
                            .filter(|p| p.time_s() == day.start_s as f64)
                    });
                    crate::telemetry::cache_lookup("continued_day_start", continued.is_some());
                    continued
                })
            });
            if let Some(start_state) = start {
                // A stored start is kept in the cache, not stored again: every later twin of the
                // day finds it as this one did.
                if !from_cache {
                    cache.starts.put(key.clone(), start_state.clone());
                }
                let twin = Self {
                    data: inputs.data,
                    signals: inputs.signals,
                    controllers: inputs.controllers,
                    weather: inputs.weather,
                    params,
                    controller,
                    day,
                    start_state,
                    reuse: Some((cache, key)),
                    lineage: Some(lineage),
                };
                found[i] = Some((twin, None));
                continue;
            }
            warm.push(WarmUp {
                inputs,
                params,
                controller,
                day,
                earlier,
            });
            warm_keys.push((i, key, lineage));
        }
        for (mut twin, (i, key, lineage)) in Self::warm_ups_together(warm, settings)?
            .into_iter()
            .zip(warm_keys)
        {
            cache.starts.put(key.clone(), twin.start_state.clone());
            twin.reuse = Some((cache, key));
            twin.lineage = Some(lineage);
            let bytes = twin.start_state.state_bytes();
            found[i] = Some((twin, Some(bytes)));
        }
        Ok(found.into_iter().flatten().collect())
    }

    /// The run of the controller without requests up to `end_s`: from the cache when this twin
    /// came from one and the same run was made before, else run (and stored there):
    /// [`Twin::baselines_together`] for one twin.
    pub fn baseline(&self, end_s: i64) -> anyhow::Result<TwinRun> {
        Ok(Self::baselines_together(&[(self, end_s)])?.remove(0))
    }

    /// The run of each twin without requests over its day ([`Twin::baselines_together`] to the
    /// day's end, without the per-step trace: its energy per ISP and KPIs, what a D-prognosis
    /// needs), with the state that each run made here (not found in a cache) ends in at the
    /// day's end, named by [`continuation_digest`] under the twin's lineage: the next day's
    /// start, as that day's warm-up from this day's start reaches it. None for a twin without a
    /// lineage (not from [`Twin::warm_ups_stored`]), a controller that plans (its warm-up runs
    /// the heating curve first), or a day cut short by the data's end.
    pub fn day_runs_together(twins: &[&Self]) -> anyhow::Result<Vec<(DayRun, Option<DayEnd>)>> {
        let ends: Vec<(&Self, i64)> = twins
            .iter()
            .map(|t| (*t, t.day.end_s.min(heatflex_house::calendar::SECONDS)))
            .collect();
        let runs = Self::baseline_runs(&ends, RunKept::DayEnergy, &[])?;
        Ok(runs
            .into_iter()
            .zip(twins)
            .map(|(BaselineRan { run, end, .. }, twin)| {
                let named = twin.lineage.as_deref().filter(|_| {
                    twin.day.end_s < heatflex_house::calendar::SECONDS
                        && !Controllers::solved_per_run(&twin.controller)
                });
                let end = end.zip(named).map(|(state, lineage)| DayEnd {
                    name: continuation_digest(
                        lineage,
                        &twin.start_state,
                        twin.day.end_s,
                        (twin.signals, twin.weather),
                    ),
                    state,
                });
                let run = DayRun {
                    isp_energy_kwh: run.isp_energy_kwh,
                    kpis: run.kpis,
                };
                (run, end)
            })
            .collect())
    }

    /// The key of this twin's start in the cache it came from: it names everything the twin's
    /// runs depend on besides their own arguments (none for a twin from no cache).
    pub fn cache_key(&self) -> Option<&str> {
        self.reuse.as_ref().map(|(_, key)| key.as_str())
    }

    /// The key of this twin's run without requests up to `end_s` in the cache it came from, as
    /// `kept`.
    fn baseline_key(&self, end_s: i64, kept: RunKept) -> Option<(&'a TwinCache, String)> {
        // Its ISP energies are summed per ISP of the day's length: a PT30M request for the same
        // day is the same run summed otherwise, so another entry. A run kept without its trace
        // lacks what an option is measured against: another entry too.
        let (cache, key) = self.reuse.as_ref()?;
        let kept = match kept {
            RunKept::Full => "",
            RunKept::DayEnergy => "|energy",
        };
        Some((
            *cache,
            format!("{key}|until {end_s}|isp {}{kept}", self.day.isp_s),
        ))
    }

    /// [`Twin::baseline`] of each (twin, end): those the caches miss run together, every plant
    /// stepped in one [`heatflex_env::run_groups_until`] and each memoryless policy asked once
    /// per step for all of them. Each run is the one [`Twin::run`] makes without requests.
    pub fn baselines_together(items: &[(&Self, i64)]) -> anyhow::Result<Vec<TwinRun>> {
        Ok(Self::baseline_runs(items, RunKept::Full, &[])?
            .into_iter()
            .map(|ran| ran.run)
            .collect())
    }

    /// The reference of each (twin, horizon) of a request's options: the run without requests
    /// to the horizon's longest end ([`Twin::baselines_together`]), with, when it ran here (not
    /// from the cache), a copy of it standing at the shortest end, from which the baseline to
    /// wherever the options end goes on ([`Twin::option_runs_together`]).
    pub fn references_together(items: &[(&Self, &RunHorizon)]) -> anyhow::Result<Vec<Reference>> {
        let ends: Vec<(&Self, i64)> = items.iter().map(|(t, h)| (*t, h.max_end_s)).collect();
        let pauses: Vec<usize> = items.iter().map(|(t, h)| t.steps_to(h.min_end_s)).collect();
        Ok(Self::baseline_runs(&ends, RunKept::Full, &pauses)?
            .into_iter()
            .map(|ran| Reference {
                run: ran.run,
                at_shortest_end: ran.paused,
            })
            .collect())
    }

    /// Control steps from the day's start to `end_s`.
    fn steps_to(&self, end_s: i64) -> usize {
        ((end_s - self.day.start_s) / heatflex_env::period::CONTROL_STEP_S as i64) as usize
    }

    /// [`Twin::baselines_together`] as `kept`; a day's energy comes with the state each run made
    /// here ends in (as [`NativePlant::state_bytes`]), and a run made here with a copy of it at
    /// the control step `pauses` gives (none: no copy).
    fn baseline_runs(
        items: &[(&Self, i64)],
        kept: RunKept,
        pauses: &[usize],
    ) -> anyhow::Result<Vec<BaselineRan>> {
        let with_ends = kept == RunKept::DayEnergy;
        let mut found: Vec<Option<BaselineRan>> = items
            .iter()
            .map(|(twin, end_s)| {
                let (cache, key) = twin.baseline_key(*end_s, kept)?;
                Some(BaselineRan {
                    run: cache.baselines.lookup(&key, "baseline_run")?,
                    end: None,
                    paused: None,
                })
            })
            .collect();
        let missing: Vec<usize> = (0..items.len()).filter(|&i| found[i].is_none()).collect();
        if missing.is_empty() {
            return Ok(found.into_iter().flatten().collect());
        }
        let started = std::time::Instant::now();
        let starts: Vec<_> = missing
            .iter()
            .map(|&i| (items[i].0, items[i].1, None, usize::MAX))
            .collect();
        let missing_pauses: Vec<usize> = missing
            .iter()
            .map(|&i| pauses.get(i).copied().unwrap_or(usize::MAX))
            .collect();
        let states = Self::runs_without_requests(&starts, kept == RunKept::Full, &missing_pauses)?;
        for ((state, paused), &i) in states.into_iter().zip(&missing) {
            let (twin, end_s) = items[i];
            let horizon = state.period();
            let end = with_ends.then(|| state.plant().state_bytes());
            let run = twin.twin_run(horizon, state.outcome(), None);
            if let Some((cache, key)) = twin.baseline_key(end_s, kept) {
                cache.baselines.put(key, run.clone());
            }
            found[i] = Some(BaselineRan { run, end, paused });
        }
        crate::telemetry::twin_run("baseline", started.elapsed());
        Ok(found.into_iter().flatten().collect())
    }

    /// Runs of each (twin, end, D-prognosis, steps) from the twin's start over `start .. end`
    /// without requests (against the D-prognosis when given), each taken `steps` control steps
    /// (`usize::MAX`: to its end) with a fresh controller of its twin's, all together: what
    /// [`Twin::run`] does without requests, for many twins at once, with or without the trace of
    /// every control step (`keep_trace`). The runs stand where they stopped. Each run that
    /// passes the control step `pauses` gives it (none: no pause) comes with a copy of itself
    /// standing there.
    #[allow(clippy::type_complexity)]
    fn runs_without_requests(
        starts: &[(&Self, i64, Option<&[f64]>, usize)],
        keep_trace: bool,
        pauses: &[usize],
    ) -> anyhow::Result<Vec<(RunState<NativePlant>, Option<RunState<NativePlant>>)>> {
        let mut states = Vec::with_capacity(starts.len());
        let mut no_requests = Vec::with_capacity(starts.len());
        for &(twin, end_s, forecast_kwh, _) in starts {
            let horizon = twin.horizon(end_s)?;
            states.push(Some(RunState::start(
                twin.start_state.clone(),
                twin.signals,
                &twin.params,
                horizon,
                RunOptions {
                    keep_trace,
                    ..twin.run_options(horizon, &[], forecast_kwh)
                },
            )?));
            no_requests.push((horizon, twin.requests(horizon, &[])));
        }
        // Those of no steps are where they start; the others run together.
        let moving: Vec<usize> = (0..starts.len()).filter(|&k| starts[k].3 > 0).collect();
        let twins: Vec<&Self> = moving.iter().map(|&k| starts[k].0).collect();
        let mut controllers = Self::batch_controllers(&twins, |g| {
            let (horizon, requests) = &no_requests[moving[g]];
            twins[g].controllers.batch_for_run(
                &twins[g].controller,
                1,
                twins[g].run_setting(*horizon, requests),
            )
        })?;
        let mut groups: Vec<RunGroup<NativePlant>> = moving
            .iter()
            .zip(&controllers.serving)
            .map(|(&k, &controller)| RunGroup {
                runs: vec![states[k].take().expect("each state once")],
                controller,
                rules: Vec::new(),
            })
            .collect();
        // A run passing its pause leaves a copy of itself there and goes on.
        let pause_of = |k: usize| pauses.get(k).copied().unwrap_or(usize::MAX);
        let mut paused: Vec<Option<RunState<NativePlant>>> =
            (0..starts.len()).map(|_| None).collect();
        let mut copy_failed = None;
        run_groups_until(&mut groups, &mut controllers.list, |g, runs| {
            let (k, steps) = (moving[g], runs[0].steps_done());
            if steps == pause_of(k) {
                match runs[0].fork(&[]) {
                    Ok(copy) => paused[k] = Some(copy),
                    Err(e) => copy_failed = Some(e),
                }
            }
            steps >= starts[k].3
        })?;
        if let Some(e) = copy_failed {
            return Err(e.into());
        }
        for (&k, group) in moving.iter().zip(groups) {
            states[k] = group.runs.into_iter().next();
        }
        Ok(states
            .into_iter()
            .zip(paused)
            .map(|(s, p)| (s.expect("every state back"), p))
            .collect())
    }

    /// The batch controllers of runs of `twins` (a group each): `build(g)` for group `g`, except
    /// that a memoryless one (an ONNX policy) is built once per controller name and serves every
    /// group of that name, so it is asked once per step for all of them.
    fn batch_controllers(
        twins: &[&Self],
        mut build: impl FnMut(usize) -> Result<Box<dyn BatchController>, ControllerLookupError>,
    ) -> anyhow::Result<GroupControllers> {
        let mut shared: HashMap<&str, usize> = HashMap::new();
        let mut controllers = GroupControllers::default();
        for (g, twin) in twins.iter().enumerate() {
            if let Some(&c) = shared.get(twin.controller.as_str()) {
                controllers.serving.push(c);
                continue;
            }
            let controller = build(g)?;
            let c = controllers.list.len();
            if controller.memoryless() && !Controllers::solved_per_run(&twin.controller) {
                shared.insert(twin.controller.as_str(), c);
            }
            controllers.list.push(controller);
            controllers.serving.push(c);
        }
        Ok(controllers)
    }

    /// Warms the house up with `controller` to the day's start, under the day's `signals`. With a
    /// measurement taken during the warm-up, the warm-up stops at its instant (rounded down to a
    /// control step), the measured indoor and tank temperatures replace the simulated ones (the
    /// compressor keeps its simulated on/off state), and the simulation goes on to the day's start.
    pub fn warm_up(
        inputs: TwinInputs<'a>,
        params: HouseParams,
        controller: &str,
        day: IspDay,
        settings: &TwinSettings,
    ) -> anyhow::Result<Self> {
        Self::warm_up_from(inputs, params, controller, day, settings, None)
    }

    /// [`Twin::warm_up`], from `earlier` instead of a fresh house when given: a persisted state of
    /// this house at an instant inside the warm-up (else it is not used). A measurement taken
    /// before that instant is not put in again (the caller hands in only a state that already
    /// holds it, or one older than it).
    pub fn warm_up_from(
        inputs: TwinInputs<'a>,
        params: HouseParams,
        controller: &str,
        day: IspDay,
        settings: &TwinSettings,
        earlier: Option<NativePlant>,
    ) -> anyhow::Result<Self> {
        let warm_up = WarmUp {
            inputs,
            params,
            controller: controller.to_owned(),
            day,
            earlier,
        };
        Ok(Self::warm_ups_together(vec![warm_up], settings)?.remove(0))
    }

    /// [`Twin::warm_up_from`] of many houses at once, their runs together: each warm-up is up to
    /// four runs (the heating curve before a planning controller's last day, the controller, and
    /// the same again after a measurement put in), and each of the four goes for every house at
    /// once in one [`heatflex_env::run_groups_until`], a memoryless policy asked once per step for
    /// all houses it runs. Each house's controllers are kept from one of its runs to the next, as
    /// in a warm-up alone.
    pub fn warm_ups_together(
        items: Vec<WarmUp<'a>>,
        settings: &TwinSettings,
    ) -> anyhow::Result<Vec<Self>> {
        let started = std::time::Instant::now();
        let mut plants = Vec::with_capacity(items.len());
        // Per phase, each house's span of it (empty where it has none).
        let mut segments: [Vec<(i64, i64)>; 4] = Default::default();
        let mut measured = Vec::with_capacity(items.len());
        let mut items = items;
        for w in items.iter_mut() {
            let day = w.day;
            let full_start = full_warmup_start(&day, settings);
            let earlier = w
                .earlier
                .take()
                .filter(|p| usable_earlier(p, &day, settings));
            crate::telemetry::cache_lookup("earlier_day_start", earlier.is_some());
            let (plant, warm_start) = match earlier {
                Some(p) => {
                    let t = p.time_s() as i64;
                    (p, t)
                }
                None => (
                    NativePlant::new(w.params, Arc::clone(w.inputs.weather), full_start as f64)?,
                    full_start,
                ),
            };
            let measurement = w.inputs.measurement;
            let measured_s = measured_step(&day, measurement, warm_start, settings);
            // A controller that plans runs the warm-up's last day only, the heating curve (the
            // RBC) the days before; it is built for its first step, and plans from there.
            let planned_from = if Controllers::solved_per_run(&w.controller) {
                (day.start_s - PLANNED_WARMUP_S).max(warm_start)
            } else {
                warm_start
            };
            let (at, m) = match (measured_s, measurement) {
                (Some(at), Some(m)) => (at, Some((m.indoor_c, m.tank_c))),
                _ => (day.start_s, None),
            };
            plants.push(Some(plant));
            // The heating curve, the controller; then, after the measurement, the same again.
            let spans = [
                (warm_start, at.min(planned_from)),
                (warm_start.max(planned_from), at),
                (at, day.start_s.min(planned_from)),
                (at.max(planned_from), day.start_s),
            ];
            for (phase, span) in segments.iter_mut().zip(spans) {
                phase.push(span);
            }
            measured.push(m);
        }
        let mut controllers: Vec<Box<dyn BatchController>> = Vec::new();
        let mut curve: Vec<Option<usize>> = vec![None; items.len()];
        let mut own: Vec<Option<usize>> = vec![None; items.len()];
        let mut shared: HashMap<&str, usize> = HashMap::new();
        for (phase, spans) in segments.iter().enumerate() {
            let by_curve = phase % 2 == 0;
            let mut groups = Vec::new();
            let mut in_phase = Vec::new();
            for (i, w) in items.iter().enumerate() {
                let (from, to) = spans[i];
                if from >= to {
                    continue;
                }
                let period = Period::new(from, to).map_err(anyhow::Error::msg)?;
                let signals = w.inputs.signals;
                let (controller, options) = if by_curve {
                    let c = *curve[i].get_or_insert_with(|| {
                        controllers.push(Box::new(heatflex_env::EachRun(vec![Box::new(
                            heatflex_env::Rbc::default(),
                        )])));
                        controllers.len() - 1
                    });
                    (c, RunOptions::default())
                } else {
                    let c = match (own[i], shared.get(w.controller.as_str())) {
                        (Some(c), _) | (None, Some(&c)) => c,
                        (None, None) => {
                            let setting = RunSetting {
                                params: &w.params,
                                weather: w.inputs.weather,
                                signals,
                                period,
                                requests: None,
                            };
                            let built =
                                w.inputs
                                    .controllers
                                    .batch_for_run(&w.controller, 1, setting)?;
                            if built.memoryless() && !Controllers::solved_per_run(&w.controller) {
                                shared.insert(w.controller.as_str(), controllers.len());
                            }
                            controllers.push(built);
                            controllers.len() - 1
                        }
                    };
                    own[i] = Some(c);
                    let options = RunOptions {
                        mode: w.inputs.controllers.mode_of(&w.controller),
                        ..RunOptions::default()
                    };
                    (c, options)
                };
                let plant = plants[i].take().expect("each plant in one run at a time");
                let run = RunState::start(plant, signals, &w.params, period, options)?;
                groups.push(RunGroup {
                    runs: vec![run],
                    controller,
                    rules: Vec::new(),
                });
                in_phase.push(i);
            }
            run_groups_until(&mut groups, &mut controllers, |_, _| false)?;
            for (group, i) in groups.into_iter().zip(in_phase) {
                let run = group.runs.into_iter().next().expect("one run");
                plants[i] = Some(run.into_plant());
            }
            if phase == 1 {
                for (plant, m) in plants.iter_mut().zip(&measured) {
                    if let (Some(plant), Some((indoor_c, tank_c))) = (plant, m) {
                        let hp_on = plant.measurements().hp_on_fraction > 0.0;
                        plant.set_state(*indoor_c, *tank_c, hp_on);
                    }
                }
            }
        }
        crate::telemetry::twin_run("warm_up", started.elapsed());
        Ok(items
            .into_iter()
            .zip(plants)
            .map(|(w, plant)| Self {
                data: w.inputs.data,
                signals: w.inputs.signals,
                controllers: w.inputs.controllers,
                weather: w.inputs.weather,
                params: w.params,
                controller: w.controller,
                day: w.day,
                start_state: plant.expect("every plant back"),
                reuse: None,
                lineage: None,
            })
            .collect())
    }

    /// Indoor and tank temperature at the day's start (°C).
    pub fn start_temperatures(&self) -> (f64, f64) {
        let m = self.start_state.measurements();
        (m.indoor_c, m.tank_c)
    }

    /// The options of a run over `day start .. end_s`: `congested` ISPs (numbered from the day's
    /// first ISP) against `forecast_kwh` (per ISP of the horizon) when given.
    fn run_options(
        &self,
        horizon: Period,
        congested: &[CongestedPtu],
        forecast_kwh: Option<&[f64]>,
    ) -> RunOptions {
        RunOptions {
            mode: self.controllers.mode_of(&self.controller),
            schedule: ScheduleSpec::Fixed(self.requests(horizon, congested)),
            forecast: forecast_kwh.map(|f| Forecast {
                start_s: horizon.start_s,
                ptu_s: self.day.isp_s,
                energy_kwh: f.to_vec(),
            }),
            // The trace gives the indoor temperature per ISP (a few hundred rows per run).
            keep_trace: true,
        }
    }

    fn horizon(&self, end_s: i64) -> anyhow::Result<Period> {
        Period::new(self.day.start_s, end_s).map_err(anyhow::Error::msg)
    }

    /// What a controller of a run over `horizon` answering `congested` (ISPs from the day's
    /// first) is built for; `schedule` holds the requests.
    fn run_setting<'s>(
        &'s self,
        horizon: Period,
        schedule: &'s CongestionSchedule,
    ) -> RunSetting<'s> {
        RunSetting {
            params: &self.params,
            weather: self.weather,
            signals: self.signals,
            period: horizon,
            requests: Some(schedule),
        }
    }

    /// The requests `congested` (ISPs from the day's first) as a schedule over `horizon`.
    fn requests(&self, horizon: Period, congested: &[CongestedPtu]) -> CongestionSchedule {
        let mut schedule = CongestionSchedule::none(horizon.start_s, horizon.end_s, self.day.isp_s);
        schedule.congested = congested.to_vec();
        schedule
    }

    /// A fresh controller of the twin's for a run over `horizon` answering `congested`.
    fn controller_for(
        &self,
        horizon: Period,
        congested: &[CongestedPtu],
    ) -> anyhow::Result<Box<dyn heatflex_env::Controller>> {
        let requests = self.requests(horizon, congested);
        Ok(self
            .controllers
            .build_for_run(&self.controller, self.run_setting(horizon, &requests))?)
    }

    /// Runs the controller from the warmed-up state over `day start .. end_s`, answering
    /// `congested` ISPs (numbered from the day's first ISP) against `forecast_kwh` (per ISP of
    /// the horizon) when given, inside the delivery guard when `guard` is given.
    pub fn run(
        &self,
        end_s: i64,
        congested: &[CongestedPtu],
        forecast_kwh: Option<&[f64]>,
        guard: Option<&GuardPlan>,
    ) -> anyhow::Result<TwinRun> {
        let started = std::time::Instant::now();
        let horizon = self.horizon(end_s)?;
        let options = self.run_options(horizon, congested, forecast_kwh);
        let state = RunState::start(
            self.start_state.clone(),
            self.signals,
            &self.params,
            horizon,
            options,
        )?;
        let kind = if congested.is_empty() && guard.is_none() {
            "baseline"
        } else {
            "option"
        };
        let run = self.finish(state, congested, guard)?;
        crate::telemetry::twin_run(kind, started.elapsed());
        Ok(run)
    }

    /// The run a house is dispatched with: the controller (inside the delivery guard when `guard`
    /// is given, answering `congested` against `forecast_kwh`) from the day's start to `end_s`,
    /// with the house's measured state put into the twin before the control step `resync` names
    /// (counted from the day's start), and the control steps of `record` (from the day's start)
    /// returned with their actions and what the twin expects of them. A resync at step 0 or
    /// none runs from the warmed-up start.
    pub fn dispatch_run(
        &self,
        end_s: i64,
        plan: &DispatchInputs<'_>,
        resync: Option<Resync>,
        record: std::ops::Range<usize>,
    ) -> anyhow::Result<Vec<DispatchStep>> {
        let started = std::time::Instant::now();
        let horizon = self.horizon(end_s)?;
        let options = self.run_options(horizon, plan.congested, plan.forecast_kwh);
        let mut plant = self.start_state.clone();
        plant.set_timers(plan.timers);
        let mut state = RunState::start(plant, self.signals, &self.params, horizon, options)?;
        let mut policy = self.controller_for(horizon, plan.congested)?;
        let mut guarded;
        let inner: &mut dyn heatflex_env::Controller = match plan.guard {
            Some(p) => {
                guarded = DeliveryGuard::with_rule(policy.as_mut(), self.guard_rule(p, horizon));
                &mut guarded
            }
            None => policy.as_mut(),
        };
        let mut recording = Recording {
            inner,
            actions: Vec::new(),
        };
        if let Some(r) = resync {
            state.advance(&mut recording, r.step)?;
            if state.steps_done() == r.step {
                state.resync(|plant| {
                    let hp_on = r
                        .compressor_on
                        .unwrap_or_else(|| plant.measurements().hp_on_fraction > 0.0);
                    plant.set_state(r.indoor_c, r.tank_c, hp_on);
                    if let Some(age) = r.compressor_in_state_s {
                        plant.set_compressor_in_state_s(age);
                    }
                })?;
            }
        }
        state.advance(&mut recording, record.end)?;
        let actions = recording.actions;
        let outcome = state.outcome();
        crate::telemetry::twin_run("dispatch", started.elapsed());
        Ok(outcome
            .trace
            .iter()
            .zip(actions)
            .enumerate()
            .skip(record.start)
            .map(|(step, (row, action))| DispatchStep {
                step,
                action,
                expected_power_w: row.hp_electric_w,
                supply_setpoint_c: row.hp_set_c,
                indoor_c: row.indoor_c,
                tank_c: row.tank_c,
            })
            .collect())
    }

    /// Finishes `state` (at the day's start) with a fresh controller of the twin's answering
    /// `congested`, inside the delivery guard when `guard` is given.
    fn finish(
        &self,
        state: RunState<NativePlant>,
        congested: &[CongestedPtu],
        guard: Option<&GuardPlan>,
    ) -> anyhow::Result<TwinRun> {
        let horizon = state.period();
        let mut policy = self.controller_for(horizon, congested)?;
        let (outcome, rule) = match guard {
            Some(plan) => {
                let rule = self.guard_rule(plan, horizon);
                let mut guarded = DeliveryGuard::with_rule(policy.as_mut(), rule);
                let outcome = state.finish(&mut guarded)?;
                (outcome, Some(guarded.into_rule()))
            }
            None => (state.finish(policy.as_mut())?, None),
        };
        Ok(self.twin_run(horizon, outcome, rule.as_ref()))
    }

    /// The delivery guard's rule of `plan` over `horizon` (its ISPs numbered from the day's
    /// first).
    fn guard_rule(&self, plan: &GuardPlan, horizon: Period) -> GuardRule {
        let mut targets = CongestionSchedule::none(horizon.start_s, horizon.end_s, self.day.isp_s);
        targets.congested = plan.targets.clone();
        GuardRule::new(self.params, plan.settings, targets)
            .keeping_available(plan.available.clone(), plan.household_band_c)
    }

    /// The run's figures from its outcome; without a trace kept, without temperatures per ISP
    /// and per step.
    fn twin_run(&self, horizon: Period, outcome: RunOutcome, rule: Option<&GuardRule>) -> TwinRun {
        let isp_indoor_c = if outcome.trace.is_empty() {
            Vec::new()
        } else {
            isp_means(
                &outcome.trace,
                horizon.start_s,
                self.day.isp_s,
                outcome.realised.energy_kwh.len(),
            )
        };
        TwinRun {
            horizon,
            isp_indoor_c,
            isp_energy_kwh: outcome.realised.energy_kwh,
            kpis: outcome.kpis,
            outcomes: outcome.ptu_outcomes,
            guard_interventions: rule.map_or(0, GuardRule::interventions),
            guard_isps: rule.map_or_else(Vec::new, |r| r.intervened_ptus().to_vec()),
            step_states: outcome
                .trace
                .iter()
                .map(|r| (r.indoor_c, r.tank_c))
                .collect(),
        }
    }

    /// The runs of the options of a request, one per entry of `plans` (the delivery guard's plan,
    /// or none: the policy alone), all answering `congested` against `forecast_kwh` (per ISP from
    /// the day's start to `horizon.max_end_s`), each the same as [`Twin::run`] would give over
    /// the horizon they end at ([`RunHorizon`]), with the run without requests over it;
    /// `reference` is that run to `horizon.max_end_s` ([`Twin::baseline`]). Up to the
    /// first requested ISP (or the earliest pre-heating) they are one and the same run (the
    /// policy with the D-prognosis, no request yet; no guard acts there): it is simulated once
    /// and kept in the cache; from there the options go on together, one policy call per control
    /// step for all of them, each in its own guard. A controller that cannot take a run over
    /// part-way ([`heatflex_env::Controller::take_over`]) starts every option at the day's start.
    /// [`Twin::option_runs_together`] for one twin.
    pub fn option_runs(
        &self,
        horizon: &RunHorizon,
        reference: &Reference,
        congested: &[CongestedPtu],
        forecast_kwh: &[f64],
        plans: &[Option<GuardPlan>],
    ) -> anyhow::Result<OptionRuns> {
        let job = OptionJob {
            twin: self,
            horizon,
            reference,
            congested,
            forecast_kwh,
            plans,
        };
        Ok(Self::option_runs_together(&[job])?.remove(0))
    }

    /// [`Twin::option_runs`] of many twins (the buildings of a congestion point) at once: their
    /// fork points and then their options run together, every plant stepped in one
    /// [`heatflex_env::run_groups_until`] and each memoryless policy asked once per control step
    /// for the options of every twin it runs. Each twin's options end where they would alone.
    pub fn option_runs_together(jobs: &[OptionJob<'_, '_, 'a>]) -> anyhow::Result<Vec<OptionRuns>> {
        let step_s = heatflex_env::period::CONTROL_STEP_S as i64;
        let started = std::time::Instant::now();
        let mut prepared: Vec<OptionStart> = jobs
            .iter()
            .map(|job| job.twin.option_start(job))
            .collect::<anyhow::Result<_>>()?;
        let (mut rules, mut fork_at): (Vec<_>, Vec<_>) = prepared
            .iter_mut()
            .map(|start| (std::mem::take(&mut start.rules), start.fork_at))
            .unzip();
        let twins: Vec<&Self> = jobs.iter().map(|job| job.twin).collect();
        let batch_of = |g: usize| {
            let (job, start) = (&jobs[g], &prepared[g]);
            job.twin.controllers.batch_for_run(
                &job.twin.controller,
                job.plans.len(),
                job.twin.run_setting(start.longest, &start.requests),
            )
        };
        let mut controllers = Self::batch_controllers(&twins, batch_of)?;
        let points = Self::fork_points_together(
            &jobs
                .iter()
                .zip(&prepared)
                .map(|(job, start)| {
                    (
                        job.twin,
                        job.horizon.max_end_s,
                        job.forecast_kwh,
                        start.fork_at,
                    )
                })
                .collect::<Vec<_>>(),
        )?;
        let mut groups = Vec::with_capacity(jobs.len());
        for (g, (job, point)) in jobs.iter().zip(points).enumerate() {
            let fork =
                |point: &RunState<NativePlant>| -> anyhow::Result<Vec<RunState<NativePlant>>> {
                    Ok(job
                        .plans
                        .iter()
                        .map(|_| point.fork(job.congested))
                        .collect::<Result<_, _>>()?)
                };
            let mut runs = fork(&point)?;
            let observations: Vec<_> = runs.iter().map(|r| *r.observation()).collect();
            let c = controllers.serving[g];
            if fork_at[g] > 0 && !controllers.list[c].take_over(&observations) {
                // From the day's start every run begins with a fresh controller, as a run does
                // (a controller that cannot take over keeps state: it serves this twin only).
                controllers.list[c] = batch_of(g)?;
                let at_start = job
                    .twin
                    .fork_point(job.horizon.max_end_s, job.forecast_kwh, 0)?;
                runs = fork(&at_start)?;
                fork_at[g] = 0;
            }
            groups.push(RunGroup {
                runs,
                controller: c,
                rules: std::mem::take(&mut rules[g])
                    .into_iter()
                    .map(|r| r.map(|r| r.resumed_at(fork_at[g])))
                    .collect(),
            });
        }
        let mut ends: Vec<Vec<EndAverage>> = jobs
            .iter()
            .map(|job| {
                let window = (job.horizon.averaging_s / step_s).max(1) as usize;
                vec![EndAverage::new(window); job.plans.len()]
            })
            .collect();
        run_groups_until(&mut groups, &mut controllers.list, |g, runs| {
            let (job, twin) = (&jobs[g], jobs[g].twin);
            let steps = runs[0].steps_done();
            let Some(&(indoor_c, tank_c)) = job.reference.run.step_states.get(steps - 1) else {
                return false;
            };
            for (end, run) in ends[g].iter_mut().zip(runs) {
                let o = run.observation();
                end.push(o.temp_indoor - indoor_c, o.temp_tank - tank_c);
            }
            let min_steps = twin.steps_to(job.horizon.min_end_s);
            let at_isp_end = (steps as i64 * step_s) % twin.day.isp_s == 0;
            steps >= min_steps
                && at_isp_end
                && ends[g].iter().all(|e| {
                    let (indoor_k, tank_k) = e.mean();
                    twin.stored_heat_j(indoor_k, tank_k).abs() <= job.horizon.tolerance_j
                })
        })?;
        let mut finished = Vec::with_capacity(jobs.len());
        let mut end_at = Vec::with_capacity(jobs.len());
        for ((job, group), ends) in jobs.iter().zip(groups).zip(&ends) {
            let twin = job.twin;
            let end_s = twin.day.start_s + group.runs[0].steps_done() as i64 * step_s;
            let end = twin.horizon(end_s)?;
            let options = group
                .runs
                .into_iter()
                .zip(&group.rules)
                .map(|(run, rule)| twin.twin_run(end, run.outcome(), rule.as_ref()))
                .collect();
            let ends = ends
                .iter()
                .map(|e| {
                    let (indoor_k, tank_k) = e.mean();
                    let (indoor_now_k, tank_now_k) = e.last();
                    EndDifference {
                        indoor_k,
                        tank_k,
                        stored_heat_j: twin.stored_heat_j(indoor_k, tank_k),
                        stored_heat_at_end_j: twin.stored_heat_j(indoor_now_k, tank_now_k),
                    }
                })
                .collect();
            finished.push((options, ends));
            end_at.push(end_s);
        }
        crate::telemetry::twin_run("option_forks", started.elapsed());
        let baselines = Self::baselines_at(jobs, &end_at)?;
        Ok(finished
            .into_iter()
            .zip(baselines)
            .map(|((options, ends), baseline)| OptionRuns {
                baseline,
                options,
                ends,
            })
            .collect())
    }

    /// The run without requests of each job to `end_s` (where its options ended), as
    /// [`Twin::run`] makes it: the reference itself at the horizon's longest end; else the
    /// reference's copy at the shortest end taken on from there with a fresh controller (as
    /// the options go on from their fork), all together; a reference from the cache, or a
    /// controller that cannot take a run over part-way, runs from the day's start
    /// ([`Twin::baselines_together`]).
    fn baselines_at(jobs: &[OptionJob<'_, '_, 'a>], end_s: &[i64]) -> anyhow::Result<Vec<TwinRun>> {
        let started = std::time::Instant::now();
        let mut found: Vec<Option<TwinRun>> = Vec::with_capacity(jobs.len());
        let mut going_on = Vec::new();
        for (i, (job, &end)) in jobs.iter().zip(end_s).enumerate() {
            let (twin, reference) = (job.twin, job.reference);
            found.push((end == reference.run.horizon.end_s).then(|| reference.run.clone()));
            let paused = reference
                .at_shortest_end
                .as_ref()
                .filter(|p| p.steps_done() <= twin.steps_to(end))
                .filter(|_| !Controllers::solved_per_run(&twin.controller));
            if let (None, Some(paused)) = (&found[i], paused) {
                going_on.push((i, paused.fork(&[])?));
            }
        }
        let twins: Vec<&Self> = going_on.iter().map(|(i, _)| jobs[*i].twin).collect();
        let no_requests: Vec<(Period, CongestionSchedule)> = going_on
            .iter()
            .zip(&twins)
            .map(|((_, run), twin)| (run.period(), twin.requests(run.period(), &[])))
            .collect();
        let mut controllers = Self::batch_controllers(&twins, |g| {
            let (horizon, requests) = &no_requests[g];
            twins[g].controllers.batch_for_run(
                &twins[g].controller,
                1,
                twins[g].run_setting(*horizon, requests),
            )
        })?;
        let mut groups = Vec::new();
        let mut grouped = Vec::new();
        for ((i, run), &c) in going_on.into_iter().zip(&controllers.serving) {
            let target = jobs[i].twin.steps_to(end_s[i]);
            if !controllers.list[c].take_over(std::slice::from_ref(run.observation())) {
                continue;
            }
            if run.steps_done() == target {
                found[i] = Some(jobs[i].twin.baseline_from(end_s[i], run)?);
                continue;
            }
            groups.push(RunGroup {
                runs: vec![run],
                controller: c,
                rules: Vec::new(),
            });
            grouped.push((i, target));
        }
        if !groups.is_empty() {
            run_groups_until(&mut groups, &mut controllers.list, |g, runs| {
                runs[0].steps_done() >= grouped[g].1
            })?;
            for (group, &(i, _)) in groups.into_iter().zip(&grouped) {
                let run = group.runs.into_iter().next().expect("one run a group");
                found[i] = Some(jobs[i].twin.baseline_from(end_s[i], run)?);
            }
        }
        crate::telemetry::twin_run("baseline", started.elapsed());
        let from_start: Vec<(&Self, i64)> = (0..jobs.len())
            .filter(|&i| found[i].is_none())
            .map(|i| (jobs[i].twin, end_s[i]))
            .collect();
        let mut from_start = Self::baselines_together(&from_start)?.into_iter();
        Ok(found
            .into_iter()
            .map(|f| f.or_else(|| from_start.next()).expect("every baseline"))
            .collect())
    }

    /// The baseline to `end_s` from a run without requests standing there, kept in the cache.
    fn baseline_from(&self, end_s: i64, run: RunState<NativePlant>) -> anyhow::Result<TwinRun> {
        let baseline = self.twin_run(self.horizon(end_s)?, run.outcome(), None);
        if let Some((cache, key)) = self.baseline_key(end_s, RunKept::Full) {
            cache.baselines.put(key, baseline.clone());
        }
        Ok(baseline)
    }

    /// Heat stored in envelope and tank at these differences of indoor and tank temperature (J).
    fn stored_heat_j(&self, indoor_k: f64, tank_k: f64) -> f64 {
        heatflex_house::stored_heat_j(&self.params, indoor_k, tank_k)
    }

    /// What a job's options start from: its guards' rules over the longest horizon and the
    /// control step the options fork at (the first requested ISP, or where a guard starts to act,
    /// a pre-heating before it, at the start of its ISP; the day's start for a controller that
    /// plans for its run, which knows the request from there and may act on it at any time).
    fn option_start(&self, job: &OptionJob<'_, '_, 'a>) -> anyhow::Result<OptionStart> {
        let step_s = heatflex_env::period::CONTROL_STEP_S as i64;
        let isp_s = self.day.isp_s;
        let longest = self.horizon(job.horizon.max_end_s)?;
        let rules: Vec<Option<GuardRule>> = job
            .plans
            .iter()
            .map(|plan| plan.as_ref().map(|p| self.guard_rule(p, longest)))
            .collect();
        let guards_act = rules
            .iter()
            .flatten()
            .filter_map(|rule| rule.first_active_step().map(|step| step as i64 * step_s));
        let first_requested = job.congested.iter().map(|c| c.index as i64 * isp_s).min();
        let fork_at = first_requested
            .into_iter()
            .chain(guards_act)
            .min()
            .map(|s| s / isp_s * isp_s)
            .filter(|s| s % step_s == 0)
            .map_or(0, |s| (s / step_s) as usize);
        let fork_at = if Controllers::solved_per_run(&self.controller) {
            0
        } else {
            fork_at
        };
        Ok(OptionStart {
            longest,
            requests: self.requests(longest, job.congested),
            rules,
            fork_at,
        })
    }

    /// The key of the fork point at control step `step` of the run with the D-prognosis
    /// `forecast_kwh` to `end_s`, in the cache this twin came from.
    fn fork_key(
        &self,
        end_s: i64,
        forecast_kwh: &[f64],
        step: usize,
    ) -> Option<(&'a TwinCache, String)> {
        let (cache, key) = self.reuse.as_ref()?;
        let isp_s = self.day.isp_s;
        Some((
            *cache,
            format!(
                "{key}|fork {end_s} {step} isp {isp_s} {}",
                digest(forecast_kwh)
            ),
        ))
    }

    /// The run of the policy with the D-prognosis and no request, taken to control step `step`:
    /// from the cache when this twin came from one and the same point was reached before.
    fn fork_point(
        &self,
        end_s: i64,
        forecast_kwh: &[f64],
        step: usize,
    ) -> anyhow::Result<Arc<RunState<NativePlant>>> {
        Ok(Self::fork_points_together(&[(self, end_s, forecast_kwh, step)])?.remove(0))
    }

    /// [`Twin::fork_point`] of each (twin, end, D-prognosis, step): those the caches miss run
    /// together.
    fn fork_points_together(
        items: &[(&Self, i64, &[f64], usize)],
    ) -> anyhow::Result<Vec<Arc<RunState<NativePlant>>>> {
        let mut found: Vec<Option<Arc<RunState<NativePlant>>>> = items
            .iter()
            .map(|&(twin, end_s, forecast_kwh, step)| {
                let (cache, key) = twin.fork_key(end_s, forecast_kwh, step)?;
                cache.forks.lookup(&key, "fork_point")
            })
            .collect();
        let missing: Vec<usize> = (0..items.len()).filter(|&i| found[i].is_none()).collect();
        if missing.is_empty() {
            return Ok(found.into_iter().flatten().collect());
        }
        let started = std::time::Instant::now();
        let starts: Vec<_> = missing
            .iter()
            .map(|&i| {
                let (twin, end_s, forecast_kwh, step) = items[i];
                (twin, end_s, Some(forecast_kwh), step)
            })
            .collect();
        let states = Self::runs_without_requests(&starts, true, &[])?;
        for ((state, _), &i) in states.into_iter().zip(&missing) {
            let point = Arc::new(state);
            let (twin, end_s, forecast_kwh, step) = items[i];
            if let Some((cache, key)) = twin.fork_key(end_s, forecast_kwh, step) {
                cache.forks.put(key, Arc::clone(&point));
            }
            found[i] = Some(point);
        }
        crate::telemetry::twin_run("fork_point", started.elapsed());
        Ok(found.into_iter().flatten().collect())
    }
}

/// What a run without requests keeps ([`Twin::baseline_runs`]): everything of a [`TwinRun`], or,
/// for a day's D-prognosis, its energy per ISP and KPIs only (no trace of every control step, so
/// no temperatures per ISP or per step: a day-ahead runs a fleet's days and needs neither).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RunKept {
    Full,
    DayEnergy,
}

/// A day's run without requests as a D-prognosis takes it ([`Twin::day_runs_together`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DayRun {
    /// Electric energy of each ISP of the day (kWh).
    pub isp_energy_kwh: Vec<f64>,
    pub kpis: Kpis,
}

/// One twin's part of [`Twin::option_runs_together`]: the arguments of [`Twin::option_runs`].
pub struct OptionJob<'j, 't, 'a> {
    pub twin: &'t Twin<'a>,
    pub horizon: &'j RunHorizon,
    pub reference: &'j Reference,
    pub congested: &'j [CongestedPtu],
    pub forecast_kwh: &'j [f64],
    pub plans: &'j [Option<GuardPlan>],
}

/// One twin's part of [`Twin::warm_ups_stored`]: the arguments of [`Twin::warm_up_stored`].
pub struct StoredStart<'a, 's> {
    pub inputs: TwinInputs<'a>,
    pub params: HouseParams,
    pub controller: String,
    pub day: IspDay,
    /// The key of its start in the cache.
    pub key: String,
    /// What names this twin's continued starts ([`continuation_digest`]): the building and the
    /// house as its controller simulates it (parameters, zone, location, controller), so that
    /// each building's are its own.
    pub lineage: String,
    pub stored: StoredStarts<'s>,
}

/// The state a day's run without requests ends in at the day's end ([`Twin::day_runs_together`]):
/// the next day's start, persisted under `name`.
#[derive(Debug, Clone, PartialEq)]
pub struct DayEnd {
    pub name: String,
    pub state: Vec<u8>,
}

/// One house's part of [`Twin::warm_ups_together`]: the arguments of [`Twin::warm_up_from`].
pub struct WarmUp<'a> {
    pub inputs: TwinInputs<'a>,
    pub params: HouseParams,
    pub controller: String,
    pub day: IspDay,
    pub earlier: Option<NativePlant>,
}

/// What [`Twin::baseline_runs`] gives for a run: the run, the state it ends in (a day's runs
/// made here), and a copy of it at its pause (made here, with a pause on its way).
struct BaselineRan {
    run: TwinRun,
    end: Option<Vec<u8>>,
    paused: Option<RunState<NativePlant>>,
}

/// The run without requests to a horizon's longest end that a request's options go on from and
/// are measured against ([`Twin::references_together`]).
pub struct Reference {
    pub run: TwinRun,
    /// The run standing at the horizon's shortest end (none: the run came from the cache).
    at_shortest_end: Option<RunState<NativePlant>>,
}

/// Where a job's options start ([`Twin::option_start`]).
struct OptionStart {
    longest: Period,
    requests: CongestionSchedule,
    rules: Vec<Option<GuardRule>>,
    fork_at: usize,
}

/// Batch controllers of run groups and the one serving each group ([`Twin::batch_controllers`]).
#[derive(Default)]
struct GroupControllers {
    list: Vec<Box<dyn BatchController>>,
    serving: Vec<usize>,
}

/// The mean of the last `window` differences of indoor and tank temperature between two runs.
#[derive(Debug, Clone)]
struct EndAverage {
    window: usize,
    last: VecDeque<(f64, f64)>,
}

impl EndAverage {
    fn new(window: usize) -> Self {
        Self {
            window,
            last: VecDeque::with_capacity(window + 1),
        }
    }

    fn push(&mut self, indoor_k: f64, tank_k: f64) {
        self.last.push_back((indoor_k, tank_k));
        if self.last.len() > self.window {
            self.last.pop_front();
        }
    }

    fn last(&self) -> (f64, f64) {
        self.last.back().copied().unwrap_or_default()
    }

    fn mean(&self) -> (f64, f64) {
        let n = self.last.len().max(1) as f64;
        let (a, b) = self
            .last
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
        (a / n, b / n)
    }
}

/// A digest of a series of values (SHA-256 of their bits): a cache key part that is equal
/// exactly when the values are.
pub(crate) fn digest(values: &[f64]) -> String {
    use sha2::{Digest, Sha256};
    let mut hash = Sha256::new();
    for v in values {
        hash.update(v.to_bits().to_le_bytes());
    }
    crate::domain::access::hex(&hash.finalize())
}

/// Where a full warm-up of `day` starts (s): `warmup_days` before it, or the data's start.
fn full_warmup_start(day: &IspDay, settings: &TwinSettings) -> i64 {
    (day.start_s - settings.warmup_days * 86_400).max(0)
}

/// Whether a warm-up of `day` may start from `earlier`: a state on a control step within the
/// full warm-up's span.
fn usable_earlier(earlier: &NativePlant, day: &IspDay, settings: &TwinSettings) -> bool {
    let t = earlier.time_s();
    t >= full_warmup_start(day, settings) as f64
        && t <= day.start_s as f64
        && t.rem_euclid(heatflex_env::period::CONTROL_STEP_S) == 0.0
}

/// The control step (s) at which a warm-up of `day` from `warm_start` puts `measurement` in, if
/// it does: a full warm-up puts in any measurement (at the warm-up's start at the earliest), one
/// from a persisted state only a measurement taken after that state.
fn measured_step(
    day: &IspDay,
    measurement: Option<&Measurement>,
    warm_start: i64,
    settings: &TwinSettings,
) -> Option<i64> {
    let step = heatflex_env::period::CONTROL_STEP_S as i64;
    let m = measurement?;
    let at = day.sim_s_of(m.measured_at).div_euclid(step) * step;
    (warm_start == full_warmup_start(day, settings) || at >= warm_start)
        .then(|| at.clamp(warm_start, day.start_s))
}

/// The name of the state that a run without requests of a controller that does not plan
/// reaches at `end_s` from `start`, of `lineage` (the building, and its house as simulated:
/// parameters, zone, location and controller): the start's bytes, `end_s`, and every hour of the signals and
/// weather such a run reads on the way (from the hour before the start to the hour after
/// `end_s`). Runs of the same name are the same run: a day's run without requests from its
/// start names its end as the next day's warm-up from the same start would reach it
/// ([`Twin::day_runs_together`], [`Twin::warm_ups_stored`]), whichever day's inputs hold the
/// hours.
pub(crate) fn continuation_digest(
    lineage: &str,
    start: &NativePlant,
    end_s: i64,
    (signals, weather): (&Signals, &heatflex_house::WeatherSeries),
) -> String {
    use sha2::{Digest, Sha256};
    let mut hash = Sha256::new();
    hash.update(lineage.as_bytes());
    hash.update(start.state_bytes());
    hash.update(end_s.to_le_bytes());
    let first_h = (start.time_s() / 3600.0).floor() as i64 - 1;
    let last_h = end_s.div_euclid(3600) + 1;
    for h in first_h.max(0)..=last_h {
        let t = (h * 3600) as f64;
        let facade = weather.facade_w_m2(t);
        for v in [
            signals.price_sek_per_kwh(t),
            signals.price_eur_per_mwh(t),
            signals.co2_g_per_kwh(t),
            weather.temperature_c(t),
            weather.ghi_w_m2(t),
            facade[0],
            facade[1],
            facade[2],
            facade[3],
        ] {
            hash.update(v.to_bits().to_le_bytes());
        }
    }
    crate::domain::access::hex(&hash.finalize())
}

/// SHA-256 of a text, in hex (a persisted twin key's name).
pub(crate) fn text_digest(text: &str) -> String {
    use sha2::{Digest, Sha256};
    crate::domain::access::hex(&Sha256::digest(text.as_bytes()))
}

/// The mean indoor temperature of each of `isps` ISPs from `start_s` over the trace's control
/// steps (a step belongs to the ISP it starts in; each row holds the temperature at its end).
fn isp_means(trace: &[TraceRow], start_s: i64, isp_s: i64, isps: usize) -> Vec<f64> {
    let mut sums = vec![(0.0, 0usize); isps];
    for row in trace {
        let index = ((row.time_s - start_s as f64) / isp_s as f64).floor();
        if index >= 0.0 && (index as usize) < isps {
            let (sum, n) = &mut sums[index as usize];
            *sum += row.indoor_c;
            *n += 1;
        }
    }
    // An ISP no step starts in (shorter than a control step) keeps the temperature before it.
    let mut last = trace.first().map_or(0.0, |r| r.indoor_c);
    sums.into_iter()
        .map(|(sum, n)| {
            if n > 0 {
                last = sum / n as f64;
            }
            last
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::time::parse_time_zone;
    use heatflex_env::GuardSettings;

    #[test]
    fn each_cache_part_is_bounded_by_its_setting_the_oldest_entries_going_first() {
        let cache = TwinCache::with_sizes(TwinCacheSizes {
            starts: 2,
            baselines: 1,
            forks: 1,
            options: 1,
        });
        let parts = (
            cache.starts.capacity,
            cache.baselines.capacity,
            cache.forks.capacity,
        );
        assert_eq!(parts, (2, 1, 1));
        let kept: Bounded<i32> = Bounded::with_capacity(2);
        for (k, v) in [("a", 1), ("b", 2), ("c", 3)] {
            kept.put(k.into(), v);
        }
        assert_eq!(kept.len(), 2);
        assert_eq!((kept.get("a"), kept.get("c")), (None, Some(3)));
    }

    /// A twin's inputs for 15 January 2024 (15-minute ISPs) with the shipped policies.
    struct Fixture {
        data: Dataset,
        controllers: Controllers,
        tz: chrono_tz::Tz,
        day: IspDay,
        settings: TwinSettings,
    }

    impl Fixture {
        fn new() -> Self {
            let tz = parse_time_zone("Europe/Stockholm").unwrap();
            Self {
                tz,
                data: Dataset::embedded().unwrap(),
                controllers: Controllers::discover(None).unwrap(),
                day: IspDay::new("2024-01-15".parse().unwrap(), tz, 900).unwrap(),
                settings: TwinSettings::default(),
            }
        }

        fn inputs(&self) -> TwinInputs<'_> {
            TwinInputs {
                data: &self.data,
                signals: &self.data.signals,
                weather: &self.data.weather,
                controllers: &self.controllers,
                measurement: None,
            }
        }
    }

    #[test]
    fn a_measurement_half_a_kelvin_below_the_simulation_lowers_the_start_state() {
        let fixture = Fixture::new();
        let (day, settings) = (fixture.day, fixture.settings);
        let params = HouseParams::default();
        let start = |measurement: Option<&Measurement>| {
            let inputs = TwinInputs {
                measurement,
                ..fixture.inputs()
            };
            Twin::warm_up(inputs, params, "rbc", day, &settings)
                .unwrap()
                .start_temperatures()
        };
        let (indoor, tank) = start(None);
        let measured_at = day.instant_of(day.start_s) - chrono::Duration::minutes(5);
        let m = Measurement {
            id: "m".into(),
            building_id: "b".into(),
            measured_at,
            indoor_c: indoor - 0.5,
            tank_c: tank,
            power_w: None,
            created_at: String::new(),
        };
        let (measured_indoor, _) = start(Some(&m));
        assert!(
            measured_indoor < indoor - 0.4,
            "{measured_indoor} °C against the simulated {indoor} °C"
        );
    }

    /// Houses of other sizes and controllers, one with a measurement put in on the way, warmed
    /// up together and then run together without requests: each start state and each run is the
    /// one it has alone, to the bit.
    #[test]
    fn twins_warmed_up_and_run_together_are_each_as_alone() {
        let fixture = Fixture::new();
        let (day, settings) = (fixture.day, fixture.settings);
        let measurement = Measurement {
            id: "m".into(),
            building_id: "b".into(),
            measured_at: day.instant_of(day.start_s) - chrono::Duration::hours(5),
            indoor_c: 20.6,
            tank_c: 36.0,
            power_w: None,
            created_at: String::new(),
        };
        let base = HouseParams::default();
        let houses = [
            ("comfort-flex", base, None),
            (
                "rbc",
                HouseParams {
                    tank_volume_m3: 0.5,
                    ..base
                },
                Some(&measurement),
            ),
            (
                "economy-flex",
                HouseParams {
                    transmission_w_per_k: 150.0,
                    ..base
                },
                None,
            ),
            (
                "comfort-flex",
                HouseParams {
                    heat_capacity_j_per_k: 11.0e6,
                    ..base
                },
                Some(&measurement),
            ),
        ];
        let warm_up = |k: usize| {
            let (controller, params, measurement) = houses[k];
            WarmUp {
                inputs: TwinInputs {
                    measurement,
                    ..fixture.inputs()
                },
                params,
                controller: controller.to_owned(),
                day,
                earlier: None,
            }
        };
        let together =
            Twin::warm_ups_together((0..houses.len()).map(warm_up).collect(), &settings).unwrap();
        let runs_together = {
            let ends: Vec<_> = together.iter().map(|t| (t, day.end_s)).collect();
            Twin::baselines_together(&ends).unwrap()
        };
        for k in 0..houses.len() {
            let alone = Twin::warm_ups_together(vec![warm_up(k)], &settings)
                .unwrap()
                .remove(0);
            assert_eq!(
                together[k].start_state.state_bytes(),
                alone.start_state.state_bytes(),
                "house {k}'s start"
            );
            let run = alone.run(day.end_s, &[], None, None).unwrap();
            assert_eq!(runs_together[k], run, "house {k}'s run");
        }
        assert_ne!(
            together[0].start_state.state_bytes(),
            together[3].start_state.state_bytes(),
            "the houses differ"
        );
    }

    /// A day's run without requests ends where the next day's warm-up from the day's start
    /// gets, to the bit, and names that state as the next day's twin does; the next day's twin
    /// then starts there without a warm-up. Another price on the day is another name.
    #[test]
    fn a_days_run_ends_where_the_next_days_warm_up_from_its_start_gets() {
        let fixture = Fixture::new();
        let (day, settings, inputs) = (fixture.day, fixture.settings, fixture.inputs());
        let next = IspDay::new("2024-01-16".parse().unwrap(), fixture.tz, 900).unwrap();
        assert_eq!(next.start_s, day.end_s);
        let params = HouseParams {
            tank_volume_m3: 0.6,
            ..HouseParams::default()
        };
        let restore = |bytes: &[u8]| {
            NativePlant::from_state_bytes(params, Arc::clone(&fixture.data.weather), bytes)
        };
        for policy in ["comfort-flex", "economy-flex", "rbc"] {
            let mut twin = Twin::warm_up(inputs, params, policy, day, &settings).unwrap();
            assert_eq!(
                Twin::day_runs_together(&[&twin]).unwrap()[0].1,
                None,
                "no lineage"
            );
            twin.lineage = Some("house".into());
            let start = twin.start_state.state_bytes();
            let (run, end) = Twin::day_runs_together(&[&twin]).unwrap().remove(0);
            let full = twin.run(day.end_s, &[], None, None).unwrap();
            assert_eq!(
                (&run.isp_energy_kwh, &run.kpis),
                (&full.isp_energy_kwh, &full.kpis),
                "{policy}: the day's run without its trace"
            );
            let end = end.expect("a day's end");
            let warmed =
                Twin::warm_up_from(inputs, params, policy, next, &settings, restore(&start))
                    .unwrap();
            assert_eq!(warmed.start_state.state_bytes(), end.state, "{policy}");
            let name = continuation_digest(
                "house",
                &restore(&start).unwrap(),
                next.start_s,
                (&fixture.data.signals, &fixture.data.weather),
            );
            assert_eq!(name, end.name, "{policy}");
            let cache = TwinCache::default();
            let stored = |at_day_start| StoredStart {
                inputs,
                params,
                controller: policy.to_owned(),
                day: next,
                key: format!("{policy} next"),
                lineage: "house".into(),
                stored: StoredStarts {
                    exact: None,
                    earlier: Some(&start),
                    at_day_start,
                },
            };
            let (continued, fresh) = Twin::warm_ups_stored(
                vec![stored(vec![(&end.name, &end.state)])],
                &settings,
                &cache,
            )
            .unwrap()
            .remove(0);
            assert_eq!(continued.start_state.state_bytes(), end.state, "{policy}");
            assert_eq!(fresh, None, "the stored end is not stored again");
            assert_eq!(
                continued.run(next.end_s, &[], None, None).unwrap(),
                warmed.run(next.end_s, &[], None, None).unwrap(),
                "{policy}: the next day's run"
            );
            // A state named otherwise is not taken: the warm-up runs.
            let other = TwinCache::default();
            let bogus = vec![0u8; end.state.len()];
            let (warm, _) =
                Twin::warm_ups_stored(vec![stored(vec![("other", &bogus)])], &settings, &other)
                    .unwrap()
                    .remove(0);
            assert_eq!(warm.start_state.state_bytes(), end.state, "{policy}");
        }
        // Another price in the day's last hour is another run: another name.
        let dearer = Arc::new(fixture.data.signals.remapped(|h| {
            let mut signal = fixture.data.signals.hour(h);
            if h as i64 == day.end_s / 3600 - 1 {
                signal.price.sek_per_kwh += 1.0;
            }
            Some(signal)
        }));
        let twin = Twin::warm_up(inputs, params, "rbc", day, &settings).unwrap();
        let named = |signals: &Signals| {
            continuation_digest(
                "house",
                &twin.start_state,
                day.end_s,
                (signals, &fixture.data.weather),
            )
        };
        assert_ne!(named(&dearer), named(&fixture.data.signals));
        assert_ne!(
            continuation_digest(
                "other house",
                &twin.start_state,
                day.end_s,
                (&fixture.data.signals, &fixture.data.weather)
            ),
            named(&fixture.data.signals)
        );
    }

    #[test]
    fn a_cached_start_state_is_the_warm_ups_and_a_new_key_warms_up_again() {
        let fixture = Fixture::new();
        let (day, settings, inputs) = (fixture.day, fixture.settings, fixture.inputs());
        let cache = TwinCache::default();
        let run = |twin: &Twin<'_>| twin.run(day.end_s, &[], None, None).unwrap().isp_energy_kwh;
        let first = Twin::warm_up_cached(
            inputs,
            HouseParams::default(),
            "rbc",
            day,
            &settings,
            (&cache, "a"),
        )
        .unwrap();
        assert_eq!(cache.len(), 1);
        let again = Twin::warm_up_cached(
            inputs,
            HouseParams::default(),
            "rbc",
            day,
            &settings,
            (&cache, "a"),
        )
        .unwrap();
        let fresh = Twin::warm_up(inputs, HouseParams::default(), "rbc", day, &settings).unwrap();
        assert_eq!(
            run(&again),
            run(&fresh),
            "a hit is the state a warm-up reaches"
        );
        assert_eq!(again.start_temperatures(), first.start_temperatures());
        // A baseline run is made once per key and horizon, and is the run itself.
        let end = day.end_s + 3600;
        let made = first.baseline(end).unwrap();
        assert_eq!(cache.baselines(), 1);
        assert_eq!(again.baseline(end).unwrap(), made, "a hit");
        assert_eq!(cache.baselines(), 1);
        assert_eq!(
            made,
            fresh.run(end, &[], None, None).unwrap(),
            "the run itself"
        );
        assert_eq!(fresh.baseline(end).unwrap(), made, "without a cache: run");
        first.baseline(day.end_s).unwrap();
        assert_eq!(cache.baselines(), 2, "another horizon is another run");
        let other_day = IspDay::new("2024-01-16".parse().unwrap(), fixture.tz, 900).unwrap();
        let other = Twin::warm_up_cached(
            inputs,
            HouseParams::default(),
            "rbc",
            other_day,
            &settings,
            (&cache, "b"),
        )
        .unwrap();
        assert_eq!(cache.len(), 2);
        assert_ne!(other.start_temperatures(), first.start_temperatures());
    }

    /// The options of a request fork from one run at the first requested ISP: each is the run
    /// made from the day's start over the horizon they end at, which lies between its shortest
    /// and its longest and settles every option's stored heat (or is the longest), and the fork
    /// point is made once per key. The RBC, whose state shows in its observation, forks too.
    #[test]
    fn forked_option_runs_are_the_runs_from_the_days_start() {
        let fixture = Fixture::new();
        let (day, settings, inputs) = (fixture.day, fixture.settings, fixture.inputs());
        for policy in ["comfort-flex", "rbc"] {
            let cache = TwinCache::default();
            let twin = Twin::warm_up_cached(
                inputs,
                HouseParams::default(),
                policy,
                day,
                &settings,
                (&cache, "a"),
            )
            .unwrap();
            let horizon = RunHorizon {
                min_end_s: day.end_s + 6 * 3600,
                max_end_s: day.end_s + 18 * 3600,
                averaging_s: 7200,
                tolerance_j: 0.1 * 3.6e6,
            };
            let reference = Twin::references_together(&[(&twin, &horizon)])
                .unwrap()
                .remove(0);
            let forecast = reference.run.isp_energy_kwh.clone();
            let congested: Vec<CongestedPtu> = (68..84)
                .map(|index| CongestedPtu {
                    index,
                    // Up: 2 kW more than the baseline, at least; the guard has to start the
                    // compressor.
                    min_energy_kwh: forecast[index] + 0.5,
                    max_energy_kwh: forecast[index] + 3.0,
                })
                .collect();
            let guard = |share: f64| {
                Some(GuardPlan {
                    settings: crate::flex::offers::guard_for_share(
                        &GuardSettings::default(),
                        share,
                    ),
                    targets: congested.clone(),
                    available: Vec::new(),
                    household_band_c: (20.0, 22.0),
                })
            };
            // A pre-heating guard acts an hour before the first requested ISP: the fork moves
            // there.
            let preheated = GuardPlan {
                settings: GuardSettings {
                    preheat_s: 3600.0,
                    ..GuardSettings::default()
                },
                targets: congested.clone(),
                available: Vec::new(),
                household_band_c: (20.0, 22.0),
            };
            let plans = vec![guard(0.5), guard(1.0), None, Some(preheated)];
            let forked = twin
                .option_runs(&horizon, &reference, &congested, &forecast, &plans)
                .unwrap();
            assert_eq!(cache.forks(), 1, "{policy}");
            let end_s = forked.baseline.horizon.end_s;
            // The policy's options settle before the longest end, so its baseline goes on from
            // the reference's copy at the shortest end; the RBC's run to the longest.
            assert_eq!(
                end_s < horizon.max_end_s,
                policy == "comfort-flex",
                "{policy}"
            );
            assert!(
                (horizon.min_end_s..=horizon.max_end_s).contains(&end_s),
                "{policy}: {end_s}"
            );
            let settled = forked
                .ends
                .iter()
                .all(|e| e.stored_heat_j.abs() <= horizon.tolerance_j);
            assert!(
                settled || end_s == horizon.max_end_s,
                "{policy}: {:?}",
                forked.ends
            );
            assert_eq!(forked.baseline, twin.run(end_s, &[], None, None).unwrap());
            for (plan, run) in plans.iter().zip(&forked.options) {
                let whole = twin
                    .run(end_s, &congested, Some(&forecast), plan.as_ref())
                    .unwrap();
                assert_eq!(run, &whole, "{policy}, plan {plan:?}");
            }
            // The requests changed the runs, and the guard acted.
            let interventions: Vec<usize> = forked
                .options
                .iter()
                .map(|r| r.guard_interventions)
                .collect();
            assert!(
                interventions[1] > 0 && interventions[2] == 0 && interventions[3] > 0,
                "{policy}: {interventions:?}"
            );
            let again = twin
                .option_runs(&horizon, &reference, &congested, &forecast, &plans)
                .unwrap();
            assert_eq!(again, forked);
            assert_eq!(cache.forks(), 1, "a hit");
            // A reference from the cache has no copy to go on from: its baseline runs from the
            // day's start, the same run.
            let cached = Twin::references_together(&[(&twin, &horizon)])
                .unwrap()
                .remove(0);
            assert!(cached.at_shortest_end.is_none());
            assert_eq!(
                twin.option_runs(&horizon, &cached, &congested, &forecast, &plans)
                    .unwrap(),
                forked
            );
            // Without a cache (a plain warm-up) the same runs.
            let plain =
                Twin::warm_up(inputs, HouseParams::default(), policy, day, &settings).unwrap();
            assert_eq!(
                plain
                    .option_runs(&horizon, &reference, &congested, &forecast, &plans)
                    .unwrap(),
                forked
            );
        }
    }
}
