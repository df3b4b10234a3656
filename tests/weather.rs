//! Weather as forecast and as observed over real HTTP: locations with coordinates, days of each
//! kind checked and replaced, the Erbs split of global irradiance, and twins that read them: a
//! colder forecast raises the D-prognosis, an observation wins over the forecast, and every
//! D-prognosis says where its weather came from.

mod common;

use common::{TestApp, spawn_app};
use heatflex::service::ServiceSettings;
use reqwest::StatusCode;
use serde_json::{Value, json};

const POINT: &str = "ean.871685900012636543";
/// A day after the test clock's "now" (2024-01-14T22:00Z): it can be forecast, not observed.
const TOMORROW: &str = "2024-01-16";
/// A day before it.
const PAST: &str = "2024-01-10";

async fn app(dir: &tempfile::TempDir) -> TestApp {
    spawn_app(
        &dir.path().join("heatflex.db"),
        None,
        ServiceSettings::default(),
    )
    .await
}

async fn problem(r: reqwest::Response, status: StatusCode) -> Value {
    assert_eq!(r.status(), status);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    r.json().await.unwrap()
}

/// A day of 24 hours at `outdoor_c` with a winter day's sunshine around noon.
fn day(outdoor_c: f64) -> Value {
    let ghi: Vec<f64> = (0..24)
        .map(|h| match h {
            9..=14 => 120.0,
            _ => 0.0,
        })
        .collect();
    json!({"outdoor_c": vec![outdoor_c; 24], "ghi_w_m2": ghi})
}

async fn put_weather(
    app: &TestApp,
    location: &str,
    date: &str,
    kind: &str,
    body: &Value,
) -> reqwest::Response {
    app.put(&format!("/v1/weather/{location}/{date}?kind={kind}"), body)
        .await
}

async fn building(app: &TestApp, extra: Value) -> reqwest::Response {
    let mut body = json!({"name": "Villa Ek", "congestion_point": POINT, "policy": "rbc"});
    body.as_object_mut()
        .unwrap()
        .extend(extra.as_object().unwrap().clone());
    app.post("/v1/buildings", &body).await
}

