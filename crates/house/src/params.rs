//! Every physical parameter of the reference house, with its unit in the name. Defaults come from
//! the study (SPEC §1) or are choices named and justified in `docs/model.md`; a test keeps that
//! document and this list in step. Each parameter also carries the physically meaningful range
//! that overrides are validated against.

use serde::{Deserialize, Serialize};

/// A parameter that cannot be accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("parameter `{field}` = {value} is outside its physical range {lo}..{hi}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        lo: f64,
        hi: f64,
    },
    #[error("parameter `{field}` = {value} must be {rule}")]
    Relation {
        field: &'static str,
        value: f64,
        rule: &'static str,
    },
    #[error("parameter `{field}` must be a whole number, not {value}")]
    NotInteger { field: &'static str, value: f64 },
    #[error("unknown parameter `{0}`")]
    Unknown(String),
}

impl ParamError {
    /// The name of the offending parameter.
    pub fn field(&self) -> &str {
        match self {
            ParamError::OutOfRange { field, .. }
            | ParamError::Relation { field, .. }
            | ParamError::NotInteger { field, .. } => field,
            ParamError::Unknown(name) => name,
        }
    }
}

/// Conversion of a parameter's value to and from the `f64` used by generic interfaces (FMU
/// variables, API overrides).
trait ParamValue: Copy {
    fn to_f64(self) -> f64;
    fn from_f64(v: f64) -> Option<Self>;
}

impl ParamValue for f64 {
    fn to_f64(self) -> f64 {
        self
    }
    fn from_f64(v: f64) -> Option<Self> {
        Some(v)
    }
}

impl ParamValue for u32 {
    fn to_f64(self) -> f64 {
        self as f64
    }
    fn from_f64(v: f64) -> Option<Self> {
        (v.fract() == 0.0 && (0.0..=u32::MAX as f64).contains(&v)).then_some(v as u32)
    }
}

fn check_range(field: &'static str, value: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(ParamError::OutOfRange {
            field,
            value,
            lo,
            hi,
        })
    }
}

macro_rules! house_params {
    ($( $name:ident : $ty:ty = $default:expr, $lo:expr, $hi:expr; )*) => {
        /// Parameters of the house, its heating system and the numerical scheme.
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct HouseParams {
            $( pub $name: $ty, )*
        }

        impl Default for HouseParams {
            fn default() -> Self {
                Self { $( $name: $default, )* }
            }
        }

        impl HouseParams {
            /// Names of all parameters, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$( stringify!($name) ),*];

            /// The value of a parameter by name.
            pub fn get(&self, name: &str) -> Option<f64> {
                match name {
                    $( stringify!($name) => Some(ParamValue::to_f64(self.$name)), )*
                    _ => None,
                }
            }

            /// Sets a parameter by name after checking its range (not the relations between
            /// parameters: call `validate` once all are set).
            pub fn set(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
                match name {
                    $( stringify!($name) => {
                        check_range(stringify!($name), value, $lo as f64, $hi as f64)?;
                        self.$name = <$ty as ParamValue>::from_f64(value).ok_or(
                            ParamError::NotInteger { field: stringify!($name), value },
                        )?;
                        Ok(())
                    } )*
                    _ => Err(ParamError::Unknown(name.to_owned())),
                }
            }

            /// The accepted range of a parameter by name.
            pub fn range(name: &str) -> Option<(f64, f64)> {
                match name {
                    $( stringify!($name) => Some(($lo as f64, $hi as f64)), )*
                    _ => None,
                }
            }

            /// Checks every parameter against its range and the relations between them; names
            /// the first offender.
            pub fn validate(&self) -> Result<(), ParamError> {
                $( check_range(stringify!($name), ParamValue::to_f64(self.$name), $lo as f64, $hi as f64)?; )*
                self.validate_relations()
            }
        }
    };
}

