//! The season runner: drives a `Plant` with a `Controller` at the study's time steps, records the
//! KPIs and (optionally) a trace of every control step.

use chrono::NaiveDate;
use heatflex_house::{
    HouseParams, Measurements, Plant, PlantError, PlantInput, Signals, calendar, heating_curve_c,
};
use serde::Serialize;

use crate::controller::{Controller, ControllerError};
use crate::kpi::{KpiAccumulator, KpiSettings, Kpis};
use crate::observation::{FlexInputs, ObservationBuilder, ObservationSettings};

/// The plant's communication step (s), as in the study.
pub const COMMUNICATION_STEP_S: f64 = 60.0;
/// The controller's step (s), as in the study.
pub const CONTROL_STEP_S: f64 = 300.0;
/// Communication steps per control step.
pub const STEPS_PER_CONTROL: usize = 5;

/// A simulation period on the calendar: whole days, end exclusive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Period {
    pub start_s: i64,
    pub end_s: i64,
}

/// A period that cannot be simulated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PeriodError {
    #[error("end {end} is not after start {start}")]
    EndNotAfterStart { start: NaiveDate, end: NaiveDate },
    #[error(
        "period {start} .. {end} lies outside the data, which cover 2024-01-01 .. 2025-01-01 (end exclusive)"
    )]
    OutsideData { start: NaiveDate, end: NaiveDate },
}

impl Period {
    /// The days `start` up to (not including) `end`, in the simulation calendar (UTC+01:00).
    pub fn from_dates(start: NaiveDate, end: NaiveDate) -> Result<Self, PeriodError> {
        if end <= start {
            return Err(PeriodError::EndNotAfterStart { start, end });
        }
        let (start_s, end_s) = (
            calendar::seconds_of_date(start),
            calendar::seconds_of_date(end),
        );
        if start_s < 0 || end_s > calendar::SECONDS {
            return Err(PeriodError::OutsideData { start, end });
        }
        Ok(Self { start_s, end_s })
    }

    /// Number of control steps in the period.
    pub fn control_steps(&self) -> usize {
        ((self.end_s - self.start_s) as f64 / CONTROL_STEP_S) as usize
    }
}

/// A run failed part-way.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    #[error("plant failed at simulation time {time_s} s: {source}")]
    Plant { time_s: f64, source: PlantError },
    #[error("at simulation time {time_s} s: {source}")]
    Controller {
        time_s: f64,
        source: ControllerError,
    },
    #[error("the plant starts at {plant_s} s, the period at {period_s} s")]
    Misaligned { plant_s: f64, period_s: i64 },
}

/// One row of the trace: the state at the end of a control step and what happened during it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TraceRow {
    /// Start of the control step (simulation seconds).
    pub time_s: f64,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub supply_c: f64,
    pub hp_set_c: f64,
    pub pump_modulation: f64,
    /// Mean over the control step.
    pub hp_electric_w: f64,
    /// Mean heat delivered to the load over the control step.
    pub heat_delivered_w: f64,
    pub outdoor_c: f64,
    pub ghi_w_m2: f64,
    pub price_sek_per_kwh: f64,
    pub co2_g_per_kwh: f64,
}

/// The outcome of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunOutcome {
    pub kpis: Kpis,
    pub control_steps: usize,
    pub communication_steps: usize,
    #[serde(skip)]
    pub trace: Vec<TraceRow>,
}

/// Options of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    pub observation: ObservationSettings,
    pub kpi: KpiSettings,
    pub keep_trace: bool,
}

impl RunOptions {
    /// Study settings for a house with these parameters.
    pub fn for_house(params: &HouseParams) -> Self {
        Self {
            observation: ObservationSettings {
                temp_set_c: params.indoor_setpoint_c,
                ..ObservationSettings::default()
            },
            kpi: KpiSettings {
                setpoint_c: params.indoor_setpoint_c,
                floor_area_m2: params.floor_area_m2,
                ..KpiSettings::default()
            },
            keep_trace: false,
        }
    }
}

