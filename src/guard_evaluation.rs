//! The delivery guard over a season: the RBC (the household's own heating curve) and each
//! flexibility policy answer the evaluation's daily congestion window (the study's by default)
//! against their own D-prognosis, once as they are and once inside the delivery guard with the
//! default comfort band; the flexibility KPIs of both, and what the guarded answer costs the
//! household against its run without requests: energy, money (with the heat still borrowed at
//! the season's end valued as offers value it), comfort, and the rebound after each window.

use std::fmt::Write as _;

use heatflex_env::{FlexKpis, GuardSettings, Kpis, RunOutcome, ScheduleSpec};
use heatflex_house::{Dataset, HouseParams, Signals, stored_heat_j};
use serde::Serialize;

use crate::controllers::Controllers;
use crate::evaluation::{DailyWindow, EvaluationSpec, Requests, season};

/// Hours after each day's window in which its rebound is looked for (the twin's `rebound_s`).
const REBOUND_HOURS: usize = 6;

/// One controller's season without and with the guard.
#[derive(Debug, Clone, Serialize)]
pub struct GuardRow {
    pub policy: String,
    pub without_requests: Kpis,
    pub policy_alone: Kpis,
    pub guarded: Kpis,
    pub flex_policy_alone: FlexKpis,
    pub flex_guarded: FlexKpis,
    /// Control steps whose action the guard changed.
    pub guard_interventions: usize,
    /// What the guarded season costs the household against the season without requests (SEK):
    /// its electricity, and the heat still borrowed at the season's end at its value.
    pub household_delta_cost_sek: f64,
    /// That heat (kWh, at the season's last instant; negative: borrowed).
    pub borrowed_heat_kwh: f64,
    /// The highest hourly demand above the D-prognosis in the hours after each day's window,
    /// over the days: the median and the maximum (kW).
    pub rebound_peak_median_kw: f64,
    pub rebound_peak_max_kw: f64,
}

/// Runs the comparison for the RBC and every flexibility policy of `spec.policies`.
pub fn compare(
    data: &Dataset,
    controllers: &Controllers,
    spec: &EvaluationSpec,
    guard: GuardSettings,
) -> anyhow::Result<Vec<GuardRow>> {
    let period = heatflex_env::Period::from_dates(spec.start, spec.end)?;
    let answering = controllers.answering();
    let mut rows = Vec::new();
    for policy in spec.policies.iter().filter(|p| answering.contains(p)) {
        let run = |requests| season(data, controllers, spec, period, policy, requests);
        let (baseline, _) = run(Requests::none())?;
        let answering = |guard| Requests {
            schedule: ScheduleSpec::Fixed(spec.window.schedule(period)),
            forecast: Some(baseline.realised.clone()),
            guard,
        };
        let (alone, _) = run(answering(None))?;
        let (guarded, interventions) = run(answering(Some(guard)))?;
        let (borrowed_heat_kwh, borrowed_sek) =
            borrowed_heat(&spec.params, &data.signals, &baseline, &guarded);
        let peaks = rebound_peaks(&spec.window, &baseline, &guarded);
        rows.push(GuardRow {
            policy: policy.clone(),
            household_delta_cost_sek: guarded.kpis.total_cost_sek - baseline.kpis.total_cost_sek
                + borrowed_sek,
            borrowed_heat_kwh,
            rebound_peak_median_kw: median(&peaks),
            rebound_peak_max_kw: peaks.iter().copied().fold(0.0, f64::max),
            without_requests: baseline.kpis,
            policy_alone: alone.kpis,
            guarded: guarded.kpis,
            flex_policy_alone: alone.flex.unwrap_or_default(),
            flex_guarded: guarded.flex.unwrap_or_default(),
            guard_interventions: interventions,
        });
    }
    Ok(rows)
}

/// The heat `guarded` ends with against `baseline` at their last instant (kWh) and its value as
/// an offer values it: the electricity that restores it at the baseline's COP, at the mean price
/// of the following 24 hours (SEK).
fn borrowed_heat(
    params: &HouseParams,
    signals: &Signals,
    baseline: &RunOutcome,
    guarded: &RunOutcome,
) -> (f64, f64) {
    let end_heat = |o: &RunOutcome| {
        o.trace
            .last()
            .map_or(0.0, |r| stored_heat_j(params, r.indoor_c, r.tank_c))
    };
    let heat_kwh = (end_heat(guarded) - end_heat(baseline)) / 3.6e6;
    let end_s = baseline.trace.last().map_or(0.0, |r| r.time_s + 300.0);
    let hours: Vec<f64> = (0..24)
        .map(|h| end_s + h as f64 * 3600.0 + 1800.0)
        .filter(|t| *t < heatflex_house::calendar::SECONDS as f64)
        .collect();
    let price = if hours.is_empty() {
        0.0
    } else {
        hours
            .iter()
            .map(|t| signals.price_sek_per_kwh(*t))
            .sum::<f64>()
            / hours.len() as f64
    };
    let cop = baseline.kpis.seasonal_cop.max(1.0);
    (heat_kwh, -heat_kwh / cop * price)
}

