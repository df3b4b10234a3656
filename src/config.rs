//! The settings of a running service, one tree read once at start (CLI flags and environment,
//! `cli.rs`) and passed down: where to listen, the database, the policies, how the twin and the
//! offers behave, request limits, and heatflex's UFTP identity with the participants it knows.

use std::net::SocketAddr;
use std::path::PathBuf;

use crate::http::DEFAULT_BODY_LIMIT_BYTES;
use crate::http::rate_limit::RateLimit;
use crate::service::ServiceSettings;
use crate::store::DatabaseUrl;
use crate::uftp::agent::{ParticipantSeed, UftpSettings};

/// Limits of the HTTP faces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest accepted request body (bytes), JSON and UFTP alike.
    pub body_limit_bytes: usize,
    /// Requests per account on the JSON API (a token bucket per account and process; 429 with
    /// `Retry-After` when it is empty).
    pub account_requests: RateLimit,
    /// Requests per gateway token (a bucket per building's gateway and process, instead of the
    /// account's): a fleet's telemetry does not spend its account's API budget, and one gateway
    /// cannot spend its neighbours'.
    pub gateway_requests: RateLimit,
}

/// The JSON API's default per account: 200 requests a second, bursts of 1,000 (a day-ahead
/// round of D-prognoses for a large fleet fits; a flood does not).
pub const DEFAULT_ACCOUNT_REQUESTS: RateLimit = RateLimit {
    per_second: 200.0,
    burst: 1000.0,
};

/// A gateway's default: one request a second of the service's clock, bursts of 60 (a gateway
/// posts every minute or control step, long-polls at most once a minute and reports up to four
/// statuses an instruction; one back from an hour offline sends its twelve instructions'
/// statuses at once). The rate runs on the service's clock: at `--clock-speed K` a gateway
/// following it sends K times as often in real time, and may.
pub const DEFAULT_GATEWAY_REQUESTS: RateLimit = RateLimit {
    per_second: 1.0,
    burst: 60.0,
};

impl Default for Limits {
    fn default() -> Self {
        Self {
            body_limit_bytes: DEFAULT_BODY_LIMIT_BYTES,
            account_requests: DEFAULT_ACCOUNT_REQUESTS,
            gateway_requests: DEFAULT_GATEWAY_REQUESTS,
        }
    }
}

/// Everything a server is started with.
#[derive(Debug, Clone)]
pub struct Settings {
    pub bind: SocketAddr,
    /// The database: a SQLite file or PostgreSQL (migrated on start).
    pub database: DatabaseUrl,
    /// Where the first start writes its admin token (`None`: next to a SQLite file; none is made
    /// on PostgreSQL).
    pub admin_token_file: Option<PathBuf>,
    /// The policy folder (`None`: the shipped `policies/`).
    pub policies: Option<PathBuf>,
    pub service: ServiceSettings,
    pub limits: Limits,
    /// heatflex as a UFTP participant (the endpoint answers 503 without it).
    pub uftp: Option<UftpSettings>,
    /// Participants registered (or updated) at start.
    pub participants: Vec<ParticipantSeed>,
    /// A service clock to start at an instant and run at a speed, anchored in the database so a
    /// restart or a replica carries on from it (`None`: `service.clock` as it is).
    pub clock_request: Option<ClockRequest>,
}

/// `--clock-start` and `--clock-speed`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockRequest {
    pub start: chrono::DateTime<chrono::Utc>,
    pub speed: f64,
}

impl Settings {
    /// Loopback on port 8080 with `database`, the shipped policies and the default behaviour.
    pub fn new(database: impl Into<DatabaseUrl>) -> Self {
        Self {
            bind: SocketAddr::from(([127, 0, 0, 1], 8080)),
            database: database.into(),
            admin_token_file: None,
            policies: None,
            service: ServiceSettings::default(),
            limits: Limits::default(),
            uftp: None,
            participants: Vec::new(),
            clock_request: None,
        }
    }

    /// Where the first start leaves its admin token, if anywhere.
    pub fn admin_token_path(&self) -> Option<PathBuf> {
        self.admin_token_file
            .clone()
            .or_else(|| self.database.sqlite_path().map(admin_token_path))
    }
}

/// Where the first start of a SQLite database leaves its admin token: next to the database file
/// (`heatflex.db` → `heatflex.admin-token`).
pub fn admin_token_path(database: &std::path::Path) -> PathBuf {
    database.with_extension("admin-token")
}
