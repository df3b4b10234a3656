//! Physical checks of the native house model against analytic results.

use std::sync::Arc;

use heatflex_house::plant::envelope_loss_coefficient;
use heatflex_house::{HouseParams, NativePlant, Plant, PlantInput, WeatherSeries};

/// With constant outdoor temperature and no sun, the heat the house takes to hold 21 °C equals
/// the envelope loss coefficient times the temperature difference, less the internal gains.
#[test]
fn steady_state_heat_matches_loss_coefficients() {
    let params = HouseParams::default();
    for outdoor in [-15.0, -5.0, 5.0] {
        let weather = Arc::new(WeatherSeries::constant(outdoor, 0.0, [0.0; 4]));
        let mut plant = NativePlant::new(params, weather, 0.0).unwrap();
        // A PI controller on the pump modulation (continuous, so the indoor node settles).
        let (mut integral, mut modulation) = (0.5, 0.5);
        let hp_set = 50.0;
        for _ in 0..(20 * 1440) {
            let m = plant
                .step(
                    PlantInput {
                        hp_set_c: hp_set,
                        pump_modulation: modulation,
                    },
                    60.0,
                )
                .unwrap();
            let error = 21.0 - m.indoor_c;
            integral = (integral + 2e-4 * error).clamp(0.0, 1.0);
            modulation = (integral + 2.0 * error).clamp(0.0, 1.0);
        }
        // Measure over the last two days.
        let before = plant.ledger();
        let (house_before, _) = plant.stored_heat_j();
        let mut indoor_sum = 0.0;
        let steps = 2 * 1440;
        for _ in 0..steps {
            let m = plant
                .step(
                    PlantInput {
                        hp_set_c: hp_set,
                        pump_modulation: modulation,
                    },
                    60.0,
                )
                .unwrap();
            indoor_sum += m.indoor_c;
            let error = 21.0 - m.indoor_c;
            integral = (integral + 2e-4 * error).clamp(0.0, 1.0);
            modulation = (integral + 2.0 * error).clamp(0.0, 1.0);
        }
        let after = plant.ledger();
        let (house_after, _) = plant.stored_heat_j();
        let seconds = steps as f64 * 60.0;
        let mean_indoor = indoor_sum / steps as f64;
        assert!(
            (mean_indoor - 21.0).abs() < 0.02,
            "indoor {mean_indoor} at {outdoor} degC"
        );
        let heat_into_house = ((after.load_heat_j - before.load_heat_j)
            + (after.tank_loss_j - before.tank_loss_j)
            - (house_after - house_before))
            / seconds;
        let analytic = envelope_loss_coefficient(&params) * (mean_indoor - outdoor)
            - params.internal_gains_w_per_m2 * params.floor_area_m2;
        let h = params.transmission_w_per_k
            + params.air_change_rate_per_h
                * params.air_volume_m3
                * params.air_heat_capacity_j_per_m3_k
                / 3600.0;
        assert!((envelope_loss_coefficient(&params) - h).abs() < 1e-9);
        let rel = (heat_into_house - analytic).abs() / analytic;
        assert!(
            rel < 0.01,
            "outdoor {outdoor}: delivered {heat_into_house:.1} W, analytic {analytic:.1} W ({:.3} %)",
            rel * 100.0
        );
    }
}

/// The tank alone, with the pump off and the compressor held off (setpoint far below the tank),
/// cools exponentially towards the indoor temperature with time constant C_tank / UA_tank.
#[test]
fn tank_standing_loss_follows_its_time_constant() {
    let params = HouseParams {
        initial_tank_c: 50.0,
        internal_gains_w_per_m2: 0.0,
        ..HouseParams::default()
    };
    let weather = Arc::new(WeatherSeries::constant(21.0, 0.0, [0.0; 4]));
    let mut plant = NativePlant::new(params, weather, 0.0).unwrap();
    let hours = 24;
    let mut m = plant.measurements();
    let mut indoor_sum = 0.0;
    for _ in 0..(hours * 60) {
        m = plant
            .step(
                PlantInput {
                    hp_set_c: 10.0,
                    pump_modulation: 0.0,
                },
                60.0,
            )
            .unwrap();
        indoor_sum += m.indoor_c;
    }
    let indoor_mean = indoor_sum / (hours * 60) as f64;
    let c_tank = params.tank_volume_m3
        * params.water_density_kg_per_m3
        * params.water_specific_heat_j_per_kg_k;
    let tau = c_tank / params.tank_loss_w_per_k;
    // The indoor node barely moves (its capacity is 5x larger and the outdoors holds it).
    assert!((indoor_mean - 21.0).abs() < 0.3, "{indoor_mean}");
    let expected = indoor_mean + (50.0 - indoor_mean) * (-(hours as f64 * 3600.0) / tau).exp();
    assert!(
        (m.tank_c - expected).abs() < 0.05,
        "{} vs {expected}",
        m.tank_c
    );
    assert_eq!(m.hp_electric_w, 0.0);
}
