//! Crash safety: the server process is SIGKILLed in the middle of a burst, started again on the
//! same SQLite file, and everything it acknowledged is there, nothing half-written exists (an
//! offer without its request, an order without its offer), and over UFTP every reply that was
//! pending in the outbox reaches the real `shapeshifter-uftp` DSO at least once, with one
//! MessageID, and no received message is answered twice.

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::peer::{AGR, Peer};
use common::{CP, ServerProcess, flex_request_for, free_port};
use heatflex::uftp::keys::PrivateKey;
use serde_json::{Value, json};

/// What the server acknowledged (2xx) before it died.
#[derive(Default)]
struct Acknowledged {
    requests: Vec<String>,
    offers: Vec<String>,
    orders: Vec<String>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn acknowledged_records_survive_a_kill_and_nothing_is_half_written() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("h.db");
    let mut server = ServerProcess::start(&db).await;
    let client = server.client.clone();
    let building = server.register_building().await;
    let acknowledged = Arc::new(Mutex::new(Acknowledged::default()));
    let mut clients = Vec::new();
    for _ in 0..4 {
        let (client, base, building, acknowledged) = (
            client.clone(),
            server.base.clone(),
            building.clone(),
            acknowledged.clone(),
        );
        clients.push(tokio::spawn(async move {
            loop {
                let Ok(r) = client
                    .post(format!("{base}/v1/flex-requests"))
                    .json(&flex_request_for(&building))
                    .send()
                    .await
                else {
                    return; // the server is gone
                };
                if !r.status().is_success() {
                    return;
                }
                let Ok(answer) = r.json::<Value>().await else {
                    return;
                };
                let offer = answer["offer"]["id"].as_str().map(str::to_owned);
                let option = answer["offer"]["options"][0]["option_reference"].as_str().map(str::to_owned);
                {
                    let mut a = acknowledged.lock().unwrap();
                    a.requests.push(answer["id"].as_str().unwrap().to_owned());
                    a.offers.extend(offer.clone());
                }
                if let (Some(offer), Some(option)) = (offer, option) {
                    let body = json!({"flex_offer_id": offer, "option_reference": option, "order_reference": uuid::Uuid::new_v4().to_string()});
                    let Ok(r) = client.post(format!("{base}/v1/flex-orders")).json(&body).send().await else {
                        return;
                    };
                    if r.status().is_success() {
                        let Ok(order) = r.json::<Value>().await else {
                            return;
                        };
                        acknowledged.lock().unwrap().orders.push(order["id"].as_str().unwrap().to_owned());
                    }
                }
            }
        }));
    }
    // Kill once the burst is well under way.
    for _ in 0..600 {
        if acknowledged.lock().unwrap().requests.len() >= 6 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    server.kill();
    for c in clients {
        c.await.unwrap();
    }
    let (requests, offers, orders) = {
        let a = acknowledged.lock().unwrap();
        (a.requests.clone(), a.offers.clone(), a.orders.clone())
    };
    assert!(
        requests.len() >= 6,
        "the burst was acknowledged before the kill"
    );

    let mut again = ServerProcess::start(&db).await;
    for (kind, ids) in [
        ("flex-requests", &requests),
        ("flex-offers", &offers),
        ("flex-orders", &orders),
    ] {
        for id in ids {
            again.assert_stored(kind, id).await;
        }
    }
    let pool = raw(&db).await;
    assert_nothing_half_written(&pool).await;
    pool.close().await;
    println!(
        "acknowledged before the kill: {} requests, {} offers, {} orders; all found after the restart",
        requests.len(),
        offers.len(),
        orders.len()
    );
    again.kill();
}

/// The test's database (SQLite file or PostgreSQL, `common::db`) for direct checks.
async fn raw(db: &std::path::Path) -> sqlx::AnyPool {
    common::raw_pool(&common::db::database(db)).await
}

async fn assert_nothing_half_written(pool: &sqlx::AnyPool) {
    for (what, sql) in [
        (
            "offers without their request",
            "SELECT COUNT(*) FROM flex_offers o LEFT JOIN flex_requests r ON r.id = o.flex_request_id WHERE r.id IS NULL",
        ),
        (
            "orders without their offer",
            "SELECT COUNT(*) FROM flex_orders x LEFT JOIN flex_offers o ON o.id = x.flex_offer_id WHERE o.id IS NULL",
        ),
        (
            "offers without their D-prognosis",
            "SELECT COUNT(*) FROM flex_offers o LEFT JOIN d_prognoses p ON p.id = o.d_prognosis_id WHERE p.id IS NULL",
        ),
    ] {
        let n: i64 = sqlx::query_scalar(sql).fetch_one(pool).await.unwrap();
        assert_eq!(n, 0, "{what}");
    }
}

/// A FlexRequest command for the peer: 15 January 2024, 16 requested ISPs in the evening.
fn uftp_flex_request() -> Value {
    json!({
        "cmd": "flex_request", "period": "2024-01-15", "time_zone": "Europe/Stockholm",
        "congestion_point": CP, "expires_in_minutes": 120,
        "isps": [
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 1, "duration": 68},
            {"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16},
            {"disposition": "Available", "min_power": -10000, "max_power": 10000, "start": 85, "duration": 12}
        ]
    })
}

/// Counts of the log's rows by direction and status.
async fn log_count(pool: &sqlx::AnyPool, direction: &str, status: &str) -> i64 {
    sqlx::query_scalar("SELECT COUNT(*) FROM uftp_messages WHERE direction = $1 AND status = $2")
        .bind(direction)
        .bind(status)
        .fetch_one(pool)
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn uftp_messages_survive_a_kill_and_each_pending_reply_is_delivered_under_one_message_id() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("h.db");
    let (agr_key, dso_key) = (PrivateKey::generate(), PrivateKey::generate());
    let port = free_port();
    let identity = [
        ("HEATFLEX_UFTP_DOMAIN", AGR.to_owned()),
        ("HEATFLEX_UFTP_SIGNING_KEY", agr_key.to_base64()),
        // The killed server's messages and outbox are taken over 3 s after it died.
        ("HEATFLEX_UFTP_LEASE_SECONDS", "3".to_owned()),
    ];
    let mut server = ServerProcess::launch(&db, port, &identity).await;
    server.register_building().await;
    let mut peer = Peer::start(
        &server.url("/shapeshifter/api/v3/message"),
        &agr_key,
        &dso_key,
    );
    server.register_dso(&dso_key, &peer.endpoint).await;

    // An offer the DSO will order during the burst.
    let first = peer.cmd(uftp_flex_request());
    let offer = peer.wait(
        "FlexOffer",
        json!({"FlexRequestMessageID": first["message_id"]}),
    );
    let mut acknowledged = vec![first["message_id"].as_str().unwrap().to_owned()];

    // The DSO goes down for maintenance (every delivery refused with 503), then sends an order
    // and a burst of FlexRequests; the server is killed as soon as a reply has been refused, so
    // replies are pending and the later requests are still being worked on.
    peer.cmd(json!({"cmd": "refuse", "on": true}));
    let order =
        peer.cmd(json!({"cmd": "flex_order", "offer": offer, "order_reference": "order-crash"}));
    acknowledged.push(order["message_id"].as_str().unwrap().to_owned());
    let mut requests = vec![first["message_id"].as_str().unwrap().to_owned()];
    for _ in 0..8 {
        let sent = peer.cmd(uftp_flex_request());
        let id = sent["message_id"].as_str().unwrap().to_owned();
        acknowledged.push(id.clone());
        requests.push(id);
    }
    for _ in 0..600 {
        if peer.cmd(json!({"cmd": "received"}))["refused"]
            .as_i64()
            .unwrap()
            > 0
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    server.kill();

    let pool = raw(&db).await;
    for id in &acknowledged {
        let n: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM uftp_messages WHERE direction = 'in' AND message_id = $1",
        )
        .bind(id)
        .fetch_one(&pool)
        .await
        .unwrap();
        assert_eq!(n, 1, "acknowledged message {id} is not in the log");
    }
    let pending = log_count(&pool, "out", "pending").await;
    let unprocessed = log_count(&pool, "in", "received").await;
    assert!(pending > 0, "replies were pending at the kill");
    pool.close().await;

    // The DSO is back; the server starts again where the DSO expects it.
    peer.cmd(json!({"cmd": "refuse", "on": false}));
    let again = ServerProcess::launch(&db, port, &identity).await;
    let pool = raw(&db).await;
    for _ in 0..1200 {
        if log_count(&pool, "out", "pending").await == 0
            && log_count(&pool, "in", "received").await == 0
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(
        log_count(&pool, "out", "pending").await,
        0,
        "the outbox drained"
    );
    assert_eq!(
        log_count(&pool, "in", "received").await,
        0,
        "every message processed"
    );
    assert_eq!(
        log_count(&pool, "out", "failed").await,
        0,
        "nothing given up"
    );
    assert_nothing_half_written(&pool).await;

    // What the DSO received, every arrival counted, against what the log says was sent.
    let sent: Vec<(String, String, Option<String>)> = sqlx::query_as(
        "SELECT message_id, message_type, reference_message_id FROM uftp_messages WHERE direction = 'out'",
    )
    .fetch_all(&pool)
    .await
    .unwrap();
    pool.close().await;
    let arrivals = peer.cmd(json!({"cmd": "received"}))["messages"]
        .as_array()
        .unwrap()
        .clone();
    let arrived: Vec<&str> = arrivals
        .iter()
        .map(|m| m["attrs"]["MessageID"].as_str().unwrap())
        .collect();
    let distinct: std::collections::BTreeSet<&str> = arrived.iter().copied().collect();
    let logged: std::collections::BTreeSet<&str> = sent.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(
        distinct, logged,
        "the DSO got exactly the messages the log holds"
    );
    // One answer per received message: a FlexRequest processed again after the restart queues
    // the reply it had queued before (same MessageID), never a second one.
    for (kind, reference) in [
        ("FlexRequestResponse", "FlexRequestMessageID"),
        ("FlexOffer", "FlexRequestMessageID"),
        ("FlexOrderResponse", "FlexOrderMessageID"),
    ] {
        let mut per_reference =
            std::collections::BTreeMap::<&str, std::collections::BTreeSet<&str>>::new();
        for m in arrivals.iter().filter(|m| m["type"] == kind) {
            per_reference
                .entry(m["attrs"][reference].as_str().unwrap())
                .or_default()
                .insert(m["attrs"]["MessageID"].as_str().unwrap());
        }
        for (r, ids) in &per_reference {
            assert_eq!(ids.len(), 1, "{kind}s for {r}: {ids:?}");
        }
        if kind == "FlexRequestResponse" {
            for r in &requests {
                assert!(per_reference.contains_key(r.as_str()), "no {kind} for {r}");
            }
        }
    }
    let order_answers: Vec<&Value> = arrivals
        .iter()
        .filter(|m| m["type"] == "FlexOrderResponse")
        .collect();
    assert!(!order_answers.is_empty(), "the order was answered");
    assert!(
        order_answers
            .iter()
            .all(|m| m["attrs"]["Result"] == "Accepted"),
        "the order placed once is accepted, also when processed again: {order_answers:?}"
    );
    println!(
        "UFTP: {} messages acknowledged before the kill ({} not yet processed), {pending} replies \
         pending; after the restart {} messages logged as sent, {} arrivals at the DSO, {} distinct \
         MessageIDs, {} delivered more than once",
        acknowledged.len(),
        unprocessed,
        logged.len(),
        arrived.len(),
        distinct.len(),
        arrived.len() - distinct.len()
    );

    // The worst moment to die: every message's replies queued, no outcome recorded. Processing
    // everything again must queue nothing new.
    // Worse still for a FlexRequest: killed after its D-Prognosis was queued and before its
    // FlexOffer was (the FlexOffers are taken out of the log). Processing it again finds that
    // D-Prognosis sent; it is still the same request, and its FlexOffer goes out.
    let mut again = again;
    again.kill();
    let pool = raw(&db).await;
    let offers_sent = |pool: sqlx::AnyPool| async move {
        let rows: Vec<(String,)> = sqlx::query_as(
            "SELECT reference_message_id FROM uftp_messages
             WHERE direction = 'out' AND message_type = 'FlexOffer' ORDER BY reference_message_id",
        )
        .fetch_all(&pool)
        .await
        .unwrap();
        rows.into_iter().map(|r| r.0).collect::<Vec<_>>()
    };
    let offered_before = offers_sent(pool.clone()).await;
    assert!(!offered_before.is_empty());
    // (All but the first request's: the order refers to that FlexOffer.)
    sqlx::query(
        "DELETE FROM uftp_messages WHERE direction = 'out' AND message_type = 'FlexOffer'
             AND reference_message_id <> $1",
    )
    .bind(&requests[0])
    .execute(&pool)
    .await
    .unwrap();
    sqlx::query(
        "UPDATE uftp_messages SET status = 'received', result = NULL WHERE direction = 'in'",
    )
    .execute(&pool)
    .await
    .unwrap();
    // Only the messages logged before this restart: the FlexOffers sent again draw fresh
    // FlexOfferResponses from the DSO, which may be arriving at any moment.
    let last_seq: i64 = sqlx::query_scalar("SELECT MAX(seq) FROM uftp_messages")
        .fetch_one(&pool)
        .await
        .unwrap();
    let unprocessed_before = |pool: sqlx::AnyPool| async move {
        let n: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM uftp_messages WHERE direction = 'in' AND status = 'received'
                 AND seq <= $1",
        )
        .bind(last_seq)
        .fetch_one(&pool)
        .await
        .unwrap();
        n
    };
    let third = ServerProcess::launch(&db, port, &identity).await;
    for _ in 0..1200 {
        if unprocessed_before(pool.clone()).await == 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(unprocessed_before(pool.clone()).await, 0, "processed again");
    let out: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM uftp_messages WHERE direction = 'out'")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(
        out as usize,
        logged.len(),
        "processing again queued nothing new"
    );
    assert_eq!(
        offers_sent(pool.clone()).await,
        offered_before,
        "one FlexOffer per FlexRequest again"
    );
    let request_outcomes: Vec<(Option<String>,)> = sqlx::query_as(
        "SELECT result FROM uftp_messages WHERE direction = 'in' AND message_type = 'FlexRequest'",
    )
    .fetch_all(&pool)
    .await
    .unwrap();
    assert!(
        request_outcomes
            .iter()
            .all(|(r,)| r.as_deref() == Some("Accepted")),
        "every FlexRequest processed again is Accepted, none a Duplicate Identifier: {request_outcomes:?}"
    );
    let ordered_once: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM flex_orders")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(ordered_once, 1);
    let order_outcome: Option<String> = sqlx::query_scalar(
        "SELECT result FROM uftp_messages WHERE direction = 'in' AND message_type = 'FlexOrder'",
    )
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(
        order_outcome.as_deref(),
        Some("Accepted"),
        "the order replayed, not refused"
    );
    pool.close().await;
    drop(third);
}
