//! Evaluation jobs over HTTP: 202 → progress → done with results and downloads; cancel; a
//! restart while running (the job is taken over once its lease expires); two at once; bad input;
//! a portfolio of buildings in one job.

mod common;

use std::time::Duration;

use common::{TestApp, shipped_policies, spawn_app};
use heatflex::service::{JobSettings, ServiceSettings as ServiceConfig};
use reqwest::StatusCode;
use serde_json::{Value, json};

/// A server with the shipped policies and the default settings, on a database in `dir`.
async fn app_in(dir: &tempfile::TempDir) -> TestApp {
    spawn_app(
        &dir.path().join("h.db"),
        Some(shipped_policies()),
        ServiceConfig::default(),
    )
    .await
}

/// A building of the study's house.
async fn building(app: &TestApp) -> String {
    building_from(
        app,
        json!({"name": "Villa", "congestion_point": "ean.871685900012636543"}),
    )
    .await
}

async fn building_from(app: &TestApp, body: Value) -> String {
    let b: Value = app.post("/v1/buildings", &body).await.json().await.unwrap();
    b["id"].as_str().unwrap().to_owned()
}

/// `POST /v1/evaluations`: accepted (202); the job's id.
async fn start(app: &TestApp, body: Value) -> String {
    let r = app.post("/v1/evaluations", &body).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED, "{body}");
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// `DELETE /v1/evaluations/{id}`: cancels the job.
async fn cancel(app: &TestApp, id: &str) -> reqwest::Response {
    app.client
        .delete(app.url(&format!("/v1/evaluations/{id}")))
        .send()
        .await
        .unwrap()
}

