//! Many buildings over one season: for each controller, every building's season is run in step
//! with the others, the controller choosing all their actions in one call per control step (one
//! ONNX Runtime call for all buildings of a policy), the buildings split over the cores (one batch,
//! and one session, per core).

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use chrono::NaiveDate;
use heatflex_env::kpi::percentile;
use heatflex_env::{Kpis, Period, RunOptions, RunState, run_together};
use heatflex_house::{Dataset, HouseParams, NativePlant};
use serde::{Deserialize, Serialize};

use crate::controllers::Controllers;
use crate::evaluation::KPI_ROWS;

/// What a portfolio evaluation runs.
#[derive(Debug, Clone)]
pub struct PortfolioSpec {
    /// The houses, each with its name.
    pub buildings: Vec<(String, HouseParams)>,
    pub controllers: Vec<String>,
    pub start: NaiveDate,
    /// The day after the last one.
    pub end: NaiveDate,
    /// Threads the buildings are split over (at least 1).
    pub threads: usize,
}

impl PortfolioSpec {
    /// Control steps of all the runs together (the unit of [`evaluate_portfolio`]'s progress).
    pub fn total_steps(&self) -> anyhow::Result<u64> {
        let period = Period::from_dates(self.start, self.end)?;
        Ok(period.control_steps() as u64 * (self.buildings.len() * self.controllers.len()) as u64)
    }
}

/// A portfolio evaluation as a job stores it (`POST /v1/evaluations` with `building_ids`): each
/// house with the id of its building, read when the job was made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PortfolioJobSpec {
    pub buildings: Vec<PortfolioHouse>,
    pub policies: Vec<String>,
    pub start: NaiveDate,
    pub end: NaiveDate,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PortfolioHouse {
    pub building_id: String,
    pub params: HouseParams,
}

impl PortfolioJobSpec {
    /// What [`evaluate_portfolio`] runs, on `threads` threads; rows are named by building id.
    pub fn run_spec(&self, threads: usize) -> PortfolioSpec {
        PortfolioSpec {
            buildings: self
                .buildings
                .iter()
                .map(|h| (h.building_id.clone(), h.params))
                .collect(),
            controllers: self.policies.clone(),
            start: self.start,
            end: self.end,
            threads,
        }
    }
}

/// One building's season under one controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PortfolioRow {
    pub building: String,
    pub controller: String,
    pub kpis: Kpis,
}

/// How far a portfolio evaluation is, and whether it is to stop.
#[derive(Debug, Default)]
pub struct PortfolioProgress {
    /// Control steps taken (of [`PortfolioSpec::total_steps`]).
    pub done: AtomicU64,
    /// Set to stop the runs at their next control step (the evaluation then fails as stopped).
    pub stop: AtomicBool,
}

impl PortfolioProgress {
    /// The fraction done, 0..1.
    pub fn fraction(&self, total_steps: u64) -> f64 {
        self.done.load(Ordering::Relaxed) as f64 / total_steps.max(1) as f64
    }
}

