//! The account a JSON API call acts for, as an extractor: handlers ask for a [`Caller`] and hand
//! its owner to the service, which scopes every read and write by it.

use std::convert::Infallible;

use axum::extract::FromRequestParts;
use axum::http::request::Parts;

use crate::domain::Owner;

/// The calling account. A single-tenant installation has one account, `local`, and every call
/// acts for it; API tokens will name the account instead (the extractor is where they are read).
#[derive(Debug, Clone)]
pub struct Caller(pub Owner);

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = Infallible;

    async fn from_request_parts(_parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        Ok(Caller(Owner::local()))
    }
}
