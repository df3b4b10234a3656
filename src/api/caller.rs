//! Who a JSON API call acts for. A middleware authenticates every `/v1/*` request before any
//! other extractor runs (a bearer token, or a signed link to a picture or file), so that an
//! unauthenticated call gets 401 whatever else is wrong with it; the extractors then check the
//! scope the handler needs (403) and hand the account to the service, which scopes every read and
//! write by it.

use axum::extract::{FromRequestParts, Query, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderValue, Method, Uri, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::Deserialize;

use super::AppState;
use crate::domain::Owner;
use crate::domain::access::{Principal, Scope};
use crate::http::problem::AppError;
use crate::service::Services;

/// Whether a path needs credentials: the JSON API under `/v1/` and the operators' metrics.
/// `/health`, the docs page and the OpenAPI document stay open; UFTP messages carry signatures.
pub fn needs_credentials(path: &str) -> bool {
    path.starts_with("/v1/") || path == "/metrics"
}

/// Authenticates the requests that need credentials and leaves their [`Principal`] in the
/// request's extensions.
pub async fn authenticate(
    State(state): State<AppState>,
    mut request: Request,
    next: Next,
) -> Response {
    if !needs_credentials(request.uri().path()) {
        return next.run(request).await;
    }
    // Only what the check reads crosses the await: a request body is not `Sync`.
    let authorization = request.headers().get(header::AUTHORIZATION).cloned();
    let uri = request.uri().clone();
    match principal(&state.services, authorization, &uri).await {
        Ok(principal) => {
            // Charged to the account once it is known, so nobody can spend another's requests; a
            // gateway's to its own bucket, so a fleet's telemetry leaves the account's budget.
            let (buckets, key, who) = match &principal.building {
                Some(building) if principal.scope == crate::domain::access::Scope::Gateway => (
                    &state.gateway_requests,
                    format!("{}/{building}", principal.account.as_str()),
                    format!("the gateway of building {building}"),
                ),
                _ => (
                    &state.account_requests,
                    principal.account.as_str().to_owned(),
                    format!("account `{}`", principal.account.as_str()),
                ),
            };
            if let Err(wait) = buckets.take(&key) {
                let limit = buckets.limit();
                return AppError::RateLimited {
                    detail: format!(
                        "{who} sent more than {} requests a second (bursts of {})",
                        limit.per_second, limit.burst
                    ),
                    retry_after_s: crate::http::rate_limit::retry_after_secs(wait),
                }
                .into_response();
            }
            request.extensions_mut().insert(principal);
            next.run(request).await
        }
        Err(e) => e.into_response(),
    }
}

fn unauthenticated(detail: impl Into<String>) -> AppError {
    AppError::Unauthenticated {
        detail: detail.into(),
    }
}

/// The query of a signed link.
#[derive(Deserialize)]
struct LinkQuery {
    account: String,
    expires: i64,
    signature: String,
}

async fn principal(
    services: &Services,
    authorization: Option<HeaderValue>,
    uri: &Uri,
) -> Result<Principal, AppError> {
    if let Some(value) = authorization {
        let presented = value
            .to_str()
            .ok()
            .and_then(|v| v.split_once(' '))
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map(|(_, token)| token.trim())
            .ok_or_else(|| unauthenticated("the Authorization header must be `Bearer <token>`"))?;
        return services.authenticate(presented).await?.ok_or_else(|| {
            unauthenticated("the bearer token is not valid (unknown, revoked or malformed)")
        });
    }
    if uri.query().is_some_and(|q| q.contains("signature=")) {
        let Query(link) = Query::<LinkQuery>::try_from_uri(uri).map_err(|_| {
            unauthenticated("a signed link needs `account`, `expires` and `signature`")
        })?;
        return services
            .follow_link(uri.path(), &link.account, link.expires, &link.signature)
            .map_err(|e| unauthenticated(format!("signed link refused: {e}")));
    }
    Err(unauthenticated(
        "this call needs `Authorization: Bearer <token>` (see `heatflex tokens create`)",
    ))
}

fn principal_of(parts: &Parts) -> Result<&Principal, AppError> {
    // Only reachable without the middleware (a router built without it): refuse, never guess.
    parts
        .extensions
        .get::<Principal>()
        .ok_or_else(|| unauthenticated("the call was not authenticated"))
}

fn require(principal: &Principal, needed: Scope) -> Result<(), AppError> {
    if principal.scope.allows(needed) {
        Ok(())
    } else {
        Err(AppError::Forbidden {
            needed,
            have: principal.scope,
        })
    }
}

/// The calling account, for a call on its own records: `read` scope for GET and HEAD, `write`
/// for everything else.
#[derive(Debug, Clone)]
pub struct Caller(pub Owner);

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let principal = principal_of(parts)?;
        let needed = if parts.method == Method::GET || parts.method == Method::HEAD {
            Scope::Read
        } else {
            Scope::Write
        };
        require(principal, needed)?;
        Ok(Caller(principal.account.clone()))
    }
}

/// A caller that may read (whatever the method), with its full principal.
#[derive(Debug, Clone)]
pub struct Reader(pub Principal);

impl<S: Send + Sync> FromRequestParts<S> for Reader {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let principal = principal_of(parts)?;
        require(principal, Scope::Read)?;
        Ok(Reader(principal.clone()))
    }
}

/// A caller with the `admin` scope (or `operator`): the account's own UFTP messages.
#[derive(Debug, Clone)]
pub struct Admin(pub Principal);

impl<S: Send + Sync> FromRequestParts<S> for Admin {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let principal = principal_of(parts)?;
        require(principal, Scope::Admin)?;
        Ok(Admin(principal.clone()))
    }
}

/// The installation operator (`operator` scope): the participant registry and the
/// installation-wide UFTP log.
#[derive(Debug, Clone)]
pub struct Operator(pub Principal);

impl<S: Send + Sync> FromRequestParts<S> for Operator {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let principal = principal_of(parts)?;
        require(principal, Scope::Operator)?;
        Ok(Operator(principal.clone()))
    }
}

/// A caller that may scrape the operators' metrics: the `metrics` scope (or `admin`).
#[derive(Debug, Clone)]
pub struct Scraper;

impl<S: Send + Sync> FromRequestParts<S> for Scraper {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        require(principal_of(parts)?, Scope::Metrics)?;
        Ok(Scraper)
    }
}

/// A caller that may exchange telemetry and instructions: a `gateway` token (for the one
/// building it is bound to; another building answers 404, as another account's does) or the
/// account's `write` and above (for any of its buildings).
#[derive(Debug, Clone)]
pub struct GatewayCaller {
    pub account: Owner,
    pub bound: Option<String>,
}

impl GatewayCaller {
    pub fn access(&self) -> crate::service::gateway::GatewayAccess<'_> {
        crate::service::gateway::GatewayAccess {
            owner: &self.account,
            bound: self.bound.as_deref(),
        }
    }
}

impl<S: Send + Sync> FromRequestParts<S> for GatewayCaller {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let principal = principal_of(parts)?;
        require(principal, Scope::Gateway)?;
        Ok(GatewayCaller {
            account: principal.account.clone(),
            bound: principal.building.clone(),
        })
    }
}