async fn prognosis(app: &TestApp, id: &str, date: &str) -> Value {
    let r = app
        .post(
            &format!("/v1/buildings/{id}/d-prognoses"),
            &json!({"period": date, "isp_duration": "PT60M"}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    r.json().await.unwrap()
}

fn energy_wh(prognosis: &Value) -> i64 {
    prognosis["isps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["power"].as_i64().unwrap())
        .sum()
}

#[tokio::test]
async fn locations_have_coordinates_and_the_shipped_one_stays() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let kiruna =
        json!({"latitude_deg": 67.85, "longitude_deg": 20.23, "time_zone": "Europe/Stockholm"});
    let r = app.put("/v1/weather-locations/kiruna", &kiruna).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let r = app.put("/v1/weather-locations/kiruna", &kiruna).await;
    assert_eq!(r.status(), StatusCode::OK, "a second PUT replaces");
    let list: Value = app.get_json("/v1/weather-locations").await;
    let names: Vec<&str> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["stockholm-arlanda", "kiruna"]);
    let arlanda = app
        .get_json("/v1/weather-locations/stockholm-arlanda")
        .await;
    assert_eq!(
        (
            arlanda["latitude_deg"].as_f64(),
            arlanda["shipped"].as_bool()
        ),
        (Some(59.65), Some(true))
    );
    let r = app
        .put("/v1/weather-locations/stockholm-arlanda", &kiruna)
        .await;
    let p = problem(r, StatusCode::CONFLICT).await;
    assert_eq!(p["field"], "name", "{p}");
    for (body, field) in [
        (
            json!({"latitude_deg": 91.0, "longitude_deg": 20.0, "time_zone": "Europe/Stockholm"}),
            "latitude_deg",
        ),
        (
            json!({"latitude_deg": 60.0, "longitude_deg": 20.0, "time_zone": "Nowhere/Else"}),
            "time_zone",
        ),
    ] {
        let r = app.put("/v1/weather-locations/abisko", &body).await;
        let p = problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert_eq!(p["field"], field, "{p}");
    }
    problem(
        app.get("/v1/weather-locations/abisko").await,
        StatusCode::NOT_FOUND,
    )
    .await;

    // Buildings name a known location; another account does not see this one.
    let r = building(&app, json!({"weather_location": "abisko"})).await;
    let p = problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(p["field"], "weather_location", "{p}");
    let r = building(&app, json!({"weather_location": "kiruna"})).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let b: Value = r.json().await.unwrap();
    assert_eq!(b["weather_location"], "kiruna");
    let id = b["id"].as_str().unwrap();
    let r = app
        .client
        .patch(app.url(&format!("/v1/buildings/{id}")))
        .json(&json!({"weather_location": "stockholm-arlanda"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(
        r.json::<Value>().await.unwrap()["weather_location"],
        "stockholm-arlanda"
    );
    let (ok, _, stderr) = common::heatflex(&app, &["accounts", "create", "north"]);
    assert!(ok, "{stderr}");
    let north = common::client_with_token(&common::token(&app, "north", "write"));
    let r = north
        .get(app.url("/v1/weather-locations/kiruna"))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
    let r = north
        .put(app.url(&format!("/v1/weather/kiruna/{TOMORROW}?kind=forecast")))
        .json(&day(-5.0))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
}

#[tokio::test]
async fn days_of_weather_are_checked_kept_per_kind_and_split_by_erbs() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let at = "stockholm-arlanda";
    let r = put_weather(&app, at, TOMORROW, "forecast", &day(-5.0)).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let stored: Value = r.json().await.unwrap();
    assert_eq!(stored["irradiance_split"], "erbs");
    let (ghi, dni, dhi) = (
        &stored["ghi_w_m2"],
        &stored["dni_w_m2"],
        &stored["dhi_w_m2"],
    );
    for h in 0..24 {
        let (g, d) = (ghi[h].as_f64().unwrap(), dhi[h].as_f64().unwrap());
        assert!(
            d <= g + 1e-9 && d >= 0.0 && dni[h].as_f64().unwrap() >= 0.0,
            "hour {h}"
        );
    }
    assert_eq!(dhi[3].as_f64(), Some(0.0), "night");
    let r = put_weather(&app, at, TOMORROW, "forecast", &day(-8.0)).await;
    assert_eq!(
        r.status(),
        StatusCode::OK,
        "the second forecast replaces the first"
    );
    let read = app
        .get_json(&format!("/v1/weather/{at}/{TOMORROW}?kind=forecast"))
        .await;
    assert_eq!(read["outdoor_c"][0].as_f64(), Some(-8.0));
    let r = app
        .get(&format!("/v1/weather/{at}/{TOMORROW}?kind=observed"))
        .await;
    problem(r, StatusCode::NOT_FOUND).await;

    // Measured direct and diffuse are kept as given.
    let mut split = day(-3.0);
    split["dni_w_m2"] = json!(vec![0.0; 24]);
    split["dhi_w_m2"] = split["ghi_w_m2"].clone();
    let r = put_weather(&app, at, PAST, "observed", &split).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let stored: Value = r.json().await.unwrap();
    assert_eq!(
        (stored["irradiance_split"].as_str(), &stored["dhi_w_m2"]),
        (Some("submitted"), &split["ghi_w_m2"])
    );

    let mut hot = day(0.0);
    hot["outdoor_c"][5] = json!(75.0);
    let mut short = day(0.0);
    short["ghi_w_m2"] = json!(vec![0.0; 23]);
    let mut half = day(0.0);
    half["dni_w_m2"] = json!(vec![0.0; 24]);
    for (date, kind, body, field) in [
        (TOMORROW, "observed", day(0.0), "date"),
        (PAST, "observed", hot, "outdoor_c[5]"),
        (PAST, "observed", short, "ghi_w_m2"),
        (PAST, "forecast", half, "dhi_w_m2"),
        ("2024-13-01", "forecast", day(0.0), "date"),
        (PAST, "typical", day(0.0), "kind"),
        (
            PAST,
            "forecast",
            json!({"outdoor_c": vec![0.0; 24]}),
            "ghi_w_m2",
        ),
    ] {
        let r = put_weather(&app, at, date, kind, &body).await;
        let p = problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert_eq!(p["field"], field, "{date} {kind}: {p}");
    }
    let r = app
        .put(&format!("/v1/weather/{at}/{PAST}"), &day(0.0))
        .await;
    let p = problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(p["field"], "kind", "{p}");
    // Nothing refused was stored: the observation is the one given first.
    let read = app
        .get_json(&format!("/v1/weather/{at}/{PAST}?kind=observed"))
        .await;
    assert_eq!(read["outdoor_c"][5].as_f64(), Some(-3.0));
    let r = put_weather(&app, "nowhere", PAST, "observed", &day(0.0)).await;
    problem(r, StatusCode::NOT_FOUND).await;
}

#[tokio::test]
async fn a_colder_forecast_raises_the_d_prognosis_and_an_observation_wins_over_it() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let r = building(&app, json!({})).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let at = "stockholm-arlanda";

    let typical = prognosis(&app, &id, TOMORROW).await;
    let source = typical["signals"]["weather"].as_str().unwrap();
    assert!(source.starts_with("typical year"), "{source}");

    // The forecast of the day and of the warm-up days before it: −20 °C.
    for date in ["2024-01-13", "2024-01-14", "2024-01-15", TOMORROW] {
        let r = put_weather(&app, at, date, "forecast", &day(-20.0)).await;
        assert_eq!(r.status(), StatusCode::CREATED);
    }
    let cold = prognosis(&app, &id, TOMORROW).await;
    assert_eq!(
        cold["signals"]["weather"],
        format!("forecast for {at} for every hour of the day")
    );
    let (typical_wh, cold_wh) = (energy_wh(&typical), energy_wh(&cold));
    assert!(
        cold_wh as f64 > 1.3 * typical_wh as f64,
        "a −20 °C day takes more electricity: {cold_wh} Wh against {typical_wh} Wh"
    );

    // A past day re-run: the observation wins over the forecast of the same hours.
    for date in ["2024-01-07", "2024-01-08", "2024-01-09", PAST] {
        let r = put_weather(&app, at, date, "forecast", &day(-20.0)).await;
        assert_eq!(r.status(), StatusCode::CREATED);
    }
    let forecast = prognosis(&app, &id, PAST).await;
    let mut mild = day(5.0);
    mild["outdoor_c"][23] = json!(4.0);
    let r = put_weather(&app, at, PAST, "observed", &mild).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let observed = prognosis(&app, &id, PAST).await;
    assert_eq!(
        observed["signals"]["weather"],
        format!("observed at {at} for every hour of the day")
    );
    assert!(
        energy_wh(&observed) < energy_wh(&forecast),
        "a +5 °C observation under a −20 °C forecast: {} Wh against {} Wh",
        energy_wh(&observed),
        energy_wh(&forecast)
    );
}
