//! Native UFTP against the real `shapeshifter-uftp` 2.4.0 package acting as the DSO, all on
//! 127.0.0.1: the FlexRequest → FlexRequestResponse, D-Prognosis, FlexOffer → FlexOrder →
//! FlexOrderResponse flow, delivery retries, the transport refusals and the asynchronous
//! rejections, and XSD validation (3.1.0) of every message heatflex sent.

mod common;

use std::io::Write;
use std::process::Command;
use std::time::Duration;

use chrono::Utc;
use heatflex::config::Settings;
use heatflex::domain::Clock;
use heatflex::domain::participant::ParticipantEntry;
use heatflex::service::ServiceSettings as ServiceConfig;
use heatflex::uftp::agent::{DEFAULT_RATE_LIMIT, RateLimit, RetryPolicy, UftpSettings};
use heatflex::uftp::keys::PrivateKey;
use heatflex::uftp::messages::{Role, envelope_xml};
use serde_json::{Value, json};

use common::peer::{AGR, DSO, Peer};
use common::{TestApp, shipped_policies, spawn_app_with};

const CONGESTION_POINT: &str = "ean.871685900012636543";
const TZ: &str = "Europe/Stockholm";

fn settings(key: &PrivateKey, rate_limit: RateLimit) -> UftpSettings {
    UftpSettings {
        domain: AGR.into(),
        signing_key: key.clone(),
        retry: RetryPolicy {
            first_delay: Duration::from_millis(200),
            max_delay: Duration::from_secs(2),
            give_up_after: Duration::from_secs(600),
            request_timeout: Duration::from_secs(10),
        },
        rate_limit,
        timestamp_window: heatflex::uftp::agent::DEFAULT_TIMESTAMP_WINDOW,
        lease: heatflex::uftp::agent::DEFAULT_LEASE,
    }
}

async fn uftp_app(
    db: &std::path::Path,
    policies: Option<std::path::PathBuf>,
    key: &PrivateKey,
    rate_limit: RateLimit,
) -> TestApp {
    uftp_app_at(db, policies, key, rate_limit, Clock::system()).await
}

/// The same with the service's clock set.
async fn uftp_app_at(
    db: &std::path::Path,
    policies: Option<std::path::PathBuf>,
    key: &PrivateKey,
    rate_limit: RateLimit,
    clock: Clock,
) -> TestApp {
    spawn_app_with(Settings {
        policies,
        uftp: Some(settings(key, rate_limit)),
        service: ServiceConfig {
            clock,
            ..ServiceConfig::default()
        },
        ..Settings::new(db.to_path_buf())
    })
    .await
}

fn uuid() -> String {
    uuid::Uuid::new_v4().to_string()
}

/// An inner FlexRequest as a DSO would sign it.
fn flex_request_xml(
    sender: &str,
    message_id: &str,
    congestion_point: &str,
    expires_in: chrono::Duration,
) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<FlexRequest Version="3.1.0" SenderDomain="{sender}" RecipientDomain="{AGR}" TimeStamp="{now}" MessageID="{message_id}" ConversationID="{conversation}" ISP-Duration="PT15M" TimeZone="{TZ}" Period="2024-12-13" CongestionPoint="{congestion_point}" Revision="1" ExpirationDateTime="{expiration}">
  <ISP Disposition="Available" MinPower="-10000" MaxPower="10000" Start="1" Duration="68"/>
  <ISP Disposition="Requested" MinPower="-3000" MaxPower="-500" Start="69" Duration="16"/>
  <ISP Disposition="Available" MinPower="-10000" MaxPower="10000" Start="85" Duration="12"/>
</FlexRequest>
"#,
        now = Utc::now().to_rfc3339(),
        conversation = uuid(),
        expiration = (Utc::now() + expires_in).to_rfc3339(),
    )
}

fn signed(key: &PrivateKey, domain: &str, role: Role, inner: &str) -> String {
    envelope_xml(domain, role, &key.seal(inner.as_bytes()))
}

async fn post_xml(app: &TestApp, body: String) -> reqwest::Response {
    app.client
        .post(app.url("/shapeshifter/api/v3/message"))
        .header("content-type", "text/xml; charset=utf-8")
        .body(body)
        .send()
        .await
        .unwrap()
}

async fn messages(app: &TestApp, conversation: &str) -> Vec<Value> {
    app.get(&format!("/v1/uftp/messages?conversation_id={conversation}"))
        .await
        .json::<Vec<Value>>()
        .await
        .unwrap()
}

