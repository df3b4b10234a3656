//! The perfect-foresight optimum and the MPC on the real data: each optimum beats the rule at every
//! heating-curve offset and the other optimum in its objective; the MPC knows only what it could.

use std::sync::Arc;

use heatflex_env::{
    Controller, Kpis, MpcController, MpcSettings, Objective, OptimumController, OptimumPlan,
    OptimumSettings, Period, Rbc, RunOptions, run,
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

/// The MPC plans on published prices only: doubling the second day's prices changes nothing it
/// does before they are published (13:00 of the first day) and changes what it does after.
#[test]
fn the_mpc_knows_the_next_days_prices_only_from_their_publication() {
    let data = Dataset::embedded().unwrap();
    let date = |s: &str| s.parse().unwrap();
    let period = Period::from_dates(date("2024-01-08"), date("2024-01-10")).unwrap();
    let second_day = (period.start_s / 3600 + 24) as usize..(period.start_s / 3600 + 48) as usize;
    let dearer = Arc::new(data.signals.remapped(|h| {
        second_day.contains(&h).then(|| {
            let mut s = data.signals.hour(h);
            s.price.sek_per_kwh *= 2.0;
            s.price.eur_per_mwh *= 2.0;
            s
        })
    }));
    let trace = |signals: &Arc<heatflex_house::Signals>| {
        let params = HouseParams::default();
        let mut mpc = MpcController::new(
            Objective::Cost,
            MpcSettings::default(),
            params,
            Arc::clone(&data.weather),
            Arc::clone(signals),
            period.start_s,
        )
        .unwrap();
        let mut plant =
            NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
        let options = RunOptions {
            keep_trace: true,
            ..RunOptions::default()
        };
        run(&mut plant, &mut mpc, signals, &params, period, options).unwrap()
    };
    let (plain, dear) = (trace(&data.signals), trace(&dearer));
    let published = period.start_s as f64 + 13.0 * 3600.0;
    let actions = |rows: &[heatflex_env::TraceRow], before: bool| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|r| (r.time_s < published) == before)
            .map(|r| (r.hp_set_c, r.pump_modulation))
            .collect()
    };
    assert_eq!(actions(&plain.trace, true), actions(&dear.trace, true));
    assert_ne!(actions(&plain.trace, false), actions(&dear.trace, false));
    // It holds its band (at or above the study's 21 °C setpoint) through its forecast's error.
    for k in [&plain.kpis, &dear.kpis] {
        assert!(k.indoor_mean_c >= 21.0 && k.indoor_min_c > 20.9, "{k:?}");
    }
}

/// The forecast error is zero at issue, has the stated spread at long leads, and repeats.
#[test]
fn the_forecast_error_model_starts_at_zero_and_spreads_to_its_sigma() {
    let model = MpcSettings::default().forecast;
    let issues: Vec<Vec<f64>> = (0..400).map(|h| model.errors(h * 7, 49)).collect();
    assert!(issues.iter().all(|e| e[0] == 0.0));
    assert_eq!(model.errors(21, 49), issues[3]);
    assert_ne!(issues[1], issues[2]);
    let at = |lead: usize| {
        let v: Vec<f64> = issues.iter().map(|e| e[lead]).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    // σ·sqrt(1 − φ^(2L)), φ = exp(−1 h / 12 h): 0.59 K an hour ahead, 1.5 K in the long run.
    assert!((at(1) - 0.59).abs() < 0.08, "{}", at(1));
    assert!((at(48) - model.sigma_k).abs() < 0.2, "{}", at(48));
}

/// An MPC that answers a request to consume at most 0.1 kWh an hour from 17:00 to 19:00 plans it
/// in: it uses less there than the MPC without the request, heats ahead of it, and keeps its band.
#[test]
fn the_mpc_answering_a_request_plans_its_delivery_and_heats_ahead() {
    let data = Dataset::embedded().unwrap();
    let date = |s: &str| s.parse().unwrap();
    let period = Period::from_dates(date("2024-01-09"), date("2024-01-10")).unwrap();
    let mut requests = heatflex_env::CongestionSchedule::none(period.start_s, period.end_s, 3600);
    requests.congested = (17..19)
        .map(|index| heatflex_env::flex::CongestedPtu {
            index,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.1,
        })
        .collect();
    let params = HouseParams::default();
    let hourly = |answering: bool| {
        let mpc = MpcController::new(
            Objective::Energy,
            MpcSettings::default(),
            params,
            Arc::clone(&data.weather),
            Arc::clone(&data.signals),
            period.start_s,
        )
        .unwrap();
        let mut mpc = if answering {
            mpc.answering(requests.clone())
        } else {
            mpc
        };
        let mut plant =
            NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64).unwrap();
        let options = RunOptions {
            keep_trace: true,
            ..RunOptions::default()
        };
        let outcome = run(
            &mut plant,
            &mut mpc,
            &data.signals,
            &params,
            period,
            options,
        )
        .unwrap();
        let mut kwh = [0.0; 24];
        for r in &outcome.trace {
            let hour = ((r.time_s - period.start_s as f64) / 3600.0) as usize;
            kwh[hour] += r.hp_electric_w * 300.0 / 3.6e6;
        }
        (kwh, outcome.kpis)
    };
    let ((plain, _), (answered, kpis)) = (hourly(false), hourly(true));
    let window = |kwh: &[f64; 24], hours: std::ops::Range<usize>| kwh[hours].iter().sum::<f64>();
    assert!(
        window(&answered, 17..19) <= 0.2 + 0.05 && window(&plain, 17..19) > 0.5,
        "17–19 h: {:.2} kWh answering, {:.2} without",
        window(&answered, 17..19),
        window(&plain, 17..19)
    );
    assert!(
        window(&answered, 12..17) > window(&plain, 12..17),
        "12–17 h: {:.2} kWh answering, {:.2} without",
        window(&answered, 12..17),
        window(&plain, 12..17)
    );
    assert!(kpis.indoor_min_c > 20.9, "{kpis:?}");
}
