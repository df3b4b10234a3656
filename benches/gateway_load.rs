//! Gateways at fleet scale, over real HTTP on loopback: `GATEWAYS` houses (10,000) on 100-house
//! congestion points, each with its own gateway token, a tenth of them (`ORDERED_SHARE`) under an
//! active order (ten congestion points' evening options ordered, the service's clock in the
//! middle of them), the rest on their own heating curve (`rbc`, answered 204). Every gateway posts
//! one telemetry sample a minute: `RATE` posts a second (167), open loop (each sent at its
//! scheduled instant whatever the others wait for; its latency counted from that instant), for
//! `SECONDS` (60), after one warm-up post of each ordered house (steady state: its twin's day
//! start cached).
//!
//! Gateway tokens are charged to their own request buckets (the defaults), not their account's.
//! Prints p50, p99 and the largest latency of all posts, of those under an order (answered with
//! the plan) and of the rest, the errors (anything but 200 and 204), and the p99 against that of
//! `GET /health` sent at the same rate in the same run (the HTTP stack's own floor).
//!   cargo bench --bench gateway_load
//!   GATEWAYS=2000 SECONDS=20 cargo bench --bench gateway_load

#[path = "../tests/common/mod.rs"]
mod common;

mod flex_support;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::env_or;
use flex_support::percentile;
use heatflex::config::Settings;
use heatflex::domain::Clock;
use serde_json::{Value, json};

const HOUSES_PER_POINT: usize = 100;
/// Before the evening's requested ISPs (16:00–20:00 UTC): the requests and orders are made.
const SETUP_CLOCK: &str = "2024-01-15T14:30:00Z";
/// In the middle of them: the load.
const LOAD_CLOCK: &str = "2024-01-15T17:30:00Z";

fn point(k: usize) -> String {
    format!("ean.8716859000{k:08}")
}

/// A server on the bench's database at `clock`; for the setup, without the account's request
/// limit (ten thousand buildings are made in seconds), for the load with the defaults.
async fn app_at(dir: &tempfile::TempDir, clock: &str, setup: bool) -> common::TestApp {
    let mut settings = Settings {
        policies: Some(common::shipped_policies()),
        ..Settings::new(dir.path().join("heatflex.db"))
    };
    settings.service.clock = Clock::starting_at(clock.parse().unwrap());
    if setup {
        settings.limits.account_requests = heatflex::http::rate_limit::RateLimit {
            per_second: 1e6,
            burst: 1e6,
        };
    }
    common::spawn_app_with(settings).await
}

/// Runs `jobs` with at most `width` at a time; their results in order.
async fn bounded<T: Send + 'static>(
    width: usize,
    jobs: Vec<std::pin::Pin<Box<dyn std::future::Future<Output = T> + Send>>>,
) -> Vec<T> {
    let gate = Arc::new(tokio::sync::Semaphore::new(width));
    let handles: Vec<_> = jobs
        .into_iter()
        .map(|job| {
            let gate = Arc::clone(&gate);
            tokio::spawn(async move {
                let _permit = gate.acquire_owned().await.unwrap();
                job.await
            })
        })
        .collect();
    let mut out = Vec::with_capacity(handles.len());
    for h in handles {
        out.push(h.await.unwrap());
    }
    out
}

/// One house's gateway: its building, token, and whether it is under the order.
#[derive(Clone)]
struct Gateway {
    building: String,
    token: String,
    ordered: bool,
}

/// The evening FlexRequest of a whole congestion point, and the order of its first guarded
/// option.
async fn order_point(app: &common::TestApp, point: &str) {
    let mut request = flex_support::request("", 0);
    let body = request.as_object_mut().unwrap();
    body.remove("building_id");
    body.insert("congestion_point".into(), json!(point));
    body.insert("period".into(), json!("2024-01-15"));
    // The demo's request (0.5–9 kW less of three houses) for a hundred.
    body.insert(
        "isps".into(),
        json!([{"disposition": "Requested", "min_power": -300_000, "max_power": -16_700,
                "start": 69, "duration": 16}]),
    );
    let r = app.post("/v1/flex-requests", &request).await;
    assert_eq!(r.status(), 201);
    let answer: Value = r.json().await.unwrap();
    let offer = &answer["offer"];
    let option = offer["options"]
        .as_array()
        .and_then(|o| o.iter().find(|o| o["band_share"].is_number()))
        .unwrap_or_else(|| panic!("no guarded option for {point}: {answer}"));
    let r = app
        .post(
            "/v1/flex-orders",
            &json!({"flex_offer_id": offer["id"], "option_reference": option["option_reference"],
                    "order_reference": point}),
        )
        .await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
}

