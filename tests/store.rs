//! The store's work items under leases, on a real SQLite file: an evaluation job is held by one
//! worker at a time and taken over once its worker's lease expires; the UFTP outbox is held per
//! peer, so each peer's messages leave in order from one worker; values that may be missing are
//! stored as such in any order.

use std::time::Duration;

use heatflex::domain::Owner;
use heatflex::domain::jobs::{EvaluationJob, EvaluationOutput, JobState, Lease};
use heatflex::domain::measurement::{Measurement, Reading};
use heatflex::domain::records::Building;
use heatflex::domain::uftp_log::NewUftpMessage;
use heatflex::store::{Assignment, BuildingInsert, EvaluationJobs, Records, Store, UftpLog};

mod common;

fn lease(ms: u64) -> Lease {
    Lease::for_this_process("test", Duration::from_millis(ms))
}

async fn store_with_building(dir: &tempfile::TempDir) -> (Store, String) {
    let store = Store::open(&common::db::database(&dir.path().join("h.db")))
        .await
        .unwrap();
    let building = Building {
        id: "b-1".into(),
        name: "Villa".into(),
        congestion_point: "ean.871685900012636543".into(),
        time_zone: "Europe/Stockholm".into(),
        bidding_zone: "SE3".into(),
        weather_location: "stockholm-arlanda".into(),
        parameters: Default::default(),
        overrides: Default::default(),
        policy: None,
        comfort_min_c: 20.0,
        comfort_max_c: 22.0,
        ean: None,
        created_at: "2026-12-16T00:00:00.000Z".into(),
    };
    assert_eq!(
        store
            .insert_building(&Owner::local(), &building, true)
            .await
            .unwrap(),
        BuildingInsert::Inserted
    );
    (store, building.id)
}

#[tokio::test]
async fn a_congestion_point_is_one_accounts_and_is_assigned_before_it_is_used() {
    let dir = tempfile::tempdir().unwrap();
    let (store, id) = store_with_building(&dir).await;
    let local = store.building(&Owner::local(), &id).await.unwrap().unwrap();
    let north = Owner::parse("north").unwrap();
    let mut theirs = Building {
        id: "b-2".into(),
        ..local.clone()
    };
    // The operator's registration claimed the point for `local`: nobody else gets it, not even
    // by claiming.
    for claim in [false, true] {
        assert_eq!(
            store.insert_building(&north, &theirs, claim).await.unwrap(),
            BuildingInsert::AnotherAccounts
        );
    }
    assert!(
        store.building(&north, "b-2").await.unwrap().is_none(),
        "nothing written"
    );
    assert_eq!(
        store
            .assign_congestion_point(&local.congestion_point, &north)
            .await
            .unwrap(),
        Assignment::AnotherAccounts("local".into())
    );
    // A free point is not north's until it is assigned to north.
    theirs.congestion_point = "ean.871685900012636544".into();
    assert_eq!(
        store.insert_building(&north, &theirs, false).await.unwrap(),
        BuildingInsert::NotAssigned
    );
    let assigned = store
        .assign_congestion_point(&theirs.congestion_point, &north)
        .await
        .unwrap();
    assert!(matches!(assigned, Assignment::Assigned(_)), "{assigned:?}");
    assert_eq!(
        store.insert_building(&north, &theirs, false).await.unwrap(),
        BuildingInsert::Inserted
    );
    let again = Building {
        id: "b-3".into(),
        ..local
    };
    assert_eq!(
        store
            .insert_building(&Owner::local(), &again, false)
            .await
            .unwrap(),
        BuildingInsert::Inserted,
        "the owner adds more buildings on its congestion point"
    );
    assert_eq!(store.congestion_point_claims().await.unwrap().len(), 2);
    store.close().await;
}

fn job(id: &str, building_id: &str) -> EvaluationJob {
    EvaluationJob {
        id: id.into(),
        building_id: building_id.into(),
        spec: heatflex::domain::jobs::JsonText::of(&serde_json::json!({"policies": ["rbc"]}))
            .unwrap(),
        state: JobState::Queued,
        progress: 0.0,
        error: None,
        results: None,
        attempts: 0,
    }
}

