//! The policy runtime: the manifest of shipped policies (`policies/manifest.json`) and a
//! `Controller` that runs an exported PPO policy through ONNX Runtime (`ort`, loading the
//! `libonnxruntime` that the project's setup installs).
//!
//! A policy is refused unless its observation spec hash equals the environment's
//! (`heatflex_env::spec::PolicySpec`), its file matches the manifest's checksum, and its graph has
//! the expected input and outputs.

pub mod manifest;
pub mod onnx;
pub mod prune;
pub mod runtime;

pub use manifest::{Manifest, PolicyEntry};
pub use onnx::OnnxPolicy;

/// Everything that can go wrong loading or running a policy.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PolicyError {
    #[error(
        "ONNX Runtime library not found (looked for {searched}); run ./scripts/setup.sh or set HEATFLEX_ORT_DYLIB"
    )]
    LibraryNotFound { searched: String },
    #[error("ONNX Runtime library {path} could not be loaded: {reason}")]
    LibraryLoad { path: String, reason: String },
    #[error("policy manifest {path}: {problem}")]
    Manifest { path: String, problem: String },
    #[error("unknown policy `{name}` (available: {available})")]
    Unknown { name: String, available: String },
    #[error("policy file {file}: checksum {found} differs from the manifest's {expected}")]
    Checksum {
        file: String,
        expected: String,
        found: String,
    },
    #[error(
        "policy `{policy}` was trained on observation spec {found}, this environment's is {expected}: refusing it"
    )]
    SpecMismatch {
        policy: String,
        expected: String,
        found: String,
    },
    #[error("policy `{policy}`: {problem}")]
    Graph { policy: String, problem: String },
    #[error("policy `{policy}`: inference failed: {reason}")]
    Inference { policy: String, reason: String },
}
