//! The simulated twin of a building for one local day: a warm-up to the day's start, then runs of
//! a controller over the day (and a rebound window after it) with or without requests. Pure CPU
//! work: callers run it on a blocking thread.

use std::sync::Arc;

use heatflex_env::flex::{CongestedPtu, PtuOutcome};
use heatflex_env::{CongestionSchedule, Forecast, Kpis, Period, RunOptions, ScheduleSpec, run};
use heatflex_house::{Dataset, HouseParams, NativePlant, Signals};
use serde::Serialize;

use crate::controllers::Controllers;
use crate::domain::IspDay;

/// How the twin is set up (documented in `docs/api.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TwinSettings {
    /// Days simulated before the requested day, with the same controller and no requests, to
    /// reach a realistic state at local midnight (shortened at the start of the data).
    pub warmup_days: i64,
    /// Simulated time after the last requested ISP, to capture the rebound (s).
    pub rebound_s: i64,
}

impl Default for TwinSettings {
    fn default() -> Self {
        Self {
            warmup_days: 3,
            rebound_s: 6 * 3600,
        }
    }
}

/// One run of the twin over a horizon that starts at the day's start.
#[derive(Debug, Clone, PartialEq)]
pub struct TwinRun {
    pub horizon: Period,
    /// Electric energy of each ISP of the horizon (kWh).
    pub isp_energy_kwh: Vec<f64>,
    pub kpis: Kpis,
    /// Requested ISPs with their outcome (empty without requests).
    pub outcomes: Vec<PtuOutcome>,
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
}

impl<'a> Twin<'a> {
    /// Warms the house up with `controller` to the day's start, under the day's `signals`.
    pub fn warm_up(
        data: &'a Dataset,
        signals: &'a Arc<Signals>,
        controllers: &'a Controllers,
        params: HouseParams,
        controller: &str,
        day: IspDay,
        settings: &TwinSettings,
    ) -> anyhow::Result<Self> {
        let warm_start = (day.start_s - settings.warmup_days * 86_400).max(0);
        let mut plant = NativePlant::new(params, Arc::clone(&data.weather), warm_start as f64)?;
        if warm_start < day.start_s {
            let mut c = controllers.build(controller)?;
            let options = RunOptions {
                mode: controllers.mode_of(controller),
                ..RunOptions::default()
            };
            let period = Period::new(warm_start, day.start_s).map_err(anyhow::Error::msg)?;
            run(&mut plant, c.as_mut(), signals, &params, period, options)?;
        }
        Ok(Self {
            data,
            signals,
            controllers,
            params,
            controller: controller.to_owned(),
            day,
            start_state: plant,
        })
    }

    /// Runs the controller from the warmed-up state over `day start .. end_s`, answering
    /// `congested` ISPs (numbered from the day's first ISP) against `forecast_kwh` (per ISP of
    /// the horizon) when given.
    pub fn run(
        &self,
        end_s: i64,
        congested: &[CongestedPtu],
        forecast_kwh: Option<&[f64]>,
    ) -> anyhow::Result<TwinRun> {
        let horizon = Period::new(self.day.start_s, end_s).map_err(anyhow::Error::msg)?;
        let mut schedule = CongestionSchedule::none(horizon.start_s, horizon.end_s, self.day.isp_s);
        schedule.congested = congested.to_vec();
        let forecast = forecast_kwh.map(|f| Forecast {
            start_s: horizon.start_s,
            ptu_s: self.day.isp_s,
            energy_kwh: f.to_vec(),
        });
        let mut plant = self.start_state.clone();
        let mut controller = self.controllers.build(&self.controller)?;
        let options = RunOptions {
            mode: self.controllers.mode_of(&self.controller),
            schedule: ScheduleSpec::Fixed(schedule),
            forecast,
            keep_trace: false,
        };
        let outcome = run(
            &mut plant,
            controller.as_mut(),
            self.signals,
            &self.params,
            horizon,
            options,
        )?;
        Ok(TwinRun {
            horizon,
            isp_energy_kwh: outcome.realised.energy_kwh,
            kpis: outcome.kpis,
            outcomes: outcome.ptu_outcomes,
        })
    }
}
