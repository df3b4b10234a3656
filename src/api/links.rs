//! Short-lived signed links (`/v1/links`): how a browser opens an offer's page or gets an
//! evaluation's or an offer's pictures and files (`<img src>`, a download) without a long-lived
//! token in a URL.

use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::caller::Reader;
use crate::http::extract::ValidJson;
use crate::http::problem::{AppError, Problem};
use crate::service::SignedLink;

/// Seconds a link lives when the request does not say.
const DEFAULT_LINK_SECONDS: i64 = 300;

/// What to link to.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewLink {
    /// A GET path of the caller's account that a browser loads: `/v1/evaluations/{id}/{file}`,
    /// `/v1/evaluations/{id}/plots/{file}`, `/v1/flex-offers/{id}` (the offer's page) or
    /// `/v1/flex-offers/{id}/{file}` (`plot.svg`, `plot.png`).
    #[schema(
        example = "/v1/evaluations/6f1c0a9e-0000-4000-8000-000000000000/plots/day.svg",
        pattern = r"^/v1/(evaluations/[A-Za-z0-9._-]{1,128}/(plots/)?[A-Za-z0-9._-]{1,128}|flex-offers/[A-Za-z0-9._-]{1,128}(/[A-Za-z0-9._-]{1,128})?)$"
    )]
    pub path: String,
    /// Lifetime in seconds, 1..=3600 (default 300).
    #[serde(default)]
    #[schema(minimum = 1, maximum = 3600)]
    pub expires_in_seconds: Option<i64>,
}

/// A link that works without a token until it expires, for that path and account only, read-only.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Link {
    /// Path and query to append to the server's base URL.
    pub url: String,
    #[schema(value_type = String, format = DateTime)]
    pub expires_at: chrono::DateTime<chrono::Utc>,
}

impl From<SignedLink> for Link {
    fn from(l: SignedLink) -> Self {
        Self {
            url: l.url,
            expires_at: l.expires_at,
        }
    }
}

/// Sign a link to one of the caller's pictures or files (`read` scope suffices).
#[utoipa::path(post, path = "/v1/links", tag = "ops", request_body = NewLink,
    responses((status = 201, body = Link),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn create_link(
    State(state): State<AppState>,
    Reader(caller): Reader,
    ValidJson(body): ValidJson<NewLink>,
) -> Result<(StatusCode, Json<Link>), AppError> {
    let link = state.services.sign_link(
        &caller,
        &body.path,
        body.expires_in_seconds.unwrap_or(DEFAULT_LINK_SECONDS),
    )?;
    Ok((StatusCode::CREATED, Json(link.into())))
}
