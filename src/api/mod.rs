//! The HTTP API: axum router, OpenAPI document (utoipa, generated from the wire types and
//! handlers), the Swagger UI at `/docs/`, and the server with graceful shutdown.

pub mod evaluations;
pub mod extract;
pub mod handlers;
pub mod participants;
pub mod problem;
pub mod wire;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use axum::extract::DefaultBodyLimit;
use heatflex_house::Dataset;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

use crate::controllers::Controllers;
use crate::flex::offers::Pricing;
use crate::flex::twin::TwinSettings;
use crate::store::Store;
use crate::uftp;
use crate::uftp::agent::{Agent, ParticipantSeed, UftpSettings};

/// Default limit of a request body (bytes).
pub const DEFAULT_BODY_LIMIT_BYTES: usize = 256 * 1024;
static BODY_LIMIT: AtomicUsize = AtomicUsize::new(DEFAULT_BODY_LIMIT_BYTES);

/// The body limit in force.
pub fn body_limit() -> usize {
    BODY_LIMIT.load(Ordering::Relaxed)
}

/// Settings of the service.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServiceConfig {
    pub twin: TwinSettings,
    pub pricing: Pricing,
    /// An offer is valid this long (and never past the request's expiration).
    pub offer_validity_minutes: i64,
    pub body_limit_bytes: usize,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            twin: TwinSettings::default(),
            pricing: Pricing::default(),
            offer_validity_minutes: 60,
            body_limit_bytes: DEFAULT_BODY_LIMIT_BYTES,
        }
    }
}

/// What every handler shares.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub data: Arc<Dataset>,
    pub controllers: Arc<Controllers>,
    pub config: ServiceConfig,
    pub jobs: Arc<evaluations::Jobs>,
    /// The UFTP participant, when configured.
    pub uftp: Option<Arc<Agent>>,
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "heatflex API",
        description = "Flexibility of heat-pump-heated homes for aggregators: D-prognoses, UFTP FlexRequests answered with FlexOffers whose options carry simulated comfort, cost, CO2 and energy trade-offs, and FlexOrders.",
        license(name = "MIT OR Apache-2.0")
    ),
    tags(
        (name = "buildings", description = "The houses heatflex keeps a twin of"),
        (name = "policies", description = "Controllers: the rule-based benchmark and the trained PPO policies"),
        (name = "d-prognoses", description = "Baseline demand per ISP"),
        (name = "flexibility", description = "FlexRequest → FlexOffer → FlexOrder"),
        (name = "evaluations", description = "Season evaluations: KPI tables, trade-off regressions, plots"),
        (name = "uftp", description = "Native UFTP 3.1.0 as an aggregator: the signed-message endpoint, the participant registry, the message log"),
        (name = "ops", description = "Health")
    )
)]
struct ApiDoc;

fn api_router() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(handlers::health))
        .routes(routes!(handlers::create_building, handlers::list_buildings))
        .routes(routes!(handlers::get_building))
        .routes(routes!(handlers::list_policies))
        .routes(routes!(handlers::create_prognosis))
        .routes(routes!(handlers::get_prognosis))
        .routes(routes!(handlers::create_flex_request))
        .routes(routes!(handlers::get_flex_request))
        .routes(routes!(handlers::get_offer))
        .routes(routes!(handlers::create_order))
        .routes(routes!(handlers::get_order))
        .routes(routes!(evaluations::create_evaluation))
        .routes(routes!(
            evaluations::get_evaluation,
            evaluations::cancel_evaluation
        ))
        .routes(routes!(evaluations::evaluation_file))
        .routes(routes!(evaluations::evaluation_plot))
        .routes(routes!(uftp::endpoint::receive))
        .routes(routes!(participants::list_participants))
        .routes(routes!(
            participants::put_participant,
            participants::get_participant,
            participants::delete_participant
        ))
        .routes(routes!(participants::list_messages))
}

/// The OpenAPI document the service serves (also committed as `openapi/openapi.json`).
pub fn openapi_json() -> String {
    let (_, api) = api_router().split_for_parts();
    api.to_pretty_json().expect("the document serialises")
}

/// The complete application.
pub fn router(state: AppState) -> axum::Router {
    BODY_LIMIT.store(state.config.body_limit_bytes, Ordering::Relaxed);
    let (router, api) = api_router().split_for_parts();
    router
        .merge(SwaggerUi::new("/docs").url("/api-docs/openapi.json", api))
        .layer(DefaultBodyLimit::max(state.config.body_limit_bytes))
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(state)
}

/// Where and how to serve.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub bind: SocketAddr,
    pub db: PathBuf,
    pub policies: Option<PathBuf>,
    pub config: ServiceConfig,
    /// heatflex as a UFTP participant (the endpoint answers 503 without it).
    pub uftp: Option<UftpSettings>,
    /// Participants registered (or updated) at start.
    pub participants: Vec<ParticipantSeed>,
}

/// Builds the state: opens and migrates the database, loads data and policies.
pub async fn state(options: &ServeOptions) -> anyhow::Result<AppState> {
    let store = Store::open(&options.db)
        .await
        .map_err(|e| anyhow::anyhow!("database {}: {e}", options.db.display()))?;
    let data = Arc::new(Dataset::embedded()?);
    let controllers = Arc::new(Controllers::discover(options.policies.as_deref())?);
    let interrupted = store.fail_unfinished_evaluations().await?;
    if interrupted > 0 {
        tracing::warn!(
            interrupted,
            "evaluations left unfinished by the last run are marked failed"
        );
    }
    for p in &options.participants {
        store
            .upsert_participant(&p.domain, &p.role, p.public_key.trim(), &p.endpoint)
            .await?;
    }
    let uftp = options
        .uftp
        .clone()
        .map(|settings| Agent::new(settings).map(Arc::new))
        .transpose()?;
    Ok(AppState {
        store,
        data,
        controllers,
        config: options.config,
        jobs: Arc::new(evaluations::Jobs::new()),
        uftp,
    })
}

/// Serves on an already bound listener until `shutdown` completes.
pub async fn serve_on(
    listener: tokio::net::TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> anyhow::Result<()> {
    let store = state.store.clone();
    let outbox = match &state.uftp {
        Some(_) => {
            let resumed = uftp::agent::resume(&state).await?;
            if resumed > 0 {
                tracing::info!(
                    resumed,
                    "UFTP messages received before the restart are processed again"
                );
            }
            Some(tokio::spawn(uftp::agent::run_outbox(state.clone())))
        }
        None => None,
    };
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown)
        .await?;
    if let Some(outbox) = outbox {
        outbox.abort();
    }
    store.close().await;
    Ok(())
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
