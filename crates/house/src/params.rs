//! Every physical parameter of the reference house, with its unit in the name. Defaults come from
//! the study (SPEC §1) or are choices named and justified in `docs/model.md`; a test keeps that
//! document and this struct in step.

use serde::{Deserialize, Serialize};

/// Parameters of the house, its heating system and the numerical scheme.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HouseParams {
    // --- envelope (study: TABULA Swedish single-family house) ---
    pub floor_area_m2: f64,
    pub air_volume_m3: f64,
    pub heat_capacity_j_per_k: f64,
    pub transmission_w_per_k: f64,
    pub air_change_rate_per_h: f64,
    pub air_heat_capacity_j_per_m3_k: f64,
    pub internal_gains_w_per_m2: f64,
    pub indoor_setpoint_c: f64,

    // --- windows (solar apertures) ---
    pub window_area_south_m2: f64,
    pub window_area_east_m2: f64,
    pub window_area_west_m2: f64,
    pub window_area_north_m2: f64,
    pub window_g_value: f64,
    pub window_frame_fraction: f64,
    pub window_shading_factor: f64,
    pub window_non_perpendicular_factor: f64,

    // --- radiator (EN 442 characteristic) ---
    pub radiator_nominal_w: f64,
    pub radiator_exponent: f64,
    pub radiator_nominal_supply_c: f64,
    pub radiator_nominal_return_c: f64,
    pub radiator_nominal_room_c: f64,

    // --- load-side circulation pump ---
    pub pump_nominal_flow_kg_per_s: f64,
    pub pump_full_power_w: f64,

    // --- buffer tank ---
    pub tank_volume_m3: f64,
    pub tank_loss_w_per_k: f64,

    // --- heat pump (water-to-water, scroll, on/off) ---
    pub hp_heating_capacity_w: f64,
    pub hp_condenser_flow_kg_per_s: f64,
    pub hp_carnot_efficiency: f64,
    pub hp_condenser_approach_k: f64,
    pub hp_evaporator_approach_k: f64,
    pub source_inlet_c: f64,
    pub source_outlet_c: f64,
    pub hp_hysteresis_half_width_k: f64,
    pub hp_max_setpoint_c: f64,

    // --- heating curve ---
    pub curve_supply_at_0c_c: f64,
    pub curve_slope_k_per_k: f64,
    pub curve_offset_step_k: f64,
    pub curve_min_supply_c: f64,

    // --- water ---
    pub water_density_kg_per_m3: f64,
    pub water_specific_heat_j_per_kg_k: f64,

    // --- numerics and initial state ---
    pub substeps_per_step: u32,
    pub initial_indoor_c: f64,
    pub initial_tank_c: f64,
}

impl Default for HouseParams {
    fn default() -> Self {
        Self {
            floor_area_m2: 106.2,
            air_volume_m3: 265.5,
            heat_capacity_j_per_k: 17_204_400.0,
            transmission_w_per_k: 113.0,
            air_change_rate_per_h: 0.5,
            air_heat_capacity_j_per_m3_k: 1224.0,
            internal_gains_w_per_m2: 3.0,
            indoor_setpoint_c: 21.0,

            window_area_south_m2: 6.4,
            window_area_east_m2: 3.2,
            window_area_west_m2: 3.2,
            window_area_north_m2: 3.2,
            window_g_value: 0.5,
            window_frame_fraction: 0.3,
            window_shading_factor: 0.6,
            window_non_perpendicular_factor: 0.9,

            radiator_nominal_w: 7000.0,
            radiator_exponent: 1.3,
            radiator_nominal_supply_c: 55.0,
            radiator_nominal_return_c: 45.0,
            radiator_nominal_room_c: 20.0,

            pump_nominal_flow_kg_per_s: 7000.0 / (4186.0 * 10.0),
            pump_full_power_w: 45.0,

            tank_volume_m3: 0.75,
            tank_loss_w_per_k: 2.0,

            hp_heating_capacity_w: 12_000.0,
            hp_condenser_flow_kg_per_s: 12_000.0 / (4186.0 * 5.0),
            hp_carnot_efficiency: 0.5,
            hp_condenser_approach_k: 3.0,
            hp_evaporator_approach_k: 3.0,
            source_inlet_c: 10.0,
            source_outlet_c: 8.0,
            hp_hysteresis_half_width_k: 1.5,
            hp_max_setpoint_c: 60.0,

            curve_supply_at_0c_c: 40.0,
            curve_slope_k_per_k: 0.6,
            curve_offset_step_k: 3.0,
            curve_min_supply_c: 20.0,

            water_density_kg_per_m3: 1000.0,
            water_specific_heat_j_per_kg_k: 4186.0,

            substeps_per_step: 6,
            initial_indoor_c: 21.0,
            initial_tank_c: 38.0,
        }
    }
}

