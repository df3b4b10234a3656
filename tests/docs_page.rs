//! The docs page in a real headless Chromium: Swagger UI (vendored, no CDN) renders the API.

mod common;

use std::process::Command;

use heatflex::service::ServiceSettings as ServiceConfig;

fn chromium() -> std::path::PathBuf {
    for candidate in ["/usr/bin/chromium", "/usr/bin/chromium-browser"] {
        if std::path::Path::new(candidate).is_file() {
            return candidate.into();
        }
    }
    panic!("Chromium is not installed (apt-get install chromium; .ci/run does it)");
}

fn headless(profile: &std::path::Path) -> Command {
    let mut cmd = Command::new(chromium());
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--virtual-time-budget=8000",
        "--window-size=1280,900",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    cmd
}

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
    let (shot, profile_a, profile_b) = (
        dir.path().join("docs.png"),
        dir.path().join("a"),
        dir.path().join("b"),
    );
    let (url2, shot2) = (url.clone(), shot.clone());
    let (dom, screenshot) = tokio::task::spawn_blocking(move || {
        let dom = headless(&profile_a)
            .arg("--dump-dom")
            .arg(&url)
            .output()
            .unwrap();
        let screenshot = headless(&profile_b)
            .arg(format!("--screenshot={}", shot2.display()))
            .arg(&url2)
            .output()
            .unwrap();
        (dom, screenshot)
    })
    .await
    .unwrap();
    assert!(
        dom.status.success(),
        "{}",
        String::from_utf8_lossy(&dom.stderr)
    );
    let html = String::from_utf8_lossy(&dom.stdout);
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
        screenshot.status.success(),
        "{}",
        String::from_utf8_lossy(&screenshot.stderr)
    );
    let png = std::fs::read(&shot).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        png.len() > 20_000,
        "a rendered page, not a blank one ({} bytes)",
        png.len()
    );
    let keep = common::root().join("target").join("docs-screenshot.png");
    let _ = std::fs::copy(&shot, keep);
    app.stop().await;
}
