//! A JSON body extractor whose failures are problem+json naming the field (via the JSON path
//! of the first error), with the content type and size checked first.

use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::header;
use serde::de::DeserializeOwned;

use super::problem::AppError;

/// A JSON request body of type `T`.
pub struct ValidJson<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ValidJson<T> {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let json = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.split(';').next())
            .is_some_and(|v| v.trim().eq_ignore_ascii_case("application/json"));
        if !json {
            return Err(AppError::UnsupportedMediaType);
        }
        let bytes = Bytes::from_request(req, state).await?;
        let de = &mut serde_json::Deserializer::from_slice(&bytes);
        match serde_path_to_error::deserialize(de) {
            Ok(v) => Ok(ValidJson(v)),
            Err(e) => {
                let path = e.path().to_string();
                let inner = e.into_inner();
                if inner.is_syntax() || inner.is_eof() {
                    Err(AppError::Malformed {
                        detail: inner.to_string(),
                    })
                } else {
                    // A missing field is reported at its parent: name the field itself.
                    let message = inner.to_string();
                    let missing = message
                        .strip_prefix("missing field `")
                        .and_then(|rest| rest.split('`').next());
                    let field = match (path.as_str(), missing) {
                        (".", Some(name)) => name.to_owned(),
                        (parent, Some(name)) => format!("{parent}.{name}"),
                        (".", None) => "body".to_owned(),
                        (p, None) => p.to_owned(),
                    };
                    Err(AppError::invalid(
                        field.clone(),
                        format!("`{field}`: {inner}"),
                    ))
                }
            }
        }
    }
}
