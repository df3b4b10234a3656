//! The perfect-foresight optimum on the real data: each objective's optimum beats the rule at
//! every heating-curve offset that keeps the band, and each beats the other in its own objective.

use std::sync::Arc;

use heatflex_env::{
    Controller, Kpis, Objective, OptimumController, OptimumPlan, OptimumSettings, Period, Rbc,
    RunOptions, run,
};
use heatflex_house::{Dataset, HouseParams, NativePlant};

fn kpis(data: &Dataset, period: Period, controller: &mut dyn Controller) -> Kpis {
    let params = HouseParams::default();
    let mut plant =
        NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
    run(
        &mut plant,
        controller,
        &data.signals,
        &params,
        period,
        RunOptions::default(),
    )
    .unwrap()
    .kpis
}

fn optimum(data: &Dataset, period: Period, objective: Objective) -> Kpis {
    let plan = OptimumPlan::solve(
        objective,
        OptimumSettings::default(),
        HouseParams::default(),
        Arc::clone(&data.weather),
        &data.signals,
        period,
    )
    .unwrap();
    kpis(data, period, &mut OptimumController::new(Arc::new(plan)))
}

#[test]
fn each_optimum_beats_the_rule_at_every_offset_and_the_other_optimum_in_its_objective() {
    let data = Dataset::embedded().unwrap();
    let date = |s: &str| s.parse().unwrap();
    let period = Period::from_dates(date("2024-01-08"), date("2024-01-10")).unwrap();
    let energy = optimum(&data, period, Objective::Energy);
    let cost = optimum(&data, period, Objective::Cost);
    for k in [&energy, &cost] {
        assert!(k.indoor_min_c >= 19.99 && k.indoor_max_c <= 22.01, "{k:?}");
        assert!(k.tdis_tot_kh < 1e-3, "{k:?}");
    }
    for offset in [-2, -1, 0] {
        let rule = kpis(&data, period, &mut Rbc::with_band(20.0, 22.0, offset));
        assert!(
            energy.total_electricity_kwh < rule.total_electricity_kwh,
            "offset {offset}: {} kWh against the rule's {}",
            energy.total_electricity_kwh,
            rule.total_electricity_kwh
        );
        assert!(
            cost.total_cost_sek < rule.total_cost_sek,
            "offset {offset}: {} SEK against the rule's {}",
            cost.total_cost_sek,
            rule.total_cost_sek
        );
    }
    assert!(energy.total_electricity_kwh < cost.total_electricity_kwh);
    assert!(cost.total_cost_sek < energy.total_cost_sek);
}

/// Solving needs a plant the house's parameters make, and periods of whole hours.
#[test]
fn an_invalid_house_is_refused_with_its_reason() {
    let data = Dataset::embedded().unwrap();
    let period = Period::new(0, 86_400).unwrap();
    let params = HouseParams {
        heat_capacity_j_per_k: -1.0,
        ..HouseParams::default()
    };
    let err = OptimumPlan::solve(
        Objective::Energy,
        OptimumSettings::default(),
        params,
        Arc::clone(&data.weather),
        &data.signals,
        period,
    )
    .unwrap_err();
    assert_eq!(err.controller, "optimum-energy");
    assert!(err.reason.contains("heat_capacity"), "{err}");
    let part_hour = Period::new(0, 1800).unwrap();
    let err = OptimumPlan::solve(
        Objective::Cost,
        OptimumSettings::default(),
        HouseParams::default(),
        Arc::clone(&data.weather),
        &data.signals,
        part_hour,
    )
    .unwrap_err();
    assert!(err.reason.contains("whole hours"), "{err}");
}
