//! What both faces over HTTP share (the JSON API and the UFTP endpoint): problem documents, the
//! validating JSON extractor, the request body limit and the per-route request metrics. Depends on
//! the service layer's error type and nothing of either face.

pub mod extract;
pub mod problem;

use std::sync::atomic::{AtomicUsize, Ordering};

/// Default limit of a request body (bytes).
pub const DEFAULT_BODY_LIMIT_BYTES: usize = 256 * 1024;
static BODY_LIMIT: AtomicUsize = AtomicUsize::new(DEFAULT_BODY_LIMIT_BYTES);

/// The body limit in force (named in the 413 problem document).
pub fn body_limit() -> usize {
    BODY_LIMIT.load(Ordering::Relaxed)
}

/// Sets the body limit in force (once, when the application is built).
pub fn set_body_limit(bytes: usize) {
    BODY_LIMIT.store(bytes, Ordering::Relaxed);
}

/// Counts every request and its latency by method and route template (not the concrete path, so
/// the labels stay few; a path no route matches is `unmatched`).
pub async fn record_metrics(
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let started = std::time::Instant::now();
    let method = request.method().clone();
    let route = request
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map_or("unmatched", |p| p.as_str())
        .to_owned();
    let response = next.run(request).await;
    crate::telemetry::http_request(
        method.as_str(),
        &route,
        response.status().as_u16(),
        started.elapsed(),
    );
    response
}

/// A path with U+0000 (`%00`) names nothing: no identifier holds it (the extractors refuse it in
/// bodies and queries), and PostgreSQL could not even compare it. 404 before any handler looks.
pub async fn refuse_nul_in_path(
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    // `%00` is the only way a URI can carry NUL; a literal "%00" in a name is sent as `%2500`.
    if request.uri().path().contains("%00") {
        let path = request.uri().path().to_owned();
        return problem::AppError::from(crate::service::ServiceError::not_found(
            "resource", path, None,
        ))
        .into_response();
    }
    next.run(request).await
}
