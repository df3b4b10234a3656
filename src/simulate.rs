//! The `simulate` use case: one controller on one plant over a period, with KPIs and a trace.

use std::path::PathBuf;
use std::sync::Arc;

use chrono::NaiveDate;
use heatflex_env::{CongestionSchedule, Kpis, Period, RunOptions, RunOutcome, ScheduleSpec, run};
use heatflex_fmpy_plant::{FmuOptions, FmuPlant, VariableMap};
use heatflex_house::{Dataset, HouseParams, NativePlant, Plant};
use serde::Serialize;

use crate::controllers::Controllers;

/// Which plant to simulate.
#[derive(Debug, Clone, PartialEq)]
pub enum PlantSpec {
    /// The native Rust model.
    Native,
    /// An FMI 2.0 co-simulation FMU stepped through FMPy, with an optional variable map (the
    /// heatflex FMU's own names when absent).
    Fmu { path: PathBuf, map: Option<PathBuf> },
}

impl PlantSpec {
    /// Parses `native` or `fmu:PATH`.
    pub fn parse(text: &str, map: Option<PathBuf>) -> anyhow::Result<Self> {
        match text {
            "native" if map.is_none() => Ok(PlantSpec::Native),
            "native" => anyhow::bail!("--fmu-map needs --plant fmu:PATH"),
            t => match t.strip_prefix("fmu:") {
                Some(path) if !path.is_empty() => Ok(PlantSpec::Fmu {
                    path: path.into(),
                    map,
                }),
                _ => anyhow::bail!("--plant must be `native` or `fmu:PATH`, not `{t}`"),
            },
        }
    }

    fn label(&self) -> String {
        match self {
            PlantSpec::Native => "native".into(),
            PlantSpec::Fmu { path, .. } => format!("fmu:{}", path.display()),
        }
    }

    /// Opens the plant at simulation time `start_s`.
    pub fn open(
        &self,
        params: HouseParams,
        data: &Dataset,
        start_s: f64,
    ) -> anyhow::Result<Box<dyn Plant>> {
        Ok(match self {
            PlantSpec::Native => Box::new(NativePlant::new(
                params,
                Arc::clone(&data.weather),
                start_s,
            )?),
            PlantSpec::Fmu { path, map } => {
                let options = match map {
                    None => FmuOptions::heatflex(params),
                    Some(map_path) => FmuOptions {
                        map: VariableMap::load(map_path)?,
                        map_source: map_path.display().to_string(),
                        house_params: Some(params),
                    },
                };
                Box::new(FmuPlant::open(path, &options, start_s)?)
            }
        })
    }
}

/// Which requests a simulation answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlexSchedule {
    None,
    /// The study's daily 15:00–22:00, 0–500 Wh/h window, against the D-prognosis the same
    /// controller makes without requests.
    Study,
}

/// What to simulate.
#[derive(Debug, Clone)]
pub struct SimulationRequest {
    pub controller: String,
    pub plant: PlantSpec,
    pub flex_schedule: FlexSchedule,
    pub start: NaiveDate,
    pub end: NaiveDate,
    pub params: HouseParams,
    pub keep_trace: bool,
}

/// The JSON document `heatflex simulate --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct SimulationReport {
    pub controller: String,
    pub plant: String,
    pub start: NaiveDate,
    pub end: NaiveDate,
    /// The house simulated (every parameter, docs/model.md).
    pub house: HouseParams,
    #[serde(flatten)]
    pub outcome: RunOutcome,
    /// With a flexibility schedule: the KPIs of the run without requests (the D-prognosis run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline_kpis: Option<Kpis>,
}

/// Runs a simulation.
pub fn simulate(
    data: &Dataset,
    controllers: &Controllers,
    req: &SimulationRequest,
) -> anyhow::Result<SimulationReport> {
    let period = Period::from_dates(req.start, req.end)?;
    let mode = controllers.mode_of(&req.controller);
    let once = |schedule: ScheduleSpec, forecast, keep_trace| -> anyhow::Result<RunOutcome> {
        // A controller that plans (the MPC) knows the requests it answers from the start.
        let requests = matches!(schedule, ScheduleSpec::Study)
            .then(|| CongestionSchedule::study(period.start_s, period.end_s));
        let setting = crate::controllers::RunSetting {
            params: &req.params,
            weather: &data.weather,
            signals: &data.signals,
            period,
            requests: requests.as_ref(),
        };
        let mut controller = controllers.build_for_run(&req.controller, setting)?;
        let mut plant = req.plant.open(req.params, data, period.start_s as f64)?;
        let options = RunOptions {
            mode,
            schedule,
            forecast,
            keep_trace,
        };
        Ok(run(
            plant.as_mut(),
            controller.as_mut(),
            &data.signals,
            &req.params,
            period,
            options,
        )?)
    };
    let (outcome, baseline_kpis) = match req.flex_schedule {
        FlexSchedule::None => (once(ScheduleSpec::None, None, req.keep_trace)?, None),
        FlexSchedule::Study => {
            // As in the study: the controller's own run without requests is the D-prognosis; the
            // second run answers the requests and has no prior knowledge of them.
            let baseline = once(ScheduleSpec::None, None, false)?;
            let answered = once(
                ScheduleSpec::Study,
                Some(baseline.realised.clone()),
                req.keep_trace,
            )?;
            (answered, Some(baseline.kpis))
        }
    };
    Ok(SimulationReport {
        controller: req.controller.clone(),
        plant: req.plant.label(),
        start: req.start,
        end: req.end,
        house: req.params,
        outcome,
        baseline_kpis,
    })
}
