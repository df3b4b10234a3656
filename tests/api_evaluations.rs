//! Evaluation jobs over HTTP: 202 → progress → done with results and downloads; cancel; a
//! restart while running (the job is taken over once its lease expires); two at once; bad input.

mod common;

use std::time::Duration;

use common::{TestApp, shipped_policies, spawn_app};
use heatflex::service::{JobSettings, ServiceSettings as ServiceConfig};
use reqwest::StatusCode;
use serde_json::{Value, json};

async fn building(app: &TestApp) -> String {
    let b: Value = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa", "congestion_point": "ean.871685900012636543"}),
        )
        .await
        .json()
        .await
        .unwrap();
    b["id"].as_str().unwrap().to_owned()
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
    let app = spawn_app(
        &dir.path().join("h.db"),
        Some(shipped_policies()),
        ServiceConfig::default(),
    )
    .await;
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
    let app = spawn_app(
        &dir.path().join("h.db"),
        Some(shipped_policies()),
        ServiceConfig::default(),
    )
    .await;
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