/// The houses, their orders and their gateway tokens, on the setup clock.
async fn set_up(dir: &tempfile::TempDir, gateways: usize, ordered: usize) -> Vec<Gateway> {
    let app = app_at(dir, SETUP_CLOCK, true).await;
    let t = Instant::now();
    let creations = (0..gateways)
        .map(|i| {
            let (client, url) = (app.client.clone(), app.url("/v1/buildings"));
            let body = json!({"name": format!("house {i}"), "policy": "rbc",
                              "congestion_point": point(i / HOUSES_PER_POINT)});
            Box::pin(async move {
                let r = client.post(url).json(&body).send().await.unwrap();
                assert_eq!(r.status(), 201);
                r.json::<Value>().await.unwrap()["id"]
                    .as_str()
                    .unwrap()
                    .to_owned()
            }) as std::pin::Pin<Box<dyn std::future::Future<Output = String> + Send>>
        })
        .collect();
    let buildings = bounded(8, creations).await;
    let ordered_points = ordered.div_ceil(HOUSES_PER_POINT);
    for k in 0..ordered_points {
        order_point(&app, &point(k)).await;
    }
    let store = heatflex::store::Store::open(&app.db).await.unwrap();
    let mut out = Vec::with_capacity(gateways);
    for (i, building) in buildings.into_iter().enumerate() {
        let (_, secret) = heatflex::service::access::create_token(
            &store,
            "local",
            "gateway",
            &format!("gateway of house {i}"),
            Some(&building),
        )
        .await
        .unwrap();
        out.push(Gateway {
            building,
            token: secret.reveal().to_owned(),
            ordered: i / HOUSES_PER_POINT < ordered_points,
        });
    }
    println!(
        "setup: {gateways} houses, {} under {ordered_points} orders, tokens made, in {:.0} s",
        out.iter().filter(|g| g.ordered).count(),
        t.elapsed().as_secs_f64()
    );
    app.stop().await;
    out
}

/// One telemetry post of `g` at the service's clock `now`: (status, ms).
async fn post(
    client: &reqwest::Client,
    base: &str,
    g: &Gateway,
    now: chrono::DateTime<chrono::Utc>,
) -> u16 {
    let sample = json!({"measured_at": now.to_rfc3339(), "indoor_c": 20.8, "tank_c": 38.5,
                        "outdoor_c": -3.0, "power_w": if g.ordered { 0.0 } else { 900.0 },
                        "mode": if g.ordered { "FOLLOWING" } else { "LOCAL" }});
    match client
        .post(format!("{base}/v1/buildings/{}/telemetry", g.building))
        .bearer_auth(&g.token)
        .json(&json!({ "samples": [sample] }))
        .send()
        .await
    {
        Ok(r) => {
            let status = r.status().as_u16();
            let _ = r.bytes().await;
            status
        }
        Err(_) => 0,
    }
}

/// Sends `count` requests at `rate` a second, each at its own instant; (index, status, ms).
async fn open_loop<F, Fut>(count: usize, rate: f64, send: F) -> Vec<(usize, u16, f64)>
where
    F: Fn(usize) -> Fut,
    Fut: std::future::Future<Output = u16> + Send + 'static,
{
    let t0 = tokio::time::Instant::now() + Duration::from_millis(100);
    let handles: Vec<_> = (0..count)
        .map(|i| {
            let at = t0 + Duration::from_secs_f64(i as f64 / rate);
            let fut = send(i);
            tokio::spawn(async move {
                tokio::time::sleep_until(at).await;
                let status = fut.await;
                (i, status, at.elapsed().as_secs_f64() * 1000.0)
            })
        })
        .collect();
    let mut out = Vec::with_capacity(count);
    for h in handles {
        out.push(h.await.unwrap());
    }
    out
}

