//! Latency of `POST /v1/flex-requests` over real HTTP on loopback: one day, 15-minute ISPs,
//! the building's policy at three comfort-band shares inside the delivery guard and once without
//! it (the default options), 200 requests over 20 January days in one run; prints p50 and p99,
//! and the same for `GET /health` in the same run as the floor of the HTTP stack.
//! Uses the shipped policies.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use heatflex::service::ServiceSettings as ServiceConfig;
use serde_json::json;

fn percentile(sorted: &[f64], q: f64) -> f64 {
    let rank = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (rank.floor() as usize, rank.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (rank - lo as f64)
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let policies = common::shipped_policies();
        let app = common::spawn_app(&dir.path().join("bench.db"), Some(policies.clone()), ServiceConfig::default()).await;
        let b: serde_json::Value = app
            .post("/v1/buildings", &json!({"name": "bench", "congestion_point": "ean.871685900012636543"}))
            .await
            .json()
            .await
            .unwrap();
        let id = b["id"].as_str().unwrap().to_owned();
        let request = |day: usize| {
            json!({
                "message_id": uuid::Uuid::new_v4().to_string(),
                "conversation_id": uuid::Uuid::new_v4().to_string(),
                "period": format!("2024-01-{:02}", 8 + day % 20),
                "isp_duration": "PT15M",
                "time_zone": "Europe/Stockholm",
                "congestion_point": "ean.871685900012636543",
                "revision": 1,
                "expiration_date_time": (chrono::Utc::now() + chrono::Duration::hours(2)).to_rfc3339(),
                "building_id": id,
                "isps": [{"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16}]
            })
        };
        // Warm up: loads the ONNX Runtime library and the policies once.
        for i in 0..3 {
            assert!(app.post("/v1/flex-requests", &request(i)).await.status().is_success());
        }
        let (mut flex, mut health, mut offered) = (Vec::new(), Vec::new(), 0usize);
        for i in 0..200 {
            let body = request(i);
            let t = Instant::now();
            let r = app.post("/v1/flex-requests", &body).await;
            assert_eq!(r.status(), reqwest::StatusCode::CREATED);
            let answer: serde_json::Value = r.json().await.unwrap();
            flex.push(t.elapsed().as_secs_f64() * 1000.0);
            assert_eq!(answer["response"]["result"], "Accepted");
            offered += answer["offer"]["options"].as_array().map_or(0, Vec::len);
            let t = Instant::now();
            app.get("/health").await.bytes().await.unwrap();
            health.push(t.elapsed().as_secs_f64() * 1000.0);
        }
        flex.sort_by(f64::total_cmp);
        health.sort_by(f64::total_cmp);
        println!("policies: {}", policies.display());
        println!(
            "POST /v1/flex-requests (1 day, PT15M, the building's policy at 3 band shares and unguarded), 200 requests ({} options offered): p50 {:.1} ms, p99 {:.1} ms",
            offered,
            percentile(&flex, 0.5),
            percentile(&flex, 0.99)
        );
        println!(
            "GET /health in the same run: p50 {:.3} ms, p99 {:.3} ms (ratio of p50s {:.0}x)",
            percentile(&health, 0.5),
            percentile(&health, 0.99),
            percentile(&flex, 0.5) / percentile(&health, 0.5)
        );
        app.stop().await;
    });
}
