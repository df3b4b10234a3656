//! `GET /metrics`, scraped over loopback as Prometheus would: it needs a token with the `metrics`
//! scope, its text parses with the Prometheus client library's own parser, and after a
//! FlexRequest it counts that request per route, its outcome, the twin runs behind it, the warm
//! start cache, the options kept for a repeated request and the database gauges.

mod common;

use std::io::Write;
use std::process::{Command, Stdio};

use common::{
    CP, client_with_token, flex_request_for, shipped_policies, spawn_app, token, venv_python,
};
use heatflex::service::ServiceSettings;
use reqwest::StatusCode;
use serde_json::{Value, json};

/// The value of the sample `name{labels}` in a scrape (labels as written, in order), if any.
fn sample(text: &str, series: &str) -> Option<f64> {
    text.lines().find_map(|l| {
        l.strip_prefix(series)?
            .strip_prefix(' ')?
            .trim()
            .parse()
            .ok()
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_need_their_scope_parse_as_prometheus_text_and_count_a_flex_request() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app(
        &dir.path().join("h.db"),
        Some(shipped_policies()),
        ServiceSettings::default(),
    )
    .await;
    let r = app.anonymous.get(app.url("/metrics")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    assert!(r.headers().contains_key("www-authenticate"));
    let reader = client_with_token(&token(&app, "local", "read"));
    let r = reader.get(app.url("/metrics")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    // A metrics token scrapes, and reads nothing else.
    let scraper = client_with_token(&token(&app, "local", "metrics"));
    let r = scraper.get(app.url("/v1/buildings")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);

    let building: Value = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa", "congestion_point": CP}),
        )
        .await
        .json()
        .await
        .unwrap();
    let request = || flex_request_for(building["id"].as_str().unwrap());
    let r = app.post("/v1/flex-requests", &request()).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let answer: Value = r.json().await.unwrap();
    assert!(!answer["offer"].is_null(), "{answer}");
    // The same request again (a new message id) gets the options kept from the first.
    let again: Value = app
        .post("/v1/flex-requests", &request())
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        again["offer"]["options"].as_array().map(Vec::len),
        answer["offer"]["options"].as_array().map(Vec::len)
    );

    let r = scraper.get(app.url("/metrics")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain; version=0.0.4"),
    );
    let text = r.text().await.unwrap();

    // The reference parser reads every family.
    let mut parser = Command::new(venv_python())
        .args([
            "-c",
            "import sys\nfrom prometheus_client.parser import text_string_to_metric_families as parse\n\
             families = list(parse(sys.stdin.read()))\nprint(len(families))",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    parser
        .stdin
        .take()
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    let out = parser.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}\n{text}",
        String::from_utf8_lossy(&out.stderr)
    );
    let families: usize = String::from_utf8(out.stdout)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    assert!(families >= 8, "{families} families:\n{text}");

    let at_least_one = |series: &str| {
        let v = sample(&text, series).unwrap_or_else(|| panic!("no {series} in\n{text}"));
        assert!(v >= 1.0, "{series} = {v}");
    };
    at_least_one(
        r#"heatflex_http_requests_total{method="POST",route="/v1/flex-requests",status="201"}"#,
    );
    at_least_one(r#"heatflex_http_requests_total{method="GET",route="/metrics",status="401"}"#);
    at_least_one(
        r#"heatflex_http_request_duration_seconds_count{method="POST",route="/v1/flex-requests"}"#,
    );
    at_least_one(r#"heatflex_flex_requests_total{outcome="offered",reason=""}"#);
    // The options of a policy fork from one run at the requested window and go on together.
    for kind in ["warm_up", "baseline", "fork_point", "option_forks"] {
        at_least_one(&format!(r#"heatflex_twin_runs_total{{kind="{kind}"}}"#));
        at_least_one(&format!(
            r#"heatflex_twin_run_duration_seconds_count{{kind="{kind}"}}"#
        ));
    }
    at_least_one(r#"heatflex_cache_lookups_total{cache="warm_start",result="miss"}"#);
    at_least_one(r#"heatflex_cache_lookups_total{cache="point_options",result="miss"}"#);
    at_least_one(r#"heatflex_cache_lookups_total{cache="point_options",result="hit"}"#);
    assert_eq!(sample(&text, "heatflex_uftp_outbox_pending"), Some(0.0));
    assert_eq!(
        sample(&text, r#"heatflex_evaluation_jobs{state="running"}"#),
        Some(0.0)
    );
    // Histograms have buckets, not only a sum.
    assert!(
        text.contains(r#"heatflex_http_request_duration_seconds_bucket{method="POST",route="/v1/flex-requests",le="0.1"}"#),
        "{text}"
    );
    app.stop().await;
}

/// Series of a metric family for paths no route matches, in a scrape (one per label set; the
/// other test of this binary records matched routes meanwhile).
fn unmatched_series(text: &str, family: &str) -> usize {
    text.lines()
        .filter(|l| l.starts_with(family) && l[family.len()..].starts_with('{'))
        .filter(|l| l.contains(r#"route="unmatched""#))
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn made_up_methods_and_paths_from_anyone_add_at_most_one_series() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app(&dir.path().join("h.db"), None, ServiceSettings::default()).await;
    let scraper = client_with_token(&token(&app, "local", "metrics"));
    let scrape = || async {
        let r = scraper.get(app.url("/metrics")).send().await.unwrap();
        assert_eq!(r.status(), StatusCode::OK);
        r.text().await.unwrap()
    };
    // One request of each label set the flood can reach, so the counts compare like with like.
    let r = app
        .anonymous
        .request(
            reqwest::Method::from_bytes(b"WARMUP").unwrap(),
            app.url("/nowhere"),
        )
        .send()
        .await
        .unwrap();
    let flood_status = r.status();
    scrape().await;
    let before = scrape().await;
    // 1,000 unauthenticated requests, each with a method and a path of its own (a small
    // linear congruential generator: reproducible, and every method differs).
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    for n in 0..1000 {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let letters: String = (0..8)
            .map(|i| (b'A' + ((state >> (8 * i)) % 26) as u8) as char)
            .collect();
        let method = reqwest::Method::from_bytes(format!("{letters}{n}").as_bytes()).unwrap();
        let r = app
            .anonymous
            .request(method, app.url(&format!("/nowhere/{letters}/{n}")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), flood_status);
    }
    let after = scrape().await;
    for family in [
        "heatflex_http_requests_total",
        "heatflex_http_request_duration_seconds_count",
    ] {
        let (b, a) = (
            unmatched_series(&before, family),
            unmatched_series(&after, family),
        );
        assert!(
            a <= b + 1,
            "{family}: {b} series before the flood, {a} after\n{after}"
        );
    }
    assert!(
        after.contains(r#"method="other",route="unmatched""#),
        "{after}"
    );
    app.stop().await;
}
