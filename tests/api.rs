//! The HTTP API black-box: a real server on 127.0.0.1 port 0 with a fresh SQLite file, driven
//! over HTTP: the whole flow, every bad input, idempotent replay, concurrency and restarts.

mod common;

use common::{TestApp, shipped_policies, spawn_app};
use heatflex::service::ServiceSettings as ServiceConfig;
use reqwest::StatusCode;
use serde_json::{Value, json};

fn uuid() -> String {
    uuid::Uuid::new_v4().to_string()
}

async fn app(dir: &tempfile::TempDir) -> TestApp {
    spawn_app(
        &dir.path().join("heatflex.db"),
        Some(shipped_policies()),
        ServiceConfig::default(),
    )
    .await
}

async fn building(app: &TestApp) -> Value {
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Ek", "congestion_point": "ean.871685900012636543"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    assert!(
        r.headers()["location"]
            .to_str()
            .unwrap()
            .starts_with("/v1/buildings/")
    );
    r.json().await.unwrap()
}

/// A request for 17:00–21:00 of 15 January with 15-minute ISPs, asking for less consumption.
fn flex_request(building_id: &str) -> Value {
    json!({
        "message_id": uuid(),
        "conversation_id": uuid(),
        "period": "2024-01-15",
        "isp_duration": "PT15M",
        "time_zone": "Europe/Stockholm",
        "congestion_point": "ean.871685900012636543",
        "revision": 1,
        "expiration_date_time": (chrono::Utc::now() + chrono::Duration::hours(2)).to_rfc3339(),
        "building_id": building_id,
        "isps": [
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 68},
            {"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16},
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 85, "duration": 12}
        ]
    })
}

