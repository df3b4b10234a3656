//! The simulated twin of a building for one local day: a warm-up to the day's start, then runs of
//! a controller over the day (and a rebound window after it) with or without requests. Pure CPU
//! work: callers run it on a blocking thread.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

use heatflex_env::flex::{CongestedPtu, PtuOutcome};
use heatflex_env::{
    CongestionSchedule, DeliveryGuard, Forecast, GuardSettings, Kpis, Period, RunOptions,
    ScheduleSpec, TraceRow, run,
};
use heatflex_house::{Dataset, HouseParams, NativePlant, Plant, Signals, calendar};
use serde::Serialize;

use crate::controllers::Controllers;
use crate::domain::IspDay;
use crate::domain::measurement::Measurement;

/// How the twin is set up (documented in `docs/api.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TwinSettings {
    /// Days simulated before the requested day, with the same controller and no requests, to
    /// reach a realistic state at local midnight (shortened at the start of the data).
    pub warmup_days: i64,
    /// Simulated time after the last requested ISP, to capture the rebound (s).
    pub rebound_s: i64,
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
}

/// The delivery guard of a run: its settings and, per guarded ISP (numbered from the day's
/// first ISP, as the congested ones), the range of electric energy it keeps (kWh).
#[derive(Debug, Clone, PartialEq)]
pub struct GuardPlan {
    pub settings: GuardSettings,
    pub targets: Vec<CongestedPtu>,
}

/// What a twin's day is simulated with besides the house: the data, the day's signals, the
/// controllers, and the measurement it starts from (if any).
#[derive(Clone, Copy)]
pub struct TwinInputs<'a> {
    pub data: &'a Dataset,
    pub signals: &'a Arc<Signals>,
    pub controllers: &'a Controllers,
    pub measurement: Option<&'a Measurement>,
}

/// A building's twin on one day, warmed up for one controller.
pub struct Twin<'a> {
    pub data: &'a Dataset,
    /// The day's prices and CO₂ intensities (`crate::flex::signals`).
    pub signals: &'a Arc<Signals>,
    pub controllers: &'a Controllers,
    pub params: HouseParams,
    pub controller: String,
    pub day: IspDay,
    start_state: NativePlant,
    /// The cache this twin's start state is kept in, and its key: baseline runs are kept there too.
    reuse: Option<(&'a TwinCache, String)>,
}

/// A bounded map by key; the oldest entry goes first.
#[derive(Debug)]
struct Bounded<V> {
    entries: Mutex<(HashMap<String, V>, VecDeque<String>)>,
}

impl<V: Clone> Bounded<V> {
    fn get(&self, key: &str) -> Option<V> {
        self.entries.lock().ok()?.0.get(key).cloned()
    }

    fn put(&self, key: String, value: V) {
        if let Ok(mut guard) = self.entries.lock() {
            let (entries, order) = &mut *guard;
            if entries.insert(key.clone(), value).is_none() {
                order.push_back(key);
            }
            while order.len() > TwinCache::CAPACITY {
                if let Some(old) = order.pop_front() {
                    entries.remove(&old);
                }
            }
        }
    }

    fn len(&self) -> usize {
        self.entries.lock().map_or(0, |e| e.0.len())
    }
}

impl<V> Default for Bounded<V> {
    fn default() -> Self {
        Self {
            entries: Mutex::new((HashMap::new(), VecDeque::new())),
        }
    }
}

/// What twins computed that later requests reuse, per process: warmed-up start states, and the
/// baseline runs (the policy without requests) from them. The key names everything a warm-up
/// depends on (the caller builds it: building and its parameters, policy, the day's instants, the
/// measurement and the signals used); a baseline run adds its horizon's end. Both are
/// deterministic functions of those, so a hit is what the computation would give, and a changed
/// input is a different key. Bounded; the oldest entries go first.
#[derive(Debug, Default)]
pub struct TwinCache {
    starts: Bounded<NativePlant>,
    baselines: Bounded<TwinRun>,
}

