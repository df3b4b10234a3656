//! Shared by the black-box tests: the shipped policies (and the training pipeline's smoke run for
//! the one test of it), a server started in-process on 127.0.0.1 port 0 with a fresh database
//! (a SQLite file, or PostgreSQL with `HEATFLEX_TEST_DB=postgres`: `db`) or as its own process,
//! the DSO peer (`peer`) and a headless Chromium (`browser`).

#![allow(dead_code)]

pub mod browser;
pub mod db;
pub mod peer;

use std::path::{Path, PathBuf};
use std::process::Command;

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

/// The shipped policies (`policies/`), which the API tests run on: no training is needed to test
/// the service. They must have been exported for the observation and action spec the code has.
pub fn shipped_policies() -> PathBuf {
    let dir = root().join("policies");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    let current = heatflex_env::spec::PolicySpec::current().hash();
    assert_eq!(
        manifest["spec_hash"], current,
        "policies/ was exported for another observation/action spec: retrain and export"
    );
    dir
}

/// A server on 127.0.0.1:0. `client` sends the admin token the first start made (account
/// `local`); `anonymous` sends no credentials.
pub struct TestApp {
    pub base: String,
    pub db: heatflex::store::DatabaseUrl,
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

/// The in-process servers' warnings and errors (an internal error's reference id and cause) go
/// to the test's captured output, which a failing test prints; `RUST_LOG` widens it.
fn log_to_test_output() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("heatflex=warn"));
    // One subscriber per test process: a second test of the same binary finds it set.
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_test_writer()
        .try_init();
}

/// Where the tests' service clock stands unless a test sets its own: the evening before the
/// reference winter day most tests ask about (15 January 2024 in Stockholm, whose first ISP
/// begins at 23:00 UTC), so their requests lie ahead of it as a DSO's do.
pub const TEST_NOW: &str = "2024-01-14T22:00:00Z";

/// The tests' service clock ([`TEST_NOW`]).
pub fn test_clock() -> heatflex::domain::Clock {
    heatflex::domain::Clock::starting_at(TEST_NOW.parse().unwrap())
}

/// A server on `dir`'s `heatflex.db` with the shipped policies, its clock at `now` (`None`: the
/// tests' clock); a second call on the same folder carries on with the same database.
pub async fn app_at(dir: &tempfile::TempDir, now: Option<&str>) -> TestApp {
    let mut settings = Settings {
        policies: Some(shipped_policies()),
        ..Settings::new(dir.path().join("heatflex.db"))
    };
    if let Some(now) = now {
        settings.service.clock = heatflex::domain::Clock::starting_at(now.parse().unwrap());
    }
    spawn_app_with(settings).await
}

/// A server with the given settings (bound to 127.0.0.1:0 whatever `settings.bind` says; on
/// the test backend's database for the SQLite file `settings.database` names, with the admin
/// token next to that file; on [`test_clock`] unless the settings set a clock).
pub async fn spawn_app_with(mut settings: Settings) -> TestApp {
    log_to_test_output();
    if settings.service.clock == heatflex::domain::Clock::system() {
        settings.service.clock = test_clock();
    }
    settings.bind = "127.0.0.1:0".parse().unwrap();
    let file = settings
        .database
        .sqlite_path()
        .expect("tests name a SQLite file")
        .to_path_buf();
    let token_path = heatflex::startup::admin_token_path(&file);
    settings.database = db::database(&file);
    settings.admin_token_file = Some(token_path.clone());
    let db = settings.database.clone();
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
    let token = std::fs::read_to_string(&token_path)
        .expect("the first start leaves an admin token next to the database")
        .trim()
        .to_owned();
    TestApp {
        base,
        db,
        client: client_with_token(&token),
        anonymous: reqwest::Client::new(),
        token,
        shutdown: Some(tx),
        handle: Some(handle),
    }
}

/// The key of a [`ServerProcess::launch`] environment entry that names the server binary to
/// start in place of this build's (a bench's earlier build).
#[allow(dead_code)]
pub const SERVER_BINARY: &str = "SERVER_BINARY";

/// A bench's second mode: with `BEFORE` (the path of an earlier build's `heatflex` binary) that
/// build's server with the settings of `this`, else `otherwise`; its label and its settings.
#[allow(dead_code)]
pub fn earlier_build_or(
    this: &[(&'static str, String)],
    otherwise: (&'static str, Vec<(&'static str, String)>),
) -> (&'static str, Vec<(&'static str, String)>) {
    match std::env::var("BEFORE") {
        Ok(binary) => {
            let mut env = this.to_vec();
            env.push((SERVER_BINARY, binary));
            ("together, the earlier build", env)
        }
        Err(_) => otherwise,
    }
}

/// Runs the `heatflex` binary against the app's database: success, stdout, stderr.
pub fn heatflex(app: &TestApp, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_heatflex"))
        .args(args)
        .arg("--db")
        .arg(db::db_arg(&app.db))
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8(out.stdout).unwrap(),
        String::from_utf8(out.stderr).unwrap(),
    )
}

