//! A building's history over real HTTP: meter uploads as CSV and JSON upserted by their start,
//! bad uploads refused whole with the row and column named, reads as stored and aggregated with
//! the state samples, and the history kept to its account.

mod common;

use common::{TestApp, spawn_app};
use heatflex::service::ServiceSettings;
use reqwest::StatusCode;
use serde_json::{Value, json};

const POINT: &str = "ean.871685900012636543";

async fn app(dir: &tempfile::TempDir) -> TestApp {
    spawn_app(
        &dir.path().join("heatflex.db"),
        None,
        ServiceSettings::default(),
    )
    .await
}

async fn building(app: &TestApp, client: &reqwest::Client) -> String {
    let r = client
        .post(app.url("/v1/buildings"))
        .json(&json!({"name": "Villa Ek", "congestion_point": POINT}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// `days` days of 15-minute rows from 2023-12-01 00:00 Stockholm time: electricity 0.25 kWh plus
/// a hundredth per hour of the day, indoor 21 °C in every other row, outdoor −5 °C.
fn csv(days: usize) -> String {
    let start: chrono::DateTime<chrono::Utc> = "2023-11-30T23:00:00Z".parse().unwrap();
    let mut text = String::from("time,electricity_kwh,indoor_c,outdoor_c\n");
    for i in 0..days * 96 {
        let t = start + chrono::Duration::minutes(15 * i as i64);
        let indoor = if i % 2 == 0 { "21.0" } else { "" };
        text.push_str(&format!(
            "{},{},{indoor},-5\n",
            t.to_rfc3339(),
            0.25 + 0.01 * ((i / 4) % 24) as f64
        ));
    }
    text
}

async fn upload_csv(app: &TestApp, id: &str, body: String) -> reqwest::Response {
    app.client
        .post(app.url(&format!("/v1/buildings/{id}/history")))
        .header("content-type", "text/csv")
        .body(body)
        .send()
        .await
        .unwrap()
}

async fn problem(r: reqwest::Response, status: StatusCode) -> Value {
    assert_eq!(r.status(), status);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    r.json().await.unwrap()
}

async fn history(app: &TestApp, id: &str, query: &str) -> reqwest::Response {
    app.get(&format!("/v1/buildings/{id}/history?{query}"))
        .await
}

/// A read that succeeds, its body.
async fn read(app: &TestApp, id: &str, query: &str) -> Value {
    let r = history(app, id, query).await;
    assert_eq!(r.status(), StatusCode::OK);
    r.json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn uploads_are_upserted_and_read_back_as_stored_and_aggregated() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let id = building(&app, &app.client).await;

    let r = upload_csv(&app, &id, csv(2)).await;
    assert_eq!(r.status(), StatusCode::OK);
    let written: Value = r.json().await.unwrap();
    assert_eq!(written["new"], 192);
    assert_eq!(written["replaced"], 0);
    assert_eq!(written["interval_s"], 900);
    assert_eq!(written["from"], "2023-11-30T23:00:00Z");

    // A meter correction as JSON: the first hour again, with another reading, and one new row.
    let rows: Vec<Value> = (0..5)
        .map(|i| {
            let t = chrono::DateTime::parse_from_rfc3339("2023-12-01T00:00:00+01:00").unwrap()
                + chrono::Duration::minutes(15 * i);
            json!({"time": t.to_rfc3339(), "electricity_kwh": 0.5, "heat_kwh": 1.5})
        })
        .chain([json!({"time": "2023-12-03T00:00:00+01:00", "electricity_kwh": 0.1})])
        .collect();
    let r = app
        .post(
            &format!("/v1/buildings/{id}/history"),
            &json!({"interval": "PT15M", "rows": rows}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let written: Value = r.json().await.unwrap();
    assert_eq!(
        (written["new"].as_u64(), written["replaced"].as_u64()),
        (Some(1), Some(5))
    );
    assert_eq!(common::count_rows(&app.db, "meter_intervals").await, 193);

    // As stored: the corrected rows, blanks as null.
    let range = "from=2023-11-30T23:00:00Z&to=2023-12-03T23:00:00Z";
    let stored = read(&app, &id, range).await;
    let intervals = stored["intervals"].as_array().unwrap();
    assert_eq!(intervals.len(), 193);
    assert_eq!(intervals[0]["electricity_kwh"], 0.5);
    assert_eq!(intervals[0]["heat_kwh"], 1.5);
    assert_eq!(intervals[0]["indoor_c"], Value::Null);
    assert_eq!(intervals[5]["indoor_c"], Value::Null);
    assert_eq!(intervals[6]["indoor_c"], 21.0);
    assert_eq!(intervals[6]["duration_s"], 900);

    // Hours: energy summed; heat only where every quarter has it; temperature means.
    let hours = read(&app, &id, &format!("{range}&resolution=PT1H")).await;
    let hours = hours["intervals"].as_array().unwrap();
    assert_eq!(hours.len(), 49);
    assert_eq!(hours[0]["electricity_kwh"], 2.0);
    assert_eq!(hours[0]["heat_kwh"], 6.0);
    assert_eq!(hours[1]["heat_kwh"], Value::Null);
    let second = hours[1]["electricity_kwh"].as_f64().unwrap();
    // The fifth corrected row and three of the upload's.
    assert!((second - (0.5 + 3.0 * 0.26)).abs() < 1e-9, "{second}");
    assert_eq!(hours[1]["indoor_c"], 21.0);
    assert_eq!(hours[1]["outdoor_c"], -5.0);
    assert_eq!(hours[48]["coverage"], 0.25);

    // Local days of the building's zone (Europe/Stockholm): midnight is 23:00 UTC.
    let days = read(&app, &id, &format!("{range}&resolution=P1D")).await;
    let days = days["intervals"].as_array().unwrap();
    assert_eq!(days.len(), 3);
    assert_eq!(days[0]["time"], "2023-11-30T23:00:00Z");
    assert_eq!(days[0]["coverage"], 1.0);
    let day_two: f64 = (0..96).map(|i| 0.25 + 0.01 * ((i / 4) % 24) as f64).sum();
    let got = days[1]["electricity_kwh"].as_f64().unwrap();
    assert!((got - day_two).abs() < 1e-9, "{got} against {day_two}");

    // State samples of the range come with the intervals; the same instant again (a retry, a
    // correction) replaces its sample, keeping its id.
    let samples_path = format!("/v1/buildings/{id}/measurements");
    let app_ref = &app;
    let sample = |tank_c: f64| {
        let body =
            json!({"measured_at": "2023-12-02T06:00:00Z", "indoor_c": 20.5, "tank_c": tank_c});
        let path = samples_path.clone();
        async move { app_ref.post(&path, &body).await }
    };
    let r = sample(41.0).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let first: Value = r.json().await.unwrap();
    let r = sample(41.5).await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.json::<Value>().await.unwrap()["id"], first["id"]);
    let with_sample = read(&app, &id, range).await;
    let samples = with_sample["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 1);
    assert_eq!(samples[0]["tank_c"], 41.5);

    // Hourly rows cannot be read at PT15M; a later upload of hours over stored quarters is refused.
    let hourly = "time,electricity_kwh\n2023-12-05T00:00:00Z,1.0\n2023-12-05T01:00:00Z,1.1\n";
    assert_eq!(
        upload_csv(&app, &id, hourly.into()).await.status(),
        StatusCode::OK
    );
    let p = problem(
        history(
            &app,
            &id,
            "from=2023-12-05T00:00:00Z&to=2023-12-06T00:00:00Z&resolution=PT15M",
        )
        .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(p["field"], "resolution");
    let over = "time,electricity_kwh\n2023-12-01T00:00:00Z,1.0\n2023-12-01T01:00:00Z,1.1\n";
    let p = problem(
        upload_csv(&app, &id, over.into()).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(p["field"], "interval");
    assert!(p["detail"].as_str().unwrap().contains("twice"), "{p}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bad_upload_names_its_row_and_column_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let id = building(&app, &app.client).await;
    let good = csv(1);
    let lines: Vec<&str> = good.lines().collect();
    // Line `n` (0: the header) of a good day replaced by row `n - 1`'s time and `cells`.
    let start = chrono::DateTime::parse_from_rfc3339("2023-12-01T00:00:00+01:00").unwrap();
    let time = |i: i64| (start + chrono::Duration::minutes(15 * i)).to_rfc3339();
    let with = |n: usize, line: String| {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        l[n] = line;
        l.join("\n") + "\n"
    };
    let row = |i: i64, cells: &str| with(i as usize + 1, format!("{},{cells}", time(i)));
    let cases: Vec<(String, &str, &str)> = vec![
        (
            good.replace("electricity_kwh", "kwh"),
            "header",
            "unknown column",
        ),
        (
            format!("time,indoor_c\n{},21\n{},21\n", time(0), time(1)),
            "header",
            "no `electricity_kwh` column",
        ),
        (with(5, lines[3].to_owned()), "rows[4].time", "in order"),
        (
            with(
                10,
                format!("{},0.3,,-5", time(8).replace(":00:00+", ":20:00+")),
            ),
            "rows[9].time",
            "grid",
        ),
        (
            row(6, "lots,,-5"),
            "rows[6].electricity_kwh",
            "not a number",
        ),
        (row(7, ",21,-5"), "rows[7].electricity_kwh", "required"),
        (row(8, "0.3,21,-99"), "rows[8].outdoor_c", "outside"),
        (
            with(96, "2099-12-01T00:00:00+01:00,0.3,21,-5".into()),
            "rows[95].time",
            "future",
        ),
        ("time,electricity_kwh\n".into(), "rows", "no rows"),
    ];
    for (body, field, says) in cases {
        let p = problem(
            upload_csv(&app, &id, body).await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert_eq!(p["field"], field, "{p}");
        assert!(p["detail"].as_str().unwrap().contains(says), "{p}");
    }
    // JSON: a string where a number goes, an unknown column.
    for (row, field) in [
        (
            json!({"time": "2023-12-01T00:00:00Z", "electricity_kwh": "0.3"}),
            "rows[1].electricity_kwh",
        ),
        (
            json!({"time": "2023-12-01T00:00:00Z", "electricity_kwh": 0.3, "gas": 1}),
            "rows[1]",
        ),
    ] {
        let rows = json!([{"time": "2023-11-30T23:45:00Z", "electricity_kwh": 0.2}, row]);
        let r = app
            .post(
                &format!("/v1/buildings/{id}/history"),
                &json!({"rows": rows}),
            )
            .await;
        let p = problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert!(p["field"].as_str().unwrap().starts_with(field), "{p}");
    }
    // The wrong media type, a bad interval, too many rows, too large a body.
    let r = app
        .client
        .post(app.url(&format!("/v1/buildings/{id}/history")))
        .header("content-type", "text/plain")
        .body(good.clone())
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::UNSUPPORTED_MEDIA_TYPE).await;
    let r = app
        .client
        .post(app.url(&format!("/v1/buildings/{id}/history?interval=PT90M")))
        .header("content-type", "text/csv")
        .body(good.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(
        problem(r, StatusCode::UNPROCESSABLE_ENTITY).await["field"],
        "interval"
    );
    let p = problem(
        upload_csv(&app, &id, csv(1042)).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert_eq!(p["field"], "rows");
    // Just past the limit: the server reads up to it, so the answer arrives before the rest.
    let huge = format!(
        "time,electricity_kwh\n{}",
        "x".repeat(16 * 1024 * 1024 + 1024)
    );
    problem(
        upload_csv(&app, &id, huge).await,
        StatusCode::PAYLOAD_TOO_LARGE,
    )
    .await;
    assert_eq!(common::count_rows(&app.db, "meter_intervals").await, 0);
    // The good day itself goes in whole.
    assert_eq!(upload_csv(&app, &id, good).await.status(), StatusCode::OK);
    assert_eq!(common::count_rows(&app.db, "meter_intervals").await, 96);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn history_is_kept_to_its_account_and_scope() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(&dir).await;
    let id = building(&app, &app.client).await;
    let r = upload_csv(&app, &id, csv(1)).await;
    assert_eq!(r.status(), StatusCode::OK, "{}", r.text().await.unwrap());
    let (ok, _, stderr) = common::heatflex(&app, &["accounts", "create", "north"]);
    assert!(ok, "{stderr}");
    let north = common::client_with_token(&common::token(&app, "north", "write"));
    let reader = common::client_with_token(&common::token(&app, "local", "read"));
    let path = format!("/v1/buildings/{id}/history");
    let range = "?from=2023-11-30T00:00:00Z&to=2023-12-02T00:00:00Z";
    let r = north
        .get(app.url(&format!("{path}{range}")))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
    let r = north
        .post(app.url(&path))
        .header("content-type", "text/csv")
        .body(csv(1))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
    let r = reader
        .get(app.url(&format!("{path}{range}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    let r = reader
        .post(app.url(&path))
        .header("content-type", "text/csv")
        .body(csv(1))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::FORBIDDEN).await;
    let r = app
        .anonymous
        .get(app.url(&format!("{path}{range}")))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::UNAUTHORIZED).await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn history_past_its_retention_is_removed() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("heatflex.db");
    let keep_for = |days| ServiceSettings {
        history_retention_days: days,
        clock: common::test_clock(),
        ..ServiceSettings::default()
    };
    // Kept for ever: the first start removes nothing.
    let app = spawn_app(&db, None, keep_for(None)).await;
    let id = building(&app, &app.client).await;
    let december = upload_csv(&app, &id, csv(2)).await;
    assert_eq!(december.status(), StatusCode::OK);
    let january = "time,electricity_kwh\n2024-01-10T00:00:00Z,1.0\n2024-01-10T01:00:00Z,1.0\n";
    assert_eq!(
        upload_csv(&app, &id, january.into()).await.status(),
        StatusCode::OK
    );
    app.stop().await;
    // Thirty days on the test clock (14 January 2024): December's rows go, January's stay.
    let app = spawn_app(&db, None, keep_for(Some(30))).await;
    let mut left = 0;
    for _ in 0..100 {
        left = common::count_rows(&app.db, "meter_intervals").await;
        if left == 2 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert_eq!(left, 2);
    app.stop().await;
}