house_params! {
    // --- envelope (study: TABULA Swedish single-family house) ---
    floor_area_m2: f64 = 106.2, 20.0, 1000.0;
    air_volume_m3: f64 = 265.5, 40.0, 3000.0;
    heat_capacity_j_per_k: f64 = 17_204_400.0, 1e6, 1e9;
    transmission_w_per_k: f64 = 113.0, 10.0, 2000.0;
    air_change_rate_per_h: f64 = 0.0, 0.0, 5.0;
    air_heat_capacity_j_per_m3_k: f64 = 1224.0, 1000.0, 1400.0;
    internal_gains_w_per_m2: f64 = 0.0, 0.0, 20.0;
    indoor_setpoint_c: f64 = 21.0, 15.0, 26.0;
    // --- windows (solar apertures) ---
    window_area_south_m2: f64 = 6.4, 0.0, 200.0;
    window_area_east_m2: f64 = 3.2, 0.0, 200.0;
    window_area_west_m2: f64 = 3.2, 0.0, 200.0;
    window_area_north_m2: f64 = 3.2, 0.0, 200.0;
    window_g_value: f64 = 0.5, 0.0, 1.0;
    window_frame_fraction: f64 = 0.3, 0.0, 1.0;
    window_shading_factor: f64 = 0.6, 0.0, 1.0;
    window_non_perpendicular_factor: f64 = 0.9, 0.0, 1.0;
    // --- radiator (EN 442 characteristic) ---
    radiator_nominal_w: f64 = 7000.0, 500.0, 50_000.0;
    radiator_exponent: f64 = 1.3, 1.0, 1.6;
    radiator_nominal_supply_c: f64 = 55.0, 30.0, 90.0;
    radiator_nominal_return_c: f64 = 45.0, 25.0, 85.0;
    radiator_nominal_room_c: f64 = 20.0, 15.0, 24.0;
    // --- load-side circulation pump ---
    pump_nominal_flow_kg_per_s: f64 = 7000.0 / (4186.0 * 10.0), 0.01, 5.0;
    pump_full_power_w: f64 = 45.0, 0.0, 500.0;
    // --- buffer tank ---
    tank_volume_m3: f64 = 0.75, 0.05, 5.0;
    tank_loss_w_per_k: f64 = 1.92, 0.0, 20.0;
    // --- heat pump (water-to-water, scroll, variable speed) ---
    hp_heating_capacity_w: f64 = 12_000.0, 1000.0, 50_000.0;
    hp_condenser_flow_kg_per_s: f64 = 12_000.0 / (4186.0 * 5.0), 0.05, 5.0;
    hp_carnot_efficiency: f64 = 0.5, 0.2, 0.7;
    hp_condenser_approach_k: f64 = 3.0, 0.5, 10.0;
    hp_evaporator_approach_k: f64 = 3.0, 0.5, 10.0;
    source_inlet_c: f64 = 10.0, -10.0, 30.0;
    source_outlet_c: f64 = 8.0, -15.0, 29.0;
    hp_min_speed: f64 = 0.2, 0.0, 1.0;
    hp_pi_gain_per_k: f64 = 0.5, 0.01, 10.0;
    hp_pi_integral_time_s: f64 = 1200.0, 10.0, 36_000.0;
    hp_hysteresis_half_width_k: f64 = 0.5, 0.05, 10.0;
    hp_max_setpoint_c: f64 = 60.0, 30.0, 75.0;
    // --- heating curve ---
    curve_supply_at_0c_c: f64 = 40.0, 20.0, 70.0;
    curve_slope_k_per_k: f64 = 0.6, 0.0, 3.0;
    curve_offset_step_k: f64 = 3.0, 0.0, 10.0;
    curve_min_supply_c: f64 = 20.0, 10.0, 40.0;
    // --- water ---
    water_density_kg_per_m3: f64 = 1000.0, 950.0, 1005.0;
    water_specific_heat_j_per_kg_k: f64 = 4186.0, 4100.0, 4220.0;
    // --- numerics and initial state ---
    substeps_per_step: u32 = 6, 1, 600;
    initial_indoor_c: f64 = 21.0, 5.0, 35.0;
    initial_tank_c: f64 = 38.0, 5.0, 80.0;
}

impl HouseParams {
    fn validate_relations(&self) -> Result<(), ParamError> {
        let relation = |ok: bool, field: &'static str, value: f64, rule: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(ParamError::Relation { field, value, rule })
            }
        };
        relation(
            self.radiator_nominal_return_c > self.radiator_nominal_room_c
                && self.radiator_nominal_supply_c > self.radiator_nominal_return_c,
            "radiator_nominal_return_c",
            self.radiator_nominal_return_c,
            "between radiator_nominal_room_c and radiator_nominal_supply_c",
        )?;
        relation(
            self.source_outlet_c < self.source_inlet_c,
            "source_outlet_c",
            self.source_outlet_c,
            "below source_inlet_c",
        )?;
        relation(
            self.curve_min_supply_c < self.hp_max_setpoint_c,
            "curve_min_supply_c",
            self.curve_min_supply_c,
            "below hp_max_setpoint_c",
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn get_set_and_validate_by_name() {
        let mut p = HouseParams::default();
        assert!(p.validate().is_ok());
        assert_eq!(HouseParams::NAMES.len(), 46);
        assert_eq!(p.get("tank_volume_m3"), Some(0.75));
        p.set("tank_volume_m3", 1.0).unwrap();
        assert_eq!(p.tank_volume_m3, 1.0);
        let err = p.set("tank_volume_m3", 50.0).unwrap_err();
        assert_eq!(err.field(), "tank_volume_m3");
        assert!(err.to_string().contains("0.05..5"), "{err}");
        assert!(matches!(
            p.set("substeps_per_step", 2.5),
            Err(ParamError::NotInteger { .. })
        ));
        p.set("substeps_per_step", 12.0).unwrap();
        assert_eq!(p.substeps_per_step, 12);
        assert!(matches!(p.set("colour", 1.0), Err(ParamError::Unknown(_))));
        p.source_outlet_c = 11.0;
        assert_eq!(p.validate().unwrap_err().field(), "source_outlet_c");
    }
}