fn output() -> EvaluationOutput {
    EvaluationOutput {
        results: serde_json::json!({"ok": true}),
        report: "# report".into(),
        kpis_csv: "kpi".into(),
        days_csv: Some("day".into()),
        plots: vec![("day".into(), "svg".into(), b"<svg/>".to_vec())],
    }
}

#[tokio::test]
async fn an_evaluation_is_held_by_one_worker_and_taken_over_when_its_lease_expires() {
    let dir = tempfile::tempdir().unwrap();
    let (store, b) = store_with_building(&dir).await;
    let me = Owner::local();
    assert!(
        store
            .insert_evaluation(&me, &job("e-1", &b), 10)
            .await
            .unwrap()
    );
    assert!(
        store
            .insert_evaluation(&me, &job("e-2", &b), 10)
            .await
            .unwrap()
    );
    let (a, w) = (lease(400), lease(60_000));

    let first = store.claim_evaluation(&a, 3).await.unwrap().unwrap();
    assert_eq!(
        (first.id.as_str(), first.state, first.attempts),
        ("e-1", JobState::Running, 1)
    );
    let second = store.claim_evaluation(&w, 3).await.unwrap().unwrap();
    assert_eq!(second.id, "e-2", "a held job is not taken twice");
    assert!(store.claim_evaluation(&w, 3).await.unwrap().is_none());
    assert!(store.renew_evaluation("e-1", &a, 0.3).await.unwrap());
    assert!(
        !store.renew_evaluation("e-1", &w, 0.3).await.unwrap(),
        "not w's job"
    );

    // Worker a dies: once its lease has expired, w takes the job over.
    tokio::time::sleep(Duration::from_millis(600)).await;
    let taken = store.claim_evaluation(&w, 3).await.unwrap().unwrap();
    assert_eq!((taken.id.as_str(), taken.attempts), ("e-1", 2));
    assert!((taken.progress - 0.3).abs() < 1e-9, "progress survives");
    assert!(
        !store.renew_evaluation("e-1", &a, 0.5).await.unwrap(),
        "a lost it"
    );
    assert!(!store.finish_evaluation("e-1", &a, &output()).await.unwrap());
    assert!(store.finish_evaluation("e-1", &w, &output()).await.unwrap());
    let done = store.evaluation(&me, "e-1").await.unwrap().unwrap();
    assert_eq!((done.state, done.progress), (JobState::Done, 1.0));
    assert_eq!(
        store
            .evaluation_plot(&me, "e-1", "day", "svg")
            .await
            .unwrap(),
        Some(b"<svg/>".to_vec())
    );

    // Cancelling: a running job is cancelled and its worker's lease is void; an ended job is not
    // cancelled again; another owner's job does not exist for them.
    let other = Owner::parse("someone-else").unwrap();
    assert_eq!(store.cancel_evaluation(&other, "e-2").await.unwrap(), None);
    assert!(store.evaluation(&other, "e-2").await.unwrap().is_none());
    assert_eq!(
        store.cancel_evaluation(&me, "e-2").await.unwrap(),
        Some(true)
    );
    assert!(!store.renew_evaluation("e-2", &w, 0.9).await.unwrap());
    assert_eq!(
        store.cancel_evaluation(&me, "e-1").await.unwrap(),
        Some(false)
    );
}

#[tokio::test]
async fn a_job_whose_workers_keep_dying_is_failed_after_its_attempts() {
    let dir = tempfile::tempdir().unwrap();
    let (store, b) = store_with_building(&dir).await;
    let me = Owner::local();
    assert!(
        store
            .insert_evaluation(&me, &job("e-1", &b), 10)
            .await
            .unwrap()
    );
    for attempt in 1..=2 {
        let taken = store
            .claim_evaluation(&lease(50), 2)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(taken.attempts, attempt);
        tokio::time::sleep(Duration::from_millis(120)).await;
    }
    assert!(
        store
            .claim_evaluation(&lease(50), 2)
            .await
            .unwrap()
            .is_none()
    );
    let failed = store.evaluation(&me, "e-1").await.unwrap().unwrap();
    assert_eq!(failed.state, JobState::Failed);
    assert!(failed.error.unwrap().contains("interrupted 2 times"));
}

