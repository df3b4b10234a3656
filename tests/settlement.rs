//! Settlement over real HTTP: an evening order of 15 January 2024 settled from the building's
//! posted meter history against the D-prognosis its offer refers to (frozen: a later D-prognosis
//! of the day and an UPDATE leave it as it was), under the default contract and then under the
//! DSO's own; the month's statement as JSON and CSV; bad input named by field.

mod common;

use common::app_at;
use reqwest::StatusCode;
use serde_json::{Value, json};

async fn problem_field(r: reqwest::Response, status: StatusCode) -> Value {
    assert_eq!(r.status(), status);
    assert_eq!(
        r.headers()["content-type"].to_str().unwrap(),
        "application/problem+json"
    );
    r.json::<Value>().await.unwrap()["field"].clone()
}

/// The day's meter history in 15-minute intervals: `power_w(isp)` in each of the 96 ISPs of
/// 15 January 2024 in Stockholm (from 23:00 UTC the day before).
fn day_history(power_w: impl Fn(i64) -> f64) -> Value {
    let start: chrono::DateTime<chrono::Utc> = "2024-01-14T23:00:00Z".parse().unwrap();
    let rows: Vec<Value> = (1..=96)
        .map(|n| {
            let t = start + chrono::Duration::minutes(15 * (n - 1));
            json!({"time": t.to_rfc3339(), "electricity_kwh": power_w(n).max(0.0) * 0.25 / 1000.0})
        })
        .collect();
    json!({"interval": "PT15M", "rows": rows})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_order_is_settled_from_the_meter_history_against_its_frozen_baseline() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_at(&dir, None).await;
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Ek", "congestion_point": common::CP, "policy": "rbc"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let answer = app
        .post_json("/v1/flex-requests", &common::flex_request_for(&id))
        .await;
    let offer = &answer["offer"];
    let option = &offer["options"][0];
    let order = app
        .post_json(
            "/v1/flex-orders",
            &json!({"flex_offer_id": offer["id"], "option_reference": option["option_reference"],
                    "order_reference": "evening"}),
        )
        .await;
    let path = format!(
        "/v1/flex-orders/{}/settlement",
        order["id"].as_str().unwrap()
    );

    // Before the day: nothing covered, nothing delivered, nothing earned.
    let before = app.get_json(&path).await;
    assert_eq!(before["totals"]["coverage"], 0.0, "{before}");
    assert_eq!(before["totals"]["price"], 0.0);
    assert_eq!(before["totals"]["complete"], false);
    assert_eq!(before["contract"]["price_mode"], "lump_sum");
    assert_eq!(before["contract"]["meter_boundary"], "heat_pump");
    assert_eq!(before["d_prognosis_id"], offer["d_prognosis_id"]);
    // The baseline is the offer's D-prognosis, ISP by ISP.
    let prognosis = app
        .get_json(&format!(
            "/v1/d-prognoses/{}",
            offer["d_prognosis_id"].as_str().unwrap()
        ))
        .await;
    let powers: Vec<i64> = prognosis["isps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["power"].as_i64().unwrap())
        .collect();
    let isps = before["isps"].as_array().unwrap().clone();
    assert!(!isps.is_empty());
    for isp in &isps {
        let n = isp["start"].as_i64().unwrap();
        assert_eq!(
            isp["baseline_w"].as_f64().unwrap() as i64,
            powers[n as usize - 1]
        );
        assert!(isp["actual_w"].is_null() && isp["source"].is_null());
    }

    // A later D-prognosis of the same day (a revision the DSO would receive) leaves the baseline
    // as it was, and the store refuses to revise one in place.
    let revised = app
        .post_json(
            &format!("/v1/buildings/{id}/d-prognoses"),
            &json!({"period": "2024-01-15", "isp_duration": "PT15M",
                    "isps": (1..=96).map(|n| json!({"start": n, "power": 4321})).collect::<Vec<_>>()}),
        )
        .await;
    assert_ne!(revised["id"], offer["d_prognosis_id"]);
    let url = common::db::database(&dir.path().join("heatflex.db"));
    let pool = common::raw_pool(&url).await;
    let refused = sqlx::query("UPDATE d_prognoses SET body = '{}' WHERE id = $1")
        .bind(offer["d_prognosis_id"].as_str().unwrap())
        .execute(&pool)
        .await;
    assert!(
        refused
            .unwrap_err()
            .to_string()
            .contains("never revised in place"),
        "an UPDATE of a D-prognosis is refused"
    );
    pool.close().await;
    app.stop().await;

    // The day after: the history is in.
    let app = app_at(&dir, Some("2024-01-16T06:00:00Z")).await;
    let ordered: std::collections::HashMap<i64, (f64, f64)> = isps
        .iter()
        .map(|i| {
            (
                i["start"].as_i64().unwrap(),
                (
                    i["baseline_w"].as_f64().unwrap(),
                    i["ordered_w"].as_f64().unwrap(),
                ),
            )
        })
        .collect();
    let history = format!("/v1/buildings/{id}/history");
    // A perfect delivery: baseline plus ordered in every ordered ISP.
    let perfect = day_history(|n| match ordered.get(&n) {
        Some((b, f)) => b + f,
        None => powers[n as usize - 1] as f64,
    });
    assert_eq!(app.post(&history, &perfect).await.status(), StatusCode::OK);
    let settled = app.get_json(&path).await;
    let t = &settled["totals"];
    assert!(t["delivered_energy_share"].as_f64().unwrap() >= 0.99, "{t}");
    assert_eq!(t["deficiency_kwh"], 0.0, "{t}");
    assert_eq!(t["coverage"], 1.0);
    assert_eq!(t["complete"], true);
    assert_eq!(t["price"], order["price"], "lump sum: the order's price");
    assert_eq!(t["net"], order["price"]);
    assert!(
        settled["isps"]
            .as_array()
            .unwrap()
            .iter()
            .all(|i| i["source"] == "meter")
    );

    // The day is over, so the shortfall is explained with the ex-post baseline. Nothing the
    // frozen baseline was made from has changed (no measurement, no weather): the re-run equals
    // it, there is no forecast error, and a perfect delivery leaves nothing to explain.
    let x = &settled["explanation"];
    assert_eq!(x["forecast_error_kwh"], 0.0, "{x}");
    assert_eq!(x["ex_post_baseline_kwh"], x["frozen_baseline_kwh"], "{x}");
    assert!(x["shortfall_kwh"].as_f64().unwrap().abs() < 1e-3, "{x}");
    assert_eq!(x["isps"].as_array().unwrap().len(), isps.len());
    assert!(
        x["inputs"][0]["weather"]
            .as_str()
            .unwrap()
            .contains("typical"),
        "{x}"
    );
    // The day turned out 12 K colder than the typical one: the house would have used more, so
    // the frozen baseline understated it; forecast error and non-delivery still add up to the
    // shortfall, and the money stays on the frozen baseline.
    let ghi: Vec<f64> = (0..24)
        .map(|h| if (9..=14).contains(&h) { 80.0 } else { 0.0 })
        .collect();
    let r = app
        .put(
            "/v1/weather/stockholm-arlanda/2024-01-15?kind=observed",
            &json!({"outdoor_c": vec![-15.0; 24], "ghi_w_m2": ghi}),
        )
        .await;
    assert_eq!(
        r.status(),
        StatusCode::CREATED,
        "{}",
        r.text().await.unwrap()
    );
    let colder = app.get_json(&path).await;
    let x = &colder["explanation"];
    let kwh = |k: &str| x[k].as_f64().unwrap();
    assert!(
        kwh("ex_post_baseline_kwh") > kwh("frozen_baseline_kwh") + 0.5,
        "{x}"
    );
    assert!(
        (kwh("forecast_error_kwh") + kwh("non_delivery_kwh") - kwh("shortfall_kwh")).abs() < 2e-3,
        "{x}"
    );
    assert!(
        x["isps"]
            .as_array()
            .unwrap()
            .iter()
            .any(|i| i["forecast_error_w"].as_f64().unwrap().abs() > 100.0),
        "{x}"
    );
    assert!(
        x["inputs"][0]["weather"]
            .as_str()
            .unwrap()
            .contains("observed"),
        "{x}"
    );
    assert_eq!(
        colder["totals"], settled["totals"],
        "the money is the frozen baseline's"
    );

    // The meter corrected: the house ran its baseline, so nothing is delivered, the deficiency is
    // the ordered reduction, and the lump sum is not earned.
    let nothing = day_history(|n| powers[n as usize - 1] as f64);
    assert_eq!(app.post(&history, &nothing).await.status(), StatusCode::OK);
    let failed = app.get_json(&path).await;
    let t = &failed["totals"];
    assert_eq!(t["delivered_energy_share"], 0.0, "{t}");
    assert_eq!(t["price"], 0.0);
    let reduced_kwh: f64 = ordered
        .values()
        .filter(|(_, f)| *f < 0.0)
        .map(|(_, f)| -f * 0.25 / 1000.0)
        .sum();
    let deficiency = t["deficiency_kwh"].as_f64().unwrap();
    assert!(
        (deficiency - reduced_kwh).abs() < 0.01,
        "deficiency {deficiency} kWh against {reduced_kwh} kWh ordered down"
    );

    // D-prognosis accuracy: the day's first D-prognosis (the offer's, not the later revision)
    // against a meter that ran it exactly: no error in any of the 96 ISPs.
    let accuracy = app
        .get_json(&format!(
            "/v1/buildings/{id}/prognosis-accuracy?month=2024-01"
        ))
        .await;
    let days = accuracy["days"].as_array().unwrap();
    assert_eq!(days.len(), 1, "{accuracy}");
    assert_eq!(days[0]["period"], "2024-01-15");
    assert_eq!(days[0]["d_prognosis_id"], offer["d_prognosis_id"]);
    assert_eq!(days[0]["source"], "generated");
    assert_eq!(days[0]["day_isps"], 96);
    let total = &accuracy["total"];
    assert_eq!(
        (&total["isps"], &total["mae_w"], &total["bias_w"]),
        (&json!(96), &json!(0.0), &json!(0.0)),
        "{accuracy}"
    );
    assert_eq!(total["forecast_kwh"], total["actual_kwh"]);
    let report = app.get_json("/v1/prognosis-accuracy?month=2024-01").await;
    assert_eq!(report["buildings"][0]["building_id"], json!(id));
    assert_eq!(report["buildings"][0]["total"]["isps"], 96);
    let csv = app
        .get("/v1/prognosis-accuracy?month=2024-01&format=csv")
        .await
        .text()
        .await
        .unwrap();
    assert_eq!(csv.lines().count(), 2, "{csv}");
    assert!(
        csv.starts_with("building_id,month,isps,mae_w,bias_w,wape,"),
        "{csv}"
    );
    // In /metrics only as a spread across buildings (read at start and after history changes):
    // one building, a median MAE of 0 W, and no label naming a building. The gauges are the
    // test process's, so they may still hold what the server before computed at its start while
    // this test posted the history (the perfect delivery, say); wait for the restarted server's.
    app.stop().await;
    let app = app_at(&dir, Some("2024-01-16T06:00:00Z")).await;
    let settled_in = |text: &str| {
        common::metric_value(text, "heatflex_prognosis_accuracy_buildings") == Some(1.0)
            && common::metric_value(text, r#"heatflex_prognosis_mae_watts{quantile="0.5"}"#)
                .is_some_and(|w| w.abs() < 1e-9)
    };
    let mut text = String::new();
    for _ in 0..100 {
        text = app.get("/metrics").await.text().await.unwrap();
        if settled_in(&text) {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    assert!(settled_in(&text), "{text}");
    assert!(!text.contains(&id), "no series names the building");

    // The DSO of the congestion point pays per delivered MWh and penalises the deficiency.
    let dso = "dso.example.org";
    let key = heatflex::domain::keys::PrivateKey::generate()
        .public()
        .to_base64();
    let r = app
        .put(
            &format!("/v1/participants/DSO/{dso}"),
            &json!({"public_key": key, "endpoint": "https://dso.example.org/shapeshifter/api/v3/message",
                    "congestion_points": [common::CP]}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let contract_path = format!("/v1/participants/DSO/{dso}/settlement-contract");
    assert_eq!(app.get_json(&contract_path).await["price_mode"], "lump_sum");
    let r = app
        .put(
            &contract_path,
            &json!({"price_mode": "per_delivered", "fee_per_mwh": 700.0, "penalty_per_mwh": 1100.0}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let penalised = app.get_json(&path).await;
    assert_eq!(penalised["dso"], dso);
    let t = &penalised["totals"];
    assert_eq!(t["price"], 0.0);
    let penalty = t["penalty"].as_f64().unwrap();
    assert!(
        (penalty - 1.1 * deficiency).abs() < 0.01,
        "{penalty} SEK for {deficiency} kWh"
    );
    assert_eq!(t["net"].as_f64().unwrap(), -penalty);

    // The month's statement: this order, as JSON and as CSV; another month is empty.
    let statement = app.get_json("/v1/settlements?month=2024-01").await;
    assert_eq!(statement["orders"].as_array().unwrap().len(), 1);
    assert_eq!(statement["orders"][0]["order_id"], order["id"]);
    assert_eq!(statement["totals"][0]["net"], t["net"]);
    let r = app.get("/v1/settlements?month=2024-01&format=csv").await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let csv = r.text().await.unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 2, "{csv}");
    assert!(lines[0].starts_with("order_id,order_reference,"));
    assert!(lines[1].contains("per_delivered"), "{csv}");
    let empty = app.get_json("/v1/settlements?month=2024-02").await;
    assert!(empty["orders"].as_array().unwrap().is_empty());

    // Bad input, named by field; another account sees no such order.
    assert_eq!(
        problem_field(
            app.get("/v1/settlements?month=2024-13").await,
            StatusCode::UNPROCESSABLE_ENTITY
        )
        .await,
        "month"
    );
    assert_eq!(
        problem_field(
            app.put(&contract_path, &json!({"delivery_threshold": 1.5}))
                .await,
            StatusCode::UNPROCESSABLE_ENTITY
        )
        .await,
        "delivery_threshold"
    );
    assert_eq!(
        problem_field(
            app.put(
                "/v1/participants/AGR/agr.example.org/settlement-contract",
                &json!({})
            )
            .await,
            StatusCode::UNPROCESSABLE_ENTITY
        )
        .await,
        "role"
    );
    assert_eq!(
        app.put(
            "/v1/participants/DSO/nobody.example.org/settlement-contract",
            &json!({})
        )
        .await
        .status(),
        StatusCode::NOT_FOUND
    );
    assert_eq!(
        problem_field(
            app.put(&contract_path, &json!({"metering_isp_minutes": 20}))
                .await,
            StatusCode::UNPROCESSABLE_ENTITY
        )
        .await,
        "metering_isp_minutes"
    );
    // A metering point id is a GSRN (18 digits, the GS1 check digit last), one building's.
    for bad in ["735999100123456780", "73599910012345678"] {
        assert_eq!(
            problem_field(
                app.patch(&format!("/v1/buildings/{id}"), &json!({"ean": bad}))
                    .await,
                StatusCode::UNPROCESSABLE_ENTITY
            )
            .await,
            "ean",
            "{bad}"
        );
    }
    let r = app
        .patch(
            &format!("/v1/buildings/{id}"),
            &json!({"ean": "735999100123456787"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Next door", "congestion_point": common::CP, "ean": "735999100123456787"}),
        )
        .await;
    assert_eq!(problem_field(r, StatusCode::CONFLICT).await, "ean");
    let (ok, _, stderr) = common::heatflex(&app, &["accounts", "create", "north"]);
    assert!(ok, "{stderr}");
    let other = common::client_with_token(&common::token(&app, "north", "admin"));
    let r = other.get(app.url(&path)).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    app.stop().await;
}
