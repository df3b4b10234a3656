//! Policies through the command line: every shipped policy runs; a smoke run of the real
//! training pipeline (train → export) produces policies the Rust runtime loads and serves.

mod common;

use std::path::Path;
use std::process::{Command, Output};

use common::root;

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
    let dir = tempfile::tempdir().unwrap();
    let out_dir = common::smoke_train_and_export(dir.path());
    for stage in ["comfort-s1", "economy", "environment-flex"] {
        let log =
            std::fs::read_to_string(dir.path().join("run").join(stage).join("log.csv")).unwrap();
        assert!(
            log.lines().count() >= 2,
            "{stage}: a CSV row per simulation"
        );
    }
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

    // Longer training: the complete smoke `economy` goes on to two simulations from its
    // checkpoint, and a plain resume afterwards keeps that length (nothing more to do).
    let run = dir.path().join("run");
    let train = |extra: &[&str]| {
        Command::new(common::venv_python())
            .arg(root().join("training/train.py"))
            .args(["--smoke", "--only", "economy", "--out"])
            .arg(&run)
            .args(extra)
            .output()
            .unwrap()
    };
    let state = || -> serde_json::Value {
        let text = std::fs::read_to_string(run.join("economy/state.json")).unwrap();
        serde_json::from_str(&text).unwrap()
    };
    assert_eq!(state()["sims_done"], 1);
    let longer = train(&["--simulations", "2"]);
    assert!(longer.status.success(), "{longer:?}");
    let s = state();
    assert_eq!(
        (s["sims_done"].as_i64(), s["complete"].as_bool()),
        (Some(2), Some(true))
    );
    assert_eq!(s["extended"][0]["from"], 1);
    assert_eq!(s["extended"][0]["to"], 2);
    let log = std::fs::read_to_string(run.join("economy/log.csv")).unwrap();
    assert_eq!(
        log.lines().count(),
        3,
        "a header and a row per simulation: {log}"
    );
    let again = train(&[]);
    let stdout = String::from_utf8_lossy(&again.stdout);
    assert!(
        again.status.success() && stdout.contains("complete"),
        "{stdout}"
    );
    assert_eq!(state()["sims_done"], 2);
}

/// How much better than the optimum a controller may do in the optimum's own objective: the
/// optimum is an approximate dynamic programme, and docs/controllers.md ("The optimum") states
/// this bound from its measured grid refinement.
const OPTIMUM_BOUND: f64 = 0.01;

#[test]
fn no_shipped_controller_beats_the_optimum_in_its_objective_beyond_the_bound() {
    let days = ["--start", "2024-01-08", "--end", "2024-01-10", "--json"];
    let run = |name: &str| {
        let mut args = vec!["simulate", "--controller", name];
        args.extend_from_slice(&days);
        kpis(&heatflex(&args))
    };
    let energy = run("optimum-energy");
    let cost = run("optimum-cost");
    for optimum in [&energy, &cost] {
        assert!(optimum["tdis_tot_kh"].as_f64().unwrap() < 1e-3, "{optimum}");
    }
    let value = |k: &serde_json::Value, key: &str| k[key].as_f64().unwrap();
    let shipped = ["rbc", "mpc", "mpc-energy"]
        .into_iter()
        .map(str::to_owned)
        .chain(shipped_names(&root().join("policies")));
    for name in shipped {
        let k = run(&name);
        assert!(
            value(&k, "total_electricity_kwh")
                >= value(&energy, "total_electricity_kwh") * (1.0 - OPTIMUM_BOUND),
            "{name} uses {} kWh, the optimum {}",
            value(&k, "total_electricity_kwh"),
            value(&energy, "total_electricity_kwh")
        );
        assert!(
            value(&k, "total_cost_sek") >= value(&cost, "total_cost_sek") * (1.0 - OPTIMUM_BOUND),
            "{name} costs {} SEK, the optimum {}",
            value(&k, "total_cost_sek"),
            value(&cost, "total_cost_sek")
        );
    }
    // The optima and the MPCs are for single houses: a portfolio refuses them with the reason.
    let dir = tempfile::tempdir().unwrap();
    let buildings = dir.path().join("buildings.toml");
    std::fs::write(&buildings, "[[building]]\nname = \"a\"\n").unwrap();
    for solved in ["optimum-cost", "mpc-energy"] {
        let out = heatflex(&[
            "evaluate",
            "--buildings",
            buildings.to_str().unwrap(),
            "--controllers",
            &format!("rbc,{solved}"),
            "--start",
            "2024-01-08",
            "--end",
            "2024-01-09",
            "--out",
            dir.path().join("out").to_str().unwrap(),
        ]);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(solved) && err.contains("without --buildings"),
            "{err}"
        );
    }
}
