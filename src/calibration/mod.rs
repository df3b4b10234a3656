//! Calibration of a building's twin to its meter history: closed-loop output-error least squares.
//!
//! The twin is run over the history by the house's own controller (the RBC: its heating curve and
//! thermostat), from the first measured state, under the history's outdoor temperatures; its
//! electricity (and indoor, tank, supply temperatures and heat where the history has them) are
//! compared with the meter's, per block of [`FIT_BLOCK_S`]. Nelder–Mead (argmin) minimises the
//! sum of squared scaled residuals over the fitted parameters ([`Fitted`]), once with the twin's
//! thermostat as the house's hysteresis and once as a proportional thermostat on its band
//! ([`Thermostat`]), keeping the fit that predicts the fitting days better; standard errors and
//! correlations come from the Jacobian at the optimum (Gauss–Newton covariance). The last
//! `validate_days` are left out of the fit and scored with ASHRAE Guideline 14's statistics
//! ([`stats`]), for the calibrated and the default twin side by side: run free from the
//! history's start, and predicted a day at a time as a day-ahead D-prognosis is
//! ([`run_day_by_day`]).

pub mod fit;
pub mod report;
pub mod stats;
pub mod synthetic;

use std::sync::Arc;

use chrono::{DateTime, Utc};
use heatflex_env::period::CONTROL_STEP_S;
use heatflex_env::{BandProportional, Controller, Period, Rbc, RunOptions, run};
use heatflex_house::{Dataset, GivenHour, HouseParams, NativePlant, WeatherSeries, calendar};

use crate::domain::history::{Aggregate, MeterInterval, Resolution, StoredInterval, aggregate};
use crate::domain::weather::{SubmittedWeather, WeatherLocation, submitted_hour};

/// The least fitting data (days, besides the validation days).
pub const MIN_FIT_DAYS: i64 = 14;
/// The first day of the history only brings the twin's state in line with the house (its
/// residuals are not fitted): the tank and the building's mass settle within hours.
pub const WARMUP_DAYS: i64 = 1;
/// Residuals are compared per block of this length (s): longer than the thermostat's on/off
/// cycle (2–6 h in the study's house), whose phase a twin cannot be expected to follow, and
/// shorter than a day, so that the heat capacity shows in the response to the day's swings.
pub const FIT_BLOCK_S: i64 = 6 * 3600;
/// The fewest covered blocks a fit takes (two days' worth): fewer, and the history has too many
/// gaps for five parameters.
pub const MIN_FIT_BLOCKS: usize = 8;
/// A block is fitted when the history covers at least this share of it.
pub const MIN_BLOCK_COVERAGE: f64 = 0.9;
/// Scales of the residuals (what one unit of misfit is): indoor temperature, K; tank and supply
/// temperatures, K. Energies are scaled by the mean measured block energy.
pub const INDOOR_SCALE_K: f64 = 0.5;
pub const WATER_SCALE_K: f64 = 2.0;

/// A history that cannot be calibrated on, with the field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{detail}")]
pub struct CalibrationError {
    pub field: String,
    pub detail: String,
}

fn refused(field: &str, detail: impl Into<String>) -> CalibrationError {
    CalibrationError {
        field: field.to_owned(),
        detail: detail.into(),
    }
}

/// The history on the twin's clock: hour `h` of `hours` starts `h` hours after `start`, the
/// midnight (UTC+1, the calendar's zone) before the first interval.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub start: DateTime<Utc>,
    /// Every hour from `start` to the last interval's day's end (`None`: no interval in it).
    pub hours: Vec<Option<Aggregate>>,
    pub days: i64,
    pub validate_days: i64,
    /// Share of hours with a measured outdoor temperature (the rest: the typical year).
    pub outdoor_share: f64,
    pub has_heat: bool,
    pub has_water: bool,
    pub has_indoor: bool,
}

