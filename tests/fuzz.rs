//! Property-based fuzzing (proptest, stable Rust) of what reads untrusted bytes: the UFTP
//! envelope and message parsers, the signature check, and the JSON body and query extractors.
//! Inputs are arbitrary bytes and structured mutations of valid messages (bytes inserted,
//! deleted, flipped, spliced between samples). The property: every input is answered with a
//! value or an error, never a panic; an intact signed message still opens, a mutated one never
//! opens as something else. `PROPTEST_CASES` sets the count (256 by default here; the long form,
//! `scripts/fuzz.sh`, runs 100,000 per target and prints the rate).

use axum::extract::{FromRequest, FromRequestParts};
use heatflex::api::wire::{NewBuilding, NewFlexRequest, Pagination};
use heatflex::domain::Role;
use heatflex::domain::keys::PrivateKey;
use heatflex::http::extract::{ValidJson, ValidQuery};
use heatflex::uftp::messages::{envelope_xml, parse_envelope, parse_message};
use proptest::prelude::*;

const FLEX_REQUEST: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<FlexRequest Version="3.1.0" SenderDomain="dso.heatflex.test" RecipientDomain="agr.heatflex.test" TimeStamp="2027-01-14T12:00:00+01:00" MessageID="6f1c0a9e-0000-4000-8000-000000000001" ConversationID="6f1c0a9e-0000-4000-8000-000000000002" ISP-Duration="PT15M" TimeZone="Europe/Stockholm" Period="2027-01-15" CongestionPoint="ean.871685900012636543" Revision="1" ExpirationDateTime="2027-01-15T00:00:00+01:00">
  <ISP Disposition="Available" MinPower="-10000" MaxPower="10000" Start="1" Duration="68"/>
  <ISP Disposition="Requested" MinPower="-3000" MaxPower="-500" Start="69" Duration="16"/>
  <ISP Disposition="Available" MinPower="-10000" MaxPower="10000" Start="85" Duration="12"/>
</FlexRequest>
"#;

const FLEX_ORDER: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<FlexOrder Version="3.1.0" SenderDomain="dso.heatflex.test" RecipientDomain="agr.heatflex.test" TimeStamp="2027-01-14T12:00:00+01:00" MessageID="6f1c0a9e-0000-4000-8000-000000000003" ConversationID="6f1c0a9e-0000-4000-8000-000000000002" ISP-Duration="PT15M" TimeZone="Europe/Stockholm" Period="2027-01-15" CongestionPoint="ean.871685900012636543" FlexOfferMessageID="6f1c0a9e-0000-4000-8000-000000000004" OptionReference="option-1" Price="1.25" Currency="SEK" OrderReference="o-1" ActivationFactor="1.0">
  <ISP Power="-1500" Start="69" Duration="16"/>
</FlexOrder>
"#;

const TEST_MESSAGE: &str = r#"<TestMessage Version="3.1.0" SenderDomain="dso.heatflex.test" RecipientDomain="agr.heatflex.test" TimeStamp="2027-01-14T12:00:00Z" MessageID="6f1c0a9e-0000-4000-8000-000000000005" ConversationID="6f1c0a9e-0000-4000-8000-000000000006"/>"#;

const BUILDING: &str = r#"{"name": "Villa Ek", "congestion_point": "ean.871685900012636543", "time_zone": "Europe/Stockholm", "bidding_zone": "SE3", "parameters": {"tank_volume_m3": 0.75}, "comfort_min_c": 20.0, "comfort_max_c": 22.0}"#;

const FLEX_REQUEST_JSON: &str = r#"{"message_id": "6f1c0a9e-0000-4000-8000-000000000001", "conversation_id": "6f1c0a9e-0000-4000-8000-000000000002", "period": "2027-01-15", "isp_duration": "PT15M", "time_zone": "Europe/Stockholm", "congestion_point": "ean.871685900012636543", "revision": 1, "expiration_date_time": "2027-01-15T00:00:00+01:00", "isps": [{"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16}]}"#;

fn inner_samples() -> Vec<&'static str> {
    vec![FLEX_REQUEST, FLEX_ORDER, TEST_MESSAGE]
}

/// One change to a byte string.
#[derive(Debug, Clone)]
enum Mutation {
    Insert(usize, Vec<u8>),
    Delete(usize, usize),
    Flip(usize, u8),
    /// Replace a range with a range of another sample (keeps the input XML-like).
    Splice(usize, usize, usize, usize),
    Duplicate(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), prop::collection::vec(any::<u8>(), 1..8))
            .prop_map(|(at, b)| Mutation::Insert(at, b)),
        (any::<usize>(), 1usize..32).prop_map(|(at, n)| Mutation::Delete(at, n)),
        (any::<usize>(), any::<u8>()).prop_map(|(at, bit)| Mutation::Flip(at, bit)),
        (any::<usize>(), 0usize..64, any::<usize>(), 0usize..64)
            .prop_map(|(a, n, b, m)| Mutation::Splice(a, n, b, m)),
        (any::<usize>(), 1usize..64).prop_map(|(at, n)| Mutation::Duplicate(at, n)),
    ]
}

