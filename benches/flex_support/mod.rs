//! What the FlexRequest benches share: the request they send (one day of 15-minute ISPs, 16
//! requested in the evening, a unique message id) and how they time and summarise it.

#![allow(dead_code)]

use std::time::Instant;

use serde_json::json;

pub const POINT: &str = "ean.871685900012636543";
pub const DAYS: usize = 20;
/// The service's clock in the benches: the day before their first day, so every request's
/// window lies ahead of it.
pub const CLOCK_START: &str = "2024-01-07T12:00:00Z";

pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    let rank = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (rank.floor() as usize, rank.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (rank - lo as f64)
}

pub fn request(building: &str, day: usize) -> serde_json::Value {
    json!({
        "message_id": uuid::Uuid::new_v4().to_string(),
        "conversation_id": uuid::Uuid::new_v4().to_string(),
        "period": format!("2024-01-{:02}", 8 + day % DAYS),
        "isp_duration": "PT15M",
        "time_zone": "Europe/Stockholm",
        "congestion_point": POINT,
        "revision": 1,
        "expiration_date_time": (chrono::Utc::now() + chrono::Duration::hours(2)).to_rfc3339(),
        "building_id": building,
        "isps": [{"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16}]
    })
}

/// Sends one FlexRequest, checks its answer, returns (milliseconds, options offered).
pub async fn send(client: &reqwest::Client, url: &str, body: &serde_json::Value) -> (f64, usize) {
    let t = Instant::now();
    let r = client.post(url).json(body).send().await.unwrap();
    assert_eq!(r.status(), reqwest::StatusCode::CREATED);
    let answer: serde_json::Value = r.json().await.unwrap();
    let ms = t.elapsed().as_secs_f64() * 1000.0;
    assert_eq!(answer["response"]["result"], "Accepted");
    (
        ms,
        answer["offer"]["options"].as_array().map_or(0, Vec::len),
    )
}

pub fn summary(label: &str, mut ms: Vec<f64>, offered: usize) -> f64 {
    ms.sort_by(f64::total_cmp);
    let p50 = percentile(&ms, 0.5);
    println!(
        "{label}: {} requests ({offered} options offered): p50 {p50:.1} ms, p99 {:.1} ms",
        ms.len(),
        percentile(&ms, 0.99)
    );
    p50
}
