//! From a FlexRequest to offer options: each flexibility policy answers the request in the twin;
//! its option carries the power it delivers per requested ISP and the trade-offs against its own
//! run without requests, priced as the household's cost of providing it.

use heatflex_env::Kpis;
use heatflex_env::flex::CongestedPtu;
use serde::{Deserialize, Serialize};

use crate::domain::IspDay;
use crate::domain::records::Tradeoffs;
use crate::flex::twin::{Twin, TwinRun, TwinSettings};

/// How an option is priced (documented in `docs/api.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pricing {
    /// Value the household puts on one kelvin-hour of extra discomfort (outside 20–22 °C).
    pub discomfort_sek_per_kh: f64,
    /// Value of one kilogram of extra CO₂ (roughly the Swedish CO₂ tax level).
    pub co2_sek_per_kg: f64,
}

impl Default for Pricing {
    fn default() -> Self {
        Self {
            discomfort_sek_per_kh: 1.0,
            co2_sek_per_kg: 1.2,
        }
    }
}

/// One requested ISP of the day (1-based number) with its bounds (W, deviation from the
/// baseline, positive = more consumption).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequestedIsp {
    pub number: usize,
    pub min_power_w: f64,
    pub max_power_w: f64,
}

/// One computed option.
#[derive(Debug, Clone, PartialEq)]
pub struct ComputedOption {
    pub policy: String,
    /// Offered power per requested ISP: (ISP number, W).
    pub isps: Vec<(usize, i64)>,
    pub tradeoffs: Tradeoffs,
    pub price_sek: f64,
    pub kpis: Kpis,
    pub baseline_kpis: Kpis,
}

/// The end of the horizon: the rebound window after the last requested ISP, at least the day's
/// end, at most the end of the data.
pub fn horizon_end(day: &IspDay, requested: &[RequestedIsp], settings: &TwinSettings) -> i64 {
    let last = requested
        .iter()
        .map(|r| r.number)
        .max()
        .unwrap_or(day.count());
    let last_end = day.isp_start_s(last) + day.isp_s;
    (last_end + settings.rebound_s)
        .max(day.end_s)
        .min(heatflex_house::calendar::SECONDS)
}

/// Energy of the ISPs of the requested window.
fn window_energy(run: &TwinRun, requested: &[RequestedIsp]) -> f64 {
    let first = requested.iter().map(|r| r.number).min().unwrap_or(1);
    let last = requested.iter().map(|r| r.number).max().unwrap_or(1);
    run.isp_energy_kwh[first - 1..last.min(run.isp_energy_kwh.len())]
        .iter()
        .sum()
}

/// Answers the requested ISPs with the twin's policy against `prognosis_kwh` (energy per ISP of
/// the day; the policy's own run fills the rebound window).
pub fn compute_option(
    twin: &Twin<'_>,
    requested: &[RequestedIsp],
    prognosis_kwh: &[f64],
    settings: &TwinSettings,
    pricing: &Pricing,
) -> anyhow::Result<ComputedOption> {
    let day = twin.day;
    let end = horizon_end(&day, requested, settings);
    let baseline = twin.run(end, &[], None)?;
    let mut forecast = baseline.isp_energy_kwh.clone();
    forecast[..prognosis_kwh.len()].copy_from_slice(prognosis_kwh);
    let hours = day.isp_s as f64 / 3600.0;
    let congested: Vec<CongestedPtu> = requested
        .iter()
        .map(|r| {
            let f = forecast[r.number - 1];
            CongestedPtu {
                index: r.number - 1,
                min_energy_kwh: f + r.min_power_w / 1000.0 * hours,
                max_energy_kwh: f + r.max_power_w / 1000.0 * hours,
            }
        })
        .collect();
    let answered = twin.run(end, &congested, Some(&forecast))?;
    let isps = requested
        .iter()
        .map(|r| {
            let i = r.number - 1;
            let deviation_kwh = answered.isp_energy_kwh[i] - forecast[i];
            (r.number, (deviation_kwh * 1000.0 / hours).round() as i64)
        })
        .collect();
    let (a, b) = (&answered.kpis, &baseline.kpis);
    let delivered = answered.outcomes.iter().filter(|o| o.inside).count();
    let tradeoffs = Tradeoffs {
        delta_mean_indoor_k: a.indoor_mean_c - b.indoor_mean_c,
        delta_avg_setpoint_deviation_k: a.avg_setpoint_deviation_k - b.avg_setpoint_deviation_k,
        delta_avg_abs_setpoint_deviation_k: a.avg_abs_setpoint_deviation_k
            - b.avg_abs_setpoint_deviation_k,
        min_indoor_c: a.indoor_min_c,
        baseline_min_indoor_c: b.indoor_min_c,
        delta_discomfort_kh: a.tdis_tot_kh - b.tdis_tot_kh,
        delta_energy_window_kwh: window_energy(&answered, requested)
            - window_energy(&baseline, requested),
        delta_energy_horizon_kwh: a.total_electricity_kwh - b.total_electricity_kwh,
        delta_cost_sek: a.total_cost_sek - b.total_cost_sek,
        delta_co2_kg: a.co2_kg - b.co2_kg,
        requested_isps: requested.len(),
        delivered_isps: delivered,
        delivered_share: if requested.is_empty() {
            0.0
        } else {
            delivered as f64 / requested.len() as f64
        },
        horizon_hours: (end - day.start_s) as f64 / 3600.0,
    };
    let price = tradeoffs.delta_cost_sek
        + pricing.discomfort_sek_per_kh * tradeoffs.delta_discomfort_kh
        + pricing.co2_sek_per_kg * tradeoffs.delta_co2_kg;
    Ok(ComputedOption {
        policy: twin.controller.clone(),
        isps,
        tradeoffs,
        // An option never pays the aggregator to take it: a negative cost is offered at zero.
        price_sek: (price.max(0.0) * 10_000.0).round() / 10_000.0,
        kpis: answered.kpis,
        baseline_kpis: baseline.kpis,
    })
}

/// A D-prognosis: the policy's run of the day without requests, per ISP (W).
pub fn prognosis(twin: &Twin<'_>) -> anyhow::Result<Vec<i64>> {
    let run = twin.run(
        twin.day.end_s.min(heatflex_house::calendar::SECONDS),
        &[],
        None,
    )?;
    let hours = twin.day.isp_s as f64 / 3600.0;
    Ok(run
        .isp_energy_kwh
        .iter()
        .map(|e| (e * 1000.0 / hours).round() as i64)
        .collect())
}
