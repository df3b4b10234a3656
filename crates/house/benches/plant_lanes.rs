//! Many plants over one January day (1,440 steps of 60 s each): stepped one by one with
//! `Plant::step`, and together with `Plant::step_each`, which runs their sub-steps side by side
//! in lanes (a portfolio's way). Both do the same work to the bit; the ratio of the two is what
//! the lanes buy.

use std::sync::Arc;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use heatflex_house::{Dataset, HouseParams, NativePlant, Plant, PlantInput};

const PLANTS: usize = 40;
const STEPS: u32 = 1440;

fn input(step: u32, plant: usize) -> PlantInput {
    PlantInput {
        hp_set_c: 36.0 + f64::from((step / 5 + plant as u32) % 9),
        pump_modulation: [1.0, 0.6, 0.3][((step / 5) % 3) as usize],
    }
}

fn bench(c: &mut Criterion) {
    let data = Dataset::embedded().unwrap();
    let plants = || -> Vec<NativePlant> {
        (0..PLANTS)
            .map(|i| {
                let p = HouseParams {
                    transmission_w_per_k: 90.0 + 50.0 * ((i * 7) % 11) as f64 / 10.0,
                    tank_volume_m3: 0.5 + 0.5 * ((i * 3) % 5) as f64 / 4.0,
                    ..HouseParams::default()
                };
                NativePlant::new(p, Arc::clone(&data.weather), 14.0 * 86_400.0).unwrap()
            })
            .collect()
    };
    let mut group = c.benchmark_group("plant_lanes");
    group.sample_size(20);
    group.bench_function("40_plants_one_day_one_by_one", |b| {
        b.iter_batched(
            plants,
            |mut plants| {
                for step in 0..STEPS {
                    for (k, plant) in plants.iter_mut().enumerate() {
                        std::hint::black_box(plant.step(input(step, k), 60.0).unwrap());
                    }
                }
                plants
            },
            BatchSize::PerIteration,
        )
    });
    group.bench_function("40_plants_one_day_side_by_side", |b| {
        b.iter_batched(
            plants,
            |mut plants| {
                let mut out = Vec::with_capacity(PLANTS);
                for step in 0..STEPS {
                    let inputs: Vec<PlantInput> = (0..PLANTS).map(|k| input(step, k)).collect();
                    let mut refs: Vec<&mut NativePlant> = plants.iter_mut().collect();
                    out.clear();
                    NativePlant::step_each(&mut refs, &inputs, 60.0, 1, &mut out).unwrap();
                    std::hint::black_box(&out);
                }
                plants
            },
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
