//! Two replicas on one PostgreSQL database (the test cluster, `common::db`), each its own server
//! process: a message sent to both at once is processed once; an evaluation job survives the
//! SIGKILL of the replica running it; the UFTP replies of both replicas reach the DSO each once,
//! under its MessageID.

mod common;

use std::collections::HashMap;
use std::time::Duration;

use common::peer::{AGR, Peer};
use common::{CP, ServerProcess, flex_request_for, free_port};
use heatflex::store::DatabaseUrl;
use heatflex::uftp::keys::PrivateKey;
use serde_json::{Value, json};

/// A fresh database of the test cluster for one test.
fn fresh_database() -> DatabaseUrl {
    common::db::postgres_database(&format!("replicas_{}", uuid::Uuid::new_v4().simple()))
}

/// Two servers on `db`, the second started once the first has made the schema and admin token.
async fn two_replicas(
    dir: &tempfile::TempDir,
    db: &DatabaseUrl,
    env: &[(&str, String)],
) -> (ServerProcess, ServerProcess) {
    let token = dir.path().join("admin-token");
    let a = ServerProcess::launch_on(db, &token, free_port(), env).await;
    let b = ServerProcess::launch_on(db, &token, free_port(), env).await;
    (a, b)
}

/// Kills (SIGKILL) the one of the two replicas whose lease `holder` is
/// ("<kind>-<pid>-<nonce>", `Lease::for_this_process`), and returns the other.
fn kill_holder<'a>(
    a: &'a mut ServerProcess,
    b: &'a mut ServerProcess,
    holder: &str,
) -> &'a ServerProcess {
    let pid: u32 = holder
        .rsplit('-')
        .nth(1)
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no process id in lease owner `{holder}`"));
    if a.child.id() == pid {
        a.kill();
        b
    } else {
        assert_eq!(
            b.child.id(),
            pid,
            "the lease is held by one of the two replicas"
        );
        b.kill();
        a
    }
}

