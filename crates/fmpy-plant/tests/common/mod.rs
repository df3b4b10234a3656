//! Shared by the FMU tests: builds heatflex's own FMU once with `cargo xtask fmu` and makes
//! variants of it (renamed variables, damaged descriptions).

#![allow(dead_code)]

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

fn workspace() -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    while !dir.join("xtask").is_dir() {
        assert!(dir.pop(), "workspace root not found");
    }
    dir
}

/// Path of heatflex's FMU, built for this test run (in `target/fmu-tests/`); optimised when the
/// caller is (benchmarks), a debug build otherwise.
pub fn heatflex_fmu() -> PathBuf {
    static FMU: OnceLock<PathBuf> = OnceLock::new();
    FMU.get_or_init(|| {
        let root = workspace();
        let out = root
            .join("target")
            .join("fmu-tests")
            .join(format!("heatflex_house-{}.fmu", std::process::id()));
        let mut cmd = Command::new(env!("CARGO"));
        // A target folder of its own, so the build never waits on the test run's lock.
        cmd.current_dir(&root)
            .env("CARGO_TARGET_DIR", root.join("target").join("fmu-build"))
            .args(["run", "--quiet", "--package", "xtask", "--", "fmu", "--out"])
            .arg(&out);
        if cfg!(debug_assertions) {
            cmd.arg("--debug");
        }
        let status = cmd.status().expect("cargo runs");
        assert!(status.success(), "cargo xtask fmu failed");
        out
    })
    .clone()
}

/// The files of a zip archive, in order.
pub fn unzip(path: &Path) -> Vec<(String, Vec<u8>)> {
    let file = std::fs::File::open(path).unwrap();
    let mut archive = zip::ZipArchive::new(file).unwrap();
    (0..archive.len())
        .map(|i| {
            let mut f = archive.by_index(i).unwrap();
            let mut data = Vec::new();
            f.read_to_end(&mut data).unwrap();
            (f.name().unwrap().to_string(), data)
        })
        .collect()
}

/// A copy of heatflex's FMU with its model description rewritten by `edit`.
pub fn variant(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let out = dir.join(name);
    let file = std::fs::File::create(&out).unwrap();
    let mut zip = zip::ZipWriter::new(file);
    let options = zip::write::SimpleFileOptions::default();
    for (name, data) in unzip(&heatflex_fmu()) {
        zip.start_file(&name, options).unwrap();
        if name == "modelDescription.xml" {
            zip.write_all(edit(String::from_utf8(data).unwrap()).as_bytes())
                .unwrap();
        } else {
            zip.write_all(&data).unwrap();
        }
    }
    zip.finish().unwrap();
    out
}

/// Renames variables in a model description (whole attribute values only).
pub fn rename(xml: String, pairs: &[(&str, &str)]) -> String {
    pairs.iter().fold(xml, |x, (from, to)| {
        x.replace(&format!("name=\"{from}\""), &format!("name=\"{to}\""))
    })
}