/// Runs every controller on every building over the season; rows by building, then controller
/// in the spec's order.
pub fn evaluate_portfolio(
    data: &Dataset,
    controllers: &Controllers,
    spec: &PortfolioSpec,
    progress: &PortfolioProgress,
) -> anyhow::Result<Vec<PortfolioRow>> {
    let period = Period::from_dates(spec.start, spec.end)?;
    let threads = spec.threads.clamp(1, spec.buildings.len().max(1));
    let chunk = spec.buildings.len().div_ceil(threads).max(1);
    let chunks: Vec<&[(String, HouseParams)]> = spec.buildings.chunks(chunk).collect();
    // kpis[controller][building]
    let mut kpis: Vec<Vec<Kpis>> = Vec::with_capacity(spec.controllers.len());
    for name in &spec.controllers {
        let parts: Vec<anyhow::Result<Vec<Kpis>>> = std::thread::scope(|scope| {
            let handles: Vec<_> = chunks
                .iter()
                .map(|houses| {
                    scope.spawn(move || {
                        season_together(data, controllers, name, houses, period, progress)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|_| Err(anyhow::anyhow!("a portfolio thread panicked")))
                })
                .collect()
        });
        let mut all = Vec::with_capacity(spec.buildings.len());
        for part in parts {
            all.extend(part?);
        }
        kpis.push(all);
    }
    let mut rows = Vec::with_capacity(spec.buildings.len() * spec.controllers.len());
    for (b, (building, _)) in spec.buildings.iter().enumerate() {
        for (c, controller) in spec.controllers.iter().enumerate() {
            rows.push(PortfolioRow {
                building: building.clone(),
                controller: controller.clone(),
                kpis: kpis[c][b],
            });
        }
    }
    Ok(rows)
}

/// [`evaluate_portfolio`] on a thread of its own, telling `watch` the fraction done every `every`
/// until it ends; `watch` answering [`ControlFlow::Break`] stops the runs at their next control
/// step (the evaluation then fails as stopped). The command line draws a progress bar with it, a
/// job records its progress and stops when cancelled.
pub fn evaluate_portfolio_watched(
    data: &Dataset,
    controllers: &Controllers,
    spec: &PortfolioSpec,
    every: std::time::Duration,
    mut watch: impl FnMut(f64) -> ControlFlow<()>,
) -> anyhow::Result<Vec<PortfolioRow>> {
    let total = spec.total_steps()?;
    let progress = PortfolioProgress::default();
    std::thread::scope(|scope| {
        let work = scope.spawn(|| evaluate_portfolio(data, controllers, spec, &progress));
        while !work.is_finished() {
            if watch(progress.fraction(total)).is_break() {
                progress.stop.store(true, Ordering::Relaxed);
            }
            std::thread::sleep(every);
        }
        work.join()
            .unwrap_or_else(|_| Err(anyhow::anyhow!("a portfolio thread panicked")))
    })
}

/// The season of each house under `controller`, all in step.
fn season_together(
    data: &Dataset,
    controllers: &Controllers,
    controller: &str,
    houses: &[(String, HouseParams)],
    period: Period,
    progress: &PortfolioProgress,
) -> anyhow::Result<Vec<Kpis>> {
    let options = || RunOptions {
        mode: controllers.mode_of(controller),
        ..RunOptions::default()
    };
    let mut runs = houses
        .iter()
        .map(|(_, params)| {
            let plant =
                NativePlant::new(*params, Arc::clone(&data.weather), period.start_s as f64)?;
            Ok(RunState::start(
                plant,
                &data.signals,
                params,
                period,
                options(),
            )?)
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut batch = controllers.batch(controller, runs.len())?;
    let n = runs.len() as u64;
    run_together(&mut runs, batch.as_mut(), |_| {
        progress.done.fetch_add(n, Ordering::Relaxed);
        if progress.stop.load(Ordering::Relaxed) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    Ok(runs.into_iter().map(|r| r.outcome().kpis).collect())
}

/// The rows as CSV: building, controller, then the KPIs of the evaluation's KPI table.
pub fn portfolio_csv(rows: &[PortfolioRow]) -> String {
    let mut out = String::from("building,controller");
    for (name, unit, _) in KPI_ROWS.iter() {
        out.push_str(&format!(",{name} ({unit})"));
    }
    out.push('\n');
    for row in rows {
        out.push_str(&format!("{},{}", csv_field(&row.building), row.controller));
        for (_, _, get) in KPI_ROWS.iter() {
            out.push_str(&format!(",{:.6}", get(&row.kpis)));
        }
        out.push('\n');
    }
    out
}

/// The KPIs summarised per controller over the portfolio's buildings.
const SUMMARY_ROWS: [crate::evaluation::KpiRow; 6] = [
    ("avg_setpoint_deviation_k", "K", |k| {
        k.avg_setpoint_deviation_k
    }),
    ("avg_abs_setpoint_deviation_k", "K", |k| {
        k.avg_abs_setpoint_deviation_k
    }),
    ("total_cost_sek", "SEK", |k| k.total_cost_sek),
    ("total_electricity_kwh", "kWh", |k| k.total_electricity_kwh),
    ("co2_kg", "kg", |k| k.co2_kg),
    ("seasonal_cop", "–", |k| k.seasonal_cop),
];

/// The report of a portfolio evaluation: per controller, the spread of each KPI over the
/// buildings (10th percentile, median, 90th percentile, mean) and the portfolio's totals.
pub fn portfolio_markdown(
    rows: &[PortfolioRow],
    controllers: &[String],
    start: NaiveDate,
    end: NaiveDate,
    generated_by: &str,
) -> String {
    use std::fmt::Write as _;
    let buildings = rows.len() / controllers.len().max(1);
    let mut s = format!(
        "# Portfolio evaluation {start} .. {end}\n\nGenerated by `{generated_by}`. {buildings} buildings \
         × {} controllers, native plant, without requests; every building's season is in \
         `kpis.csv`.\n",
        controllers.len()
    );
    for controller in controllers {
        let mine: Vec<&Kpis> = rows
            .iter()
            .filter(|r| &r.controller == controller)
            .map(|r| &r.kpis)
            .collect();
        let _ = write!(
            s,
            "\n## `{controller}`\n\n| KPI | unit | p10 | median | p90 | mean |\n| --- | --- | ---: | ---: | ---: | ---: |\n"
        );
        for (name, unit, get) in SUMMARY_ROWS {
            let mut values: Vec<f64> = mine.iter().map(|k| get(k)).collect();
            values.sort_by(f64::total_cmp);
            let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
            let _ = writeln!(
                s,
                "| {name} | {unit} | {:.3} | {:.3} | {:.3} | {mean:.3} |",
                percentile(&values, 0.1),
                percentile(&values, 0.5),
                percentile(&values, 0.9)
            );
        }
        let total = |get: fn(&Kpis) -> f64| mine.iter().map(|k| get(k)).sum::<f64>();
        let _ = writeln!(
            s,
            "\nPortfolio total: {:.1} kWh, {:.1} SEK, {:.1} kg CO₂.",
            total(|k| k.total_electricity_kwh),
            total(|k| k.total_cost_sek),
            total(|k| k.co2_kg)
        );
    }
    s
}

/// A CSV field, quoted when it holds a comma, quote or line break.
fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use heatflex_env::run;

    /// Run together in a batch, each building's season is the season it has alone.
    #[test]
    fn a_building_in_the_portfolio_has_the_season_it_has_alone() {
        let data = Dataset::embedded().unwrap();
        let controllers = Controllers::discover(None).unwrap();
        let mut small = HouseParams::default();
        small.set("tank_volume_m3", 0.2).unwrap();
        let spec = PortfolioSpec {
            buildings: vec![
                ("study".into(), HouseParams::default()),
                ("small tank".into(), small),
                ("study, again".into(), HouseParams::default()),
            ],
            controllers: vec!["rbc".into(), "comfort".into()],
            start: "2024-01-10".parse().unwrap(),
            end: "2024-01-13".parse().unwrap(),
            threads: 2,
        };
        let progress = PortfolioProgress::default();
        let rows = evaluate_portfolio(&data, &controllers, &spec, &progress).unwrap();
        assert_eq!(
            progress.done.load(Ordering::Relaxed),
            spec.total_steps().unwrap()
        );
        assert_eq!(progress.fraction(spec.total_steps().unwrap()), 1.0);
        assert_eq!(rows.len(), 6);
        let period = Period::from_dates(spec.start, spec.end).unwrap();
        for row in &rows {
            let params = spec
                .buildings
                .iter()
                .find(|b| b.0 == row.building)
                .unwrap()
                .1;
            let mut plant =
                NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
            let mut alone = controllers.build(&row.controller).unwrap();
            let options = RunOptions {
                mode: controllers.mode_of(&row.controller),
                ..RunOptions::default()
            };
            let outcome = run(
                &mut plant,
                alone.as_mut(),
                &data.signals,
                &params,
                period,
                options,
            )
            .unwrap();
            assert_eq!(
                row.kpis, outcome.kpis,
                "{} under {}",
                row.building, row.controller
            );
        }
        assert_ne!(rows[0].kpis, rows[2].kpis, "another house, another season");
        assert_eq!(
            rows[0].kpis, rows[4].kpis,
            "the same house, the same season"
        );
        let csv = portfolio_csv(&rows);
        assert_eq!(csv.lines().count(), 7);
        assert!(csv.contains("\"study, again\",comfort,"), "{csv}");
    }
}
