//! `scripts/evaluate.sh` end to end on a short period: it starts its own server on a free
//! loopback port, runs the evaluation through the API and downloads everything.

mod common;

use std::process::Command;

#[test]
fn evaluate_script_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let out = Command::new(common::root().join("scripts/evaluate.sh"))
        .env("HEATFLEX_BIN", env!("CARGO_BIN_EXE_heatflex"))
        .env("HEATFLEX_POLICIES", common::shipped_policies())
        .env("PERIOD_START", "2024-01-08")
        .env("PERIOD_END", "2024-01-11")
        .env("POLICIES", "rbc,economy-flex")
        .env("OUT", &out_dir)
        .env_remove("BASE_URL")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(
        table.starts_with("| KPI | unit | `rbc` | `economy-flex` |"),
        "{table}"
    );
    assert!(table.contains("| total_cost_sek | SEK |"));
    for file in [
        "report.md",
        "kpis.csv",
        "days.csv",
        "results.json",
        "regression.svg",
        "regression.png",
        "day.svg",
        "indoor-distribution.png",
    ] {
        let meta = std::fs::metadata(out_dir.join(file)).unwrap();
        assert!(meta.len() > 100, "{file}");
    }
    // A call that fails makes the script fail: no server at this address.
    let out = Command::new(common::root().join("scripts/evaluate.sh"))
        .arg("http://127.0.0.1:9")
        .env("OUT", dir.path().join("never"))
        .output()
        .unwrap();
    assert!(!out.status.success());
}