/// A token made with `heatflex tokens create`.
pub fn token(app: &TestApp, account: &str, scope: &str) -> String {
    let (ok, stdout, stderr) = heatflex(
        app,
        &["tokens", "create", "--account", account, "--scope", scope],
    );
    assert!(ok, "{stderr}");
    let token = stdout.trim().to_owned();
    assert!(token.starts_with("hf_") && token.len() == 46, "{token}");
    token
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

    /// `GET path`; its JSON answer, which must be a 200.
    pub async fn get_json(&self, path: &str) -> serde_json::Value {
        let r = self.get(path).await;
        assert_eq!(r.status(), reqwest::StatusCode::OK, "GET {path}");
        r.json().await.unwrap()
    }

    /// `POST path` with a JSON body; its JSON answer, which must be a success.
    pub async fn post_json(&self, path: &str, body: &serde_json::Value) -> serde_json::Value {
        let r = self.post(path, body).await;
        assert!(r.status().is_success(), "POST {path}: {}", r.status());
        r.json().await.unwrap()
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

/// The congestion point of the tests' houses.
pub const CP: &str = "ean.871685900012636543";

/// A server started as its own process (the binary, the shipped policies, a SQLite file), so that a
/// test can SIGKILL it or read its memory; `token` is the one its first start wrote.
pub struct ServerProcess {
    pub child: std::process::Child,
    pub base: String,
    pub client: reqwest::Client,
}

/// The parameters of fleet house `n` in the benches: transmission, heat capacity and tank spread
/// around the study's house (deterministic in `n`).
pub fn spread_house(n: usize) -> serde_json::Value {
    let spread = |k: usize, of: usize| (n * k % of) as f64 / (of - 1) as f64;
    serde_json::json!({
        "transmission_w_per_k": 90.0 + 50.0 * spread(7, 11),
        "heat_capacity_j_per_k": 12.0e6 + 10.0e6 * spread(5, 13),
        "tank_volume_m3": 0.5 + 0.5 * spread(3, 7),
    })
}

/// The median of `values` (the mean of the middle two for an even count).
pub fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    let n = values.len();
    if n % 2 == 1 {
        values[n / 2]
    } else {
        (values[n / 2 - 1] + values[n / 2]) / 2.0
    }
}

/// An environment variable parsed, or `default` when it is unset or does not parse (the benches'
/// knobs).
pub fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A process's memory figure from /proc (`VmRSS:` resident now, `VmHWM:` its peak), KiB.
pub fn resident_kib(pid: u32, field: &str) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

/// Registers the peer's DSO ([`peer::DSO`]) at the server `base` for [`CP`], delivering to
/// `endpoint`.
pub async fn register_dso(
    client: &reqwest::Client,
    base: &str,
    dso_key: &heatflex::uftp::keys::PrivateKey,
    endpoint: &str,
) {
    let r = client
        .put(format!("{base}/v1/participants/DSO/{}", peer::DSO))
        .json(
            &serde_json::json!({"public_key": dso_key.public().to_base64(), "endpoint": endpoint,
                                  "congestion_points": [CP]}),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "the DSO registered");
}

/// A free port on 127.0.0.1 (free when asked: bind it soon).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The value of `series` (a metric's name with its labels, as written) in a `/metrics` scrape.
pub fn metric_value(scrape: &str, series: &str) -> Option<f64> {
    scrape.lines().find_map(|l| {
        l.strip_prefix(series)?
            .strip_prefix(' ')?
            .trim()
            .parse()
            .ok()
    })
}

/// Where a server process's log goes: nowhere, or with `SERVER_LOG_DIR` set (a bench's timeline,
/// say) to `server-PORT.log` in that folder.
fn server_log(port: u16) -> std::process::Stdio {
    match std::env::var_os("SERVER_LOG_DIR") {
        Some(dir) => std::fs::File::create(Path::new(&dir).join(format!("server-{port}.log")))
            .expect("SERVER_LOG_DIR: a folder to write the servers' logs into")
            .into(),
        None => std::process::Stdio::null(),
    }
}

impl ServerProcess {
    pub async fn start(db: &Path) -> Self {
        Self::launch(db, free_port(), &[]).await
    }

    /// A server on `port` (so that it can be started again where its peers expect it), with
    /// extra environment variables (its UFTP identity, for one).
    pub async fn launch(db: &Path, port: u16, env: &[(&str, String)]) -> Self {
        let token_path = heatflex::startup::admin_token_path(db);
        Self::launch_on(&db::database(db), &token_path, port, env).await
    }

    /// A server on `db` (one of several replicas on one database, say) that writes the first
    /// start's admin token to `token_path`, or finds it there from an earlier start.
    pub async fn launch_on(
        db: &heatflex::store::DatabaseUrl,
        token_path: &Path,
        port: u16,
        env: &[(&str, String)],
    ) -> Self {
        // A bench compares an earlier build through SERVER_BINARY (not passed on).
        let binary = env
            .iter()
            .find(|(k, _)| *k == SERVER_BINARY)
            .map_or(env!("CARGO_BIN_EXE_heatflex"), |(_, v)| v.as_str());
        let mut child = Command::new(binary)
            .args(["serve", "--bind", &format!("127.0.0.1:{port}"), "--db"])
            .arg(db::db_arg(db))
            .arg("--admin-token-file")
            .arg(token_path)
            .env("HEATFLEX_POLICIES", shipped_policies())
            .env("HEATFLEX_CLOCK_START", TEST_NOW)
            .envs(
                env.iter()
                    .filter(|(k, _)| *k != SERVER_BINARY)
                    .map(|(k, v)| (k, v)),
            )
            .stdout(std::process::Stdio::null())
            .stderr(server_log(port))
            .spawn()
            .unwrap();
        let base = format!("http://127.0.0.1:{port}");
        for _ in 0..300 {
            if reqwest::get(format!("{base}/health")).await.is_ok() {
                let token = std::fs::read_to_string(token_path).expect("the first start's token");
                return Self {
                    child,
                    base,
                    client: client_with_token(token.trim()),
                };
            }
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        }
        let _ = child.kill();
        let _ = child.wait();
        panic!("the server did not start");
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// The samples of `/metrics` whose series starts with `prefix` (the name and its labels up
    /// to the open brace), as written after the prefix.
    pub async fn metric_samples(&self, prefix: &str) -> Vec<String> {
        let text = self
            .client
            .get(self.url("/metrics"))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        text.lines()
            .filter_map(|l| l.strip_prefix(prefix))
            .map(str::to_owned)
            .collect()
    }

    /// `POST path` with a JSON body; the JSON answer, which must be a success.
    pub async fn post_json(&self, path: &str, body: &serde_json::Value) -> serde_json::Value {
        let r = self
            .client
            .post(self.url(path))
            .json(body)
            .send()
            .await
            .unwrap();
        assert!(r.status().is_success(), "POST {path}: {}", r.status());
        r.json().await.unwrap()
    }

    /// `GET path`; its JSON answer.
    pub async fn get_json(&self, path: &str) -> serde_json::Value {
        self.client
            .get(self.url(path))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap()
    }

    /// Registers the test DSO (`peer::DSO`) with its key and the endpoint of its peer process.
    pub async fn register_dso(&self, dso_key: &heatflex::uftp::keys::PrivateKey, endpoint: &str) {
        register_dso(&self.client, &self.base, dso_key, endpoint).await;
    }

    /// Registers a house on [`CP`] and returns its id.
    pub async fn register_building(&self) -> String {
        let building = self
            .post_json(
                "/v1/buildings",
                &serde_json::json!({"name": "Villa", "congestion_point": CP}),
            )
            .await;
        building["id"].as_str().unwrap().to_owned()
    }

    /// Asserts that `GET /v1/{kind}/{id}` finds a record the server acknowledged (waiting as
    /// `Retry-After` says when the account's rate limit answers 429 first).
    pub async fn assert_stored(&self, kind: &str, id: &str) {
        let r = loop {
            let r = self
                .client
                .get(self.url(&format!("/v1/{kind}/{id}")))
                .send()
                .await
                .unwrap();
            match retry_after(&r) {
                Some(wait) => tokio::time::sleep(wait).await,
                None => break r,
            }
        };
        assert_eq!(
            r.status(),
            reqwest::StatusCode::OK,
            "acknowledged {kind} {id} lost"
        );
    }

    /// SIGKILL, and wait for it.
    pub fn kill(&mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        // A failing test must not leave its server running.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The wait a 429 or 503 answer asks for in its `Retry-After` (whole seconds); `None` for any
/// other answer.
pub fn retry_after(r: &reqwest::Response) -> Option<std::time::Duration> {
    let status = r.status().as_u16();
    (status == 429 || status == 503).then(|| {
        let seconds = r.headers()["retry-after"]
            .to_str()
            .unwrap()
            .parse()
            .unwrap();
        std::time::Duration::from_secs(seconds)
    })
}

/// A FlexRequest for a building's 15 January 2024 evening (unique message id, expiring in 2 h).
pub fn flex_request_for(building: &str) -> serde_json::Value {
    let expires = chrono::Utc::now() + chrono::Duration::hours(2);
    serde_json::json!({
        "message_id": uuid::Uuid::new_v4().to_string(),
        "conversation_id": uuid::Uuid::new_v4().to_string(),
        "period": "2024-01-15", "isp_duration": "PT15M", "time_zone": "Europe/Stockholm",
        "congestion_point": CP, "revision": 1, "expiration_date_time": expires.to_rfc3339(),
        "building_id": building,
        "isps": [{"disposition": "Requested", "min_power": -3000, "max_power": -500, "start": 69, "duration": 16}]
    })
}

/// A connection pool on a test's database, for checks of what was written.
pub async fn raw_pool(db: &heatflex::store::DatabaseUrl) -> sqlx::AnyPool {
    sqlx::any::install_default_drivers();
    sqlx::AnyPool::connect(&db.connection_string())
        .await
        .unwrap()
}

/// The number of rows of a table.
pub async fn count_rows(db: &heatflex::store::DatabaseUrl, table: &str) -> i64 {
    let pool = raw_pool(db).await;
    let n: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM {table}"))
        .fetch_one(&pool)
        .await
        .unwrap();
    pool.close().await;
    n
}