/// Polls the message log until `pred` holds for one of the conversation's messages.
async fn logged(app: &TestApp, conversation: &str, pred: impl Fn(&Value) -> bool) -> Value {
    for _ in 0..300 {
        if let Some(m) = messages(app, conversation).await.into_iter().find(&pred) {
            return m;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!(
        "the log of {conversation} never showed the expected message: {:#?}",
        messages(app, conversation).await
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_shapeshifter_dso_trades_flexibility_with_heatflex_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let agr_key = PrivateKey::generate();
    let dso_key = PrivateKey::generate();
    // The service's "now" is a winter noon; the DSO asks about tomorrow, in another zone UFTP
    // admits, for a congestion point with three houses.
    let (clock, tomorrow) = common::winter_tomorrow();
    let app = uftp_app_at(
        &dir.path().join("h.db"),
        Some(shipped_policies()),
        &agr_key,
        DEFAULT_RATE_LIMIT,
        clock,
    )
    .await;
    let mut buildings = Vec::new();
    for tank in [0.5, 0.8, 1.2] {
        let r = app
            .post(
                "/v1/buildings",
                &json!({"name": format!("Villa UFTP {tank}"), "congestion_point": CONGESTION_POINT,
                        "parameters": {"tank_volume_m3": tank}}),
            )
            .await;
        assert_eq!(r.status(), 201);
        buildings.push(r.json::<Value>().await.unwrap());
    }
    let building = buildings[0].clone();
    let expires_in = (clock.now() - Utc::now()).num_minutes() + 120;
    let mut peer = Peer::start(&app.url("/shapeshifter/api/v3/message"), &agr_key, &dso_key);

    // The DSO is first registered at a dead endpoint: replies are retried, not lost.
    let dead = "http://127.0.0.1:9/shapeshifter/api/v3/message";
    // Bound by the operator to the point of the three houses, and to one without a building.
    let put = |endpoint: &str| {
        json!({"public_key": dso_key.public().to_base64(), "endpoint": endpoint,
               "congestion_points": [CONGESTION_POINT, "ean.000000000000000001"]})
    };
    let r = app
        .client
        .put(app.url(&format!("/v1/participants/DSO/{DSO}")))
        .json(&put(dead))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);

    let sent = peer.cmd(json!({
        "cmd": "flex_request", "period": tomorrow.to_string(), "time_zone": "Europe/Amsterdam",
        "congestion_point": CONGESTION_POINT, "expires_in_minutes": expires_in,
        // Three houses: up to three houses' worth of reduction; after the window a congested
        // feeder's room, 1.5 kW above the D-prognosis for the three.
        "isps": [
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 68},
            {"disposition": "Requested", "min_power": -9000, "max_power": -500, "start": 69, "duration": 16},
            {"disposition": "Available", "min_power": -10000, "max_power": 1500, "start": 85, "duration": 12}
        ]
    }));
    let request_id = sent["message_id"].as_str().unwrap().to_owned();
    let conversation = sent["conversation_id"].as_str().unwrap().to_owned();
    let retried = logged(&app, &conversation, |m| {
        m["message_type"] == "FlexRequestResponse" && m["attempts"].as_i64().unwrap_or(0) >= 2
    })
    .await;
    assert_eq!(retried["status"], "pending", "{retried}");
    // Retries run on the service's clock (a winter day next year), not the system's.
    let due: chrono::DateTime<Utc> = retried["next_attempt_at"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (due - clock.now()).num_seconds().abs() < 60,
        "next attempt {due}, the service's clock {}",
        clock.now()
    );
    assert!(
        retried["last_error"]
            .as_str()
            .unwrap()
            .contains("127.0.0.1:9"),
        "{retried}"
    );
    let r = app
        .client
        .put(app.url(&format!("/v1/participants/DSO/{DSO}")))
        .json(&put(&peer.endpoint))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);

    // FlexRequestResponse, then the D-Prognosis, then the FlexOffer.
    let response = peer.wait(
        "FlexRequestResponse",
        json!({"FlexRequestMessageID": request_id}),
    );
    assert_eq!(response["attrs"]["Result"], "Accepted", "{response}");
    assert_eq!(response["attrs"]["ConversationID"], conversation);
    assert_eq!(response["attrs"]["SenderDomain"], AGR);
    let offer = peer.wait("FlexOffer", json!({"FlexRequestMessageID": request_id}));
    let prognosis_id = offer["attrs"]["D-PrognosisMessageID"]
        .as_str()
        .unwrap()
        .to_owned();
    let prognosis = peer.wait("D-Prognosis", json!({"MessageID": prognosis_id}));
    let covered: i64 = prognosis["isps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["Duration"].as_str().unwrap().parse::<i64>().unwrap())
        .sum();
    assert_eq!(covered, 96, "a D-prognosis covers every ISP of the day");
    assert_eq!(offer["attrs"]["ConversationID"], conversation);
    assert_eq!(offer["attrs"]["Currency"], "SEK");
    assert_eq!(offer["attrs"]["CongestionPoint"], CONGESTION_POINT);
    let options = offer["options"].as_array().unwrap();
    assert!(!options.is_empty());
    for o in options {
        let price = o["attrs"]["Price"].as_str().unwrap();
        assert_eq!(
            price.split('.').nth(1).map(str::len),
            Some(4),
            "4-decimal price {price}"
        );
        // Every ISP the option changes, the recovery after the window too, inside the
        // request's bounds.
        for i in o["isps"].as_array().unwrap() {
            let start: i64 = i["Start"].as_str().unwrap().parse().unwrap();
            let duration: i64 = i["Duration"].as_str().map_or(1, |d| d.parse().unwrap());
            let power: i64 = i["Power"].as_str().unwrap().parse().unwrap();
            assert!(start >= 61, "before the earliest pre-heating: {i}");
            if start + duration > 85 {
                assert!(
                    power <= 1500,
                    "above the Available bound after the window: {i}"
                );
            }
        }
    }
    assert!(
        options
            .iter()
            .any(|o| o["isps"].as_array().unwrap().iter().any(|i| {
                let start: i64 = i["Start"].as_str().unwrap().parse().unwrap();
                let duration: i64 = i["Duration"].as_str().map_or(1, |d| d.parse().unwrap());
                start + duration > 85
            })),
        "the recovery after the window is in the offer: {offer}"
    );

    // The same offer, with its trade-offs, through the JSON API.
    let logged_offer = logged(&app, &conversation, |m| {
        m["message_type"] == "FlexOffer" && m["direction"] == "out"
    })
    .await;
    let offer_id = logged_offer["record_id"].as_str().unwrap();
    let json_offer: Value = app
        .get(&format!("/v1/flex-offers/{offer_id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(json_offer["flex_request_message_id"], request_id);
    assert_eq!(json_offer["building_id"], building["id"]);
    let ids: Vec<&Value> = buildings.iter().map(|b| &b["id"]).collect();
    assert_eq!(json_offer["buildings"], json!(ids));
    let json_options = json_offer["options"].as_array().unwrap();
    assert_eq!(json_options.len(), options.len());
    for (j, x) in json_options.iter().zip(options) {
        assert_eq!(j["option_reference"], x["attrs"]["OptionReference"]);
        assert_eq!(
            format!("{:.4}", j["price"].as_f64().unwrap()),
            x["attrs"]["Price"].as_str().unwrap()
        );
        let t = &j["tradeoffs"];
        assert!(t["delivered_share"].as_f64().unwrap() >= 0.8, "{t}");
        // The UFTP option's power is the sum of the three houses' parts, ISP by ISP.
        let parts = j["parts"].as_array().unwrap();
        assert_eq!(parts.len(), 3);
        let mut sent_power = std::collections::BTreeMap::new();
        for i in x["isps"].as_array().unwrap() {
            let start: i64 = i["Start"].as_str().unwrap().parse().unwrap();
            let duration: i64 = i["Duration"].as_str().map_or(1, |d| d.parse().unwrap());
            let power: i64 = i["Power"].as_str().unwrap().parse().unwrap();
            for n in start..start + duration {
                sent_power.insert(n, power);
            }
        }
        for (k, isp) in j["isps"].as_array().unwrap().iter().enumerate() {
            let n = isp["start"].as_i64().unwrap();
            let sum: i64 = parts
                .iter()
                .map(|p| p["isps"][k]["power"].as_i64().unwrap())
                .sum();
            assert_eq!(sent_power[&n], isp["power"].as_i64().unwrap());
            assert!(
                (sent_power[&n] - sum).abs() <= 2,
                "ISP {n}: sent {} vs parts {sum}",
                sent_power[&n]
            );
        }
    }
    // The same day asked in Europe/Stockholm (the same instants): answered against the
    // D-Prognosis already sent, with options that deliver.
    let stockholm = peer.cmd(json!({
        "cmd": "flex_request", "period": tomorrow.to_string(), "time_zone": TZ,
        "congestion_point": CONGESTION_POINT, "expires_in_minutes": expires_in,
        "isps": [
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 68},
            {"disposition": "Requested", "min_power": -9000, "max_power": -500, "start": 69, "duration": 16},
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 85, "duration": 12}
        ]
    }));
    let second = peer.wait(
        "FlexOffer",
        json!({"FlexRequestMessageID": stockholm["message_id"]}),
    );
    assert_eq!(second["attrs"]["TimeZone"], TZ);
    assert_eq!(second["attrs"]["D-PrognosisMessageID"], json!(prognosis_id));
    let second_id = logged(&app, stockholm["conversation_id"].as_str().unwrap(), |m| {
        m["message_type"] == "FlexOffer" && m["direction"] == "out"
    })
    .await["record_id"]
        .as_str()
        .unwrap()
        .to_owned();
    let second_offer: Value = app
        .get(&format!("/v1/flex-offers/{second_id}"))
        .await
        .json()
        .await
        .unwrap();
    for o in second_offer["options"].as_array().unwrap() {
        assert!(
            o["tradeoffs"]["delivered_share"].as_f64().unwrap() >= 0.8,
            "{o}"
        );
    }

    // The DSO's package accepted both (its responses are recorded against what heatflex sent).
    // (The answer may be recorded before the delivery is: the peer answers asynchronously.)
    logged(&app, &conversation, |m| {
        m["message_type"] == "FlexOffer" && m["result"] == "Accepted" && m["status"] == "delivered"
    })
    .await;

    // An order of the first option whose first ISP runs for 10^9 ISPs: refused as ISPs Out Of
    // Bounds from its Start and Duration, before anything is expanded.
    let mut huge = offer.clone();
    huge["options"][0]["isps"][0]["Duration"] = json!("1000000000");
    let bad = peer.cmd(
        json!({"cmd": "flex_order", "offer": huge, "option": 0, "order_reference": "order-huge"}),
    );
    let refused = peer.wait(
        "FlexOrderResponse",
        json!({"FlexOrderMessageID": bad["message_id"]}),
    );
    assert_eq!(refused["attrs"]["Result"], "Rejected", "{refused}");
    assert!(
        refused["attrs"]["RejectionReason"]
            .as_str()
            .unwrap()
            .starts_with("ISPs Out Of Bounds"),
        "{refused}"
    );

    // The DSO orders the first option.
    let ordered = peer.cmd(json!({"cmd": "flex_order", "offer": offer, "option": 0}));
    let order_message = ordered["message_id"].as_str().unwrap();
    let order_response = peer.wait(
        "FlexOrderResponse",
        json!({"FlexOrderMessageID": order_message}),
    );
    assert_eq!(
        order_response["attrs"]["Result"], "Accepted",
        "{order_response}"
    );
    let logged_order = logged(&app, &conversation, |m| {
        m["message_type"] == "FlexOrder" && m["status"] == "processed" && m["result"] == "Accepted"
    })
    .await;
    let order: Value = app
        .get(&format!(
            "/v1/flex-orders/{}",
            logged_order["record_id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(order["flex_offer_id"], offer_id);
    assert_eq!(
        order["option_reference"],
        options[0]["attrs"]["OptionReference"]
    );
    assert_eq!(order["order_reference"], "order-0001");

    // The same order again: a new MessageID, but the offer is taken.
    let again = peer.cmd(
        json!({"cmd": "flex_order", "offer": offer, "option": 0, "order_reference": "order-0002"}),
    );
    let rejected = peer.wait(
        "FlexOrderResponse",
        json!({"FlexOrderMessageID": again["message_id"]}),
    );
    assert_eq!(rejected["attrs"]["Result"], "Rejected");
    assert!(
        rejected["attrs"]["RejectionReason"]
            .as_str()
            .unwrap()
            .starts_with("Already Submitted"),
        "{rejected}"
    );

    // A TestMessage is answered with a TestMessageResponse.
    let test = peer.cmd(json!({"cmd": "test_message"}));
    peer.wait(
        "TestMessageResponse",
        json!({"ConversationID": test["conversation_id"]}),
    );
    let test_conversation = test["conversation_id"].as_str().unwrap();
    let answered = logged(&app, test_conversation, |m| {
        m["message_type"] == "TestMessageResponse" && m["status"] != "pending"
    })
    .await;
    assert_eq!(answered["status"], "delivered", "{answered}");

    // Asynchronous rejections, each with the spec's RejectionReason.
    let cases: Vec<(&str, String, &str, &str, &str)> = {
        let duplicate_id = request_id.clone();
        let mismatched = uuid();
        let expired = uuid();
        let unknown_cp = uuid();
        let unbound_cp = uuid();
        let prognosis_in = uuid();
        vec![
            (
                "duplicate MessageID",
                flex_request_xml(
                    DSO,
                    &duplicate_id,
                    CONGESTION_POINT,
                    chrono::Duration::hours(2),
                ),
                "FlexRequestResponse",
                "FlexRequestMessageID",
                "Duplicate Identifier",
            ),
            (
                "mismatched sender domain",
                flex_request_xml(
                    "other.heatflex.test",
                    &mismatched,
                    CONGESTION_POINT,
                    chrono::Duration::hours(2),
                ),
                "FlexRequestResponse",
                "FlexRequestMessageID",
                "Invalid Sender",
            ),
            (
                "expired request",
                flex_request_xml(
                    DSO,
                    &expired,
                    CONGESTION_POINT,
                    chrono::Duration::minutes(-5),
                ),
                "FlexRequestResponse",
                "FlexRequestMessageID",
                "Reference Message Expired",
            ),
            (
                "a congestion point the DSO is not bound to",
                flex_request_xml(
                    DSO,
                    &unbound_cp,
                    "ean.000000000000000002",
                    chrono::Duration::hours(2),
                ),
                "FlexRequestResponse",
                "FlexRequestMessageID",
                "Invalid Congestion Point: dso.heatflex.test is not bound to ean.000000000000000002",
            ),
            (
                "unknown congestion point",
                flex_request_xml(
                    DSO,
                    &unknown_cp,
                    "ean.000000000000000001",
                    chrono::Duration::hours(2),
                ),
                "FlexRequestResponse",
                "FlexRequestMessageID",
                "Invalid Congestion Point",
            ),
            (
                "a type an AGR does not accept",
                format!(
                    r#"<?xml version="1.0" encoding="UTF-8"?>
<D-Prognosis Version="3.1.0" SenderDomain="{DSO}" RecipientDomain="{AGR}" TimeStamp="{}" MessageID="{prognosis_in}" ConversationID="{}" ISP-Duration="PT15M" TimeZone="{TZ}" Period="2024-12-13" CongestionPoint="{CONGESTION_POINT}" Revision="1">
  <ISP Power="1000" Start="1" Duration="96"/>
</D-Prognosis>
"#,
                    Utc::now().to_rfc3339(),
                    uuid()
                ),
                "D-PrognosisResponse",
                "D-PrognosisMessageID",
                "Invalid Message",
            ),
        ]
    };
    for (case, inner, response_type, reference_attr, reason) in &cases {
        let message_id = inner
            .split("MessageID=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap();
        let r = post_xml(&app, signed(&dso_key, DSO, Role::Dso, inner)).await;
        assert_eq!(r.status(), 200, "{case}: {}", r.text().await.unwrap());
        let answer = peer.wait(
            response_type,
            json!({*reference_attr: message_id, "Result": "Rejected"}),
        );
        let got = answer["attrs"]["RejectionReason"].as_str().unwrap();
        assert!(got.starts_with(reason), "{case}: {got}");
    }

    // DST days ahead of the service's clock (the EU's last Sundays of March and October): 92
    // and 100 ISPs in the D-prognosis, still schema-valid; a later year in another zone UFTP
    // admits (Amsterdam), answered in that zone.
    // (Whether or not an offer is made, the D-prognosis is sent.)
    let last_sunday = |year: i32, month: u32| {
        use chrono::Datelike;
        let next = chrono::NaiveDate::from_ymd_opt(year, month + 1, 1).unwrap();
        let last = next.pred_opt().unwrap();
        last - chrono::Duration::days(i64::from(last.weekday().num_days_from_sunday()))
    };
    let year = chrono::Datelike::year(&tomorrow);
    for (period, zone, count) in [
        (last_sunday(year, 3).to_string(), TZ, 92),
        (last_sunday(year, 10).to_string(), TZ, 100),
        (last_sunday(year + 1, 3).to_string(), "Europe/Amsterdam", 92),
    ] {
        let sent = peer.cmd(json!({
            "cmd": "flex_request", "period": period, "time_zone": zone, "congestion_point": CONGESTION_POINT,
            "expires_in_minutes": expires_in,
            "isps": [
                {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 60},
                {"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 61, "duration": 8}
            ]
        }));
        let response = peer.wait(
            "FlexRequestResponse",
            json!({"FlexRequestMessageID": sent["message_id"]}),
        );
        assert_eq!(
            response["attrs"]["Result"], "Accepted",
            "{period}: {response}"
        );
        let prognosis = peer.wait("D-Prognosis", json!({"Period": period, "TimeZone": zone}));
        let covered: i64 = prognosis["isps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["Duration"].as_str().unwrap().parse::<i64>().unwrap())
            .sum();
        assert_eq!(covered, count, "{period}");
        assert_eq!(prognosis["attrs"]["TimeZone"], zone, "{period}");
    }

    // The log by scope: an account's admin sees the messages of its own congestion points only,
    // and the registry is the operator's.
    let (ok, _, stderr) = common::heatflex(&app, &["accounts", "create", "north"]);
    assert!(ok, "{stderr}");
    let north_admin = common::client_with_token(&common::token(&app, "north", "admin"));
    let local_admin = common::client_with_token(&common::token(&app, "local", "admin"));
    let seen = |client: reqwest::Client| {
        let url = app.url(&format!("/v1/uftp/messages?conversation_id={conversation}"));
        async move {
            let r = client.get(url).send().await.unwrap();
            assert_eq!(r.status(), 200);
            r.json::<Vec<Value>>().await.unwrap().len()
        }
    };
    assert_eq!(
        seen(north_admin.clone()).await,
        0,
        "another account's messages"
    );
    assert!(
        seen(local_admin).await > 0,
        "its own congestion point's messages"
    );
    let r = north_admin
        .get(app.url("/v1/participants"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403, "the registry is the operator's");

    // Every message heatflex sent validates against the UFTP 3.1.0 XSDs.
    let results = peer.cmd(json!({"cmd": "validate"}))["results"]
        .as_array()
        .unwrap()
        .clone();
    let kinds: std::collections::BTreeSet<&str> = results
        .iter()
        .map(|r| r["type"].as_str().unwrap())
        .collect();
    for k in [
        "FlexRequestResponse",
        "D-Prognosis",
        "FlexOffer",
        "FlexOrderResponse",
        "D-PrognosisResponse",
        "TestMessageResponse",
    ] {
        assert!(kinds.contains(k), "no {k} captured: {kinds:?}");
    }
    for r in &results {
        assert_eq!(r["valid"], true, "{r}");
    }
    assert!(results.len() >= 15, "{} messages", results.len());
    drop(peer);
    app.stop().await;
}

fn flip_signature_byte(envelope: &str) -> String {
    use base64::Engine;
    let engine = base64::engine::general_purpose::STANDARD;
    let body = envelope
        .split("Body=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap();
    let mut bytes = engine.decode(body).unwrap();
    bytes[10] ^= 0x01;
    envelope.replace(body, &engine.encode(bytes))
}

async fn problem(r: reqwest::Response) -> (u16, Value) {
    let status = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_owned());
    let body: Value = r.json().await.unwrap_or(Value::Null);
    if status != 200 {
        assert_eq!(ct.as_deref(), Some("application/problem+json"), "{body}");
    }
    (status, body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn transport_refusals_carry_the_spec_http_codes() {
    let dir = tempfile::tempdir().unwrap();
    let agr_key = PrivateKey::generate();
    let dso_key = PrivateKey::generate();
    let app = uftp_app(
        &dir.path().join("h.db"),
        None,
        &agr_key,
        RateLimit {
            per_second: 0.001,
            burst: 12.0,
        },
    )
    .await;
    let r = app
        .client
        .put(app.url(&format!("/v1/participants/DSO/{DSO}")))
        .json(
            &json!({"public_key": dso_key.public().to_base64(), "endpoint": "http://127.0.0.1:9/x",
                      "congestion_points": [CONGESTION_POINT]}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let inner = flex_request_xml(DSO, &uuid(), CONGESTION_POINT, chrono::Duration::hours(1));
    let good = signed(&dso_key, DSO, Role::Dso, &inner);

    let (status, body) = problem(post_xml(&app, flip_signature_byte(&good)).await).await;
    assert_eq!(status, 401, "tampered signature: {body}");
    let stranger = PrivateKey::generate();
    let (status, body) = problem(
        post_xml(
            &app,
            signed(&stranger, "unknown.heatflex.test", Role::Dso, &inner),
        )
        .await,
    )
    .await;
    assert_eq!(status, 419, "unknown sender: {body}");
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("unknown.heatflex.test")
    );
    let (status, body) =
        problem(post_xml(&app, signed(&stranger, DSO, Role::Dso, &inner)).await).await;
    assert_eq!(status, 401, "signed with another key: {body}");
    let (status, body) = problem(post_xml(&app, "<SignedMessage SenderDomain=".into()).await).await;
    assert_eq!(status, 400, "malformed envelope: {body}");
    let (status, body) = problem(
        post_xml(
            &app,
            signed(&dso_key, DSO, Role::Dso, "<FlexRequest Version="),
        )
        .await,
    )
    .await;
    assert_eq!(status, 400, "malformed payload: {body}");
    let no_period = inner.replace(" Period=\"2024-12-13\"", "");
    let (status, body) =
        problem(post_xml(&app, signed(&dso_key, DSO, Role::Dso, &no_period)).await).await;
    assert_eq!(status, 400, "{body}");
    assert!(
        body["detail"]
            .as_str()
            .unwrap()
            .contains("FlexRequest@Period"),
        "{body}"
    );
    let bomb = format!(
        "<?xml version=\"1.0\"?><!DOCTYPE x [<!ENTITY a \"aaaa\">]>{}",
        inner.trim_start_matches("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n")
    );
    let (status, body) =
        problem(post_xml(&app, signed(&dso_key, DSO, Role::Dso, &bomb)).await).await;
    assert_eq!(status, 400, "entity declarations: {body}");
    let r = app
        .client
        .post(app.url("/shapeshifter/api/v3/message"))
        .header("content-type", "application/json")
        .body(good.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(problem(r).await.0, 400, "wrong content type");
    let huge = format!(
        "{}<!-- {} -->",
        good,
        "x".repeat(heatflex::http::DEFAULT_BODY_LIMIT_BYTES)
    );
    assert_eq!(problem(post_xml(&app, huge).await).await.0, 413);

    // No Content-Length (a chunked body): 411.
    let addr = app.base.trim_start_matches("http://").to_owned();
    let status_line = tokio::task::spawn_blocking(move || {
        use std::io::Read;
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        write!(s, "POST /shapeshifter/api/v3/message HTTP/1.1\r\nHost: x\r\nContent-Type: text/xml\r\nTransfer-Encoding: chunked\r\nConnection: close\r\n\r\n5\r\n<a/>\n\r\n0\r\n\r\n").unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        out.lines().next().unwrap_or_default().to_owned()
    })
    .await
    .unwrap();
    assert!(status_line.contains(" 411 "), "{status_line}");

    // A flood of envelopes that claim the DSO's domain without its signature, more than its
    // whole burst: each is 401, and none spends the DSO's bucket.
    for _ in 0..20 {
        let (status, _) = problem(post_xml(&app, flip_signature_byte(&good)).await).await;
        assert_eq!(status, 401);
    }
    // Nothing refused was logged; the one good message is.
    assert_eq!(post_xml(&app, good.clone()).await.status(), 200);
    let log: Vec<Value> = app.get("/v1/uftp/messages").await.json().await.unwrap();
    assert_eq!(
        log.iter().filter(|m| m["direction"] == "in").count(),
        1,
        "{log:#?}"
    );

    // A message signed hours ago (captured, and sent again): refused as Invalid Message with a
    // signed rejection; the same bytes once more get no signed answer at all, only a 400.
    let attribute = |xml: &str, name: &str| {
        let at = xml.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        xml[at..at + xml[at..].find('"').unwrap()].to_owned()
    };
    let fresh = flex_request_xml(DSO, &uuid(), CONGESTION_POINT, chrono::Duration::hours(1));
    let old = (Utc::now() - chrono::Duration::hours(4)).to_rfc3339();
    let stale = fresh.replace(&attribute(&fresh, "TimeStamp"), &old);
    let stale_signed = signed(&dso_key, DSO, Role::Dso, &stale);
    assert_eq!(post_xml(&app, stale_signed.clone()).await.status(), 200);
    let conversation = attribute(&stale, "ConversationID");
    let refused = logged(&app, &conversation, |m| {
        m["message_type"] == "FlexRequest" && m["status"] == "processed"
    })
    .await;
    assert_eq!(refused["result"], "Rejected", "{refused}");
    assert!(
        refused["rejection_reason"]
            .as_str()
            .unwrap()
            .starts_with("Invalid Message: TimeStamp"),
        "{refused}"
    );
    let (status, body) = problem(post_xml(&app, stale_signed).await).await;
    assert_eq!(status, 400, "{body}");
    let outbound = messages(&app, &conversation)
        .await
        .into_iter()
        .filter(|m| m["direction"] == "out")
        .count();
    assert_eq!(outbound, 1, "one signed rejection, none for the replay");

    // The burst of 12 runs out (refills at 0.001/s): the sender is rate-limited.
    let mut statuses = Vec::new();
    for _ in 0..12 {
        let (status, _) = problem(post_xml(&app, good.clone()).await).await;
        statuses.push(status);
        if status == 429 {
            break;
        }
    }
    assert_eq!(statuses.last(), Some(&429), "{statuses:?}");
    app.stop().await;
}

#[tokio::test]
async fn participants_are_checked_and_the_endpoint_needs_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let app = common::spawn_app(&dir.path().join("h.db"), None, ServiceConfig::default()).await;
    let key = PrivateKey::generate().public().to_base64();
    let bad = [
        (
            "DSO",
            "Not_A_Domain",
            json!({"public_key": key, "endpoint": "http://127.0.0.1/x"}),
            "domain",
        ),
        (
            "XYZ",
            "dso.heatflex.test",
            json!({"public_key": key, "endpoint": "http://127.0.0.1/x"}),
            "role",
        ),
        (
            "DSO",
            "dso.heatflex.test",
            json!({"public_key": "AAAA", "endpoint": "http://127.0.0.1/x"}),
            "public_key",
        ),
        (
            "DSO",
            "dso.heatflex.test",
            json!({"public_key": key, "endpoint": "ftp://127.0.0.1/x"}),
            "endpoint",
        ),
        (
            "DSO",
            "dso.heatflex.test",
            json!({"public_key": key}),
            "endpoint",
        ),
        (
            "DSO",
            "dso.heatflex.test",
            json!({"public_key": key, "endpoint": "http://127.0.0.1/x", "time_zone": "Mars/Olympus"}),
            "time_zone",
        ),
        (
            "DSO",
            "dso.heatflex.test",
            json!({"public_key": key, "endpoint": "http://127.0.0.1/x", "isp_duration": "PT5M"}),
            "isp_duration",
        ),
    ];
    for (role, domain, body, field) in bad {
        let r = app
            .client
            .put(app.url(&format!("/v1/participants/{role}/{domain}")))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 422);
        let p: Value = r.json().await.unwrap();
        assert_eq!(p["field"], field, "{p}");
    }
    let path = format!("/v1/participants/DSO/{DSO}");
    let body =
        json!({"public_key": key, "endpoint": "http://127.0.0.1:1/shapeshifter/api/v3/message"});
    assert_eq!(
        app.client
            .put(app.url(&path))
            .json(&body)
            .send()
            .await
            .unwrap()
            .status(),
        201
    );
    let listed: Vec<Value> = app.get("/v1/participants").await.json().await.unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0]["public_key"], key);
    // A DSO's market time: Stockholm's quarter-hours unless it says otherwise.
    assert_eq!(listed[0]["time_zone"], "Europe/Stockholm");
    assert_eq!(listed[0]["isp_duration"], "PT15M");
    assert_eq!(
        app.client
            .delete(app.url(&path))
            .send()
            .await
            .unwrap()
            .status(),
        204
    );
    assert_eq!(app.get(&path).await.status(), 404);
    // Without a domain and key heatflex is no UFTP participant.
    let r = post_xml(&app, "<SignedMessage/>".into()).await;
    assert_eq!(r.status(), 503);
    app.stop().await;
}

#[test]
fn keys_generate_prints_a_pair_that_signs_and_verifies() {
    let out = Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(["keys", "generate"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let value = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(&format!("{name} = \"")))
            .and_then(|v| v.strip_suffix('"'))
            .unwrap_or_else(|| panic!("{name} in {text}"))
            .to_owned()
    };
    let private = PrivateKey::from_base64(&value("private_key")).unwrap();
    assert_eq!(private.public().to_base64(), value("public_key"));
    let body = private.seal(b"<TestMessage/>");
    let public = heatflex::uftp::keys::PublicKey::from_base64(&value("public_key")).unwrap();
    assert_eq!(public.open(&body).unwrap(), b"<TestMessage/>");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn messages_received_before_a_restart_are_processed_after_it() {
    use heatflex::domain::uftp_log::NewUftpMessage;
    use heatflex::store::{Store, UftpLog};
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("h.db");
    let agr_key = PrivateKey::generate();
    let (message_id, conversation) = (uuid(), uuid());
    // A TestMessage logged by the endpoint (HTTP 200 sent) when the service stopped.
    let xml = format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<TestMessage Version="3.1.0" SenderDomain="{DSO}" RecipientDomain="{AGR}" TimeStamp="{}" MessageID="{message_id}" ConversationID="{conversation}"/>
"#,
        Utc::now().to_rfc3339()
    );
    // On the service's clock, which leases are written and compared on.
    let store = Store::open(&common::db::database(&db))
        .await
        .unwrap()
        .on_clock(common::test_clock());
    let dso = PrivateKey::generate().public().to_base64();
    store
        .upsert_participant(&ParticipantEntry {
            domain: DSO.into(),
            role: "DSO".into(),
            public_key: dso,
            endpoint: "http://127.0.0.1:9/shapeshifter/api/v3/message".into(),
            congestion_points: Vec::new(),
            time_zone: TZ.into(),
            isp_duration: "PT15M".into(),
        })
        .await
        .unwrap();
    let logged_in = NewUftpMessage {
        peer_domain: DSO.into(),
        peer_role: "DSO".into(),
        message_type: "TestMessage".into(),
        message_id: message_id.clone(),
        conversation_id: conversation.clone(),
        xml,
        ..Default::default()
    };
    // Held by a process that stopped: its lease has run out.
    let stopped = heatflex::domain::jobs::Lease::for_this_process("stopped", Duration::ZERO);
    assert!(
        store
            .insert_inbound(&logged_in, &stopped)
            .await
            .unwrap()
            .is_some()
    );
    store.close().await;

    let app = uftp_app(&db, None, &agr_key, DEFAULT_RATE_LIMIT).await;
    let reply = logged(&app, &conversation, |m| {
        m["message_type"] == "TestMessageResponse"
    })
    .await;
    assert_eq!(reply["direction"], "out");
    assert_eq!(reply["reference_message_id"], message_id);
    let received = logged(&app, &conversation, |m| {
        m["message_type"] == "TestMessage" && m["status"] == "processed"
    })
    .await;
    assert_eq!(received["result"], "Accepted", "{received}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_message_processed_longer_than_its_lease_is_not_started_twice() {
    let dir = tempfile::tempdir().unwrap();
    let agr_key = PrivateKey::generate();
    let dso_key = PrivateKey::generate();
    // A lease of 250 ms against a FlexRequest whose 100 houses warm up cold, well over a second
    // even simulated together (renewed every third of the lease).
    let lease = Duration::from_millis(250);
    let app = spawn_app_with(Settings {
        policies: Some(shipped_policies()),
        uftp: Some(UftpSettings {
            lease,
            ..settings(&agr_key, DEFAULT_RATE_LIMIT)
        }),
        ..Settings::new(dir.path().join("h.db"))
    })
    .await;
    for n in 0..100 {
        let r = app
            .post(
                "/v1/buildings",
                &json!({"name": format!("House {n}"), "congestion_point": CONGESTION_POINT}),
            )
            .await;
        assert_eq!(r.status(), 201);
    }
    let r = app
        .put(
            &format!("/v1/participants/DSO/{DSO}"),
            &json!({"public_key": dso_key.public().to_base64(), "endpoint": "http://127.0.0.1:9/x",
                    "congestion_points": [CONGESTION_POINT]}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let scraper = common::client_with_token(&common::token(&app, "local", "metrics"));
    let replays = || async {
        let text = scraper
            .get(app.url("/metrics"))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        common::metric_value(
            &text,
            r#"heatflex_flex_requests_total{outcome="replay",reason=""}"#,
        )
        .unwrap_or(0.0)
    };
    let before = replays().await;
    let message_id = uuid();
    let inner = flex_request_xml(
        DSO,
        &message_id,
        CONGESTION_POINT,
        chrono::Duration::hours(1),
    );
    let started = std::time::Instant::now();
    let r = post_xml(&app, signed(&dso_key, DSO, Role::Dso, &inner)).await;
    assert_eq!(r.status(), 200);
    let conversation = inner
        .split("ConversationID=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .to_owned();
    logged(&app, &conversation, |m| {
        m["message_type"] == "FlexRequest" && m["status"] == "processed"
    })
    .await;
    let took = started.elapsed();
    assert!(
        took > 3 * lease,
        "the processing must outlast its lease several times over for the test to mean anything: {took:?}"
    );
    assert_eq!(
        replays().await,
        before,
        "processed once, not taken over and answered again beside itself"
    );
    app.stop().await;
}

/// The settle phase with the real shapeshifter-uftp DSO: it orders an evening over UFTP, the
/// day's meter history comes in, and it sends a FlexSettlement with its own figures. Figures that
/// agree with heatflex's settlement are Accepted; ActualPower 30 % off in one ISP is Disputed,
/// naming that ISP and both values; a settlement that leaves the order out is Rejected as
/// Missing Settlement Items, and an order heatflex does not know is Disputed. Every message both ways is signed, and heatflex's XSD-valid.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_dsos_flex_settlement_is_accepted_when_it_agrees_and_disputed_naming_the_isp() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("h.db");
    let (agr_key, dso_key) = (PrivateKey::generate(), PrivateKey::generate());
    let (clock, tomorrow) = common::winter_tomorrow();
    let app = uftp_app_at(&db, None, &agr_key, DEFAULT_RATE_LIMIT, clock).await;
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Settle", "congestion_point": CONGESTION_POINT, "policy": "rbc"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let building = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let mut peer = Peer::start(&app.url("/shapeshifter/api/v3/message"), &agr_key, &dso_key);
    common::register_dso(&app.client, &app.base, &dso_key, &peer.endpoint).await;
    let expires_in = (clock.now() - Utc::now()).num_minutes() + 120;
    let sent = peer.cmd(json!({
        "cmd": "flex_request", "period": tomorrow.to_string(), "time_zone": TZ,
        "congestion_point": CONGESTION_POINT, "expires_in_minutes": expires_in,
        "isps": [{"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16}]
    }));
    let offer = peer.wait(
        "FlexOffer",
        json!({"FlexRequestMessageID": sent["message_id"]}),
    );
    let ordered = peer.cmd(json!({"cmd": "flex_order", "offer": offer, "option": 0,
                                  "order_reference": "evening-1"}));
    let response = peer.wait(
        "FlexOrderResponse",
        json!({"FlexOrderMessageID": ordered["message_id"]}),
    );
    assert_eq!(response["attrs"]["Result"], "Accepted", "{response}");
    app.stop().await;

    // The morning after: the server restarts on the same database, the history comes in.
    let day_start = chrono::NaiveDate::and_hms_opt(&tomorrow, 0, 0, 0)
        .unwrap()
        .and_local_timezone(chrono_tz::Europe::Stockholm)
        .unwrap()
        .with_timezone(&Utc);
    let after = Clock::starting_at(day_start + chrono::Duration::hours(31));
    let app = uftp_app_at(&db, None, &agr_key, DEFAULT_RATE_LIMIT, after).await;
    peer.cmd(json!({"cmd": "route", "agr_url": app.url("/shapeshifter/api/v3/message")}));
    let month = tomorrow.format("%Y-%m").to_string();
    let statement: Value = app
        .get(&format!("/v1/settlements?month={month}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        statement["orders"].as_array().unwrap().len(),
        1,
        "{statement}"
    );
    assert_eq!(statement["orders"][0]["dso"], DSO);
    let order_id = statement["orders"][0]["order_id"]
        .as_str()
        .unwrap()
        .to_owned();
    let path = format!("/v1/flex-orders/{order_id}/settlement");
    let before: Value = app.get(&path).await.json().await.unwrap();
    let ordered_w: std::collections::HashMap<i64, (f64, f64)> = before["isps"]
        .as_array()
        .unwrap()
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
    // Outside the order's ISPs the house ran some 1.2 kW; in them, baseline plus ordered.
    let rows: Vec<Value> = (1..=96)
        .map(|n: i64| {
            let w = ordered_w.get(&n).map_or(1200.0, |(b, f)| (b + f).max(0.0));
            json!({"time": (day_start + chrono::Duration::minutes(15 * (n - 1))).to_rfc3339(),
                   "electricity_kwh": w * 0.25 / 1000.0})
        })
        .collect();
    let r = app
        .post(
            &format!("/v1/buildings/{building}/history"),
            &json!({"interval": "PT15M", "rows": rows}),
        )
        .await;
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let ours: Value = app.get(&path).await.json().await.unwrap();
    assert_eq!(ours["totals"]["complete"], true, "{ours}");

    // `listed`: the order as itself, else under a reference heatflex does not know.
    let settlement = |isps: &Vec<Value>, listed: bool| {
        let t = &ours["totals"];
        let reference = if listed { "evening-1" } else { "evening-9" };
        let orders = json!([{"order_reference": reference, "period": tomorrow.to_string(),
                             "congestion_point": CONGESTION_POINT, "price": t["price"],
                             "penalty": t["penalty"], "net": t["net"], "isps": isps}]);
        json!({"cmd": "flex_settlement", "period_start": format!("{month}-01"),
               "period_end": format!("{month}-28"), "orders": orders})
    };
    let isps = ours["isps"].as_array().unwrap().clone();
    let answer = |peer: &mut Peer, sent: Value| {
        peer.wait(
            "FlexSettlementResponse",
            json!({"FlexSettlementMessageID": sent["message_id"]}),
        )
    };

    // The DSO's figures are heatflex's: Accepted.
    let sent = peer.cmd(settlement(&isps, true));
    assert!(sent["error"].is_null(), "{sent}");
    let agreed = answer(&mut peer, sent);
    assert_eq!(agreed["attrs"]["Result"], "Accepted", "{agreed}");
    assert_eq!(agreed["statuses"][0]["OrderReference"], "evening-1");
    assert_eq!(agreed["statuses"][0]["Disposition"], "Accepted", "{agreed}");

    // ActualPower 30 % off in one ISP (the one that drew most): Disputed, naming it and both
    // values.
    let mut off = isps.clone();
    let k = (0..off.len())
        .max_by(|&a, &b| {
            let w = |i: usize| off[i]["actual_w"].as_f64().unwrap();
            w(a).total_cmp(&w(b))
        })
        .unwrap();
    assert!(off[k]["actual_w"].as_f64().unwrap() > 1000.0, "{off:?}");
    let actual = off[k]["actual_w"].as_f64().unwrap();
    off[k]["actual_w"] = json!((actual * 1.3).round());
    let sent = peer.cmd(settlement(&off, true));
    let disputed = answer(&mut peer, sent);
    assert_eq!(disputed["attrs"]["Result"], "Accepted", "{disputed}");
    let status = &disputed["statuses"][0];
    assert_eq!(status["Disposition"], "Disputed", "{disputed}");
    let reason = status["DisputeReason"].as_str().unwrap();
    assert!(
        reason.contains(&format!(
            "ISP {} ActualPower {} W, heatflex {} W",
            off[k]["start"],
            (actual * 1.3).round(),
            actual
        )),
        "{reason}"
    );

    // The order left out (and one heatflex does not know listed): Rejected, naming the one
    // left out; the unknown one Disputed.
    let sent = peer.cmd(settlement(&isps, false));
    let left_out = answer(&mut peer, sent);
    assert_eq!(left_out["attrs"]["Result"], "Rejected", "{left_out}");
    assert_eq!(left_out["statuses"][0]["Disposition"], "Disputed");
    assert!(
        left_out["statuses"][0]["DisputeReason"]
            .as_str()
            .unwrap()
            .contains("heatflex has no order evening-9"),
        "{left_out}"
    );
    assert!(
        left_out["attrs"]["RejectionReason"]
            .as_str()
            .unwrap()
            .contains("Missing Settlement Items: evening-1"),
        "{left_out}"
    );

    let validated = peer.cmd(json!({"cmd": "validate"}));
    for r in validated["results"].as_array().unwrap() {
        assert_eq!(r["valid"], true, "{r}");
    }
    app.stop().await;
}

/// A DSO whose contract asks for Metering gets one message per connection and day once the day
/// is metered, and a new revision after a correction; a day the history does not cover is not
/// sent. Its MeteringResponse is recorded; every message is XSD-valid (with 18-digit EANs).
#[tokio::test(flavor = "multi_thread")]
async fn metering_goes_out_per_connection_and_day_and_again_as_a_new_revision_after_a_correction() {
    const GSRN: &str = "735999100123456787";
    let dir = tempfile::tempdir().unwrap();
    let (agr_key, dso_key) = (PrivateKey::generate(), PrivateKey::generate());
    let (clock, tomorrow) = common::winter_tomorrow();
    let app = uftp_app_at(
        &dir.path().join("h.db"),
        None,
        &agr_key,
        DEFAULT_RATE_LIMIT,
        clock,
    )
    .await;
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Meter", "congestion_point": CONGESTION_POINT, "ean": GSRN}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let building: Value = r.json().await.unwrap();
    assert_eq!(building["ean"], GSRN);
    let id = building["id"].as_str().unwrap().to_owned();
    let mut peer = Peer::start(&app.url("/shapeshifter/api/v3/message"), &agr_key, &dso_key);
    common::register_dso(&app.client, &app.base, &dso_key, &peer.endpoint).await;

    // Yesterday metered in full, the day before with one quarter-hour missing.
    let yesterday = tomorrow - chrono::Duration::days(2);
    let before = yesterday - chrono::Duration::days(1);
    let midnight = |d: chrono::NaiveDate| {
        d.and_hms_opt(0, 0, 0)
            .unwrap()
            .and_local_timezone(chrono_tz::Europe::Stockholm)
            .unwrap()
            .with_timezone(&Utc)
    };
    let kwh = |n: i64| 0.25 * (1.0 + (n % 8) as f64 * 0.25);
    let rows: Vec<Value> = (0..96)
        .map(|n| (midnight(before), n))
        .filter(|(_, n)| *n != 40)
        .chain((0..96).map(|n| (midnight(yesterday), n)))
        .map(|(start, n)| {
            json!({"time": (start + chrono::Duration::minutes(15 * n)).to_rfc3339(),
                   "electricity_kwh": kwh(n)})
        })
        .collect();
    let r = app
        .post(
            &format!("/v1/buildings/{id}/history"),
            &json!({"interval": "PT15M", "rows": rows}),
        )
        .await;
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());

    // The contract asks for Metering from now on: the metered day goes out.
    let r = app
        .client
        .put(app.url(&format!("/v1/participants/DSO/{DSO}/settlement-contract")))
        .json(&json!({"metering_messages": true}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let ean = format!("E{GSRN}");
    let first = peer.wait(
        "Metering",
        json!({"Period": yesterday.to_string(), "Revision": "1", "EAN": ean}),
    );
    assert_eq!(first["attrs"]["ISP-Duration"], "PT15M");
    assert_eq!(first["attrs"]["TimeZone"], TZ);
    let profile = |m: &Value, kind: &str| -> Vec<String> {
        let p = m["profiles"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["attrs"]["ProfileType"] == kind)
            .unwrap_or_else(|| panic!("no {kind} profile: {m}"));
        p["isps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| i["Value"].as_str().unwrap().to_owned())
            .collect()
    };
    let power = profile(&first, "Power");
    assert_eq!(power.len(), 96);
    assert_eq!(power[0], "1.000", "kWh per quarter-hour × 4 = kW");
    assert_eq!(power[3], "1.750");
    assert_eq!(profile(&first, "ImportEnergy")[3], "0.4375");

    // A meter correction of one quarter-hour: revision 2 carries it.
    let corrected = json!({"interval": "PT15M", "rows": [
        {"time": (midnight(yesterday) + chrono::Duration::minutes(15 * 3)).to_rfc3339(),
         "electricity_kwh": 0.5}]});
    let r = app
        .post(&format!("/v1/buildings/{id}/history"), &corrected)
        .await;
    assert_eq!(r.status(), 200);
    let second = peer.wait(
        "Metering",
        json!({"Period": yesterday.to_string(), "Revision": "2", "EAN": ean}),
    );
    assert_eq!(profile(&second, "Power")[3], "2.000");
    assert_eq!(profile(&second, "Power")[4], power[4]);
    assert_ne!(second["attrs"]["MessageID"], first["attrs"]["MessageID"]);

    // Both revisions are on record with the DSO's answers; the day not covered was never sent.
    let month = yesterday.format("%Y-%m").to_string();
    let mut sent = Value::Null;
    for _ in 0..100 {
        sent = app
            .get(&format!("/v1/buildings/{id}/metering?month={month}"))
            .await
            .json()
            .await
            .unwrap();
        if sent
            .as_array()
            .is_some_and(|s| s.len() == 2 && s.iter().all(|r| r["result"] == "Accepted"))
        {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    let sent = sent.as_array().unwrap();
    assert_eq!(sent.len(), 2, "{sent:?}");
    for (r, revision) in sent.iter().zip([1, 2]) {
        assert_eq!(r["period"], yesterday.to_string());
        assert_eq!(r["revision"], revision);
        assert_eq!(r["result"], "Accepted", "{r}");
    }
    let received = peer.cmd(json!({"cmd": "received"}));
    let meterings: Vec<&Value> = received["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["type"] == "Metering")
        .collect();
    assert_eq!(meterings.len(), 2, "{meterings:?}");

    let validated = peer.cmd(json!({"cmd": "validate"}));
    for r in validated["results"].as_array().unwrap() {
        assert_eq!(r["valid"], true, "{r}");
    }
    app.stop().await;
}

/// The day-ahead run (`--day-ahead-at 14:00`) with the real shapeshifter-uftp DSO: before 14:00
/// of the DSO's local time nothing is made; from 14:00 on, each congestion point bound to the
/// DSO gets its buildings' summed D-Prognosis for the DSO's next local day, in the DSO's ISP
/// length, once; a bound point without buildings is skipped, saying so.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_day_ahead_run_sends_each_point_of_a_dso_its_summed_d_prognosis_once() {
    const SECOND_POINT: &str = "ea1.2024-12.heatflex.test:feeder-2";
    const EMPTY_POINT: &str = "ea1.2024-12.heatflex.test:feeder-3";
    const HELSINKI_POINT: &str = "ea1.2024-12.heatflex.test:feeder-4";
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("h.db");
    let (agr_key, dso_key) = (PrivateKey::generate(), PrivateKey::generate());
    let (_, tomorrow) = common::winter_tomorrow();
    let today = tomorrow - chrono::Duration::days(1);
    let local = |h: u32, m: u32| {
        today
            .and_hms_opt(h, m, 0)
            .unwrap()
            .and_local_timezone(chrono_tz::Europe::Stockholm)
            .unwrap()
            .with_timezone(&Utc)
    };
    // A minute of the clock per real second: the run looks for due points every real second.
    let app_at = |reads| {
        let settings = Settings {
            uftp: Some(settings(&agr_key, DEFAULT_RATE_LIMIT)),
            service: ServiceConfig {
                clock: Clock::anchored(Utc::now(), reads, 60.0),
                day_ahead_at: Some(chrono::NaiveTime::from_hms_opt(14, 0, 0).unwrap()),
                ..ServiceConfig::default()
            },
            ..Settings::new(db.clone())
        };
        spawn_app_with(settings)
    };
    let dso = |endpoint: &str| {
        json!({"public_key": dso_key.public().to_base64(), "endpoint": endpoint,
               "congestion_points": [CONGESTION_POINT, SECOND_POINT, EMPTY_POINT, HELSINKI_POINT],
               "time_zone": TZ, "isp_duration": "PT30M"})
    };

    // At 12:00 local: the buildings and the DSO registered, and nothing due for two minutes.
    let app = app_at(local(12, 0)).await;
    for (name, point) in [
        ("Villa A1", CONGESTION_POINT),
        ("Villa A2", CONGESTION_POINT),
        ("Villa B1", SECOND_POINT),
    ] {
        let r = app
            .post(
                "/v1/buildings",
                &json!({"name": name, "congestion_point": point}),
            )
            .await;
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    }
    // A house keeping another time zone than its DSO's market.
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa H", "congestion_point": HELSINKI_POINT,
                    "time_zone": "Europe/Helsinki"}),
        )
        .await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let r = app
        .put(
            &format!("/v1/participants/DSO/{DSO}"),
            &dso("http://127.0.0.1:9/x"),
        )
        .await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let registered: Value = r.json().await.unwrap();
    assert_eq!(registered["isp_duration"], "PT30M");
    assert_eq!(registered["time_zone"], TZ);
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let none: Value = app.get("/v1/day-ahead").await.json().await.unwrap();
    assert_eq!(none, json!([]), "nothing is due before 14:00");
    app.stop().await;

    // At 14:00 local (another process on the same database): every point of the DSO is due.
    let app = app_at(local(14, 0)).await;
    let mut peer = Peer::start(&app.url("/shapeshifter/api/v3/message"), &agr_key, &dso_key);
    let r = app
        .put(&format!("/v1/participants/DSO/{DSO}"), &dso(&peer.endpoint))
        .await;
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let mut points = Value::Null;
    for _ in 0..600 {
        points = app
            .get(&format!("/v1/day-ahead?period={tomorrow}"))
            .await
            .json()
            .await
            .unwrap();
        if points.as_array().is_some_and(|p| {
            p.len() == 4
                && p.iter()
                    .all(|s| s["status"] != "queued" && s["status"] != "running")
        }) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let points = points.as_array().unwrap().clone();
    assert_eq!(points.len(), 4, "{points:?}");
    let by_point = |p: &str| points.iter().find(|s| s["congestion_point"] == p).unwrap();
    let helsinki = by_point(HELSINKI_POINT);
    assert_eq!(helsinki["status"], "failed", "{helsinki}");
    assert!(
        helsinki["detail"]
            .as_str()
            .unwrap()
            .contains("Europe/Helsinki"),
        "{helsinki}"
    );
    let empty = by_point(EMPTY_POINT);
    assert_eq!(empty["status"], "skipped", "{empty}");
    assert!(
        empty["detail"].as_str().unwrap().contains("no building"),
        "{empty}"
    );
    for point in [CONGESTION_POINT, SECOND_POINT] {
        let shard = by_point(point);
        assert_eq!(shard["status"], "sent", "{shard}");
        assert_eq!(shard["dso_domain"], DSO);
        assert_eq!(shard["isp_duration"], "PT30M");
        let message = peer.wait(
            "D-Prognosis",
            json!({"CongestionPoint": point, "Period": tomorrow.to_string()}),
        );
        assert_eq!(message["attrs"]["MessageID"], shard["message_id"]);
        assert_eq!(message["attrs"]["ISP-Duration"], "PT30M");
        assert_eq!(message["attrs"]["TimeZone"], TZ);
        // The message carries the stored sum: 48 half-hours, its buildings' prognoses added.
        let sum: Value = app
            .get(&format!(
                "/v1/d-prognoses/{}",
                shard["prognosis_id"].as_str().unwrap()
            ))
            .await
            .json()
            .await
            .unwrap();
        let sum_isps = sum["isps"].as_array().unwrap();
        assert_eq!(sum_isps.len(), 48, "{sum}");
        let sent_isps = message["isps"].as_array().unwrap();
        let covered: i64 = sent_isps
            .iter()
            .map(|i| i["Duration"].as_str().unwrap().parse::<i64>().unwrap())
            .sum();
        assert_eq!(covered, 48);
        let first_sent: i64 = sent_isps[0]["Power"].as_str().unwrap().parse().unwrap();
        assert_eq!(sum_isps[0]["power"].as_i64().unwrap(), first_sent);
        // The sum's parts: both buildings of the first point; the second point's one building's
        // own D-prognosis is its sum.
        let parts = if point == CONGESTION_POINT { 2 } else { 0 };
        assert_eq!(sum["parts"].as_array().unwrap().len(), parts, "{sum}");
        assert!(
            first_sent > 0,
            "a winter night's heat pump draws power: {sum}"
        );
    }
    // The points' DSO is on record, and each D-Prognosis went out once (the run scans every
    // real second; let a few scans pass).
    let listed: Value = app.get("/v1/congestion-points").await.json().await.unwrap();
    for p in listed.as_array().unwrap() {
        assert_eq!(p["dso"], DSO, "{p}");
    }
    tokio::time::sleep(Duration::from_secs(3)).await;
    let received = peer.cmd(json!({"cmd": "received"}));
    let prognoses = received["messages"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["type"] == "D-Prognosis")
        .count();
    assert_eq!(prognoses, 2, "one D-Prognosis per point with buildings");
    let validated = peer.cmd(json!({"cmd": "validate"}));
    for r in validated["results"].as_array().unwrap() {
        assert_eq!(r["valid"], true, "{r}");
    }
    app.stop().await;
}

/// `--day-ahead-at` takes a local time HH:MM, and needs UFTP to send what it makes.
#[test]
fn the_day_ahead_flag_takes_a_local_time_and_needs_uftp() {
    let dir = tempfile::tempdir().unwrap();
    let serve = |at: &str| {
        Command::new(env!("CARGO_BIN_EXE_heatflex"))
            .args([
                "serve",
                "--bind",
                "127.0.0.1:0",
                "--day-ahead-at",
                at,
                "--db",
            ])
            .arg(dir.path().join("h.db"))
            .env_remove("HEATFLEX_UFTP_DOMAIN")
            .env_remove("HEATFLEX_UFTP_SIGNING_KEY")
            .output()
            .unwrap()
    };
    let out = serve("2pm");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--day-ahead-at") && stderr.contains("HH:MM"),
        "{stderr}"
    );
    let out = serve("14:00");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("needs --uftp-domain"), "{stderr}");
    assert!(
        !dir.path().join("h.db").exists(),
        "refused before the database is made"
    );
}

/// A congestion point bound to two DSOs belongs to the one whose FlexRequest for it came last;
/// before either has sent one it has no DSO (its day-ahead D-Prognosis goes to neither).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_point_bound_to_two_dsos_belongs_to_the_one_that_sent_the_latest_request() {
    const OTHER_DSO: &str = "dso2.heatflex.test";
    let dir = tempfile::tempdir().unwrap();
    let agr_key = PrivateKey::generate();
    let keys = [PrivateKey::generate(), PrivateKey::generate()];
    let app = uftp_app(&dir.path().join("h.db"), None, &agr_key, DEFAULT_RATE_LIMIT).await;
    let r = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa", "congestion_point": CONGESTION_POINT}),
        )
        .await;
    assert_eq!(r.status(), 201);
    for (domain, key) in [DSO, OTHER_DSO].into_iter().zip(&keys) {
        let r = app
            .put(
                &format!("/v1/participants/DSO/{domain}"),
                &json!({"public_key": key.public().to_base64(), "endpoint": "http://127.0.0.1:9/x",
                        "congestion_points": [CONGESTION_POINT]}),
            )
            .await;
        assert_eq!(r.status(), 201);
    }
    let dso_of_point = || async {
        let listed: Value = app.get("/v1/congestion-points").await.json().await.unwrap();
        assert_eq!(listed.as_array().unwrap().len(), 1, "{listed}");
        listed[0]["dso"].clone()
    };
    assert_eq!(
        dso_of_point().await,
        Value::Null,
        "two DSOs, no request yet"
    );
    for (domain, key) in [(OTHER_DSO, &keys[1]), (DSO, &keys[0])] {
        let inner = flex_request_xml(
            domain,
            &uuid(),
            CONGESTION_POINT,
            chrono::Duration::hours(1),
        );
        let r = post_xml(&app, signed(key, domain, Role::Dso, &inner)).await;
        assert_eq!(r.status(), 200);
        assert_eq!(dso_of_point().await, domain);
    }
    app.stop().await;
}