/// A parameter outside its physical range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("parameter `{field}` = {value} is outside its physical range {range}")]
pub struct ParamError {
    pub field: &'static str,
    pub value: f64,
    pub range: &'static str,
}

impl HouseParams {
    /// Checks every parameter against a physically meaningful range; names the first offender.
    pub fn validate(&self) -> Result<(), ParamError> {
        let checks: [(&'static str, f64, f64, f64, &'static str); 43] = [
            (
                "floor_area_m2",
                self.floor_area_m2,
                20.0,
                1000.0,
                "20..1000",
            ),
            (
                "air_volume_m3",
                self.air_volume_m3,
                40.0,
                3000.0,
                "40..3000",
            ),
            (
                "heat_capacity_j_per_k",
                self.heat_capacity_j_per_k,
                1e6,
                1e9,
                "1e6..1e9",
            ),
            (
                "transmission_w_per_k",
                self.transmission_w_per_k,
                10.0,
                2000.0,
                "10..2000",
            ),
            (
                "air_change_rate_per_h",
                self.air_change_rate_per_h,
                0.0,
                5.0,
                "0..5",
            ),
            (
                "air_heat_capacity_j_per_m3_k",
                self.air_heat_capacity_j_per_m3_k,
                1000.0,
                1400.0,
                "1000..1400",
            ),
            (
                "internal_gains_w_per_m2",
                self.internal_gains_w_per_m2,
                0.0,
                20.0,
                "0..20",
            ),
            (
                "indoor_setpoint_c",
                self.indoor_setpoint_c,
                15.0,
                26.0,
                "15..26",
            ),
            (
                "window_area_south_m2",
                self.window_area_south_m2,
                0.0,
                200.0,
                "0..200",
            ),
            (
                "window_area_east_m2",
                self.window_area_east_m2,
                0.0,
                200.0,
                "0..200",
            ),
            (
                "window_area_west_m2",
                self.window_area_west_m2,
                0.0,
                200.0,
                "0..200",
            ),
            (
                "window_area_north_m2",
                self.window_area_north_m2,
                0.0,
                200.0,
                "0..200",
            ),
            ("window_g_value", self.window_g_value, 0.0, 1.0, "0..1"),
            (
                "window_frame_fraction",
                self.window_frame_fraction,
                0.0,
                1.0,
                "0..1",
            ),
            (
                "window_shading_factor",
                self.window_shading_factor,
                0.0,
                1.0,
                "0..1",
            ),
            (
                "window_non_perpendicular_factor",
                self.window_non_perpendicular_factor,
                0.0,
                1.0,
                "0..1",
            ),
            (
                "radiator_nominal_w",
                self.radiator_nominal_w,
                500.0,
                50_000.0,
                "500..50000",
            ),
            (
                "radiator_exponent",
                self.radiator_exponent,
                1.0,
                1.6,
                "1.0..1.6",
            ),
            (
                "radiator_nominal_supply_c",
                self.radiator_nominal_supply_c,
                30.0,
                90.0,
                "30..90",
            ),
            (
                "radiator_nominal_return_c",
                self.radiator_nominal_return_c,
                25.0,
                85.0,
                "25..85",
            ),
            (
                "radiator_nominal_room_c",
                self.radiator_nominal_room_c,
                15.0,
                24.0,
                "15..24",
            ),
            (
                "pump_nominal_flow_kg_per_s",
                self.pump_nominal_flow_kg_per_s,
                0.01,
                5.0,
                "0.01..5",
            ),
            (
                "pump_full_power_w",
                self.pump_full_power_w,
                0.0,
                500.0,
                "0..500",
            ),
            ("tank_volume_m3", self.tank_volume_m3, 0.05, 5.0, "0.05..5"),
            (
                "tank_loss_w_per_k",
                self.tank_loss_w_per_k,
                0.0,
                20.0,
                "0..20",
            ),
            (
                "hp_heating_capacity_w",
                self.hp_heating_capacity_w,
                1000.0,
                50_000.0,
                "1000..50000",
            ),
            (
                "hp_condenser_flow_kg_per_s",
                self.hp_condenser_flow_kg_per_s,
                0.05,
                5.0,
                "0.05..5",
            ),
            (
                "hp_carnot_efficiency",
                self.hp_carnot_efficiency,
                0.2,
                0.7,
                "0.2..0.7",
            ),
            (
                "hp_condenser_approach_k",
                self.hp_condenser_approach_k,
                0.5,
                10.0,
                "0.5..10",
            ),
            (
                "hp_evaporator_approach_k",
                self.hp_evaporator_approach_k,
                0.5,
                10.0,
                "0.5..10",
            ),
            (
                "source_inlet_c",
                self.source_inlet_c,
                -10.0,
                30.0,
                "-10..30",
            ),
            (
                "source_outlet_c",
                self.source_outlet_c,
                -15.0,
                29.0,
                "-15..29",
            ),
            (
                "hp_hysteresis_half_width_k",
                self.hp_hysteresis_half_width_k,
                0.1,
                10.0,
                "0.1..10",
            ),
            (
                "hp_max_setpoint_c",
                self.hp_max_setpoint_c,
                30.0,
                75.0,
                "30..75",
            ),
            (
                "curve_supply_at_0c_c",
                self.curve_supply_at_0c_c,
                20.0,
                70.0,
                "20..70",
            ),
            (
                "curve_slope_k_per_k",
                self.curve_slope_k_per_k,
                0.0,
                3.0,
                "0..3",
            ),
            (
                "curve_offset_step_k",
                self.curve_offset_step_k,
                0.0,
                10.0,
                "0..10",
            ),
            (
                "curve_min_supply_c",
                self.curve_min_supply_c,
                10.0,
                40.0,
                "10..40",
            ),
            (
                "water_density_kg_per_m3",
                self.water_density_kg_per_m3,
                950.0,
                1005.0,
                "950..1005",
            ),
            (
                "water_specific_heat_j_per_kg_k",
                self.water_specific_heat_j_per_kg_k,
                4100.0,
                4220.0,
                "4100..4220",
            ),
            (
                "substeps_per_step",
                self.substeps_per_step as f64,
                1.0,
                600.0,
                "1..600",
            ),
            (
                "initial_indoor_c",
                self.initial_indoor_c,
                5.0,
                35.0,
                "5..35",
            ),
            ("initial_tank_c", self.initial_tank_c, 5.0, 80.0, "5..80"),
        ];
        for (field, value, lo, hi, range) in checks {
            if !value.is_finite() || value < lo || value > hi {
                return Err(ParamError {
                    field,
                    value,
                    range,
                });
            }
        }
        let relation = |ok: bool, field: &'static str, value: f64, range: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(ParamError {
                    field,
                    value,
                    range,
                })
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
