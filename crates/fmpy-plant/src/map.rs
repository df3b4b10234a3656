//! The variable map: which FMU variables play `hpSet`, `loaCirPumMod` and each measurement, in
//! which units. Written in TOML:
//!
//! ```toml
//! [inputs]
//! hp_set = { name = "hpSet", unit = "degC" }
//! pump_modulation = { name = "loaCirPumMod", unit = "1" }
//!
//! [outputs]
//! indoor_c = { name = "TZone", unit = "K" }
//! tank_c = { name = "TTank", unit = "K" }
//! outdoor_c = { name = "TOut", unit = "K" }
//! hp_electric_energy_j = { name = "EHeaPum", unit = "kWh" }
//! ```
//! Output roles are the fields of `heatflex_house::Measurements` (see `docs/fmu.md`).

use std::collections::BTreeMap;
use std::path::Path;

use heatflex_house::interface::{self, Output};
use serde::Deserialize;

use crate::FmuError;

/// One mapped variable: its name in the FMU and the unit of its values.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappedVariable {
    pub name: String,
    pub unit: String,
}

#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    pub hp_set: MappedVariable,
    pub pump_modulation: MappedVariable,
}

/// A variable map as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariableMap {
    pub inputs: Inputs,
    pub outputs: BTreeMap<String, MappedVariable>,
    /// Start values of FMU parameters by name, set before initialisation.
    #[serde(default)]
    pub parameters: BTreeMap<String, f64>,
}

/// Roles an FMU plant cannot work without.
pub const REQUIRED_OUTPUTS: [Output; 3] = [Output::Indoor, Output::Tank, Output::Outdoor];

/// `value_in_role_unit = value * scale + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conversion {
    pub scale: f64,
    pub offset: f64,
}

/// The conversion from a unit to the unit a role (or input) uses, if the two are compatible.
pub fn conversion(from: &str, to: &str) -> Option<Conversion> {
    let c = |scale, offset| Some(Conversion { scale, offset });
    match (from, to) {
        (a, b) if a == b => c(1.0, 0.0),
        ("K", "degC") => c(1.0, -273.15),
        ("degC", "K") => c(1.0, 273.15),
        ("kW", "W") => c(1000.0, 0.0),
        ("W", "kW") => c(0.001, 0.0),
        ("kWh", "J") => c(3.6e6, 0.0),
        ("Wh", "J") => c(3600.0, 0.0),
        ("kJ", "J") => c(1000.0, 0.0),
        ("MJ", "J") => c(1e6, 0.0),
        ("%", "1") => c(0.01, 0.0),
        ("1", "%") => c(100.0, 0.0),
        ("", "1") | ("1", "") => c(1.0, 0.0),
        _ => None,
    }
}

impl VariableMap {
    /// The map of heatflex's own FMU: every input and output under its own name.
    pub fn heatflex_default() -> Self {
        Self {
            inputs: Inputs {
                hp_set: MappedVariable {
                    name: interface::HP_SET.into(),
                    unit: "degC".into(),
                },
                pump_modulation: MappedVariable {
                    name: interface::PUMP_MODULATION.into(),
                    unit: "1".into(),
                },
            },
            outputs: Output::ALL
                .into_iter()
                .map(|o| {
                    (
                        o.role().to_owned(),
                        MappedVariable {
                            name: o.fmu_name().into(),
                            unit: o.unit().into(),
                        },
                    )
                })
                .collect(),
            parameters: BTreeMap::new(),
        }
    }

    /// Reads and checks a map file (roles and units; the variables are checked against an FMU
    /// when the plant opens it).
    pub fn load(path: &Path) -> Result<Self, FmuError> {
        let text = std::fs::read_to_string(path).map_err(|e| FmuError::Map {
            map: path.display().to_string(),
            problem: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    pub fn parse(text: &str, source: &str) -> Result<Self, FmuError> {
        let map: VariableMap = toml::from_str(text).map_err(|e| FmuError::Map {
            map: source.into(),
            problem: e.to_string().replace('\n', " "),
        })?;
        map.check_roles(source)?;
        Ok(map)
    }

    fn check_roles(&self, source: &str) -> Result<(), FmuError> {
        let problem = |p: String| FmuError::Map {
            map: source.into(),
            problem: p,
        };
        for (role, var) in &self.outputs {
            let output = Output::from_role(role).ok_or_else(|| {
                problem(format!(
                    "unknown output role `{role}` (known: {})",
                    Output::ALL.map(|o| o.role()).join(", ")
                ))
            })?;
            if conversion(&var.unit, output.unit()).is_none() {
                return Err(problem(format!(
                    "output `{role}` (`{}`): unit `{}` cannot be converted to `{}`",
                    var.name,
                    var.unit,
                    output.unit()
                )));
            }
        }
        for required in REQUIRED_OUTPUTS {
            if !self.outputs.contains_key(required.role()) {
                return Err(problem(format!("output `{}` is required", required.role())));
            }
        }
        if !self.outputs.contains_key(Output::HpElectricPower.role())
            && !self.outputs.contains_key(Output::HpElectricEnergy.role())
        {
            return Err(problem(
                "one of the outputs `hp_electric_w` or `hp_electric_energy_j` is required".into(),
            ));
        }
        for (input, var, unit) in [
            ("hp_set", &self.inputs.hp_set, "degC"),
            ("pump_modulation", &self.inputs.pump_modulation, "1"),
        ] {
            if conversion(unit, &var.unit).is_none() {
                return Err(problem(format!(
                    "input `{input}` (`{}`): unit `{}` is not compatible with `{unit}`",
                    var.name, var.unit
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_go_both_ways() {
        let k = conversion("degC", "K").unwrap();
        assert_eq!(21.0 * k.scale + k.offset, 294.15);
        let back = conversion("K", "degC").unwrap();
        assert!((294.15 * back.scale + back.offset - 21.0).abs() < 1e-12);
        let pct = conversion("1", "%").unwrap();
        assert_eq!(0.3 * pct.scale, 30.0);
        assert_eq!(conversion("kWh", "J").unwrap().scale, 3.6e6);
        assert!(conversion("W", "degC").is_none());
    }

    #[test]
    fn default_map_is_valid_and_complete() {
        let m = VariableMap::heatflex_default();
        m.check_roles("default").unwrap();
        assert_eq!(m.outputs.len(), Output::ALL.len());
    }

    #[test]
    fn bad_maps_name_the_problem() {
        let base = r#"
            [inputs]
            hp_set = { name = "a", unit = "degC" }
            pump_modulation = { name = "b", unit = "1" }
            [outputs]
            indoor_c = { name = "c", unit = "K" }
            tank_c = { name = "d", unit = "degC" }
            outdoor_c = { name = "e", unit = "degC" }
        "#;
        let err = VariableMap::parse(base, "m.toml").unwrap_err().to_string();
        assert!(err.contains("hp_electric"), "{err}");
        let err = VariableMap::parse(
            &format!("{base}\nhp_electric_w = {{ name = \"f\", unit = \"K\" }}"),
            "m.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("`hp_electric_w`") && err.contains("cannot be converted"),
            "{err}"
        );
        let err = VariableMap::parse(
            &format!("{base}\nheat = {{ name = \"f\", unit = \"W\" }}"),
            "m.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("unknown output role `heat`"), "{err}");
        assert!(err.starts_with("variable map m.toml"), "{err}");
        let ok = format!("{base}\nhp_electric_energy_j = {{ name = \"f\", unit = \"kWh\" }}");
        VariableMap::parse(&ok, "m.toml").unwrap();
    }
}
