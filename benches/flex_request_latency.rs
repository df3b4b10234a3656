//! `POST /v1/flex-requests` over real HTTP on loopback, in one run: one day, 15-minute ISPs, 16
//! requested ISPs, the building's policy at three comfort-band shares inside the delivery guard
//! and once without it (the default options).
//! - steady, one client: 200 requests with unique message ids over 20 January days of one
//!   building whose D-prognoses exist (each day's first request, untimed, made them); p50, p99.
//!   Each repeats its day's first request, so its options come from the option cache;
//! - steady, one client, each request's bounds new: the same 200, each request's lower bound a
//!   watt below the one before, so every request runs its options (from the twin's kept start,
//!   baseline and fork point); p50, p99;
//! - steady, eight concurrent clients: 800 repeated requests; requests per second, p50, p99;
//! - cold, one client: 30 requests, each for a building created just before it (untimed), so
//!   every request warms its twin up and makes its D-prognosis and baseline; p50, p99;
//! - `GET /health` between the steady one-client requests: the floor of the HTTP stack.
//!
//! Uses the shipped policies.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use flex_support::DAYS;
use heatflex::service::ServiceSettings as ServiceConfig;
use serde_json::json;

mod flex_support;

use flex_support::{CLOCK_START, POINT, request, send, summary};

async fn new_building(app: &common::TestApp, name: &str) -> String {
    let b: serde_json::Value = app
        .post(
            "/v1/buildings",
            &json!({"name": name, "congestion_point": POINT}),
        )
        .await
        .json()
        .await
        .unwrap();
    b["id"].as_str().unwrap().to_owned()
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let policies = common::shipped_policies();
        let app = common::spawn_app(
            &dir.path().join("bench.db"),
            Some(policies.clone()),
            ServiceConfig {
                clock: heatflex::domain::Clock::starting_at(CLOCK_START.parse().unwrap()),
                ..ServiceConfig::default()
            },
        )
        .await;
        let url = app.url("/v1/flex-requests");
        let id = new_building(&app, "bench").await;
        println!("policies: {}", policies.display());
        // Each day's first request makes its D-prognosis (and loads ONNX Runtime once).
        for day in 0..DAYS {
            send(&app.client, &url, &request(&id, day)).await;
        }

        let (mut flex, mut health, mut offered) = (Vec::new(), Vec::new(), 0usize);
        for i in 0..200 {
            let (ms, n) = send(&app.client, &url, &request(&id, i)).await;
            flex.push(ms);
            offered += n;
            let t = Instant::now();
            app.get("/health").await.bytes().await.unwrap();
            health.push(t.elapsed().as_secs_f64() * 1000.0);
        }
        let flex_p50 = summary("POST /v1/flex-requests, steady, one client", flex, offered);
        let health_p50 = summary("GET /health in the same run", health, 0);
        println!("ratio of p50s: {:.0}x", flex_p50 / health_p50);

        let (mut run, mut offered) = (Vec::new(), 0usize);
        for i in 0..200 {
            let mut body = request(&id, i);
            body["isps"][0]["min_power"] = json!(-3001 - i as i64);
            let (ms, n) = send(&app.client, &url, &body).await;
            run.push(ms);
            offered += n;
        }
        summary(
            "POST /v1/flex-requests, steady, one client, each request's bounds new",
            run,
            offered,
        );

        let clients = 8;
        let per_client = 100;
        let started = Instant::now();
        let tasks: Vec<_> = (0..clients)
            .map(|c| {
                let (client, url, id) = (app.client.clone(), url.clone(), id.clone());
                tokio::spawn(async move {
                    let mut out = Vec::new();
                    for i in 0..per_client {
                        out.push(send(&client, &url, &request(&id, c * per_client + i)).await);
                    }
                    out
                })
            })
            .collect();
        let (mut ms, mut offered) = (Vec::new(), 0);
        for t in tasks {
            for (m, n) in t.await.unwrap() {
                ms.push(m);
                offered += n;
            }
        }
        let elapsed = started.elapsed().as_secs_f64();
        let total = ms.len();
        summary(
            &format!("POST /v1/flex-requests, steady, {clients} concurrent clients"),
            ms,
            offered,
        );
        println!(
            "throughput: {:.0} requests/s ({total} requests in {elapsed:.2} s)",
            total as f64 / elapsed
        );

        let (mut cold, mut offered) = (Vec::new(), 0);
        for i in 0..30 {
            let building = new_building(&app, &format!("cold {i}")).await;
            let (ms, n) = send(&app.client, &url, &request(&building, i)).await;
            cold.push(ms);
            offered += n;
        }
        summary(
            "POST /v1/flex-requests, cold (a new building each), one client",
            cold,
            offered,
        );
        app.stop().await;
    });
}
