//! Calibration of a twin to a meter history: the project's synthetic houses recovered and
//! validated (library), the command line with bad histories refused and nothing written, and the
//! API job over real HTTP: queued, run, its report and files, applied once as a new parameter
//! version while the D-prognoses already made stay as they were.

mod common;

use std::process::Command;
use std::time::Duration;

use common::{TestApp, spawn_app};
use heatflex::calibration::{self, synthetic};
use heatflex::service::ServiceSettings;
use reqwest::StatusCode;
use serde_json::{Value, json};

const POINT: &str = "ean.871685900012636543";

/// The synthetic histories' first midnight (UTC+1): four weeks end before the test clock's now.
fn start() -> chrono::DateTime<chrono::Utc> {
    "2023-12-10T23:00:00Z".parse().unwrap()
}

#[test]
fn synthetic_houses_are_recovered_and_beat_the_base_twin_on_the_validation_days() {
    let data = heatflex_house::Dataset::embedded().unwrap();
    let outcomes: Vec<_> = std::thread::scope(|scope| {
        let handles: Vec<_> = (1..=6u64)
            .map(|seed| {
                let data = &data;
                scope.spawn(move || {
                    let house = synthetic::House::new(seed);
                    let history = house.history(data, start(), 28).unwrap();
                    let watch = calibration::Watch::default();
                    let outcome = calibration::calibrate(
                        &history,
                        house.base,
                        data,
                        (
                            7,
                            (&heatflex::domain::weather::WeatherLocation::shipped(), &[]),
                        ),
                        &watch,
                    )
                    .unwrap();
                    (house, outcome.report)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let kept: std::collections::HashSet<_> = outcomes
        .iter()
        .map(|(_, r)| r.optimiser.selection.thermostat)
        .collect();
    assert_eq!(kept.len(), 2, "each thermostat's fit is kept on some house");
    for (house, report) in &outcomes {
        let (c, b) = (&report.validation.calibrated, &report.validation.base);
        let fitted = |name: &str| {
            report
                .fitted
                .iter()
                .find(|f| f.name == name)
                .map(|f| f.value)
                .unwrap()
        };
        let ua = fitted("transmission_w_per_k");
        let seed = house.seed;
        eprintln!(
            "house {seed}: UA {ua:.0} (true {:.0}); daily CV(RMSE) {:.1} % (base {:.1} %), NMBE {:.1} % (base {:.1} %), indoor RMSE {:.2} K",
            house.truth.transmission_w_per_k,
            c.daily_cv_rmse_pct,
            b.daily_cv_rmse_pct,
            c.daily_nmbe_pct,
            b.daily_nmbe_pct,
            c.indoor_rmse_k.unwrap()
        );
        assert!(
            c.daily_cv_rmse_pct < b.daily_cv_rmse_pct,
            "house {seed}: the calibrated twin is no better than the base"
        );
        assert!(
            c.daily_nmbe_pct.abs() <= 5.0,
            "house {seed}: NMBE {}",
            c.daily_nmbe_pct
        );
        let (dc, db) = (&report.day_by_day.calibrated, &report.day_by_day.base);
        assert!(
            dc.daily_cv_rmse_pct < db.daily_cv_rmse_pct && dc.days == c.days,
            "house {seed}: predicted day by day, the calibrated twin is no better than the base: {dc:?} {db:?}"
        );
        // Guideline-14-style goals of the issue, day by day as the twin is used; house 6 is
        // exempt: the true house itself gives 14.5 % there (docs/model.md).
        if seed != 6 {
            assert!(
                dc.daily_cv_rmse_pct <= 10.0 && dc.daily_nmbe_pct.abs() <= 5.0,
                "house {seed}: day by day {dc:?}"
            );
        }
        // The kept fit is the one that predicted the fitting days better.
        let sel = &report.optimiser.selection;
        let kept_better = match sel.thermostat {
            calibration::Thermostat::Hysteresis => {
                sel.hysteresis_fit_daily_cv_rmse_pct <= sel.band_proportional_fit_daily_cv_rmse_pct
            }
            calibration::Thermostat::BandProportional => {
                sel.band_proportional_fit_daily_cv_rmse_pct < sel.hysteresis_fit_daily_cv_rmse_pct
            }
        };
        assert!(kept_better, "house {seed}: {sel:?}");
        assert!(
            (ua / house.truth.transmission_w_per_k - 1.0).abs() < 0.35,
            "house {seed}: UA {ua} against {}",
            house.truth.transmission_w_per_k
        );
        // Without a heat meter the COP scale is held, and says why.
        let carnot_fitted = report
            .fitted
            .iter()
            .any(|f| f.name == "hp_carnot_efficiency");
        assert_eq!(carnot_fitted, house.heat_meter, "house {seed}");
        if !house.heat_meter {
            let held = &report.held[0];
            assert!(held.reason.contains("confounded"), "{}", held.reason);
        } else {
            let carnot = fitted("hp_carnot_efficiency");
            assert!(
                (carnot / house.truth.hp_carnot_efficiency - 1.0).abs() < 0.1,
                "house {seed}: {carnot}"
            );
        }
        for f in &report.fitted {
            assert!(
                f.standard_error.is_some_and(|se| se.is_finite()),
                "house {seed}: {f:?}"
            );
        }
    }
}

/// The true house itself, predicted a day at a time from the measured state with the thermostat
/// state chosen from the data, follows the days of a house whose thermostat cycles over days
/// (houses 4 and 5) that a free run from the first measurement loses: the day-by-day score is
/// the twin's own, not the cycle's phase.
#[test]
fn the_true_house_predicted_day_by_day_follows_a_cycling_thermostat_that_a_free_run_loses() {
    let data = heatflex_house::Dataset::embedded().unwrap();
    let location = heatflex::domain::weather::WeatherLocation::shipped();
    for seed in [4u64, 5] {
        let house = synthetic::House::new(seed);
        let history = house.history(&data, start(), 28).unwrap();
        let prepared = calibration::Prepared::new(&history, 7).unwrap();
        let (weather, _) = prepared.weather(&data, (&location, &[]));
        let free = calibration::run_twin(
            &prepared,
            &house.truth,
            (&weather, &data),
            calibration::Thermostat::Hysteresis,
        )
        .unwrap();
        let free = calibration::stats::validation(&prepared, &free);
        let days = prepared.days - 7..prepared.days;
        let (hours, pumps) =
            calibration::run_day_by_day(&prepared, &house.truth, (&weather, &data), days).unwrap();
        let by_day = calibration::stats::validation(&prepared, &hours);
        eprintln!(
            "house {seed}: daily CV(RMSE) day by day {:.1} %, free run {:.1} %; pumps {pumps:?}",
            by_day.daily_cv_rmse_pct, free.daily_cv_rmse_pct
        );
        assert_eq!(pumps.len(), 7);
        assert!(
            pumps.contains(&true) && pumps.contains(&false),
            "house {seed}: a cycling thermostat starts days both on and off: {pumps:?}"
        );
        assert!(
            by_day.daily_cv_rmse_pct < 5.0 && by_day.daily_cv_rmse_pct < free.daily_cv_rmse_pct,
            "house {seed}: {by_day:?} against the free run's {free:?}"
        );
    }
}

fn run_cli(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn the_command_line_writes_the_report_and_refuses_bad_histories_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let house = dir.path().join("house");
    let out = run_cli(&[
        "synthetic-house",
        "--seed",
        "3",
        "--days",
        "21",
        "--out",
        house.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let history = std::fs::read_to_string(house.join("history.csv")).unwrap();
    let report = dir.path().join("report");
    let out = run_cli(&[
        "calibrate",
        "--history",
        house.join("history.csv").to_str().unwrap(),
        "--building",
        house.join("base.toml").to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for file in [
        "report.json",
        "report.md",
        "building.toml",
        "fit.svg",
        "fit.png",
        "series.csv",
    ] {
        assert!(report.join(file).is_file(), "{file}");
    }
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(
        md.contains("Guideline 14") && md.contains("hp_carnot_efficiency"),
        "{md}"
    );
    // building.toml is a house the command line takes.
    let out = run_cli(&[
        "simulate",
        "--building",
        report.join("building.toml").to_str().unwrap(),
        "--start",
        "2024-01-01",
        "--end",
        "2024-01-02",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let lines: Vec<&str> = history.lines().collect();
    let without_electricity: String = lines
        .iter()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != 1)
                .map(|(_, c)| c)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join("\n");
    let mut swapped = lines.clone();
    swapped.swap(5, 6);
    let mut text_in_number = lines.clone();
    let bad = text_in_number[9].replacen(",", ",twelve", 1);
    text_in_number[9] = &bad;
    let hourly_row = {
        let t: chrono::DateTime<chrono::Utc> = lines
            .last()
            .unwrap()
            .split(',')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        format!(
            "{},0.5,21.0,-3.0,35.0,1.5",
            (t + chrono::Duration::minutes(25)).to_rfc3339()
        )
    };
    let mut mixed = lines.clone();
    mixed.push(&hourly_row);
    let zeros: String = lines
        .iter()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                l.to_string()
            } else {
                let mut cells: Vec<&str> = l.split(',').collect();
                cells[1] = "0.00";
                cells.join(",")
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let short: String = lines[..13 * 96].join("\n");
    for (name, text, expected) in [
        ("no electricity", without_electricity, "electricity_kwh"),
        ("out of order", swapped.join("\n"), "rows[5].time"),
        (
            "text in a number",
            text_in_number.join("\n"),
            "rows[8].electricity_kwh",
        ),
        ("mixed intervals", mixed.join("\n"), "rows"),
        ("constant zero", zeros, "electricity_kwh"),
        ("under 14 days", short, "at least 14"),
    ] {
        let file = dir.path().join(format!("{name}.csv"));
        std::fs::write(&file, text).unwrap();
        let out_dir = dir.path().join(name);
        let out = run_cli(&[
            "calibrate",
            "--history",
            file.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name}: accepted");
        assert!(stderr.contains(expected), "{name}: {stderr}");
        assert!(!out_dir.exists(), "{name}: something was written");
    }
}

async fn app(dir: &tempfile::TempDir) -> TestApp {
    spawn_app(
        &dir.path().join("heatflex.db"),
        None,
        ServiceSettings::default(),
    )
    .await
}

async fn wait(app: &TestApp, id: &str) -> Value {
    for _ in 0..1200 {
        let s = app.get_json(&format!("/v1/calibrations/{id}")).await;
        if ["done", "failed", "cancelled"].contains(&s["status"].as_str().unwrap()) {
            return s;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("calibration {id} did not finish");
}

async fn problem(r: reqwest::Response, status: StatusCode) -> Value {
    assert_eq!(r.status(), status);
    r.json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibration_job_runs_reports_and_is_applied_once_as_a_new_version() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let house = synthetic::House::new(1);
    let data = heatflex_house::Dataset::embedded().unwrap();
    let history = house.history(&data, start(), 28).unwrap();
    let nameplate: serde_json::Map<String, Value> = [
        "tank_volume_m3",
        "hp_heating_capacity_w",
        "hp_condenser_flow_kg_per_s",
        "radiator_nominal_w",
        "pump_nominal_flow_kg_per_s",
    ]
    .iter()
    .map(|n| (n.to_string(), json!(house.base.get(n).unwrap())))
    .collect();
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Syntet", "congestion_point": POINT, "policy": "rbc", "parameters": nameplate}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let r = app
        .client
        .post(app.url(&format!("/v1/buildings/{id}/history")))
        .header("content-type", "text/csv")
        .body(synthetic::to_csv(&history))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "{}", r.text().await.unwrap());
    let path = format!("/v1/buildings/{id}/calibrations");
    let range = json!({"from": "2023-12-10T23:00:00Z", "to": "2024-01-07T23:00:00Z"});

    // Refused at once, naming the problem: too short a range, a bad validation length.
    for (body, field) in [
        (
            json!({"from": "2023-12-10T23:00:00Z", "to": "2023-12-30T23:00:00Z"}),
            "history",
        ),
        (
            json!({"from": "2023-12-10T23:00:00Z", "to": "2024-01-07T23:00:00Z", "validate_days": 0}),
            "validate_days",
        ),
        (
            json!({"from": "2024-01-07T23:00:00Z", "to": "2023-12-10T23:00:00Z"}),
            "to",
        ),
    ] {
        let p = problem(
            app.post(&path, &body).await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert_eq!(p["field"], field, "{p}");
    }

    let before = app
        .post_json(
            &format!("/v1/buildings/{id}/d-prognoses"),
            &json!({"period": "2024-01-16", "isp_duration": "PT60M"}),
        )
        .await;
    let r = app.post(&path, &range).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let location = r.headers()["location"].to_str().unwrap().to_owned();
    let job: Value = r.json().await.unwrap();
    let cid = job["id"].as_str().unwrap().to_owned();
    assert_eq!(location, format!("/v1/calibrations/{cid}"));
    let r = app
        .post(&format!("/v1/calibrations/{cid}/apply"), &json!({}))
        .await;
    assert_eq!(
        r.status(),
        StatusCode::CONFLICT,
        "nothing applies before it is done"
    );
    let done = wait(&app, &cid).await;
    assert_eq!(done["status"], "done", "{done}");
    let report = &done["report"];
    let ua = report["fitted"][0]["value"].as_f64().unwrap();
    assert_eq!(report["fitted"][0]["name"], "transmission_w_per_k");
    assert!(
        (ua / house.truth.transmission_w_per_k - 1.0).abs() < 0.35,
        "{ua}"
    );
    assert!(
        report["validation"]["calibrated"]["daily_cv_rmse_pct"]
            .as_f64()
            .unwrap()
            < report["validation"]["base"]["daily_cv_rmse_pct"]
                .as_f64()
                .unwrap()
    );
    for file in [
        "report.md",
        "series.csv",
        "building.toml",
        "fit.svg",
        "fit.png",
    ] {
        let r = app.get(&format!("/v1/calibrations/{cid}/{file}")).await;
        assert_eq!(r.status(), StatusCode::OK, "{file}");
        assert!(!r.bytes().await.unwrap().is_empty(), "{file}");
    }
    problem(
        app.get(&format!("/v1/calibrations/{cid}/kpis.csv")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    // A calibration is not an evaluation, nor another account's.
    problem(
        app.get(&format!("/v1/evaluations/{cid}")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    let (ok, _, stderr) = common::heatflex(&app, &["accounts", "create", "north"]);
    assert!(ok, "{stderr}");
    let north = common::client_with_token(&common::token(&app, "north", "write"));
    let r = north
        .get(app.url(&format!("/v1/calibrations/{cid}")))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
    let r = north
        .post(app.url(&format!("/v1/calibrations/{cid}/apply")))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;

    // Nothing applied itself; applying makes version 2 and keeps version 1.
    let unchanged = app.get_json(&format!("/v1/buildings/{id}")).await;
    assert_eq!(
        unchanged["parameters"]["transmission_w_per_k"],
        json!(113.0)
    );
    let applied = app
        .post_json(&format!("/v1/calibrations/{cid}/apply"), &json!({}))
        .await;
    assert_eq!(
        (
            applied["version"].as_i64(),
            applied["previous_version"].as_i64()
        ),
        (Some(2), Some(1))
    );
    assert_eq!(
        applied["building"]["parameters"]["transmission_w_per_k"].as_f64(),
        Some(ua)
    );
    let r = app
        .post(&format!("/v1/calibrations/{cid}/apply"), &json!({}))
        .await;
    problem(r, StatusCode::CONFLICT).await;
    let versions = app
        .get_json(&format!("/v1/buildings/{id}/parameter-versions"))
        .await;
    let items = versions["items"].as_array().unwrap();
    assert_eq!(items.len(), 2);
    assert_eq!(items[0]["source"], "registration");
    assert_eq!(items[0]["parameters"]["transmission_w_per_k"], json!(113.0));
    assert_eq!(items[1]["source"], format!("calibration {cid}"));

    // The D-prognosis made before stays; a new one uses the applied house.
    let pid = before["id"].as_str().unwrap();
    let kept = app.get_json(&format!("/v1/d-prognoses/{pid}")).await;
    assert_eq!(kept, before);
    let after = app
        .post_json(
            &format!("/v1/buildings/{id}/d-prognoses"),
            &json!({"period": "2024-01-16", "isp_duration": "PT60M"}),
        )
        .await;
    assert_ne!(
        after["isps"], before["isps"],
        "the calibrated house has another baseline"
    );
}