impl Prepared {
    /// Checks and lays out a history for calibration.
    pub fn new(stored: &[StoredInterval], validate_days: i64) -> Result<Self, CalibrationError> {
        let (first, last) = match (stored.first(), stored.last()) {
            (Some(f), Some(l)) => (f, l),
            _ => return Err(refused("history", "the history has no intervals")),
        };
        if !(1..=60).contains(&validate_days) {
            return Err(refused(
                "validate_days",
                format!("`validate_days` must be 1..60, got {validate_days}"),
            ));
        }
        if stored.iter().all(|s| s.row.electricity_kwh == 0.0) {
            return Err(refused(
                "electricity_kwh",
                "the meter reads 0 in every interval: there is nothing to calibrate on",
            ));
        }
        let zone = calendar::display_zone();
        let day_start = |t: DateTime<Utc>| {
            let local = t.with_timezone(&zone).date_naive();
            local
                .and_hms_opt(0, 0, 0)
                .expect("midnight")
                .and_local_timezone(zone)
                .single()
                .expect("a fixed offset")
                .with_timezone(&Utc)
        };
        let start = day_start(first.row.start);
        let end_instant = last.row.start + chrono::Duration::seconds(last.interval_s);
        let end = day_start(end_instant - chrono::Duration::seconds(1)) + chrono::Duration::days(1);
        let days = (end - start).num_days();
        if days > calendar::HOURS as i64 / 24 {
            return Err(refused(
                "history",
                format!("{days} days: a calibration takes at most a year of history"),
            ));
        }
        if days - validate_days < MIN_FIT_DAYS {
            return Err(refused(
                "history",
                format!(
                    "{days} days of history leave {} for the fit after {validate_days} validation days: at least {MIN_FIT_DAYS} are needed",
                    days - validate_days
                ),
            ));
        }
        let hourly = aggregate(stored, Some(Resolution::Hour), chrono_tz::UTC)
            .map_err(|e| refused("history", e.detail))?;
        let mut hours = vec![None; (days * 24) as usize];
        for a in &hourly {
            let h = (a.values.start - start).num_hours();
            if let Some(slot) = usize::try_from(h).ok().and_then(|h| hours.get_mut(h)) {
                *slot = Some(*a);
            }
        }
        let present: Vec<&MeterInterval> = hours.iter().flatten().map(|a| &a.values).collect();
        let outdoor_share =
            present.iter().filter(|h| h.outdoor_c.is_some()).count() as f64 / hours.len() as f64;
        Ok(Self {
            start,
            days,
            validate_days,
            outdoor_share,
            has_heat: present.iter().any(|h| h.heat_kwh.is_some()),
            has_water: present
                .iter()
                .any(|h| h.tank_c.is_some() || h.supply_c.is_some()),
            has_indoor: present.iter().any(|h| h.indoor_c.is_some()),
            hours,
        })
    }

    /// Seconds of the twin's run.
    pub fn end_s(&self) -> i64 {
        self.days * 86_400
    }

    /// The first second of the validation days.
    pub fn validation_start_s(&self) -> i64 {
        (self.days - self.validate_days) * 86_400
    }

    /// The twin's weather and where it came from. Each hour's outdoor temperature is the
    /// history's (the mean of the hours either side of its start: the history's are means over
    /// their hour), else the weather submitted for the building's location (the observation, else
    /// the forecast), else the typical year's; its irradiance is the submitted one, else the
    /// typical year's of the same month, day and hour (a meter history has none), split by Erbs
    /// with the sun over the location where only global irradiance is given.
    pub fn weather(
        &self,
        data: &Dataset,
        (location, submitted): (&WeatherLocation, &[SubmittedWeather]),
    ) -> (Arc<WeatherSeries>, WeatherUse) {
        let mean = |h: usize| {
            self.hours
                .get(h)
                .copied()
                .flatten()
                .and_then(|x| x.values.outdoor_c)
        };
        let typical = &data.weather;
        let hours = self.hours.len();
        let tz = location.tz();
        let mut used = WeatherUse {
            hours,
            ..WeatherUse::default()
        };
        let site = (location.latitude_deg, location.longitude_deg);
        let series = typical.with_given_hours(site, |h| {
            if h > hours {
                return None;
            }
            let instant = self.start + chrono::Duration::hours(h as i64);
            let reference_s = typical_seconds(instant);
            let given = submitted_hour(submitted, tz, instant).map(|(w, i)| w.given_hour(i));
            let before = h.checked_sub(1).and_then(mean);
            let measured = match (before, mean(h)) {
                (Some(a), Some(b)) => Some((a + b) / 2.0),
                (Some(a), None) | (None, Some(a)) => Some(a),
                (None, None) => None,
            };
            let counted = usize::from(h < hours);
            let temperature_c = match (measured, given) {
                (Some(t), _) => {
                    used.temperature_history += counted;
                    t
                }
                (None, Some(g)) => {
                    used.temperature_submitted += counted;
                    g.temperature_c
                }
                (None, None) => typical.temperature_c(reference_s as f64),
            };
            let hour = match given {
                Some(g) => {
                    used.irradiance_submitted += counted;
                    GivenHour { temperature_c, ..g }
                }
                None => GivenHour {
                    temperature_c,
                    ghi_w_m2: typical.ghi_w_m2(reference_s as f64 + 1800.0),
                    beam_diffuse_w_m2: None,
                },
            };
            Some((instant + chrono::Duration::minutes(30), hour))
        });
        (Arc::new(series), used)
    }
}

