//! The calibration on the project's six synthetic houses (`heatflex::calibration::synthetic`):
//! four weeks of 15-minute data each (21 days fitted after one of warm-up, 7 validated), one
//! house at a time on one core. Prints each house's fitted parameters against the truth, the
//! Guideline 14 statistics of the calibrated and the base twin on the validation days, the time
//! each calibration took, and their median; then the same twins predicted day by day, beside the
//! true house scored the same way (with its own radiator exponent and with the twin's): the
//! figures of docs/model.md's calibration tables; and the hourly indoor RMSE of the calibrated
//! twin beside the true house's against its history with the sensor's bias taken off (with its
//! own radiator exponent and, day by day, with the twin's).
//!
//!     cargo bench --bench calibration

use std::time::Instant;

use heatflex::calibration::{self, fit::Fitted, synthetic};

fn main() {
    let data = heatflex_house::Dataset::embedded().unwrap();
    let start: chrono::DateTime<chrono::Utc> = "2023-12-10T23:00:00Z".parse().unwrap();
    let mut times = Vec::new();
    let mut day_rows = Vec::new();
    let mut truth_rows = Vec::new();
    println!(
        "| house | data | UA W/K (true) | C MJ/K (true) | aperture (true) | Carnot (true) | curve °C (true) | daily CV(RMSE) cal / base | daily NMBE cal / base | hourly CV(RMSE) cal / base | indoor RMSE h / d | s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for seed in 1..=6u64 {
        let house = synthetic::House::new(seed);
        let history = house.history(&data, start, 28).unwrap();
        let watch = calibration::Watch::default();
        let started = Instant::now();
        let outcome = calibration::calibrate(
            &history,
            house.base,
            &data,
            (
                7,
                (&heatflex::domain::weather::WeatherLocation::shipped(), &[]),
            ),
            &watch,
        )
        .unwrap();
        let seconds = started.elapsed().as_secs_f64();
        times.push(seconds);
        let r = &outcome.report;
        let truth = |f: Fitted| calibration::fit::value_of(f, &house.truth, &house.base);
        let cell = |f: Fitted, scale: f64, digits: usize| {
            let t = truth(f) / scale;
            match r.fitted.iter().find(|v| v.meaning == f) {
                Some(v) => {
                    let flag = if !v.identifiable {
                        " ⁿ"
                    } else if !v.correlated_with.is_empty() {
                        " ʳ"
                    } else {
                        ""
                    };
                    format!(
                        "{:.digits$} ± {:.digits$}{flag} ({t:.digits$}, {:+.0} %)",
                        v.value / scale,
                        v.standard_error.unwrap_or(f64::NAN) / scale,
                        100.0 * (v.value / scale / t - 1.0)
                    )
                }
                None => format!("held ({t:.digits$})"),
            }
        };
        let (c, b) = (&r.validation.calibrated, &r.validation.base);
        let data_kind = format!(
            "{}{}",
            if house.heat_meter {
                "heat meter"
            } else {
                "no heat meter"
            },
            if house.tank_sensor { ", tank" } else { "" }
        );
        println!(
            "| {seed} | {data_kind} | {} | {} | {} | {} | {} | {} | {seconds:.1} |",
            cell(Fitted::Transmission, 1.0, 0),
            cell(Fitted::HeatCapacity, 1e6, 1),
            cell(Fitted::SolarAperture, 1.0, 2),
            cell(Fitted::CarnotEfficiency, 1.0, 3),
            cell(Fitted::CurveLevel, 1.0, 1),
            side_by_side(c, b),
        );
        let location = heatflex::domain::weather::WeatherLocation::shipped();
        let (weather, _) = outcome.prepared.weather(&data, (&location, &[]));
        let days = outcome.prepared.days - 7..outcome.prepared.days;
        let score = |p: &heatflex_house::HouseParams| {
            let (hours, _) =
                calibration::run_day_by_day(&outcome.prepared, p, (&weather, &data), days.clone())
                    .unwrap();
            calibration::stats::validation(&outcome.prepared, &hours)
        };
        let mut truth_twin_radiator = house.truth;
        truth_twin_radiator.radiator_exponent = house.base.radiator_exponent;
        let (t, tr) = (score(&house.truth), score(&truth_twin_radiator));
        // The true house against its history with the indoor sensor's bias taken off (a twin that
        // knew the bias): what is left of the indoor misfit is the sensor's noise and rounding
        // and the thermostat's cycles as predicted from each day's start.
        let unbiased: Vec<_> = history
            .iter()
            .map(|s| {
                let mut s = *s;
                s.row.indoor_c = s.row.indoor_c.map(|t| t - house.indoor_bias_k);
                s
            })
            .collect();
        let unbiased = calibration::Prepared::new(&unbiased, 7).unwrap();
        let (ub_day, _) =
            calibration::run_day_by_day(&unbiased, &house.truth, (&weather, &data), days.clone())
                .unwrap();
        let (ub_day_twin_radiator, _) = calibration::run_day_by_day(
            &unbiased,
            &truth_twin_radiator,
            (&weather, &data),
            days.clone(),
        )
        .unwrap();
        let ub_free = calibration::run_twin(
            &unbiased,
            &house.truth,
            (&weather, &data),
            calibration::Thermostat::Hysteresis,
        )
        .unwrap();
        let indoor = |hours: &[calibration::TwinHour]| {
            calibration::stats::validation(&unbiased, hours)
                .indoor_rmse_k
                .unwrap_or(f64::NAN)
        };
        truth_rows.push(format!(
            "| {seed} | {:+.2} K | {:.2} K | {:.2} K | {:.2} / {:.2} K | {:.2} K |",
            house.indoor_bias_k,
            c.indoor_rmse_k.unwrap_or(f64::NAN),
            r.day_by_day.calibrated.indoor_rmse_k.unwrap_or(f64::NAN),
            indoor(&ub_free),
            indoor(&ub_day),
            indoor(&ub_day_twin_radiator),
        ));
        let (dc, db) = (&r.day_by_day.calibrated, &r.day_by_day.base);
        day_rows.push(format!(
            "| {seed} | {} ({:.1} / {:.1} %) | {} | {:.1} % | {:.1} % |",
            r.optimiser.selection.thermostat.name(),
            r.optimiser.selection.hysteresis_fit_daily_cv_rmse_pct,
            r.optimiser
                .selection
                .band_proportional_fit_daily_cv_rmse_pct,
            side_by_side(dc, db),
            t.daily_cv_rmse_pct,
            tr.daily_cv_rmse_pct,
        ));
    }
    println!(
        "\nDay by day (each validation day predicted from the data up to {} h before it, the twin started {} h earlier):\n",
        calibration::PROGNOSIS_LEAD_H,
        calibration::STATE_FIT_H
    );
    println!(
        "| house | fit kept (fitting days, day by day: hysteresis / band-proportional fit) | daily CV(RMSE) cal / base | daily NMBE cal / base | hourly CV(RMSE) cal / base | indoor RMSE h / d | true house: daily CV(RMSE) | true house, twin's radiator exponent |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for row in day_rows {
        println!("{row}");
    }
    println!(
        "\nHourly indoor RMSE on the validation days: the calibrated twin (free run, day by day) and the true house itself against its history with the sensor's bias taken off (free run / day by day):\n"
    );
    println!(
        "| house | sensor bias | calibrated, free run | calibrated, day by day | true house, bias off: free run / day by day | true house with the twin's radiator exponent, bias off: day by day |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for row in truth_rows {
        println!("{row}");
    }
    times.sort_by(f64::total_cmp);
    println!(
        "\ncalibration of four weeks of 15-minute data, one core: median {:.1} s, slowest {:.1} s (goal ≤ 30 s)",
        (times[2] + times[3]) / 2.0,
        times[5]
    );
}

/// The calibrated and the base twin's statistics as the tables' four cells: daily CV(RMSE), daily
/// NMBE and hourly CV(RMSE) of both, and the calibrated twin's hourly and daily indoor RMSE.
fn side_by_side(c: &calibration::stats::Validation, b: &calibration::stats::Validation) -> String {
    format!(
        "{:.1} / {:.1} % | {:+.1} / {:+.1} % | {:.1} / {:.1} % | {:.2} / {:.2} K",
        c.daily_cv_rmse_pct,
        b.daily_cv_rmse_pct,
        c.daily_nmbe_pct,
        b.daily_nmbe_pct,
        c.hourly_cv_rmse_pct,
        b.hourly_cv_rmse_pct,
        c.indoor_rmse_k.unwrap_or(f64::NAN),
        c.daily_indoor_rmse_k.unwrap_or(f64::NAN),
    )
}
