//! `cargo xtask fmu [--out FILE.fmu] [--debug]`: builds the house FMU's shared library and
//! packages it with its generated `modelDescription.xml` and the weather file as an FMI 2.0
//! co-simulation FMU (default `target/fmu/heatflex_house.fmu`).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};
use heatflex_house_fmu::description::{MODEL_IDENTIFIER, WEATHER_RESOURCE, model_description_xml};

const WEATHER: &str = "data/weather/SWE_Stockholm.Arlanda.024600_IWEC.epw";

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf()
}

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    match args.next().as_deref() {
        Some("fmu") => {}
        other => bail!("usage: cargo xtask fmu [--out FILE.fmu] [--debug] (got {other:?})"),
    }
    let root = workspace_root();
    let target_dir = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let mut out = target_dir.join("fmu").join("heatflex_house.fmu");
    let mut release = true;
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--out" => out = PathBuf::from(args.next().context("--out needs a file name")?),
            "--debug" => release = false,
            other => bail!("unknown argument {other}"),
        }
    }

    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut build = Command::new(cargo);
    build.current_dir(&root).args([
        "build",
        "--quiet",
        "--locked",
        "--package",
        "heatflex-house-fmu",
        "--lib",
    ]);
    if release {
        build.arg("--release");
    }
    let status = build.status().context("running cargo build")?;
    if !status.success() {
        bail!("building the FMU library failed");
    }
    let library = target_dir
        .join(if release { "release" } else { "debug" })
        .join(format!("lib{MODEL_IDENTIFIER}.so"));
    let binary =
        std::fs::read(&library).with_context(|| format!("reading {}", library.display()))?;
    let weather = std::fs::read(root.join(WEATHER)).context("reading the weather file")?;

    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    // Write next to the target and rename, so a reader never sees half an FMU.
    let partial = out.with_extension("fmu.partial");
    let file = std::fs::File::create(&partial)
        .with_context(|| format!("creating {}", partial.display()))?;
    let mut zip = zip::ZipWriter::new(file);
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    zip.start_file("modelDescription.xml", options)?;
    zip.write_all(model_description_xml().as_bytes())?;
    zip.start_file(format!("binaries/linux64/{MODEL_IDENTIFIER}.so"), options)?;
    zip.write_all(&binary)?;
    zip.start_file(format!("resources/{WEATHER_RESOURCE}"), options)?;
    zip.write_all(&weather)?;
    zip.finish()?;
    std::fs::rename(&partial, &out)?;
    println!("{}", out.display());
    Ok(())
}
