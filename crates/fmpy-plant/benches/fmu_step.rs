//! Per co-simulation step cost of the FMU plant (FMPy via pyo3) against the native plant, in the
//! same run: one 60 s step with inputs set and all outputs read. Prints the ratio of medians.

#[path = "../tests/common/mod.rs"]
mod common;

use std::path::Path;
use std::sync::Arc;

use criterion::Criterion;
use heatflex_fmpy_plant::{FmuOptions, FmuPlant};
use heatflex_house::{Dataset, HouseParams, NativePlant, Plant, PlantInput};

const INPUT: PlantInput = PlantInput {
    hp_set_c: 45.0,
    pump_modulation: 0.6,
};
/// Restart before the weather calendar ends (each plant is reset after this many steps).
const MAX_STEPS: usize = 300_000;

fn bench(c: &mut Criterion) {
    let data = Dataset::embedded().unwrap();
    let params = HouseParams::default();
    let fmu = common::heatflex_fmu();
    let mut group = c.benchmark_group("plant_step_60s");
    let mut native = NativePlant::new(params, Arc::clone(&data.weather), 0.0).unwrap();
    let mut steps = 0;
    group.bench_function("native", |b| {
        b.iter(|| {
            steps += 1;
            if steps % MAX_STEPS == 0 {
                native = NativePlant::new(params, Arc::clone(&data.weather), 0.0).unwrap();
            }
            std::hint::black_box(native.step(INPUT, 60.0).unwrap())
        })
    });
    let mut plant = FmuPlant::open(&fmu, &FmuOptions::heatflex(params), 0.0).unwrap();
    let mut steps = 0;
    group.bench_function("fmu_fmpy_pyo3", |b| {
        b.iter(|| {
            steps += 1;
            if steps % MAX_STEPS == 0 {
                plant = FmuPlant::open(&fmu, &FmuOptions::heatflex(params), 0.0).unwrap();
            }
            std::hint::black_box(plant.step(INPUT, 60.0).unwrap())
        })
    });
    group.finish();
}

fn median_ns(criterion_dir: &Path, name: &str) -> Option<f64> {
    let path = criterion_dir
        .join("plant_step_60s")
        .join(name)
        .join("new/estimates.json");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    json["median"]["point_estimate"].as_f64()
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
    let dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target"))
        .join("criterion");
    if let (Some(native), Some(fmu)) = (median_ns(&dir, "native"), median_ns(&dir, "fmu_fmpy_pyo3"))
    {
        println!(
            "median per 60 s step: native {:.2} µs, FMU via FMPy {:.2} µs, ratio {:.1}x (overhead {:.2} µs)",
            native / 1000.0,
            fmu / 1000.0,
            fmu / native,
            (fmu - native) / 1000.0
        );
    }
}
