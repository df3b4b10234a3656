//! Memory per registered building, with the twins' caches at stated sizes: the server binary on
//! a SQLite file, `BUILDINGS` houses (200) each on its own congestion point, each answered one
//! FlexRequest (its twin warmed up, its baseline run, its options' fork point and its options
//! cached). Prints the server's resident set (VmRSS) after one house (the policies' sessions and
//! the data loaded) and after all of them, the growth per building and the peak (VmHWM), once
//! with the default cache sizes and once with small ones (`--twin-cache-*` 64 / 16 / 8 / 8),
//! where the caches are full after a few dozen houses and what is left per building is what its
//! records cost.
//!   cargo bench --bench memory
//!   BUILDINGS=500 cargo bench --bench memory

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use common::{ServerProcess, env_or, flex_request_for, free_port, resident_kib};
use serde_json::json;

/// Registers house `n` on its own congestion point and answers one FlexRequest for it.
async fn house(server: &ServerProcess, n: usize) {
    let point = format!("ean.87168590001{n:05}");
    let building = server
        .post_json(
            "/v1/buildings",
            &json!({"name": format!("House {n}"), "congestion_point": point}),
        )
        .await;
    let id = building["id"].as_str().unwrap();
    let mut request = flex_request_for(id);
    request["congestion_point"] = json!(point);
    let r = server
        .client
        .post(server.url("/v1/flex-requests"))
        .json(&request)
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success(), "{}", r.text().await.unwrap());
}

fn main() {
    let buildings: usize = env_or("BUILDINGS", 200);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    let small = [
        ("HEATFLEX_TWIN_CACHE_STARTS", "64".to_owned()),
        ("HEATFLEX_TWIN_CACHE_BASELINES", "16".to_owned()),
        ("HEATFLEX_TWIN_CACHE_FORKS", "8".to_owned()),
        ("HEATFLEX_TWIN_CACHE_OPTIONS", "8".to_owned()),
    ];
    let settings: [(&str, &[(&str, String)]); 2] = [
        ("default caches (16,384 / 512 / 128 / 512)", &[]),
        ("small caches (64 / 16 / 8 / 8)", &small),
    ];
    runtime.block_on(async {
        for (label, env) in settings {
            let dir = tempfile::tempdir().unwrap();
            let server = ServerProcess::launch(&dir.path().join("h.db"), free_port(), env).await;
            let pid = server.child.id();
            let t = Instant::now();
            house(&server, 0).await;
            let first = resident_kib(pid, "VmRSS:");
            for n in 1..buildings {
                house(&server, n).await;
            }
            let last = resident_kib(pid, "VmRSS:");
            let peak = resident_kib(pid, "VmHWM:");
            println!(
                "{label}: {buildings} buildings in {:.0} s; RSS {:.1} MiB after one, {:.1} MiB after all, {:.1} KiB per building; peak {:.1} MiB",
                t.elapsed().as_secs_f64(),
                first as f64 / 1024.0,
                last as f64 / 1024.0,
                (last as f64 - first as f64) / (buildings - 1) as f64,
                peak as f64 / 1024.0
            );
            drop(server);
        }
    });
}
