//! What both faces over HTTP share (the JSON API and the UFTP endpoint): problem documents, the
//! validating JSON extractor and the request body limit. Depends on the service layer's error
//! type and nothing of either face.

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