fn message(peer: &str, n: u32) -> NewUftpMessage {
    NewUftpMessage {
        peer_domain: peer.into(),
        peer_role: "DSO".into(),
        message_type: "FlexOffer".into(),
        message_id: format!("00000000-0000-4000-8000-{n:012}"),
        conversation_id: format!("c-{n}"),
        xml: format!("<FlexOffer n=\"{n}\"/>"),
        ..Default::default()
    }
}

#[tokio::test]
async fn the_outbox_is_held_per_peer_and_leaves_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let (store, _) = store_with_building(&dir).await;
    let x1 = store
        .enqueue_outbound(&message("x.example", 1))
        .await
        .unwrap()
        .expect("queued");
    let x2 = store
        .enqueue_outbound(&message("x.example", 2))
        .await
        .unwrap()
        .expect("queued");
    let y1 = store
        .enqueue_outbound(&message("y.example", 3))
        .await
        .unwrap()
        .expect("queued");
    assert_eq!(
        store
            .enqueue_outbound(&message("x.example", 2))
            .await
            .unwrap(),
        None,
        "a MessageID is queued once per peer"
    );
    assert_eq!(store.outbox_depth().await.unwrap(), 3);
    let (a, w) = (lease(400), lease(60_000));
    let seqs = |heads: Vec<heatflex::domain::uftp_log::UftpMessage>| {
        heads.into_iter().map(|m| m.seq).collect::<Vec<_>>()
    };

    assert_eq!(seqs(store.claim_outbox(&a).await.unwrap()), [x1, y1]);
    assert!(
        store.claim_outbox(&w).await.unwrap().is_empty(),
        "a holds both peers"
    );
    store.delivered(x1).await.unwrap();
    store.delivered(y1).await.unwrap();
    assert_eq!(
        seqs(store.claim_outbox(&a).await.unwrap()),
        [x2],
        "x's next, y released"
    );
    let z1 = store
        .enqueue_outbound(&message("z.example", 4))
        .await
        .unwrap()
        .expect("queued");
    assert_eq!(
        seqs(store.claim_outbox(&w).await.unwrap()),
        [z1],
        "a peer nobody holds"
    );

    // a dies holding x: after its lease w delivers x's message, once.
    tokio::time::sleep(Duration::from_millis(600)).await;
    assert_eq!(seqs(store.claim_outbox(&w).await.unwrap()), [x2, z1]);
    store.delivered(x2).await.unwrap();
    store.delivered(z1).await.unwrap();
    assert!(store.claim_outbox(&w).await.unwrap().is_empty());
    assert!(store.claim_outbox(&a).await.unwrap().is_empty());
}