/// How many of the history's hours took their weather from where.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct WeatherUse {
    pub hours: usize,
    /// Outdoor temperature from the history's own column.
    pub temperature_history: usize,
    /// From the weather submitted for the location (observation, else forecast).
    pub temperature_submitted: usize,
    /// Irradiance submitted for the location (the others: the typical year's).
    pub irradiance_submitted: usize,
}

/// The calendar second with the same month, day and time of day as `instant` (UTC+1).
fn typical_seconds(instant: DateTime<Utc>) -> i64 {
    use chrono::Datelike;
    let local = instant.with_timezone(&calendar::display_zone());
    let date = chrono::NaiveDate::from_ymd_opt(2024, local.month(), local.day())
        .unwrap_or_else(|| chrono::NaiveDate::from_ymd_opt(2024, 2, 28).expect("a date"));
    let time = local.time();
    calendar::seconds_of_date(date) + i64::from(chrono::Timelike::num_seconds_from_midnight(&time))
}

/// What the twin gave per hour of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TwinHour {
    pub electricity_kwh: f64,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub supply_c: f64,
    pub heat_kwh: f64,
}

/// The thermostat a twin runs with. The house's own is the RBC's hysteresis; a fit may also run
/// on the same band as a proportional thermostat ([`heatflex_env::BandProportional`]), whose
/// heating does not jump with a cycle's phase. Every score is of the hysteresis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Thermostat {
    Hysteresis,
    BandProportional,
}

impl Thermostat {
    pub fn name(self) -> &'static str {
        match self {
            Self::Hysteresis => "hysteresis",
            Self::BandProportional => "band-proportional",
        }
    }
}

/// Runs the house's own controller (with `thermostat`) on the twin of `params` over the whole
/// history, from the first measured indoor and tank temperatures (else the parameters' initial
/// state), hour by hour.
pub fn run_twin(
    prepared: &Prepared,
    params: &HouseParams,
    (weather, data): (&Arc<WeatherSeries>, &Dataset),
    thermostat: Thermostat,
) -> anyhow::Result<Vec<TwinHour>> {
    let mut hours = vec![TwinHour::default(); prepared.hours.len()];
    let (indoor_c, tank_c) = prepared.measured_state(0, params);
    let start = StartState {
        indoor_c,
        tank_c,
        pump_on: false,
    };
    simulate(
        params,
        (weather, data),
        (0, prepared.end_s()),
        (start, thermostat),
        &mut hours,
    )?;
    Ok(hours)
}

/// A day's prognosis is made this many hours before the day (the twin sees no data after
/// then): 10 h, a day-ahead D-prognosis made at 14:00, the time the day-ahead run's tests give
/// `--day-ahead-at`.
pub const PROGNOSIS_LEAD_H: i64 = 10;
/// The twin of a day's prognosis starts this many hours before the prognosis is made, from the
/// state measured then, with the thermostat state (the circulation pump on or off) that fits the
/// measured electricity and indoor temperature of these hours better: the thermostat's state is
/// not metered, and within its band the temperatures alone do not tell it.
pub const STATE_FIT_H: i64 = 6;

