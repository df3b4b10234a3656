//! ASHRAE Guideline 14 statistics of a twin against measurements over the validation days.
//!
//! CV(RMSE) = √(Σ(m − s)² / (n − 1)) / m̄ and NMBE = Σ(m − s) / ((n − 1) · m̄), in %, with m the
//! measured and s the simulated values (Guideline 14-2014 §4.3.2.3 with p = 1: the model's
//! parameters were fitted on other days). NMBE is positive when the twin under-predicts. Guideline
//! 14 calls a model calibrated at CV(RMSE) ≤ 15 % and |NMBE| ≤ 5 % on monthly data, ≤ 30 % and
//! ≤ 10 % on hourly data.

use serde::Serialize;

use super::{Prepared, TwinHour};

/// The statistics of one twin on the validation days.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Validation {
    pub hourly_cv_rmse_pct: f64,
    pub hourly_nmbe_pct: f64,
    pub daily_cv_rmse_pct: f64,
    pub daily_nmbe_pct: f64,
    /// Root-mean-square error of the hourly indoor temperature (K); `None` without indoor data.
    pub indoor_rmse_k: Option<f64>,
    /// The same of the daily mean indoor temperature (K).
    pub daily_indoor_rmse_k: Option<f64>,
    pub hours: usize,
    pub days: usize,
}

fn cv_nmbe(pairs: &[(f64, f64)]) -> (f64, f64) {
    let n = pairs.len();
    if n < 2 {
        return (f64::NAN, f64::NAN);
    }
    let mean = pairs.iter().map(|p| p.0).sum::<f64>() / n as f64;
    let sse: f64 = pairs.iter().map(|(m, s)| (m - s).powi(2)).sum();
    let bias: f64 = pairs.iter().map(|(m, s)| m - s).sum();
    let dof = (n - 1) as f64;
    (
        100.0 * (sse / dof).sqrt() / mean,
        100.0 * bias / (dof * mean),
    )
}

fn rmse(pairs: &[(f64, f64)]) -> Option<f64> {
    (!pairs.is_empty()).then(|| {
        (pairs.iter().map(|(m, s)| (m - s).powi(2)).sum::<f64>() / pairs.len() as f64).sqrt()
    })
}

/// Least coverage of an hour and of a day to be scored. The twin's energy of a partly covered
/// hour is scaled by its coverage, so that metered and simulated cover the same time.
pub const MIN_HOUR_COVERAGE: f64 = 0.75;
pub const MIN_DAY_COVERAGE: f64 = 0.9;

/// The twin's statistics over the validation days: hours and days covered enough, each compared
/// over the time the meter covers.
pub fn validation(prepared: &Prepared, twin: &[TwinHour]) -> Validation {
    over_days(
        prepared,
        twin,
        prepared.days - prepared.validate_days..prepared.days,
    )
}

/// The same statistics over the history's days `days`.
pub fn over_days(prepared: &Prepared, twin: &[TwinHour], days: std::ops::Range<i64>) -> Validation {
    let first = days.start as usize * 24;
    let end = (days.end as usize * 24).min(prepared.hours.len());
    let covered = |h: usize| prepared.hours[h].filter(|m| m.coverage >= MIN_HOUR_COVERAGE);
    let pair = |h: usize| {
        prepared.hours[h].map(|m| {
            (
                m.values.electricity_kwh,
                twin[h].electricity_kwh * m.coverage,
            )
        })
    };
    let hourly: Vec<(f64, f64)> = (first..end)
        .filter(|h| covered(*h).is_some())
        .filter_map(pair)
        .collect();
    let indoor: Vec<(f64, f64)> = (first..end)
        .filter_map(|h| {
            covered(h)
                .and_then(|m| m.values.indoor_c)
                .map(|v| (v, twin[h].indoor_c))
        })
        .collect();
    let (mut daily, mut daily_indoor) = (Vec::new(), Vec::new());
    for day in (first..end).step_by(24) {
        let hours = day..(day + 24).min(end);
        let coverage: f64 = hours
            .clone()
            .map(|h| prepared.hours[h].map_or(0.0, |m| m.coverage))
            .sum::<f64>()
            / 24.0;
        if coverage >= MIN_DAY_COVERAGE {
            let (m, s) = hours
                .clone()
                .filter_map(pair)
                .fold((0.0, 0.0), |(a, b), (m, s)| (a + m, b + s));
            daily.push((m, s));
            let pairs: Vec<(f64, f64)> = hours
                .clone()
                .filter_map(|h| {
                    covered(h)
                        .and_then(|m| m.values.indoor_c)
                        .map(|v| (v, twin[h].indoor_c))
                })
                .collect();
            if pairs.len() >= 20 {
                let n = pairs.len() as f64;
                daily_indoor.push((
                    pairs.iter().map(|p| p.0).sum::<f64>() / n,
                    pairs.iter().map(|p| p.1).sum::<f64>() / n,
                ));
            }
        }
    }
    let (hourly_cv_rmse_pct, hourly_nmbe_pct) = cv_nmbe(&hourly);
    let (daily_cv_rmse_pct, daily_nmbe_pct) = cv_nmbe(&daily);
    Validation {
        hourly_cv_rmse_pct,
        hourly_nmbe_pct,
        daily_cv_rmse_pct,
        daily_nmbe_pct,
        indoor_rmse_k: rmse(&indoor),
        daily_indoor_rmse_k: rmse(&daily_indoor),
        hours: hourly.len(),
        days: daily.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_perfect_twin_scores_zero_and_a_biased_one_its_bias() {
        let pairs: Vec<(f64, f64)> = (0..10).map(|i| (1.0 + i as f64, 1.0 + i as f64)).collect();
        assert_eq!(cv_nmbe(&pairs), (0.0, 0.0));
        // The twin 10 % low everywhere: NMBE ≈ +10 % (n/(n−1) of it).
        let low: Vec<(f64, f64)> = (0..10).map(|_| (2.0, 1.8)).collect();
        let (cv, nmbe) = cv_nmbe(&low);
        assert!(
            (nmbe - 100.0 * 0.2 * 10.0 / (9.0 * 2.0)).abs() < 1e-9,
            "{nmbe}"
        );
        assert!(
            (cv - 100.0 * (0.04 * 10.0 / 9.0f64).sqrt() / 2.0).abs() < 1e-9,
            "{cv}"
        );
        assert_eq!(rmse(&[(21.0, 20.0), (21.0, 22.0)]), Some(1.0));
    }
}
