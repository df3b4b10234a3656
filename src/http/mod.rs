//! What both faces over HTTP share (the JSON API and the UFTP endpoint): problem documents, the
//! validating JSON extractor, the request body limit and the per-route request metrics. Depends on
//! the service layer's error type and nothing of either face.

pub mod extract;
pub mod problem;
pub mod rate_limit;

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
/// the labels stay few: a path no route matches is `unmatched`, and a method outside HTTP's
/// standard ones is `other`, since both come from whoever sends the request, before any
/// authentication).
pub async fn record_metrics(
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let started = std::time::Instant::now();
    let method = method_label(request.method()).to_owned();
    let route = request
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map_or("unmatched", |p| p.as_str())
        .to_owned();
    let response = next.run(request).await;
    crate::telemetry::http_request(
        &method,
        &route,
        response.status().as_u16(),
        started.elapsed(),
    );
    response
}

/// The metric label of a request method: one of HTTP's standard methods (RFC 9110 and PATCH),
/// else `other`.
fn method_label(method: &axum::http::Method) -> &str {
    use axum::http::Method;
    const STANDARD: [Method; 9] = [
        Method::GET,
        Method::HEAD,
        Method::POST,
        Method::PUT,
        Method::DELETE,
        Method::CONNECT,
        Method::OPTIONS,
        Method::TRACE,
        Method::PATCH,
    ];
    if STANDARD.contains(method) {
        method.as_str()
    } else {
        "other"
    }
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
