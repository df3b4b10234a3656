//! The shipped policies through ONNX Runtime: refusal of a wrong spec hash, shape or checksum;
//! train/serve parity with the Stable-Baselines3 model on recorded observations.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use heatflex_env::observation::OBSERVATION_NAMES;
use heatflex_env::spec::PolicySpec;
use heatflex_env::{BuildingEnv, Controller, EnvConfig, Mode, Period};
use heatflex_house::{Dataset, HouseParams, NativePlant};
use heatflex_policy::{Manifest, OnnxPolicy, PolicyError};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn manifest() -> Manifest {
    Manifest::load(&root().join("policies")).expect("the shipped manifest loads")
}

fn python() -> PathBuf {
    heatflex_venv::find_venv()
        .expect("the project's .venv (./scripts/setup.sh)")
        .join("bin/python")
}

#[test]
fn shipped_manifest_matches_the_environment() {
    let m = manifest();
    assert_eq!(m.spec_hash, PolicySpec::current().hash());
    assert!(!m.policies.is_empty());
    for p in &m.policies {
        assert_eq!(p.observations, OBSERVATION_NAMES, "{}", p.name);
        assert_eq!(p.action_nvec, vec![7, 11]);
        assert_eq!(p.spec_hash, m.spec_hash);
        for key in ["training", "selection_kpis", "source_checkpoint"] {
            assert!(p.provenance.contains_key(key), "{}: no {key}", p.name);
        }
        let training = &p.provenance["training"];
        for key in [
            "command",
            "seed",
            "data_files",
            "library_versions",
            "training_time_s",
            "curriculum",
        ] {
            assert!(!training[key].is_null(), "{}: training.{key}", p.name);
        }
        // Every shipped policy loads and acts.
        let mut policy = m.open(&p.name).unwrap();
        let action = policy.act(&heatflex_env::Observation::default()).unwrap();
        assert!(action.offset_index() < 7 && action.pump_index() < 11);
    }
}

#[test]
fn wrong_spec_hash_shape_or_checksum_is_refused() {
    let m = manifest();
    let good = m.dir.join(&m.policies[0].file);
    let dir = tempfile::tempdir().unwrap();
    let status = Command::new(python())
        .arg(root().join("crates/policy/tests/fixtures/make_bad_policies.py"))
        .arg(&good)
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(status.success());
    let err = OnnxPolicy::load("bad-hash", &dir.path().join("wrong_hash.onnx")).unwrap_err();
    assert!(matches!(err, PolicyError::SpecMismatch { .. }), "{err}");
    assert!(err.to_string().contains("refusing"), "{err}");
    let err = OnnxPolicy::load("bad-shape", &dir.path().join("wrong_shape.onnx")).unwrap_err();
    assert!(
        err.to_string().contains("bad-shape") && err.to_string().contains("28"),
        "{err}"
    );

    // A manifest whose checksum does not match its file, and one with another spec hash.
    let mut tampered = m.clone();
    tampered.policies[0].sha256 = "0".repeat(64);
    let err = tampered.open(&m.policies[0].name).unwrap_err();
    assert!(matches!(err, PolicyError::Checksum { .. }), "{err}");
    let mut other = m.clone();
    other.policies[0].spec_hash = "f".repeat(64);
    let err = other.open(&m.policies[0].name).unwrap_err();
    assert!(matches!(err, PolicyError::SpecMismatch { .. }), "{err}");
    assert!(matches!(
        m.open("no-such-policy"),
        Err(PolicyError::Unknown { .. })
    ));
}

/// Actions of the SB3 model (deterministic) equal the Rust ort actions on 1,440 observations
/// recorded from the Rust environment driven by the same policy (Jan 1–5).
/// The observations of the study's house driven by `policy` in its `mode` from `start` to `end`
/// (exclusive), and the actions it took (offset index, pump index).
fn drive(
    policy: &mut OnnxPolicy,
    mode: &str,
    start: &str,
    end: &str,
) -> (Vec<[f32; 28]>, Vec<(i64, i64)>) {
    let data = Dataset::embedded().unwrap();
    let period = Period::from_dates(start.parse().unwrap(), end.parse().unwrap()).unwrap();
    let plant = NativePlant::new(
        HouseParams::default(),
        Arc::clone(&data.weather),
        period.start_s as f64,
    )
    .unwrap();
    let mut env = BuildingEnv::on_plant(
        EnvConfig::new(Mode::parse(mode).unwrap(), period),
        Arc::clone(&data.signals),
        plant,
    )
    .unwrap();
    let mut obs = env.reset(None).unwrap();
    let (mut observations, mut actions) = (Vec::new(), Vec::new());
    loop {
        let a = policy.act(&obs).unwrap();
        observations.push(obs.to_array());
        actions.push((a.offset_index() as i64, a.pump_index() as i64));
        let step = env.step(a).unwrap();
        obs = step.observation;
        if step.done {
            return (observations, actions);
        }
    }
}