/// The twin run a day at a time, as a day-ahead prognosis is made ([`PROGNOSIS_LEAD_H`],
/// [`STATE_FIT_H`]): each day of `days` from its own measured start, its 24 hours kept. Returns
/// the hours (the other days' left at zero) and the pump state each day's run started with.
pub fn run_day_by_day(
    prepared: &Prepared,
    params: &HouseParams,
    (weather, data): (&Arc<WeatherSeries>, &Dataset),
    days: std::ops::Range<i64>,
) -> anyhow::Result<(Vec<TwinHour>, Vec<bool>)> {
    let mut hours = vec![TwinHour::default(); prepared.hours.len()];
    let mut chosen = Vec::new();
    let energy_scale = fit::ENERGY_SCALE_SHARE * prepared.mean_hourly_electricity_kwh();
    // One run per candidate pump state, reused from day to day.
    let mut runs = [hours.clone(), hours.clone()];
    for day in days {
        let day_start_h = day as usize * 24;
        let first_h = day_start_h.saturating_sub((PROGNOSIS_LEAD_H + STATE_FIT_H) as usize);
        let fit_hours = first_h..day_start_h.saturating_sub(PROGNOSIS_LEAD_H as usize);
        let (indoor_c, tank_c) = prepared.measured_state(first_h, params);
        let span = ((first_h * 3600) as i64, (day + 1) * 86_400);
        let mut best: Option<(f64, usize)> = None;
        for (candidate, run) in runs.iter_mut().enumerate() {
            run.fill(TwinHour::default());
            let pump_on = candidate == 1;
            let start = StartState {
                indoor_c,
                tank_c,
                pump_on,
            };
            simulate(
                params,
                (weather, data),
                span,
                (start, Thermostat::Hysteresis),
                run,
            )?;
            let misfit: f64 = fit_hours
                .clone()
                .filter_map(|h| prepared.hours[h].map(|m| (m, run[h])))
                .map(|(m, s)| {
                    let energy =
                        (s.electricity_kwh * m.coverage - m.values.electricity_kwh) / energy_scale;
                    let indoor = m
                        .values
                        .indoor_c
                        .map_or(0.0, |v| (s.indoor_c - v) / INDOOR_SCALE_K);
                    energy * energy + indoor * indoor
                })
                .sum();
            if best.is_none_or(|b| misfit < b.0) {
                best = Some((misfit, candidate));
            }
        }
        let (_, candidate) = best.expect("two candidates");
        let day_hours = day_start_h..day_start_h + 24;
        hours[day_hours.clone()].copy_from_slice(&runs[candidate][day_hours]);
        chosen.push(candidate == 1);
    }
    Ok((hours, chosen))
}

impl Prepared {
    /// The mean measured electricity of the covered hours (kWh), at least 1 Wh.
    fn mean_hourly_electricity_kwh(&self) -> f64 {
        let (sum, n) = self
            .hours
            .iter()
            .flatten()
            .fold((0.0, 0usize), |(s, n), h| {
                (s + h.values.electricity_kwh, n + 1)
            });
        (sum / n.max(1) as f64).max(1e-3)
    }

    /// The indoor and tank temperatures measured in the first hour from `hour` that has them
    /// (within the next six), else the parameters' initial ones: the twin's start.
    fn measured_state(&self, hour: usize, params: &HouseParams) -> (f64, f64) {
        let near = || self.hours.iter().skip(hour).take(6).flatten();
        let indoor = near()
            .find_map(|h| h.values.indoor_c)
            .unwrap_or(params.initial_indoor_c);
        let tank = near()
            .find_map(|h| h.values.tank_c.or(h.values.supply_c))
            .unwrap_or(params.initial_tank_c);
        (indoor, tank)
    }
}

/// The state a run of the twin starts from: measured indoor and tank temperatures (°C) and
/// whether the thermostat has the circulation pump on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StartState {
    pub indoor_c: f64,
    pub tank_c: f64,
    pub pump_on: bool,
}