/// The evaluation `id` as `server` reports it once it has ended (done or failed), polled for up
/// to five minutes.
async fn ended_evaluation(server: &ServerProcess, id: &str) -> Value {
    let mut last = Value::Null;
    for _ in 0..3000 {
        last = server.get_json(&format!("/v1/evaluations/{id}")).await;
        if last["status"] == "done" || last["status"] == "failed" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    last
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_request_sent_to_both_replicas_at_once_is_processed_once() {
    let dir = tempfile::tempdir().unwrap();
    let db = fresh_database();
    let (a, b) = two_replicas(&dir, &db, &[]).await;
    let building = a.register_building().await;
    // Each request goes to both replicas at the same moment, several times over.
    let requests: Vec<Value> = (0..6).map(|_| flex_request_for(&building)).collect();
    let mut answers: HashMap<String, Vec<Value>> = HashMap::new();
    for request in &requests {
        let send = |server: &ServerProcess| {
            server
                .client
                .post(server.url("/v1/flex-requests"))
                .json(request)
                .send()
        };
        let (ra, rb) = tokio::join!(send(&a), send(&b));
        for r in [ra.unwrap(), rb.unwrap()] {
            assert!(r.status().is_success(), "{}", r.status());
            let answer: Value = r.json().await.unwrap();
            answers
                .entry(request["message_id"].as_str().unwrap().to_owned())
                .or_default()
                .push(answer);
        }
    }
    for (message_id, pair) in &answers {
        assert_eq!(
            pair[0]["id"], pair[1]["id"],
            "both replicas answer {message_id} with the one stored request"
        );
        assert_eq!(pair[0], pair[1], "the same answer from both replicas");
        assert!(pair[0]["offer"].is_object(), "an offer: {}", pair[0]);
    }
    let pool = common::raw_pool(&db).await;
    for request in &requests {
        let stored: i64 =
            sqlx::query_scalar("SELECT COUNT(*) FROM flex_requests WHERE message_id = $1")
                .bind(request["message_id"].as_str().unwrap())
                .fetch_one(&pool)
                .await
                .unwrap();
        assert_eq!(stored, 1, "one request row per message id");
    }
    let offers: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM flex_offers")
        .fetch_one(&pool)
        .await
        .unwrap();
    assert_eq!(offers, requests.len() as i64, "one offer per request");
    pool.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_evaluation_survives_the_kill_of_the_replica_running_it() {
    let dir = tempfile::tempdir().unwrap();
    let db = fresh_database();
    // A short lease, so that the other replica takes the job over soon after the kill.
    let env = [("HEATFLEX_JOB_LEASE_SECONDS", "3".to_owned())];
    let (mut a, mut b) = two_replicas(&dir, &db, &env).await;
    let building = a.register_building().await;
    // A full default season (all controllers, Jan–Mar) runs long enough to be killed mid-way.
    let job = a
        .post_json("/v1/evaluations", &json!({"building_id": building}))
        .await;
    let id = job["id"].as_str().unwrap().to_owned();
    let pool = common::raw_pool(&db).await;
    let mut holder = String::new();
    for _ in 0..600 {
        let row: Option<(String, String)> = sqlx::query_as(
            "SELECT status, COALESCE(lease_owner, '') FROM evaluations WHERE id = $1",
        )
        .bind(&id)
        .fetch_optional(&pool)
        .await
        .unwrap();
        if let Some((status, owner)) = row
            && status == "running"
        {
            holder = owner;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let survivor = kill_holder(&mut a, &mut b, &holder);
    let last = ended_evaluation(survivor, &id).await;
    assert_eq!(last["status"], "done", "{last}");
    assert_eq!(last["attempts"], 2, "run again by the survivor: {last}");
    let holder_after: Option<String> =
        sqlx::query_scalar("SELECT lease_owner FROM evaluations WHERE id = $1")
            .bind(&id)
            .fetch_one(&pool)
            .await
            .unwrap();
    assert_eq!(holder_after, None, "released when done");
    let results = survivor
        .client
        .get(survivor.url(&format!("/v1/evaluations/{id}/kpis.csv")))
        .send()
        .await
        .unwrap();
    assert_eq!(results.status(), 200);
    assert!(results.text().await.unwrap().lines().count() > 2);
    pool.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn uftp_replies_of_both_replicas_reach_the_dso_each_once() {
    let dir = tempfile::tempdir().unwrap();
    let db = fresh_database();
    let (agr_key, dso_key) = (PrivateKey::generate(), PrivateKey::generate());
    // Both replicas are the one AGR: same domain, same key.
    let identity = [
        ("HEATFLEX_UFTP_DOMAIN", AGR.to_owned()),
        ("HEATFLEX_UFTP_SIGNING_KEY", agr_key.to_base64()),
    ];
    let (a, b) = two_replicas(&dir, &db, &identity).await;
    a.register_building().await;
    let endpoint = |s: &ServerProcess| s.url("/shapeshifter/api/v3/message");
    let mut peer = Peer::start(&endpoint(&a), &agr_key, &dso_key);
    a.register_dso(&dso_key, &peer.endpoint).await;

    // FlexRequests to either replica in turn; each is also sent again, same MessageID, to the
    // other replica.
    let mut sent = Vec::new();
    for i in 0..6 {
        let (first, second) = if i % 2 == 0 { (&a, &b) } else { (&b, &a) };
        peer.cmd(json!({"cmd": "route", "agr_url": endpoint(first)}));
        let m = peer.cmd(json!({
            "cmd": "flex_request", "period": "2024-01-15", "time_zone": "Europe/Stockholm",
            "congestion_point": CP, "expires_in_minutes": 120,
            "isps": [{"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16}]
        }));
        peer.cmd(json!({"cmd": "route", "agr_url": endpoint(second)}));
        peer.cmd(json!({"cmd": "resend"}));
        sent.push(m["message_id"].as_str().unwrap().to_owned());
    }
    for id in &sent {
        peer.wait("FlexOffer", json!({"FlexRequestMessageID": id}));
    }
    // Let any second delivery arrive before counting.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let received = peer.cmd(json!({"cmd": "received"}));
    let messages = received["messages"].as_array().unwrap();
    let mut ids: HashMap<String, usize> = HashMap::new();
    for m in messages {
        *ids.entry(m["attrs"]["MessageID"].as_str().unwrap().to_owned())
            .or_default() += 1;
    }
    let twice: Vec<_> = ids.iter().filter(|(_, n)| **n > 1).collect();
    assert!(twice.is_empty(), "delivered more than once: {twice:?}");
    let offers_for = |id: &str| {
        messages
            .iter()
            .filter(|m| m["type"] == "FlexOffer" && m["attrs"]["FlexRequestMessageID"] == id)
            .count()
    };
    for id in &sent {
        assert_eq!(offers_for(id), 1, "one FlexOffer for FlexRequest {id}");
    }
    // Each FlexRequest was answered once as itself and once as a duplicate.
    let pool = common::raw_pool(&db).await;
    let pending: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM uftp_messages WHERE direction = 'out' AND status <> 'delivered'",
    )
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(pending, 0, "the outbox drained");
    let logged: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM uftp_messages WHERE direction = 'in' AND message_type = 'FlexRequest'",
    )
    .fetch_one(&pool)
    .await
    .unwrap();
    assert_eq!(logged, sent.len() as i64, "each FlexRequest logged once");
    pool.close().await;
}

/// The day-ahead run on two replicas (`--day-ahead-at`, the clock past it): the points are
/// claimed point by point across both; the replica holding a point is killed mid-way, and the
/// other takes the point over when its lease runs out. Every point's D-Prognosis reaches the DSO,
/// each once.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_day_ahead_run_is_shared_by_replicas_and_survives_the_kill_of_one() {
    const POINTS: usize = 6;
    const HOUSES: usize = 10;
    let dir = tempfile::tempdir().unwrap();
    let db = fresh_database();
    let (agr_key, dso_key) = (PrivateKey::generate(), PrivateKey::generate());
    let env = [
        ("HEATFLEX_UFTP_DOMAIN", AGR.to_owned()),
        ("HEATFLEX_UFTP_SIGNING_KEY", agr_key.to_base64()),
        ("HEATFLEX_UFTP_LEASE_SECONDS", "3".to_owned()),
        // The tests' clock reads 23:00 in Stockholm: the run is due at once.
        ("HEATFLEX_DAY_AHEAD_AT", "14:00".to_owned()),
    ];
    let (mut a, mut b) = two_replicas(&dir, &db, &env).await;
    let point = |p: usize| format!("ea1.2024-01.heatflex.test:feeder-{p}");
    for p in 0..POINTS {
        for n in 0..HOUSES {
            a.post_json(
                "/v1/buildings",
                &json!({"name": format!("House {p}.{n}"), "congestion_point": point(p)}),
            )
            .await;
        }
    }
    let endpoint = |s: &ServerProcess| s.url("/shapeshifter/api/v3/message");
    let mut peer = Peer::start(&endpoint(&a), &agr_key, &dso_key);
    // Binding the DSO to its points makes them due.
    let r = a
        .client
        .put(a.url(&format!("/v1/participants/DSO/{}", common::peer::DSO)))
        .json(
            &json!({"public_key": dso_key.public().to_base64(), "endpoint": peer.endpoint,
                      "congestion_points": (0..POINTS).map(point).collect::<Vec<_>>()}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);

    let pool = common::raw_pool(&db).await;
    let mut held = None;
    for _ in 0..1200 {
        held = sqlx::query_as::<_, (String, String)>(
            "SELECT congestion_point, lease_owner FROM day_ahead_shards WHERE status = 'running'
             LIMIT 1",
        )
        .fetch_optional(&pool)
        .await
        .unwrap();
        if held.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    let (killed_point, holder) = held.expect("a replica takes a point");
    let survivor = kill_holder(&mut a, &mut b, &holder);
    peer.cmd(json!({"cmd": "route", "agr_url": endpoint(survivor)}));

    let mut shards = Value::Null;
    for _ in 0..1200 {
        shards = survivor.get_json("/v1/day-ahead?period=2024-01-15").await;
        if shards
            .as_array()
            .is_some_and(|s| s.len() == POINTS && s.iter().all(|p| p["status"] == "sent"))
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let shards = shards.as_array().unwrap().clone();
    assert_eq!(shards.len(), POINTS, "{shards:?}");
    for s in &shards {
        assert_eq!(s["status"], "sent", "{s}");
        if s["congestion_point"] == killed_point.as_str() {
            assert_eq!(s["attempts"], 2, "taken over after the kill: {s}");
        }
    }
    for p in 0..POINTS {
        peer.wait(
            "D-Prognosis",
            json!({"CongestionPoint": point(p), "Period": "2024-01-15"}),
        );
    }
    // Let any second delivery arrive before counting.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let received = peer.cmd(json!({"cmd": "received"}));
    let mut per_point: HashMap<String, usize> = HashMap::new();
    for m in received["messages"].as_array().unwrap() {
        if m["type"] == "D-Prognosis" {
            *per_point
                .entry(m["attrs"]["CongestionPoint"].as_str().unwrap().to_owned())
                .or_default() += 1;
        }
    }
    assert_eq!(per_point.len(), POINTS, "{per_point:?}");
    assert!(
        per_point.values().all(|n| *n == 1),
        "each point's D-Prognosis once: {per_point:?}"
    );
    pool.close().await;
}

/// Registers `houses` buildings on `server` (their houses spread around the study's) and returns
/// their ids.
async fn register_portfolio(server: &ServerProcess, houses: usize) -> Vec<String> {
    let mut ids = Vec::with_capacity(houses);
    for n in 0..houses {
        let made = server
            .post_json(
                "/v1/buildings",
                &json!({"name": format!("House {n}"), "congestion_point": CP,
                        "parameters": common::spread_house(n)}),
            )
            .await;
        ids.push(made["id"].as_str().unwrap().to_owned());
    }
    ids
}

/// A portfolio evaluation on two replicas, split into shards that both take; the replica holding
/// a shard is killed mid-way. The job still completes, its rows those of the same portfolio run
/// again afterwards on the survivor.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_portfolio_spread_over_replicas_survives_the_kill_of_one() {
    const HOUSES: usize = 12;
    let dir = tempfile::tempdir().unwrap();
    let db = fresh_database();
    let env = [
        ("HEATFLEX_JOB_LEASE_SECONDS", "3".to_owned()),
        ("HEATFLEX_PORTFOLIO_SHARD_BUILDINGS", "3".to_owned()),
        ("HEATFLEX_EVALUATION_THREADS", "1".to_owned()),
    ];
    let (mut a, mut b) = two_replicas(&dir, &db, &env).await;
    let ids = register_portfolio(&a, HOUSES).await;
    let portfolio = json!({"building_ids": ids, "policies": ["rbc"],
                           "start": "2024-01-01", "end": "2024-02-01"});
    let job = a.post_json("/v1/evaluations", &portfolio).await;
    let id = job["id"].as_str().unwrap().to_owned();
    let pool = common::raw_pool(&db).await;
    let mut held = None;
    for _ in 0..1200 {
        held = sqlx::query_scalar::<_, String>(
            "SELECT lease_owner FROM evaluation_shards WHERE evaluation_id = $1
               AND status = 'running' ORDER BY shard LIMIT 1",
        )
        .bind(&id)
        .fetch_optional(&pool)
        .await
        .unwrap();
        if held.is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    let holder = held.expect("a worker takes a shard");
    let survivor = kill_holder(&mut a, &mut b, &holder);
    let finished = |id: String| async move {
        let last = ended_evaluation(survivor, &id).await;
        assert_eq!(last["status"], "done", "{last}");
        survivor
            .get_json(&format!("/v1/evaluations/{id}/results.json"))
            .await
    };
    let first = finished(id.clone()).await;
    let retaken: i64 = sqlx::query_scalar(
        "SELECT COUNT(*) FROM evaluation_shards WHERE evaluation_id = $1 AND attempts > 1",
    )
    .bind(&id)
    .fetch_one(&pool)
    .await
    .unwrap();
    assert!(retaken >= 1, "the killed replica's shard was taken over");
    let again = survivor.post_json("/v1/evaluations", &portfolio).await;
    let second = finished(again["id"].as_str().unwrap().to_owned()).await;
    assert_eq!(first["portfolio"].as_array().unwrap().len(), HOUSES);
    assert_eq!(first, second, "the same rows as a run without a kill");
    pool.close().await;
}

/// A portfolio queued on one replica is taken up by the other's idle worker at once, on the
/// database's notice, not at its next poll: both replicas poll once an hour here, so only the
/// notices can bring the second in, and the holder learns of the second's shards' ends from
/// them too.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_idle_replica_takes_a_new_portfolios_shards_on_the_databases_notice() {
    const HOUSES: usize = 18;
    let dir = tempfile::tempdir().unwrap();
    let db = fresh_database();
    let env = [
        ("HEATFLEX_JOB_POLL_SECONDS", "3600".to_owned()),
        ("HEATFLEX_PORTFOLIO_SHARD_BUILDINGS", "3".to_owned()),
        ("HEATFLEX_EVALUATION_THREADS", "1".to_owned()),
    ];
    let (a, b) = two_replicas(&dir, &db, &env).await;
    let ids = register_portfolio(&a, HOUSES).await;
    // Both replicas' workers have looked for work at their start and now wait (for an hour).
    tokio::time::sleep(Duration::from_millis(500)).await;
    let job = a
        .post_json(
            "/v1/evaluations",
            &json!({"building_ids": ids, "policies": ["rbc"],
                    "start": "2024-01-01", "end": "2024-04-01"}),
        )
        .await;
    let id = job["id"].as_str().unwrap().to_owned();
    let pool = common::raw_pool(&db).await;
    let b_pid = format!("-{}-", b.child.id());
    let mut b_held = false;
    for _ in 0..2400 {
        let holders: Vec<String> = sqlx::query_scalar(
            "SELECT lease_owner FROM evaluation_shards WHERE evaluation_id = $1
               AND status = 'running'",
        )
        .bind(&id)
        .fetch_all(&pool)
        .await
        .unwrap();
        b_held |= holders.iter().any(|h| h.contains(&b_pid));
        let status = a.get_json(&format!("/v1/evaluations/{id}")).await;
        if b_held || status["status"] == "done" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    assert!(
        b_held,
        "the idle replica took a shard of the portfolio queued on the other"
    );
    let last = ended_evaluation(&a, &id).await;
    assert_eq!(last["status"], "done", "{last}");
    let rows = a
        .get_json(&format!("/v1/evaluations/{id}/results.json"))
        .await;
    assert_eq!(rows["portfolio"].as_array().unwrap().len(), HOUSES);
    pool.close().await;
}