/// Measurements with and without the heat pump's power, in turns, the first one without: each
/// is stored with what it had (on PostgreSQL a NULL bound first once fixed the statement's
/// parameter type and refused every later power, see `upsert_measurement`).
#[tokio::test]
async fn measurements_with_and_without_a_power_are_stored_in_any_order() {
    let dir = tempfile::tempdir().unwrap();
    let (store, building) = store_with_building(&dir).await;
    let owner = Owner::local();
    let start = chrono::DateTime::parse_from_rfc3339("2024-01-10T06:00:00Z")
        .unwrap()
        .to_utc();
    let now = start + chrono::Duration::days(1);
    let powers = [
        None,
        Some(1234.5),
        None,
        Some(0.25),
        Some(9155.992581079508),
        None,
    ];
    for (i, power_w) in powers.iter().enumerate() {
        let reading = Reading {
            measured_at: start + chrono::Duration::minutes(i as i64),
            indoor_c: 20.5,
            tank_c: 38.0,
            power_w: *power_w,
        };
        let m = Measurement::new(
            format!("m-{i}"),
            building.clone(),
            reading,
            now,
            now.to_rfc3339(),
        )
        .unwrap();
        assert_eq!(
            store.upsert_measurement(&owner, &m).await.unwrap(),
            (format!("m-{i}"), true)
        );
    }
    // The first instant again, with a power: it replaces the sample and keeps its id.
    let again = Measurement::new(
        "m-again".into(),
        building.clone(),
        Reading {
            measured_at: start,
            indoor_c: 21.0,
            tank_c: 39.0,
            power_w: Some(800.0),
        },
        now,
        now.to_rfc3339(),
    )
    .unwrap();
    assert_eq!(
        store.upsert_measurement(&owner, &again).await.unwrap(),
        ("m-0".to_owned(), false)
    );
    let latest = async |before| {
        store
            .latest_measurements(&owner, &[building.as_str(), "no-samples"], before)
            .await
            .unwrap()
    };
    let first = latest(start + chrono::Duration::seconds(30))
        .await
        .remove(&building)
        .unwrap();
    assert_eq!(
        (first.id.as_str(), first.power_w, first.tank_c),
        ("m-0", Some(800.0), 39.0)
    );
    let replaced = Measurement {
        power_w: None,
        ..again
    };
    assert!(!store.upsert_measurement(&owner, &replaced).await.unwrap().1);
    for (i, power_w) in powers.iter().enumerate() {
        let before = start + chrono::Duration::minutes(i as i64) + chrono::Duration::seconds(30);
        let mut found = latest(before).await;
        assert_eq!(found.len(), 1, "a building without samples has none");
        let latest = found.remove(&building).unwrap();
        assert_eq!(
            (latest.id.as_str(), latest.power_w),
            (format!("m-{i}").as_str(), *power_w)
        );
    }
}

#[tokio::test]
async fn jobs_are_capped_per_account_and_claimed_round_robin_by_account() {
    let dir = tempfile::tempdir().unwrap();
    let (store, b) = store_with_building(&dir).await;
    let me = Owner::local();
    let north = Owner::parse("north").unwrap();
    let theirs = Building {
        id: "b-north".into(),
        congestion_point: "ean.871685900012636544".into(),
        ..store.building(&me, &b).await.unwrap().unwrap()
    };
    assert_eq!(
        store.insert_building(&north, &theirs, true).await.unwrap(),
        BuildingInsert::Inserted
    );
    // One account queues three jobs (its cap), then another account one.
    for id in ["a-1", "a-2", "a-3"] {
        assert!(store.insert_evaluation(&me, &job(id, &b), 3).await.unwrap());
    }
    assert!(
        !store
            .insert_evaluation(&me, &job("a-4", &b), 3)
            .await
            .unwrap(),
        "the fourth is over the cap"
    );
    assert!(
        store.evaluation(&me, "a-4").await.unwrap().is_none(),
        "nothing written"
    );
    assert!(
        store
            .insert_evaluation(&north, &job("n-1", "b-north"), 3)
            .await
            .unwrap(),
        "another account has its own cap"
    );
    // The late account's job does not wait behind the first account's queue.
    let w = lease(60_000);
    let mut order = Vec::new();
    while let Some(j) = store.claim_evaluation(&w, 3).await.unwrap() {
        order.push(j.id);
    }
    assert_eq!(order, ["a-1", "n-1", "a-2", "a-3"]);
}

