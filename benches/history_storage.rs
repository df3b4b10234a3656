//! What a building's meter history costs: one year of 15-minute intervals with every column
//! (35,040 rows) uploaded over real HTTP on loopback in uploads of one month each, then read back
//! at PT1H and P1D; prints the time of each and the bytes the rows take in the database (SQLite:
//! the file's pages after a checkpoint, against an empty one; PostgreSQL with
//! `HEATFLEX_TEST_DB=postgres`: the table with its key index and TOAST).

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use heatflex::service::ServiceSettings;
use serde_json::{Value, json};

/// The database's size in bytes.
async fn database_bytes(db: &heatflex::store::DatabaseUrl) -> i64 {
    let pool = common::raw_pool(db).await;
    let bytes = if db.connection_string().starts_with("postgres") {
        sqlx::query_scalar("SELECT CAST(pg_total_relation_size('meter_intervals') AS BIGINT)")
            .fetch_one(&pool)
            .await
            .unwrap()
    } else {
        sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
            .execute(&pool)
            .await
            .unwrap();
        let pages: i64 = sqlx::query_scalar("SELECT page_count FROM pragma_page_count")
            .fetch_one(&pool)
            .await
            .unwrap();
        let size: i64 = sqlx::query_scalar("SELECT page_size FROM pragma_page_size")
            .fetch_one(&pool)
            .await
            .unwrap();
        pages * size
    };
    pool.close().await;
    bytes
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
            None,
            ServiceSettings {
                history_retention_days: None,
                clock: heatflex::domain::Clock::starting_at("2025-01-02T00:00:00Z".parse().unwrap()),
                ..ServiceSettings::default()
            },
        )
        .await;
        let r = app
            .post(
                "/v1/buildings",
                &json!({"name": "house", "congestion_point": "ean.871685900012636543"}),
            )
            .await;
        let id = r.json::<Value>().await.unwrap()["id"]
            .as_str()
            .unwrap()
            .to_owned();
        let before = database_bytes(&app.db).await;
        let start: chrono::DateTime<chrono::Utc> = "2023-12-31T23:00:00Z".parse().unwrap();
        let rows = 366 * 96;
        let mut upload_ms = Vec::new();
        for month in 0..12 {
            let mut csv =
                String::from("time,electricity_kwh,indoor_c,outdoor_c,tank_c,supply_c,heat_kwh\n");
            for i in (month * rows / 12)..((month + 1) * rows / 12) {
                let t = start + chrono::Duration::minutes(15 * i as i64);
                let phase = (i % 96) as f64 / 96.0 * std::f64::consts::TAU;
                csv.push_str(&format!(
                    "{},{:.3},{:.2},{:.1},{:.2},{:.2},{:.3}\n",
                    t.to_rfc3339(),
                    0.4 + 0.2 * phase.sin(),
                    21.0 + 0.3 * phase.cos(),
                    -3.0 + 4.0 * phase.sin(),
                    42.0 + 3.0 * phase.cos(),
                    38.0 + 2.0 * phase.sin(),
                    1.2 + 0.5 * phase.sin()
                ));
            }
            let t = Instant::now();
            let r = app
                .client
                .post(app.url(&format!("/v1/buildings/{id}/history")))
                .header("content-type", "text/csv")
                .body(csv)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
            upload_ms.push(t.elapsed().as_secs_f64() * 1000.0);
        }
        let after = database_bytes(&app.db).await;
        upload_ms.sort_by(f64::total_cmp);
        println!(
            "one building-year of 15-minute intervals, every column: {rows} rows in 12 monthly uploads, median {:.0} ms each",
            upload_ms[6]
        );
        let read = |resolution: &str| {
            let url = app.url(&format!(
                "/v1/buildings/{id}/history?from=2023-12-31T23:00:00Z&to=2024-12-31T23:00:00Z&resolution={resolution}"
            ));
            let client = app.client.clone();
            async move {
                let t = Instant::now();
                let r = client.get(url).send().await.unwrap();
                assert_eq!(r.status(), 200);
                let body: Value = r.json().await.unwrap();
                (t.elapsed().as_secs_f64() * 1000.0, body["intervals"].as_array().unwrap().len())
            }
        };
        for resolution in ["PT1H", "P1D"] {
            let (ms, n) = read(resolution).await;
            println!("the year read at {resolution}: {n} intervals in {ms:.0} ms");
        }
        let backend = if app.db.connection_string().starts_with("postgres") {
            "PostgreSQL (table, key index, TOAST)"
        } else {
            "SQLite (file pages after a checkpoint)"
        };
        println!(
            "{backend}: {:.1} MB per building-year, {:.0} bytes per row",
            (after - before) as f64 / 1e6,
            (after - before) as f64 / rows as f64
        );
        app.stop().await;
    });
}