/// Runs `controller` on `plant` over `period`. The plant must stand at the period's start; the
/// heating curve uses `params` and the plant's measured outdoor temperature.
pub fn run(
    plant: &mut dyn Plant,
    controller: &mut dyn Controller,
    signals: &Signals,
    params: &HouseParams,
    period: Period,
    options: RunOptions,
) -> Result<RunOutcome, RunError> {
    if (plant.time_s() - period.start_s as f64).abs() > 1e-6 {
        return Err(RunError::Misaligned {
            plant_s: plant.time_s(),
            period_s: period.start_s,
        });
    }
    let steps = period.control_steps();
    let mut kpis = KpiAccumulator::new(options.kpi, steps * STEPS_PER_CONTROL);
    let mut builder = ObservationBuilder::new(options.observation);
    let mut trace = Vec::with_capacity(if options.keep_trace { steps } else { 0 });
    let mut last: Measurements = plant.measurements();
    let mut applied = PlantInput {
        hp_set_c: heating_curve_c(params, last.outdoor_c, 0),
        pump_modulation: 0.0,
    };
    let mut observation = builder.observe(
        &last,
        applied.hp_set_c,
        applied.pump_modulation,
        signals,
        FlexInputs::default(),
    );
    for _ in 0..steps {
        let t0 = plant.time_s();
        let action = controller
            .act(&observation)
            .map_err(|source| RunError::Controller { time_s: t0, source })?;
        applied = PlantInput {
            hp_set_c: heating_curve_c(params, last.outdoor_c, action.offset_steps()),
            pump_modulation: action.pump_modulation(),
        };
        let start = last;
        for _ in 0..STEPS_PER_CONTROL {
            let t = plant.time_s();
            last = plant
                .step(applied, COMMUNICATION_STEP_S)
                .map_err(|source| RunError::Plant { time_s: t, source })?;
            kpis.record(
                &last,
                COMMUNICATION_STEP_S,
                signals.price_sek_per_kwh(t),
                signals.co2_g_per_kwh(t),
            );
        }
        if options.keep_trace {
            trace.push(TraceRow {
                time_s: t0,
                indoor_c: last.indoor_c,
                tank_c: last.tank_c,
                supply_c: last.supply_c,
                hp_set_c: applied.hp_set_c,
                pump_modulation: applied.pump_modulation,
                hp_electric_w: (last.hp_electric_energy_j - start.hp_electric_energy_j)
                    / CONTROL_STEP_S,
                heat_delivered_w: (last.load_heat_energy_j - start.load_heat_energy_j)
                    / CONTROL_STEP_S,
                outdoor_c: last.outdoor_c,
                ghi_w_m2: last.ghi_w_m2,
                price_sek_per_kwh: signals.price_sek_per_kwh(t0),
                co2_g_per_kwh: signals.co2_g_per_kwh(t0),
            });
        }
        observation = builder.observe(
            &last,
            applied.hp_set_c,
            applied.pump_modulation,
            signals,
            FlexInputs::default(),
        );
    }
    Ok(RunOutcome {
        kpis: kpis.finish(),
        control_steps: steps,
        communication_steps: steps * STEPS_PER_CONTROL,
        trace,
    })
}

/// Writes the trace as CSV (one row per control step, times in the calendar's UTC+01:00).
pub fn write_trace_csv(rows: &[TraceRow], out: &mut dyn std::io::Write) -> std::io::Result<()> {
    writeln!(
        out,
        "time,indoor_c,tank_c,supply_c,hp_set_c,pump_modulation,hp_electric_w,heat_delivered_w,outdoor_c,ghi_w_m2,price_sek_per_kwh,co2_g_per_kwh"
    )?;
    for r in rows {
        writeln!(
            out,
            "{},{:.4},{:.4},{:.4},{:.2},{:.1},{:.2},{:.2},{:.3},{:.1},{:.5},{:.2}",
            calendar::display_time(r.time_s.round() as i64).to_rfc3339(),
            r.indoor_c,
            r.tank_c,
            r.supply_c,
            r.hp_set_c,
            r.pump_modulation,
            r.hp_electric_w,
            r.heat_delivered_w,
            r.outdoor_c,
            r.ghi_w_m2,
            r.price_sek_per_kwh,
            r.co2_g_per_kwh,
        )?;
    }
    Ok(())
}
