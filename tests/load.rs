//! Load without loss: concurrent FlexRequests and reads against the server process at
//! saturation for a bounded time (`HEATFLEX_LOAD_SECONDS`, 10 s here; `HEATFLEX_LOAD_SECONDS=60
//! cargo test --test load -- --nocapture` is the long form). No 5xx but deliberate shedding (429
//! or 503 with `Retry-After`, counted), no acknowledged request lost, memory flat (resident set
//! after warm-up and at the end, from /proc).

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::{ServerProcess, flex_request_for, resident_kib};
use serde_json::Value;

#[derive(Default)]
struct Counts {
    ok: AtomicUsize,
    client_errors: AtomicUsize,
    shed: AtomicUsize,
    server_errors: AtomicUsize,
    transport_errors: AtomicUsize,
}

impl Counts {
    fn record(&self, r: &reqwest::Response) {
        let s = r.status();
        let shed = (s == reqwest::StatusCode::TOO_MANY_REQUESTS
            || s == reqwest::StatusCode::SERVICE_UNAVAILABLE)
            && r.headers().contains_key("retry-after");
        let counter = if s.is_success() {
            &self.ok
        } else if shed {
            &self.shed
        } else if s.is_server_error() {
            &self.server_errors
        } else {
            &self.client_errors
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn saturation_loses_nothing_and_memory_stays_flat() {
    let seconds: u64 = std::env::var("HEATFLEX_LOAD_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let dir = tempfile::tempdir().unwrap();
    let server = ServerProcess::start(&dir.path().join("h.db")).await;
    let pid = server.child.id();
    let client = server.client.clone();
    let building = server.register_building().await;
    // Warm-up: the day's D-prognosis and the pooled policy sessions exist afterwards.
    for _ in 0..3 {
        let r = client
            .post(server.url("/v1/flex-requests"))
            .json(&flex_request_for(&building))
            .send()
            .await
            .unwrap();
        assert!(r.status().is_success(), "{}", r.text().await.unwrap());
    }
    let rss_start = resident_kib(pid, "VmRSS:");
    let counts = Arc::new(Counts::default());
    let acknowledged = Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let until = Instant::now() + Duration::from_secs(seconds);
    let mut tasks = Vec::new();
    for worker in 0..8 {
        let (client, base, building, counts, acknowledged) = (
            client.clone(),
            server.base.clone(),
            building.clone(),
            counts.clone(),
            acknowledged.clone(),
        );
        tasks.push(tokio::spawn(async move {
            while Instant::now() < until {
                // Six writers, two readers.
                let r = if worker < 6 {
                    client
                        .post(format!("{base}/v1/flex-requests"))
                        .json(&flex_request_for(&building))
                        .timeout(Duration::from_secs(60))
                        .send()
                        .await
                } else {
                    client
                        .get(format!("{base}/v1/buildings/{building}"))
                        .timeout(Duration::from_secs(60))
                        .send()
                        .await
                };
                match r {
                    Ok(r) => {
                        counts.record(&r);
                        if worker < 6 && r.status().is_success() {
                            let answer: Value = r.json().await.unwrap();
                            acknowledged
                                .lock()
                                .unwrap()
                                .push(answer["id"].as_str().unwrap().to_owned());
                        }
                    }
                    Err(_) => {
                        counts.transport_errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    let rss_end = resident_kib(pid, "VmRSS:");
    let rss_peak = resident_kib(pid, "VmHWM:");
    let ids = acknowledged.lock().unwrap().clone();
    for id in &ids {
        server.assert_stored("flex-requests", id).await;
    }
    let c = &counts;
    let total = c.ok.load(Ordering::Relaxed)
        + c.client_errors.load(Ordering::Relaxed)
        + c.shed.load(Ordering::Relaxed)
        + c.server_errors.load(Ordering::Relaxed);
    println!(
        "{seconds} s, 8 clients (6 FlexRequests, 2 reads): {total} answers ({:.1}/s), {} FlexRequests acknowledged and all found again; 2xx {}, 4xx {}, shed {}, 5xx {}, transport errors {}; RSS {} MiB after warm-up, {} MiB at the end, peak {} MiB",
        total as f64 / seconds as f64,
        ids.len(),
        c.ok.load(Ordering::Relaxed),
        c.client_errors.load(Ordering::Relaxed),
        c.shed.load(Ordering::Relaxed),
        c.server_errors.load(Ordering::Relaxed),
        c.transport_errors.load(Ordering::Relaxed),
        rss_start / 1024,
        rss_end / 1024,
        rss_peak / 1024,
    );
    assert_eq!(c.server_errors.load(Ordering::Relaxed), 0, "5xx under load");
    assert_eq!(
        c.transport_errors.load(Ordering::Relaxed),
        0,
        "connections failed"
    );
    assert_eq!(
        c.client_errors.load(Ordering::Relaxed),
        0,
        "valid requests refused"
    );
    assert!(!ids.is_empty());
    // Flat: growth under the load is bounded by the caches' fixed sizes, not by the request count.
    assert!(
        rss_end <= rss_start + 128 * 1024,
        "resident memory grew from {rss_start} to {rss_end} KiB"
    );
}
