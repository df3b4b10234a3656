//! Every day-ahead D-prognosis of a fleet: `HOUSES` houses (10,000) on `POINTS` congestion points
//! (20), their transmission, heat capacity and tank spread around the study's house, on the
//! server binary on a SQLite file with the shipped policies. A first server registers the houses
//! and makes each point's D-prognoses for 15 January 2024 (which persists every twin's day
//! start). A fresh server on the same file then makes each point's D-prognoses for 16 January
//! (`POST /v1/congestion-points/{point}/d-prognoses`, one point after the other), each twin
//! warmed up from its persisted start of the day before: timed in all. Once with the buildings
//! of a point run together (`--point-batch-buildings`, `BATCH`, 32) and once house by house
//! (`--point-batch-buildings 1`), in turn, `RUNS` times (1), the two taking turns to go first; both
//! make the same D-prognoses.
//! With `BEFORE` (the path of an earlier build's `heatflex` binary) the second mode is that
//! build's server with the points' buildings together, and the ratio is its time to this one's.
//!   cargo bench --bench day_ahead
//!   BEFORE=/tmp/heatflex-earlier RUNS=3 cargo bench --bench day_ahead
//!   HOUSES=2000 POINTS=4 cargo bench --bench day_ahead
//!   CLIENTS=2 cargo bench --bench day_ahead   (two points at a time)

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::{ServerProcess, earlier_build_or, env_or, free_port, median, spread_house};
use serde_json::{Value, json};

fn point(p: usize) -> String {
    format!("ean.87168590000{p:07}")
}

/// Every point's D-prognoses for `date`, `CLIENTS` (1) points at a time: seconds, and the sums'
/// powers in the points' order.
async fn day_ahead(server: &ServerProcess, points: usize, date: &str) -> (f64, Vec<Value>) {
    use futures_util::StreamExt;
    let clients: usize = env_or("CLIENTS", 1);
    let t = Instant::now();
    let sums = futures_util::stream::iter(0..points)
        .map(|p| async move {
            let made = server
                .post_json(
                    &format!("/v1/congestion-points/{}/d-prognoses", point(p)),
                    &json!({"period": date, "isp_duration": "PT15M"}),
                )
                .await;
            made["sum"]["isps"].clone()
        })
        .buffered(clients.max(1))
        .collect::<Vec<Value>>()
        .await;
    (t.elapsed().as_secs_f64(), sums)
}

async fn run(houses: usize, points: usize, env: &[(&str, String)]) -> (f64, f64, Vec<Value>) {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("fleet.db");
    let today = {
        let setup = ServerProcess::launch(&db, free_port(), env).await;
        for n in 0..houses {
            setup
                .post_json(
                    "/v1/buildings",
                    &json!({"name": format!("house {n}"), "congestion_point": point(n % points),
                            "parameters": spread_house(n)}),
                )
                .await;
        }
        day_ahead(&setup, points, "2024-01-15").await.0
    };
    let server = ServerProcess::launch(&db, free_port(), env).await;
    let (tomorrow, sums) = day_ahead(&server, points, "2024-01-16").await;
    println!("  starts of the next day: {}", day_starts(&server).await);
    (today, tomorrow, sums)
}

/// How the server's twins found their day starts (its cache-lookup counters), and the seconds
/// their runs took by kind.
async fn day_starts(server: &ServerProcess) -> String {
    let starts = [
        "persisted_day_start",
        "continued_day_start",
        "earlier_day_start",
    ];
    let mut found: Vec<String> = server
        .metric_samples("heatflex_cache_lookups_total")
        .await
        .into_iter()
        .filter(|l| starts.iter().any(|c| l.contains(&format!("cache=\"{c}\""))))
        .collect();
    let simulated = server
        .metric_samples("heatflex_twin_run_duration_seconds_sum")
        .await;
    found.extend(simulated.iter().map(|l| format!("seconds simulated {l}")));
    found.join(", ")
}

fn main() {
    let houses: usize = env_or("HOUSES", 10_000);
    let points: usize = env_or("POINTS", 20);
    let runs: usize = env_or("RUNS", 1);
    let batch: String = env_or("BATCH", "32".to_owned());
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    // Registering the fleet is set-up, not measured: past the account's request rate.
    let burst = ("HEATFLEX_ACCOUNT_REQUESTS_BURST", (2 * houses).to_string());
    let together = vec![("HEATFLEX_POINT_BATCH_BUILDINGS", batch), burst.clone()];
    let (other_label, other) = earlier_build_or(
        &together,
        (
            "house by house",
            vec![("HEATFLEX_POINT_BATCH_BUILDINGS", "1".to_owned()), burst],
        ),
    );
    let modes: [(&str, &[(&str, String)]); 2] = [("together", &together), (other_label, &other)];
    runtime.block_on(async {
        let mut tomorrow = [Vec::new(), Vec::new()];
        for r in 0..runs {
            let mut made = Vec::new();
            // The modes take turns going first (as in the congestion_point bench).
            let order = if r % 2 == 0 { [0, 1] } else { [1, 0] };
            for m in order {
                let (label, env) = modes[m];
                let (first, next, sums) = run(houses, points, env).await;
                println!(
                    "run {r}, {label}: {houses} houses on {points} points; the first day (full warm-ups) {first:.2} s, the next day from the persisted starts {next:.2} s ({:.0} houses/s)",
                    houses as f64 / next
                );
                tomorrow[m].push(next);
                made.push(sums);
            }
            assert_eq!(made[0], made[1], "both modes make the same D-prognoses");
        }
        let [together, by_house] = tomorrow.map(median);
        println!(
            "medians over {runs} runs: every day-ahead D-prognosis of {houses} houses together {together:.2} s, {other_label} {by_house:.2} s ({:.2}x)",
            by_house / together
        );
    });
}
