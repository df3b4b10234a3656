//! A FlexRequest for a whole congestion point: `HOUSES` houses (500) on one point, their
//! transmission, heat capacity and tank spread around the study's house, answered by the server
//! binary on a SQLite file with the shipped policies, once with the point's buildings simulated
//! together (the default) and once house by house (`--point-batch-buildings 1`), in turn, `RUNS`
//! times (4), the two modes taking turns to go first (whichever goes first answers cold slower:
//! `BEFORE` set to a copy of this build's own binary showed 13 % with a fixed order). For each run: a first server registers the houses and makes the point's day-ahead
//! D-prognoses (which persists each twin's day start); a fresh server on the same file then
//! answers the point's FlexRequest cold (its caches empty, the day starts read from the database)
//! and `REPEATS` (3) more with new message ids (repeated). Prints each run, the medians, and the
//! ratio of the house-by-house medians to the batched ones; both modes must offer the same.
//! `BATCH` sets `--point-batch-buildings` of the batched mode (32); the fork cache holds every
//! house's fork point (`--twin-cache-forks` 2 × `HOUSES`); a repeated request gets every house's
//! options from the option cache (`--twin-cache-options`, 512 houses by default) and must offer
//! what the first did. With `BEFORE` (the path of an earlier build's `heatflex` binary) the second mode is
//! that build's server with the point's buildings together, and the ratios are its times to this
//! one's.
//!   cargo bench --bench congestion_point
//!   HOUSES=100 RUNS=1 cargo bench --bench congestion_point

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::{
    CP, ServerProcess, earlier_build_or, env_or, flex_request_for, free_port, median, spread_house,
};
use serde_json::{Value, json};

fn request(houses: usize) -> Value {
    let mut request = flex_request_for("");
    request.as_object_mut().unwrap().remove("building_id");
    request["isps"][0]["min_power"] = json!(-3000 * houses as i64);
    request["isps"][0]["max_power"] = json!(-500 * houses as i64);
    request
}

/// One FlexRequest: seconds, and the options' powers (to compare the modes).
async fn answer(server: &ServerProcess, houses: usize) -> (f64, Value) {
    let t = Instant::now();
    let r = server
        .client
        .post(server.url("/v1/flex-requests"))
        .json(&request(houses))
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.status());
    let answer: Value = r.json().await.unwrap();
    let s = t.elapsed().as_secs_f64();
    assert_eq!(answer["response"]["result"], "Accepted", "{answer}");
    let powers: Vec<Value> = answer["offer"]["options"]
        .as_array()
        .map(|options| options.iter().map(|o| o["isps"].clone()).collect())
        .unwrap_or_default();
    (s, Value::Array(powers))
}

/// One run of one mode: (cold s, median repeated s, the cold answer's option powers).
async fn run(houses: usize, repeats: usize, env: &[(&str, String)]) -> (f64, f64, Value) {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("point.db");
    {
        let setup = ServerProcess::launch(&db, free_port(), env).await;
        for n in 0..houses {
            setup
                .post_json(
                    "/v1/buildings",
                    &json!({"name": format!("house {n}"), "congestion_point": CP,
                            "parameters": spread_house(n)}),
                )
                .await;
        }
        setup
            .post_json(
                &format!("/v1/congestion-points/{CP}/d-prognoses"),
                &json!({"period": "2024-01-15", "isp_duration": "PT15M"}),
            )
            .await;
    }
    let server = ServerProcess::launch(&db, free_port(), env).await;
    let (cold, powers) = answer(&server, houses).await;
    let simulated = server
        .metric_samples("heatflex_twin_run_duration_seconds_sum")
        .await;
    println!(
        "  the cold request's runs, seconds by kind: {}",
        simulated.join(", ")
    );
    let mut repeated = Vec::new();
    for _ in 0..repeats {
        let (s, again) = answer(&server, houses).await;
        assert_eq!(
            again, powers,
            "a repeated request offers what the first did"
        );
        repeated.push(s);
    }
    (cold, median(repeated), powers)
}

fn main() {
    let houses: usize = env_or("HOUSES", 500);
    let runs: usize = env_or("RUNS", 4);
    let repeats: usize = env_or("REPEATS", 3);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let batch: String = env_or("BATCH", "32".to_owned());
    // Every house's fork point stays in the cache between the requests (128 by default).
    let forks = ("HEATFLEX_TWIN_CACHE_FORKS", (2 * houses).to_string());
    let together = vec![
        ("HEATFLEX_POINT_BATCH_BUILDINGS", batch.clone()),
        forks.clone(),
    ];
    let (other_label, other) = earlier_build_or(
        &together,
        (
            "house by house",
            vec![("HEATFLEX_POINT_BATCH_BUILDINGS", "1".to_owned()), forks],
        ),
    );
    let modes: [(&str, &[(&str, String)]); 2] = [("together", &together), (other_label, &other)];
    runtime.block_on(async {
        let mut figures = vec![(Vec::new(), Vec::new()); 2];
        for r in 0..runs {
            let mut offered = Vec::new();
            // The modes take turns going first: run by run, the one that goes first answered
            // cold about 13 % slower, the same binary against itself included.
            let order = if r % 2 == 0 { [0, 1] } else { [1, 0] };
            for m in order {
                let (label, env) = modes[m];
                let (cold, repeated, powers) = run(houses, repeats, env).await;
                println!(
                    "run {r}, {label}: {houses} houses, cold {cold:.3} s, repeated {repeated:.3} s (median of {repeats}), {} options",
                    powers.as_array().map_or(0, Vec::len)
                );
                figures[m].0.push(cold);
                figures[m].1.push(repeated);
                offered.push(powers);
            }
            assert_eq!(offered[0], offered[1], "both modes offer the same");
        }
        let [(cold, repeated), (cold_each, repeated_each)] =
            <[_; 2]>::try_from(figures).unwrap();
        let (cold, repeated) = (median(cold), median(repeated));
        let (cold_each, repeated_each) = (median(cold_each), median(repeated_each));
        println!(
            "medians over {runs} runs, {houses} houses on one point: together cold {cold:.3} s, repeated {repeated:.3} s; {other_label} cold {cold_each:.3} s, repeated {repeated_each:.3} s; {other_label} / together: cold {:.2}x, repeated {:.2}x",
            cold_each / cold,
            repeated_each / repeated
        );
    });
}