impl TwinCache {
    /// Entries kept of each kind (a start state is a few hundred bytes, a run a few kB).
    pub const CAPACITY: usize = 512;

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
        let cached = cache.starts.get(key);
        crate::telemetry::cache_lookup("warm_start", cached.is_some());
        let reuse = Some((cache, key.to_owned()));
        if let Some(start_state) = cached {
            return Ok(Self {
                data: inputs.data,
                signals: inputs.signals,
                controllers: inputs.controllers,
                params,
                controller: controller.to_owned(),
                day,
                start_state,
                reuse,
            });
        }
        let mut twin = Self::warm_up(inputs, params, controller, day, settings)?;
        cache.starts.put(key.to_owned(), twin.start_state.clone());
        twin.reuse = reuse;
        Ok(twin)
    }

    /// The run of the controller without requests up to `end_s`: from the cache when this twin
    /// came from one and the same run was made before, else [`Twin::run`] (stored there).
    pub fn baseline(&self, end_s: i64) -> anyhow::Result<TwinRun> {
        let Some((cache, key)) = &self.reuse else {
            return self.run(end_s, &[], None, None);
        };
        let key = format!("{key}|until {end_s}");
        let cached = cache.baselines.get(&key);
        crate::telemetry::cache_lookup("baseline_run", cached.is_some());
        if let Some(run) = cached {
            return Ok(run);
        }
        let run = self.run(end_s, &[], None, None)?;
        cache.baselines.put(key, run.clone());
        Ok(run)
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
        let started = std::time::Instant::now();
        let TwinInputs {
            data,
            signals,
            controllers,
            measurement,
        } = inputs;
        let warm_start = (day.start_s - settings.warmup_days * 86_400).max(0);
        let mut plant = NativePlant::new(params, Arc::clone(&data.weather), warm_start as f64)?;
        let step = heatflex_env::period::CONTROL_STEP_S as i64;
        let measured_s = measurement.map(|m| {
            let sim_s = calendar::seconds_of(m.measured_at) - day.shift_days * 86_400;
            (sim_s.div_euclid(step) * step).clamp(warm_start, day.start_s)
        });
        let mut c = controllers.build(controller)?;
        let options = || RunOptions {
            mode: controllers.mode_of(controller),
            ..RunOptions::default()
        };
        let mut simulate = |plant: &mut NativePlant, from: i64, to: i64| -> anyhow::Result<()> {
            if from < to {
                let period = Period::new(from, to).map_err(anyhow::Error::msg)?;
                run(plant, c.as_mut(), signals, &params, period, options())?;
            }
            Ok(())
        };
        let (at, m) = match (measured_s, measurement) {
            (Some(at), Some(m)) => (at, Some(m)),
            _ => (day.start_s, None),
        };
        simulate(&mut plant, warm_start, at)?;
        if let Some(m) = m {
            let hp_on = plant.measurements().hp_on_fraction > 0.0;
            plant.set_state(m.indoor_c, m.tank_c, hp_on);
            simulate(&mut plant, at, day.start_s)?;
        }
        crate::telemetry::twin_run("warm_up", started.elapsed());
        Ok(Self {
            data,
            signals,
            controllers,
            params,
            controller: controller.to_owned(),
            day,
            start_state: plant,
            reuse: None,
        })
    }

    /// Indoor and tank temperature at the day's start (°C).
    pub fn start_temperatures(&self) -> (f64, f64) {
        let m = self.start_state.measurements();
        (m.indoor_c, m.tank_c)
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
        let horizon = Period::new(self.day.start_s, end_s).map_err(anyhow::Error::msg)?;
        let schedule_of = |ptus: &[CongestedPtu]| {
            let mut s = CongestionSchedule::none(horizon.start_s, horizon.end_s, self.day.isp_s);
            s.congested = ptus.to_vec();
            s
        };
        let forecast = forecast_kwh.map(|f| Forecast {
            start_s: horizon.start_s,
            ptu_s: self.day.isp_s,
            energy_kwh: f.to_vec(),
        });
        let mut plant = self.start_state.clone();
        let mut policy = self.controllers.build(&self.controller)?;
        let options = RunOptions {
            mode: self.controllers.mode_of(&self.controller),
            schedule: ScheduleSpec::Fixed(schedule_of(congested)),
            forecast,
            // The trace gives the indoor temperature per ISP (a few hundred rows per run).
            keep_trace: true,
        };
        let simulate = |controller: &mut dyn heatflex_env::Controller| {
            run(
                &mut plant,
                controller,
                self.signals,
                &self.params,
                horizon,
                options,
            )
        };
        let (outcome, guard_interventions) = match guard {
            Some(plan) => {
                let mut guarded = DeliveryGuard::new(
                    policy.as_mut(),
                    self.params,
                    plan.settings,
                    schedule_of(&plan.targets),
                );
                let outcome = simulate(&mut guarded)?;
                (outcome, guarded.interventions())
            }
            None => (simulate(policy.as_mut())?, 0),
        };
        let kind = if congested.is_empty() && guard.is_none() {
            "baseline"
        } else {
            "option"
        };
        crate::telemetry::twin_run(kind, started.elapsed());
        let isp_indoor_c = isp_means(
            &outcome.trace,
            horizon.start_s,
            self.day.isp_s,
            outcome.realised.energy_kwh.len(),
        );
        Ok(TwinRun {
            horizon,
            isp_indoor_c,
            isp_energy_kwh: outcome.realised.energy_kwh,
            kpis: outcome.kpis,
            outcomes: outcome.ptu_outcomes,
            guard_interventions,
        })
    }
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

    #[test]
    fn a_measurement_half_a_kelvin_below_the_simulation_lowers_the_start_state() {
        let data = Dataset::embedded().unwrap();
        let controllers = Controllers::discover(None).unwrap();
        let tz = parse_time_zone("Europe/Stockholm").unwrap();
        let day = IspDay::new("2024-01-15".parse().unwrap(), tz, 900).unwrap();
        let settings = TwinSettings::default();
        let params = HouseParams::default();
        let start = |measurement: Option<&Measurement>| {
            let inputs = TwinInputs {
                data: &data,
                signals: &data.signals,
                controllers: &controllers,
                measurement,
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

    #[test]
    fn a_cached_start_state_is_the_warm_ups_and_a_new_key_warms_up_again() {
        let data = Dataset::embedded().unwrap();
        let controllers = Controllers::discover(None).unwrap();
        let tz = parse_time_zone("Europe/Stockholm").unwrap();
        let day = IspDay::new("2024-01-15".parse().unwrap(), tz, 900).unwrap();
        let settings = TwinSettings::default();
        let inputs = TwinInputs {
            data: &data,
            signals: &data.signals,
            controllers: &controllers,
            measurement: None,
        };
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
        let other_day = IspDay::new("2024-01-16".parse().unwrap(), tz, 900).unwrap();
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
}
