//! RFC 9457 problem documents: how a face over HTTP renders a refused or failed request. Internal
//! errors are logged with a reference id that the response carries.

use axum::Json;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

use crate::domain::access::Scope;
use crate::service::ServiceError;

/// An RFC 9457 problem document.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Problem {
    /// A URI reference identifying the problem type.
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// The request field at fault (JSON path), when one is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// For server errors: the id under which the error was logged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
}

/// A request refused before or by a use case.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error(transparent)]
    Service(#[from] ServiceError),
    #[error("request body must be {accepted}")]
    UnsupportedMediaType { accepted: &'static str },
    #[error("request body is larger than {limit} bytes")]
    TooLarge { limit: usize },
    #[error("malformed JSON: {detail}")]
    Malformed { detail: String },
    /// No credentials, or ones that prove nothing (401).
    #[error("{detail}")]
    Unauthenticated { detail: String },
    /// Valid credentials whose scope does not allow the call (403).
    #[error("this call needs a token with scope `{needed}`; this one has `{have}`")]
    Forbidden { needed: Scope, have: Scope },
    /// The account sent more requests than its rate limit allows (429).
    #[error("{detail}")]
    RateLimited { detail: String, retry_after_s: u64 },
}

impl AppError {
    pub fn invalid(field: impl Into<String>, detail: impl Into<String>) -> Self {
        ServiceError::invalid(field, detail).into()
    }

    pub fn internal(e: impl std::fmt::Display) -> Self {
        ServiceError::internal(e).into()
    }

    fn status(&self) -> StatusCode {
        let service = match self {
            AppError::Service(e) => e.untagged(),
            AppError::UnsupportedMediaType { .. } => return StatusCode::UNSUPPORTED_MEDIA_TYPE,
            AppError::TooLarge { .. } => return StatusCode::PAYLOAD_TOO_LARGE,
            AppError::Malformed { .. } => return StatusCode::BAD_REQUEST,
            AppError::Unauthenticated { .. } => return StatusCode::UNAUTHORIZED,
            AppError::Forbidden { .. } => return StatusCode::FORBIDDEN,
            AppError::RateLimited { .. } => return StatusCode::TOO_MANY_REQUESTS,
        };
        match service {
            ServiceError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            // A reference in a request body to nothing: the body is at fault, not the URL.
            ServiceError::NotFound { field: Some(_), .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ServiceError::NotFound { .. } => StatusCode::NOT_FOUND,
            ServiceError::Conflict { .. } => StatusCode::CONFLICT,
            ServiceError::Busy { .. } => StatusCode::SERVICE_UNAVAILABLE,
            ServiceError::AtCap { .. } => StatusCode::TOO_MANY_REQUESTS,
            ServiceError::Internal(_) | ServiceError::Tagged { .. } => {
                StatusCode::INTERNAL_SERVER_ERROR
            }
        }
    }

    fn kind(&self) -> &'static str {
        let service = match self {
            AppError::Service(e) => e.untagged(),
            AppError::UnsupportedMediaType { .. } => return "unsupported-media-type",
            AppError::TooLarge { .. } => return "body-too-large",
            AppError::Malformed { .. } => return "malformed-json",
            AppError::Unauthenticated { .. } => return "unauthenticated",
            AppError::Forbidden { .. } => return "forbidden",
            AppError::RateLimited { .. } => return "rate-limited",
        };
        match service {
            ServiceError::Invalid { .. } => "invalid-field",
            ServiceError::NotFound { .. } => "not-found",
            ServiceError::Conflict { .. } => "conflict",
            ServiceError::Busy { .. } => "busy",
            ServiceError::AtCap { .. } => "at-cap",
            ServiceError::Internal(_) | ServiceError::Tagged { .. } => "internal-error",
        }
    }

    /// Seconds after which the same request may succeed (429 and 503).
    fn retry_after_s(&self) -> Option<u64> {
        match self {
            AppError::RateLimited { retry_after_s, .. } => Some(*retry_after_s),
            AppError::Service(e) => match e.untagged() {
                ServiceError::Busy { retry_after_s, .. }
                | ServiceError::AtCap { retry_after_s, .. } => Some(*retry_after_s),
                _ => None,
            },
            _ => None,
        }
    }

    /// The problem document for this error.
    pub fn problem(&self) -> Problem {
        let status = self.status();
        let (field, reference, detail) = match self {
            AppError::Service(e) => match e.untagged() {
                ServiceError::Internal(message) => {
                    let reference = uuid::Uuid::new_v4().to_string();
                    tracing::error!(%reference, %message, "internal error");
                    (
                        None,
                        Some(reference),
                        "internal error; see the server log".to_owned(),
                    )
                }
                other => (other.field().map(str::to_owned), None, other.to_string()),
            },
            other => (None, None, other.to_string()),
        };
        Problem {
            kind: format!("https://heatflex.invalid/problems/{}", self.kind()),
            title: status.canonical_reason().unwrap_or("Error").to_owned(),
            status: status.as_u16(),
            detail,
            field,
            reference,
        }
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let problem = self.problem();
        let retry_after = self.retry_after_s();
        let status =
            StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let mut response = (status, Json(problem)).into_response();
        response.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if let Some(seconds) = retry_after {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(seconds));
        }
        if status == StatusCode::UNAUTHORIZED {
            // RFC 6750 §3: the scheme the client should use.
            response.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"heatflex\""),
            );
        }
        response
    }
}

impl From<crate::store::StoreError> for AppError {
    fn from(e: crate::store::StoreError) -> Self {
        ServiceError::from(e).into()
    }
}

impl From<BytesRejection> for AppError {
    fn from(e: BytesRejection) -> Self {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            AppError::TooLarge {
                limit: super::body_limit(),
            }
        } else {
            AppError::Malformed {
                detail: e.body_text(),
            }
        }
    }
}
