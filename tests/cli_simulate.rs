//! The `heatflex simulate` command, run as a process.

use std::process::Command;

fn heatflex(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(args)
        .output()
        .expect("the heatflex binary runs")
}

#[test]
fn json_report_has_the_kpis() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("trace.csv");
    let report = week(&["--trace", trace.to_str().unwrap()]);
    let kpis = report["kpis"].as_object().expect("a kpis object");
    // The house is reported with the run: the study's transmission-only envelope by default.
    assert_eq!(report["house"]["transmission_w_per_k"], 113.0);
    assert_eq!(report["house"]["air_change_rate_per_h"], 0.0);
    for key in [
        "avg_setpoint_deviation_k",
        "avg_abs_setpoint_deviation_k",
        "central_range_90_k",
        "total_cost_sek",
        "effective_rate_sek_per_kwh",
        "total_electricity_kwh",
        "co2_kg",
        "effective_co2_g_per_kwh",
        "tdis_tot_kh",
        "pele_tot_kw",
    ] {
        let v = kpis.get(key).and_then(|v| v.as_f64());
        assert!(v.is_some_and(f64::is_finite), "kpis.{key} = {v:?}");
    }
    assert!(kpis["total_electricity_kwh"].as_f64().unwrap() > 50.0);
    let rate = kpis["effective_rate_sek_per_kwh"].as_f64().unwrap();
    let ratio =
        kpis["total_cost_sek"].as_f64().unwrap() / kpis["total_electricity_kwh"].as_f64().unwrap();
    assert!((rate - ratio).abs() < 1e-9);
    assert_eq!(report["control_steps"], 7 * 288);

    let csv = std::fs::read_to_string(&trace).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    for col in [
        "time",
        "indoor_c",
        "tank_c",
        "supply_c",
        "hp_set_c",
        "pump_modulation",
        "hp_electric_w",
        "heat_delivered_w",
        "outdoor_c",
        "ghi_w_m2",
        "price_sek_per_kwh",
        "co2_g_per_kwh",
    ] {
        assert!(header.split(',').any(|c| c == col), "trace column {col}");
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 7 * 288);
    assert!(
        rows[0].starts_with("2024-01-08T00:00:00+01:00,"),
        "{}",
        rows[0]
    );
    // The trace's electricity adds up to the KPI.
    let kwh: f64 = rows
        .iter()
        .map(|r| r.split(',').nth(6).unwrap().parse::<f64>().unwrap() * 300.0 / 3.6e6)
        .sum();
    assert!(
        (kwh - kpis["total_electricity_kwh"].as_f64().unwrap()).abs() < 0.01,
        "{kwh}"
    );
}

#[test]
fn table_is_printed_without_json() {
    let out = heatflex(&["simulate", "--start", "2024-02-01", "--end", "2024-02-02"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("average setpoint deviation"), "{text}");
    assert!(text.contains("SEK"), "{text}");
}

fn assert_one_line_failure(args: &[&str], words: &str) {
    let out = heatflex(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = String::from_utf8(out.stderr).unwrap();
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(err.contains(words), "`{err}` should mention `{words}`");
    assert!(out.stdout.is_empty());
}

#[test]
fn bad_arguments_fail_with_one_line() {
    assert_one_line_failure(
        &["simulate", "--controller", "pid"],
        "unknown controller `pid`",
    );
    assert_one_line_failure(
        &["simulate", "--start", "2024-03-01", "--end", "2024-02-01"],
        "is not after start",
    );
    assert_one_line_failure(
        &["simulate", "--start", "2023-12-01", "--end", "2024-01-05"],
        "outside the data",
    );
    assert_one_line_failure(
        &["simulate", "--start", "2024-12-01", "--end", "2025-02-01"],
        "outside the data",
    );
    assert_one_line_failure(&["simulate", "--start", "yesterday"], "--start");
    assert_one_line_failure(
        &["simulate", "--data-dir", "/nonexistent-heatflex"],
        "cannot read",
    );
}

/// `heatflex simulate` over a January week with extra arguments; its JSON report.
fn week(extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "simulate",
        "--controller",
        "rbc",
        "--start",
        "2024-01-08",
        "--end",
        "2024-01-15",
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = heatflex(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_users_house_from_a_file_or_flags_simulates_and_a_bad_parameter_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let toml = dir.path().join("house.toml");
    std::fs::write(
        &toml,
        "# my house\ntank_volume_m3 = 0.5\ntransmission_w_per_k = 150\n",
    )
    .unwrap();
    // The answer of GET /v1/buildings/{id} as a file: its `parameters` are read.
    let json = dir.path().join("building.json");
    std::fs::write(
        &json,
        r#"{"id": "b-1", "name": "Villa", "parameters": {"tank_volume_m3": 0.5, "transmission_w_per_k": 150}}"#,
    )
    .unwrap();
    let (toml, json) = (toml.to_str().unwrap(), json.to_str().unwrap());

    let default = week(&[]);
    let from_toml = week(&["--building", toml]);
    assert_eq!(from_toml["house"]["tank_volume_m3"], 0.5);
    assert_eq!(from_toml["house"]["transmission_w_per_k"], 150.0);
    assert_ne!(
        from_toml["kpis"], default["kpis"],
        "the house changed the run"
    );
    assert_eq!(week(&["--building", json])["kpis"], from_toml["kpis"]);
    let from_flags = week(&[
        "--param",
        "tank_volume_m3=0.5",
        "--param",
        "transmission_w_per_k=150",
    ]);
    assert_eq!(from_flags["kpis"], from_toml["kpis"]);
    // A flag overrides the file.
    let both = week(&["--building", toml, "--param", "tank_volume_m3=1.0"]);
    assert_eq!(both["house"]["tank_volume_m3"], 1.0);
    assert_eq!(both["house"]["transmission_w_per_k"], 150.0);

    let bad_file = dir.path().join("bad.toml");
    std::fs::write(&bad_file, "tank_volume_m3 = \"big\"\n").unwrap();
    let bad_file = bad_file.to_str().unwrap();
    for (command, args, named) in [
        (
            "simulate",
            vec!["--param", "tank_volume=0.5"],
            "tank_volume",
        ),
        (
            "simulate",
            vec!["--param", "tank_volume_m3=50"],
            "tank_volume_m3",
        ),
        (
            "simulate",
            vec!["--param", "tank_volume_m3=lots"],
            "tank_volume_m3",
        ),
        ("simulate", vec!["--param", "tank_volume_m3"], "NAME=VALUE"),
        ("simulate", vec!["--building", bad_file], "tank_volume_m3"),
        (
            "evaluate",
            vec!["--param", "floor_area_m2=1"],
            "floor_area_m2",
        ),
    ] {
        let mut all = vec![command];
        all.extend(args);
        let out = heatflex(&all);
        assert!(!out.status.success(), "{all:?} succeeded");
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert_eq!(stderr.trim().lines().count(), 1, "{all:?}: {stderr}");
        assert!(stderr.contains(named), "{all:?}: {stderr}");
    }
}