/// Leases and due times are written and compared on the service's clock, not the system's: two
/// handles on one database whose clocks read 10 minutes apart see a 5-minute lease of the first
/// as current and as expired, whatever the system time; a queued message is due at the clock's now.
#[tokio::test]
async fn leases_and_due_times_run_on_the_service_clock() {
    use chrono::{TimeZone, Utc};
    let dir = tempfile::tempdir().unwrap();
    let (store, b) = store_with_building(&dir).await;
    let evening = Utc.with_ymd_and_hms(2024, 1, 14, 22, 0, 0).unwrap();
    let clock_at = |t| heatflex::domain::Clock::anchored(Utc::now(), t, 1.0);
    let now = store.clone().on_clock(clock_at(evening));
    let later = store
        .clone()
        .on_clock(clock_at(evening + chrono::Duration::minutes(10)));
    let (a, w) = (lease(300_000), lease(300_000));

    let me = Owner::local();
    assert!(
        now.insert_evaluation(&me, &job("e-1", &b), 10)
            .await
            .unwrap()
    );
    assert_eq!(
        now.claim_evaluation(&a, 3).await.unwrap().unwrap().id,
        "e-1"
    );
    assert!(
        now.claim_evaluation(&w, 3).await.unwrap().is_none(),
        "held for 5 min of the clock"
    );
    let taken = later.claim_evaluation(&w, 3).await.unwrap().unwrap();
    assert_eq!(
        (taken.id.as_str(), taken.attempts),
        ("e-1", 2),
        "expired 10 min on"
    );

    let x1 = now
        .enqueue_outbound(&message("x.example", 1))
        .await
        .unwrap()
        .expect("queued");
    let heads = now.claim_outbox(&a).await.unwrap();
    assert_eq!(heads.len(), 1);
    let due = chrono::DateTime::parse_from_rfc3339(heads[0].next_attempt_at.as_deref().unwrap())
        .unwrap()
        .with_timezone(&Utc);
    assert!(
        (due - evening).num_seconds().abs() < 60,
        "due at the clock's now ({evening}), not the system's: {due}"
    );
    assert!(now.claim_outbox(&w).await.unwrap().is_empty(), "a holds x");
    assert_eq!(
        later.claim_outbox(&w).await.unwrap()[0].seq,
        x1,
        "a's lease ran out"
    );

    let received = message("y.example", 2);
    now.insert_inbound(&received, &a)
        .await
        .unwrap()
        .expect("logged");
    assert!(
        now.claim_inbound(&w).await.unwrap().is_empty(),
        "a processes it"
    );
    assert_eq!(
        later.claim_inbound(&w).await.unwrap().len(),
        1,
        "taken over"
    );
}

/// Day starts of many buildings are written in one call and read in one: each building gets its
/// own, newest day first, within the asked range; a key written twice is kept once (the first
/// writer's), a building's states more than a week older than its newest are pruned, and a
/// point's hundreds go in one call (several statements).
#[tokio::test]
async fn day_starts_of_many_buildings_are_written_and_read_together() {
    use heatflex::store::{DayStates, StoredDayState};
    let dir = tempfile::tempdir().unwrap();
    let (store, b1) = store_with_building(&dir).await;
    let (me, other) = (Owner::local(), Owner::parse("north").unwrap());
    let day_s = 86_400;
    let state = |building: &str, day: i64, byte: u8| StoredDayState {
        key_digest: format!("{building}/{day}"),
        house_digest: "house".into(),
        building_id: building.into(),
        day_start_s: day * day_s,
        local_date: chrono::NaiveDate::from_ymd_opt(2024, 1, 1 + day as u32).unwrap(),
        measurement_id: None,
        state: vec![byte; 3],
    };
    let mut mine: Vec<_> = (0..10).map(|d| state(&b1, d, 1)).collect();
    mine.extend([state("b-2", 8, 1), state("b-2", 9, 1)]);
    store.put_day_states(&me, &mine).await.unwrap();
    store
        .put_day_states(&other, &[state(&b1, 9, 7)])
        .await
        .unwrap();
    // The same keys again with other bytes: the first writer's stay.
    store
        .put_day_states(&me, &[state(&b1, 9, 2), state("b-2", 9, 2)])
        .await
        .unwrap();
    store.put_day_states(&me, &[]).await.unwrap();

    let found = store
        .day_states_of(&me, &[b1.as_str(), "b-2", "b-none"], (0, 9 * day_s))
        .await
        .unwrap();
    assert_eq!(found.len(), 2, "a building without states is left out");
    let days = |b: &str| -> Vec<i64> { found[b].iter().map(|s| s.day_start_s / day_s).collect() };
    assert_eq!(days(&b1), [9, 8, 7, 6, 5, 4, 3, 2], "days 0 and 1 pruned");
    assert_eq!(days("b-2"), [9, 8]);
    assert!(found[&b1][0].state == [1; 3] && found["b-2"][0].state == [1; 3]);
    let range = store
        .day_states_of(&me, &[b1.as_str()], (7 * day_s, 8 * day_s))
        .await
        .unwrap();
    assert_eq!(range[&b1].len(), 2);
    let theirs = store
        .day_states_of(&other, &[b1.as_str(), "b-2"], (0, 9 * day_s))
        .await
        .unwrap();
    assert_eq!(theirs[&b1].len(), 1);
    assert_eq!(theirs[&b1][0].state, [7; 3], "another account's own");

    let many: Vec<String> = (0..250).map(|k| format!("many-{k}")).collect();
    let states: Vec<_> = many.iter().map(|b| state(b, 3, 5)).collect();
    store.put_day_states(&me, &states).await.unwrap();
    let ids: Vec<&str> = many.iter().map(String::as_str).collect();
    let found = store
        .day_states_of(&me, &ids, (0, 9 * day_s))
        .await
        .unwrap();
    assert_eq!(found.len(), 250);
    assert!(found.values().all(|s| s.len() == 1 && s[0].state == [5; 3]));
}

