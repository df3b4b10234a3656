//! The use cases called directly, without HTTP: a real SQLite file, the embedded data and the
//! shipped policy folder. What both faces rely on: typed results, errors that name the field and
//! carry the UFTP rejection reason, an offer ordered at most once.

use std::sync::Arc;

use chrono::Duration;
use heatflex::controllers::Controllers;
use heatflex::domain::records::{
    Disposition, FlexOffer, FlexRequest, FlexRequestAnswer, FlexRequestIsp, FlexRequestResponse,
    Isp, OfferOption, PrognosisSource, Tradeoffs,
};
use heatflex::domain::{Owner, RejectionReason};
use heatflex::service::{
    NewBuilding, NewOrder, NewPrognosis, Ordered, ServiceError, ServiceSettings, Services,
};
use heatflex::store::{FlexRequestRecords, Store};
use heatflex_house::Dataset;

mod common;

async fn services(dir: &tempfile::TempDir) -> Services {
    let store = Store::open(&common::db::database(&dir.path().join("h.db")))
        .await
        .unwrap();
    let link_key = heatflex::store::Accounts::link_key(&store).await.unwrap();
    Services::new(
        Arc::new(store),
        Arc::new(Dataset::embedded().unwrap()),
        Arc::new(Controllers::discover(None).unwrap()),
        ServiceSettings {
            clock: common::test_clock(),
            ..ServiceSettings::default()
        },
        link_key,
    )
}

/// The account of a single-tenant installation.
fn me() -> Owner {
    Owner::local()
}

fn new_building() -> NewBuilding {
    NewBuilding {
        name: "Villa Ek".into(),
        congestion_point: "ean.871685900012636543".into(),
        time_zone: None,
        bidding_zone: None,
        parameters: [("tank_volume_m3".to_string(), 1.0)].into(),
        settings: Default::default(),
    }
}

#[tokio::test]
async fn a_building_is_registered_with_every_parameter_and_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let s = services(&dir).await;
    let b = s
        .register_building(&me(), true, new_building())
        .await
        .unwrap();
    assert_eq!(b.time_zone, "Europe/Stockholm");
    assert_eq!(b.parameters["tank_volume_m3"], 1.0);
    assert_eq!(b.parameters["transmission_w_per_k"], 113.0);
    assert_eq!(b.overrides.len(), 1);
    assert_eq!(s.building(&me(), &b.id, None).await.unwrap(), b);
    assert_eq!(b.house().unwrap().tank_volume_m3, 1.0);

    let bad = s
        .register_building(
            &me(),
            true,
            NewBuilding {
                parameters: [("tank_volume_m3".to_string(), 99.0)].into(),
                ..new_building()
            },
        )
        .await
        .unwrap_err();
    assert_eq!(bad.field(), Some("parameters.tank_volume_m3"));
    let bad = s
        .register_building(
            &me(),
            true,
            NewBuilding {
                congestion_point: "cp-1".into(),
                ..new_building()
            },
        )
        .await
        .unwrap_err();
    assert_eq!(bad.field(), Some("congestion_point"));
    let (items, total, _, _) = s.buildings(&me(), None, None).await.unwrap();
    assert_eq!(
        (items.len(), total),
        (1, 1),
        "refused registrations store nothing"
    );
}

#[tokio::test]
async fn an_aggregator_prognosis_must_cover_the_day() {
    let dir = tempfile::tempdir().unwrap();
    let s = services(&dir).await;
    let b = s
        .register_building(&me(), true, new_building())
        .await
        .unwrap();
    let day = |isps: Vec<Isp>| NewPrognosis {
        period: "2024-01-15".parse().unwrap(),
        isp_duration: "PT60M".into(),
        policy: None,
        isps: Some(isps),
    };
    let whole = vec![Isp {
        start: 1,
        duration: 24,
        power: 1500,
    }];
    let p = s.make_prognosis(&me(), &b.id, day(whole)).await.unwrap();
    assert_eq!(p.source, PrognosisSource::Aggregator);
    assert_eq!(p.isps.len(), 24);
    assert_eq!(s.prognosis(&me(), &p.id, None).await.unwrap(), p);
    let short = vec![Isp {
        start: 1,
        duration: 23,
        power: 1500,
    }];
    let e = s
        .make_prognosis(&me(), &b.id, day(short))
        .await
        .unwrap_err();
    assert_eq!(e.field(), Some("isps"));
    let e = s
        .make_prognosis(&me(), "no-such-building", day(vec![]))
        .await
        .unwrap_err();
    assert!(matches!(e, ServiceError::NotFound { .. }), "{e}");
}

fn request(building_id: &str) -> FlexRequest {
    FlexRequest {
        message_id: uuid::Uuid::new_v4().to_string(),
        conversation_id: uuid::Uuid::new_v4().to_string(),
        sender_domain: Some("dso.example".into()),
        period: "2024-01-15".parse().unwrap(),
        isp_duration: "PT15M".into(),
        time_zone: "Europe/Stockholm".into(),
        congestion_point: "ean.871685900012636543".into(),
        revision: 1,
        expiration_date_time: (common::test_clock().now() + Duration::hours(1)).fixed_offset(),
        isps: vec![FlexRequestIsp {
            disposition: Disposition::Requested,
            min_power: -2000,
            max_power: 0,
            start: 69,
            duration: 4,
        }],
        building_id: Some(building_id.into()),
        d_prognosis_id: None,
        policies: None,
    }
}

