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
    let pairs = match file {
        Some(path) => {
            let object = match read_document(path, "--building")? {
                Value::Object(o) => o,
                _ => anyhow::bail!(
                    "--building {}: expected a table of parameters",
                    path.display()
                ),
            };
            parameters_of(&object, &format!("--building {}", path.display()))?
        }
        None => Vec::new(),
    };
    house_from(&pairs, overrides, |e| match file {
        Some(path) => anyhow!("--building {}: {e}", path.display()),
        None => anyhow!("{e}"),
    })
}

/// The houses of a `--buildings` file, each with its name: a JSON array (`.json`) or a TOML file
/// of `[[building]]` tables; each entry is what `--building` takes (parameters, or an object with
/// `parameters` such as the API's building), with an optional `name` (default `building-N`).
/// The `--param` overrides apply to every house.
pub fn house_list(path: &Path, overrides: &[String]) -> anyhow::Result<Vec<(String, HouseParams)>> {
    let shown = path.display();
    let entries = match read_document(path, "--buildings")? {
        Value::Array(a) => a,
        Value::Object(mut o) => match o.remove("building") {
            Some(Value::Array(a)) => a,
            _ => anyhow::bail!("--buildings {shown}: expected [[building]] tables"),
        },
        _ => anyhow::bail!("--buildings {shown}: expected a list of buildings"),
    };
    if entries.is_empty() {
        anyhow::bail!("--buildings {shown}: the list is empty");
    }
    entries
        .iter()
        .enumerate()
        .map(|(i, entry)| {
            let at = format!("--buildings {shown}: building {}", i + 1);
            let Value::Object(object) = entry else {
                anyhow::bail!("{at}: expected a table of parameters");
            };
            let name = match object.get("name") {
                Some(Value::String(n)) => n.clone(),
                Some(other) => anyhow::bail!("{at}: `name` must be text, not {other}"),
                None => format!("building-{}", i + 1),
            };
            let pairs = parameters_of(object, &at)?;
            let house = house_from(&pairs, overrides, |e| anyhow!("{at}: {e}"))?;
            Ok((name, house))
        })
        .collect()
}

/// The default house with `pairs`, then the `--param` overrides, applied and checked.
fn house_from(
    pairs: &[(String, f64)],
    overrides: &[String],
    file_error: impl Fn(String) -> anyhow::Error,
) -> anyhow::Result<HouseParams> {
    let mut house = HouseParams::default();
    for (name, value) in pairs {
        house
            .set(name, *value)
            .map_err(|e| file_error(e.to_string()))?;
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

/// A JSON (`.json`) or TOML file as a JSON value; `flag` names the option in errors.
fn read_document(path: &Path, flag: &str) -> anyhow::Result<Value> {
    let shown = path.display();
    let text = std::fs::read_to_string(path).with_context(|| format!("{flag} {shown}"))?;
    if path.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text).map_err(|e| anyhow!("{flag} {shown}: {e}"))
    } else {
        let table: toml::Table =
            toml::from_str(&text).map_err(|e| anyhow!("{flag} {shown}: {}", e.message()))?;
        Ok(serde_json::to_value(table)?)
    }
}

/// The (name, value) pairs of one building's table, in the table's order (its `parameters`
/// object when it has one; a `name` is not a parameter).
fn parameters_of(object: &Map<String, Value>, at: &str) -> anyhow::Result<Vec<(String, f64)>> {
    let parameters = match object.get("parameters") {
        Some(Value::Object(p)) => p,
        _ => object,
    };
    parameters
        .iter()
        .filter(|(name, _)| name.as_str() != "name")
        .map(|(name, value)| match value.as_f64() {
            Some(v) => Ok((name.clone(), v)),
            None => Err(anyhow!(
                "{at}: parameter `{name}` must be a number, not {value}"
            )),
        })
        .collect()
}
