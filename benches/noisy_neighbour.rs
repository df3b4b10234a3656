//! One account floods, another goes about its business, over real HTTP on loopback in one run:
//! - **idle:** account `quiet` sends 100 single-building FlexRequests one after another (steady:
//!   its days' D-prognoses exist); p50, p99;
//! - **flood:** account `flooder` has 16 clients sending FlexRequests for its 100-house congestion
//!   point as fast as they are answered (waiting as `Retry-After` says when refused; with `SPIN=1`
//!   not), and queues evaluations until it is refused; meanwhile
//!   `quiet` sends the same 100 requests again; p50, p99, and what the flooder got (201, 429,
//!   503);
//! - **a job behind a queue:** while the flooder's jobs are queued and one runs, `quiet` queues a
//!   short evaluation; how long until it runs, against how long one of the flooder's jobs takes.
//!
//! Prints the ratio of `quiet`'s p99 under the flood to its idle p99. Uses the shipped policies.

#[path = "../tests/common/mod.rs"]
mod common;

mod flex_support;

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::retry_after;
use flex_support::{CLOCK_START, DAYS, request, send, summary};
use heatflex::service::ServiceSettings;
use serde_json::{Value, json};

const FLOODED_POINT: &str = "ean.871685900012636999";
const FLOOD_BUILDINGS: usize = 100;
const FLOOD_CLIENTS: usize = 16;
const QUIET_REQUESTS: usize = 100;

/// A client of a new account with a write token.
fn account(app: &common::TestApp, name: &str) -> reqwest::Client {
    let (ok, _, stderr) = common::heatflex(app, &["accounts", "create", name]);
    assert!(ok, "{stderr}");
    common::client_with_token(&common::token(app, name, "write"))
}

