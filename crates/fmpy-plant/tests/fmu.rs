//! heatflex's house FMU through FMPy: FMPy's own validation and simulation, parity with the
//! native plant, a foreign-names FMU through a variable map, and every error case.

mod common;

use std::sync::Arc;

use heatflex_env::{Period, Rbc, RunOptions, RunOutcome, run};
use heatflex_fmpy_plant::{FmuError, FmuOptions, FmuPlant, VariableMap, python_env};
use heatflex_house::{Dataset, HouseParams, NativePlant, Plant, PlantInput};
use pyo3::prelude::*;

fn week() -> Period {
    Period::from_dates("2024-01-08".parse().unwrap(), "2024-01-15".parse().unwrap()).unwrap()
}

fn rbc_week(plant: &mut dyn Plant, data: &Dataset) -> RunOutcome {
    let params = HouseParams::default();
    run(
        plant,
        &mut Rbc::default(),
        &data.signals,
        &params,
        week(),
        RunOptions {
            keep_trace: true,
            ..RunOptions::default()
        },
    )
    .unwrap()
}

#[test]
fn fmpy_validates_and_simulates_the_fmu() {
    let fmu = common::heatflex_fmu();
    Python::attach(|py| {
        python_env::prepare(py).unwrap();
        let validation = py.import("fmpy.validation").unwrap();
        let problems: Vec<String> = validation
            .call_method1("validate_fmu", (fmu.to_str().unwrap(),))
            .unwrap()
            .extract()
            .unwrap();
        assert!(problems.is_empty(), "validate_fmu: {problems:?}");
        // Validation never loads the binary: simulate a day too.
        let fmpy = py.import("fmpy").unwrap();
        let kwargs = pyo3::types::PyDict::new(py);
        kwargs.set_item("start_time", 8.0 * 86400.0).unwrap();
        kwargs.set_item("stop_time", 9.0 * 86400.0).unwrap();
        kwargs.set_item("output_interval", 60.0).unwrap();
        kwargs
            .set_item(
                "start_values",
                [("loaCirPumMod", 1.0), ("hpSet", 45.0)]
                    .into_iter()
                    .collect::<std::collections::HashMap<_, _>>(),
            )
            .unwrap();
        let result = fmpy
            .call_method("simulate_fmu", (fmu.to_str().unwrap(),), Some(&kwargs))
            .unwrap();
        let rows: usize = result.len().unwrap();
        assert_eq!(rows, 1441);
        let last = result.get_item(rows - 1).unwrap();
        let indoor: f64 = last
            .get_item("indoorTemperature")
            .unwrap()
            .extract()
            .unwrap();
        let energy: f64 = last.get_item("electricEnergy").unwrap().extract().unwrap();
        assert!((15.0..30.0).contains(&indoor), "indoor {indoor}");
        assert!(energy > 0.0, "the heat pump ran: {energy} J");
    });
}

#[test]
fn a_week_on_the_fmu_equals_the_native_run() {
    let data = Dataset::embedded().unwrap();
    let params = HouseParams::default();
    let start = week().start_s as f64;
    let mut native = NativePlant::new(params, Arc::clone(&data.weather), start).unwrap();
    let mut fmu = FmuPlant::open(
        &common::heatflex_fmu(),
        &FmuOptions::heatflex(params),
        start,
    )
    .unwrap();
    let a = rbc_week(&mut native, &data);
    let b = rbc_week(&mut fmu, &data);
    assert_eq!(a.trace.len(), b.trace.len());
    for (x, y) in a.trace.iter().zip(&b.trace) {
        assert!((x.indoor_c - y.indoor_c).abs() < 1e-6, "{x:?} vs {y:?}");
        assert!((x.tank_c - y.tank_c).abs() < 1e-6, "{x:?} vs {y:?}");
    }
    let rel = |p: f64, q: f64| (p - q).abs() / p.abs().max(1e-12);
    assert!(rel(a.kpis.total_electricity_kwh, b.kpis.total_electricity_kwh) < 1e-6);
    assert!(rel(a.kpis.heat_delivered_kwh, b.kpis.heat_delivered_kwh) < 1e-6);
    let (m_native, m_fmu) = (native.measurements(), fmu.measurements());
    assert!(rel(m_native.hp_electric_energy_j, m_fmu.hp_electric_energy_j) < 1e-6);
    assert!(a.kpis.total_electricity_kwh > 100.0);
}

const FOREIGN: [(&str, &str); 6] = [
    ("hpSet", "TSupSet"),
    ("loaCirPumMod", "yPum"),
    ("indoorTemperature", "TZone"),
    ("tankTemperature", "TTank"),
    ("outdoorTemperature", "weaBus.TDryBul"),
    ("electricEnergy", "EHeaPum"),
];

const FOREIGN_MAP: &str = r#"
[inputs]
hp_set = { name = "TSupSet", unit = "degC" }
pump_modulation = { name = "yPum", unit = "1" }

[outputs]
indoor_c = { name = "TZone", unit = "degC" }
tank_c = { name = "TTank", unit = "degC" }
outdoor_c = { name = "weaBus.TDryBul", unit = "degC" }
hp_electric_energy_j = { name = "EHeaPum", unit = "J" }
load_heat_w = { name = "loadHeat", unit = "W" }
"#;