/// A portfolio of one shard from its queueing to its shard's end, under one worker's lease.
async fn one_shard_portfolio(store: &Store, building: &str, id: &str, lease: &Lease) {
    assert!(
        store
            .insert_evaluation(&Owner::local(), &job(id, building), 10)
            .await
            .unwrap()
    );
    assert_eq!(
        store.claim_evaluation(lease, 3).await.unwrap().unwrap().id,
        id
    );
    assert!(store.split_evaluation(id, lease, &[(0, 1)]).await.unwrap());
    let shard = store
        .claim_evaluation_shard(lease, Some(id), 3)
        .await
        .unwrap()
        .unwrap();
    let ended = store.end_evaluation_shard(id, shard.shard, lease, Ok("[]"));
    assert!(ended.await.unwrap());
}

/// What a replica's workers hear of a portfolio's life. Once it listens, the watch hands over one
/// notice of each kind, so the workers look for what was sent before (a replica just started).
/// Then, on PostgreSQL: a queued job, a split portfolio (its shards are work for every replica's
/// idle workers) and an ended shard each send a notice, and a finished job none. On SQLite the
/// watch returns at once.
#[tokio::test]
async fn the_work_watch_hears_a_queued_job_a_split_portfolio_and_an_ended_shard() {
    use heatflex::domain::jobs::WorkNotice::{Queued, ShardEnded};
    let dir = tempfile::tempdir().unwrap();
    let (store, b) = store_with_building(&dir).await;
    let heard = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let noted = std::sync::Arc::clone(&heard);
    let note = move |n| noted.lock().unwrap().push(n);
    let until_heard = |count: usize| {
        let heard = std::sync::Arc::clone(&heard);
        async move {
            while heard.lock().unwrap().len() < count {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    };
    let worker = lease(60_000);
    let steps = async {
        until_heard(2).await;
        one_shard_portfolio(&store, &b, "p-1", &worker).await;
        until_heard(5).await;
        assert!(
            store
                .finish_evaluation("p-1", &worker, &output())
                .await
                .unwrap()
        );
        // A second portfolio's notices tell whether the finish sent one.
        one_shard_portfolio(&store, &b, "p-2", &worker).await;
        until_heard(8).await;
    };
    let watched = tokio::time::timeout(Duration::from_secs(30), async {
        tokio::select! {
            ended = store.watch_work(&note) => Some(ended.is_ok()),
            () = steps => None,
        }
    })
    .await
    .unwrap_or_else(|_| {
        let heard = heard.lock().unwrap();
        panic!("the watch ends (SQLite) or hands over every notice; it handed over {heard:?}")
    });
    let heard = heard.lock().unwrap().clone();
    if store.backend() == heatflex::store::Backend::Postgres {
        assert_eq!(
            watched, None,
            "the watch goes on while its connection holds"
        );
        assert_eq!(
            heard,
            [
                Queued, ShardEnded, Queued, Queued, ShardEnded, Queued, Queued, ShardEnded
            ],
            "once listening; each portfolio queued, split and its shard ended"
        );
    } else {
        assert_eq!(watched, Some(true));
        assert!(heard.is_empty());
    }
}
