//! Crash safety: the server process is SIGKILLed in the middle of a burst of FlexRequests and
//! orders from concurrent clients, started again on the same SQLite file, and every request,
//! offer and order it acknowledged is there; nothing half-written exists (an offer without its
//! request, an order without its offer). (The UFTP outbox after a kill is not covered yet.)

mod common;

use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::{client_with_token, smoke_policies};
use serde_json::{Value, json};

const CP: &str = "ean.871685900012636543";

struct Server {
    child: Child,
    base: String,
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn start(db: &std::path::Path) -> Server {
    let port = free_port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(["serve", "--bind", &format!("127.0.0.1:{port}"), "--db"])
        .arg(db)
        .env("HEATFLEX_POLICIES", smoke_policies())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let base = format!("http://127.0.0.1:{port}");
    for _ in 0..300 {
        if reqwest::get(format!("{base}/health")).await.is_ok() {
            return Server { child, base };
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("the server did not start");
}

fn request(building: &str) -> Value {
    let expires = chrono::Utc::now() + chrono::Duration::hours(2);
    json!({
        "message_id": uuid::Uuid::new_v4().to_string(),
        "conversation_id": uuid::Uuid::new_v4().to_string(),
        "period": "2024-01-15", "isp_duration": "PT15M", "time_zone": "Europe/Stockholm",
        "congestion_point": CP, "revision": 1, "expiration_date_time": expires.to_rfc3339(),
        "building_id": building,
        "isps": [{"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16}]
    })
}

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
    let mut server = start(&db).await;
    let token = std::fs::read_to_string(heatflex::startup::admin_token_path(&db)).unwrap();
    let client = client_with_token(token.trim());
    let building: Value = client
        .post(format!("{}/v1/buildings", server.base))
        .json(&json!({"name": "Villa", "congestion_point": CP}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let building = building["id"].as_str().unwrap().to_owned();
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
                    .json(&request(&building))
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
    server.child.kill().unwrap(); // SIGKILL
    server.child.wait().unwrap();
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

    let mut again = start(&db).await;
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
    again.child.kill().unwrap();
    again.child.wait().unwrap();
}
