//! The embedded interpreter and the project's virtual environment (found by `heatflex_venv`).

use std::path::PathBuf;
use std::sync::OnceLock;

use pyo3::prelude::*;

use crate::FmuError;

/// The virtual environment the embedded interpreter should use (see `heatflex_venv`).
pub fn find_venv() -> Option<PathBuf> {
    heatflex_venv::find_venv()
}

static PREPARED: OnceLock<Result<Option<PathBuf>, String>> = OnceLock::new();

/// Adds the venv's `site-packages` to the embedded interpreter once (with `site.addsitedir`, which
/// also runs its `.pth` files).
pub fn prepare(py: Python<'_>) -> Result<(), FmuError> {
    let result = PREPARED.get_or_init(|| {
        let Some(venv) = find_venv() else {
            return Ok(None);
        };
        let run = || -> PyResult<()> {
            let version = py.import("sys")?.getattr("version_info")?;
            let (major, minor): (u32, u32) = (
                version.getattr("major")?.extract()?,
                version.getattr("minor")?.extract()?,
            );
            let site_packages = venv
                .join("lib")
                .join(format!("python{major}.{minor}"))
                .join("site-packages");
            if site_packages.is_dir() {
                py.import("site")?
                    .call_method1("addsitedir", (site_packages.to_string_lossy().as_ref(),))?;
            }
            Ok(())
        };
        run().map(|_| Some(venv)).map_err(|e| e.to_string())
    });
    match result {
        Ok(_) => Ok(()),
        Err(e) => Err(FmuError::Python(format!(
            "setting up the embedded Python failed: {e}"
        ))),
    }
}

/// The interpreter and venv in use, for messages.
pub fn describe(py: Python<'_>) -> String {
    let version = py
        .import("sys")
        .and_then(|s| s.getattr("version"))
        .and_then(|v| v.extract::<String>())
        .map(|v| v.split_whitespace().next().unwrap_or("").to_owned())
        .unwrap_or_else(|_| "unknown".into());
    let venv = match PREPARED.get() {
        Some(Ok(Some(v))) => format!("virtual environment {}", v.display()),
        _ => "no virtual environment found (set HEATFLEX_VENV)".into(),
    };
    format!("Python {version}, {venv}")
}