async fn wait(app: &TestApp, id: &str, until: &[&str]) -> Value {
    for _ in 0..600 {
        let s: Value = app
            .get(&format!("/v1/evaluations/{id}"))
            .await
            .json()
            .await
            .unwrap();
        if until.contains(&s["status"].as_str().unwrap()) {
            return s;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("evaluation {id} did not reach {until:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lifecycle_results_and_downloads() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_in(&dir).await;
    let b = building(&app).await;
    let body = json!({"building_id": b, "policies": ["rbc", "economy-flex"], "start": "2024-01-08", "end": "2024-01-15"});
    let r = app.post("/v1/evaluations", &body).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let location = r.headers()["location"].to_str().unwrap().to_owned();
    let first: Value = r.json().await.unwrap();
    assert_eq!(
        location,
        format!("/v1/evaluations/{}", first["id"].as_str().unwrap())
    );
    assert!(["queued", "running"].contains(&first["status"].as_str().unwrap()));
    let id = first["id"].as_str().unwrap();
    let done = wait(&app, id, &["done", "failed"]).await;
    assert_eq!(done["status"], "done", "{done}");
    assert_eq!(done["progress"], 1.0);
    let policies = done["results"]["policies"].as_array().unwrap();
    assert_eq!(policies.len(), 2);
    assert_eq!(policies[1]["days"].as_array().unwrap().len(), 7);
    assert!(policies[1]["regressions"]["cost_sek"]["slope"].is_number());
    // The same period through the CLI-equivalent runner gives the same KPIs: checked in
    // evaluate_cli.rs; here the downloads.
    let csv = app.get(&format!("/v1/evaluations/{id}/kpis.csv")).await;
    assert!(
        csv.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    assert!(
        csv.text()
            .await
            .unwrap()
            .starts_with("kpi,unit,rbc,economy-flex")
    );
    let md = app
        .get(&format!("/v1/evaluations/{id}/report.md"))
        .await
        .text()
        .await
        .unwrap();
    assert!(md.contains("| total_cost_sek | SEK |"));
    for (file, kind, magic) in [
        ("regression.svg", "image/svg+xml", &b"<svg"[..]),
        ("day.png", "image/png", &b"\x89PNG"[..]),
    ] {
        let r = app.get(&format!("/v1/evaluations/{id}/plots/{file}")).await;
        assert_eq!(r.status(), StatusCode::OK, "{file}");
        assert_eq!(r.headers()["content-type"], kind);
        let bytes = r.bytes().await.unwrap();
        let at = bytes.windows(magic.len()).position(|w| w == magic);
        assert!(at.is_some_and(|i| i < 200), "{file} is a {kind}");
    }
    // A browser's way in: a short-lived signed link, no token.
    let path = format!("/v1/evaluations/{id}/plots/day.png");
    let link: Value = app
        .post("/v1/links", &json!({"path": path}))
        .await
        .json()
        .await
        .unwrap();
    let r = app
        .anonymous
        .get(app.url(link["url"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "{link}");
    assert!(r.bytes().await.unwrap().starts_with(b"\x89PNG"));
    let r = app.anonymous.get(app.url(&path)).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "not without the link");
    assert_eq!(
        app.get(&format!("/v1/evaluations/{id}/plots/pie.svg"))
            .await
            .status(),
        StatusCode::NOT_FOUND
    );
    let r = cancel(&app, id).await;
    assert_eq!(
        r.status(),
        StatusCode::CONFLICT,
        "a finished job cannot be cancelled"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_queue_and_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("h.db");
    // A short lease, so that the restarted server takes the interrupted job over quickly.
    let settings = ServiceConfig {
        jobs: JobSettings {
            lease: Duration::from_secs(2),
            ..JobSettings::default()
        },
        ..ServiceConfig::default()
    };
    let app = spawn_app(&db, Some(shipped_policies()), settings).await;
    let b = building(&app).await;
    // A full default season (all controllers, Jan–Mar) takes a while; a second one queues.
    let long: Value = app
        .post("/v1/evaluations", &json!({"building_id": b}))
        .await
        .json()
        .await
        .unwrap();
    let queued: Value = app
        .post("/v1/evaluations", &json!({"building_id": b}))
        .await
        .json()
        .await
        .unwrap();
    let running = wait(&app, long["id"].as_str().unwrap(), &["running"]).await;
    let q: Value = app
        .get(&format!(
            "/v1/evaluations/{}",
            queued["id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(q["status"], "queued", "one job at a time");
    assert!(running["progress"].as_f64().unwrap() < 1.0);
    let r = cancel(&app, queued["id"].as_str().unwrap()).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.json::<Value>().await.unwrap()["status"], "cancelled");
    assert_eq!(running["attempts"], 1);
    // Restart while the first is running: the new server takes it over once the stopped one's
    // lease has expired, and it runs again (a second attempt) rather than staying "running".
    app.stop().await;
    let again = spawn_app(&db, Some(shipped_policies()), settings).await;
    let long_id = long["id"].as_str().unwrap();
    let mut taken = Value::Null;
    for _ in 0..100 {
        taken = again
            .get(&format!("/v1/evaluations/{long_id}"))
            .await
            .json()
            .await
            .unwrap();
        if taken["attempts"] == 2 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(taken["attempts"], 2, "taken over: {taken}");
    assert_eq!(taken["status"], "running", "{taken}");
    let r = cancel(&again, long_id).await;
    assert_eq!(r.status(), StatusCode::OK);
    let c: Value = again
        .get(&format!(
            "/v1/evaluations/{}",
            queued["id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(c["status"], "cancelled");
    // Cancel a running one.
    let third: Value = again
        .post("/v1/evaluations", &json!({"building_id": b}))
        .await
        .json()
        .await
        .unwrap();
    let id = third["id"].as_str().unwrap();
    wait(&again, id, &["running"]).await;
    let r = cancel(&again, id).await;
    assert_eq!(r.json::<Value>().await.unwrap()["status"], "cancelled");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let s: Value = again
        .get(&format!("/v1/evaluations/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        s["status"], "cancelled",
        "the job stopped and stays cancelled"
    );
    again.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_evaluation_input() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_in(&dir).await;
    let b = building(&app).await;
    let cases = [
        (json!({"building_id": "nope"}), "building_id"),
        (
            json!({"building_id": b, "policies": ["turbo"]}),
            "policies[0]",
        ),
        (json!({"building_id": b, "start": "2023-12-01"}), "start"),
        (
            json!({"building_id": b, "start": "2024-02-01", "end": "2024-02-01"}),
            "end",
        ),
        (
            json!({"building_id": b, "schedule": {"start_hour": 22, "end_hour": 15, "min_kwh_per_h": 0.0, "max_kwh_per_h": 0.5}}),
            "schedule.start_hour",
        ),
        (
            json!({"building_id": b, "schedule": {"start_hour": 15, "end_hour": 25, "min_kwh_per_h": 0.0, "max_kwh_per_h": 0.5}}),
            "schedule.start_hour",
        ),
        (
            json!({"building_id": b, "isp_duration": "PT15M"}),
            "isp_duration",
        ),
        (json!({"policies": ["rbc"]}), "building_id"),
        (
            json!({"building_id": b, "building_ids": [b]}),
            "building_ids",
        ),
        (json!({"building_ids": []}), "building_ids"),
        (json!({"building_ids": [b, "nope"]}), "building_ids[1]"),
        (json!({"building_ids": [b, b]}), "building_ids[1]"),
        (
            json!({"building_ids": [b], "isp_duration": "PT60M"}),
            "isp_duration",
        ),
        (
            json!({"building_ids": [b], "schedule": {"start_hour": 15, "end_hour": 22, "min_kwh_per_h": 0.0, "max_kwh_per_h": 0.5}}),
            "schedule",
        ),
    ];
    for (body, field) in cases {
        let r = app.post("/v1/evaluations", &body).await;
        assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY, "{body}");
        assert_eq!(r.headers()["content-type"], "application/problem+json");
        assert_eq!(r.json::<Value>().await.unwrap()["field"], field, "{body}");
    }
    assert_eq!(
        app.get("/v1/evaluations/nope").await.status(),
        StatusCode::NOT_FOUND
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_workers_run_two_jobs_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let settings = ServiceConfig {
        jobs: JobSettings {
            workers: 2,
            ..JobSettings::default()
        },
        ..ServiceConfig::default()
    };
    let app = spawn_app(&dir.path().join("h.db"), Some(shipped_policies()), settings).await;
    let b = building(&app).await;
    // Two full default seasons: long enough to be seen running together.
    let mut ids = Vec::new();
    for _ in 0..2 {
        let job: Value = app
            .post("/v1/evaluations", &json!({"building_id": b}))
            .await
            .json()
            .await
            .unwrap();
        ids.push(job["id"].as_str().unwrap().to_owned());
    }
    let mut together = false;
    for _ in 0..600 {
        let mut running = 0;
        for id in &ids {
            let s: Value = app
                .get(&format!("/v1/evaluations/{id}"))
                .await
                .json()
                .await
                .unwrap();
            running += usize::from(s["status"] == "running");
        }
        if running == 2 {
            together = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(together, "both jobs running at the same time");
    for id in &ids {
        let r = cancel(&app, id).await;
        assert_eq!(r.status(), StatusCode::OK);
    }
    app.stop().await;
}

/// A building whose house is not the study's (half the tank, a quarter more transmission).
async fn other_building(app: &TestApp) -> String {
    building_from(
        app,
        json!({"name": "Leaky villa", "congestion_point": "ean.871685900012636543",
               "parameters": {"tank_volume_m3": 0.4, "transmission_w_per_k": 140.0}}),
    )
    .await
}

/// KPIs of `controller` at `building` in a finished portfolio job's `results.json`.
fn portfolio_kpis<'a>(results: &'a Value, building: &str, controller: &str) -> &'a Value {
    let rows = results["portfolio"].as_array().unwrap();
    &rows
        .iter()
        .find(|r| r["building"] == building && r["controller"] == controller)
        .unwrap_or_else(|| panic!("no row of {building} under {controller}"))["kpis"]
}

/// `building_ids`: one job runs every building's season under every controller, with progress
/// on the way; each building's season is its own house's (the one a season evaluation of that
/// building gives), the report summarises, `kpis.csv` has a row per building and controller,
/// and there are no days or pictures.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_portfolio_runs_every_building_in_one_job() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_in(&dir).await;
    let (study, leaky, again) = (
        building(&app).await,
        other_building(&app).await,
        building(&app).await,
    );
    let period = json!({"start": "2024-01-08", "end": "2024-01-22"});
    let body = json!({"building_ids": [study, leaky, again], "policies": ["rbc", "comfort"],
                      "start": period["start"], "end": period["end"]});
    let r = app.post("/v1/evaluations", &body).await;
    assert_eq!(r.status(), StatusCode::ACCEPTED);
    let first: Value = r.json().await.unwrap();
    let id = first["id"].as_str().unwrap().to_owned();
    assert_eq!(first["building_ids"], json!([study, leaky, again]));
    assert_eq!(first["building_id"], study.as_str());
    assert_eq!(first["links"]["days_csv"], Value::Null);
    assert_eq!(first["links"]["plots"], json!([]));
    let mut seen = Vec::new();
    let done = loop {
        let s: Value = app
            .get(&format!("/v1/evaluations/{id}"))
            .await
            .json()
            .await
            .unwrap();
        seen.push(s["progress"].as_f64().unwrap());
        if ["done", "failed"].contains(&s["status"].as_str().unwrap()) {
            break s;
        }
        assert!(seen.len() < 1200, "no end: {s}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(done["status"], "done", "{done}");
    assert_eq!(done["progress"], 1.0);
    assert!(
        seen.windows(2).all(|w| w[0] <= w[1]),
        "progress went back: {seen:?}"
    );
    // The polled status stays small: no rows, and the spec without the houses.
    assert_eq!(done["results"], Value::Null);
    assert_eq!(done["spec"]["buildings"], 3);
    let results: Value = app
        .get(&format!("/v1/evaluations/{id}/results.json"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(results["portfolio"].as_array().unwrap().len(), 6);
    let (study_rbc, leaky_rbc) = (
        portfolio_kpis(&results, &study, "rbc"),
        portfolio_kpis(&results, &leaky, "rbc"),
    );
    assert_eq!(
        study_rbc,
        portfolio_kpis(&results, &again, "rbc"),
        "same house, same season"
    );
    assert!(
        leaky_rbc["total_electricity_kwh"].as_f64() > study_rbc["total_electricity_kwh"].as_f64(),
        "more transmission, more electricity: {leaky_rbc} vs {study_rbc}"
    );
    // The leaky house's own season evaluation gives the same season (it, too, runs the building's
    // house, not the study's).
    let season_id = start(
        &app,
        json!({"building_id": leaky, "policies": ["rbc", "comfort"],
               "start": period["start"], "end": period["end"]}),
    )
    .await;
    let season = wait(&app, &season_id, &["done", "failed"]).await;
    assert_eq!(season["status"], "done", "{season}");
    for (i, controller) in ["rbc", "comfort"].iter().enumerate() {
        assert_eq!(
            &season["results"]["policies"][i]["kpis"],
            portfolio_kpis(&results, &leaky, controller),
            "{controller}"
        );
    }
    let text = |file: &'static str| {
        let (app, id) = (&app, &id);
        async move { app.get(&format!("/v1/evaluations/{id}/{file}")).await }
    };
    let csv = text("kpis.csv").await.text().await.unwrap();
    assert_eq!(csv.lines().count(), 7, "{csv}");
    assert!(
        csv.lines()
            .nth(2)
            .unwrap()
            .starts_with(&format!("{study},comfort,")),
        "{csv}"
    );
    let report = text("report.md").await.text().await.unwrap();
    assert!(report.contains("3 buildings × 2 controllers"), "{report}");
    assert!(report.contains("## `comfort`"), "{report}");
    assert_eq!(text("days.csv").await.status(), StatusCode::NOT_FOUND);
    assert_eq!(
        app.get(&format!("/v1/evaluations/{id}/plots/day.svg"))
            .await
            .status(),
        StatusCode::NOT_FOUND
    );
    app.stop().await;
}

/// A cancelled portfolio stops within a control step and keeps its record, cancelled.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancelled_portfolio_stops() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_in(&dir).await;
    let mut ids = Vec::new();
    for _ in 0..20 {
        ids.push(building(&app).await);
    }
    let id = start(&app, json!({"building_ids": ids})).await;
    wait(&app, &id, &["running"]).await;
    assert_eq!(cancel(&app, &id).await.status(), StatusCode::OK);
    let cancelled = wait(&app, &id, &["cancelled"]).await;
    let at = cancelled["progress"].as_f64().unwrap();
    assert!(at < 1.0, "{cancelled}");
    // The worker stopped: the next job runs (one worker), and the cancelled one stays cancelled.
    let b = building(&app).await;
    let next = start(
        &app,
        json!({"building_ids": [b], "policies": ["rbc"], "start": "2024-01-08", "end": "2024-01-09"}),
    )
    .await;
    assert_eq!(
        wait(&app, &next, &["done", "failed"]).await["status"],
        "done"
    );
    let after: Value = app
        .get(&format!("/v1/evaluations/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(after["status"], "cancelled");
    app.stop().await;
}

/// A portfolio split into shards (`portfolio_shard_buildings` 2: three buildings in two shards)
/// gives the rows, report and table of the same portfolio run in one piece, every figure equal.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_portfolio_split_into_shards_gives_what_it_gives_in_one_piece() {
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let mut answers = Vec::new();
    for (dir, per_shard) in dirs.iter().zip([2, 1000]) {
        let db = dir.path().join("h.db");
        let app = spawn_app(
            &db,
            Some(shipped_policies()),
            ServiceConfig {
                jobs: JobSettings {
                    portfolio_shard_buildings: per_shard,
                    ..JobSettings::default()
                },
                ..ServiceConfig::default()
            },
        )
        .await;
        let ids = [
            building(&app).await,
            other_building(&app).await,
            building_from(
                &app,
                json!({"name": "Big tank", "congestion_point": "ean.871685900012636543",
                       "parameters": {"tank_volume_m3": 0.9}}),
            )
            .await,
        ];
        let id = start(
            &app,
            json!({"building_ids": ids, "policies": ["rbc", "comfort"],
                   "start": "2024-01-08", "end": "2024-01-15"}),
        )
        .await;
        let done = wait(&app, &id, &["done", "failed"]).await;
        assert_eq!(done["status"], "done", "{done}");
        let results: Value = app
            .get(&format!("/v1/evaluations/{id}/results.json"))
            .await
            .json()
            .await
            .unwrap();
        let csv = app
            .get(&format!("/v1/evaluations/{id}/kpis.csv"))
            .await
            .text()
            .await
            .unwrap();
        let shards = common::count_rows(&common::db::database(&db), "evaluation_shards").await;
        // Building ids differ between the two servers: compare the rows in order without them.
        let rows: Vec<Value> = results["portfolio"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| json!([r["controller"], r["kpis"]]))
            .collect();
        let table: Vec<String> = csv
            .lines()
            .map(|l| l.split_once(',').map_or(l, |(_, rest)| rest).to_owned())
            .collect();
        answers.push((shards, rows, table));
        app.stop().await;
    }
    let (sharded, whole) = (&answers[0], &answers[1]);
    assert_eq!((sharded.0, whole.0), (2, 1), "two shards, and one");
    assert_eq!(sharded.1.len(), 6);
    assert_eq!(sharded.1, whole.1, "the same rows in the same order");
    assert_eq!(sharded.2, whole.2, "the same table");
}
