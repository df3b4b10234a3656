//! Settling a month: 1,000 buildings with January 2024's 15-minute meter history (31 days × 96
//! intervals each), 10 % of their building-days ordered (3,100 orders), and the month's statement
//! (`GET /v1/settlements?month=2024-01`) read over real HTTP on loopback; prints the median of
//! three reads and the time per order. Each order is a real offer's: one FlexRequest answered by
//! the service for the first building, then stored again for every ordered building-day with ids,
//! building and day of its own (the settlement reads what it would read of any order).
//! `HEATFLEX_TEST_DB=postgres` runs it on PostgreSQL.

#[path = "../tests/common/mod.rs"]
mod common;

use std::time::Instant;

use chrono::{Duration, NaiveDate, TimeZone, Utc};
use heatflex::domain::Owner;
use heatflex::domain::history::{MeterBatch, read_csv};
use heatflex::service::ServiceSettings;
use heatflex::store::{FlexRequestRecords, History, Records, Store};
use serde_json::{Value, json};

const BUILDINGS: usize = 1_000;
const DAYS: u32 = 31;
/// A building-day is ordered when (building + day) is a multiple of this: 10 %.
const ORDERED_EVERY: usize = 10;

fn id() -> String {
    uuid::Uuid::new_v4().to_string()
}

fn main() {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let dir = tempfile::tempdir().unwrap();
        let db_path = dir.path().join("bench.db");
        // One real offer and order for the first building, on the tests' clock (the evening
        // before 15 January 2024).
        let app = common::spawn_app(&db_path, Some(common::shipped_policies()), ServiceSettings::default()).await;
        let first = app
            .post_json(
                "/v1/buildings",
                &json!({"name": "Villa 0", "congestion_point": common::CP, "policy": "rbc"}),
            )
            .await;
        let first_id = first["id"].as_str().unwrap().to_owned();
        let answer = app
            .post_json("/v1/flex-requests", &common::flex_request_for(&first_id))
            .await;
        let offer = &answer["offer"];
        let order = app
            .post_json(
                "/v1/flex-orders",
                &json!({"flex_offer_id": offer["id"], "option_reference": offer["options"][0]["option_reference"],
                        "order_reference": "template"}),
            )
            .await;
        app.stop().await;

        let url = common::db::database(&db_path);
        let store = Store::open(&url).await.unwrap();
        let owner = Owner::local();
        let template = store
            .flex_request(&owner, answer["id"].as_str().unwrap())
            .await
            .unwrap()
            .unwrap();
        let prognosis = store
            .prognosis(&owner, offer["d_prognosis_id"].as_str().unwrap())
            .await
            .unwrap()
            .unwrap();
        let template_order = store
            .order(&owner, order["id"].as_str().unwrap())
            .await
            .unwrap()
            .unwrap();
        let building = store.building(&owner, &first_id).await.unwrap().unwrap();

        let started = Instant::now();
        // The template order is one of the month's too.
        let mut orders = 1;
        for b in 0..BUILDINGS {
            let building_id = if b == 0 {
                first_id.clone()
            } else {
                let mut copy = building.clone();
                copy.id = id();
                copy.name = format!("Villa {b}");
                copy.congestion_point = format!("ean.8716859000126366{:02}", b % 50);
                store.insert_building(&owner, &copy, true).await.unwrap();
                copy.id
            };
            // The month's meter history: the D-prognosis's profile, every day.
            let day0 = chrono_tz::Europe::Stockholm
                .with_ymd_and_hms(2024, 1, 1, 0, 0, 0)
                .unwrap()
                .with_timezone(&Utc);
            let mut csv = String::from("time,electricity_kwh\n");
            for k in 0..(DAYS as i64 * 96) {
                let w = prognosis.isps[(k % 96) as usize].power.max(0) as f64;
                let t = day0 + Duration::minutes(15 * k);
                csv.push_str(&format!("{},{:.4}\n", t.to_rfc3339(), w * 0.25 / 1000.0));
            }
            let batch = MeterBatch::parse(
                read_csv(csv.as_bytes()).unwrap(),
                Some(900),
                "2024-02-02T00:00:00Z".parse().unwrap(),
            )
            .unwrap();
            store.upsert_intervals(&owner, &building_id, &batch).await.unwrap();
            for day in 1..=DAYS {
                if !(b + day as usize).is_multiple_of(ORDERED_EVERY) {
                    continue;
                }
                let period = NaiveDate::from_ymd_opt(2024, 1, day).unwrap();
                let (request_id, offer_id, prognosis_id) = (id(), id(), id());
                let mut request = template.request.clone();
                request.message_id = id();
                request.period = period;
                request.building_id = Some(building_id.clone());
                let mut answered = template.answer.clone();
                answered.id = request_id.clone();
                answered.response.flex_request_message_id = request.message_id.clone();
                answered.d_prognosis_id = Some(prognosis_id.clone());
                let mut o = answered.offer.clone().unwrap();
                o.id = offer_id.clone();
                o.flex_request_id = request_id.clone();
                o.d_prognosis_id = prognosis_id.clone();
                o.building_id = building_id.clone();
                o.buildings = vec![building_id.clone()];
                o.period = period;
                o.congestion_point = format!("ean.8716859000126366{:02}", b % 50);
                if b == 0 {
                    o.congestion_point = common::CP.into();
                }
                request.congestion_point = o.congestion_point.clone();
                answered.offer = Some(o);
                let mut p = prognosis.clone();
                p.id = prognosis_id;
                p.building_id = building_id.clone();
                p.period = period;
                p.congestion_point = request.congestion_point.clone();
                store
                    .insert_flex_request(
                        &owner,
                        &FlexRequestRecords {
                            sender: "api".into(),
                            building_id: building_id.clone(),
                            request,
                            answer: answered,
                            new_prognoses: vec![p],
                        },
                    )
                    .await
                    .unwrap();
                let mut ordered = template_order.clone();
                ordered.id = id();
                ordered.flex_offer_id = offer_id;
                ordered.order_reference = format!("order-{b}-{day}");
                store
                    .insert_order(&owner, &ordered, period, &[])
                    .await
                    .unwrap();
                orders += 1;
            }
        }
        store.close().await;
        println!(
            "setup: {BUILDINGS} buildings, {} intervals, {} orders stored in {:.1} s",
            BUILDINGS * DAYS as usize * 96,
            orders - 1,
            started.elapsed().as_secs_f64()
        );

        let app = common::spawn_app(
            &db_path,
            Some(common::shipped_policies()),
            ServiceSettings {
                history_retention_days: None,
                clock: heatflex::domain::Clock::starting_at("2024-02-02T00:00:00Z".parse().unwrap()),
                ..ServiceSettings::default()
            },
        )
        .await;
        let mut seconds = Vec::new();
        for _ in 0..3 {
            let t = Instant::now();
            let statement: Value = app.get_json("/v1/settlements?month=2024-01").await;
            seconds.push(t.elapsed().as_secs_f64());
            let listed = statement["orders"].as_array().unwrap();
            assert_eq!(listed.len(), orders, "every order of the month");
            assert!(
                listed.iter().all(|o| o["totals"]["coverage"] == 1.0),
                "every ISP covered by the history"
            );
        }
        seconds.sort_by(f64::total_cmp);
        let median = seconds[1];
        println!(
            "statement of 2024-01 ({orders} orders, {BUILDINGS} buildings): median {median:.2} s of 3 ({:.2}–{:.2} s), {:.2} ms an order",
            seconds[0],
            seconds[2],
            median * 1000.0 / orders as f64
        );
        app.stop().await;
    });
}
