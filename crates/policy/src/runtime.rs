//! Loading ONNX Runtime once per process. The library comes from the `onnxruntime` wheel that
//! `scripts/setup.sh` installs into `.venv`; `HEATFLEX_ORT_DYLIB` (or ort's own `ORT_DYLIB_PATH`)
//! overrides the search.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ort::environment::Environment;

use crate::PolicyError;

fn versioned_library_in(dir: &Path) -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so"))
        })
        .collect();
    // Prefer the versioned file name (the wheel ships only that one).
    found.sort_by_key(|p| std::cmp::Reverse(p.as_os_str().len()));
    found.into_iter().next()
}

/// Candidate library paths, in search order, with a description of where they were looked for.
pub fn find_library() -> Result<PathBuf, PolicyError> {
    let mut searched = Vec::new();
    for var in ["HEATFLEX_ORT_DYLIB", "ORT_DYLIB_PATH"] {
        if let Some(p) = std::env::var_os(var).map(PathBuf::from) {
            if p.is_file() {
                return Ok(p);
            }
            searched.push(format!("{var}={}", p.display()));
        }
    }
    if let Some(venv) = heatflex_venv::find_venv() {
        for site in heatflex_venv::site_packages(&venv) {
            let capi = site.join("onnxruntime").join("capi");
            if let Some(lib) = versioned_library_in(&capi) {
                return Ok(lib);
            }
            searched.push(capi.display().to_string());
        }
    } else {
        searched.push("a .venv (none found)".into());
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        if let Some(lib) = versioned_library_in(&dir) {
            return Ok(lib);
        }
        searched.push(dir.display().to_string());
    }
    Err(PolicyError::LibraryNotFound {
        searched: searched.join(", "),
    })
}

static ENVIRONMENT: OnceLock<Result<(PathBuf, Environment), PolicyError>> = OnceLock::new();

/// The process's ONNX Runtime environment (loaded on first use).
pub fn environment() -> Result<&'static Environment, PolicyError> {
    let loaded = ENVIRONMENT.get_or_init(|| {
        let path = find_library()?;
        let shown = path.display().to_string();
        let builder = ort::init_from(&path).map_err(|e| PolicyError::LibraryLoad {
            path: shown.clone(),
            reason: e.to_string(),
        })?;
        let env = builder
            .with_name("heatflex")
            .build()
            .map_err(|e| PolicyError::LibraryLoad {
                path: shown,
                reason: e.to_string(),
            })?;
        Ok((path, env))
    });
    match loaded {
        Ok((_, env)) => Ok(env),
        Err(e) => Err(e.clone()),
    }
}

/// The library in use, once loaded.
pub fn library_path() -> Option<&'static Path> {
    match ENVIRONMENT.get() {
        Some(Ok((p, _))) => Some(p.as_path()),
        _ => None,
    }
}
