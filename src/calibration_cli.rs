//! `heatflex calibrate` and `heatflex synthetic-house`: the calibration on the command line, and
//! the synthetic houses it is tested on.

use std::path::PathBuf;

use anyhow::Context;

use crate::calibration::{self, report, synthetic};
use crate::domain::history::{MeterBatch, StoredInterval, read_csv};

#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The meter history: CSV as `POST /v1/buildings/{id}/history` takes it (`time`,
    /// `electricity_kwh`, optional `indoor_c`, `outdoor_c`, `tank_c`, `supply_c`, `heat_kwh`).
    #[arg(long, value_name = "FILE.csv")]
    history: PathBuf,
    /// The house before calibration (what is known of it: tank, heat pump, radiators); default
    /// the study's house.
    #[arg(long, value_name = "BASE.toml")]
    building: Option<PathBuf>,
    /// The last days of the history, scored and not fitted.
    #[arg(long, default_value_t = 7)]
    validate_days: i64,
    /// Folder for report.json, report.md, fit.svg, fit.png, series.csv and building.toml.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct SyntheticArgs {
    /// Which house (its parameters and noise are drawn from the seed).
    #[arg(long)]
    seed: u64,
    /// Days of history.
    #[arg(long, default_value_t = 28)]
    days: i64,
    /// The history's first midnight (UTC+01:00).
    #[arg(long, default_value = "2023-12-11")]
    start: chrono::NaiveDate,
    /// Folder for history.csv, truth.toml (the house's own parameters) and base.toml (what an
    /// aggregator knows of it).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
}

/// Reads and checks a history file as the API checks an upload.
fn read_history(path: &PathBuf) -> anyhow::Result<Vec<StoredInterval>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let at = |e: crate::domain::history::HistoryError| {
        anyhow::anyhow!("--history {}: {}: {}", path.display(), e.field(), e.detail)
    };
    let batch =
        MeterBatch::parse(read_csv(&bytes).map_err(at)?, None, chrono::Utc::now()).map_err(at)?;
    let interval_s = batch.interval_s();
    Ok(batch
        .rows()
        .iter()
        .map(|row| StoredInterval {
            interval_s,
            row: *row,
        })
        .collect())
}

pub fn calibrate(args: CalibrateArgs) -> anyhow::Result<()> {
    let stored = read_history(&args.history)?;
    let base = crate::house_file::house_params(args.building.as_deref(), &[])?;
    let data = heatflex_house::Dataset::embedded()?;
    let watch = calibration::Watch::default();
    let started = std::time::Instant::now();
    let location = crate::domain::weather::WeatherLocation::shipped();
    let outcome = calibration::calibrate(
        &stored,
        base,
        &data,
        (args.validate_days, (&location, &[])),
        &watch,
    )
    .map_err(|e| anyhow::anyhow!("cannot calibrate ({}): {}", e.field, e.detail))?;
    report::write(&outcome, &args.out)?;
    let v = &outcome.report.validation;
    println!(
        "calibrated in {:.1} s ({} twin runs): daily CV(RMSE) {:.1} % (base {:.1} %), daily NMBE {:.1} % (base {:.1} %); report in {}",
        started.elapsed().as_secs_f64(),
        outcome.report.optimiser.twin_runs,
        v.calibrated.daily_cv_rmse_pct,
        v.base.daily_cv_rmse_pct,
        v.calibrated.daily_nmbe_pct,
        v.base.daily_nmbe_pct,
        args.out.display()
    );
    Ok(())
}

pub fn synthetic_house(args: SyntheticArgs) -> anyhow::Result<()> {
    let house = synthetic::House::new(args.seed);
    let data = heatflex_house::Dataset::embedded()?;
    let start = args
        .start
        .and_hms_opt(0, 0, 0)
        .expect("midnight")
        .and_local_timezone(heatflex_house::calendar::display_zone())
        .single()
        .expect("a fixed offset")
        .with_timezone(&chrono::Utc);
    let rows = house.history(&data, start, args.days)?;
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(args.out.join("history.csv"), synthetic::to_csv(&rows))?;
    let toml = |p: &heatflex_house::HouseParams| {
        calibration::parameter_map(p)
            .iter()
            .map(|(k, v)| format!("{k} = {v:?}\n"))
            .collect::<String>()
    };
    std::fs::write(args.out.join("truth.toml"), toml(&house.truth))?;
    std::fs::write(args.out.join("base.toml"), toml(&house.base))?;
    println!(
        "house {}: {} intervals, heat meter {}, tank sensor {}, indoor bias {:+.2} K; files in {}",
        args.seed,
        rows.len(),
        house.heat_meter,
        house.tank_sensor,
        house.indoor_bias_k,
        args.out.display()
    );
    Ok(())
}