fn report(label: &str, mut ms: Vec<f64>) -> f64 {
    ms.sort_by(f64::total_cmp);
    let p99 = percentile(&ms, 0.99);
    println!(
        "{label}: {} posts, p50 {:.1} ms, p99 {p99:.1} ms, max {:.1} ms",
        ms.len(),
        percentile(&ms, 0.5),
        ms.last().copied().unwrap_or(0.0)
    );
    p99
}

fn main() {
    let gateways: usize = env_or("GATEWAYS", 10_000);
    let ordered_share: f64 = env_or("ORDERED_SHARE", 0.1);
    let seconds: f64 = env_or("SECONDS", 60.0);
    let rate: f64 = env_or("RATE", 167.0);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let ordered = (gateways as f64 * ordered_share).round() as usize;
        let fleet = Arc::new(set_up(&dir, gateways, ordered).await);
        let app = app_at(&dir, LOAD_CLOCK, false).await;
        let clock = Clock::starting_at(LOAD_CLOCK.parse().unwrap());
        let client = reqwest::Client::new();
        let base = app.base.clone();

        // Warm-up: each ordered house's twin of the day, once.
        let t = Instant::now();
        let warm: Vec<_> = fleet
            .iter()
            .filter(|g| g.ordered)
            .cloned()
            .map(|g| {
                let (client, base) = (client.clone(), base.clone());
                Box::pin(async move { post(&client, &base, &g, clock.now()).await })
                    as std::pin::Pin<Box<dyn std::future::Future<Output = u16> + Send>>
            })
            .collect();
        let warmed = bounded(4, warm).await;
        assert!(
            warmed.iter().all(|s| *s == 200),
            "the ordered houses get plans"
        );
        println!(
            "warm-up: {} ordered houses planned in {:.1} s",
            warmed.len(),
            t.elapsed().as_secs_f64()
        );

        // The HTTP stack's floor at the same rate.
        let health_count = (rate * seconds.min(10.0)) as usize;
        let health = open_loop(health_count, rate, |_| {
            let (client, url) = (client.clone(), format!("{base}/health"));
            async move {
                match client.get(url).send().await {
                    Ok(r) => r.status().as_u16(),
                    Err(_) => 0,
                }
            }
        })
        .await;
        let health_p99 = report("GET /health", health.iter().map(|r| r.2).collect());

        // The load: every gateway once a minute, a fixed shuffle of the fleet.
        let count = (rate * seconds) as usize;
        let stride = 7919; // a prime: consecutive posts come from houses far apart
        let results = open_loop(count, rate, |i| {
            let (client, base, fleet) = (client.clone(), base.clone(), Arc::clone(&fleet));
            async move {
                let g = &fleet[(i * stride) % fleet.len()];
                post(&client, &base, g, clock.now()).await
            }
        })
        .await;
        let is_ordered = |i: usize| fleet[(i * stride) % fleet.len()].ordered;
        let errors: Vec<_> = results
            .iter()
            .filter(|(_, s, _)| *s != 200 && *s != 204)
            .collect();
        let all = report(
            &format!("telemetry at {rate}/s for {seconds} s"),
            results.iter().map(|r| r.2).collect(),
        );
        report(
            "  under an order (200, the plan)",
            results
                .iter()
                .filter(|r| is_ordered(r.0))
                .map(|r| r.2)
                .collect(),
        );
        report(
            "  on their own curve (204)",
            results
                .iter()
                .filter(|r| !is_ordered(r.0))
                .map(|r| r.2)
                .collect(),
        );
        println!(
            "errors: {} (statuses {:?})",
            errors.len(),
            errors.iter().map(|e| e.1).take(10).collect::<Vec<_>>()
        );
        println!(
            "p99 {all:.1} ms is {:.1}x the same run's GET /health p99 ({health_p99:.1} ms)",
            all / health_p99
        );
        app.stop().await;
    });
}