/// The trace of the house's controller (with `thermostat`) on a fresh twin of `params` over
/// `from_s..to_s`, started from `start` when given, else from the parameters' initial state
/// with the pump off.
pub(crate) fn controller_trace(
    params: &HouseParams,
    (weather, data): (&Arc<WeatherSeries>, &Dataset),
    (from_s, to_s): (i64, i64),
    (start, thermostat): (Option<StartState>, Thermostat),
) -> anyhow::Result<Vec<heatflex_env::trace::TraceRow>> {
    let mut plant = NativePlant::new(*params, Arc::clone(weather), from_s as f64)?;
    let mut rbc = Rbc::default();
    if let Some(s) = start {
        plant.set_state(s.indoor_c, s.tank_c, false);
        rbc = rbc.with_pump_on(s.pump_on);
    }
    let mut proportional = BandProportional::default();
    let controller: &mut dyn Controller = match thermostat {
        Thermostat::Hysteresis => &mut rbc,
        Thermostat::BandProportional => &mut proportional,
    };
    let period = Period::new(from_s, to_s).map_err(anyhow::Error::msg)?;
    let options = RunOptions {
        keep_trace: true,
        ..RunOptions::default()
    };
    let outcome = run(
        &mut plant,
        controller,
        &data.signals,
        params,
        period,
        options,
    )?;
    Ok(outcome.trace)
}

/// Runs the house's controller on a fresh twin over `from_s..to_s` from `start` and adds its
/// hours to `hours` (hour 0 at second 0).
fn simulate(
    params: &HouseParams,
    inputs: (&Arc<WeatherSeries>, &Dataset),
    span: (i64, i64),
    (start, thermostat): (StartState, Thermostat),
    hours: &mut [TwinHour],
) -> anyhow::Result<()> {
    let trace = controller_trace(params, inputs, span, (Some(start), thermostat))?;
    let per_hour = 3600.0 / CONTROL_STEP_S;
    for row in &trace {
        let h = (row.time_s / 3600.0) as usize;
        if let Some(t) = hours.get_mut(h) {
            t.electricity_kwh += row.hp_electric_w * CONTROL_STEP_S / 3.6e6;
            t.heat_kwh += row.heat_delivered_w * CONTROL_STEP_S / 3.6e6;
            t.indoor_c += row.indoor_c / per_hour;
            t.tank_c += row.tank_c / per_hour;
            t.supply_c += row.supply_c / per_hour;
        }
    }
    Ok(())
}

/// A running calibration's count of twin runs (its progress) and a flag that stops it.
#[derive(Debug, Default)]
pub struct Watch {
    pub runs: std::sync::atomic::AtomicUsize,
    pub cancelled: std::sync::atomic::AtomicBool,
}

impl Watch {
    /// The share done, from the runs so far against a typical fit's (never 1 before the end).
    pub fn progress(&self) -> f64 {
        let runs = self.runs.load(std::sync::atomic::Ordering::Relaxed) as f64;
        (runs / (2.0 * fit::MAX_ITERATIONS as f64 * 1.2)).min(0.95)
    }
}

/// The method's name, as the report states it.
pub const METHOD: &str = "closed-loop output-error least squares: the twin run by the house's own controller (RBC: heating curve and thermostat) over the history, residuals per 6-h block, minimised by Nelder–Mead (argmin 0.10) twice, the thermostat as the RBC's hysteresis and as a proportional thermostat on the same band; the fit that predicts the fitting days better day by day (daily electricity CV(RMSE), the twin on the hysteresis) is kept; standard errors from the Gauss–Newton covariance s²(JᵀJ)⁻¹ with a central-difference Jacobian at the optimum";

/// What a calibration job fits, as stored with it. The owner is kept so that the worker reads
/// the history of the account that asked.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct CalibrationJobSpec {
    pub calibration: CalibrationTarget,
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct CalibrationTarget {
    pub owner: String,
    pub building_id: String,
    pub from: DateTime<Utc>,
    pub to: DateTime<Utc>,
    pub validate_days: i64,
    /// The building's parameters when the calibration was asked for (the base).
    pub parameters: std::collections::BTreeMap<String, f64>,
    /// The building's weather location (its coordinates and submitted weather are read when the
    /// job runs).
    pub weather_location: String,
}

/// A parameter held at the base's value, and why.
#[derive(Debug, Clone, Serialize)]
pub struct Held {
    pub name: &'static str,
    pub value: f64,
    pub reason: String,
}

