//! Sizing of a deployment, in one run, each setup on fresh databases with the shipped policies
//! and the release binary as separate server processes on 127.0.0.1 (as they would be deployed):
//! - FlexRequests (the latency bench's request and checks: one day, PT15M, 16 requested ISPs,
//!   the default options) from eight concurrent clients, steady state (each replica has made each day's twin
//!   once, untimed), 1,600 requests spread over the replicas: requests/s, p50, p99;
//! - season evaluations (RBC and `comfort`, Jan–Mar, one building each) queued at once and run
//!   by the replicas' evaluation workers: building-seasons per minute;
//!
//! for SQLite with one server (the main command), PostgreSQL with one, PostgreSQL with two, and
//! PostgreSQL with one server running two evaluation jobs at once.
//! Everything shares this machine's cores (servers, PostgreSQL, the load client): divide by the
//! cores for per-core figures.

#[path = "../tests/common/mod.rs"]
mod common;
mod flex_support;

use std::time::{Duration, Instant};

use common::{ServerProcess, free_port};
use flex_support::{DAYS, percentile, request, send};
use heatflex::store::DatabaseUrl;
use serde_json::json;

const CLIENTS: usize = 8;
const REQUESTS: usize = 1600;
const EVALUATIONS: usize = 12;

struct Setup {
    label: &'static str,
    servers: Vec<ServerProcess>,
}

async fn start(
    label: &'static str,
    db: &DatabaseUrl,
    replicas: usize,
    evaluation_workers: usize,
    dir: &std::path::Path,
) -> Setup {
    let token = dir.join(format!("{label}.admin-token").replace([' ', ','], "-"));
    let env = [
        (
            "HEATFLEX_EVALUATION_WORKERS",
            evaluation_workers.to_string(),
        ),
        ("HEATFLEX_CLOCK_START", flex_support::CLOCK_START.to_owned()),
    ];
    let mut servers = Vec::new();
    for _ in 0..replicas {
        servers.push(ServerProcess::launch_on(db, &token, free_port(), &env).await);
    }
    Setup { label, servers }
}

/// Requests/s of eight clients in the steady state.
async fn flex_requests(setup: &Setup) -> f64 {
    let building = setup.servers[0].register_building().await;
    // Each replica makes each day's twin (and the first its D-prognosis) before the clock runs.
    for server in &setup.servers {
        for day in 0..DAYS {
            server
                .post_json("/v1/flex-requests", &request(&building, day))
                .await;
        }
    }
    let started = Instant::now();
    let tasks: Vec<_> = (0..CLIENTS)
        .map(|c| {
            let server = &setup.servers[c % setup.servers.len()];
            let (client, url, building) = (
                server.client.clone(),
                server.url("/v1/flex-requests"),
                building.clone(),
            );
            tokio::spawn(async move {
                let mut ms = Vec::new();
                for i in 0..REQUESTS / CLIENTS {
                    let (elapsed, _) = send(&client, &url, &request(&building, c * 1000 + i)).await;
                    ms.push(elapsed);
                }
                ms
            })
        })
        .collect();
    let mut ms = Vec::new();
    for t in tasks {
        ms.extend(t.await.unwrap());
    }
    let elapsed = started.elapsed().as_secs_f64();
    ms.sort_by(f64::total_cmp);
    let rate = ms.len() as f64 / elapsed;
    println!(
        "{}: FlexRequests, {CLIENTS} clients: {rate:.0} requests/s ({} in {elapsed:.2} s), p50 {:.1} ms, p99 {:.1} ms",
        setup.label,
        ms.len(),
        percentile(&ms, 0.5),
        percentile(&ms, 0.99)
    );
    rate
}

/// Building-seasons per minute of the replicas' evaluation workers.
async fn evaluations(setup: &Setup) -> f64 {
    let started = Instant::now();
    let mut jobs = Vec::new();
    for i in 0..EVALUATIONS {
        let server = &setup.servers[i % setup.servers.len()];
        let building = server.register_building().await;
        let job = server
            .post_json(
                "/v1/evaluations",
                &json!({"building_id": building, "policies": ["rbc", "comfort"], "start": "2024-01-01", "end": "2024-04-01"}),
            )
            .await;
        jobs.push(job["id"].as_str().unwrap().to_owned());
    }
    let mut seasons = 0;
    for id in &jobs {
        let server = &setup.servers[0];
        loop {
            let status = server.get_json(&format!("/v1/evaluations/{id}")).await;
            match status["status"].as_str().unwrap() {
                "done" => {
                    seasons += status["results"]["policies"].as_array().unwrap().len();
                    break;
                }
                "queued" | "running" => tokio::time::sleep(Duration::from_millis(50)).await,
                other => panic!("evaluation {id}: {other}: {status}"),
            }
        }
    }
    let minutes = started.elapsed().as_secs_f64() / 60.0;
    let rate = seasons as f64 / minutes;
    println!(
        "{}: evaluations: {rate:.0} building-seasons/min ({seasons} in {:.1} s)",
        setup.label,
        minutes * 60.0
    );
    rate
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        println!("cores: {cores} (shared by the servers, PostgreSQL and the load client)");
        let mut rows = Vec::new();
        for (label, backend, replicas, workers) in [
            ("SQLite, 1 replica", "sqlite", 1, 1),
            ("PostgreSQL, 1 replica", "postgres", 1, 1),
            ("PostgreSQL, 2 replicas", "postgres", 2, 1),
            ("PostgreSQL, 1 replica, 2 evaluation workers", "postgres", 1, 2),
        ] {
            let db = match backend {
                "sqlite" => DatabaseUrl::sqlite(dir.path().join("sizing.db")),
                _ => common::db::postgres_database(&format!(
                    "sizing_{}",
                    uuid::Uuid::new_v4().simple()
                )),
            };
            let setup = start(label, &db, replicas, workers, dir.path()).await;
            let requests = flex_requests(&setup).await;
            let seasons = evaluations(&setup).await;
            rows.push((label, requests, seasons));
            drop(setup);
        }
        println!("\n| setup | FlexRequests/s | per core | building-seasons/min | per core |");
        println!("|---|---:|---:|---:|---:|");
        for (label, requests, seasons) in &rows {
            println!(
                "| {label} | {requests:.0} | {:.0} | {seasons:.0} | {:.0} |",
                requests / cores as f64,
                seasons / cores as f64
            );
        }
        let (sqlite, postgres) = (rows[0], rows[1]);
        println!(
            "PostgreSQL against SQLite, one replica: {:.2}x the requests/s, {:.2}x the building-seasons/min",
            postgres.1 / sqlite.1,
            postgres.2 / sqlite.2
        );
        println!(
            "two replicas against one, PostgreSQL: {:.2}x the requests/s, {:.2}x the building-seasons/min",
            rows[2].1 / postgres.1,
            rows[2].2 / postgres.2
        );
    });
}
