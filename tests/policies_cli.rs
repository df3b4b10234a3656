//! Policies through the command line: every shipped policy runs; a smoke run of the real
//! training pipeline (train → export) produces policies the Rust runtime loads and serves.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn heatflex(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(args)
        .output()
        .expect("the heatflex binary runs")
}

fn kpis(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    report["kpis"].clone()
}

fn shipped_names(policies: &Path) -> Vec<String> {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(policies.join("manifest.json")).unwrap())
            .unwrap();
    m["policies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_owned())
        .collect()
}

#[test]
fn every_shipped_policy_simulates() {
    let policies = root().join("policies");
    for name in shipped_names(&policies) {
        let out = heatflex(&[
            "simulate",
            "--controller",
            &name,
            "--start",
            "2024-01-08",
            "--end",
            "2024-01-09",
            "--json",
        ]);
        let k = kpis(&out);
        assert!(
            k["total_electricity_kwh"].as_f64().unwrap() >= 0.0,
            "{name}"
        );
    }
    let out = heatflex(&["simulate", "--controller", "nonexistent-policy"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown controller") && err.contains("rbc"),
        "{err}"
    );
}

#[test]
fn smoke_training_exports_policies_that_serve() {
    let python = heatflex_venv_python();
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    let out_dir = dir.path().join("policies");
    let status = Command::new(&python)
        .arg(root().join("training/train.py"))
        .args(["--smoke", "--jobs", "2", "--out"])
        .arg(&run)
        .status()
        .unwrap();
    assert!(status.success(), "smoke training");
    for stage in ["comfort-s1", "economy", "environment-flex"] {
        let log = std::fs::read_to_string(run.join(stage).join("log.csv")).unwrap();
        assert!(
            log.lines().count() >= 2,
            "{stage}: a CSV row per simulation"
        );
    }
    let status = Command::new(&python)
        .arg(root().join("training/export.py"))
        .arg("--run")
        .arg(&run)
        .arg("--out")
        .arg(&out_dir)
        .args(["--command", "python training/train.py --smoke"])
        .status()
        .unwrap();
    assert!(status.success(), "export");
    let names = shipped_names(&out_dir);
    assert_eq!(
        names,
        [
            "comfort",
            "economy",
            "environment",
            "comfort-flex",
            "economy-flex",
            "environment-flex"
        ]
    );
    let policies = out_dir.to_str().unwrap();
    let out = heatflex(&[
        "simulate",
        "--policies",
        policies,
        "--controller",
        "economy-flex",
        "--flex-schedule",
        "study",
        "--start",
        "2024-01-08",
        "--end",
        "2024-01-10",
        "--json",
    ]);
    let k = kpis(&out);
    let rate = k["flex_response_rate"]
        .as_f64()
        .expect("flex_response_rate in kpis");
    assert!((0.0..=1.0).contains(&rate));
    assert!(k["flex_activated_kwh"].as_f64().unwrap() >= 0.0);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        report["baseline_kpis"]["total_electricity_kwh"]
            .as_f64()
            .is_some()
    );
}

fn heatflex_venv_python() -> PathBuf {
    let mut dir = root();
    loop {
        let candidate = dir.join(".venv/bin/python");
        if candidate.is_file() {
            return candidate;
        }
        assert!(dir.pop(), "no .venv: run ./scripts/setup.sh");
    }
}
