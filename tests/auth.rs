//! Accounts, tokens and tenant isolation, black-box over loopback: every `/v1/*` operation of
//! the served OpenAPI document refuses a call without a valid token; scopes give 403; another
//! account's records are not found; tokens made, listed and revoked with the CLI; the first
//! start's admin token; signed links.

mod common;

use common::{client_with_token, heatflex, spawn_app, token};
use heatflex::service::ServiceSettings;
use reqwest::{Method, StatusCode};
use serde_json::{Value, json};

const CP: &str = "ean.871685900012636543";

async fn problem(r: reqwest::Response, status: StatusCode) -> Value {
    assert_eq!(r.status(), status);
    assert_eq!(r.headers()["content-type"], "application/problem+json");
    r.json().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_v1_operation_needs_a_valid_token_and_the_open_pages_stay_open() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app(&dir.path().join("h.db"), None, ServiceSettings::default()).await;
    let doc: Value = app
        .anonymous
        .get(app.url("/api-docs/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    for open in ["/health", "/docs/", "/api-docs/openapi.json"] {
        let r = app.anonymous.get(app.url(open)).send().await.unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{open}");
    }
    let not_a_token = format!("hf_{}", "A".repeat(43));
    let revoked = token(&app, "local", "admin");
    let id = heatflex(&app, &["tokens", "list"])
        .1
        .lines()
        .last()
        .unwrap()
        .split('\t')
        .next()
        .unwrap()
        .to_owned();
    assert!(heatflex(&app, &["tokens", "revoke", &id]).0);
    let attempts: [(&str, Option<String>); 5] = [
        ("no header", None),
        ("unknown token", Some(format!("Bearer {not_a_token}"))),
        ("revoked token", Some(format!("Bearer {revoked}"))),
        ("not a token", Some("Bearer letmein".into())),
        ("basic", Some(format!("Basic {}", app.token))),
    ];
    let mut operations = 0;
    for (path, item) in doc["paths"].as_object().unwrap() {
        if !path.starts_with("/v1/") {
            continue;
        }
        let concrete = path
            .split('/')
            .map(|s| if s.starts_with('{') { "x" } else { s })
            .collect::<Vec<_>>()
            .join("/");
        for (method, op) in item.as_object().unwrap() {
            let method: Method = method.to_uppercase().parse().unwrap();
            assert!(
                op["security"].is_array(),
                "{method} {path} declares no security"
            );
            for status in ["401", "403"] {
                assert!(
                    op["responses"][status].is_object(),
                    "{method} {path} {status}"
                );
            }
            operations += 1;
            for (what, header) in &attempts {
                let mut request = app
                    .anonymous
                    .request(method.clone(), app.url(&concrete))
                    .header("content-type", "application/json")
                    .body("{}");
                if let Some(h) = header {
                    request = request.header("authorization", h);
                }
                let r = request.send().await.unwrap();
                let challenge = r.headers().get("www-authenticate").cloned();
                let p = problem(r, StatusCode::UNAUTHORIZED).await;
                assert!(
                    challenge.is_some(),
                    "{method} {path} ({what}): no challenge"
                );
                assert_eq!(p["status"], 401, "{method} {path} ({what})");
            }
        }
    }
    assert!(operations >= 25, "only {operations} operations");
    // The same calls with a valid token get past authentication.
    let r = app.get("/v1/buildings").await;
    assert_eq!(r.status(), StatusCode::OK);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scopes_are_enforced_and_accounts_see_only_their_own_records() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app(&dir.path().join("h.db"), None, ServiceSettings::default()).await;
    let (ok, _, stderr) = heatflex(&app, &["accounts", "create", "north"]);
    assert!(ok, "{stderr}");
    let (ok, _, stderr) = heatflex(&app, &["accounts", "create", "north"]);
    assert!(
        !ok && stderr.contains("name") && stderr.contains("exists"),
        "{stderr}"
    );
    let (ok, _, stderr) = heatflex(
        &app,
        &["tokens", "create", "--account", "nobody", "--scope", "read"],
    );
    assert!(!ok && stderr.contains("account"), "{stderr}");
    let (ok, _, stderr) = heatflex(
        &app,
        &["tokens", "create", "--account", "north", "--scope", "root"],
    );
    assert!(!ok && stderr.contains("scope"), "{stderr}");
    let north_read = client_with_token(&token(&app, "north", "read"));
    let north = client_with_token(&token(&app, "north", "write"));
    let metrics = client_with_token(&token(&app, "north", "metrics"));

    // local's building, made with the first start's admin token.
    let local: Value = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa Ek", "congestion_point": CP}),
        )
        .await
        .json()
        .await
        .unwrap();
    let local_id = local["id"].as_str().unwrap();
    let prognosis: Value = app
        .post(
            &format!("/v1/buildings/{local_id}/d-prognoses"),
            &json!({"period": "2024-01-15", "isp_duration": "PT15M"}),
        )
        .await
        .json()
        .await
        .unwrap();
    let prognosis_id = prognosis["id"].as_str().unwrap();

    // north cannot see, change or use it, nor learn that it exists.
    for path in [
        format!("/v1/buildings/{local_id}"),
        format!("/v1/d-prognoses/{prognosis_id}"),
    ] {
        let r = north.get(app.url(&path)).send().await.unwrap();
        let p = problem(r, StatusCode::NOT_FOUND).await;
        let missing = north
            .get(app.url(&path.replace(local_id, "0").replace(prognosis_id, "0")))
            .send()
            .await
            .unwrap();
        let q = problem(missing, StatusCode::NOT_FOUND).await;
        assert_eq!(p["title"], q["title"], "{path}");
    }
    let listed: Value = north
        .get(app.url("/v1/buildings"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(listed["items"].as_array().unwrap().len(), 0, "{listed}");
    let r = north
        .patch(app.url(&format!("/v1/buildings/{local_id}")))
        .json(&json!({"comfort_min_c": 19.0}))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
    let r = north
        .post(app.url(&format!("/v1/buildings/{local_id}/d-prognoses")))
        .json(&json!({"period": "2024-01-15", "isp_duration": "PT15M"}))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
    // A congestion point answers for one account: north cannot register on local's.
    let r = north
        .post(app.url("/v1/buildings"))
        .json(&json!({"name": "Villa Björk", "congestion_point": CP}))
        .send()
        .await
        .unwrap();
    let p = problem(r, StatusCode::CONFLICT).await;
    assert_eq!(p["field"], "congestion_point", "{p}");
    // A free congestion point is north's only once the installation operator assigned it.
    let register = || {
        north
            .post(app.url("/v1/buildings"))
            .json(&json!({"name": "Villa Björk", "congestion_point": "ean.871685900012636544"}))
            .send()
    };
    let p = problem(register().await.unwrap(), StatusCode::CONFLICT).await;
    assert!(
        p["detail"].as_str().unwrap().contains("not assigned"),
        "{p}"
    );
    let assign = json!({"account": "north"});
    let path = "/v1/congestion-points/ean.871685900012636544";
    let r = north.put(app.url(path)).json(&assign).send().await.unwrap();
    problem(r, StatusCode::FORBIDDEN).await;
    assert_eq!(app.put(path, &assign).await.status(), StatusCode::CREATED);
    assert_eq!(app.put(path, &assign).await.status(), StatusCode::OK);
    let r = app.put(path, &json!({"account": "local"})).await;
    assert_eq!(r.status(), StatusCode::CONFLICT, "one account's");
    assert_eq!(register().await.unwrap().status(), StatusCode::CREATED);
    let listed: Value = app.get("/v1/buildings").await.json().await.unwrap();
    assert_eq!(listed["items"].as_array().unwrap().len(), 1, "{listed}");

    // Scopes: read reads, cannot write; metrics reads nothing; write cannot reach the registry.
    assert_eq!(
        north_read
            .get(app.url("/v1/buildings"))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    let r = north_read
        .post(app.url("/v1/buildings"))
        .json(&json!({"name": "x", "congestion_point": "ean.871685900012636545"}))
        .send()
        .await
        .unwrap();
    let p = problem(r, StatusCode::FORBIDDEN).await;
    assert!(p["detail"].as_str().unwrap().contains("write"), "{p}");
    let r = metrics.get(app.url("/v1/buildings")).send().await.unwrap();
    problem(r, StatusCode::FORBIDDEN).await;
    let key = "MCowBQYDK2VwAyEA"; // not checked: the scope is refused first
    for (method, path) in [
        (Method::GET, "/v1/participants"),
        (Method::PUT, "/v1/participants/DSO/dso.example.com"),
        (Method::GET, "/v1/uftp/messages"),
    ] {
        let r = north
            .request(method.clone(), app.url(path))
            .json(&json!({"public_key": key, "endpoint": "http://127.0.0.1:9/x"}))
            .send()
            .await
            .unwrap();
        problem(r, StatusCode::FORBIDDEN).await;
    }
    assert_eq!(
        app.get("/v1/participants").await.status(),
        StatusCode::OK,
        "the first start's operator token reaches the registry"
    );
    // An account's admin does not: the registry is the installation operator's.
    let admin = client_with_token(&token(&app, "local", "admin"));
    let r = admin.get(app.url("/v1/participants")).send().await.unwrap();
    let p = problem(r, StatusCode::FORBIDDEN).await;
    assert!(p["detail"].as_str().unwrap().contains("operator"), "{p}");

    // Listing shows ids, scopes and labels, never a secret; the database holds only digests.
    let (_, listing, _) = heatflex(&app, &["tokens", "list", "--account", "north"]);
    assert_eq!(listing.lines().count(), 4, "{listing}");
    assert!(!listing.contains("hf_"), "{listing}");
    let db = common::raw_pool(&app.db).await;
    let stored: Vec<String> = sqlx::query_scalar("SELECT sha256 FROM api_tokens")
        .fetch_all(&db)
        .await
        .unwrap();
    assert!(
        stored.contains(&heatflex::domain::access::token_digest(&app.token)),
        "stored as its SHA-256"
    );
    assert!(!stored.iter().any(|s| s.contains("hf_")));
    db.close().await;

    // Revoked: 401 from the next call on.
    let read_id = listing.lines().nth(1).unwrap().split('\t').next().unwrap();
    assert!(heatflex(&app, &["tokens", "revoke", read_id]).0);
    let r = north_read
        .get(app.url("/v1/buildings"))
        .send()
        .await
        .unwrap();
    problem(r, StatusCode::UNAUTHORIZED).await;
    let (ok, _, stderr) = heatflex(&app, &["tokens", "revoke", read_id]);
    assert!(!ok && stderr.contains("id"), "revoking twice: {stderr}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_first_start_writes_one_owner_only_admin_token_and_later_starts_keep_it() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("h.db");
    let first = spawn_app(&db, None, ServiceSettings::default()).await;
    let file = heatflex::startup::admin_token_path(&db);
    assert_eq!(file, dir.path().join("h.admin-token"));
    let mode = std::fs::metadata(&file).unwrap().permissions().mode();
    assert_eq!(mode & 0o777, 0o600, "{mode:o}");
    let token = first.token.clone();
    first.stop().await;
    // A later start on the same database makes no new token and leaves the file alone.
    std::fs::write(&file, "left alone").unwrap();
    let second = spawn_app(&db, None, ServiceSettings::default()).await;
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "left alone");
    let r = client_with_token(&token)
        .get(second.url("/v1/policies"))
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.status(),
        StatusCode::OK,
        "the first token outlives restarts"
    );
    second.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_signed_link_opens_one_path_of_one_account_for_a_while() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app(&dir.path().join("h.db"), None, ServiceSettings::default()).await;
    let path = "/v1/evaluations/e-404/plots/day.svg";
    let r = app
        .post(
            "/v1/links",
            &json!({"path": path, "expires_in_seconds": 60}),
        )
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let link: Value = r.json().await.unwrap();
    let url = link["url"].as_str().unwrap();
    assert!(
        url.starts_with(&format!("{path}?account=local&expires=")),
        "{url}"
    );
    assert!(!url.contains(&app.token));
    // Authenticated by the link: the (missing) evaluation is looked up, not refused.
    let r = app.anonymous.get(app.url(url)).send().await.unwrap();
    problem(r, StatusCode::NOT_FOUND).await;
    let tampered = [
        url.replace("day.svg", "day.png"),
        url.replace("account=local", "account=north"),
        url.replace("expires=", "expires=9"),
        format!("{}A", url),
    ];
    for bad in tampered {
        let r = app.anonymous.get(app.url(&bad)).send().await.unwrap();
        let p = problem(r, StatusCode::UNAUTHORIZED).await;
        assert!(
            p["detail"].as_str().unwrap().contains("signed link"),
            "{bad}: {p}"
        );
    }
    // Only pictures and files can be signed, for at most an hour.
    for (body, field) in [
        (json!({"path": "/v1/buildings"}), "path"),
        (
            json!({"path": path, "expires_in_seconds": 3601}),
            "expires_in_seconds",
        ),
    ] {
        let p = problem(
            app.post("/v1/links", &body).await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert_eq!(p["field"], field, "{p}");
    }
    let short: Value = app
        .post("/v1/links", &json!({"path": path, "expires_in_seconds": 1}))
        .await
        .json()
        .await
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(2100)).await;
    let r = app
        .anonymous
        .get(app.url(short["url"].as_str().unwrap()))
        .send()
        .await
        .unwrap();
    let p = problem(r, StatusCode::UNAUTHORIZED).await;
    assert!(p["detail"].as_str().unwrap().contains("expired"), "{p}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_message_id_another_account_used_is_a_new_request_never_a_500() {
    let dir = tempfile::tempdir().unwrap();
    let app = spawn_app(&dir.path().join("h.db"), None, ServiceSettings::default()).await;
    let (ok, _, stderr) = heatflex(&app, &["accounts", "create", "north"]);
    assert!(ok, "{stderr}");
    let north = client_with_token(&token(&app, "north", "write"));
    let mine: Value = app
        .post(
            "/v1/buildings",
            &json!({"name": "Villa", "congestion_point": CP}),
        )
        .await
        .json()
        .await
        .unwrap();
    let assign = json!({"account": "north"});
    let r = app
        .put("/v1/congestion-points/ean.871685900012636544", &assign)
        .await;
    assert_eq!(r.status(), StatusCode::CREATED);
    let r = north
        .post(app.url("/v1/buildings"))
        .json(&json!({"name": "Stuga", "congestion_point": "ean.871685900012636544"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    let theirs: Value = r.json().await.unwrap();
    // The same sender (a JSON request names none: "dso") and MessageID in both accounts.
    let mut request = common::flex_request_for(mine["id"].as_str().unwrap());
    let r = app.post("/v1/flex-requests", &request).await;
    assert_eq!(r.status(), StatusCode::CREATED);
    request["building_id"] = theirs["id"].clone();
    request["congestion_point"] = json!("ean.871685900012636544");
    let r = north
        .post(app.url("/v1/flex-requests"))
        .json(&request)
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.status(),
        StatusCode::CREATED,
        "a request of its own, not a replay and not an error"
    );
    let answer: Value = r.json().await.unwrap();
    assert_eq!(answer["response"]["result"], "Accepted", "{answer}");
    app.stop().await;
}
