//! A JSON body extractor whose failures are problem+json naming the field (via the JSON path
//! of the first error), with the content type and size checked first, and a query extractor
//! that does the same for query parameters. Neither lets text with U+0000 (NUL) through: no
//! field needs it and PostgreSQL cannot store it, so it is refused here, by name, on every
//! backend alike.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::header;
use axum::http::request::Parts;
use serde::de::DeserializeOwned;

use super::problem::AppError;

const NUL_DETAIL: &str = "text must not contain U+0000 (NUL)";

/// The JSON path (`a.b[0].c`) of the first string, or object key, that holds U+0000. JSON can
/// only write it as the escape `\u0000`, so a body without those six bytes is not parsed again.
fn nul_path(body: &[u8]) -> Option<String> {
    fn walk(value: &serde_json::Value, path: &str) -> Option<String> {
        let at = |key: &str| {
            if path.is_empty() {
                key.to_owned()
            } else {
                format!("{path}.{key}")
            }
        };
        match value {
            serde_json::Value::String(s) if s.contains('\0') => Some(if path.is_empty() {
                "body".into()
            } else {
                path.into()
            }),
            serde_json::Value::Array(items) => items.iter().enumerate().find_map(|(i, v)| {
                walk(
                    v,
                    &format!("{}[{i}]", if path.is_empty() { "body" } else { path }),
                )
            }),
            serde_json::Value::Object(fields) => fields.iter().find_map(|(k, v)| {
                if k.contains('\0') {
                    Some(at(&k.replace('\0', "\\u0000")))
                } else {
                    walk(v, &at(k))
                }
            }),
            _ => None,
        }
    }
    if !body.windows(6).any(|w| w == b"\\u0000") {
        return None;
    }
    walk(&serde_json::from_slice(body).ok()?, "")
}

/// A JSON request body of type `T`.
pub struct ValidJson<T>(pub T);

/// Whether a request's content type is `essence` (parameters such as `charset` aside).
pub fn content_type_is(headers: &axum::http::HeaderMap, essence: &str) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case(essence))
}

impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ValidJson<T> {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !content_type_is(req.headers(), "application/json") {
            return Err(AppError::UnsupportedMediaType {
                accepted: "application/json",
            });
        }
        let bytes = Bytes::from_request(req, state).await?;
        parse_json(&bytes).map(ValidJson)
    }
}

/// A JSON object body of type `T`, its failures named by field.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, AppError> {
    // Every body is a JSON object; serde would also fill a struct from an array
    // (`[null, null]`), which the schema does not allow.
    let first = bytes.iter().find(|b| !b.is_ascii_whitespace());
    if first.is_some_and(|b| *b != b'{') {
        return Err(AppError::invalid("body", "the body must be a JSON object"));
    }
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    match serde_path_to_error::deserialize(de) {
        Ok(v) => match nul_path(bytes) {
            None => Ok(v),
            Some(field) => Err(AppError::invalid(
                field.clone(),
                format!("`{field}`: {NUL_DETAIL}"),
            )),
        },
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

/// Query parameters of type `T`. A parameter that does not parse (a word for a number, a number
/// past the integer range) is a 422 naming it, like a body field; axum's `Query` would answer
/// 400 in plain text.
pub struct ValidQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ValidQuery<T> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        Self::parse(parts.uri.query().unwrap_or(""))
    }
}

impl<T: DeserializeOwned> ValidQuery<T> {
    /// The parameters of a query string (without its `?`).
    pub fn parse(query: &str) -> Result<Self, AppError> {
        if let Some((name, _)) = form_urlencoded::parse(query.as_bytes())
            .find(|(name, value)| name.contains('\0') || value.contains('\0'))
        {
            return Err(AppError::invalid(
                name.to_string(),
                format!("query parameter `{name}`: {NUL_DETAIL}"),
            ));
        }
        let de = serde_urlencoded::Deserializer::new(form_urlencoded::parse(query.as_bytes()));
        serde_path_to_error::deserialize(de)
            .map(ValidQuery)
            .map_err(|e| {
                let path = e.path().to_string();
                let inner = e.into_inner().to_string();
                // A missing parameter fails at the top level: serde's message names it.
                let missing = inner
                    .strip_prefix("missing field `")
                    .and_then(|rest| rest.split('`').next());
                let field = match (path.as_str(), missing) {
                    (".", Some(name)) => name.to_owned(),
                    (".", None) => "query".to_owned(),
                    _ => path,
                };
                AppError::invalid(field.clone(), format!("query parameter `{field}`: {inner}"))
            })
    }
}

#[cfg(test)]
mod tests {
    use super::nul_path;

    #[test]
    fn nul_is_found_where_it_is() {
        assert_eq!(
            nul_path(br#"{"name": "a\u0000b"}"#).as_deref(),
            Some("name")
        );
        assert_eq!(
            nul_path(br#"{"isps": [{"x": "ok"}, {"y": "\u0000"}]}"#).as_deref(),
            Some("isps[1].y")
        );
        assert_eq!(
            nul_path(br#"{"a": {"b": "\u0000"}}"#).as_deref(),
            Some("a.b")
        );
        // An escaped backslash followed by "u0000" is six printable characters, not NUL.
        assert_eq!(nul_path(br#"{"name": "a\\u0000b"}"#), None);
        assert_eq!(nul_path(br#"{"name": "plain"}"#), None);
    }
}
