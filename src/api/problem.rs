//! One error type for the API, rendered as RFC 9457 problem+json naming the offending field.
//! Internal errors are logged with a reference id that the response carries.

use axum::Json;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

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

#[derive(Debug, thiserror::Error)]
pub enum AppError {
    #[error("{detail}")]
    Invalid { field: String, detail: String },
    #[error("{what} `{id}` does not exist")]
    NotFound {
        what: &'static str,
        id: String,
        field: Option<String>,
    },
    #[error("{detail}")]
    Conflict {
        field: Option<String>,
        detail: String,
    },
    #[error("request body must be application/json")]
    UnsupportedMediaType,
    #[error("request body is larger than {limit} bytes")]
    TooLarge { limit: usize },
    #[error("malformed JSON: {detail}")]
    Malformed { detail: String },
    #[error("{0}")]
    Internal(String),
    /// An error that UFTP reports with a specific `RejectionReason`; JSON clients see `source`.
    #[error("{source}")]
    Tagged {
        reason: &'static str,
        source: Box<AppError>,
    },
}

impl AppError {
    pub fn invalid(field: impl Into<String>, detail: impl Into<String>) -> Self {
        AppError::Invalid {
            field: field.into(),
            detail: detail.into(),
        }
    }

    pub fn internal(e: impl std::fmt::Display) -> Self {
        AppError::Internal(e.to_string())
    }

    /// Tags the error with the UFTP rejection reason it stands for.
    pub fn reason(self, reason: &'static str) -> Self {
        AppError::Tagged {
            reason,
            source: Box::new(self),
        }
    }

    /// The UFTP `RejectionReason` of a semantic error ("Invalid Message" unless tagged).
    pub fn rejection_reason(&self) -> &'static str {
        match self {
            AppError::Tagged { reason, .. } => reason,
            _ => "Invalid Message",
        }
    }

    /// The request field at fault, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            AppError::Invalid { field, .. } => Some(field),
            AppError::NotFound { field, .. } | AppError::Conflict { field, .. } => field.as_deref(),
            AppError::Tagged { source, .. } => source.field(),
            _ => None,
        }
    }

    fn status(&self) -> StatusCode {
        match self {
            AppError::Tagged { source, .. } => source.status(),
            AppError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            AppError::NotFound { field: Some(_), .. } => StatusCode::UNPROCESSABLE_ENTITY,
            AppError::NotFound { .. } => StatusCode::NOT_FOUND,
            AppError::Conflict { .. } => StatusCode::CONFLICT,
            AppError::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            AppError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            AppError::Malformed { .. } => StatusCode::BAD_REQUEST,
            AppError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            AppError::Tagged { source, .. } => source.kind(),
            AppError::Invalid { .. } => "invalid-field",
            AppError::NotFound { .. } => "not-found",
            AppError::Conflict { .. } => "conflict",
            AppError::UnsupportedMediaType => "unsupported-media-type",
            AppError::TooLarge { .. } => "body-too-large",
            AppError::Malformed { .. } => "malformed-json",
            AppError::Internal(_) => "internal-error",
        }
    }

    /// The problem document for this error.
    pub fn problem(&self) -> Problem {
        if let AppError::Tagged { source, .. } = self {
            return source.problem();
        }
        let status = self.status();
        let (field, reference) = match self {
            AppError::Invalid { field, .. } => (Some(field.clone()), None),
            AppError::NotFound { field, .. } => (field.clone(), None),
            AppError::Conflict { field, .. } => (field.clone(), None),
            AppError::Internal(message) => {
                let reference = uuid::Uuid::new_v4().to_string();
                tracing::error!(%reference, %message, "internal error");
                (None, Some(reference))
            }
            _ => (None, None),
        };
        Problem {
            kind: format!("https://heatflex.invalid/problems/{}", self.kind()),
            title: status.canonical_reason().unwrap_or("Error").to_owned(),
            status: status.as_u16(),
            detail: match self {
                AppError::Internal(_) => "internal error; see the server log".into(),
                other => other.to_string(),
            },
            field,
            reference,
        }
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        let problem = self.problem();
        let status =
            StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
        let mut response = (status, Json(problem)).into_response();
        response.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        response
    }
}

impl From<sqlx::Error> for AppError {
    fn from(e: sqlx::Error) -> Self {
        AppError::internal(format!("database: {e}"))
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
