//! How close the perfect-foresight optimum is to optimal: the optimum of each objective under the
//! default grids and under finer ones, against the RBC at offsets −2..0, over a period.
//!
//! cargo run --release -p heatflex-env --example optimum_study -- 2024-01-08 2024-01-22

use std::sync::Arc;
use std::time::Instant;

use chrono::NaiveDate;
use heatflex_env::optimum::Axis;
use heatflex_env::{
    Controller, Kpis, MpcController, MpcSettings, Objective, OptimumController, OptimumPlan,
    OptimumSettings, Period, Rbc, RunOptions, run,
};
use heatflex_house::{Dataset, HouseParams, NativePlant};

fn season(data: &Dataset, period: Period, controller: &mut dyn Controller) -> Kpis {
    let params = HouseParams::default();
    let mut plant = NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64)
        .expect("the default house is valid");
    run(
        &mut plant,
        controller,
        &data.signals,
        &params,
        period,
        RunOptions::default(),
    )
    .expect("the run completes")
    .kpis
}

fn row(name: &str, k: &Kpis, note: &str) {
    println!(
        "| {name} | {:.2} | {:.2} | {:.3} | {:.3} | {:.3} | {:.2} | {note} |",
        k.total_electricity_kwh,
        k.total_cost_sek,
        k.indoor_mean_c,
        k.indoor_min_c,
        k.tdis_tot_kh,
        k.pele_tot_kw
    );
}

/// Every grid at half its spacing, every pump modulation, three integral levels.
fn refined() -> OptimumSettings {
    let d = OptimumSettings::default();
    let half = |a: Axis| Axis {
        lo: a.lo,
        step: a.step / 2.0,
        n: 2 * a.n - 1,
    };
    OptimumSettings {
        indoor_c: half(d.indoor_c),
        tank_c: half(d.tank_c),
        outdoor_c: half(d.outdoor_c),
        integral_levels: 3,
        pump_tenths: (0..=10).collect(),
        ..d
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let date = |i: usize, default: &str| -> NaiveDate {
        args.get(i)
            .map_or(default, String::as_str)
            .parse()
            .expect("a date YYYY-MM-DD")
    };
    let period =
        Period::from_dates(date(0, "2024-01-08"), date(1, "2024-01-22")).expect("end after start");
    let data = Dataset::embedded().expect("the embedded data load");
    println!(
        "| controller | electricity (kWh) | cost (SEK) | mean indoor (°C) | min indoor (°C) | discomfort (K·h) | peak (kW) | note |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |");
    for offset in [-2, -1, 0] {
        let k = season(&data, period, &mut Rbc::with_band(20.0, 22.0, offset));
        row(&format!("rbc {offset:+}"), &k, "");
    }
    let params = HouseParams::default();
    for objective in [Objective::Cost, Objective::Energy] {
        let started = Instant::now();
        let mut mpc = MpcController::new(
            objective,
            MpcSettings::default(),
            params,
            Arc::clone(&data.weather),
            Arc::clone(&data.signals),
            period.start_s,
        )
        .expect("the MPC builds");
        let k = season(&data, period, &mut mpc);
        let name = mpc.name().to_owned();
        row(
            &name,
            &k,
            &format!("{:.0} s", started.elapsed().as_secs_f64()),
        );
    }
    if std::env::var_os("MPC_ONLY").is_some() {
        return;
    }
    for (grid, settings) in [
        ("default", OptimumSettings::default()),
        ("refined", refined()),
    ] {
        for objective in [Objective::Energy, Objective::Cost] {
            let started = Instant::now();
            let plan = OptimumPlan::solve(
                objective,
                settings.clone(),
                params,
                Arc::clone(&data.weather),
                &data.signals,
                period,
            )
            .expect("the optimum solves");
            let expected = plan.expected_from_start(params.initial_indoor_c, params.initial_tank_c);
            let k = season(&data, period, &mut OptimumController::new(Arc::new(plan)));
            row(
                objective.controller_name(),
                &k,
                &format!(
                    "{grid} grids; its own value at the start {expected:.2}; {:.0} s",
                    started.elapsed().as_secs_f64()
                ),
            );
        }
    }
}
