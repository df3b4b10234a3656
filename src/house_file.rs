//! The user's own house on the command line: `--building FILE` holds house parameters under the
//! names of the `parameters` object of `GET /v1/buildings/{id}` (TOML, or JSON when the file name
//! ends in `.json`; the whole JSON answer works too, its `parameters` are read), and each
//! `--param NAME=VALUE` overrides one after the file. Names, units and checks are the API's
//! (`HouseParams::set`, then `HouseParams::validate`); a bad name or value is an error naming it.

use std::path::Path;

use anyhow::{Context, anyhow};
use heatflex_house::HouseParams;
use serde_json::{Map, Value};

/// The default house with the file's parameters, then the `--param` overrides, applied.
pub fn house_params(file: Option<&Path>, overrides: &[String]) -> anyhow::Result<HouseParams> {
    let mut house = HouseParams::default();
    if let Some(path) = file {
        for (name, value) in read_parameters(path)? {
            house
                .set(&name, value)
                .map_err(|e| anyhow!("--building {}: {e}", path.display()))?;
        }
    }
    for text in overrides {
        let (name, value) = text
            .split_once('=')
            .ok_or_else(|| anyhow!("--param `{text}`: expected NAME=VALUE"))?;
        let (name, value) = (name.trim(), value.trim());
        let value: f64 = value
            .parse()
            .map_err(|_| anyhow!("--param {name}: `{value}` is not a number"))?;
        house
            .set(name, value)
            .map_err(|e| anyhow!("--param {name}: {e}"))?;
    }
    house
        .validate()
        .map_err(|e| anyhow!("house parameters: {e}"))?;
    Ok(house)
}

/// The (name, value) pairs of a building file, in the file's order.
fn read_parameters(path: &Path) -> anyhow::Result<Vec<(String, f64)>> {
    let shown = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("--building {shown}"))?;
    let object: Map<String, Value> = if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text).map_err(|e| anyhow!("--building {shown}: {e}"))?
    } else {
        let table: toml::Table =
            toml::from_str(&text).map_err(|e| anyhow!("--building {shown}: {}", e.message()))?;
        match serde_json::to_value(table)? {
            Value::Object(o) => o,
            _ => unreachable!("a TOML table is an object"),
        }
    };
    let parameters = match object.get("parameters") {
        Some(Value::Object(p)) => p.clone(),
        _ => object,
    };
    parameters
        .into_iter()
        .map(|(name, value)| match value.as_f64() {
            Some(v) => Ok((name, v)),
            None => Err(anyhow!(
                "--building {shown}: parameter `{name}` must be a number, not {value}"
            )),
        })
        .collect()
}