/// Per day of the season, the highest hourly demand above the D-prognosis (`baseline`'s run) in
/// the `REBOUND_HOURS` after the window (kW, 0 when none is above it).
fn rebound_peaks(window: &DailyWindow, baseline: &RunOutcome, guarded: &RunOutcome) -> Vec<f64> {
    let (forecast, actual) = (&baseline.realised.energy_kwh, &guarded.realised.energy_kwh);
    let days = actual.len() / 24;
    (0..days)
        .map(|d| {
            let from = d * 24 + window.end_hour as usize;
            (from..from + REBOUND_HOURS)
                .filter_map(|h| Some(actual.get(h)? - forecast.get(h)?))
                .fold(0.0, f64::max)
        })
        .collect()
}

fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => 0.0,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// The comparison as Markdown: the guard's effect per controller, then the household's view of
/// the guarded answers side by side.
pub fn markdown(rows: &[GuardRow], spec: &EvaluationSpec, command: &str) -> String {
    let w = spec.window;
    let mut out = format!(
        "Generated by `{command}`: {} .. {}, requests every day {:02}:00–{:02}:00 for \
         {}–{} kWh per hour against each controller's own D-prognosis; the guard with the default \
         comfort band (20–22 °C).\n\n",
        spec.start, spec.end, w.start_hour, w.end_hour, w.min_kwh_per_h, w.max_kwh_per_h
    );
    out.push_str(
        "| controller | response rate alone | with guard | activated kWh alone | with guard | \
         guard steps | energy alone / guarded / no requests kWh | cost alone / guarded SEK | \
         discomfort alone / guarded K·h |\n",
    );
    out.push_str("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n");
    for r in rows {
        let _ = writeln!(
            out,
            "| {} | {:.1} % | {:.1} % | {:.1} | {:.1} | {} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} | {:.1} / {:.1} |",
            r.policy,
            r.flex_policy_alone.flex_response_rate * 100.0,
            r.flex_guarded.flex_response_rate * 100.0,
            r.flex_policy_alone.flex_activated_kwh,
            r.flex_guarded.flex_activated_kwh,
            r.guard_interventions,
            r.policy_alone.total_electricity_kwh,
            r.guarded.total_electricity_kwh,
            r.without_requests.total_electricity_kwh,
            r.policy_alone.total_cost_sek,
            r.guarded.total_cost_sek,
            r.policy_alone.tdis_tot_kh,
            r.guarded.tdis_tot_kh,
        );
    }
    let _ = write!(
        out,
        "\nThe guarded answers side by side, as the household sees them: Δ against the same \
         controller without requests, the heat still borrowed at the season's end valued as an \
         offer values it (the electricity restoring it at the run's COP and the next day's mean \
         price); the rebound is the highest hourly demand above the D-prognosis in the {} hours \
         after a day's window.\n\n",
        REBOUND_HOURS
    );
    out.push_str(
        "| controller, guarded | response rate | activated kWh | household Δcost SEK | \
         Δcost per activated kWh SEK | Δ discomfort K·h | rebound peak median / max kW |\n",
    );
    out.push_str("| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n");
    for r in rows {
        let activated = r.flex_guarded.flex_activated_kwh;
        let per_kwh = if activated > 0.0 {
            format!("{:+.3}", r.household_delta_cost_sek / activated)
        } else {
            "–".into()
        };
        let _ = writeln!(
            out,
            "| {} | {:.1} % | {:.1} | {:+.1} | {} | {:+.1} | {:.2} / {:.2} |",
            r.policy,
            r.flex_guarded.flex_response_rate * 100.0,
            activated,
            r.household_delta_cost_sek,
            per_kwh,
            r.guarded.tdis_tot_kh - r.without_requests.tdis_tot_kh,
            r.rebound_peak_median_kw,
            r.rebound_peak_max_kw,
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_of_an_even_and_an_odd_count() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(median(&[]), 0.0);
    }
}