async fn count(app: &TestApp, table: &str) -> i64 {
    common::count_rows(&app.db, table).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn building_prognosis_request_offer_order() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let b = building(&app).await;
    let id = b["id"].as_str().unwrap();
    assert_eq!(b["time_zone"], "Europe/Stockholm");
    assert_eq!(b["parameters"]["tank_volume_m3"], 0.75);
    let got: Value = app
        .get(&format!("/v1/buildings/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(got, b);
    let page: Value = app
        .get("/v1/buildings?limit=1&offset=0")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        (
            page["total"].as_i64(),
            page["items"].as_array().unwrap().len()
        ),
        (Some(1), 1)
    );

    let policies: Value = app.get("/v1/policies").await.json().await.unwrap();
    let names: Vec<&str> = policies
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names[0], "rbc");
    let flex: Vec<&Value> = policies
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["flexibility"] == true)
        .collect();
    assert_eq!(flex.len(), 3, "{policies}");

    // The household's policy and comfort band: the first flexibility policy and 20–22 °C unless
    // chosen; changeable, and checked.
    assert!(b["policy"].is_null());
    assert_eq!(
        (b["comfort_min_c"].as_f64(), b["comfort_max_c"].as_f64()),
        (Some(20.0), Some(22.0))
    );
    let chosen = flex[1]["name"].as_str().unwrap();
    let r = app
        .patch(
            &format!("/v1/buildings/{id}"),
            &json!({"policy": chosen, "comfort_min_c": 19.5}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let changed: Value = r.json().await.unwrap();
    assert_eq!(
        (
            changed["policy"].as_str(),
            changed["comfort_min_c"].as_f64()
        ),
        (Some(chosen), Some(19.5))
    );
    for (body, field) in [
        (json!({"policy": "turbo"}), "policy"),
        (json!({"comfort_max_c": 40.0}), "comfort_max_c"),
        (json!({"comfort_min_c": 21.5}), "comfort_max_c"),
        (json!({"colour": 1}), "colour"),
    ] {
        let r = app.patch(&format!("/v1/buildings/{id}"), &body).await;
        assert_problem(r, StatusCode::UNPROCESSABLE_ENTITY, Some(field)).await;
    }
    let unchanged: Value = app
        .get(&format!("/v1/buildings/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(unchanged, changed, "a refused change changes nothing");

    // A generated D-prognosis, by the building's policy: one ISP per quarter-hour of the day.
    let r = app
        .post(
            &format!("/v1/buildings/{id}/d-prognoses"),
            &json!({"period": "2024-01-15", "isp_duration": "PT15M"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let prognosis: Value = r.json().await.unwrap();
    let isps = prognosis["isps"].as_array().unwrap();
    assert_eq!(isps.len(), 96);
    assert!(
        isps.iter().any(|i| i["power"].as_i64().unwrap() > 0),
        "the heat pump runs in January"
    );
    assert_eq!(prognosis["policy"], chosen);
    let pid = prognosis["id"].as_str().unwrap();
    let again: Value = app
        .get(&format!("/v1/d-prognoses/{pid}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(again, prognosis);

    // The FlexRequest against it.
    let mut request = flex_request(id);
    request["d_prognosis_id"] = json!(pid);
    let r = app.post("/v1/flex-requests", &request).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let answer: Value = r.json().await.unwrap();
    assert_eq!(answer["response"]["result"], "Accepted");
    assert_eq!(
        answer["response"]["flex_request_message_id"],
        request["message_id"]
    );
    let offer = &answer["offer"];
    assert_eq!(offer["d_prognosis_id"], pid);
    assert_eq!(offer["currency"], "SEK");
    let options = offer["options"].as_array().unwrap();
    assert!(!options.is_empty(), "{answer}");
    for o in options {
        assert_eq!(
            o["policy"], chosen,
            "options are levels of the building's policy"
        );
        assert!(
            o["tradeoffs"]["delivered_share"].as_f64().unwrap() >= 0.8,
            "{o}"
        );
        // Every requested ISP, and every other one the option changes by more than 50 W (its
        // pre-heating before, its recovery after), from its first change on.
        let listed: Vec<(i64, i64)> = o["isps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| (i["start"].as_i64().unwrap(), i["power"].as_i64().unwrap()))
            .collect();
        for n in 69..85 {
            assert!(listed.iter().any(|(s, _)| *s == n), "ISP {n}: {listed:?}");
        }
        let preheat = o["preheat_hours"].as_f64().unwrap();
        for (n, w) in &listed {
            if !(69..85).contains(n) {
                assert!(w.abs() > 50, "ISP {n} listed at {w} W");
                assert!(
                    *n as f64 >= 69.0 - preheat * 4.0,
                    "ISP {n} before the option's first change"
                );
            }
        }
        assert!(o["price"].as_f64().unwrap() >= 0.0);
        let t = &o["tradeoffs"];
        for key in [
            "delta_mean_indoor_k",
            "delta_avg_setpoint_deviation_k",
            "delta_avg_abs_setpoint_deviation_k",
            "min_indoor_c",
            "delta_discomfort_kh",
            "delta_energy_window_kwh",
            "delta_energy_horizon_kwh",
            "delta_cost_sek",
            "delta_co2_kg",
            "delivered_share",
        ] {
            assert!(
                t[key].as_f64().is_some_and(f64::is_finite),
                "tradeoffs.{key} in {t}"
            );
        }
        assert_eq!(t["requested_isps"], 16);
        assert!(t["horizon_hours"].as_f64().unwrap() >= 24.0);
    }
    let rid = answer["id"].as_str().unwrap();
    let stored: Value = app
        .get(&format!("/v1/flex-requests/{rid}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(stored["answer"], answer);
    assert_eq!(stored["request"]["message_id"], request["message_id"]);
    let oid = offer["id"].as_str().unwrap();
    let got_offer: Value = app
        .get(&format!("/v1/flex-offers/{oid}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(&got_offer, offer);

    // Order, then order again.
    let last = options.last().unwrap();
    let order = json!({"flex_offer_id": oid, "option_reference": last["option_reference"],
                       "order_reference": "order-1"});
    let r = app.post("/v1/flex-orders", &order).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let placed: Value = r.json().await.unwrap();
    assert_eq!(placed["policy"], last["policy"]);
    assert_eq!(placed["isps"], last["isps"]);
    assert_eq!(placed["price"], last["price"]);
    let got: Value = app
        .get(&format!(
            "/v1/flex-orders/{}",
            placed["id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(got, placed);
    // The same order again (a client's retry) is answered with the stored order.
    let r = app.post("/v1/flex-orders", &order).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.json::<Value>().await.unwrap(), placed);
    // A different order for a taken offer is refused.
    let mut other = order.clone();
    other["order_reference"] = json!("order-2");
    let r = app.post("/v1/flex-orders", &other).await;
    assert_eq!(r.status(), StatusCode::CONFLICT);
    let p: Value = r.json().await.unwrap();
    assert!(
        p["detail"].as_str().unwrap().contains("already ordered"),
        "{p}"
    );
    let r = app
        .post(
            "/v1/flex-orders",
            &json!({"flex_offer_id": oid, "option_reference": "option-9", "order_reference": "x"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(
        r.json::<Value>().await.unwrap()["field"],
        "option_reference"
    );
    app.stop().await;
}

async fn assert_problem(r: reqwest::Response, status: StatusCode, field: Option<&str>) -> Value {
    assert_eq!(r.status(), status);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    let p: Value = r.json().await.unwrap();
    assert_eq!(p["status"], status.as_u16());
    if let Some(f) = field {
        assert_eq!(p["field"], f, "{p}");
    }
    assert!(!p["detail"].as_str().unwrap().is_empty());
    p
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_problem_json_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let b = building(&app).await;
    let id = b["id"].as_str().unwrap().to_owned();
    let post_raw = |body: &'static str, ct: &'static str| {
        app.client
            .post(app.url("/v1/flex-requests"))
            .header("content-type", ct)
            .body(body)
            .send()
    };
    assert_problem(
        post_raw("{\"message_id\": ", "application/json")
            .await
            .unwrap(),
        StatusCode::BAD_REQUEST,
        None,
    )
    .await;
    assert_problem(
        post_raw("{}", "text/plain").await.unwrap(),
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        None,
    )
    .await;
    let big = app
        .client
        .post(app.url("/v1/flex-requests"))
        .header("content-type", "application/json")
        .body(vec![b' '; 300 * 1024])
        .send()
        .await
        .unwrap();
    assert_problem(big, StatusCode::PAYLOAD_TOO_LARGE, None).await;

    type Edit = Box<dyn Fn(&mut Value)>;
    let cases: Vec<(Edit, &str)> = vec![
        (
            Box::new(|r| r["building_id"] = json!("nope")),
            "building_id",
        ),
        (Box::new(|r| r["isps"][1]["start"] = json!(60)), "isps[1]"),
        (
            Box::new(|r| r["isps"][0]["start"] = json!(0)),
            "isps[0].start",
        ),
        (
            Box::new(|r| r["isps"][2]["duration"] = json!(13)),
            "isps[2].duration",
        ),
        (
            Box::new(|r| {
                r["isps"][1]["min_power"] = json!(-100);
                r["isps"][1]["max_power"] = json!(-200);
            }),
            "isps[1].min_power",
        ),
        (
            Box::new(|r| {
                r["isps"][1]["min_power"] = json!(-100);
                r["isps"][1]["max_power"] = json!(200);
            }),
            "isps[1]",
        ),
        (
            Box::new(|r| r["isps"][1]["disposition"] = json!("Available")),
            "isps",
        ),
        (
            Box::new(|r| r["isps"][1]["disposition"] = json!("Maybe")),
            "isps[1].disposition",
        ),
        (
            Box::new(|r| r["expiration_date_time"] = json!("2020-01-01T00:00:00Z")),
            "expiration_date_time",
        ),
        (
            Box::new(|r| r["isp_duration"] = json!("PT5M")),
            "isp_duration",
        ),
        (Box::new(|r| r["time_zone"] = json!("UTC")), "time_zone"),
        // Any real date is answered (tomorrow_is_answered_in_any_uftp_zone_with_options_that_deliver); one that
        // does not exist is not.
        (Box::new(|r| r["period"] = json!("2025-02-30")), "period"),
        (Box::new(|r| r["period"] = json!("15 Jan")), "period"),
        (
            Box::new(|r| r["message_id"] = json!("not-a-uuid")),
            "message_id",
        ),
        (
            Box::new(|r| r["congestion_point"] = json!("cp-1")),
            "congestion_point",
        ),
        (
            Box::new(|r| r["policies"] = json!(["turbo"])),
            "policies[0]",
        ),
        (
            Box::new(|r| r["policies"] = json!(["comfort-flex", "economy-flex", "comfort-flex"])),
            "policies[2]",
        ),
        (
            Box::new(|r| r["d_prognosis_id"] = json!("missing")),
            "d_prognosis_id",
        ),
        (
            Box::new(|r| {
                r.as_object_mut().unwrap().remove("revision");
            }),
            "revision",
        ),
        (
            Box::new(|r| {
                r["isps"][0].as_object_mut().unwrap().remove("max_power");
            }),
            "isps[0].max_power",
        ),
        (Box::new(|r| r["colour"] = json!("red")), "colour"),
    ];
    for (edit, field) in cases {
        let mut request = flex_request(&id);
        edit(&mut request);
        let r = app.post("/v1/flex-requests", &request).await;
        let status = r.status();
        assert!(status.is_client_error(), "{field}: {status}");
        assert_problem(r, status, Some(field)).await;
    }
    // A DST day has 92 quarter-hours: ISP 93 does not exist on 31 March.
    let mut dst = flex_request(&id);
    dst["period"] = json!("2024-03-31");
    dst["isps"] = json!([{"disposition": "Requested", "min_power": -500, "max_power": 0, "start": 93, "duration": 1}]);
    let p = assert_problem(
        app.post("/v1/flex-requests", &dst).await,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("isps[0].start"),
    )
    .await;
    assert!(p["detail"].as_str().unwrap().contains("1..92"), "{p}");

    // Buildings and prognoses.
    let r = app.post("/v1/buildings", &json!({"name": "x", "congestion_point": "ean.871685900012636543", "parameters": {"tank_volume_m3": 50.0}})).await;
    assert_problem(
        r,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("parameters.tank_volume_m3"),
    )
    .await;
    let r = app.post("/v1/buildings", &json!({"name": "x", "congestion_point": "ean.871685900012636543", "parameters": {"colour": 1.0}})).await;
    assert_problem(
        r,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("parameters.colour"),
    )
    .await;
    assert_problem(
        app.get("/v1/buildings/nope").await,
        StatusCode::NOT_FOUND,
        None,
    )
    .await;
    assert_problem(
        app.get("/v1/buildings?limit=0").await,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("limit"),
    )
    .await;
    let r = app
        .post(
            &format!("/v1/buildings/{id}/d-prognoses"),
            &json!({"period": "2024-01-15", "isp_duration": "PT15M", "policy": "turbo"}),
        )
        .await;
    assert_problem(r, StatusCode::UNPROCESSABLE_ENTITY, Some("policy")).await;
    let r = app.post(&format!("/v1/buildings/{id}/d-prognoses"), &json!({"period": "2024-01-15", "isp_duration": "PT60M", "isps": [{"start": 1, "duration": 23, "power": 1000}]})).await;
    assert_problem(r, StatusCode::UNPROCESSABLE_ENTITY, Some("isps")).await;
    let r = app.post("/v1/flex-orders", &json!({"flex_offer_id": "nope", "option_reference": "option-1", "order_reference": "o"})).await;
    assert_problem(r, StatusCode::UNPROCESSABLE_ENTITY, Some("flex_offer_id")).await;

    for table in ["flex_requests", "flex_offers", "d_prognoses", "flex_orders"] {
        assert_eq!(count(&app, table).await, 0, "nothing stored in {table}");
    }
    assert_eq!(count(&app, "buildings").await, 1);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replays_are_idempotent_and_changed_duplicates_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let b = building(&app).await;
    let request = flex_request(b["id"].as_str().unwrap());
    let first = app.post("/v1/flex-requests", &request).await;
    assert_eq!(first.status(), StatusCode::CREATED);
    let first: Value = first.json().await.unwrap();
    assert!(
        first["d_prognosis_id"].is_string(),
        "a prognosis was generated"
    );
    let replay = app.post("/v1/flex-requests", &request).await;
    assert_eq!(replay.status(), StatusCode::OK);
    assert_eq!(replay.json::<Value>().await.unwrap(), first);
    let mut changed = request.clone();
    changed["revision"] = json!(2);
    let r: Value = app
        .post("/v1/flex-requests", &changed)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(r["response"]["result"], "Rejected");
    assert_eq!(r["response"]["rejection_reason"], "Duplicate Identifier");
    assert!(r["offer"].is_null());
    // Another congestion point than the building's: a UFTP rejection, stored.
    let mut other = flex_request(b["id"].as_str().unwrap());
    other["congestion_point"] = json!("ean.000000000000000001");
    let r: Value = app
        .post("/v1/flex-requests", &other)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        r["response"]["rejection_reason"],
        "Invalid Congestion Point"
    );
    assert_eq!(count(&app, "flex_requests").await, 2);
    assert_eq!(count(&app, "flex_offers").await, 1);
    assert_eq!(count(&app, "d_prognoses").await, 1);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_requests_keep_their_records_apart() {
    let dir = tempfile::tempdir().unwrap();
    let app = std::sync::Arc::new(app(&dir).await);
    let b = building(&app).await;
    let id = b["id"].as_str().unwrap().to_owned();
    let mut tasks = Vec::new();
    for i in 0..6 {
        let (app, id) = (app.clone(), id.clone());
        tasks.push(tokio::spawn(async move {
            let mut request = flex_request(&id);
            // Different requested windows, so that answers differ.
            request["isps"] = json!([{"disposition": "Requested", "min_power": -3000, "max_power": -200, "start": 60 + i * 4, "duration": 4}]);
            let r = app.post("/v1/flex-requests", &request).await;
            assert_eq!(r.status(), StatusCode::CREATED);
            (request, r.json::<Value>().await.unwrap())
        }));
    }
    // The same message four times at once: one record, one answer.
    let same = flex_request(&id);
    let mut copies = Vec::new();
    for _ in 0..4 {
        let (app, same) = (app.clone(), same.clone());
        copies.push(tokio::spawn(async move {
            app.post("/v1/flex-requests", &same)
                .await
                .json::<Value>()
                .await
                .unwrap()
        }));
    }
    for t in tasks {
        let (request, answer) = t.await.unwrap();
        let stored: Value = app
            .get(&format!(
                "/v1/flex-requests/{}",
                answer["id"].as_str().unwrap()
            ))
            .await
            .json()
            .await
            .unwrap();
        assert_eq!(stored["request"]["message_id"], request["message_id"]);
        assert_eq!(stored["answer"], answer);
        let first_isp = request["isps"][0]["start"].as_i64().unwrap();
        for o in answer["offer"]["options"].as_array().unwrap() {
            let listed: Vec<i64> = o["isps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|i| i["start"].as_i64().unwrap())
                .collect();
            assert!(
                (first_isp..first_isp + 4).all(|n| listed.contains(&n)),
                "options belong to their request: {listed:?}"
            );
        }
    }
    let answers: Vec<Value> = futures_join(copies).await;
    assert!(
        answers.windows(2).all(|w| w[0]["id"] == w[1]["id"]),
        "{answers:?}"
    );
    assert_eq!(count(&app, "flex_requests").await, 7);
    assert_eq!(count(&app, "flex_offers").await, 7);
    match std::sync::Arc::try_unwrap(app) {
        Ok(app) => app.stop().await,
        Err(_) => panic!("app still shared"),
    }
}

async fn futures_join(handles: Vec<tokio::task::JoinHandle<Value>>) -> Vec<Value> {
    let mut out = Vec::new();
    for h in handles {
        out.push(h.await.unwrap());
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restart_on_the_same_file_keeps_everything() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("heatflex.db");
    let first = spawn_app(&db, Some(shipped_policies()), ServiceConfig::default()).await;
    let b = building(&first).await;
    let id = b["id"].as_str().unwrap();
    let answer: Value = first
        .post("/v1/flex-requests", &flex_request(id))
        .await
        .json()
        .await
        .unwrap();
    first.stop().await;
    let second = spawn_app(&db, Some(shipped_policies()), ServiceConfig::default()).await;
    let got: Value = second
        .get(&format!("/v1/buildings/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(got, b);
    let stored: Value = second
        .get(&format!(
            "/v1/flex-requests/{}",
            answer["id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(stored["answer"], answer);
    let offer: Value = second
        .get(&format!(
            "/v1/flex-offers/{}",
            answer["offer"]["id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(offer, answer["offer"]);
    second.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn served_openapi_is_the_committed_document() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let served: Value = app
        .get("/api-docs/openapi.json")
        .await
        .json()
        .await
        .unwrap();
    let committed: Value = serde_json::from_str(
        &std::fs::read_to_string(common::root().join("openapi/openapi.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        served, committed,
        "openapi/openapi.json is stale: run `heatflex openapi > openapi/openapi.json`"
    );
    assert_eq!(served["info"]["title"], "heatflex API");
    for path in [
        "/v1/buildings",
        "/v1/flex-requests",
        "/v1/flex-orders",
        "/v1/buildings/{id}/d-prognoses",
        "/health",
    ] {
        assert!(served["paths"].get(path).is_some(), "{path}");
    }
    let health: Value = app.get("/health").await.json().await.unwrap();
    assert_eq!(health["status"], "ok");
    app.stop().await;
}

/// A service whose clock says it is 14 January, with a building on the demo's congestion point.
async fn winter_app(
    dir: &tempfile::TempDir,
) -> (TestApp, chrono::NaiveDate, heatflex::domain::Clock) {
    let (clock, tomorrow) = common::winter_tomorrow();
    let app = spawn_app(
        &dir.path().join("heatflex.db"),
        Some(shipped_policies()),
        ServiceConfig {
            clock,
            ..ServiceConfig::default()
        },
    )
    .await;
    (app, tomorrow, clock)
}

/// The demo's request (0.5–3 kW less, 17:00–21:00) for `date` in `zone`, expiring two hours after
/// the service's `clock`.
fn tomorrows_request(
    building_id: Option<&str>,
    date: chrono::NaiveDate,
    zone: &str,
    clock: heatflex::domain::Clock,
) -> Value {
    let mut request = flex_request(building_id.unwrap_or_default());
    request["period"] = json!(date.to_string());
    request["time_zone"] = json!(zone);
    request["expiration_date_time"] =
        json!((clock.now() + chrono::Duration::hours(2)).to_rfc3339());
    if building_id.is_none() {
        request.as_object_mut().unwrap().remove("building_id");
    }
    request
}

/// Tomorrow's request, in Stockholm and in Amsterdam (the same instants): accepted, with an offer
/// whose every option delivers at least 80 % of the requested ISPs, against the one D-prognosis of
/// the building and day; and the demo's downward request lowers the window's energy at a price.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tomorrow_is_answered_in_any_uftp_zone_with_options_that_deliver() {
    let dir = tempfile::tempdir().unwrap();
    let (app, tomorrow, clock) = winter_app(&dir).await;
    let b = building(&app).await;
    let id = b["id"].as_str().unwrap();
    let mut answers = Vec::new();
    for zone in ["Europe/Stockholm", "Europe/Amsterdam"] {
        let request = tomorrows_request(Some(id), tomorrow, zone, clock);
        let r = app.post("/v1/flex-requests", &request).await;
        assert_eq!(r.status(), StatusCode::CREATED, "{zone}");
        let answer: Value = r.json().await.unwrap();
        assert_eq!(answer["response"]["result"], "Accepted", "{zone}: {answer}");
        let offer = &answer["offer"];
        assert!(
            offer.is_object(),
            "{zone}: no offer: {}",
            answer["no_offer_reason"]
        );
        assert_eq!(
            (&offer["period"], &offer["time_zone"]),
            (&json!(tomorrow.to_string()), &json!(zone))
        );
        let signals = &offer["signals"];
        assert!(
            signals["weather"].as_str().unwrap().contains("January 15"),
            "{signals}"
        );
        let price = signals["price"].as_str().unwrap();
        assert!(
            price.contains("2024-01-") && price.contains("ISO weekday"),
            "{price}"
        );
        let options = offer["options"].as_array().unwrap();
        assert!(!options.is_empty());
        for o in options {
            let t = &o["tradeoffs"];
            assert!(
                t["delivered_share"].as_f64().unwrap() >= 0.8,
                "{zone}: {} delivers {} of {}",
                o["option_reference"],
                t["delivered_isps"],
                t["requested_isps"]
            );
            // The demo's downward request: less energy in the window than the D-prognosis, and
            // an option that delivers is never free.
            assert!(
                t["window_energy_kwh"].as_f64().unwrap()
                    < t["prognosis_window_energy_kwh"].as_f64().unwrap(),
                "{t}"
            );
            assert!(o["price"].as_f64().unwrap() > 0.0, "{o}");
            assert!(
                o["price_components"]["margin_sek"].as_f64().unwrap() > 0.0,
                "{o}"
            );
        }
        answers.push(answer);
    }
    // One D-prognosis per building and day: the second request refers to the first's.
    assert_eq!(answers[0]["d_prognosis_id"], answers[1]["d_prognosis_id"]);
    let prognosis: Value = app
        .get(&format!(
            "/v1/d-prognoses/{}",
            answers[0]["d_prognosis_id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(prognosis["isps"].as_array().unwrap().len(), 96);
    // Made by the building's policy, the one its options run.
    assert_eq!(
        prognosis["policy"],
        answers[0]["offer"]["options"][0]["policy"]
    );
    let isps = |a: &Value| {
        a["offer"]["options"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| o["isps"].clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(
        isps(&answers[0]),
        isps(&answers[1]),
        "same instants, same options"
    );
    // A DST day of a year other than the reference year has its own number of ISPs.
    let r = app
        .post(
            &format!("/v1/buildings/{id}/d-prognoses"),
            &json!({"period": "2026-03-29", "isp_duration": "PT15M", "policy": "rbc"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let dst: Value = r.json().await.unwrap();
    assert_eq!(dst["isps"].as_array().unwrap().len(), 92);
    app.stop().await;
}

/// A request that names the congestion point and no building is answered by every building of
/// the account on it: the offer's power and energy are the sums of the buildings' parts, and its
/// D-prognosis is the sum of theirs. An impossible request is accepted without an offer, and says
/// why.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_congestion_point_answers_with_the_sum_of_its_buildings() {
    let dir = tempfile::tempdir().unwrap();
    let (app, tomorrow, clock) = winter_app(&dir).await;
    let mut ids = Vec::new();
    for tank in [0.5, 0.8, 1.2] {
        let r = app
            .post(
                "/v1/buildings",
                &json!({"name": format!("tank {tank}"), "congestion_point": "ean.871685900012636543",
                        "parameters": {"tank_volume_m3": tank}}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::CREATED);
        ids.push(
            r.json::<Value>().await.unwrap()["id"]
                .as_str()
                .unwrap()
                .to_owned(),
        );
    }
    let mut request = tomorrows_request(None, tomorrow, "Europe/Stockholm", clock);
    // Three houses: the requested reduction may be up to three houses' worth.
    request["isps"][1]["min_power"] = json!(-9000);
    let answer: Value = app
        .post("/v1/flex-requests", &request)
        .await
        .json()
        .await
        .unwrap();
    let offer = &answer["offer"];
    assert!(offer.is_object(), "no offer: {answer}");
    assert_eq!(offer["buildings"], json!(ids));
    for o in offer["options"].as_array().unwrap() {
        let parts = o["parts"].as_array().unwrap();
        assert_eq!(parts.len(), 3, "{o}");
        for (k, isp) in o["isps"].as_array().unwrap().iter().enumerate() {
            let sum: i64 = parts
                .iter()
                .map(|p| p["isps"][k]["power"].as_i64().unwrap())
                .sum();
            assert!(
                (isp["power"].as_i64().unwrap() - sum).abs() <= 2,
                "ISP {k}: {isp} vs {sum}"
            );
        }
        let window: f64 = parts
            .iter()
            .map(|p| p["tradeoffs"]["window_energy_kwh"].as_f64().unwrap())
            .sum();
        assert!((o["tradeoffs"]["window_energy_kwh"].as_f64().unwrap() - window).abs() < 1e-9);
    }
    let total: Value = app
        .get(&format!(
            "/v1/d-prognoses/{}",
            answer["d_prognosis_id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    let parts = total["parts"].as_array().unwrap();
    assert_eq!(parts.len(), 3);
    let mut sum = vec![0i64; 96];
    for part in parts {
        let p: Value = app
            .get(&format!("/v1/d-prognoses/{}", part.as_str().unwrap()))
            .await
            .json()
            .await
            .unwrap();
        for (k, isp) in p["isps"].as_array().unwrap().iter().enumerate() {
            sum[k] += isp["power"].as_i64().unwrap();
        }
    }
    let total_isps: Vec<i64> = total["isps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["power"].as_i64().unwrap())
        .collect();
    assert_eq!(total_isps, sum);

    // 20–30 kW less from three houses: nothing delivers it, the request is still accepted.
    let mut impossible = tomorrows_request(None, tomorrow, "Europe/Stockholm", clock);
    impossible["isps"][1]["min_power"] = json!(-30000);
    impossible["isps"][1]["max_power"] = json!(-20000);
    let r = app.post("/v1/flex-requests", &impossible).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let none: Value = r.json().await.unwrap();
    assert_eq!(none["response"]["result"], "Accepted");
    assert!(none["offer"].is_null());
    let reason = none["no_offer_reason"].as_str().unwrap();
    assert!(reason.contains("80 %"), "{reason}");
    let stored: Value = app
        .get(&format!(
            "/v1/flex-requests/{}",
            none["id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(stored["answer"]["no_offer_reason"], reason);
    app.stop().await;
}

/// Submitted day-ahead prices replace the reference series in the twin: with one flat price over
/// every hour an offer's runs see, each option's cost change is that price times its energy
/// change; without a submission the reference series are used, and the offer says which.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submitted_prices_set_the_cost_of_the_options() {
    use chrono::Datelike;
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let b = building(&app).await;
    let id = b["id"].as_str().unwrap();
    assert_eq!(b["bidding_zone"], "SE3");
    let year = chrono::Utc::now().year() + 1;
    let date = format!("{year}-01-15");
    let flat = 2.0;
    // The day, the horizon's day after it, and the day after that, whose mean price values the
    // heat an option still owes the house at its horizon's end.
    let days = [
        date.clone(),
        format!("{year}-01-16"),
        format!("{year}-01-17"),
    ];
    for day in &days {
        let r = app
            .put(
                &format!("/v1/signals/SE3/{day}"),
                &json!({"price_sek_per_kwh": vec![flat; 24]}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::CREATED);
    }
    let stored: Value = app
        .get(&format!("/v1/signals/SE3/{date}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(stored["price_sek_per_kwh"].as_array().unwrap().len(), 24);
    assert!(stored["co2_g_per_kwh"].is_null());
    let mut request = flex_request(id);
    request["period"] = json!(date);
    // Two hours of the evening (8 ISPs) rather than the usual four: on this calendar day the
    // household's policy delivers 11 of 16 in the longer window, too few for an offer, and what
    // is checked here is where an offer's prices come from, not how much it can deliver.
    request["isps"] = json!([
        {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 68},
        {"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 8},
        {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 77, "duration": 20}
    ]);
    let answer: Value = app
        .post("/v1/flex-requests", &request)
        .await
        .json()
        .await
        .unwrap();
    let offer = &answer["offer"];
    assert_eq!(
        offer["signals"]["price"], "submitted (SE3) for every hour of the day",
        "{offer}"
    );
    assert!(
        offer["signals"]["co2"]
            .as_str()
            .unwrap()
            .starts_with("reference series of 2024-"),
        "{offer}"
    );
    for o in offer["options"].as_array().unwrap() {
        let t = &o["tradeoffs"];
        let (cost, energy) = (
            t["delta_cost_sek"].as_f64().unwrap(),
            t["delta_energy_horizon_kwh"].as_f64().unwrap(),
        );
        let restore = t["end_state"]["restore_electricity_kwh"].as_f64().unwrap();
        assert!(
            (cost - flat * (energy + restore)).abs() < 0.01,
            "{}: cost {cost} vs {flat} × ({energy} + {restore})",
            o["policy"]
        );
        let metered = o["price_components"]["household_cost_sek"]
            .as_f64()
            .unwrap();
        assert!((metered - flat * energy).abs() < 0.01, "{o}");
    }
    // Bad submissions name their field and store nothing.
    let cases = [
        (
            format!("/v1/signals/SE3/{date}"),
            json!({"price_sek_per_kwh": vec![1.0; 23]}),
            "price_sek_per_kwh",
        ),
        (
            "/v1/signals/NO1/2026-12-17".into(),
            json!({"price_sek_per_kwh": vec![1.0; 24]}),
            "zone",
        ),
        (
            "/v1/signals/SE3/2026-13-01".into(),
            json!({"price_sek_per_kwh": vec![1.0; 24]}),
            "date",
        ),
        (
            "/v1/signals/SE3/2026-12-17".into(),
            json!({"price_sek_per_kwh": vec![1e6; 24]}),
            "price_sek_per_kwh[0]",
        ),
        (
            "/v1/signals/SE3/2026-12-17".into(),
            json!({"price_sek_per_kwh": vec![1.0; 24], "co2_g_per_kwh": vec![-1.0; 24]}),
            "co2_g_per_kwh[0]",
        ),
        (
            "/v1/signals/SE3/2026-12-17".into(),
            json!({"price": vec![1.0; 24]}),
            "price",
        ),
    ];
    for (path, body, field) in cases {
        let r = app.put(&path, &body).await;
        assert_problem(r, StatusCode::UNPROCESSABLE_ENTITY, Some(field)).await;
    }
    assert_eq!(
        app.get("/v1/signals/SE3/2026-12-17").await.status(),
        StatusCode::NOT_FOUND,
        "nothing stored"
    );
    app.stop().await;
}

/// A measurement before the day moves the twin's start and the prognosis says so; one older than
/// the configured age is ignored (the same prognosis as without) and the prognosis says that too.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn measurements_set_the_twins_start_and_stale_ones_are_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let day = json!({"period": "2024-01-15", "isp_duration": "PT60M", "policy": "rbc"});
    let prognosis = |building: String| {
        let (app, day) = (&app, &day);
        async move {
            let r = app
                .post(&format!("/v1/buildings/{building}/d-prognoses"), day)
                .await;
            assert_eq!(r.status(), StatusCode::CREATED);
            r.json::<Value>().await.unwrap()
        }
    };
    let measure = |building: String, at: &'static str, indoor: f64| {
        let app = &app;
        async move {
            app.post(
                &format!("/v1/buildings/{building}/measurements"),
                &json!({"measured_at": at, "indoor_c": indoor, "tank_c": 35.0, "power_w": 1200.0}),
            )
            .await
        }
    };
    let id = |b: Value| b["id"].as_str().unwrap().to_owned();
    let (plain, measured, stale) = (
        id(building(&app).await),
        id(building(&app).await),
        id(building(&app).await),
    );
    let baseline = prognosis(plain).await;
    assert!(
        baseline["twin_start"]
            .as_str()
            .unwrap()
            .contains("no measurement"),
        "{}",
        baseline["twin_start"]
    );
    // 22:00 local the evening before: a house 2 K colder than the twin keeps it (21 °C) needs
    // more heat in the first hours of the day.
    let r = measure(measured.clone(), "2024-01-14T21:00:00Z", 19.0).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let cold = prognosis(measured).await;
    assert!(
        cold["twin_start"]
            .as_str()
            .unwrap()
            .starts_with("measured 2024-01-14T21:00:00"),
        "{}",
        cold["twin_start"]
    );
    let first_hours = |p: &Value| -> i64 {
        p["isps"].as_array().unwrap()[..6]
            .iter()
            .map(|i| i["power"].as_i64().unwrap())
            .sum()
    };
    assert!(first_hours(&cold) > first_hours(&baseline));
    // Two days before the day: older than the 24 h allowed, ignored.
    let r = measure(stale.clone(), "2024-01-13T12:00:00Z", 19.0).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let ignored = prognosis(stale.clone()).await;
    assert!(
        ignored["twin_start"]
            .as_str()
            .unwrap()
            .contains("was ignored"),
        "{}",
        ignored["twin_start"]
    );
    assert_eq!(ignored["isps"], baseline["isps"]);
    // Bad measurements name their field; an unknown building is 404.
    for (body, field) in [
        (
            json!({"measured_at": "2024-01-14T21:00:00Z", "indoor_c": 80.0, "tank_c": 35.0}),
            "indoor_c",
        ),
        (
            json!({"measured_at": "2024-01-14T21:00:00Z", "indoor_c": 20.0, "tank_c": 150.0}),
            "tank_c",
        ),
        // One step of a double above the 95 °C bound: JSON numbers are read correctly rounded,
        // so this is not taken for 95.0.
        (
            json!({"measured_at": "2024-01-14T21:00:00Z", "indoor_c": 20.0, "tank_c": 95.00000000000001}),
            "tank_c",
        ),
        (
            json!({"measured_at": "2099-01-01T00:00:00Z", "indoor_c": 20.0, "tank_c": 35.0}),
            "measured_at",
        ),
        (
            json!({"measured_at": "yesterday", "indoor_c": 20.0, "tank_c": 35.0}),
            "measured_at",
        ),
        (json!({"indoor_c": 20.0, "tank_c": 35.0}), "measured_at"),
    ] {
        let r = app
            .post(&format!("/v1/buildings/{stale}/measurements"), &body)
            .await;
        assert_problem(r, StatusCode::UNPROCESSABLE_ENTITY, Some(field)).await;
    }
    let r = app
        .post(
            "/v1/buildings/nope/measurements",
            &json!({"measured_at": "2024-01-14T21:00:00Z", "indoor_c": 20.0, "tank_c": 35.0}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    app.stop().await;
}

/// The ISPs of one day in one length, `per_hour` of them an hour: 17:00–21:00 requested down
/// by 0.5–3 kW, the rest of the day available.
fn request_in(building_id: &str, isp: &str, per_hour: i64) -> Value {
    let mut request = flex_request(building_id);
    request["isp_duration"] = json!(isp);
    request["isps"] = json!([
        {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 17 * per_hour},
        {"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 17 * per_hour + 1, "duration": 4 * per_hour},
        {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 21 * per_hour + 1, "duration": 3 * per_hour}
    ]);
    request
}

/// Requests of 15, 30 and 60 minutes for one building and day, in turn, are each answered against
/// a D-prognosis of their own ISP length, all three from the same run (the day's energy agrees
/// within their rounding to whole watts).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pt15m_pt30m_and_pt60m_requests_for_one_day_are_all_answered() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let b = building(&app).await;
    let id = b["id"].as_str().unwrap();
    let mut day_kwh = Vec::new();
    for (isp, per_hour) in [("PT15M", 4), ("PT30M", 2), ("PT60M", 1)] {
        let r = app
            .post("/v1/flex-requests", &request_in(id, isp, per_hour))
            .await;
        assert_eq!(r.status(), StatusCode::CREATED, "{isp}");
        let answer: Value = r.json().await.unwrap();
        assert_eq!(answer["response"]["result"], "Accepted", "{isp}: {answer}");
        let prognosis: Value = app
            .get(&format!(
                "/v1/d-prognoses/{}",
                answer["d_prognosis_id"].as_str().unwrap()
            ))
            .await
            .json()
            .await
            .unwrap();
        assert_eq!(prognosis["isp_duration"], isp);
        let isps = prognosis["isps"].as_array().unwrap();
        assert_eq!(isps.len() as i64, 24 * per_hour, "{isp}");
        let w: i64 = isps.iter().map(|i| i["power"].as_i64().unwrap()).sum();
        day_kwh.push(w as f64 / per_hour as f64 / 1000.0);
    }
    assert!(
        day_kwh.iter().all(|e| (e - day_kwh[0]).abs() < 0.03),
        "{day_kwh:?}"
    );
    app.stop().await;
}

/// The service's clock stands at 23:00 in Stockholm on 14 January: a period that is over, and a
/// requested ISP that begins before an order could be dispatched (15 minutes from now), are
/// refused with the UFTP reason, naming the field; an ISP far enough ahead on the same day is
/// answered, and the offer lists no ISP that has begun.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_that_cannot_be_honoured_in_time_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let b = building(&app).await;
    let id = b["id"].as_str().unwrap();
    let mut over = flex_request(id);
    over["period"] = json!("2024-01-13");
    let p = assert_problem(
        app.post("/v1/flex-requests", &over).await,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("period"),
    )
    .await;
    assert!(
        p["detail"]
            .as_str()
            .unwrap()
            .contains("Period Out Of Bounds"),
        "{p}"
    );
    let mut begun = flex_request(id);
    begun["period"] = json!("2024-01-14");
    let p = assert_problem(
        app.post("/v1/flex-requests", &begun).await,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("isps[1].start"),
    )
    .await;
    assert!(
        p["detail"].as_str().unwrap().contains("ISPs Out Of Bounds"),
        "{p}"
    );
    // 23:00 local is ISP 93: it has begun; 23:15 (ISP 94) lies within the lead time of the
    // clock, which runs on from 23:00; 23:30 (ISP 95) is ahead of it.
    let late = |start: i64| {
        let mut r = flex_request(id);
        r["period"] = json!("2024-01-14");
        r["isps"] = json!([
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": start - 1},
            {"disposition": "Requested", "min_power": 500, "max_power": 3000, "start": start, "duration": 97 - start}
        ]);
        r
    };
    assert_problem(
        app.post("/v1/flex-requests", &late(93)).await,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("isps[1].start"),
    )
    .await;
    assert_problem(
        app.post("/v1/flex-requests", &late(94)).await,
        StatusCode::UNPROCESSABLE_ENTITY,
        Some("isps[1].start"),
    )
    .await;
    let r = app.post("/v1/flex-requests", &late(95)).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let answer: Value = r.json().await.unwrap();
    assert_eq!(answer["response"]["result"], "Accepted", "{answer}");
    if let Some(options) = answer["offer"]["options"].as_array() {
        for o in options {
            for i in o["isps"].as_array().unwrap() {
                assert!(i["start"].as_i64().unwrap() >= 95, "{i}");
            }
        }
    }
    app.stop().await;
}

/// The answer to a request for 200 W–3 kW less over 17:00–19:00 of 15 January (15-minute ISPs)
/// for the building `id`, and the D-prognosis it refers to.
async fn evening_hold(app: &TestApp, id: &str) -> (Value, Value) {
    let mut request = flex_request(id);
    request["isps"] = json!([
        {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 68},
        {"disposition": "Requested", "min_power": -3000, "max_power": -200, "start": 69, "duration": 8},
        {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 77, "duration": 20}
    ]);
    let answer: Value = app
        .post("/v1/flex-requests", &request)
        .await
        .json()
        .await
        .unwrap();
    let prognosis: Value = app
        .get(&format!(
            "/v1/d-prognoses/{}",
            answer["d_prognosis_id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    (answer, prognosis)
}

/// A household that keeps its own heating curve: `rbc` is its policy at registration and by
/// PATCH, its D-prognosis is the RBC's run, and a request gets options of the curve inside the
/// delivery guard (the rule alone does not answer requests, so it is not offered).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_household_on_its_own_heating_curve_offers_flexibility_too() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Kurva", "congestion_point": common::CP, "policy": "rbc"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let b: Value = r.json().await.unwrap();
    assert_eq!(b["policy"], "rbc");
    let id = b["id"].as_str().unwrap();
    for policy in ["comfort-flex", "rbc"] {
        let r = app
            .patch(&format!("/v1/buildings/{id}"), &json!({"policy": policy}))
            .await;
        assert_eq!(r.status(), StatusCode::OK);
    }
    // Two hours of the evening: the house coasts on its band while the curve is held down.
    let (answer, prognosis) = evening_hold(&app, id).await;
    assert_eq!(prognosis["policy"], "rbc");
    let options = answer["offer"]["options"]
        .as_array()
        .unwrap_or_else(|| panic!("no offer: {answer}"));
    for o in options {
        assert_eq!(o["policy"], "rbc");
        assert!(o["band_share"].is_number(), "guarded: {o}");
        assert!(o["tradeoffs"]["guard_interventions"].as_u64().unwrap() > 0);
    }
    app.stop().await;
}

/// A household run by the MPC answers requests too: its D-prognosis is the MPC's, and its options
/// (the MPC planning with the request's bounds, inside the delivery guard) deliver with fewer
/// interventions of the guard than the same request asks of a house on its heating curve.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_household_run_by_the_mpc_plans_its_delivery_inside_the_guard() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let mut interventions = Vec::new();
    for policy in ["rbc", "mpc-energy"] {
        let r = app
            .post(
                "/v1/buildings",
                &json!({"name": format!("Villa {policy}"), "congestion_point": common::CP, "policy": policy}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::CREATED);
        let b: Value = r.json().await.unwrap();
        let (answer, prognosis) = evening_hold(&app, b["id"].as_str().unwrap()).await;
        assert_eq!(prognosis["policy"], policy);
        let options = answer["offer"]["options"]
            .as_array()
            .unwrap_or_else(|| panic!("{policy}: no offer: {answer}"));
        let guarded: Vec<&Value> = options
            .iter()
            .filter(|o| o["band_share"].is_number())
            .collect();
        assert!(!guarded.is_empty(), "{policy}: {answer}");
        for o in &guarded {
            assert_eq!(o["policy"], policy);
            assert!(
                o["tradeoffs"]["delivered_share"].as_f64().unwrap() >= 0.8,
                "{o}"
            );
        }
        let total: u64 = guarded
            .iter()
            .map(|o| o["tradeoffs"]["guard_interventions"].as_u64().unwrap())
            .sum();
        interventions.push((policy, total, guarded.len()));
    }
    let [(_, rbc, _), (_, mpc, _)] = interventions[..] else {
        unreachable!()
    };
    assert!(mpc < rbc, "guard interventions: {interventions:?}");
    app.stop().await;
}

/// Three houses on a congested feeder: after 21:00 the DSO accepts at most 1.5 kW above the
/// D-prognosis for the three. Every option offered lists its recovery after the window and keeps
/// it inside that bound in every ISP it lists; what it leaves the house in, and its value, is in
/// the answer and the stored offer.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_recovery_is_in_the_offer_and_inside_the_available_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    for tank in [0.5, 0.75, 1.0] {
        let r = app
            .post(
                "/v1/buildings",
                &json!({"name": format!("tank {tank}"), "congestion_point": common::CP,
                        "parameters": {"tank_volume_m3": tank}}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::CREATED);
    }
    let mut request = flex_request("");
    request.as_object_mut().unwrap().remove("building_id");
    request["isps"][1]["min_power"] = json!(-9000);
    request["isps"][2]["max_power"] = json!(1500);
    let answer: Value = app
        .post("/v1/flex-requests", &request)
        .await
        .json()
        .await
        .unwrap();
    let offer = &answer["offer"];
    let options = offer["options"]
        .as_array()
        .unwrap_or_else(|| panic!("no offer: {answer}"));
    let mut recovery_listed = false;
    for o in options {
        for i in o["isps"].as_array().unwrap() {
            let (n, w) = (i["start"].as_i64().unwrap(), i["power"].as_i64().unwrap());
            if n > 84 {
                recovery_listed = true;
                assert!(w <= 1500, "{}: ISP {n} at {w} W", o["option_reference"]);
            }
        }
        let e = &o["tradeoffs"]["end_state"];
        for key in [
            "delta_indoor_k",
            "delta_tank_k",
            "delta_stored_heat_kwh",
            "cop",
        ] {
            assert!(e[key].is_number(), "{key}: {e}");
        }
        // Three houses, each within 0.1 kWh when settled.
        if e["settled"].as_bool().unwrap() {
            assert!(
                e["delta_stored_heat_kwh"].as_f64().unwrap().abs() <= 0.3,
                "{e}"
            );
        }
        // What is still owed is valued: restore = −heat / COP, in the cost and in the price.
        let restore = e["restore_electricity_kwh"].as_f64().unwrap();
        let heat = e["valued_heat_kwh"].as_f64().unwrap();
        assert!(
            (restore + heat / e["cop"].as_f64().unwrap()).abs() < 1e-6,
            "{e}"
        );
        assert_eq!(
            o["price_components"]["borrowed_heat_sek"], e["restore_cost_sek"],
            "{o}"
        );
    }
    assert!(recovery_listed, "{offer}");
    let stored: Value = app
        .get(&format!(
            "/v1/flex-offers/{}",
            offer["id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(&stored, offer);
    app.stop().await;
}

/// A congestion point's day-ahead D-prognoses: one for each of its buildings and their sum, in
/// one call; a FlexRequest for the point then refers to that sum.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_congestion_points_d_prognoses_are_made_in_one_call_and_requests_refer_to_their_sum() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let (a, b) = (building(&app).await, building(&app).await);
    let point = "ean.871685900012636543";
    let path = format!("/v1/congestion-points/{point}/d-prognoses");
    let r = app
        .post(
            &path,
            &json!({"period": "2024-01-15", "isp_duration": "PT15M"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let made: Value = r.json().await.unwrap();
    let parts = made["parts"].as_array().unwrap();
    assert_eq!(parts.len(), 2);
    assert_eq!(parts[0]["building_id"], a["id"]);
    assert_eq!(parts[1]["building_id"], b["id"]);
    let sum = &made["sum"];
    assert_eq!(sum["parts"], json!([parts[0]["id"], parts[1]["id"]]));
    for (n, isp) in sum["isps"].as_array().unwrap().iter().enumerate() {
        let part = |k: usize| parts[k]["isps"][n]["power"].as_i64().unwrap();
        assert_eq!(isp["power"].as_i64().unwrap(), part(0) + part(1));
    }
    // A request for the point (no building named) is answered against that sum.
    let mut request = flex_request(a["id"].as_str().unwrap());
    request.as_object_mut().unwrap().remove("building_id");
    let answer = app.post_json("/v1/flex-requests", &request).await;
    assert_eq!(answer["offer"]["d_prognosis_id"], sum["id"], "{answer}");
    // Bad input names its field and stores nothing.
    let before = count(&app, "d_prognoses").await;
    let r = app
        .post(
            &path,
            &json!({"period": "2024-01-15", "isp_duration": "PT5M"}),
        )
        .await;
    assert_problem(r, StatusCode::UNPROCESSABLE_ENTITY, Some("isp_duration")).await;
    let r = app
        .post(
            "/v1/congestion-points/ean.871685900012636599/d-prognoses",
            &json!({"period": "2024-01-15", "isp_duration": "PT15M"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    assert_eq!(count(&app, "d_prognoses").await, before);
    app.stop().await;
}

/// Twins' day starts are persisted: a restarted process (or another replica) answers a day from
/// the stored start with the same figures, and the next day starts where the day's run ended,
/// which is where its warm-up from the stored start gets.
#[tokio::test]
async fn day_starts_are_persisted_and_the_next_day_warms_up_from_them() {
    let prognosis = |app: &TestApp, id: String, day: &'static str| {
        let (client, url) = (
            app.client.clone(),
            app.url(&format!("/v1/buildings/{id}/d-prognoses")),
        );
        async move {
            let r = client
                .post(url)
                .json(&json!({"period": day, "isp_duration": "PT15M"}))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), StatusCode::CREATED);
            let p: Value = r.json().await.unwrap();
            p["isps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|i| i["power"].as_i64().unwrap())
                .collect::<Vec<i64>>()
        }
    };
    let kwh = |isps: &[i64]| isps.iter().sum::<i64>() as f64 * 0.25 / 1000.0;
    let dir = tempfile::tempdir().unwrap();
    let app = common::app_at(&dir, None).await;
    let id = building(&app).await["id"].as_str().unwrap().to_owned();
    let first = prognosis(&app, id.clone(), "2024-01-15").await;
    // The day's start, and where its run ended: the next day's start.
    assert_eq!(common::count_rows(&app.db, "twin_day_states").await, 2);
    app.stop().await;

    // A fresh process on the same database: the stored start, the same figures, nothing new.
    let app = common::app_at(&dir, None).await;
    assert_eq!(prognosis(&app, id.clone(), "2024-01-15").await, first);
    assert_eq!(common::count_rows(&app.db, "twin_day_states").await, 2);

    // The next day starts where the day's run ended (and keeps its own end); a second replica
    // on the same database agrees.
    let next = prognosis(&app, id.clone(), "2024-01-16").await;
    assert_eq!(common::count_rows(&app.db, "twin_day_states").await, 3);
    let replica = common::app_at(&dir, None).await;
    assert_eq!(prognosis(&replica, id.clone(), "2024-01-16").await, next);
    replica.stop().await;

    // The same house on another database that has the 15th's start but not its end: the 16th
    // warms up from that start over the 15th, and gets the same figures.
    let warm_dir = tempfile::tempdir().unwrap();
    let warm = common::app_at(&warm_dir, None).await;
    let warm_id = building(&warm).await["id"].as_str().unwrap().to_owned();
    assert_eq!(prognosis(&warm, warm_id.clone(), "2024-01-15").await, first);
    let pool = common::raw_pool(&warm.db).await;
    let latest: i64 = sqlx::query_scalar("SELECT MAX(day_start_s) FROM twin_day_states")
        .fetch_one(&pool)
        .await
        .unwrap();
    sqlx::query("DELETE FROM twin_day_states WHERE day_start_s = $1")
        .bind(latest)
        .execute(&pool)
        .await
        .unwrap();
    pool.close().await;
    assert_eq!(common::count_rows(&warm.db, "twin_day_states").await, 1);
    assert_eq!(prognosis(&warm, warm_id, "2024-01-16").await, next);
    warm.stop().await;

    // And the stored end is what the next day starts from, each building its own: of two
    // buildings of the same house, one's end a kelvin colder indoors (the state's third word)
    // under the same name, that one needs more heat on the 16th and the other not.
    let cold_dir = tempfile::tempdir().unwrap();
    let cold = common::app_at(&cold_dir, None).await;
    let cold_id = building(&cold).await["id"].as_str().unwrap().to_owned();
    let twin_id = building(&cold).await["id"].as_str().unwrap().to_owned();
    prognosis(&cold, cold_id.clone(), "2024-01-15").await;
    prognosis(&cold, twin_id.clone(), "2024-01-15").await;
    assert_eq!(common::count_rows(&cold.db, "twin_day_states").await, 4);
    let pool = common::raw_pool(&cold.db).await;
    let (key, state): (String, String) = sqlx::query_as(
        "SELECT key_digest, state FROM twin_day_states WHERE building_id = $1
         ORDER BY day_start_s DESC LIMIT 1",
    )
    .bind(&cold_id)
    .fetch_one(&pool)
    .await
    .unwrap();
    use base64::Engine;
    let mut bytes = base64::engine::general_purpose::STANDARD
        .decode(state)
        .unwrap();
    let indoor = f64::from_le_bytes(bytes[16..24].try_into().unwrap());
    bytes[16..24].copy_from_slice(&(indoor - 1.0).to_le_bytes());
    sqlx::query("UPDATE twin_day_states SET state = $1 WHERE key_digest = $2")
        .bind(base64::engine::general_purpose::STANDARD.encode(&bytes))
        .bind(&key)
        .execute(&pool)
        .await
        .unwrap();
    pool.close().await;
    assert_eq!(prognosis(&cold, twin_id, "2024-01-16").await, next);
    let colder = prognosis(&cold, cold_id, "2024-01-16").await;
    assert!(
        kwh(&colder) > kwh(&next) + 0.5,
        "{:.2} kWh from the colder end, {:.2} kWh from the day's",
        kwh(&colder),
        kwh(&next)
    );
    cold.stop().await;

    // The same house on a database without stored starts: the full warm-up. The warm-up from the
    // stored start has simulated a day longer, so the two differ a little, not much.
    let fresh_dir = tempfile::tempdir().unwrap();
    let fresh = common::app_at(&fresh_dir, None).await;
    let fresh_id = building(&fresh).await["id"].as_str().unwrap().to_owned();
    let full = prognosis(&fresh, fresh_id.clone(), "2024-01-16").await;
    let (chained_kwh, full_kwh) = (kwh(&next), kwh(&full));
    assert_ne!(next, full, "warmed up from the stored start, not in full");
    println!("16 Jan: {chained_kwh:.3} kWh from the stored start, {full_kwh:.3} kWh in full");
    assert!(
        (chained_kwh / full_kwh - 1.0).abs() < 0.05,
        "{chained_kwh:.2} kWh from the stored start, {full_kwh:.2} kWh warmed up in full"
    );

    app.stop().await;
    fresh.stop().await;
}

/// The figures of a JSON answer equal another's: numbers within 1e-9 (relative, or absolute near
/// zero), every other value the same, identifiers (keys naming an id or a reference) skipped.
fn assert_same_figures(a: &Value, b: &Value, at: &str) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(
                x.keys().collect::<Vec<_>>(),
                y.keys().collect::<Vec<_>>(),
                "{at}"
            );
            for (key, value) in x {
                if key.contains("id") || key.contains("reference") {
                    continue;
                }
                assert_same_figures(value, &y[key], &format!("{at}.{key}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{at}");
            for (k, (u, v)) in x.iter().zip(y).enumerate() {
                assert_same_figures(u, v, &format!("{at}[{k}]"));
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-9 * x.abs().max(y.abs()).max(1.0),
                "{at}: {x} against {y}"
            );
        }
        _ => assert_eq!(a, b, "{at}"),
    }
}

/// A congestion point's buildings simulated together (their plants stepped in one batch, each
/// policy asked once per step for all of them) give the same day-ahead D-prognoses and the same
/// offer, to 1e-9, as house by house (`point_batch_buildings` = 1): the sums and every
/// building's part, with houses of other sizes and of three controllers on the point. The
/// request sent again makes the same options.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_congestion_point_simulated_together_offers_what_it_offers_house_by_house() {
    let (clock, tomorrow) = common::winter_tomorrow();
    let houses = [
        json!({"tank_volume_m3": 0.5}),
        json!({"tank_volume_m3": 1.2, "transmission_w_per_k": 160.0}),
        json!({"heat_capacity_j_per_k": 12.0e6}),
        json!({}),
        json!({"tank_volume_m3": 0.8}),
    ];
    let policies = [
        "comfort-flex",
        "comfort-flex",
        "economy-flex",
        "rbc",
        "comfort-flex",
    ];
    let mut answers = Vec::new();
    for batch in [1000, 1] {
        let dir = tempfile::tempdir().unwrap();
        let app = spawn_app(
            &dir.path().join("heatflex.db"),
            Some(shipped_policies()),
            ServiceConfig {
                clock,
                point_batch_buildings: batch,
                ..ServiceConfig::default()
            },
        )
        .await;
        for (n, (parameters, policy)) in houses.iter().zip(policies).enumerate() {
            let r = app
                .post(
                    "/v1/buildings",
                    &json!({"name": format!("house {n}"), "congestion_point": common::CP,
                            "policy": policy, "parameters": parameters}),
                )
                .await;
            assert_eq!(
                r.status(),
                StatusCode::CREATED,
                "{}",
                r.text().await.unwrap()
            );
        }
        let prognoses = app
            .post_json(
                &format!("/v1/congestion-points/{}/d-prognoses", common::CP),
                &json!({"period": tomorrow.to_string(), "isp_duration": "PT15M"}),
            )
            .await;
        let mut request = tomorrows_request(None, tomorrow, "Europe/Stockholm", clock);
        request["isps"][1]["min_power"] = json!(-15000);
        let answer: Value = app
            .post("/v1/flex-requests", &request)
            .await
            .json()
            .await
            .unwrap();
        assert!(answer["offer"].is_object(), "no offer: {answer}");
        assert_eq!(answer["d_prognosis_id"], prognoses["sum"]["id"]);
        // Sent again with a new message id: the options kept per house make the same offer.
        request["message_id"] = json!(uuid());
        let again: Value = app
            .post("/v1/flex-requests", &request)
            .await
            .json()
            .await
            .unwrap();
        assert_ne!(again["offer"]["id"], answer["offer"]["id"]);
        assert_eq!(
            again["offer"]["options"], answer["offer"]["options"],
            "a repeated request"
        );
        app.stop().await;
        answers.push((prognoses, answer["offer"].clone()));
    }
    let (together, by_house) = (&answers[0].0, &answers[1].0);
    assert_eq!(together["parts"].as_array().unwrap().len(), 5);
    let isps = |p: &Value| -> Vec<Value> {
        let parts = p["parts"].as_array().unwrap().iter();
        parts
            .chain([&p["sum"]])
            .map(|d| d["isps"].clone())
            .collect()
    };
    assert_same_figures(
        &json!(isps(together)),
        &json!(isps(by_house)),
        "D-prognoses",
    );
    let answers: Vec<Value> = answers.into_iter().map(|(_, offer)| offer).collect();
    let options = answers[0]["options"].as_array().unwrap();
    assert!(!options.is_empty());
    assert_eq!(options[0]["parts"].as_array().unwrap().len(), 5);
    assert_same_figures(&answers[0]["options"], &answers[1]["options"], "options");
}
