//! A JSON body extractor whose failures are problem+json naming the field (via the JSON path
//! of the first error), with the content type and size checked first, and a query extractor
//! that does the same for query parameters.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::header;
use axum::http::request::Parts;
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
        // Every body is a JSON object; serde would also fill a struct from an array
        // (`[null, null]`), which the schema does not allow.
        let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
        if first.is_some_and(|b| *b != b'{') {
            return Err(AppError::invalid("body", "the body must be a JSON object"));
        }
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

/// Query parameters of type `T`. A parameter that does not parse (a word for a number, a number
/// past the integer range) is a 422 naming it, like a body field; axum's `Query` would answer
/// 400 in plain text.
pub struct ValidQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ValidQuery<T> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        let query = parts.uri.query().unwrap_or("");
        let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
        serde_path_to_error::deserialize(de)
            .map(ValidQuery)
            .map_err(|e| {
                let path = e.path().to_string();
                let field = if path == "." {
                    "query".to_owned()
                } else {
                    path
                };
                AppError::invalid(
                    field.clone(),
                    format!("query parameter `{field}`: {}", e.into_inner()),
                )
            })
    }
}