#[test]
fn a_foreign_names_fmu_runs_identically_through_a_map() {
    let dir = tempfile::tempdir().unwrap();
    let foreign = common::variant(dir.path(), "foreign.fmu", |xml| {
        common::rename(xml, &FOREIGN)
    });
    let data = Dataset::embedded().unwrap();
    let params = HouseParams::default();
    let start = week().start_s as f64;
    let options = FmuOptions {
        map: VariableMap::parse(FOREIGN_MAP, "foreign.toml").unwrap(),
        map_source: "foreign.toml".into(),
        house_params: None,
    };
    let mut renamed = FmuPlant::open(&foreign, &options, start).unwrap();
    let mut own = FmuPlant::open(
        &common::heatflex_fmu(),
        &FmuOptions::heatflex(params),
        start,
    )
    .unwrap();
    let a = rbc_week(&mut own, &data);
    let b = rbc_week(&mut renamed, &data);
    for (x, y) in a.trace.iter().zip(&b.trace) {
        assert!((x.indoor_c - y.indoor_c).abs() < 1e-9, "{x:?} vs {y:?}");
        assert!(
            (x.hp_electric_w - y.hp_electric_w).abs() < 1e-6,
            "{x:?} vs {y:?}"
        );
    }
    assert!((a.kpis.total_cost_sek - b.kpis.total_cost_sek).abs() < 1e-9);
    // The original names are gone from the renamed FMU: the built-in map no longer fits.
    let err = FmuPlant::open(&foreign, &FmuOptions::heatflex(params), start)
        .err()
        .unwrap();
    assert!(matches!(err, FmuError::UnknownVariable { .. }), "{err}");
}

fn open_err(path: &std::path::Path, options: &FmuOptions) -> String {
    match FmuPlant::open(path, options, 0.0) {
        Ok(_) => panic!("{} should not open", path.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn each_error_names_the_file_and_variable() {
    let dir = tempfile::tempdir().unwrap();
    let own = FmuOptions::heatflex(HouseParams::default());

    let missing = dir.path().join("nothing.fmu");
    let e = open_err(&missing, &own);
    assert!(
        e.contains("nothing.fmu") && e.contains("no such file"),
        "{e}"
    );

    let corrupt = dir.path().join("corrupt.fmu");
    std::fs::write(&corrupt, b"this is not a zip archive").unwrap();
    let e = open_err(&corrupt, &own);
    assert!(
        e.contains("corrupt.fmu") && e.contains("not a readable FMU"),
        "{e}"
    );

    let me_only = common::variant(dir.path(), "me.fmu", |xml| {
        let start = xml.find("<CoSimulation").unwrap();
        let end = xml[start..].find("/>").unwrap() + start + 2;
        format!(
            "{}<ModelExchange modelIdentifier=\"heatflex_house_fmu\"/>{}",
            &xml[..start],
            &xml[end..]
        )
    });
    let e = open_err(&me_only, &own);
    assert!(
        e.contains("me.fmu") && e.contains("no co-simulation interface"),
        "{e}"
    );

    let bad_map = r#"
[inputs]
hp_set = { name = "hpSet", unit = "degC" }
pump_modulation = { name = "pumpSpeed", unit = "1" }
[outputs]
indoor_c = { name = "indoorTemperature", unit = "degC" }
tank_c = { name = "tankTemperature", unit = "degC" }
outdoor_c = { name = "outdoorTemperature", unit = "degC" }
hp_electric_w = { name = "heatPumpElectricPower", unit = "W" }
"#;
    let options = FmuOptions {
        map: VariableMap::parse(bad_map, "bad.toml").unwrap(),
        map_source: "bad.toml".into(),
        house_params: None,
    };
    let e = open_err(&common::heatflex_fmu(), &options);
    assert!(
        e.contains("bad.toml") && e.contains("`pumpSpeed`") && e.contains("pump_modulation"),
        "{e}"
    );

    // An output mapped with a unit the FMU does not declare.
    let wrong_unit = bad_map.replace("pumpSpeed", "loaCirPumMod").replace(
        "name = \"tankTemperature\", unit = \"degC\"",
        "name = \"tankTemperature\", unit = \"K\"",
    );
    let options = FmuOptions {
        map: VariableMap::parse(&wrong_unit, "unit.toml").unwrap(),
        map_source: "unit.toml".into(),
        house_params: None,
    };
    let e = open_err(&common::heatflex_fmu(), &options);
    assert!(
        e.contains("`tankTemperature`") && e.contains("declared unit"),
        "{e}"
    );
}

#[test]
fn an_fmu_failing_mid_run_is_an_error_not_a_panic() {
    let params = HouseParams::default();
    // Start two days before the end of the weather calendar and step past it.
    let start = (heatflex_house::calendar::SECONDS - 2 * 86_400) as f64;
    let mut plant = FmuPlant::open(
        &common::heatflex_fmu(),
        &FmuOptions::heatflex(params),
        start,
    )
    .unwrap();
    let input = PlantInput {
        hp_set_c: 45.0,
        pump_modulation: 1.0,
    };
    let mut error = None;
    for _ in 0..(3 * 1440) {
        match plant.step(input, 60.0) {
            Ok(_) => {}
            Err(e) => {
                error = Some(e.to_string());
                break;
            }
        }
    }
    let e = error.expect("the FMU refuses to step past its weather");
    assert!(e.contains("heatflex_house") && e.contains("doStep"), "{e}");
    assert!(
        e.contains("beyond the weather calendar"),
        "the FMU's own log is quoted: {e}"
    );
    assert!(
        plant.step(input, 60.0).is_err(),
        "a failed FMU stays failed"
    );
}
