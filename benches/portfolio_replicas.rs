//! A portfolio evaluation spread over replicas: `HOUSES` houses (1,000), their transmission, heat
//! capacity and tank spread around the study's house, the RBC over `DAYS` days from 1 January
//! 2024 (31), on PostgreSQL (a throw-away cluster on 127.0.0.1) with the release server binary,
//! each server with one evaluation worker on one thread (`--evaluation-threads 1`) and the
//! default shards of 50 buildings. Once on one replica and once on two replicas of one database,
//! and, for the most this machine's two cores give, once on one replica with two threads, in
//! turn, `RUNS` times (1), the three taking turns to go first; all give the same rows. Timed
//! from the job's POST to its `done` (polled every 200 ms; the median poll's own time is printed
//! too: a poll reads the job, whose spec holds every house). With `BEFORE` (the path of an
//! earlier build's `heatflex` binary) every run does the same with that build too, the two builds
//! taking turns to go first.
//!   cargo bench --bench portfolio_replicas
//!   HOUSES=200 DAYS=7 cargo bench --bench portfolio_replicas
//!   BEFORE=/path/to/earlier/heatflex RUNS=3 cargo bench --bench portfolio_replicas
//!   SERVER_LOG_DIR=/some/folder cargo bench --bench portfolio_replicas   (the servers' logs: a
//!   timeline of the shards)

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::{Duration, Instant};

use common::{SERVER_BINARY, ServerProcess, env_or, free_port, median, spread_house};
use serde_json::{Value, json};

/// Seconds from the POST of the portfolio to its end, the median seconds of a status poll while
/// it ran, and its rows.
async fn portfolio(
    (replicas, threads): (usize, usize),
    houses: usize,
    days: u32,
    (run, build, binary): (usize, usize, Option<&str>),
) -> (f64, f64, Value) {
    let dir = tempfile::tempdir().unwrap();
    let db =
        common::db::postgres_database(&format!("portfolio_{replicas}_{threads}_{run}_{build}"));
    let token = dir.path().join("admin-token");
    let mut env = vec![
        ("HEATFLEX_EVALUATION_THREADS", threads.to_string()),
        // Registering the fleet is set-up, not measured: past the account's request rate.
        ("HEATFLEX_ACCOUNT_REQUESTS_BURST", (2 * houses).to_string()),
    ];
    if let Some(binary) = binary {
        env.push((SERVER_BINARY, binary.to_owned()));
    }
    let mut servers = Vec::new();
    for _ in 0..replicas {
        servers.push(ServerProcess::launch_on(&db, &token, free_port(), &env).await);
    }
    let first = &servers[0];
    let mut ids = Vec::with_capacity(houses);
    for n in 0..houses {
        let made = first
            .post_json(
                "/v1/buildings",
                &json!({"name": format!("house {n}"), "congestion_point": common::CP,
                        "parameters": spread_house(n)}),
            )
            .await;
        ids.push(made["id"].clone());
    }
    let end =
        chrono::NaiveDate::from_ymd_opt(2024, 1, 1).unwrap() + chrono::Duration::days(days.into());
    let t = Instant::now();
    let job = first
        .post_json(
            "/v1/evaluations",
            &json!({"building_ids": ids, "policies": ["rbc"], "start": "2024-01-01",
                    "end": end.to_string()}),
        )
        .await;
    let id = job["id"].as_str().unwrap().to_owned();
    let mut polls = Vec::new();
    loop {
        let asked = Instant::now();
        let s = first.get_json(&format!("/v1/evaluations/{id}")).await;
        polls.push(asked.elapsed().as_secs_f64());
        match s["status"].as_str().unwrap() {
            "done" => break,
            "failed" | "cancelled" => panic!("{s}"),
            _ => tokio::time::sleep(Duration::from_millis(200)).await,
        }
    }
    let seconds = t.elapsed().as_secs_f64();
    let results = first
        .get_json(&format!("/v1/evaluations/{id}/results.json"))
        .await;
    // Rows without the building ids, which each database makes anew.
    let rows = results["portfolio"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["kpis"].clone())
        .collect();
    (seconds, median(polls), rows)
}

fn main() {
    let houses: usize = env_or("HOUSES", 1000);
    let days: u32 = env_or("DAYS", 31);
    let runs: usize = env_or("RUNS", 1);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    // One replica on one thread; two replicas on one thread each; and, for what this machine's
    // two cores give at best, one replica on two threads (the buildings split in-process).
    let setups = [(1, 1), (2, 1), (1, 2)];
    let before = std::env::var("BEFORE").ok();
    let builds: Vec<(&str, Option<&str>)> = std::iter::once(("this build", None))
        .chain(before.as_deref().map(|b| ("the earlier build", Some(b))))
        .collect();
    runtime.block_on(async {
        // times[build][setup]
        let mut times = vec![[Vec::new(), Vec::new(), Vec::new()]; builds.len()];
        let mut polls = vec![Vec::new(); builds.len()];
        for r in 0..runs {
            let mut rows = Vec::new();
            // The builds take turns going first.
            for turn in 0..builds.len() {
                let b = (turn + r) % builds.len();
                let (label, binary) = builds[b];
                // The setups take turns going first too: the first of a run may find the
                // machine in another state (the database's caches, the other load).
                for m in (0..setups.len()).map(|k| (k + r) % setups.len()) {
                    let setup = setups[m];
                    let (seconds, poll, made) =
                        portfolio(setup, houses, days, (r, b, binary)).await;
                    println!(
                        "run {r}, {label}: {houses} houses × {days} days (RBC) on {} replica(s) of {} thread(s): {seconds:.2} s (a status poll {:.1} ms)",
                        setup.0,
                        setup.1,
                        poll * 1e3
                    );
                    polls[b].push(poll);
                    times[b][m].push(seconds);
                    rows.push(made);
                }
            }
            assert!(rows.windows(2).all(|w| w[0] == w[1]), "every setup gives the same rows");
        }
        for (((label, _), times), polls) in builds.iter().zip(times).zip(polls) {
            // Run by run, too: the one-replica runs are the noisiest.
            let by_run: Vec<String> = times[0]
                .iter()
                .zip(&times[1])
                .map(|(one, two)| format!("{:.2}", one / two))
                .collect();
            let [one, two, threads] = times.map(median);
            println!(
                "{label}, medians over {runs} runs: one replica {one:.2} s, two replicas {two:.2} s ({:.2}x; run by run {}); one replica on two threads {threads:.2} s ({:.2}x); a status poll {:.1} ms",
                one / two,
                by_run.join(", "),
                one / threads,
                median(polls) * 1e3
            );
        }
    });
}
