//! Native UFTP (Shapeshifter 3.1.0): heatflex as an aggregator (AGR) participant. DSOs POST
//! signed messages to `/shapeshifter/api/v3/message`; heatflex verifies them against its
//! participant registry, answers HTTP 200 at once and replies later with its own signed POSTs,
//! which an outbox delivers in order per peer with retries. FlexRequests and FlexOrders become
//! the same service calls as the JSON API's, so their offers and orders are the same records.

pub mod agent;
pub mod day_ahead;
pub mod endpoint;
pub mod messages;
pub mod metering;
pub mod xml;

/// The signing keys (kept where the participant rules are; named here for UFTP users).
pub use crate::domain::keys;

use std::sync::Arc;

use axum::extract::FromRef;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::service::Services;

/// What the UFTP face shares: the use cases and the running participant.
#[derive(Clone)]
pub struct UftpState {
    pub services: Services,
    /// `None` when UFTP is not configured (the endpoint answers 503).
    pub agent: Option<Arc<agent::Agent>>,
}

/// The UFTP endpoint's route, for an application state `S` the UFTP state can be taken from.
pub fn router<S>() -> OpenApiRouter<S>
where
    S: Clone + Send + Sync + 'static,
    UftpState: FromRef<S>,
{
    OpenApiRouter::new().routes(routes!(endpoint::receive))
}
