//! A house's gateway over real HTTP: a token bound to one building, the registration, telemetry
//! stored as state samples and answered with the plan, the plan of an ordered option (what was
//! offered, inside the delivery guard, re-synchronised to the telemetry), and the instructions'
//! statuses.

mod common;

use chrono::{DateTime, Duration, Utc};
use common::{TestApp, app_at, client_with_token, heatflex, shipped_policies, spawn_app_with};
use heatflex::config::Settings;
use reqwest::StatusCode;
use serde_json::{Value, json};

async fn building(app: &TestApp, extra: Value) -> String {
    let mut body = json!({"name": "Villa Ek", "congestion_point": common::CP});
    for (k, v) in extra.as_object().unwrap() {
        body[k] = v.clone();
    }
    let r = app.post("/v1/buildings", &body).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

fn gateway_token(app: &TestApp, building: &str) -> String {
    let (ok, stdout, stderr) = heatflex(
        app,
        &[
            "tokens",
            "create",
            "--account",
            "local",
            "--scope",
            "gateway",
            "--building",
            building,
        ],
    );
    assert!(ok, "{stderr}");
    stdout.trim().to_owned()
}

fn sample(at: DateTime<Utc>, indoor_c: f64, tank_c: f64) -> Value {
    json!({"measured_at": at.to_rfc3339(), "indoor_c": indoor_c, "tank_c": tank_c,
           "outdoor_c": -4.0, "power_w": 1200.0, "mode": "LOCAL"})
}

async fn problem_field(r: reqwest::Response, status: StatusCode) -> Value {
    assert_eq!(r.status(), status);
    assert_eq!(
        r.headers()["content-type"].to_str().unwrap(),
        "application/problem+json"
    );
    let p: Value = r.json().await.unwrap();
    p["field"].clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gateway_token_reaches_its_own_building_and_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_at(&dir, None).await;
    let mine = building(&app, json!({})).await;
    let other = building(&app, json!({"name": "Villa Alm"})).await;

    // The CLI binds a gateway token to one of the account's buildings, and only a gateway token.
    for (args, field) in [
        (vec!["--scope", "gateway"], "building"),
        (
            vec!["--scope", "read", "--building", mine.as_str()],
            "building",
        ),
        (vec!["--scope", "gateway", "--building", "nope"], "building"),
    ] {
        let mut all = vec!["tokens", "create", "--account", "local"];
        all.extend(args);
        let (ok, _, stderr) = heatflex(&app, &all);
        assert!(!ok && stderr.contains(field), "{all:?}: {stderr}");
    }
    let token = gateway_token(&app, &mine);
    let gateway = client_with_token(&token);
    let url = |p: &str| app.url(p);

    let registration = json!({"accepts": {"sg_ready": true, "power_limit": true},
                              "min_on_s": 600, "min_off_s": 900,
                              "comfort_min_c": 19.5, "comfort_max_c": 23.0});
    let put = |path: String, body: Value| {
        let gateway = gateway.clone();
        async move { gateway.put(path).json(&body).send().await.unwrap() }
    };
    // Before a registration: what plans assume, every form.
    let assumed: Value = gateway
        .get(url(&format!("/v1/buildings/{mine}/gateway")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(assumed["registered"], false);
    assert_eq!(assumed["accepts"]["curve_offset"], true);
    assert_eq!(assumed["comfort_min_c"], 20.0);
    let r = put(
        url(&format!("/v1/buildings/{mine}/gateway")),
        registration.clone(),
    )
    .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let r = put(
        url(&format!("/v1/buildings/{mine}/gateway")),
        registration.clone(),
    )
    .await;
    assert_eq!(r.status(), StatusCode::OK);
    let got: Value = gateway
        .get(url(&format!("/v1/buildings/{mine}/gateway")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(got["min_off_s"], 900);
    assert_eq!(got["registered"], true);
    assert_eq!(got["accepts"]["sg_ready"], true);
    assert_eq!(got["accepts"]["curve_offset"], false);
    for (body, field) in [
        (
            json!({"accepts": {}, "comfort_min_c": 20.0, "comfort_max_c": 22.0}),
            "accepts",
        ),
        (
            json!({"accepts": {"sg_ready": true}, "comfort_min_c": 21.5, "comfort_max_c": 22.0}),
            "comfort_max_c",
        ),
        (
            json!({"accepts": {"sg_ready": true}, "min_on_s": 99999, "comfort_min_c": 20.0, "comfort_max_c": 22.0}),
            "min_on_s",
        ),
    ] {
        let r = put(url(&format!("/v1/buildings/{mine}/gateway")), body).await;
        assert_eq!(
            problem_field(r, StatusCode::UNPROCESSABLE_ENTITY).await,
            field
        );
    }

    // Another building answers as one of another account would; every other operation is 403.
    let now: DateTime<Utc> = common::TEST_NOW.parse().unwrap();
    let telemetry = json!({"samples": [sample(now - Duration::minutes(2), 21.0, 40.0)]});
    for r in [
        put(
            url(&format!("/v1/buildings/{other}/gateway")),
            registration.clone(),
        )
        .await,
        gateway
            .post(url(&format!("/v1/buildings/{other}/telemetry")))
            .json(&telemetry)
            .send()
            .await
            .unwrap(),
        gateway
            .get(url(&format!("/v1/buildings/{other}/dispatch")))
            .send()
            .await
            .unwrap(),
    ] {
        assert_eq!(r.status(), StatusCode::NOT_FOUND);
    }
    for r in [
        gateway.get(url("/v1/buildings")).send().await.unwrap(),
        gateway
            .get(url(&format!("/v1/buildings/{mine}")))
            .send()
            .await
            .unwrap(),
        gateway
            .get(url(&format!("/v1/buildings/{mine}/history")))
            .send()
            .await
            .unwrap(),
        gateway
            .post(url("/v1/flex-requests"))
            .json(&common::flex_request_for(&mine))
            .send()
            .await
            .unwrap(),
        gateway.get(url("/v1/flex-offers/x")).send().await.unwrap(),
        gateway
            .post(url("/v1/flex-orders"))
            .json(&json!({"flex_offer_id": "x", "option_reference": "option-1", "order_reference": "o"}))
            .send()
            .await
            .unwrap(),
        gateway.get(url("/v1/flex-orders/x")).send().await.unwrap(),
        gateway
            .get(url("/v1/flex-orders/x/settlement"))
            .send()
            .await
            .unwrap(),
        gateway
            .get(url("/v1/settlements?month=2024-01"))
            .send()
            .await
            .unwrap(),
    ] {
        assert_eq!(r.status(), StatusCode::FORBIDDEN, "{}", r.url());
    }

    // A bad sample stores none of its request, and names itself.
    let bad = json!({"samples": [sample(now - Duration::minutes(3), 21.0, 40.0),
                                 sample(now - Duration::minutes(2), 21.0, 140.0)]});
    let r = gateway
        .post(url(&format!("/v1/buildings/{mine}/telemetry")))
        .json(&bad)
        .send()
        .await
        .unwrap();
    assert_eq!(
        problem_field(r, StatusCode::UNPROCESSABLE_ENTITY).await,
        "samples[1].tank_c"
    );
    let mut listed = sample(now, 21.0, 40.0);
    listed["applied"] = json!([null, null]);
    let r = gateway
        .post(url(&format!("/v1/buildings/{mine}/telemetry")))
        .json(&json!({ "samples": [listed] }))
        .send()
        .await
        .unwrap();
    assert_eq!(
        problem_field(r, StatusCode::UNPROCESSABLE_ENTITY).await,
        "samples[0].applied"
    );
    let future = json!({"samples": [sample(now + Duration::hours(1), 21.0, 40.0)]});
    let r = gateway
        .post(url(&format!("/v1/buildings/{mine}/telemetry")))
        .json(&future)
        .send()
        .await
        .unwrap();
    assert_eq!(
        problem_field(r, StatusCode::UNPROCESSABLE_ENTITY).await,
        "samples[0].measured_at"
    );
    assert_eq!(common::count_rows(&app.db, "measurements").await, 0);

    // Telemetry is stored once per instant and answered with the plan: the building runs the
    // default learned policy, so it has one all day.
    let two = json!({"samples": [sample(now - Duration::minutes(3), 21.0, 40.0),
                                 sample(now - Duration::minutes(2), 21.1, 40.5)]});
    let post_two = || {
        gateway
            .post(url(&format!("/v1/buildings/{mine}/telemetry")))
            .json(&two)
            .send()
    };
    let r = post_two().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.headers()["heatflex-samples-new"], "2");
    let plan: Value = r.json().await.unwrap();
    let r = post_two().await.unwrap();
    assert_eq!(r.headers()["heatflex-samples-replaced"], "2");
    assert_eq!(common::count_rows(&app.db, "measurements").await, 2);
    assert!(plan["order_id"].is_null());
    assert_eq!(plan["on_expiry"], "LOCAL_CURVE");
    assert_eq!(plan["heartbeat_timeout_s"], 600);
    let instructions = plan["instructions"].as_array().unwrap();
    assert_eq!(instructions.len(), 12, "{plan}");
    let first = &instructions[0];
    // One instruction per 5-minute step, aligned to the clock, in the forms the device takes.
    let at: DateTime<Utc> = first["execution_time"].as_str().unwrap().parse().unwrap();
    assert_eq!(at.timestamp() % 300, 0);
    assert!(at <= now && now < at + Duration::minutes(5));
    assert!(first["sg_ready"].is_string() && first["power_limit_w"].is_number());
    assert!(first.get("curve_offset_steps").is_none() && first.get("supply_setpoint_c").is_none());
    assert_eq!(
        plan["valid_until"]
            .as_str()
            .unwrap()
            .parse::<DateTime<Utc>>()
            .unwrap(),
        at + Duration::minutes(60)
    );

    // Statuses follow the life-cycle.
    let id = first["id"].as_str().unwrap();
    let status = |building: &str, id: &str, body: Value| {
        let gateway = gateway.clone();
        let path = url(&format!(
            "/v1/buildings/{building}/instructions/{id}/status"
        ));
        async move { gateway.post(path).json(&body).send().await.unwrap() }
    };
    let r = status(&mine, id, json!({"status": "ACCEPTED"})).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.json::<Value>().await.unwrap()["previous"].is_null());
    let r = status(&mine, id, json!({"status": "STARTED"})).await;
    assert_eq!(r.json::<Value>().await.unwrap()["previous"], "ACCEPTED");
    let r = status(&mine, id, json!({"status": "ACCEPTED"})).await;
    assert_eq!(problem_field(r, StatusCode::CONFLICT).await, "status");
    let second = instructions[1]["id"].as_str().unwrap();
    let r = status(&mine, second, json!({"status": "REJECTED"})).await;
    assert_eq!(
        problem_field(r, StatusCode::UNPROCESSABLE_ENTITY).await,
        "reason"
    );
    let r = status(
        &mine,
        second,
        json!({"status": "REJECTED", "reason": "defrost"}),
    )
    .await;
    assert_eq!(r.status(), StatusCode::OK);
    // The plan shows what was reported; another building's instruction is not found.
    let again: Value = gateway
        .get(url(&format!("/v1/buildings/{mine}/dispatch")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(again["instructions"][0]["status"], "STARTED");
    assert_eq!(again["instructions"][1]["status"], "REJECTED");
    let r = status(
        &mine,
        &format!("{other}-20240114T2200Z"),
        json!({"status": "ACCEPTED"}),
    )
    .await;
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    let r = status(&other, id, json!({"status": "ACCEPTED"})).await;
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_twin_is_resynchronised_to_the_latest_telemetry() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_at(&dir, Some("2024-01-15T10:02:00Z")).await;
    let id = building(&app, json!({})).await;
    let now: DateTime<Utc> = "2024-01-15T10:02:00Z".parse().unwrap();
    let post = |samples: Value| {
        let client = app.client.clone();
        let path = app.url(&format!("/v1/buildings/{id}/telemetry"));
        async move {
            let r = client
                .post(path)
                .json(&json!({ "samples": samples }))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), StatusCode::OK);
            r.json::<Value>().await.unwrap()
        }
    };
    let warm = post(json!([sample(now - Duration::minutes(1), 22.6, 48.0)])).await;
    let cold = post(json!([sample(now, 19.2, 30.0)])).await;
    assert_eq!(
        warm["resynced_to"]
            .as_str()
            .unwrap()
            .parse::<DateTime<Utc>>()
            .unwrap(),
        now - Duration::minutes(1)
    );
    assert_eq!(
        cold["resynced_to"]
            .as_str()
            .unwrap()
            .parse::<DateTime<Utc>>()
            .unwrap(),
        now
    );
    let indoor = |plan: &Value| {
        plan["instructions"][0]["expected_indoor_c"]
            .as_f64()
            .unwrap()
    };
    // Five minutes on, each house is still near where it was measured.
    assert!((indoor(&warm) - 22.6).abs() < 0.3, "{}", indoor(&warm));
    assert!((indoor(&cold) - 19.2).abs() < 0.3, "{}", indoor(&cold));
    app.stop().await;
}

/// A gateway's requests are charged to its own bucket, not its account's: one that runs out is
/// told so (429, `Retry-After`), and neither the account nor another building's gateway notices.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gateway_spends_its_own_request_budget() {
    let dir = tempfile::tempdir().unwrap();
    let mut settings = Settings {
        policies: Some(shipped_policies()),
        ..Settings::new(dir.path().join("heatflex.db"))
    };
    settings.limits.gateway_requests = heatflex::http::rate_limit::RateLimit {
        per_second: 0.001,
        burst: 3.0,
    };
    settings.limits.account_requests = heatflex::http::rate_limit::RateLimit {
        per_second: 0.001,
        burst: 20.0,
    };
    let app = spawn_app_with(settings).await;
    let (a, b) = (
        building(&app, json!({})).await,
        building(&app, json!({})).await,
    );
    let (gateway_a, gateway_b) = (
        client_with_token(&gateway_token(&app, &a)),
        client_with_token(&gateway_token(&app, &b)),
    );
    let get = |client: &reqwest::Client, id: &str| {
        client
            .get(app.url(&format!("/v1/buildings/{id}/gateway")))
            .send()
    };
    for _ in 0..3 {
        assert_eq!(get(&gateway_a, &a).await.unwrap().status(), StatusCode::OK);
    }
    let refused = get(&gateway_a, &a).await.unwrap();
    assert_eq!(refused.status(), StatusCode::TOO_MANY_REQUESTS);
    assert!(refused.headers().contains_key("retry-after"));
    let problem: Value = refused.json().await.unwrap();
    assert!(
        problem["detail"]
            .as_str()
            .unwrap()
            .contains(&format!("the gateway of building {a}")),
        "{problem}"
    );
    assert_eq!(get(&gateway_b, &b).await.unwrap().status(), StatusCode::OK);
    // The account made two buildings and two tokens' worth of nothing: its own 20 are left but
    // for those two requests, whatever its gateways sent.
    for _ in 0..18 {
        assert_eq!(
            app.get(&format!("/v1/buildings/{a}")).await.status(),
            StatusCode::OK
        );
    }
    assert_eq!(
        app.get(&format!("/v1/buildings/{a}")).await.status(),
        StatusCode::TOO_MANY_REQUESTS
    );
    app.stop().await;
}

/// The plan keeps a registered compressor timer, counted from the telemetry: a compressor that
/// ran for half an hour and stopped at the latest sample stays off for its minimum standstill in
/// a cold house, where the same house without timers starts it at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_plan_keeps_the_compressors_timers() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_at(&dir, Some("2024-01-15T10:02:00Z")).await;
    let now: DateTime<Utc> = "2024-01-15T10:00:00Z".parse().unwrap();
    let history: Vec<Value> = (0..=6)
        .map(|k| {
            let mut s = sample(now - Duration::minutes(30 - 5 * k), 19.6, 31.0);
            s["mode"] = json!("FOLLOWING");
            s["power_w"] = json!(if k == 6 { 0.0 } else { 3000.0 });
            s
        })
        .collect();
    let mut first_powers = Vec::new();
    for min_off_s in [0, 1800] {
        let id = building(&app, json!({})).await;
        let r = app
            .put(
                &format!("/v1/buildings/{id}/gateway"),
                &json!({"accepts": {"curve_offset": true, "power_limit": true},
                        "min_on_s": 600, "min_off_s": min_off_s,
                        "comfort_min_c": 19.0, "comfort_max_c": 23.0}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::CREATED);
        let r = app
            .post(
                &format!("/v1/buildings/{id}/telemetry"),
                &json!({ "samples": history }),
            )
            .await;
        assert_eq!(r.status(), StatusCode::OK, "{}", r.text().await.unwrap());
        let plan: Value = r.json().await.unwrap();
        assert_eq!(
            plan["instructions"][0]["execution_time"],
            "2024-01-15T10:00:00Z"
        );
        let powers: Vec<f64> = plan["instructions"].as_array().unwrap()[..6]
            .iter()
            .map(|i| i["expected_power_w"].as_f64().unwrap())
            .collect();
        first_powers.push(powers);
    }
    let (free, timed) = (&first_powers[0], &first_powers[1]);
    assert!(
        free[0] > 500.0,
        "a cold house without timers heats at once: {free:?}"
    );
    assert!(
        timed.iter().all(|&w| w < 100.0),
        "a compressor stopped at 10:00 with a 30-minute standstill is off until 10:30: {timed:?}"
    );
    app.stop().await;
}

/// An ordered option of a building on the heating curve (`rbc`): nothing to instruct before the
/// option; during it, the option's run as offered (what the twin ran when the offer was made,
/// inside its delivery guard), and with telemetry, that run from the measured state.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_ordered_option_is_dispatched_as_it_was_offered() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_at(&dir, None).await;
    let id = building(&app, json!({"policy": "rbc"})).await;
    let r = app
        .post("/v1/flex-requests", &common::flex_request_for(&id))
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let answer: Value = r.json().await.unwrap();
    let offer = &answer["offer"];
    let option = offer["options"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["band_share"].is_number() && o["preheat_hours"] == 0.0)
        .unwrap_or_else(|| panic!("a guarded option without pre-heating: {offer}"))
        .clone();
    let r = app
        .post(
            "/v1/flex-orders",
            &json!({"flex_offer_id": offer["id"], "option_reference": option["option_reference"],
                    "order_reference": "evening"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let order: Value = r.json().await.unwrap();
    // The evening before: a house on its curve gets nothing to run.
    let token = gateway_token(&app, &id);
    let gateway = client_with_token(&token);
    let dispatch = |app: &TestApp| {
        let path = app.url(&format!("/v1/buildings/{id}/dispatch"));
        let gateway = gateway.clone();
        async move { gateway.get(path).send().await.unwrap() }
    };
    assert_eq!(dispatch(&app).await.status(), StatusCode::NO_CONTENT);
    app.stop().await;

    // 10 minutes into the first requested ISP (69: 16:00–16:15 UTC).
    let during = app_at(&dir, Some("2024-01-15T16:10:00Z")).await;
    let r = dispatch(&during).await;
    assert_eq!(r.status(), StatusCode::OK);
    let plan: Value = r.json().await.unwrap();
    assert_eq!(plan["order_id"], order["id"]);
    assert_eq!(plan["controller"], "rbc");
    assert!(plan["resynced_to"].is_null());
    let instructions = plan["instructions"].as_array().unwrap();
    assert_eq!(instructions[0]["execution_time"], "2024-01-15T16:10:00Z");
    // Each whole ISP of the plan uses what the option's run used in it when it was offered.
    let profile = option["profile"]["energy_kwh"].as_array().unwrap();
    for (isp, steps) in [(70, 1..4), (71, 4..7), (72, 7..10)] {
        let planned_kwh: f64 = instructions[steps]
            .iter()
            .map(|i| i["expected_power_w"].as_f64().unwrap() * 300.0 / 3.6e6)
            .sum();
        let offered_kwh = profile[isp - 1].as_f64().unwrap();
        assert!(
            (planned_kwh - offered_kwh).abs() < 0.002,
            "ISP {isp}: planned {planned_kwh} kWh, offered {offered_kwh} kWh"
        );
    }
    let baseline = option["profile"]["baseline_energy_kwh"].as_array().unwrap();
    assert!(
        baseline[69].as_f64().unwrap() - profile[69].as_f64().unwrap() > 0.05,
        "the option changes ISP 70: {option}"
    );
    // The guard holds the compressor in the requested ISPs: SG Ready blocks where it is off.
    for i in instructions {
        if i["sg_ready"] == "BLOCKED" {
            assert!(i["expected_power_w"].as_f64().unwrap() < 500.0, "{i}");
            assert_eq!(i["power_limit_w"], 0.0);
        }
    }
    assert!(
        instructions.iter().any(|i| i["sg_ready"] != "NORMAL"),
        "the guard acts in the requested ISPs: {plan}"
    );

    // With telemetry the run goes on from the measured state: a house measured colder than its
    // twin is expected colder.
    let now: DateTime<Utc> = "2024-01-15T16:10:00Z".parse().unwrap();
    // The order's delivery before any telemetry: the twin's own plan delivers; nothing is
    // measured of an ISP that is not over.
    let delivery_path = format!("/v1/flex-orders/{}/delivery", order["id"].as_str().unwrap());
    let delivery: Value = during.get(&delivery_path).await.json().await.unwrap();
    assert_eq!(delivery["complete"], false);
    assert_eq!(delivery["houses"][0]["followed"], true, "{delivery}");
    assert_eq!(delivery["houses"][0]["samples"], 0);
    let isp = |d: &Value, n: i64| {
        d["isps"]
            .as_array()
            .unwrap()
            .iter()
            .find(|i| i["start"] == n)
            .unwrap()
            .clone()
    };
    let first = isp(&delivery, 69);
    assert!(
        first["measured_w"].is_null() && first["requested"] == true,
        "{first}"
    );
    assert_eq!(
        first["target_w"].as_f64().unwrap(),
        first["baseline_w"].as_f64().unwrap() + first["ordered_w"].as_f64().unwrap()
    );
    let projected = |d: &Value| d["projected_isps_delivered_share"].as_f64().unwrap();
    assert!(
        projected(&delivery) >= 0.8,
        "the twin's own plan delivers: {delivery}"
    );

    let following = |at: DateTime<Utc>, indoor_c: f64| {
        let mut s = sample(at, indoor_c, 30.0);
        s["mode"] = json!("FOLLOWING");
        s["power_w"] = json!(0.0);
        s
    };
    let r = gateway
        .post(during.url(&format!("/v1/buildings/{id}/telemetry")))
        .json(
            &json!({"samples": [following(now - Duration::minutes(5), 20.4),
                                  following(now, 19.6)]}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let resynced: Value = r.json().await.unwrap();
    assert_eq!(resynced["order_id"], order["id"]);
    assert_eq!(resynced["resynced_to"], "2024-01-15T16:10:00Z");
    let first_indoor = |p: &Value| p["instructions"][0]["expected_indoor_c"].as_f64().unwrap();
    assert!(
        first_indoor(&resynced) < first_indoor(&plan) - 0.3,
        "measured 19.6 °C: {} against the twin's {}",
        first_indoor(&resynced),
        first_indoor(&plan)
    );
    // Measured at 19.6 °C, under the band, the house must heat: the projection falls under 80 %,
    // which is counted for the operators (who tell the DSO); the house still follows.
    let delivery: Value = during.get(&delivery_path).await.json().await.unwrap();
    assert_eq!(delivery["houses"][0]["samples"], 2);
    assert_eq!(delivery["houses"][0]["followed"], true, "{delivery}");
    assert!(projected(&delivery) < 0.8, "{delivery}");
    let metrics = during.get("/metrics").await.text().await.unwrap();
    assert!(
        metrics
            .lines()
            .any(|l| l.starts_with("heatflex_deliveries_at_risk_total") && !l.ends_with(" 0")),
        "{metrics}"
    );
    // A rejected instruction marks the house as not following.
    let next = resynced["instructions"][1]["id"].as_str().unwrap();
    let r = gateway
        .post(during.url(&format!("/v1/buildings/{id}/instructions/{next}/status")))
        .json(&json!({"status": "REJECTED", "reason": "household override"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let delivery: Value = during.get(&delivery_path).await.json().await.unwrap();
    assert_eq!(delivery["houses"][0]["followed"], false);
    assert!(
        delivery["houses"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("household override"),
        "{delivery}"
    );
    // A gateway token cannot read the order's delivery.
    let r = gateway
        .get(during.url(&delivery_path))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    during.stop().await;

    // After the option's run, a house on its curve has nothing to run again, and the delivery is
    // complete: ISP 69, measured at 0 W while the guard held the compressor, delivered its order.
    let after = app_at(&dir, Some("2024-01-16T12:00:00Z")).await;
    assert_eq!(dispatch(&after).await.status(), StatusCode::NO_CONTENT);
    let delivery: Value = after.get(&delivery_path).await.json().await.unwrap();
    assert_eq!(delivery["complete"], true);
    let first = isp(&delivery, 69);
    assert_eq!(first["measured_w"], 0.0, "{first}");
    let ordered = first["ordered_w"].as_f64().unwrap();
    let expected_delivered = (first["measured_w"].as_f64().unwrap()
        - first["baseline_w"].as_f64().unwrap())
    .clamp(ordered, 0.0);
    assert_eq!(
        first["delivered_w"].as_f64().unwrap(),
        expected_delivered.round()
    );
    let counted = delivery["isps"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|i| i["requested"] == true && i["ordered_w"] != 0.0)
        .count();
    let delivered_69 = expected_delivered.abs() >= 0.8 * ordered.abs();
    assert_eq!(
        delivery["isps_delivered_share"].as_f64().unwrap(),
        if delivered_69 {
            1.0 / counted as f64
        } else {
            0.0
        },
        "only ISP 69 was measured: {delivery}"
    );
    after.stop().await;
}

/// Re-dispatch: two houses of a congestion point ordered to consume more in the evening; when one
/// rejects its instructions, the plan of the other raises its guard's floors to make up for it,
/// so it is planned to draw more in the requested ISPs still to come.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_houses_that_follow_are_replanned_when_one_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let app = app_at(&dir, None).await;
    let a = building(&app, json!({"policy": "rbc"})).await;
    let b = building(&app, json!({"name": "Villa Alm", "policy": "rbc"})).await;
    let mut request = common::flex_request_for(&a);
    request.as_object_mut().unwrap().remove("building_id");
    request["isps"] = json!([{"disposition": "Requested", "min_power": 400, "max_power": 9000,
                              "start": 69, "duration": 8}]);
    let r = app.post("/v1/flex-requests", &request).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let answer: Value = r.json().await.unwrap();
    let offer = &answer["offer"];
    let option = offer["options"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["band_share"] == 1.0 && o["preheat_hours"] == 0.0)
        .unwrap_or_else(|| panic!("a guarded option: {offer}"))
        .clone();
    let r = app
        .post(
            "/v1/flex-orders",
            &json!({"flex_offer_id": offer["id"], "option_reference": option["option_reference"],
                    "order_reference": "evening"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    app.stop().await;

    // 16:05 UTC, in the first requested ISP (69: 16:00–16:15): both follow.
    let plan_of = |app: &TestApp, id: &str| {
        let path = app.url(&format!("/v1/buildings/{id}/dispatch"));
        let client = app.client.clone();
        async move {
            let r = client.get(path).send().await.unwrap();
            assert_eq!(r.status(), StatusCode::OK);
            r.json::<Value>().await.unwrap()
        }
    };
    // What a plan expects in the requested ISPs 70–72 (16:15–17:00), kWh.
    let requested_kwh = |plan: &Value| -> f64 {
        plan["instructions"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|i| {
                let at = i["execution_time"].as_str().unwrap();
                ("2024-01-15T16:15:00Z".."2024-01-15T17:00:00Z").contains(&at)
            })
            .map(|i| i["expected_power_w"].as_f64().unwrap() * 300.0 / 3.6e6)
            .sum()
    };
    let before = app_at(&dir, Some("2024-01-15T16:05:00Z")).await;
    let a_alone = plan_of(&before, &a).await;
    let b_plan = plan_of(&before, &b).await;
    for i in b_plan["instructions"].as_array().unwrap() {
        let r = before
            .post(
                &format!(
                    "/v1/buildings/{b}/instructions/{}/status",
                    i["id"].as_str().unwrap()
                ),
                &json!({"status": "REJECTED", "reason": "the household is away"}),
            )
            .await;
        assert_eq!(r.status(), StatusCode::OK);
    }
    before.stop().await;

    // The next control step: B does not follow, and A is planned to make up for it.
    let after = app_at(&dir, Some("2024-01-15T16:10:00Z")).await;
    let a_replanned = plan_of(&after, &a).await;
    assert!(
        requested_kwh(&a_replanned) > requested_kwh(&a_alone) + 0.05,
        "A draws more in ISPs 70–72 once B refuses: {} kWh against {} kWh",
        requested_kwh(&a_replanned),
        requested_kwh(&a_alone)
    );
    after.stop().await;
}

/// `--clock-start T --clock-speed K`: the clock runs K times as fast, and a restart carries on
/// from its stored anchor instead of jumping back to T.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fast_clock_carries_on_across_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("heatflex.db");
    let port = common::free_port();
    let speed = [("HEATFLEX_CLOCK_SPEED", "720".to_owned())];
    let clock = |server: &common::ServerProcess| {
        let url = server.url("/health");
        async move {
            let health: Value = reqwest::get(url).await.unwrap().json().await.unwrap();
            assert_eq!(health["clock_speed"], 720.0);
            health["clock"]
                .as_str()
                .unwrap()
                .parse::<DateTime<Utc>>()
                .unwrap()
        }
    };
    let start: DateTime<Utc> = common::TEST_NOW.parse().unwrap();
    let mut first = common::ServerProcess::launch(&db, port, &speed).await;
    let before = clock(&first).await;
    tokio::time::sleep(std::time::Duration::from_secs(1)).await;
    let later = clock(&first).await;
    // One real second or more is at least 12 clock minutes.
    assert!(
        later - before >= Duration::minutes(12),
        "{before} → {later}"
    );
    first.child.kill().unwrap();
    first.child.wait().unwrap();
    let mut second = common::ServerProcess::launch(&db, port, &speed).await;
    let after = clock(&second).await;
    assert!(
        after > later && after > start + Duration::minutes(12),
        "{later} → {after}"
    );
    second.child.kill().unwrap();
    second.child.wait().unwrap();
}

/// The server is killed during an ordered option: the emulated house runs the plan it holds, hands
/// back to its own curve within the heartbeat timeout and stays in its comfort band; after the
/// restart the plan resumes, and every sample the server acknowledged is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_link_hands_back_to_the_curve_and_the_plan_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("heatflex.db");
    let port = common::free_port();
    let clock = [
        ("HEATFLEX_CLOCK_START", "2024-01-15T15:30:00Z".to_owned()),
        ("HEATFLEX_CLOCK_SPEED", "480".to_owned()),
    ];
    let server = common::ServerProcess::launch(&db, port, &clock).await;
    let building = server
        .post_json(
            "/v1/buildings",
            &json!({"name": "Villa Ek", "congestion_point": common::CP, "policy": "rbc"}),
        )
        .await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let answer = server
        .post_json("/v1/flex-requests", &common::flex_request_for(&building))
        .await;
    let option = answer["offer"]["options"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["band_share"].is_number())
        .unwrap()["option_reference"]
        .clone();
    server
        .post_json(
            "/v1/flex-orders",
            &json!({"flex_offer_id": answer["offer"]["id"], "option_reference": option,
                    "order_reference": "evening"}),
        )
        .await;
    let cli = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_heatflex"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let db_arg = common::db::db_arg(&server_db(&db));
    let token = cli(&[
        "tokens",
        "create",
        "--db",
        &db_arg,
        "--account",
        "local",
        "--scope",
        "gateway",
        "--building",
        &building,
    ]);
    let token_file = dir.path().join("gateway.token");
    std::fs::write(&token_file, token.trim()).unwrap();
    let log = dir.path().join("house.csv");
    let mut house = std::process::Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args([
            "emulate-house",
            "--building-id",
            &building,
            "--server",
            &server.base,
        ])
        .arg("--token-file")
        .arg(&token_file)
        .args(["--until", "2024-01-15T18:30:00Z", "--log"])
        .arg(&log)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let clock_of = |base: String| async move {
        let health: Value = reqwest::get(format!("{base}/health"))
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        health["clock"]
            .as_str()
            .unwrap()
            .parse::<DateTime<Utc>>()
            .unwrap()
    };
    // Into the requested window (16:00 UTC on), then the server dies for about 40 clock minutes.
    let target: DateTime<Utc> = "2024-01-15T16:30:00Z".parse().unwrap();
    while clock_of(server.base.clone()).await < target {
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    }
    let mut server = server;
    let killed_at = clock_of(server.base.clone()).await;
    server.child.kill().unwrap();
    server.child.wait().unwrap();
    tokio::time::sleep(std::time::Duration::from_secs(5)).await;
    let mut server = common::ServerProcess::launch(&db, port, &clock).await;
    let back_at = clock_of(server.base.clone()).await;
    assert!(house.wait().unwrap().success());
    let rows: Vec<Vec<String>> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_owned).collect())
        .collect();
    let at = |r: &Vec<String>| r[0].parse::<DateTime<Utc>>().unwrap();
    let mode = |from: DateTime<Utc>, to: DateTime<Utc>| -> Vec<String> {
        rows.iter()
            .filter(|r| at(r) >= from && at(r) < to)
            .map(|r| r[4].clone())
            .collect()
    };
    let heartbeat = Duration::seconds(600);
    // Following before the loss; its own curve from a heartbeat after it until the restart;
    // following again once the link is back (inside the order's window).
    assert!(
        mode(killed_at - Duration::minutes(20), killed_at)
            .iter()
            .all(|m| m == "FOLLOWING")
    );
    let lost = mode(killed_at + heartbeat, back_at);
    assert!(
        !lost.is_empty() && lost.iter().all(|m| m == "LOCAL"),
        "{lost:?}"
    );
    let resumed = mode(
        back_at + Duration::minutes(10),
        "2024-01-15T20:00:00Z".parse().unwrap(),
    );
    assert!(resumed.iter().any(|m| m == "FOLLOWING"), "{resumed:?}");
    // The household's band (20-22 °C) holds throughout, within the sensor's noise and a step.
    for r in &rows {
        let indoor: f64 = r[1].parse().unwrap();
        assert!((19.7..=22.5).contains(&indoor), "{r:?}");
    }
    // Every acknowledged sample is stored. One more may be: the telemetry POST in flight when
    // the server is killed -9 can commit without its answer reaching the house, which logs it
    // unacknowledged and does not send it again.
    let acknowledged = rows.iter().filter(|r| r[6] == "true").count() as i64;
    assert!(acknowledged > 0);
    let stored = common::count_rows(&server_db(&db), "measurements").await;
    assert!(
        (acknowledged..=acknowledged + 1).contains(&stored),
        "{stored} samples stored, {acknowledged} acknowledged"
    );
    server.child.kill().unwrap();
    server.child.wait().unwrap();
}

/// The database a server process of these tests runs on (the test backend's for the file).
fn server_db(file: &std::path::Path) -> heatflex::store::DatabaseUrl {
    common::db::database(file)
}
