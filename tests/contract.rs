//! The API against its own OpenAPI document: schemathesis (pinned in requirements.txt, configured
//! by the committed `schemathesis.toml`) runs every operation, with its coverage, fuzzing and
//! stateful phases (the document's links), against the real server on loopback with an admin
//! token, and every check but use-after-free (see schemathesis.toml) must pass. The short form
//! runs here; `scripts/contract.sh` runs the long one (`HEATFLEX_CONTRACT_EXAMPLES`,
//! `HEATFLEX_CONTRACT_SECONDS`).

mod common;

use std::process::Command;

use common::{root, spawn_app_with, venv_python};
use heatflex::config::Settings;
use heatflex::domain::keys::PrivateKey;
use heatflex::uftp::agent::UftpSettings;

fn setting(name: &str, default: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| default.to_owned())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn schemathesis_finds_no_failure_in_any_operation() {
    let dir = tempfile::tempdir().unwrap();
    // With UFTP configured, so that its endpoint answers messages instead of 503.
    let app = spawn_app_with(Settings {
        uftp: Some(UftpSettings {
            domain: "agr.heatflex.test".into(),
            signing_key: PrivateKey::generate(),
            retry: Default::default(),
            rate_limit: heatflex::uftp::agent::DEFAULT_RATE_LIMIT,
            timestamp_window: heatflex::uftp::agent::DEFAULT_TIMESTAMP_WINDOW,
            lease: heatflex::uftp::agent::DEFAULT_LEASE,
        }),
        ..Settings::new(dir.path().join("h.db"))
    })
    .await;
    let schemathesis = venv_python().with_file_name("schemathesis");
    let examples = setting("HEATFLEX_CONTRACT_EXAMPLES", "10");
    let seconds = setting("HEATFLEX_CONTRACT_SECONDS", "120");
    let seed = setting("HEATFLEX_CONTRACT_SEED", "20261217");
    let report = dir.path().join("schemathesis");
    let app_url = app.url("/api-docs/openapi.json");
    let token = app.token.clone();
    let out = tokio::task::spawn_blocking(move || {
        Command::new(schemathesis)
            .arg("--no-color")
            .arg("--config-file")
            .arg(root().join("schemathesis.toml"))
            .arg("run")
            .arg(app_url)
            // All checks but use-after-free (why: schemathesis.toml, docs/api.md).
            .args(["--checks", "all", "--exclude-checks", "use_after_free"])
            .args(["--workers", "1"])
            .args(["--max-examples", &examples, "--max-time", &seconds])
            .args(["--seed", &seed, "--generation-database", "none"])
            .arg("--header")
            .arg(format!("Authorization: Bearer {token}"))
            .arg("--report-dir")
            .arg(report)
            .output()
            .unwrap()
    })
    .await
    .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary = stdout
        .lines()
        .rev()
        .take(40)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect::<Vec<_>>()
        .join("\n");
    println!("{summary}");
    assert!(
        out.status.success(),
        "schemathesis failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("Tested: "), "{stdout}");
    app.stop().await;
}