/// What the history held.
#[derive(Debug, Clone, Serialize)]
pub struct HistorySummary {
    pub from: DateTime<Utc>,
    pub to: DateTime<Utc>,
    pub days: i64,
    pub warmup_days: i64,
    pub fit_days: i64,
    pub validate_days: i64,
    pub fit_blocks: usize,
    /// Share of hours with a measured outdoor temperature.
    pub outdoor_share: f64,
    /// Where each hour's weather came from (the rest: the typical year).
    pub weather: WeatherUse,
    pub heat_meter: bool,
    pub water_temperatures: bool,
    pub indoor_temperatures: bool,
}

/// The calibrated and the base twin on the validation days, each run on from the start of the
/// history (Guideline 14's calibrated simulation: no state is reset on the way).
#[derive(Debug, Clone, Serialize)]
pub struct ValidationPair {
    pub calibrated: stats::Validation,
    /// The parameters before calibration (the base house).
    pub base: stats::Validation,
}

#[derive(Debug, Clone, Serialize)]
pub struct Optimiser {
    /// Nelder–Mead's iterations, both fits together.
    pub iterations: u64,
    /// The kept fit's cost, with the thermostat it was fitted on.
    pub cost: f64,
    pub residuals: usize,
    pub twin_runs: usize,
    /// Which of the two fits was kept, and why.
    pub selection: fit::Selection,
}

/// The report (`report.json`, and the calibration job's result).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub method: &'static str,
    pub history: HistorySummary,
    pub fitted: Vec<fit::FittedValue>,
    pub held: Vec<Held>,
    /// Correlations of the fitted parameters, in `fitted` order.
    pub correlation: Vec<Vec<f64>>,
    pub optimiser: Optimiser,
    pub validation: ValidationPair,
    /// The same twins on the validation days predicted a day at a time, each day from data up to
    /// [`PROGNOSIS_LEAD_H`] before it ([`run_day_by_day`]), as a day-ahead D-prognosis is.
    pub day_by_day: ValidationPair,
    /// The whole calibrated parameter set (what `building.toml` holds).
    pub parameters: std::collections::BTreeMap<String, f64>,
}

/// A calibration's report, its house, and its hourly series for the picture.
pub struct Outcome {
    pub report: Report,
    pub house: HouseParams,
    pub prepared: Prepared,
    pub calibrated: Vec<TwinHour>,
    pub base: Vec<TwinHour>,
}

use serde::Serialize;

/// Every parameter of a house by name.
pub fn parameter_map(p: &HouseParams) -> std::collections::BTreeMap<String, f64> {
    HouseParams::NAMES
        .iter()
        .map(|n| (n.to_string(), p.get(n).unwrap_or_default()))
        .collect()
}

