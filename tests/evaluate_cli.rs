//! `heatflex evaluate`: its KPI table is the `simulate` command's for the same period, with and
//! without requests; it writes the report, the tables and the results.

mod common;

use std::process::Command;

fn heatflex(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null)
}

#[test]
fn a_week_evaluation_matches_simulate() {
    let policies = common::smoke_policies();
    let p = policies.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("eval");
    let week = ["--start", "2024-01-08", "--end", "2024-01-15"];
    let mut args = vec![
        "evaluate",
        "--policies",
        p,
        "--controllers",
        "rbc,economy-flex",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(week);
    heatflex(&args);
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let by_name = |n: &str| {
        results["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["policy"] == n)
            .unwrap()
            .clone()
    };
    let mut sim = vec!["simulate", "--policies", p, "--json", "--controller", "rbc"];
    sim.extend(week);
    assert_eq!(by_name("rbc")["kpis"], heatflex(&sim)["kpis"]);
    let mut sim = vec![
        "simulate",
        "--policies",
        p,
        "--json",
        "--controller",
        "economy-flex",
        "--flex-schedule",
        "study",
    ];
    sim.extend(week);
    let report = heatflex(&sim);
    let flex = by_name("economy-flex");
    assert_eq!(flex["kpis_with_requests"], report["kpis"]);
    assert_eq!(flex["kpis"], report["baseline_kpis"]);
    assert_eq!(flex["days"].as_array().unwrap().len(), 7);
    assert_eq!(flex["regressions"]["cost_sek"]["n"], 7);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| avg_setpoint_deviation_k | K |"), "{md}");
    let csv = std::fs::read_to_string(out.join("kpis.csv")).unwrap();
    assert!(
        csv.starts_with("kpi,unit,rbc,economy-flex,economy-flex (requests)\n"),
        "{csv}"
    );
    let days = std::fs::read_to_string(out.join("days.csv")).unwrap();
    assert_eq!(days.lines().count(), 8);
}