/// A building of the account `client` acts for on `point` (the operator assigned it `account`).
async fn building(
    app: &common::TestApp,
    (client, account): (&reqwest::Client, &str),
    point: &str,
) -> String {
    let r = app
        .put(
            &format!("/v1/congestion-points/{point}"),
            &json!({"account": account}),
        )
        .await;
    assert!(r.status().is_success(), "{}", r.status());
    let r = client
        .post(app.url("/v1/buildings"))
        .json(&json!({"name": "house", "congestion_point": point}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// The FlexRequest of `day` for the whole flooded point (no `building_id`).
fn point_request(day: usize) -> Value {
    let mut r = request("", day);
    let body = r.as_object_mut().unwrap();
    body.remove("building_id");
    body.insert("congestion_point".into(), json!(FLOODED_POINT));
    r
}

/// The quiet account's requests, timed, and the options they were offered.
async fn quiet_round(
    app: &common::TestApp,
    quiet: &reqwest::Client,
    id: &str,
) -> (Vec<f64>, usize) {
    let url = app.url("/v1/flex-requests");
    let mut ms = Vec::with_capacity(QUIET_REQUESTS);
    let mut offered = 0;
    for i in 0..QUIET_REQUESTS {
        let (took, options) = send(quiet, &url, &request(id, i)).await;
        ms.push(took);
        offered += options;
    }
    (ms, offered)
}

/// Queues an evaluation of one building, the RBC and `comfort` from `start` to `end`; its id,
/// or the refusal's status.
async fn queue_evaluation(
    app: &common::TestApp,
    client: &reqwest::Client,
    building: &str,
    (start, end): (&str, &str),
) -> Result<String, u16> {
    let r = client
        .post(app.url("/v1/evaluations"))
        .json(
            &json!({"building_id": building, "policies": ["rbc", "comfort"],
                      "start": start, "end": end}),
        )
        .send()
        .await
        .unwrap();
    if r.status() != 202 {
        return Err(r.status().as_u16());
    }
    Ok(r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned())
}

/// When the job at `url` started and ended, in seconds since `t0`, polled every 20 ms (waiting
/// as `Retry-After` says when the account is rate-limited, which coarsens the flooder's own
/// polls under `SPIN=1`).
async fn job_times(client: reqwest::Client, url: String, t0: Instant) -> (f64, f64) {
    let mut started = None;
    loop {
        let r = client.get(&url).send().await.unwrap();
        if let Some(wait) = retry_after(&r) {
            tokio::time::sleep(wait).await;
            continue;
        }
        let job: Value = r.json().await.unwrap();
        let t = t0.elapsed().as_secs_f64();
        let state = job["status"].as_str().unwrap();
        if state != "queued" {
            let started = *started.get_or_insert(t);
            if state != "running" {
                return (started, t);
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let app = common::spawn_app(
            &dir.path().join("bench.db"),
            Some(common::shipped_policies()),
            ServiceSettings {
                clock: heatflex::domain::Clock::starting_at(CLOCK_START.parse().unwrap()),
                ..ServiceSettings::default()
            },
        )
        .await;
        let quiet = account(&app, "quiet");
        let flooder = account(&app, "flooder");
        let quiet_building = building(&app, (&quiet, "quiet"), flex_support::POINT).await;
        let mut flood_buildings = Vec::new();
        for _ in 0..FLOOD_BUILDINGS {
            flood_buildings.push(building(&app, (&flooder, "flooder"), FLOODED_POINT).await);
        }
        let url = app.url("/v1/flex-requests");
        // Each day's first request makes its D-prognoses and warms its twins up.
        for day in 0..DAYS {
            send(&quiet, &url, &request(&quiet_building, day)).await;
        }
        let warm = Instant::now();
        send(&flooder, &url, &point_request(0)).await;
        println!(
            "the flooded point's first request (100 twins warmed up): {:.2} s",
            warm.elapsed().as_secs_f64()
        );

        let (idle, offered) = quiet_round(&app, &quiet, &quiet_building).await;
        let idle_p99 = {
            let mut s = idle.clone();
            s.sort_by(f64::total_cmp);
            flex_support::percentile(&s, 0.99)
        };
        summary("quiet account, idle", idle, offered);

        // The flood: its requests and their answers, counted by status. With SPIN=1 the flooder
        // ignores `Retry-After` and sends again at once.
        let spin = std::env::var("SPIN").is_ok_and(|v| v == "1");
        let flooding = Arc::new(AtomicBool::new(true));
        let in_flight = Arc::new(AtomicUsize::new(0));
        let clients: Vec<_> = (0..FLOOD_CLIENTS)
            .map(|c| {
                let (client, url, flooding, in_flight) = (
                    flooder.clone(),
                    url.clone(),
                    Arc::clone(&flooding),
                    Arc::clone(&in_flight),
                );
                tokio::spawn(async move {
                    let mut statuses = BTreeMap::<u16, usize>::new();
                    let mut n = c;
                    while flooding.load(Ordering::Relaxed) {
                        // The first day only: its D-prognoses and twins are warm.
                        in_flight.fetch_add(1, Ordering::Relaxed);
                        let r = client.post(&url).json(&point_request(n * DAYS)).send().await;
                        in_flight.fetch_sub(1, Ordering::Relaxed);
                        n += 1;
                        if let Ok(r) = r {
                            let status = r.status().as_u16();
                            *statuses.entry(status).or_default() += 1;
                            if let Some(wait) = retry_after(&r) {
                                if !spin {
                                    tokio::time::sleep(wait).await;
                                }
                                continue;
                            }
                            let _ = r.bytes().await;
                        }
                    }
                    statuses
                })
            })
            .collect();
        println!("the flooder ignores Retry-After: {spin}");
        let mut queued = Vec::new();
        let refused_at = loop {
            let season = ("2024-01-01", "2024-04-01");
            match queue_evaluation(&app, &flooder, &flood_buildings[queued.len()], season).await {
                Ok(id) => queued.push(id),
                Err(status) => break status,
            }
        };
        // A job behind the flooder's queue: the quiet account queues a fortnight at once; when
        // it starts, against how long each of the flooder's seasons runs (polled every 20 ms).
        let fortnight = ("2024-01-08", "2024-01-22");
        let quiet_job = queue_evaluation(&app, &quiet, &quiet_building, fortnight)
            .await
            .unwrap();
        let t0 = Instant::now();
        // Each job polled by its own task, so one account's rate limit does not delay the other's.
        let poll = |client: &reqwest::Client, id: &str| {
            let url = app.url(&format!("/v1/evaluations/{id}"));
            tokio::spawn(job_times(client.clone(), url, t0))
        };
        let flooder_polls: Vec<_> = queued.iter().map(|id| poll(&flooder, id)).collect();
        let (waited, _) = poll(&quiet, &quiet_job).await.unwrap();
        let mut flooder_jobs = Vec::new();
        for p in flooder_polls {
            flooder_jobs.push(p.await.unwrap());
        }
        let mut durations: Vec<f64> = flooder_jobs.iter().map(|(s, e)| e - s).collect();
        durations.sort_by(f64::total_cmp);
        let one_job = durations[durations.len() / 2];
        let flooder_after_quiet = flooder_jobs.iter().filter(|(s, _)| *s > waited).count();

        let (flooded, offered) = quiet_round(&app, &quiet, &quiet_building).await;
        let still_flooding = in_flight.load(Ordering::Relaxed);
        let flooded_p99 = {
            let mut s = flooded.clone();
            s.sort_by(f64::total_cmp);
            flex_support::percentile(&s, 0.99)
        };
        summary("quiet account, while the flooder floods", flooded, offered);
        println!(
            "the flooder's FlexRequests in flight when the quiet account's last one was answered: {still_flooding}"
        );

        flooding.store(false, Ordering::Relaxed);
        let mut statuses = BTreeMap::<u16, usize>::new();
        for c in clients {
            for (s, n) in c.await.unwrap() {
                *statuses.entry(s).or_default() += n;
            }
        }
        println!(
            "the flooder's FlexRequests by status: {statuses:?}; its evaluations: {} queued, then {refused_at}",
            queued.len()
        );
        println!(
            "the quiet account's p99 under the flood: {:.2}x its idle p99",
            flooded_p99 / idle_p99
        );
        println!(
            "the quiet account's evaluation started {waited:.2} s after it was queued, behind the flooder's {} queued first ({flooder_after_quiet} of them started after it); one of the flooder's seasons ran {one_job:.2} s (median)",
            queued.len()
        );
        app.stop().await;
    });
}
