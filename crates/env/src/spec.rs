//! The policy interface spec: observation names, order, units and normalisation, and the action
//! space. Its hash goes into every exported policy; the service refuses a policy whose hash
//! differs, so a policy always sees the observations it was trained on.

use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::action::{OFFSET_CHOICES, PUMP_CHOICES};
use crate::observation::OBSERVATION_NAMES;

/// Version of the spec layout (bump when the meaning of an observation changes).
pub const SPEC_VERSION: u32 = 1;

/// Per observation: unit, and the fixed affine normalisation `(x − offset) / scale` the policy
/// network's input sees (applied inside the exported ONNX graph).
pub const OBSERVATION_UNITS: [(&str, f64, f64); 28] = [
    ("1", 0.0, 1.0),        // day_sin
    ("1", 0.0, 1.0),        // day_cos
    ("1", 0.0, 1.0),        // year_sin
    ("1", 0.0, 1.0),        // year_cos
    ("degC", 40.0, 10.0),   // temp_tank
    ("degC", 21.0, 2.0),    // temp_indoor
    ("K", 0.0, 0.1),        // temp_indoor_dt
    ("kWh", 0.25, 0.25),    // load_sup_ener_dt
    ("kW", 1.5, 1.5),       // elec_demand
    ("kWh", 1.0, 1.0),      // elec_demand_h
    ("kW", 0.0, 1.5),       // elcons_change
    ("SEK/kWh", 0.6, 0.6),  // elec_price
    ("SEK/kWh", 0.0, 0.2),  // price_change
    ("g/kWh", 25.0, 10.0),  // co2_val
    ("g/kWh", 0.0, 3.0),    // co2_change
    ("degC", 0.0, 10.0),    // temp_outdoor
    ("W/m2", 100.0, 200.0), // irradiance_ghi
    ("1", 0.0, 1.0),        // flex_req_signal
    ("kWh", 0.0, 1.0),      // flex_limit_min
    ("kWh", 0.0, 1.0),      // flex_limit_max
    ("kWh", 0.0, 0.5),      // forecast_diff
    ("1", 0.5, 0.5),        // load_circ
    ("degC", 40.0, 10.0),   // temp_set_tank
    ("1", 2.0, 1.0),        // mode
    ("degC", 21.0, 1.0),    // temp_set
    ("kW", 3.0, 1.0),       // elec_demand_nom
    ("SEK/kWh", 0.4, 0.4),  // base_price
    ("g/kWh", 25.0, 25.0),  // base_co2
];

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObservationSpec {
    pub name: &'static str,
    pub unit: &'static str,
    pub offset: f64,
    pub scale: f64,
}

/// The complete interface a policy is trained against.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PolicySpec {
    pub version: u32,
    pub observations: Vec<ObservationSpec>,
    /// `MultiDiscrete` sizes: heating-curve offset index (−3..+3), pump index (0.0..1.0).
    pub action_nvec: [u8; 2],
    pub control_step_s: f64,
}

impl PolicySpec {
    pub fn current() -> Self {
        Self {
            version: SPEC_VERSION,
            observations: OBSERVATION_NAMES
                .iter()
                .zip(OBSERVATION_UNITS)
                .map(|(name, (unit, offset, scale))| ObservationSpec {
                    name,
                    unit,
                    offset,
                    scale,
                })
                .collect(),
            action_nvec: [OFFSET_CHOICES, PUMP_CHOICES],
            control_step_s: crate::period::CONTROL_STEP_S,
        }
    }

    /// SHA-256 of the spec's canonical JSON, hex.
    pub fn hash(&self) -> String {
        let json = serde_json::to_string(self).expect("the spec serialises");
        sha256_hex(json.as_bytes())
    }
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// SHA-256 of everything a training run is frozen on: the policy spec, the default house and the
/// reward weights. Training records it when a curriculum starts and refuses to resume under a
/// different one; export writes it into the manifest.
pub fn training_hash() -> String {
    training_hash_with(&crate::reward::RewardWeights::default())
}

/// [`training_hash`] of a curriculum that sets its own reward weights (its `[reward]` table).
pub fn training_hash_with(rewards: &crate::reward::RewardWeights) -> String {
    let frozen = serde_json::json!({
        "spec": PolicySpec::current(),
        "house": heatflex_house::HouseParams::default(),
        "rewards": rewards,
    });
    sha256_hex(frozen.to_string().as_bytes())
}

/// The observation as the policy network sees it: `(x − offset) / scale`.
pub fn normalise(raw: &[f32; 28]) -> [f32; 28] {
    let mut out = [0.0f32; 28];
    for (i, (_, offset, scale)) in OBSERVATION_UNITS.iter().enumerate() {
        out[i] = ((raw[i] as f64 - offset) / scale) as f32;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_hash_is_stable_and_sensitive() {
        let a = PolicySpec::current();
        assert_eq!(a.hash(), PolicySpec::current().hash());
        assert_eq!(a.hash().len(), 64);
        let mut b = a.clone();
        b.observations.swap(0, 1);
        assert_ne!(a.hash(), b.hash(), "order matters");
        let mut c = a.clone();
        c.observations[5].scale = 3.0;
        assert_ne!(a.hash(), c.hash(), "normalisation matters");
    }
}