#[tokio::test]
async fn flex_request_checks_name_the_field_and_the_uftp_reason() {
    let dir = tempfile::tempdir().unwrap();
    let s = services(&dir).await;
    let b = s
        .register_building(&me(), true, new_building())
        .await
        .unwrap();
    let expired = FlexRequest {
        expiration_date_time: (common::test_clock().now() - Duration::minutes(1)).fixed_offset(),
        ..request(&b.id)
    };
    let e = s.answer_flex_request(&me(), expired).await.err().unwrap();
    assert_eq!(e.field(), Some("expiration_date_time"));
    assert_eq!(
        e.rejection_reason(),
        RejectionReason::ReferenceMessageExpired
    );
    let mut outside = request(&b.id);
    outside.isps[0].start = 97;
    let e = s.answer_flex_request(&me(), outside).await.err().unwrap();
    assert_eq!(e.field(), Some("isps[0].start"));
    assert_eq!(e.rejection_reason(), RejectionReason::IspsOutOfBounds);
    let e = s
        .answer_flex_request(
            &me(),
            FlexRequest {
                message_id: "not-a-uuid".into(),
                ..request(&b.id)
            },
        )
        .await
        .err()
        .unwrap();
    assert_eq!(e.field(), Some("message_id"));
}

/// Services on a fresh database with one building and an offer for it ([`stored_offer`]).
async fn services_with_an_offer(dir: &tempfile::TempDir) -> (Services, FlexOffer) {
    let s = services(dir).await;
    let b = s
        .register_building(&me(), true, new_building())
        .await
        .unwrap();
    let offer = stored_offer(&s, &b.id).await;
    (s, offer)
}

/// An offer stored as the FlexRequest use case stores it, with one option.
async fn stored_offer(s: &Services, building_id: &str) -> FlexOffer {
    let r = request(building_id);
    let offer = FlexOffer {
        id: uuid::Uuid::new_v4().to_string(),
        flex_request_id: "req-1".into(),
        flex_request_message_id: r.message_id.clone(),
        d_prognosis_id: "none".into(),
        building_id: building_id.into(),
        buildings: vec![building_id.into()],
        congestion_point: r.congestion_point.clone(),
        period: r.period,
        isp_duration: r.isp_duration.clone(),
        time_zone: r.time_zone.clone(),
        expiration_date_time: r.expiration_date_time,
        currency: "SEK".into(),
        signals: None,
        twin_start: None,
        options: vec![OfferOption {
            option_reference: "option-1".into(),
            policy: "economy-flex".into(),
            price: 0.5,
            min_activation_factor: 0.5,
            isps: vec![Isp {
                start: 69,
                duration: 1,
                power: -1001,
            }],
            tradeoffs: Tradeoffs {
                delta_mean_indoor_k: -0.1,
                delta_avg_setpoint_deviation_k: -0.1,
                delta_avg_abs_setpoint_deviation_k: 0.1,
                min_indoor_c: 20.5,
                baseline_min_indoor_c: 20.6,
                delta_discomfort_kh: 0.0,
                delta_energy_window_kwh: -0.25,
                delta_energy_horizon_kwh: 0.0,
                delta_cost_sek: 0.5,
                delta_co2_kg: 0.0,
                requested_isps: 1,
                delivered_isps: 1,
                delivered_share: 1.0,
                horizon_hours: 30.0,
                ..Tradeoffs::default()
            },
            band_share: Some(1.0),
            preheat_hours: 0.0,
            price_components: Default::default(),
            parts: Vec::new(),
            profile: None,
            after_period: None,
            shaping: Default::default(),
            shaped_isps: Vec::new(),
            dispatch: Vec::new(),
        }],
    };
    // The prognosis the offer refers to must exist (foreign key): an aggregator's own.
    let p = s
        .make_prognosis(
            &me(),
            building_id,
            NewPrognosis {
                period: r.period,
                isp_duration: "PT15M".into(),
                policy: None,
                isps: Some(vec![Isp {
                    start: 1,
                    duration: 96,
                    power: 1000,
                }]),
            },
        )
        .await
        .unwrap();
    let offer = FlexOffer {
        d_prognosis_id: p.id,
        ..offer
    };
    let answer = FlexRequestAnswer {
        id: offer.flex_request_id.clone(),
        response: FlexRequestResponse {
            result: "Accepted".into(),
            rejection_reason: None,
            flex_request_message_id: r.message_id.clone(),
        },
        d_prognosis_id: Some(offer.d_prognosis_id.clone()),
        offer: Some(offer.clone()),
        no_offer_reason: None,
    };
    s.db.insert_flex_request(
        &me(),
        &FlexRequestRecords {
            sender: "dso.example".into(),
            building_id: building_id.into(),
            request: r,
            answer,
            new_prognoses: Vec::new(),
        },
    )
    .await
    .unwrap();
    offer
}