/// Calibrates `base` to a history, at a weather location with the weather submitted for it (see
/// [`Prepared::weather`]); `watch` counts
/// the twin's runs (for progress) and stops the fit when cancelled. A history that cannot be
/// calibrated on is refused naming the problem.
pub fn calibrate(
    stored: &[StoredInterval],
    base: HouseParams,
    data: &Dataset,
    (validate_days, weather): (i64, (&WeatherLocation, &[SubmittedWeather])),
    watch: &Watch,
) -> Result<Outcome, CalibrationError> {
    let internal = |e: anyhow::Error| refused("twin", format!("{e:#}"));
    base.validate()
        .map_err(|e| refused(&format!("parameters.{}", e.field()), e.to_string()))?;
    let prepared = Prepared::new(stored, validate_days)?;
    let (weather, weather_use) = prepared.weather(data, weather);
    let (fitted, held) = fit::choose(&prepared);
    let problem = fit::Problem::new(
        &prepared,
        base,
        fitted.clone(),
        Arc::clone(&weather),
        (data, watch),
    );
    let fit_blocks = problem.block_count();
    if fit_blocks < MIN_FIT_BLOCKS {
        return Err(refused(
            "history",
            format!(
                "only {fit_blocks} blocks of 6 h are covered in the fitting days (at least {MIN_FIT_BLOCKS}): too many gaps"
            ),
        ));
    }
    let (optimum, selection) = fit::optimise(problem).map_err(internal)?;
    let (house, _) = fit::house_at(&base, &fitted, &optimum.x);
    let calibrated =
        run_twin(&prepared, &house, (&weather, data), Thermostat::Hysteresis).map_err(internal)?;
    let base_run =
        run_twin(&prepared, &base, (&weather, data), Thermostat::Hysteresis).map_err(internal)?;
    let validation = ValidationPair {
        calibrated: stats::validation(&prepared, &calibrated),
        base: stats::validation(&prepared, &base_run),
    };
    let validation_days = prepared.days - validate_days..prepared.days;
    let day_by_day = |house: &HouseParams| {
        run_day_by_day(&prepared, house, (&weather, data), validation_days.clone())
            .map(|(hours, _)| stats::validation(&prepared, &hours))
            .map_err(internal)
    };
    let day_by_day = ValidationPair {
        calibrated: day_by_day(&house)?,
        base: day_by_day(&base)?,
    };
    let report = Report {
        method: METHOD,
        history: HistorySummary {
            from: stored[0].row.start,
            to: stored[stored.len() - 1].row.start
                + chrono::Duration::seconds(stored[stored.len() - 1].interval_s),
            days: prepared.days,
            warmup_days: WARMUP_DAYS,
            fit_days: prepared.days - validate_days,
            validate_days,
            fit_blocks,
            outdoor_share: prepared.outdoor_share,
            weather: weather_use,
            heat_meter: prepared.has_heat,
            water_temperatures: prepared.has_water,
            indoor_temperatures: prepared.has_indoor,
        },
        fitted: optimum.values,
        held: held
            .into_iter()
            .map(|(f, reason)| Held {
                name: f.name(),
                value: fit::value_of(f, &base, &base),
                reason,
            })
            .collect(),
        correlation: optimum.correlation,
        optimiser: Optimiser {
            iterations: optimum.iterations,
            cost: optimum.cost,
            residuals: optimum.residual_count,
            twin_runs: watch.runs.load(std::sync::atomic::Ordering::Relaxed),
            selection,
        },
        validation,
        day_by_day,
        parameters: parameter_map(&house),
    };
    Ok(Outcome {
        report,
        house,
        prepared,
        calibrated,
        base: base_run,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::history::MeterInterval;
    use crate::domain::weather::{HourlyWeather, WeatherKind};

    #[test]
    fn the_history_s_temperature_comes_first_then_the_submitted_weather_then_the_typical_year() {
        let start: DateTime<Utc> = "2023-12-10T23:00:00Z".parse().unwrap();
        let stored: Vec<StoredInterval> = (0..15 * 96)
            .map(|i| StoredInterval {
                interval_s: 900,
                row: MeterInterval {
                    start: start + chrono::Duration::minutes(15 * i),
                    electricity_kwh: 0.3,
                    indoor_c: Some(21.0),
                    // No outdoor temperature on the fourth day (14 Dec, local).
                    outdoor_c: (i / 96 != 3).then_some(-2.0),
                    tank_c: None,
                    supply_c: None,
                    heat_kwh: None,
                },
            })
            .collect();
        let prepared = Prepared::new(&stored, 1).unwrap();
        let location = WeatherLocation::shipped();
        let mut ghi = vec![0.0; 24];
        ghi[12] = 300.0;
        let observed = SubmittedWeather {
            location: location.name.clone(),
            date: "2023-12-14".parse().unwrap(),
            kind: WeatherKind::Observed,
            hours: HourlyWeather {
                outdoor_c: vec![-25.0; 24],
                ghi_w_m2: ghi,
                dni_w_m2: None,
                dhi_w_m2: None,
            },
            updated_at: String::new(),
        };
        let data = Dataset::embedded().unwrap();
        let (series, used) = prepared.weather(&data, (&location, &[observed]));
        let second = |day: i64, hour: i64| ((day * 24 + hour) * 3600) as f64;
        assert_eq!(
            series.temperature_c(second(1, 6)),
            -2.0,
            "the history's own"
        );
        assert_eq!(series.temperature_c(second(3, 6)), -25.0, "the observation");
        assert_eq!(series.ghi_w_m2(second(3, 12) + 60.0), 300.0);
        assert_eq!(series.ghi_w_m2(second(3, 13) + 60.0), 0.0);
        assert_eq!(
            used.temperature_submitted, 23,
            "hours of the day the history lacks, but its first"
        );
        assert_eq!(used.irradiance_submitted, 24);
        assert_eq!(used.temperature_history, 15 * 24 - 23);
    }
}
