//! Finding the project's Python virtual environment for the embedded interpreter.
//!
//! Order: `HEATFLEX_VENV` (an explicit override), `VIRTUAL_ENV` (an activated venv), then a
//! `.venv` folder in the working directory or one of its parents, then a `.venv` beside or above
//! the running executable (so `target/release/heatflex` finds the checkout's `.venv`).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use pyo3::prelude::*;

use crate::FmuError;

fn is_venv(dir: &Path) -> bool {
    dir.join("pyvenv.cfg").is_file()
}

fn search_upwards(start: &Path) -> Option<PathBuf> {
    start
        .ancestors()
        .map(|d| d.join(".venv"))
        .find(|candidate| is_venv(candidate))
}

/// The virtual environment the embedded interpreter should use, if one can be found.
pub fn find_venv() -> Option<PathBuf> {
    for var in ["HEATFLEX_VENV", "VIRTUAL_ENV"] {
        if let Some(dir) = std::env::var_os(var).map(PathBuf::from)
            && is_venv(&dir)
        {
            return Some(dir);
        }
    }
    if let Some(found) = std::env::current_dir()
        .ok()
        .and_then(|d| search_upwards(&d))
    {
        return Some(found);
    }
    std::env::current_exe()
        .ok()
        .and_then(|exe| exe.parent().and_then(search_upwards))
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
