//! Finding the project's Python virtual environment, for the parts of heatflex that use what it
//! installs: FMPy (the FMU plant) and the ONNX Runtime library (the policies).
//!
//! Order: `HEATFLEX_VENV` (an explicit override), `VIRTUAL_ENV` (an activated venv), then a
//! `.venv` folder in the working directory or one of its parents, then a `.venv` beside or above
//! the running executable (so `target/release/heatflex` finds the checkout's `.venv`).

use std::path::{Path, PathBuf};

fn is_venv(dir: &Path) -> bool {
    dir.join("pyvenv.cfg").is_file()
}

fn search_upwards(start: &Path) -> Option<PathBuf> {
    start
        .ancestors()
        .map(|d| d.join(".venv"))
        .find(|candidate| is_venv(candidate))
}

/// The virtual environment to use, if one can be found.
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

/// The `site-packages` folders of a venv (`lib/python3.*/site-packages`).
pub fn site_packages(venv: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(venv.join("lib")) else {
        return Vec::new();
    };
    let mut found: Vec<PathBuf> = entries
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
        .map(|e| e.path().join("site-packages"))
        .filter(|p| p.is_dir())
        .collect();
    found.sort();
    found
}