fn mutate(sample: &[u8], donor: &[u8], mutations: &[Mutation]) -> Vec<u8> {
    let mut bytes = sample.to_vec();
    for m in mutations {
        let len = bytes.len().max(1);
        match m {
            Mutation::Insert(at, b) => {
                let at = at % (bytes.len() + 1);
                bytes.splice(at..at, b.iter().copied());
            }
            Mutation::Delete(at, n) => {
                let at = at % len;
                let end = (at + n).min(bytes.len());
                bytes.drain(at.min(end)..end);
            }
            Mutation::Flip(at, bit) => {
                if !bytes.is_empty() {
                    let at = at % bytes.len();
                    bytes[at] ^= 1 << (bit % 8);
                }
            }
            Mutation::Splice(a, n, b, m) => {
                let a = a % len;
                let end = (a + n).min(bytes.len());
                let b = b % donor.len().max(1);
                let donor_end = (b + m).min(donor.len());
                let piece = donor[b.min(donor_end)..donor_end].to_vec();
                bytes.splice(a.min(end)..end, piece);
            }
            Mutation::Duplicate(at, n) => {
                let at = at % len;
                let end = (at + n).min(bytes.len());
                let piece = bytes[at.min(end)..end].to_vec();
                bytes.splice(end..end, piece);
            }
        }
    }
    bytes
}

fn mutated(samples: Vec<String>) -> impl Strategy<Value = Vec<u8>> {
    let n = samples.len();
    (0..n, 0..n, prop::collection::vec(mutation(), 1..6))
        .prop_map(move |(s, d, ms)| mutate(samples[s].as_bytes(), samples[d].as_bytes(), &ms))
}

/// The DSO's key, one per run (a failure's input is kept by proptest; the key is not in it, so a
/// replay re-signs with a new key and keeps the structure of the failing mutation).
fn key() -> &'static PrivateKey {
    static KEY: std::sync::OnceLock<PrivateKey> = std::sync::OnceLock::new();
    KEY.get_or_init(PrivateKey::generate)
}

fn envelopes() -> Vec<String> {
    let key = key();
    inner_samples()
        .into_iter()
        .map(|inner| envelope_xml("dso.heatflex.test", Role::Dso, &key.seal(inner.as_bytes())))
        .collect()
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap()
}

async fn json_body<T: serde::de::DeserializeOwned>(bytes: Vec<u8>, content_type: &str) -> bool {
    let request = axum::http::Request::builder()
        .method("POST")
        .uri("/v1/x")
        .header("content-type", content_type)
        .body(axum::body::Body::from(bytes))
        .unwrap();
    ValidJson::<T>::from_request(request, &()).await.is_ok()
}

proptest! {
    #[test]
    fn the_envelope_parser_answers_any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let _ = parse_envelope(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn the_envelope_parser_answers_mutated_envelopes(bytes in mutated(envelopes())) {
        let _ = parse_envelope(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn the_message_parser_answers_any_bytes(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let _ = parse_message(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn the_message_parser_answers_mutated_messages(
        bytes in mutated(inner_samples().into_iter().map(String::from).collect())
    ) {
        let _ = parse_message(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn a_signature_opens_only_what_was_signed(bytes in mutated(envelopes())) {
        let public = key().public();
        let text = String::from_utf8_lossy(&bytes);
        if let Ok(envelope) = parse_envelope(&text)
            && let Ok(inner) = public.open(&envelope.body)
        {
            // Whatever opens is one of the signed payloads, byte for byte.
            prop_assert!(inner_samples().iter().any(|s| s.as_bytes() == inner.as_slice()));
        }
    }

    #[test]
    fn the_signature_check_answers_any_body(body in "\\PC{0,300}") {
        let _ = key().public().open(&body);
    }

    #[test]
    fn the_json_extractor_answers_any_bytes(
        bytes in prop::collection::vec(any::<u8>(), 0..1024),
        content_type in prop::sample::select(vec!["application/json", "application/json; charset=utf-8", "text/plain", ""]),
    ) {
        runtime().block_on(async {
            json_body::<NewFlexRequest>(bytes.clone(), content_type).await;
            json_body::<NewBuilding>(bytes, content_type).await;
        });
    }

    #[test]
    fn the_json_extractor_answers_mutated_bodies(
        bytes in mutated(vec![BUILDING.into(), FLEX_REQUEST_JSON.into()])
    ) {
        runtime().block_on(async {
            json_body::<NewFlexRequest>(bytes.clone(), "application/json").await;
            json_body::<NewBuilding>(bytes, "application/json").await;
        });
    }

    #[test]
    fn the_query_extractor_answers_any_query(query in "[ -~]{0,200}") {
        let uri = format!("/v1/buildings?{}", query.replace(['#', ' '], "%20"));
        if let Ok(request) = axum::http::Request::builder().uri(uri).body(()) {
            let (mut parts, ()) = request.into_parts();
            runtime().block_on(async {
                let _ = ValidQuery::<Pagination>::from_request_parts(&mut parts, &()).await;
            });
        }
    }
}

#[test]
fn intact_samples_parse_and_open() {
    let public = key().public();
    for (envelope, inner) in envelopes().iter().zip(inner_samples()) {
        let e = parse_envelope(envelope).unwrap();
        let opened = public.open(&e.body).unwrap();
        assert_eq!(opened, inner.as_bytes());
        assert!(parse_message(inner).is_ok(), "{inner}");
    }
    runtime().block_on(async {
        assert!(json_body::<NewBuilding>(BUILDING.into(), "application/json").await);
        assert!(json_body::<NewFlexRequest>(FLEX_REQUEST_JSON.into(), "application/json").await);
    });
}
