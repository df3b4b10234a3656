//! Crash safety: the server process is SIGKILLed in the middle of a burst of FlexRequests and
//! orders from concurrent clients, started again on the same SQLite file, and every request,
//! offer and order it acknowledged is there; nothing half-written exists (an offer without its
//! request, an order without its offer). (The UFTP outbox after a kill is not covered yet.)

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{ServerProcess, flex_request_for};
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
            let r = client
                .get(format!("{}/v1/{kind}/{id}", again.base))
                .send()
                .await
                .unwrap();
            assert_eq!(
                r.status(),
                reqwest::StatusCode::OK,
                "acknowledged {kind} {id} lost"
            );
        }
    }
    let pool = sqlx::SqlitePool::connect(&format!("sqlite://{}", db.display()))
        .await
        .unwrap();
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
        let n: i64 = sqlx::query_scalar(sql).fetch_one(&pool).await.unwrap();
        assert_eq!(n, 0, "{what}");
    }
    pool.close().await;
    println!(
        "acknowledged before the kill: {} requests, {} offers, {} orders; all found after the restart",
        requests.len(),
        offers.len(),
        orders.len()
    );
    again.kill();
}
