//! The `simulate` use case: one controller on one plant over a period, with KPIs and a trace.

use std::sync::Arc;

use chrono::NaiveDate;
use heatflex_env::{Period, RunOptions, RunOutcome, run};
use heatflex_house::{Dataset, HouseParams, NativePlant};
use serde::Serialize;

use crate::controllers;

/// What to simulate.
#[derive(Debug, Clone)]
pub struct SimulationRequest {
    pub controller: String,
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
    #[serde(flatten)]
    pub outcome: RunOutcome,
}

/// Runs a simulation on the native plant.
pub fn simulate(data: &Dataset, req: &SimulationRequest) -> anyhow::Result<SimulationReport> {
    let period = Period::from_dates(req.start, req.end)?;
    let mut controller = controllers::build(&req.controller)?;
    let mut plant = NativePlant::new(req.params, Arc::clone(&data.weather), period.start_s as f64)?;
    let options = RunOptions {
        keep_trace: req.keep_trace,
        ..RunOptions::for_house(&req.params)
    };
    let outcome = run(
        &mut plant,
        controller.as_mut(),
        &data.signals,
        &req.params,
        period,
        options,
    )?;
    Ok(SimulationReport {
        controller: req.controller.clone(),
        plant: "native".into(),
        start: req.start,
        end: req.end,
        outcome,
    })
}