#[test]
fn serving_actions_equal_the_sb3_model() {
    let m = manifest();
    let entry = &m.policies[0];
    let checkpoint = root().join(entry.provenance["source_checkpoint"].as_str().unwrap());
    assert!(checkpoint.is_file(), "{} is shipped", checkpoint.display());
    let mut policy = m.open(&entry.name).unwrap();

    let (recorded, served) = drive(&mut policy, &entry.mode, "2024-01-01", "2024-01-06");
    assert!(recorded.len() >= 1000);
    // The batch path (tensors per run) gives the single-step path's actions (preallocated ones).
    assert_eq!(policy.actions(&recorded).unwrap(), served);
    let dir = tempfile::tempdir().unwrap();
    let obs_path = dir.path().join("observations.json");
    let rows: Vec<Vec<f32>> = recorded.iter().map(|r| r.to_vec()).collect();
    std::fs::write(&obs_path, serde_json::to_string(&rows).unwrap()).unwrap();
    let out = Command::new(python())
        .arg(root().join("training/sb3_actions.py"))
        .arg(&checkpoint)
        .arg(&obs_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sb3: Vec<(i64, i64)> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(sb3.len(), served.len());
    let differing: Vec<usize> = (0..sb3.len()).filter(|&i| sb3[i] != served[i]).collect();
    assert!(
        differing.is_empty(),
        "{} of {} actions differ, first at {:?}",
        differing.len(),
        sb3.len(),
        differing.first()
    );
    // The recorded run is not trivial: the policy used more than one action.
    let distinct: std::collections::HashSet<_> = served.iter().collect();
    assert!(distinct.len() > 1, "one action only: {distinct:?}");
}

/// The session runs the graph's dense layers only, normalising the observations and taking each
/// head's argmax itself: the logits equal the whole graph's to the bit and the actions its own
/// `action` output, for every shipped policy, on the
/// observations of a week the policy drives and on the same rows with the room, tank and outdoor
/// temperatures moved (so that many actions and near-ties come up).
#[test]
fn served_actions_equal_the_whole_graphs_action_output() {
    use ort::session::Session;
    let m = manifest();
    for entry in &m.policies {
        let mut policy = m.open(&entry.name).unwrap();
        let (mut rows, _) = drive(&mut policy, &entry.mode, "2024-01-08", "2024-01-15");
        let recorded = rows.len();
        for i in 0..recorded {
            let mut row = rows[i];
            row[0] += ((i % 9) as f32 - 4.0) * 0.25;
            row[1] += ((i % 13) as f32 - 6.0) * 1.5;
            row[2] += ((i % 7) as f32 - 3.0) * 2.0;
            rows.push(row);
        }
        let env = heatflex_policy::runtime::environment().unwrap();
        let mut whole = Session::builder(env)
            .unwrap()
            .commit_from_file(m.dir.join(&entry.file))
            .unwrap();
        let input = ort::value::TensorRef::from_array_view(([rows.len(), 28], rows.as_flattened()))
            .unwrap();
        let outputs = whole.run(ort::inputs!["observation" => input]).unwrap();
        let (_, action) = outputs["action"].try_extract_tensor::<i64>().unwrap();
        let expected: Vec<(i64, i64)> = action.chunks_exact(2).map(|c| (c[0], c[1])).collect();
        let served = policy.actions(&rows).unwrap();
        assert_eq!(served, expected, "{}", entry.name);
        // The logits too, to the bit: the normalisation taken out of the graph computes what its
        // Sub and Div computed.
        let (_, whole_logits) = outputs["logits"].try_extract_tensor::<f32>().unwrap();
        let served_logits = policy.logits(&rows).unwrap();
        assert_eq!(served_logits.len(), whole_logits.len());
        let differing = served_logits
            .iter()
            .zip(whole_logits)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        assert_eq!(
            differing, 0,
            "{}: logits differ from the whole graph's",
            entry.name
        );
        for (row, want) in rows.iter().zip(&expected).step_by(97) {
            assert_eq!(policy.action(row).unwrap(), *want, "{}", entry.name);
        }
        let distinct: std::collections::HashSet<_> = expected.iter().collect();
        assert!(distinct.len() > 3, "{}: {distinct:?}", entry.name);
    }
}
