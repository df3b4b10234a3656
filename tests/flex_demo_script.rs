//! `scripts/flex-demo.sh` (the README's walk-through) against a running server: it finds the
//! server's first-start admin token next to the database (as after `./scripts/run.sh`), registers
//! three houses, answers a FlexRequest with an offer and orders its cheapest option.

mod common;

use std::process::Command;

use heatflex::service::ServiceSettings;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_flex_demo_runs_with_the_token_the_first_start_wrote() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("heatflex.db");
    let app = common::spawn_app(
        &db,
        Some(common::shipped_policies()),
        ServiceSettings::default(),
    )
    .await;
    let base = app.base.clone();
    let out = tokio::task::spawn_blocking(move || {
        Command::new(common::root().join("scripts/flex-demo.sh"))
            .arg(base)
            .env("HEATFLEX_DB", db)
            .env_remove("HEATFLEX_TOKEN")
            // A winter day of the reference year: "tomorrow" depends on when the tests run.
            .env("PERIOD", "2024-01-15")
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{stdout}");
    assert!(stdout.contains("Accepted"), "{stdout}");
    // Each option says what it changes besides the requested ISPs and what it leaves borrowed;
    // at least one lists its recovery after the window, kept inside the 1.5 kW bound.
    assert!(stdout.contains(" after it (peak"), "{stdout}");
    assert!(stdout.contains("valued"), "{stdout}");
    assert!(
        stdout
            .lines()
            .filter(|l| l.contains(" after it (peak"))
            .any(|l| !l.contains(" 0 after it")),
        "{stdout}"
    );
    assert!(stdout.contains("== ordered option-"), "{stdout}");
    // The printed page link opens the offer's page without a token.
    let page = stdout
        .lines()
        .find_map(|l| {
            l.split_once("for an hour: ")
                .map(|(_, url)| url.trim().to_owned())
        })
        .expect("a page link");
    let html = reqwest::Client::new()
        .get(&page)
        .header("accept", "text/html")
        .send()
        .await
        .unwrap();
    assert_eq!(html.status(), reqwest::StatusCode::OK, "{page}");
    assert!(
        html.text()
            .await
            .unwrap()
            .contains("<table id=\"options\">")
    );
    app.stop().await;
}
