//! Policy inference through ONNX Runtime: one row (one control step, through the preallocated
//! tensors and, as the baseline, through tensors made per run), a batch of 1,024 rows, and
//! a Jan–Mar season of the native plant driven by the policy end to end (26,208 control steps).
//! The floor: one row through a graph that returns its input (`identity.onnx`, made by
//! `identity_onnx.py`), in a session built as the policies' are, with the same preallocated
//! input and output: what one `Run` costs in ONNX Runtime itself, whatever the network.

use std::path::Path;
use std::sync::Arc;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use heatflex_env::{Period, RunOptions, run};
use heatflex_house::{Dataset, HouseParams, NativePlant};
use heatflex_policy::Manifest;

fn bench(c: &mut Criterion) {
    let manifest =
        Manifest::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies")).unwrap();
    let name = manifest.policies[0].name.clone();
    let mut policy = manifest.open(&name).unwrap();
    let data = Dataset::embedded().unwrap();
    // Real observations: those of an RBC week.
    let rows: Vec<[f32; 28]> = (0..1024)
        .map(|i| {
            let mut o = heatflex_env::Observation {
                temp_indoor: 20.0 + (i % 20) as f64 * 0.1,
                temp_tank: 35.0 + (i % 10) as f64,
                temp_outdoor: -5.0 + (i % 15) as f64,
                ..heatflex_env::Observation::default()
            };
            o.mode = 1.0;
            o.to_array()
        })
        .collect();
    let mut group = c.benchmark_group("policy_inference");
    // A control step as the season runs it (preallocated tensors) and, as its baseline, the same
    // row through the batch path, which makes its tensors for each run.
    let mut next = rows.iter().cycle();
    group.bench_function("one_row_preallocated", |b| {
        b.iter(|| std::hint::black_box(policy.action(next.next().unwrap()).unwrap()))
    });
    group.bench_function("one_row_tensors_per_run", |b| {
        b.iter(|| {
            let row = std::slice::from_ref(next.next().unwrap());
            std::hint::black_box(policy.actions(row).unwrap())
        })
    });
    group.bench_function("batch_1024", |b| {
        b.iter(|| std::hint::black_box(policy.actions(&rows).unwrap()))
    });
    let (mut floor, mut input, options) = identity_session();
    group.bench_function("one_row_identity_graph_floor", |b| {
        b.iter(|| {
            input
                .extract_tensor_mut()
                .1
                .copy_from_slice(next.next().unwrap());
            let outputs = floor
                .run_with_options(ort::inputs!["observation" => &input], &options)
                .unwrap();
            std::hint::black_box(outputs["out"].try_extract_tensor::<f32>().unwrap().1[0])
        })
    });
    group.finish();

    let params = HouseParams::default();
    let period =
        Period::from_dates("2024-01-01".parse().unwrap(), "2024-04-01".parse().unwrap()).unwrap();
    let mut season = c.benchmark_group("policy_season");
    season.sample_size(10);
    season.bench_function("jan_mar_onnx_native_plant", |b| {
        b.iter_batched(
            || {
                (
                    NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64)
                        .unwrap(),
                    manifest.open(&name).unwrap(),
                )
            },
            |(mut plant, mut controller)| {
                run(
                    &mut plant,
                    &mut controller,
                    &data.signals,
                    &params,
                    period,
                    RunOptions::default(),
                )
                .unwrap()
                .kpis
            },
            BatchSize::PerIteration,
        )
    });
    season.finish();
}

/// The identity graph in a session built like a policy's (level-3 optimisation, one intra-op
/// thread), with a preallocated [1, 28] input and output.
fn identity_session() -> (
    ort::session::Session,
    ort::value::Tensor<f32>,
    ort::session::RunOptions<ort::session::HasSelectedOutputs>,
) {
    use ort::session::builder::GraphOptimizationLevel;
    use ort::session::{OutputSelector, RunOptions, Session};
    let env = heatflex_policy::runtime::environment().unwrap();
    let session = Session::builder(env)
        .unwrap()
        .with_optimization_level(GraphOptimizationLevel::Level3)
        .unwrap()
        .with_intra_threads(1)
        .unwrap()
        .commit_from_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/identity.onnx"))
        .unwrap();
    let allocator = ort::memory::Allocator::default();
    let options = RunOptions::new().unwrap().with_outputs(
        OutputSelector::no_default().with("out").preallocate(
            "out",
            ort::value::Tensor::<f32>::new(&allocator, [1usize, 28]).unwrap(),
        ),
    );
    let input = ort::value::Tensor::<f32>::new(&allocator, [1usize, 28]).unwrap();
    (session, input, options)
}

criterion_group!(benches, bench);
criterion_main!(benches);
