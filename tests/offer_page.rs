//! An offer's profiles, picture and page: the per-ISP profiles agree with the offered powers, the
//! picture renders in both formats and names what it draws, and the page, opened through a
//! signed link in a real headless Chromium, shows the options side by side and loads the picture.

mod common;

use common::{TestApp, flex_request_for, shipped_policies, spawn_app};
use heatflex::service::ServiceSettings as ServiceConfig;
use reqwest::StatusCode;
use serde_json::{Value, json};

async fn offer(app: &TestApp) -> Value {
    let building: Value = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Ek", "congestion_point": common::CP}),
        )
        .await
        .json()
        .await
        .unwrap();
    let answer: Value = app
        .post(
            "/v1/flex-requests",
            &flex_request_for(building["id"].as_str().unwrap()),
        )
        .await
        .json()
        .await
        .unwrap();
    assert!(answer["offer"].is_object(), "{answer}");
    answer["offer"].clone()
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// Pixels of the picture's first option colour (plotters' first palette entry) in an RGB(A) PNG.
fn first_option_pixels(png: &[u8]) -> usize {
    let decoder = png::Decoder::new(png);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    buf[..info.buffer_size()]
        .chunks(channels)
        .filter(|p| {
            let near = |a: u8, b: u8| a.abs_diff(b) <= 6;
            near(p[0], 31) && near(p[1], 119) && near(p[2], 180)
        })
        .count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_offer_has_profiles_a_picture_and_a_page_that_renders_in_chromium() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app(
        &dir.path().join("heatflex.db"),
        Some(shipped_policies()),
        ServiceConfig::default(),
    )
    .await;
    let offer = offer(&app).await;
    let id = offer["id"].as_str().unwrap();
    let prognosis: Value = app
        .get(&format!(
            "/v1/d-prognoses/{}",
            offer["d_prognosis_id"].as_str().unwrap()
        ))
        .await
        .json()
        .await
        .unwrap();
    let prognosis_w: Vec<f64> = prognosis["isps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["power"].as_f64().unwrap())
        .collect();
    assert_eq!(prognosis_w.len(), 96);

    // Each option's profile covers the day and the rebound window, and its energy in a requested
    // ISP is the D-prognosis plus the power it offers there.
    for option in offer["options"].as_array().unwrap() {
        let p = &option["profile"];
        let (energy, indoor) = (floats(&p["energy_kwh"]), floats(&p["indoor_c"]));
        let (base_energy, base_indoor) = (
            floats(&p["baseline_energy_kwh"]),
            floats(&p["baseline_indoor_c"]),
        );
        assert!(energy.len() > 96, "{} ISPs", energy.len());
        for len in [indoor.len(), base_energy.len(), base_indoor.len()] {
            assert_eq!(len, energy.len());
        }
        assert!(
            indoor
                .iter()
                .chain(&base_indoor)
                .all(|t| (15.0..26.0).contains(t)),
            "{indoor:?}"
        );
        assert!(energy.iter().all(|e| (0.0..=4.0).contains(e)), "{energy:?}");
        for isp in option["isps"].as_array().unwrap() {
            let n = isp["start"].as_u64().unwrap() as usize;
            let offered_w = isp["power"].as_f64().unwrap();
            let profile_w = energy[n - 1] * 4000.0 - prognosis_w[n - 1];
            assert!(
                (profile_w - offered_w).abs() <= 2.0,
                "ISP {n}: profile {profile_w} W, offered {offered_w} W"
            );
        }
        assert_eq!(
            (p["comfort_min_c"].as_f64(), p["comfort_max_c"].as_f64()),
            (Some(20.0), Some(22.0))
        );
    }

    // The picture, in both formats, for the account only.
    let svg = app.get(&format!("/v1/flex-offers/{id}/plot.svg")).await;
    assert_eq!(svg.status(), StatusCode::OK);
    assert_eq!(svg.headers()["content-type"], "image/svg+xml");
    let svg = svg.text().await.unwrap();
    for text in [
        "D-prognosis",
        "requested range",
        "comfort band",
        "option-1: ",
    ] {
        assert!(svg.contains(text), "`{text}` not in the picture");
    }
    let png = app.get(&format!("/v1/flex-offers/{id}/plot.png")).await;
    assert_eq!(png.headers()["content-type"], "image/png");
    let png = png.bytes().await.unwrap();
    assert!(
        first_option_pixels(&png) > 500,
        "the first option's line is drawn"
    );
    let unknown = app.get(&format!("/v1/flex-offers/{id}/plot.gif")).await;
    assert_eq!(unknown.status(), StatusCode::NOT_FOUND);
    assert_eq!(
        unknown.headers()["content-type"],
        "application/problem+json"
    );
    let anonymous = app
        .anonymous
        .get(app.url(&format!("/v1/flex-offers/{id}/plot.png")))
        .send()
        .await
        .unwrap();
    assert_eq!(anonymous.status(), StatusCode::UNAUTHORIZED);

    // JSON unless the client prefers HTML.
    let json_offer = app.get(&format!("/v1/flex-offers/{id}")).await;
    assert_eq!(json_offer.headers()["vary"], "Accept");
    assert_eq!(json_offer.json::<Value>().await.unwrap(), offer);

    // The page through a signed link, in Chromium.
    let link: Value = app
        .post(
            "/v1/links",
            &json!({"path": format!("/v1/flex-offers/{id}")}),
        )
        .await
        .json()
        .await
        .unwrap();
    let url = app.url(link["url"].as_str().unwrap());
    let (html, screenshot) = tokio::task::spawn_blocking({
        let dir = dir.path().to_path_buf();
        move || common::browser::dom_and_screenshot(&dir, &url, (1280, 2200))
    })
    .await
    .unwrap();
    assert!(html.contains("<table id=\"options\">"), "{html}");
    for option in offer["options"].as_array().unwrap() {
        let reference = option["option_reference"].as_str().unwrap();
        assert!(html.contains(&format!("<th scope=\"col\">{reference}</th>")));
    }
    assert!(html.contains(&format!("/v1/flex-offers/{id}/plot.png?account=")));
    let _ = std::fs::write(
        common::root()
            .join("target")
            .join("offer-page-screenshot.png"),
        &screenshot,
    );
    // The picture loaded in the page: its first option's colour is on the screen (no part of the
    // page around it uses that colour).
    assert!(
        first_option_pixels(&screenshot) > 500,
        "the offer's picture did not load in the page"
    );
    app.stop().await;
}
