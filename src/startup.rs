//! Builds the application from its settings (store, data, policies, the routers of both faces,
//! the background workers) and runs it until it is told to stop.

use std::sync::Arc;

use axum::extract::{DefaultBodyLimit, FromRef};
use heatflex_house::Dataset;
use utoipa_axum::router::OpenApiRouter;
use utoipa_swagger_ui::SwaggerUi;

use crate::config::Settings;
use crate::controllers::Controllers;
use crate::http::rate_limit::{KeyedBuckets, RateLimit};
use crate::service::Services;
use crate::store::{Accounts, Store, UftpLog};
use crate::uftp::UftpState;
use crate::uftp::agent::Agent;
use crate::{api, http, uftp, workers};

/// The state of the whole application; each face takes its own part of it.
#[derive(Clone)]
pub struct AppState {
    pub services: Services,
    /// The UFTP participant, when configured.
    pub uftp: Option<Arc<Agent>>,
    /// Requests per account on the JSON API.
    pub account_requests: Arc<KeyedBuckets>,
    /// Requests per gateway token on the JSON API.
    pub gateway_requests: Arc<KeyedBuckets>,
}

impl FromRef<AppState> for api::AppState {
    fn from_ref(s: &AppState) -> Self {
        Self {
            services: s.services.clone(),
            account_requests: Arc::clone(&s.account_requests),
            gateway_requests: Arc::clone(&s.gateway_requests),
        }
    }
}

impl FromRef<AppState> for UftpState {
    fn from_ref(s: &AppState) -> Self {
        Self {
            services: s.services.clone(),
            agent: s.uftp.clone(),
        }
    }
}

/// The routes of both faces, with their OpenAPI document.
fn routes() -> OpenApiRouter<AppState> {
    api::router().merge(uftp::router())
}

/// The OpenAPI document the service serves (also committed as `openapi/openapi.json`).
pub fn openapi_json() -> String {
    let (_, document) = finished_routes();
    serde_json::to_string_pretty(&document).expect("JSON")
}

/// The router and its finished document (as JSON), from one build of the routes.
fn finished_routes() -> (axum::Router<AppState>, serde_json::Value) {
    let (router, mut api) = routes().split_for_parts();
    api::document::finish(&mut api);
    (router, api::document::to_json(&api))
}

/// The complete HTTP application for a state.
pub fn router(state: AppState, settings: &Settings) -> axum::Router {
    http::set_body_limit(settings.limits.body_limit_bytes);
    let (router, document) = finished_routes();
    let authenticate = axum::middleware::from_fn_with_state(
        api::AppState::from_ref(&state),
        api::caller::authenticate,
    );
    router
        .merge(SwaggerUi::new("/docs").external_url_unchecked("/api-docs/openapi.json", document))
        .layer(axum::middleware::from_fn(http::refuse_nul_in_path))
        .layer(authenticate)
        .layer(axum::middleware::from_fn(http::record_metrics))
        .layer(DefaultBodyLimit::max(settings.limits.body_limit_bytes))
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}

/// A built application: its state and settings, ready to serve.
pub struct Application {
    pub state: AppState,
    pub settings: Settings,
    /// The store itself, closed when the application stops.
    store: Store,
}

impl Application {
    /// Opens and migrates the database, loads data and policies, registers the configured
    /// participants.
    pub async fn build(mut settings: Settings) -> anyhow::Result<Self> {
        crate::telemetry::install();
        let store = Store::open(&settings.database)
            .await
            .map_err(|e| anyhow::anyhow!("database {}: {e}", settings.database))?;
        if let Some(asked) = settings.clock_request {
            let (anchor, new) = store.clock_anchor(asked.start, asked.speed).await?;
            settings.service.clock =
                crate::domain::Clock::anchored(anchor, asked.start, asked.speed);
            tracing::info!(
                start = %asked.start,
                speed = asked.speed,
                now = %settings.service.clock.now(),
                "service clock {}",
                if new { "started" } else { "carried on from its stored anchor" }
            );
        }
        // The service's timers run on its clock; a fast clock's leases keep a floor of system
        // time (`Clock::lease_span`).
        let clock = settings.service.clock;
        let store = store.on_clock(clock);
        settings.service.jobs.lease = clock.lease_span(settings.service.jobs.lease);
        if let Some(uftp) = settings.uftp.as_mut() {
            uftp.lease = clock.lease_span(uftp.lease);
        }
        let data = Arc::new(Dataset::embedded()?);
        let controllers = Arc::new(Controllers::discover(settings.policies.as_deref())?);
        for p in &settings.participants {
            store
                .upsert_participant(&crate::domain::participant::ParticipantEntry {
                    public_key: p.public_key.trim().to_owned(),
                    ..p.clone()
                })
                .await?;
        }
        let agent = settings
            .uftp
            .clone()
            .map(|s| Agent::new(s).map(Arc::new))
            .transpose()?;
        let services = Services::new(
            Arc::new(store.clone()),
            data,
            controllers,
            settings.service,
            store.link_key().await?,
        );
        match settings.admin_token_path() {
            Some(path) => {
                if let Some(secret) = services.first_admin_token().await? {
                    write_owner_only(&path, secret.reveal()).map_err(|e| {
                        anyhow::anyhow!("writing the first admin token to {}: {e}", path.display())
                    })?;
                    tracing::warn!(
                        file = %path.display(),
                        "first start: an operator token of account `local` was made and written to this file (owner-only); send it as `Authorization: Bearer <token>`"
                    );
                }
            }
            None => {
                if services.db.token_count().await? == 0 {
                    tracing::warn!(
                        "no API token exists and no admin token file is set: make one with `heatflex tokens create --account local --scope operator`"
                    );
                }
            }
        }
        Ok(Self {
            state: AppState {
                services,
                uftp: agent,
                account_requests: Arc::new(KeyedBuckets::new(settings.limits.account_requests)),
                gateway_requests: Arc::new(KeyedBuckets::new(RateLimit {
                    per_second: settings.limits.gateway_requests.per_second
                        * settings.service.clock.speed(),
                    ..settings.limits.gateway_requests
                })),
            },
            settings,
            store,
        })
    }

    /// Serves on an already bound listener until `shutdown` completes; the background workers
    /// (evaluations, the UFTP outbox) run alongside and stop with it.
    pub async fn run_until_stopped(
        self,
        listener: tokio::net::TcpListener,
        shutdown: impl std::future::Future<Output = ()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let workers = workers::start(
            self.state.services.clone(),
            UftpState::from_ref(&self.state),
        );
        let checkpoints = tokio::spawn(self.store.clone().run_checkpoints());
        let retention = tokio::spawn(self.state.services.clone().run_history_retention());
        axum::serve(listener, router(self.state, &self.settings))
            .with_graceful_shutdown(shutdown)
            .await?;
        workers.stop();
        checkpoints.abort();
        retention.abort();
        self.store.close().await;
        Ok(())
    }
}

pub use crate::config::admin_token_path;

/// Writes a secret to a file only its owner can read (mode 0600, also when it existed).
fn write_owner_only(path: &std::path::Path, secret: &str) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)?;
    file.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    writeln!(file, "{secret}")
}

/// Resolves on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
    tracing::info!("shutting down");
}
