//! Season-long checks of the house under the rule-based benchmark, on the real data.

use std::sync::Arc;

use chrono::NaiveDate;
use heatflex_env::{Period, Rbc, RunOptions, run};
use heatflex_house::{
    Dataset, HouseParams, Measurements, NativePlant, Plant, PlantError, PlantInput,
};

fn date(s: &str) -> NaiveDate {
    s.parse().unwrap()
}

/// Passes the steps through to the real plant and keeps every measurement and input.
struct Recording {
    inner: NativePlant,
    steps: Vec<Measurements>,
    inputs: Vec<PlantInput>,
}

impl Plant for Recording {
    fn time_s(&self) -> f64 {
        self.inner.time_s()
    }
    fn measurements(&self) -> Measurements {
        self.inner.measurements()
    }
    fn step(&mut self, input: PlantInput, dt_s: f64) -> Result<Measurements, PlantError> {
        let m = self.inner.step(input, dt_s)?;
        self.steps.push(m);
        self.inputs.push(input);
        Ok(m)
    }
}

fn rbc_run(start: &str, end: &str) -> (Recording, heatflex_env::RunOutcome) {
    let data = Dataset::embedded().unwrap();
    let params = HouseParams::default();
    let period = Period::from_dates(date(start), date(end)).unwrap();
    let mut plant = Recording {
        inner: NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap(),
        steps: Vec::new(),
        inputs: Vec::new(),
    };
    let outcome = run(
        &mut plant,
        &mut Rbc::default(),
        &data.signals,
        &params,
        period,
        RunOptions::default(),
    )
    .unwrap();
    (plant, outcome)
}

/// Over January, the heat pump's heat equals the change in stored heat (tank and house) plus the
/// losses plus what the house absorbed from the radiator, each from its own ledger entry.
#[test]
fn energy_balance_over_a_month() {
    let data = Dataset::embedded().unwrap();
    let params = HouseParams::default();
    let period = Period::from_dates(date("2024-01-01"), date("2024-02-01")).unwrap();
    let mut plant =
        NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
    let (house0, tank0) = plant.stored_heat_j();
    run(
        &mut plant,
        &mut Rbc::default(),
        &data.signals,
        &params,
        period,
        RunOptions::default(),
    )
    .unwrap();
    let (house1, tank1) = plant.stored_heat_j();
    let l = plant.ledger();
    // Tank side: heat pump → stored in the tank + standing loss + delivered to the radiator.
    let tank_side = (tank1 - tank0) + l.tank_loss_j + l.load_heat_j;
    let rel_tank = (l.hp_heat_j - tank_side).abs() / l.hp_heat_j;
    assert!(
        rel_tank < 0.005,
        "tank balance off by {:.4} %",
        rel_tank * 100.0
    );
    // House side: what the house absorbed = stored + lost through the envelope − free gains.
    let absorbed = l.load_heat_j + l.tank_loss_j;
    let house_side = (house1 - house0) + l.envelope_loss_j - l.solar_gain_j - l.internal_gain_j;
    let rel_house = (absorbed - house_side).abs() / absorbed;
    assert!(
        rel_house < 0.005,
        "house balance off by {:.4} %",
        rel_house * 100.0
    );
    // The whole system: heat pump heat = Δ stored (both) + envelope loss − free gains.
    let total = (tank1 - tank0) + (house1 - house0) + l.envelope_loss_j
        - l.solar_gain_j
        - l.internal_gain_j;
    let rel = (l.hp_heat_j - total).abs() / l.hp_heat_j;
    assert!(rel < 0.005, "system balance off by {:.4} %", rel * 100.0);
    // A month of Stockholm January needs thousands of kWh, not a handful.
    assert!(l.hp_heat_j / 3.6e6 > 1500.0, "{} kWh", l.hp_heat_j / 3.6e6);
}

/// COP stays above 1 and below the Carnot limit of the same water streams, in every step of the
/// evaluation season (Jan–Mar) and the training season (Sep–Dec).
#[test]
fn cop_within_physical_bounds_over_the_seasons() {
    for (start, end) in [("2024-01-01", "2024-04-01"), ("2024-09-01", "2024-12-31")] {
        let (plant, _) = rbc_run(start, end);
        let running: Vec<&Measurements> = plant
            .steps
            .iter()
            .filter(|m| m.hp_electric_w > 0.0)
            .collect();
        assert!(
            running.len() > 1000,
            "the compressor ran in {} steps",
            running.len()
        );
        for m in running {
            assert!(m.cop > 1.0, "COP {} at {} s", m.cop, m.time_s);
            assert!(
                m.cop < m.carnot_cop,
                "COP {} above the Carnot limit {} at {} s",
                m.cop,
                m.carnot_cop,
                m.time_s
            );
        }
    }
}

/// The RBC keeps the house near its 20–22 °C band over Jan–Mar: at least 95 % of the time within
/// half a kelvin of the band, never below 19 °C. The share inside the band itself is printed.
#[test]
fn rbc_keeps_indoor_temperature_near_its_band() {
    let (plant, outcome) = rbc_run("2024-01-01", "2024-04-01");
    let n = plant.steps.len() as f64;
    let near = plant
        .steps
        .iter()
        .filter(|m| (19.5..=22.5).contains(&m.indoor_c))
        .count() as f64
        / n;
    let inside = outcome.kpis.time_in_band_share;
    println!(
        "RBC Jan–Mar: {:.1} % of the time inside 20–22 °C, {:.1} % within 19.5–22.5 °C, min {:.2} °C",
        inside * 100.0,
        near * 100.0,
        outcome.kpis.indoor_min_c
    );
    assert!(
        near >= 0.95,
        "only {:.1} % within 19.5–22.5 °C",
        near * 100.0
    );
    assert!(
        outcome.kpis.indoor_min_c > 19.0,
        "{}",
        outcome.kpis.indoor_min_c
    );
    assert_eq!(outcome.communication_steps, 91 * 1440);
}

/// The compressor tracks the supply setpoint it is given: over Jan–Mar under the RBC the mean
/// tank temperature is within 0.5 K of the mean `hpSet`.
#[test]
fn tank_follows_the_setpoint_over_a_season() {
    let (plant, _) = rbc_run("2024-01-01", "2024-04-01");
    let n = plant.steps.len() as f64;
    let mean_tank = plant.steps.iter().map(|m| m.tank_c).sum::<f64>() / n;
    let mean_set = plant.inputs.iter().map(|i| i.hp_set_c).sum::<f64>() / n;
    println!("RBC Jan–Mar: mean tank {mean_tank:.2} °C, mean hpSet {mean_set:.2} °C");
    assert!(
        (mean_tank - mean_set).abs() <= 0.5,
        "mean tank {mean_tank:.2} °C vs mean hpSet {mean_set:.2} °C"
    );
}
