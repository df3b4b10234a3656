//! Shared by the black-box tests: flexibility policies made by the real training pipeline (a
//! smoke run of train.py + export.py, built once and reused while the spec is unchanged), and a
//! server started in-process on 127.0.0.1 port 0 with a fresh SQLite file.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};

use heatflex::config::Settings;
use heatflex::service::ServiceSettings;
use heatflex::startup::Application;

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

pub fn venv_python() -> PathBuf {
    let mut dir = root();
    loop {
        let candidate = dir.join(".venv/bin/python");
        if candidate.is_file() {
            return candidate;
        }
        assert!(dir.pop(), "no .venv: run ./scripts/setup.sh");
    }
}

/// Runs the smoke training and export into `out` (policies in `out/policies`).
pub fn smoke_train_and_export(out: &Path) -> PathBuf {
    let python = venv_python();
    let run = out.join("run");
    let policies = out.join("policies");
    let status = Command::new(&python)
        .arg(root().join("training/train.py"))
        .args(["--smoke", "--jobs", "2", "--out"])
        .arg(&run)
        .status()
        .unwrap();
    assert!(status.success(), "smoke training");
    let status = Command::new(&python)
        .arg(root().join("training/export.py"))
        .arg("--run")
        .arg(&run)
        .arg("--out")
        .arg(&policies)
        .args(["--command", "python training/train.py --smoke"])
        .status()
        .unwrap();
    assert!(status.success(), "export");
    policies
}

/// Flexibility-capable policies for API tests, from the smoke pipeline (cached per spec hash).
pub fn smoke_policies() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    static LOCK: Mutex<()> = Mutex::new(());
    DIR.get_or_init(|| {
        let _guard = LOCK.lock().unwrap();
        let hash = heatflex_env::spec::PolicySpec::current().hash();
        let dir = root()
            .join("target")
            .join("test-policies")
            .join(&hash[..16]);
        let policies = dir.join("policies");
        if !policies.join("manifest.json").is_file() {
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            smoke_train_and_export(&dir);
        }
        policies
    })
    .clone()
}

/// A server on 127.0.0.1:0. `client` sends the admin token the first start made (account
/// `local`); `anonymous` sends no credentials.
pub struct TestApp {
    pub base: String,
    pub db: PathBuf,
    pub client: reqwest::Client,
    pub anonymous: reqwest::Client,
    /// The first start's admin token of account `local`.
    pub token: String,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    handle: Option<tokio::task::JoinHandle<()>>,
}

pub async fn spawn_app(db: &Path, policies: Option<PathBuf>, service: ServiceSettings) -> TestApp {
    spawn_app_with(Settings {
        policies,
        service,
        ..Settings::new(db.to_path_buf())
    })
    .await
}

/// A server with the given settings (bound to 127.0.0.1:0 whatever `settings.bind` says).
pub async fn spawn_app_with(mut settings: Settings) -> TestApp {
    settings.bind = "127.0.0.1:0".parse().unwrap();
    let db = settings.database.clone();
    let db = db.as_path();
    let app = Application::build(settings).await.expect("application");
    let listener = tokio::net::TcpListener::bind(app.settings.bind)
        .await
        .unwrap();
    let base = format!("http://{}", listener.local_addr().unwrap());
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = tokio::spawn(async move {
        app.run_until_stopped(listener, async {
            let _ = rx.await;
        })
        .await
        .unwrap();
    });
    let token = std::fs::read_to_string(heatflex::startup::admin_token_path(db))
        .expect("the first start leaves an admin token next to the database")
        .trim()
        .to_owned();
    TestApp {
        base,
        db: db.to_path_buf(),
        client: client_with_token(&token),
        anonymous: reqwest::Client::new(),
        token,
        shutdown: Some(tx),
        handle: Some(handle),
    }
}

/// A client that sends `Authorization: Bearer <token>` with every request.
pub fn client_with_token(token: &str) -> reqwest::Client {
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {token}").parse().unwrap(),
    );
    reqwest::Client::builder()
        .default_headers(headers)
        .build()
        .unwrap()
}

impl TestApp {
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn post(&self, path: &str, body: &serde_json::Value) -> reqwest::Response {
        self.client
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .unwrap()
    }

    pub async fn put(&self, path: &str, body: &serde_json::Value) -> reqwest::Response {
        self.client
            .put(self.url(path))
            .json(body)
            .send()
            .await
            .unwrap()
    }

    pub async fn patch(&self, path: &str, body: &serde_json::Value) -> reqwest::Response {
        self.client
            .patch(self.url(path))
            .json(body)
            .send()
            .await
            .unwrap()
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    /// Stops the server gracefully and waits for it.
    pub async fn stop(mut self) {
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        if let Some(h) = self.handle.take() {
            h.await.unwrap();
        }
    }
}

/// A service clock that reads noon UTC of 14 January next year, and the day after it: "tomorrow"
/// is then a winter day with heating load to shift, whenever the tests run.
pub fn winter_tomorrow() -> (heatflex::domain::Clock, chrono::NaiveDate) {
    use chrono::{Datelike, NaiveDate, TimeZone, Utc};
    let year = Utc::now().year() + 1;
    let noon = Utc.with_ymd_and_hms(year, 1, 14, 12, 0, 0).unwrap();
    (
        heatflex::domain::Clock::starting_at(noon),
        NaiveDate::from_ymd_opt(year, 1, 15).unwrap(),
    )
}
