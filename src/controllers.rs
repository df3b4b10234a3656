//! The controllers the service can run, by name.

use heatflex_env::{Controller, Rbc};

/// Names of the available controllers.
pub fn available() -> Vec<&'static str> {
    vec!["rbc"]
}

/// A controller name that is not available.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown controller `{name}` (available: {available})")]
pub struct UnknownController {
    pub name: String,
    pub available: String,
}

/// A fresh controller of the given name.
pub fn build(name: &str) -> Result<Box<dyn Controller>, UnknownController> {
    match name {
        "rbc" => Ok(Box::new(Rbc::default())),
        other => Err(UnknownController {
            name: other.to_owned(),
            available: available().join(", "),
        }),
    }
}