#[tokio::test]
async fn a_requests_offer_is_stored_once_and_read_back_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let (s, offer) = services_with_an_offer(&dir).await;
    let stored = s.flex_request(&me(), &offer.flex_request_id).await.unwrap();
    assert_eq!(stored.answer.offer.as_ref(), Some(&offer), "put back");
    assert_eq!(s.offer(&me(), &offer.id, None).await.unwrap(), offer);
    // The request's row holds the answer without it: a point's offer (every building's part)
    // is written once, not twice.
    let pool = common::raw_pool(&common::db::database(&dir.path().join("h.db"))).await;
    let answer: String = sqlx::query_scalar("SELECT answer FROM flex_requests WHERE id = $1")
        .bind(&offer.flex_request_id)
        .fetch_one(&pool)
        .await
        .unwrap();
    let answer: serde_json::Value = serde_json::from_str(&answer).unwrap();
    assert!(answer["offer"].is_null(), "{answer}");
    assert_eq!(answer["response"]["result"], "Accepted");
    // Another account's request of that id is not this one's, nor is its offer.
    let other = Owner::parse("other").unwrap();
    assert!(
        s.flex_request(&other, &offer.flex_request_id)
            .await
            .is_err()
    );
}

#[tokio::test]
async fn an_offer_is_ordered_once_at_the_scaled_price_and_power() {
    let dir = tempfile::tempdir().unwrap();
    let (s, offer) = services_with_an_offer(&dir).await;
    let order = |factor: f64| NewOrder {
        flex_offer_id: offer.id.clone(),
        option_reference: "option-1".into(),
        order_reference: "order-1".into(),
        activation_factor: Some(factor),
    };
    let e = s.place_order(&me(), order(0.25)).await.unwrap_err();
    assert_eq!(e.field(), Some("activation_factor"));
    let Ordered::New(placed) = s.place_order(&me(), order(0.5)).await.unwrap() else {
        panic!("a first order is new");
    };
    assert_eq!(placed.price, 0.25);
    assert_eq!(placed.isps[0].power, -501);
    assert_eq!(s.order(&me(), &placed.id).await.unwrap(), placed);
    // The same order again is a replay of the stored one; a different one is refused.
    let Ordered::Replay(replayed) = s.place_order(&me(), order(0.5)).await.unwrap() else {
        panic!("the same order again is a replay");
    };
    assert_eq!(replayed, placed);
    let again = s.place_order(&me(), order(1.0)).await.unwrap_err();
    assert_eq!(again.rejection_reason(), RejectionReason::AlreadySubmitted);
    let other_reference = NewOrder {
        order_reference: "order-2".into(),
        ..order(0.5)
    };
    let again = s.place_order(&me(), other_reference).await.unwrap_err();
    assert_eq!(again.rejection_reason(), RejectionReason::AlreadySubmitted);
    let unknown = s
        .place_order(
            &me(),
            NewOrder {
                flex_offer_id: "nothing".into(),
                ..order(1.0)
            },
        )
        .await
        .unwrap_err();
    assert_eq!(unknown.field(), Some("flex_offer_id"));
    assert_eq!(
        unknown.rejection_reason(),
        RejectionReason::UnknownReference
    );
}

#[tokio::test]
async fn another_owner_sees_none_of_the_records() {
    let dir = tempfile::tempdir().unwrap();
    let (s, offer) = services_with_an_offer(&dir).await;
    let other = Owner::parse("another-aggregator").unwrap();
    let placed = s
        .place_order(
            &me(),
            NewOrder {
                flex_offer_id: offer.id.clone(),
                option_reference: "option-1".into(),
                order_reference: "order-1".into(),
                activation_factor: None,
            },
        )
        .await
        .unwrap()
        .order();
    let not_found = |e: ServiceError| matches!(e, ServiceError::NotFound { .. });
    assert!(not_found(
        s.building(&other, &offer.building_id, None)
            .await
            .unwrap_err()
    ));
    assert!(not_found(
        s.prognosis(&other, &offer.d_prognosis_id, None)
            .await
            .unwrap_err()
    ));
    assert!(not_found(
        s.offer(&other, &offer.id, None).await.unwrap_err()
    ));
    assert!(not_found(s.order(&other, &placed.id).await.unwrap_err()));
    assert!(not_found(
        s.flex_request(&other, &offer.flex_request_id)
            .await
            .unwrap_err()
    ));
    let (items, total, _, _) = s.buildings(&other, None, None).await.unwrap();
    assert_eq!((items.len(), total), (0, 0));
    let mut for_other = request(&offer.building_id);
    for_other.message_id = uuid::Uuid::new_v4().to_string();
    let e = s
        .answer_flex_request(&other, for_other)
        .await
        .err()
        .unwrap();
    assert!(not_found(e), "a request for another owner's building");
    // The owner's own view is unchanged.
    assert_eq!(s.buildings(&me(), None, None).await.unwrap().1, 1);
}
