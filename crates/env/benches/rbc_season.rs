//! A Jan–Mar RBC season on the native plant (91 days of 2024 = 131,040 co-simulation steps of
//! 60 s, 26,208 control steps), end to end: plant, observations, controller and KPIs.

use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use heatflex_env::{Period, Rbc, RunOptions, run};
use heatflex_house::{Dataset, HouseParams, NativePlant, Plant, PlantInput};

fn season(c: &mut Criterion) {
    let data = Dataset::embedded().unwrap();
    let params = HouseParams::default();
    let period =
        Period::from_dates("2024-01-01".parse().unwrap(), "2024-04-01".parse().unwrap()).unwrap();
    let mut group = c.benchmark_group("rbc_season");
    group.sample_size(20);
    group.bench_function("jan_mar_native", |b| {
        b.iter(|| {
            let mut plant =
                NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
            let out = run(
                &mut plant,
                &mut Rbc::default(),
                &data.signals,
                &params,
                period,
                RunOptions::default(),
            )
            .unwrap();
            std::hint::black_box(out.kpis)
        })
    });
    group.finish();

    let mut plant = NativePlant::new(params, Arc::clone(&data.weather), 0.0).unwrap();
    let input = PlantInput {
        hp_set_c: 45.0,
        pump_modulation: 0.6,
    };
    c.bench_function("native_plant_step_60s", |b| {
        b.iter(|| {
            if plant.time_s() > 8000.0 * 3600.0 {
                plant = NativePlant::new(params, Arc::clone(&data.weather), 0.0).unwrap();
            }
            std::hint::black_box(plant.step(input, 60.0).unwrap())
        })
    });
}

criterion_group!(benches, season);
criterion_main!(benches);
