//! `heatflex simulate --plant fmu:…` as a process: the same KPIs as the native plant, and a
//! one-line error for each way an FMU plant can fail.

#[path = "../crates/fmpy-plant/tests/common/mod.rs"]
mod common;

use std::process::{Command, Output};

fn heatflex(args: &[&str], envs: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_heatflex"));
    cmd.args(args);
    for (k, v) in envs {
        cmd.env(k, v);
    }
    cmd.output().expect("the heatflex binary runs")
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

/// Rounds to four significant figures.
fn sig4(v: f64) -> f64 {
    if v == 0.0 {
        return 0.0;
    }
    let scale = 10f64.powi(3 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

#[test]
fn jan_mar_on_the_fmu_prints_the_native_kpis() {
    let fmu = common::heatflex_fmu();
    let plant = format!("fmu:{}", fmu.display());
    let season = [
        "simulate",
        "--controller",
        "rbc",
        "--start",
        "2024-01-01",
        "--end",
        "2024-04-01",
        "--json",
    ];
    let native = kpis(&heatflex(&season, &[]));
    let mut args = season.to_vec();
    args.extend(["--plant", &plant]);
    let out = heatflex(&args, &[]);
    let on_fmu = kpis(&out);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(report["plant"].as_str().unwrap().starts_with("fmu:"));
    let keys: Vec<&String> = native.as_object().unwrap().keys().collect();
    assert!(keys.len() > 20);
    for key in keys {
        let (a, b) = (native[key].as_f64().unwrap(), on_fmu[key].as_f64().unwrap());
        assert_eq!(sig4(a), sig4(b), "kpis.{key}: native {a}, FMU {b}");
    }
}

fn assert_one_line_failure(out: &Output, words: &[&str]) {
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    for w in words {
        assert!(err.contains(w), "`{err}` should mention `{w}`");
    }
}

#[test]
fn fmu_plant_errors_are_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let week = ["simulate", "--start", "2024-01-08", "--end", "2024-01-09"];
    let run = |extra: &[&str], envs: &[(&str, &str)]| {
        let mut args = week.to_vec();
        args.extend_from_slice(extra);
        heatflex(&args, envs)
    };

    let missing = dir.path().join("missing.fmu");
    let plant = format!("fmu:{}", missing.display());
    assert_one_line_failure(
        &run(&["--plant", &plant], &[]),
        &["missing.fmu", "no such file"],
    );

    let map = dir.path().join("map.toml");
    std::fs::write(
        &map,
        r#"
[inputs]
hp_set = { name = "hpSet", unit = "degC" }
pump_modulation = { name = "loaCirPumMod", unit = "1" }
[outputs]
indoor_c = { name = "TRoom", unit = "degC" }
tank_c = { name = "tankTemperature", unit = "degC" }
outdoor_c = { name = "outdoorTemperature", unit = "degC" }
hp_electric_w = { name = "heatPumpElectricPower", unit = "W" }
"#,
    )
    .unwrap();
    let plant = format!("fmu:{}", common::heatflex_fmu().display());
    let map_arg = map.display().to_string();
    assert_one_line_failure(
        &run(&["--plant", &plant, "--fmu-map", &map_arg], &[]),
        &["map.toml", "`TRoom`", "indoor_c"],
    );
    assert_one_line_failure(
        &run(&["--fmu-map", &map_arg], &[]),
        &["--fmu-map needs --plant fmu:PATH"],
    );
    assert_one_line_failure(
        &run(&["--plant", "modelica"], &[]),
        &["`native` or `fmu:PATH`"],
    );

    // A virtual environment without FMPy.
    let venv = dir.path().join("empty-venv");
    std::fs::create_dir_all(venv.join("lib")).unwrap();
    std::fs::write(venv.join("pyvenv.cfg"), "home = /nonexistent\n").unwrap();
    let venv_arg = venv.display().to_string();
    assert_one_line_failure(
        &run(&["--plant", &plant], &[("HEATFLEX_VENV", &venv_arg)]),
        &["FMPy could not be loaded", "empty-venv", "pip install fmpy"],
    );
}
