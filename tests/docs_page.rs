//! The docs page in a real headless Chromium: Swagger UI (vendored, no CDN) renders the API.

mod common;

use heatflex::service::ServiceSettings as ServiceConfig;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn swagger_ui_renders_the_api_in_chromium() {
    let dir = tempfile::tempdir().unwrap();
    let app = common::spawn_app(
        &dir.path().join("heatflex.db"),
        Some(common::shipped_policies()),
        ServiceConfig::default(),
    )
    .await;
    let url = app.url("/docs/");
    let (html, png) = tokio::task::spawn_blocking({
        let dir = dir.path().to_path_buf();
        move || common::browser::dom_and_screenshot(&dir, &url, (1280, 900))
    })
    .await
    .unwrap();
    // Rendered by Swagger UI's JavaScript from the served OpenAPI document.
    assert!(
        html.contains("heatflex API"),
        "title not rendered:\n{}",
        &html[..html.len().min(2000)]
    );
    assert!(
        html.contains("/v1/flex-requests"),
        "operations not rendered"
    );
    // The bearer scheme of the document: Swagger UI offers to enter a token.
    assert!(
        html.contains("btn authorize"),
        "no Authorize button rendered"
    );
    assert!(
        png.len() > 20_000,
        "a rendered page, not a blank one ({} bytes)",
        png.len()
    );
    let _ = std::fs::write(
        common::root().join("target").join("docs-screenshot.png"),
        &png,
    );
    app.stop().await;
}
