//! From a FlexRequest to offer options. The building's policy answers the requested ISPs on the
//! twin inside the delivery guard, once for each share of the comfort band the guard may use, for
//! a request to consume less once for each pre-heating time (and once without the guard); the
//! guard holds the requested bounds on the requested ISPs and the request's available bounds on
//! the ISPs the option changes around them (its pre-heating and its recovery). Each option lists
//! every ISP of the day it changes by more than a threshold with its deviation from the
//! D-prognosis, reports what it changes after the day, carries its trade-offs against the
//! policy's own run without requests over a horizon that runs until the heat it borrowed from the
//! house is back (what is still borrowed is valued), and a price. Options that deliver too few
//! of the requested ISPs, or break an available bound, are not offered. Buildings on one
//! congestion point answer with their share of the bounds and their options are summed. Rules:
//! `docs/api.md`.

use std::sync::Arc;

use heatflex_env::GuardSettings;
use heatflex_env::flex::CongestedPtu;
use heatflex_house::full_speed_electric_power_w;
use serde::{Deserialize, Serialize};

use crate::domain::IspDay;
use crate::domain::records::{EndState, OptionProfile, PriceComponents, Tradeoffs};
use crate::flex::bounded::Bounded;
use crate::flex::twin::{
    DayEnd, EndDifference, GuardPlan, OptionJob, RunHorizon, Twin, TwinRun, TwinSettings, digest,
    text_digest,
};

/// How an option is priced (documented in `docs/api.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pricing {
    /// Value the household puts on one kelvin-hour of extra discomfort (outside its comfort band).
    pub discomfort_sek_per_kh: f64,
    /// Value of one kilogram of extra CO₂ (roughly the Swedish CO₂ tax level).
    pub co2_sek_per_kg: f64,
    /// The aggregator's margin per kWh of delivered flexibility.
    pub margin_sek_per_kwh: f64,
}

impl Default for Pricing {
    fn default() -> Self {
        Self {
            discomfort_sek_per_kh: 1.0,
            co2_sek_per_kg: 1.2,
            margin_sek_per_kwh: 0.5,
        }
    }
}

/// Which options an offer holds, and which ISPs they list.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OfferSettings {
    /// One guarded option per share of the household's comfort band the guard may use to deliver:
    /// 1 = all of it (down to its lower edge when holding the compressor off, up to its upper edge
    /// when forcing it on), ½ = only the half on the far side of its middle.
    pub band_shares: [f64; 3],
    /// An option delivering fewer than this share of the requested ISPs is not offered.
    pub min_delivered_share: f64,
    /// Offer the policy without the guard as well, when it delivers enough.
    pub offer_unguarded: bool,
    /// For a request to consume less: one more guarded option per entry, pre-heating for this
    /// many hours before the first requested ISP (house to the band's upper edge, tank hot) and
    /// then using the whole band (0: no such option).
    pub preheat_hours: [f64; 2],
    /// An ISP besides the requested ones is listed in an option (pre-heating, recovery) when the
    /// option's deviation from the D-prognosis there is larger than this, per building (W): below
    /// it is the twin's rounding, not a change a DSO would see.
    pub listed_deviation_w: f64,
}

impl Default for OfferSettings {
    fn default() -> Self {
        Self {
            band_shares: [1.0, 0.75, 0.5],
            min_delivered_share: 0.8,
            offer_unguarded: true,
            preheat_hours: [1.0, 2.0],
            listed_deviation_w: 50.0,
        }
    }
}

/// Everything an option is computed with besides the twin and the request.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OptionRules {
    pub twin: TwinSettings,
    pub offers: OfferSettings,
    pub pricing: Pricing,
    pub guard: GuardSettings,
}

/// One ISP of the day (1-based number) with its bounds (W, deviation from the D-prognosis,
/// positive = more consumption): a requested one, or an available one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RequestedIsp {
    pub number: usize,
    pub min_power_w: f64,
    pub max_power_w: f64,
}

/// The ISPs a FlexRequest lists, by disposition, each list in order of ISP.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RequestBounds {
    pub requested: Vec<RequestedIsp>,
    pub available: Vec<RequestedIsp>,
}

impl RequestBounds {
    /// The first requested ISP's index (from the day's first ISP, 0-based).
    pub fn first_requested(&self) -> usize {
        self.requested.iter().map(|r| r.number).min().unwrap_or(1) - 1
    }
}

/// What an option changes after the period's end (simulation seconds for the end).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AfterPeriod {
    pub energy_kwh: f64,
    pub peak_w: i64,
    pub ends_s: i64,
}

/// An Available ISP whose bounds an option's deviation breaks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Breach {
    pub number: usize,
    pub deviation_w: i64,
    pub min_power_w: f64,
    pub max_power_w: f64,
}

/// One computed option.
#[derive(Debug, Clone, PartialEq)]
pub struct ComputedOption {
    pub policy: String,
    /// Share of the comfort band the guard could use (`None`: the policy without the guard).
    pub band_share: Option<f64>,
    /// Hours the guard pre-heated before the first requested ISP (0: none).
    pub preheat_hours: f64,
    /// Deviation from the D-prognosis per ISP of the horizon from the day's first (kWh; after the
    /// day, where no D-prognosis reaches, from the run without requests).
    pub deviation_kwh: Vec<f64>,
    /// The first ISP (index) the option changes: its first requested ISP or its pre-heating's
    /// first; before it the option is the run the house makes without an order.
    pub first_changed: usize,
    /// The listing threshold this option was listed with (kWh per ISP).
    pub listed_deviation_kwh: f64,
    /// Offered power per listed ISP of the day: (ISP number, W).
    pub isps: Vec<(usize, i64)>,
    /// What it changes after the day.
    pub after_period: Option<AfterPeriod>,
    /// Available ISPs (numbers) in which the guard shaped the power to keep their bounds.
    pub shaped_isps: Vec<usize>,
    pub tradeoffs: Tradeoffs,
    pub price_sek: f64,
    pub price_components: PriceComponents,
    /// Energy and indoor temperature per ISP of the horizon, with the option and without requests.
    pub profile: OptionProfile,
    /// How each building runs the option, in the buildings' order (one for a building's own
    /// option): what dispatching an order of it runs.
    pub house_runs: Vec<HouseRun>,
}

/// How one building's twin ran an option: the delivery guard (none: the policy alone), the
/// request as the policy saw it and the energy per ISP it was measured against, and the
/// simulation seconds from which the option changes what the house does until its run's end.
#[derive(Debug, Clone, PartialEq)]
pub struct HouseRun {
    pub guard: Option<GuardPlan>,
    pub congested: Vec<CongestedPtu>,
    pub forecast_kwh: Vec<f64>,
    pub changes_from_s: i64,
    pub ends_s: i64,
}

/// The end of the horizon's shortest form: the rebound window after the last requested ISP, at
/// least the day's end, at most the end of the data.
pub fn horizon_end(day: &IspDay, requested: &[RequestedIsp], settings: &TwinSettings) -> i64 {
    let last_end = last_requested_end(day, requested);
    (last_end + settings.rebound_s)
        .max(day.end_s)
        .min(heatflex_house::calendar::SECONDS)
}

/// How far the options' runs may go: from [`horizon_end`] on until the borrowed heat is back,
/// `max_horizon_s` after the last requested ISP at most.
pub fn run_horizon(
    day: &IspDay,
    requested: &[RequestedIsp],
    settings: &TwinSettings,
) -> RunHorizon {
    let min_end_s = horizon_end(day, requested, settings);
    let max_end_s = (last_requested_end(day, requested) + settings.max_horizon_s)
        .min(heatflex_house::calendar::SECONDS)
        .max(min_end_s);
    RunHorizon {
        min_end_s,
        max_end_s,
        averaging_s: settings.prognosis_averaging_s,
        tolerance_j: settings.stored_heat_tolerance_kwh * 3.6e6,
    }
}

fn last_requested_end(day: &IspDay, requested: &[RequestedIsp]) -> i64 {
    let last = requested
        .iter()
        .map(|r| r.number)
        .max()
        .unwrap_or(day.count());
    day.isp_start_s(last) + day.isp_s
}

/// Energy of the ISPs of the requested window (first to last requested ISP).
fn window_energy(isp_energy_kwh: &[f64], requested: &[RequestedIsp]) -> f64 {
    let first = requested.iter().map(|r| r.number).min().unwrap_or(1);
    let last = requested.iter().map(|r| r.number).max().unwrap_or(1);
    isp_energy_kwh[first - 1..last.min(isp_energy_kwh.len())]
        .iter()
        .sum()
}

/// Whether a deviation (kWh) lies inside an ISP's bounds.
fn inside(isp: &RequestedIsp, deviation_kwh: f64, hours: f64) -> bool {
    let tolerance = 1e-9;
    (isp.min_power_w * hours / 1000.0 - tolerance..=isp.max_power_w * hours / 1000.0 + tolerance)
        .contains(&deviation_kwh)
}

/// Requested ISPs delivered inside their bounds, and the flexibility they deliver (kWh).
/// `deviation_kwh` runs over the ISPs of the horizon.
fn delivery(requested: &[RequestedIsp], deviation_kwh: &[f64], hours: f64) -> (usize, f64) {
    requested
        .iter()
        .map(|r| (r, deviation_kwh.get(r.number - 1).copied().unwrap_or(0.0)))
        .filter(|(r, d)| inside(r, *d, hours))
        .fold((0, 0.0), |(n, kwh), (_, d)| (n + 1, kwh + d.abs()))
}

/// The range of each ISP as absolute energy (kWh) around the forecast.
fn energy_bounds<'a>(
    isps: impl IntoIterator<Item = &'a RequestedIsp>,
    forecast_kwh: &[f64],
    hours: f64,
) -> Vec<CongestedPtu> {
    isps.into_iter()
        .map(|r| {
            let f = forecast_kwh[r.number - 1];
            CongestedPtu {
                index: r.number - 1,
                min_energy_kwh: f + r.min_power_w * hours / 1000.0,
                max_energy_kwh: f + r.max_power_w * hours / 1000.0,
            }
        })
        .collect()
}

/// The guard that may use `share` of the household's band (`guard` holds the whole band).
pub(crate) fn guard_for_share(guard: &GuardSettings, share: f64) -> GuardSettings {
    let width = guard.comfort_max_c - guard.comfort_min_c;
    GuardSettings {
        comfort_min_c: guard.comfort_max_c - share * width,
        comfort_max_c: guard.comfort_min_c + share * width,
        ..*guard
    }
}

/// The price of an option (SEK, 4 decimals) with its parts: the margin on the delivered kWh
/// plus the household's compensation (its extra electricity over the horizon, the heat still
/// borrowed at its end, discomfort and CO₂) when positive, so an option that delivers is never
/// free.
pub fn price(tradeoffs: &Tradeoffs, pricing: &Pricing) -> (f64, PriceComponents) {
    let borrowed = tradeoffs.end_state.restore_cost_sek;
    let components = PriceComponents {
        margin_sek: pricing.margin_sek_per_kwh * tradeoffs.delivered_kwh,
        household_cost_sek: tradeoffs.delta_cost_sek - borrowed,
        borrowed_heat_sek: borrowed,
        comfort_sek: pricing.discomfort_sek_per_kh * tradeoffs.delta_discomfort_kh,
        co2_sek: pricing.co2_sek_per_kg * tradeoffs.delta_co2_kg,
    };
    let compensation = components.household_cost_sek
        + components.borrowed_heat_sek
        + components.comfort_sek
        + components.co2_sek;
    let total = components.margin_sek + compensation.max(0.0);
    ((total * 10_000.0).round() / 10_000.0, components)
}

/// The state an option leaves the house in at the horizon's end and what restoring it costs:
/// the heat still borrowed over the COP the run without requests realised over the horizon, at
/// the mean price and CO₂ intensity of the 24 hours after it.
fn end_state(
    twin: &Twin<'_>,
    end: &EndDifference,
    baseline: &TwinRun,
    tolerance_j: f64,
) -> EndState {
    let cop = if baseline.kpis.seasonal_cop > 0.0 {
        baseline.kpis.seasonal_cop
    } else {
        // A horizon without heating: the compressor's COP at full speed with the tank as it ends.
        let tank_c = baseline.step_states.last().map_or(40.0, |s| s.1);
        twin.params.hp_heating_capacity_w / full_speed_electric_power_w(&twin.params, tank_c)
    };
    let restore_kwh = -end.stored_heat_at_end_j / 3.6e6 / cop;
    let (price, co2) = mean_signals(twin, baseline.horizon.end_s);
    EndState {
        delta_indoor_k: end.indoor_k,
        delta_tank_k: end.tank_k,
        delta_stored_heat_kwh: end.stored_heat_j / 3.6e6,
        settled: end.stored_heat_j.abs() <= tolerance_j,
        valued_heat_kwh: end.stored_heat_at_end_j / 3.6e6,
        cop,
        restore_electricity_kwh: restore_kwh,
        restore_cost_sek: restore_kwh * price,
        restore_co2_kg: restore_kwh * co2 / 1000.0,
    }
}

/// How long after the horizon's end the prices and CO₂ intensities run that value the heat an
/// option still owes (s): the next day, when a policy that holds its setpoint repays it.
pub const RESTORE_SIGNALS_S: i64 = 24 * 3600;

/// The mean price (SEK/kWh) and CO₂ intensity (g/kWh) of the [`RESTORE_SIGNALS_S`] from
/// `start_s`, of the twin's day signals (hours past the data's end are left out).
fn mean_signals(twin: &Twin<'_>, start_s: i64) -> (f64, f64) {
    let hours: Vec<f64> = (0..RESTORE_SIGNALS_S / 3600)
        .map(|h| (start_s + h * 3600 + 1800) as f64)
        .filter(|t| *t < heatflex_house::calendar::SECONDS as f64)
        .collect();
    if hours.is_empty() {
        let t = (heatflex_house::calendar::SECONDS - 1800) as f64;
        return (
            twin.signals.price_sek_per_kwh(t),
            twin.signals.co2_g_per_kwh(t),
        );
    }
    let n = hours.len() as f64;
    (
        hours
            .iter()
            .map(|t| twin.signals.price_sek_per_kwh(*t))
            .sum::<f64>()
            / n,
        hours
            .iter()
            .map(|t| twin.signals.co2_g_per_kwh(*t))
            .sum::<f64>()
            / n,
    )
}

/// What an option's deviations offer: every requested ISP, and every other ISP of the day from
/// `first_changed` on whose deviation is larger than `threshold_kwh` (ISP number, W); and what
/// the deviations after the day's `day_isps` ISPs add up to.
fn offered(
    deviation_kwh: &[f64],
    requested: &[RequestedIsp],
    first_changed: usize,
    day: &IspDay,
    threshold_kwh: f64,
) -> (Vec<(usize, i64)>, Option<AfterPeriod>) {
    let hours = day.isp_s as f64 / 3600.0;
    let watts = |kwh: f64| (kwh * 1000.0 / hours).round() as i64;
    let day_isps = day.count().min(deviation_kwh.len());
    let listed = (first_changed..day_isps)
        .filter(|&k| {
            requested.iter().any(|r| r.number == k + 1) || deviation_kwh[k].abs() > threshold_kwh
        })
        .map(|k| (k + 1, watts(deviation_kwh[k])))
        .collect();
    let after = &deviation_kwh[day_isps..];
    let last = after.iter().rposition(|d| d.abs() > threshold_kwh);
    let after_period = last.map(|last| AfterPeriod {
        energy_kwh: after.iter().sum(),
        peak_w: watts(
            after
                .iter()
                .copied()
                .max_by(|a, b| a.abs().total_cmp(&b.abs()))
                .unwrap_or(0.0),
        ),
        ends_s: day.end_s + (last as i64 + 1) * day.isp_s,
    });
    (listed, after_period)
}

/// The first listed ISP that is Available in the request and whose deviation lies outside its
/// bounds.
pub fn breach(option: &ComputedOption, available: &[RequestedIsp], hours: f64) -> Option<Breach> {
    option.isps.iter().find_map(|&(number, w)| {
        let isp = available.iter().find(|a| a.number == number)?;
        let d = option.deviation_kwh[number - 1];
        (!inside(isp, d, hours)).then_some(Breach {
            number,
            deviation_w: w,
            min_power_w: isp.min_power_w,
            max_power_w: isp.max_power_w,
        })
    })
}

/// An option from a run of the twin, against the D-prognosis (`forecast_kwh` per ISP of the
/// horizon) and the policy's run without requests over the same horizon.
#[allow(clippy::too_many_arguments)]
fn option_of(
    twin: &Twin<'_>,
    run: &TwinRun,
    end: &EndDifference,
    baseline: &TwinRun,
    forecast_kwh: &[f64],
    bounds: &RequestBounds,
    guard: OptionGuard,
    plan: Option<GuardPlan>,
    rules: &OptionRules,
) -> ComputedOption {
    let day = twin.day;
    let requested = &bounds.requested;
    let hours = day.isp_s as f64 / 3600.0;
    let deviation_kwh: Vec<f64> = run
        .isp_energy_kwh
        .iter()
        .zip(forecast_kwh)
        .map(|(e, f)| e - f)
        .collect();
    let (delivered, delivered_kwh) = delivery(requested, &deviation_kwh, hours);
    let (a, b) = (&run.kpis, &baseline.kpis);
    let tolerance_j = rules.twin.stored_heat_tolerance_kwh * 3.6e6;
    let end_state = end_state(twin, end, baseline, tolerance_j);
    let tradeoffs = Tradeoffs {
        delta_mean_indoor_k: a.indoor_mean_c - b.indoor_mean_c,
        delta_avg_setpoint_deviation_k: a.avg_setpoint_deviation_k - b.avg_setpoint_deviation_k,
        delta_avg_abs_setpoint_deviation_k: a.avg_abs_setpoint_deviation_k
            - b.avg_abs_setpoint_deviation_k,
        min_indoor_c: a.indoor_min_c,
        baseline_min_indoor_c: b.indoor_min_c,
        delta_discomfort_kh: a.tdis_tot_kh - b.tdis_tot_kh,
        delta_energy_window_kwh: window_energy(&run.isp_energy_kwh, requested)
            - window_energy(&baseline.isp_energy_kwh, requested),
        delta_energy_horizon_kwh: a.total_electricity_kwh - b.total_electricity_kwh,
        delta_cost_sek: a.total_cost_sek - b.total_cost_sek + end_state.restore_cost_sek,
        delta_co2_kg: a.co2_kg - b.co2_kg + end_state.restore_co2_kg,
        requested_isps: requested.len(),
        delivered_isps: delivered,
        delivered_share: share(delivered, requested.len()),
        horizon_hours: (run.horizon.end_s - day.start_s) as f64 / 3600.0,
        window_energy_kwh: window_energy(&run.isp_energy_kwh, requested),
        prognosis_window_energy_kwh: window_energy(forecast_kwh, requested),
        delivered_kwh,
        guard_interventions: run.guard_interventions,
        end_state,
    };
    let (price_sek, price_components) = price(&tradeoffs, &rules.pricing);
    let first_changed = guard.first_changed(bounds, &day);
    let listed_deviation_kwh = rules.offers.listed_deviation_w * hours / 1000.0;
    let (isps, after_period) = offered(
        &deviation_kwh,
        requested,
        first_changed,
        &day,
        listed_deviation_kwh,
    );
    let shaped_isps = run
        .guard_isps
        .iter()
        .map(|k| k + 1)
        .filter(|n| bounds.available.iter().any(|a| a.number == *n))
        .collect();
    ComputedOption {
        policy: twin.controller.clone(),
        band_share: guard.band_share,
        preheat_hours: guard.preheat_hours,
        deviation_kwh,
        first_changed,
        listed_deviation_kwh,
        isps,
        after_period,
        shaped_isps,
        tradeoffs,
        price_sek,
        price_components,
        profile: OptionProfile {
            energy_kwh: run.isp_energy_kwh.clone(),
            indoor_c: run.isp_indoor_c.clone(),
            baseline_energy_kwh: baseline.isp_energy_kwh.clone(),
            baseline_indoor_c: baseline.isp_indoor_c.clone(),
            comfort_min_c: rules.guard.comfort_min_c,
            comfort_max_c: rules.guard.comfort_max_c,
        }
        .rounded(),
        house_runs: vec![HouseRun {
            guard: plan,
            congested: energy_bounds(requested, forecast_kwh, hours),
            forecast_kwh: forecast_kwh.to_vec(),
            changes_from_s: day.start_s + first_changed as i64 * day.isp_s,
            ends_s: run.horizon.end_s,
        }],
    }
}

fn share(part: usize, whole: usize) -> f64 {
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}

/// How the delivery guard runs one option.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OptionGuard {
    /// Share of the comfort band it may use; `None`: no guard.
    band_share: Option<f64>,
    /// Hours of pre-heating before the first requested ISP (0: none).
    preheat_hours: f64,
}

impl OptionGuard {
    /// The first ISP (index) this option changes: its pre-heating's first, else the first
    /// requested.
    fn first_changed(&self, bounds: &RequestBounds, day: &IspDay) -> usize {
        let lead = (self.preheat_hours * 3600.0 / day.isp_s as f64).ceil() as usize;
        bounds.first_requested().saturating_sub(lead)
    }
}

impl OfferSettings {
    /// The settings for one FlexRequest (all its buildings' shares): pre-heating only when its
    /// first requested ISP asks to consume less, and only as long as there is time for it before
    /// that ISP from `earliest_s` (simulation seconds) on, when an order could first be
    /// dispatched.
    pub fn for_request(&self, requested: &[RequestedIsp], day: &IspDay, earliest_s: i64) -> Self {
        let first = requested.iter().min_by_key(|r| r.number);
        let first_asks_less = first.is_some_and(|r| r.max_power_w < 0.0);
        let first_start_s = first.map_or(day.start_s, |r| day.isp_start_s(r.number));
        let preheat_hours = self.preheat_hours.map(|h| {
            let fits = first_start_s as f64 - h * 3600.0 >= earliest_s as f64;
            if first_asks_less && fits { h } else { 0.0 }
        });
        Self {
            preheat_hours,
            ..*self
        }
    }
}

/// The guards of an offer's options, in the order they are offered: one per share of the
/// comfort band, one per pre-heating (with the whole band), then the policy without the guard.
fn option_guards(settings: &OfferSettings) -> Vec<OptionGuard> {
    let shares = settings.band_shares.iter().map(|s| OptionGuard {
        band_share: Some(*s),
        preheat_hours: 0.0,
    });
    let preheats = settings
        .preheat_hours
        .iter()
        .filter(|h| **h > 0.0)
        .map(|h| OptionGuard {
            band_share: Some(1.0),
            preheat_hours: *h,
        });
    let unguarded = settings.offer_unguarded.then_some(OptionGuard {
        band_share: None,
        preheat_hours: 0.0,
    });
    shares.chain(preheats).chain(unguarded).collect()
}

/// Every candidate option of the twin's policy for `bounds` against `prognosis_kwh` (energy per
/// ISP of the day; the policy's own run fills the horizon after it): one per share of the comfort
/// band, one per pre-heating time, then the policy without the guard ([`option_guards`]). Each
/// guard holds the requested bounds on the requested ISPs and the available bounds on every
/// available ISP from the option's first change on. Not yet filtered by what they deliver.
/// [`compute_point_options`] for one house.
pub fn compute_options(
    twin: &Twin<'_>,
    bounds: &RequestBounds,
    prognosis_kwh: &[f64],
    rules: &OptionRules,
) -> anyhow::Result<Vec<ComputedOption>> {
    let house = PointHouse {
        twin,
        bounds,
        prognosis_kwh,
        rules,
    };
    Ok(run_point_options(&[house])?.remove(0))
}

/// One house of a congestion point as [`compute_point_options`] takes it: its twin, its share of
/// the request, its D-prognosis (energy per ISP of the day) and its rules (its own guard).
#[derive(Clone, Copy)]
pub struct PointHouse<'h, 't, 'a> {
    pub twin: &'t Twin<'a>,
    pub bounds: &'h RequestBounds,
    pub prognosis_kwh: &'h [f64],
    pub rules: &'h OptionRules,
}

/// Each house's candidate options as [`compute_point_options`] computed them, per process, under
/// the key of the house's twin ([`Twin::cache_key`]: building, parameters, policy, day,
/// measurement, signals and weather) with its share of the request, its D-prognosis and its
/// rules. The options are a deterministic function of those, so a hit is what the runs would give
/// and anything changed is another key: a request repeated (a DSO's retry, a new message id)
/// runs nothing again. Bounded (`--twin-cache-options`); the oldest entries go first.
#[derive(Debug)]
pub struct OptionCache {
    houses: Bounded<Arc<Vec<ComputedOption>>>,
}

impl OptionCache {
    pub fn with_capacity(houses: usize) -> Self {
        Self {
            houses: Bounded::with_capacity(houses.max(1)),
        }
    }

    /// Houses whose options are held.
    pub fn len(&self) -> usize {
        self.houses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The key of `house`'s options: none for a twin from no cache.
    fn key(house: &PointHouse<'_, '_, '_>) -> Option<String> {
        let twin = house.twin.cache_key()?;
        Some(text_digest(&format!(
            "{twin}|options {:?}|{}|{:?}",
            house.bounds,
            digest(house.prognosis_kwh),
            house.rules
        )))
    }
}

/// [`compute_options`] of every house of a congestion point, their runs taken together: the runs
/// without requests, then the options of every house, each step of all their plants in one
/// batch, a policy asked once per step for the options of every house it runs
/// ([`Twin::option_runs_together`]). Each house's options are those it has alone. The houses
/// `cache` holds are taken from it and only the others run (and are kept there; a twin from no
/// cache has no key, and its options are not kept).
pub fn compute_point_options(
    houses: &[PointHouse<'_, '_, '_>],
    cache: &OptionCache,
) -> anyhow::Result<Vec<Vec<ComputedOption>>> {
    let keys: Vec<Option<String>> = houses.iter().map(OptionCache::key).collect();
    let mut found: Vec<Option<Vec<ComputedOption>>> = keys
        .iter()
        .map(|key| {
            let options = cache.houses.lookup(key.as_ref()?, "point_options")?;
            Some(options.as_ref().clone())
        })
        .collect();
    let missing: Vec<usize> = (0..houses.len()).filter(|&i| found[i].is_none()).collect();
    if !missing.is_empty() {
        let computed = run_point_options(&missing.iter().map(|&i| houses[i]).collect::<Vec<_>>())?;
        for (options, &i) in computed.into_iter().zip(&missing) {
            if let Some(key) = &keys[i] {
                cache.houses.put(key.clone(), Arc::new(options.clone()));
            }
            found[i] = Some(options);
        }
    }
    Ok(found.into_iter().flatten().collect())
}

/// [`compute_point_options`] without a cache.
fn run_point_options(
    houses: &[PointHouse<'_, '_, '_>],
) -> anyhow::Result<Vec<Vec<ComputedOption>>> {
    let horizons: Vec<RunHorizon> = houses
        .iter()
        .map(|h| run_horizon(&h.twin.day, &h.bounds.requested, &h.rules.twin))
        .collect();
    let ends: Vec<(&Twin<'_>, &RunHorizon)> = houses
        .iter()
        .zip(&horizons)
        .map(|(h, horizon)| (h.twin, horizon))
        .collect();
    let references = Twin::references_together(&ends)?;
    let mut prepared = Vec::with_capacity(houses.len());
    for (house, reference) in houses.iter().zip(&references) {
        let (day, rules) = (house.twin.day, house.rules);
        let guards = option_guards(&rules.offers);
        let bounds = house.bounds;
        let mut forecast = reference.run.isp_energy_kwh.clone();
        forecast[..house.prognosis_kwh.len()].copy_from_slice(house.prognosis_kwh);
        let hours = day.isp_s as f64 / 3600.0;
        // The policy sees the request as it was made; the guard holds the same range.
        let congested = energy_bounds(&bounds.requested, &forecast, hours);
        let plans: Vec<Option<GuardPlan>> = guards
            .iter()
            .map(|g| {
                g.band_share.map(|share| {
                    let first_changed = g.first_changed(bounds, &day);
                    let available = bounds.available.iter().filter(|a| a.number > first_changed);
                    GuardPlan {
                        settings: GuardSettings {
                            preheat_s: g.preheat_hours * 3600.0,
                            ..guard_for_share(&rules.guard, share)
                        },
                        targets: congested.clone(),
                        available: energy_bounds(available, &forecast, hours),
                        household_band_c: (rules.guard.comfort_min_c, rules.guard.comfort_max_c),
                    }
                })
            })
            .collect();
        prepared.push((forecast, congested, guards, plans));
    }
    let jobs: Vec<OptionJob<'_, '_, '_>> = houses
        .iter()
        .zip(&horizons)
        .zip(&references)
        .zip(&prepared)
        .map(
            |(((house, horizon), reference), (forecast, congested, _, plans))| OptionJob {
                twin: house.twin,
                horizon,
                reference,
                congested,
                forecast_kwh: forecast,
                plans,
            },
        )
        .collect();
    let runs = Twin::option_runs_together(&jobs)?;
    Ok(houses
        .iter()
        .zip(prepared)
        .zip(runs)
        .map(|((house, (forecast, _, guards, plans)), runs)| {
            guards
                .into_iter()
                .zip(plans)
                .zip(runs.options.iter().zip(&runs.ends))
                .map(|((guard, plan), (run, end))| {
                    option_of(
                        house.twin,
                        run,
                        end,
                        &runs.baseline,
                        &forecast,
                        house.bounds,
                        guard,
                        plan,
                        house.rules,
                    )
                })
                .collect()
        })
        .collect())
}

/// The options worth offering: those delivering at least the configured share of the requested
/// ISPs and keeping every Available ISP they list inside its bounds, without repeats (two guards
/// that answered with the same powers: the cheaper stays), or why there are none.
/// `option_of` finds the computed option in a candidate.
pub fn qualifying<T>(
    candidates: Vec<T>,
    option_of: impl Fn(&T) -> &ComputedOption,
    settings: &OfferSettings,
    available: &[RequestedIsp],
    hours: f64,
) -> Result<Vec<T>, String> {
    let delivers =
        |o: &ComputedOption| o.tradeoffs.delivered_share + 1e-9 >= settings.min_delivered_share;
    let best = candidates
        .iter()
        .map(&option_of)
        .max_by(|a, b| {
            a.tradeoffs
                .delivered_share
                .total_cmp(&b.tradeoffs.delivered_share)
        })
        .map(|o| (o.tradeoffs.delivered_isps, o.tradeoffs.requested_isps));
    let mut first_breach = None;
    let mut kept: Vec<T> = Vec::new();
    for candidate in candidates {
        let option = option_of(&candidate);
        if !delivers(option) {
            continue;
        }
        if let Some(b) = breach(option, available, hours) {
            first_breach.get_or_insert(b);
            continue;
        }
        // The DSO sees the powers and the price: of two options with the same powers only the
        // cheaper is worth offering (the earlier on a tie).
        match kept.iter().position(|k| option_of(k).isps == option.isps) {
            Some(i) if option.price_sek < option_of(&kept[i]).price_sek => kept[i] = candidate,
            Some(_) => {}
            None => kept.push(candidate),
        }
    }
    if kept.is_empty() {
        if let Some(b) = first_breach {
            return Err(format!(
                "every option that delivers at least {:.0} % of the requested ISPs breaks an \
                 Available bound: ISP {} deviates {:+} W from the D-prognosis, outside its bounds \
                 {}..{} W",
                settings.min_delivered_share * 100.0,
                b.number,
                b.deviation_w,
                b.min_power_w,
                b.max_power_w
            ));
        }
        let (delivered, requested) = best.unwrap_or((0, 0));
        return Err(format!(
            "no option delivers at least {:.0} % of the {requested} requested ISPs inside their \
             bounds while the house stays in its comfort band (the best delivers {delivered})",
            settings.min_delivered_share * 100.0
        ));
    }
    Ok(kept)
}

/// Each building's share of the requested bounds on a congestion point: a request to consume
/// less is shared by what each building's D-prognosis consumes in that ISP, a request to consume
/// more by the room each has left below its compressor's full power (equal shares when nobody
/// has any). `prognoses_kwh[b]` is building `b`'s D-prognosis per ISP of the day.
pub fn split_bounds(
    requested: &[RequestedIsp],
    prognoses_kwh: &[Vec<f64>],
    full_power_w: &[f64],
    hours: f64,
) -> Vec<Vec<RequestedIsp>> {
    let n = prognoses_kwh.len();
    let mut parts = vec![Vec::with_capacity(requested.len()); n];
    for r in requested {
        let weights: Vec<f64> = (0..n)
            .map(|b| {
                let f = prognoses_kwh[b][r.number - 1];
                if r.max_power_w <= 0.0 {
                    f.max(0.0)
                } else {
                    (full_power_w[b] / 1000.0 * hours - f).max(0.0)
                }
            })
            .collect();
        let total: f64 = weights.iter().sum();
        for (b, part) in parts.iter_mut().enumerate() {
            let w = if total > 0.0 {
                weights[b] / total
            } else {
                1.0 / n as f64
            };
            part.push(RequestedIsp {
                number: r.number,
                min_power_w: r.min_power_w * w,
                max_power_w: r.max_power_w * w,
            });
        }
    }
    parts
}

/// The compressor's full electric power of a house at a mid tank temperature (W), for sharing
/// upward requests.
pub fn full_power_w(params: &heatflex_house::HouseParams) -> f64 {
    full_speed_electric_power_w(params, 40.0)
}

/// The option of a congestion point from the same option of each of its buildings: powers,
/// energies, costs and delivered kWh add up; temperatures are the buildings' means (the lowest for
/// the minimum); delivery, the listed ISPs and what happens after the day are judged again on the
/// sum against the whole request (the listing threshold is the buildings' together).
pub fn aggregate(
    parts: &[&ComputedOption],
    requested: &[RequestedIsp],
    day: &IspDay,
    pricing: &Pricing,
) -> ComputedOption {
    let first = parts[0];
    let n = parts.len() as f64;
    let hours = day.isp_s as f64 / 3600.0;
    let horizon_isps = parts
        .iter()
        .map(|p| p.deviation_kwh.len())
        .max()
        .unwrap_or(0);
    // A building whose horizon ended earlier had settled: no deviation after it.
    let deviation_kwh: Vec<f64> = (0..horizon_isps)
        .map(|k| parts.iter().filter_map(|p| p.deviation_kwh.get(k)).sum())
        .collect();
    let (delivered, delivered_kwh) = delivery(requested, &deviation_kwh, hours);
    let sum = |f: fn(&Tradeoffs) -> f64| parts.iter().map(|p| f(&p.tradeoffs)).sum::<f64>();
    let min = |f: fn(&Tradeoffs) -> f64| {
        parts
            .iter()
            .map(|p| f(&p.tradeoffs))
            .fold(f64::INFINITY, f64::min)
    };
    let max = |f: fn(&Tradeoffs) -> f64| {
        parts
            .iter()
            .map(|p| f(&p.tradeoffs))
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let ends =
        |f: fn(&EndState) -> f64| parts.iter().map(|p| f(&p.tradeoffs.end_state)).sum::<f64>();
    let restore_kwh = ends(|e| e.restore_electricity_kwh);
    let end_state = EndState {
        delta_indoor_k: ends(|e| e.delta_indoor_k) / n,
        delta_tank_k: ends(|e| e.delta_tank_k) / n,
        delta_stored_heat_kwh: ends(|e| e.delta_stored_heat_kwh),
        settled: parts.iter().all(|p| p.tradeoffs.end_state.settled),
        valued_heat_kwh: ends(|e| e.valued_heat_kwh),
        cop: if restore_kwh != 0.0 {
            -ends(|e| e.valued_heat_kwh) / restore_kwh
        } else {
            ends(|e| e.cop) / n
        },
        restore_electricity_kwh: restore_kwh,
        restore_cost_sek: ends(|e| e.restore_cost_sek),
        restore_co2_kg: ends(|e| e.restore_co2_kg),
    };
    let tradeoffs = Tradeoffs {
        delta_mean_indoor_k: sum(|t| t.delta_mean_indoor_k) / n,
        delta_avg_setpoint_deviation_k: sum(|t| t.delta_avg_setpoint_deviation_k) / n,
        delta_avg_abs_setpoint_deviation_k: sum(|t| t.delta_avg_abs_setpoint_deviation_k) / n,
        min_indoor_c: min(|t| t.min_indoor_c),
        baseline_min_indoor_c: min(|t| t.baseline_min_indoor_c),
        delta_discomfort_kh: sum(|t| t.delta_discomfort_kh),
        delta_energy_window_kwh: sum(|t| t.delta_energy_window_kwh),
        delta_energy_horizon_kwh: sum(|t| t.delta_energy_horizon_kwh),
        delta_cost_sek: sum(|t| t.delta_cost_sek),
        delta_co2_kg: sum(|t| t.delta_co2_kg),
        requested_isps: requested.len(),
        delivered_isps: delivered,
        delivered_share: share(delivered, requested.len()),
        horizon_hours: max(|t| t.horizon_hours),
        window_energy_kwh: sum(|t| t.window_energy_kwh),
        prognosis_window_energy_kwh: sum(|t| t.prognosis_window_energy_kwh),
        delivered_kwh,
        guard_interventions: parts.iter().map(|p| p.tradeoffs.guard_interventions).sum(),
        end_state,
    };
    let (price_sek, price_components) = price(&tradeoffs, pricing);
    let first_changed = parts.iter().map(|p| p.first_changed).min().unwrap_or(0);
    let listed_deviation_kwh = parts.iter().map(|p| p.listed_deviation_kwh).sum();
    let (isps, after_period) = offered(
        &deviation_kwh,
        requested,
        first_changed,
        day,
        listed_deviation_kwh,
    );
    let mut shaped_isps: Vec<usize> = parts.iter().flat_map(|p| p.shaped_isps.clone()).collect();
    shaped_isps.sort_unstable();
    shaped_isps.dedup();
    ComputedOption {
        policy: first.policy.clone(),
        band_share: first.band_share,
        preheat_hours: first.preheat_hours,
        deviation_kwh,
        first_changed,
        listed_deviation_kwh,
        isps,
        after_period,
        shaped_isps,
        tradeoffs,
        price_sek,
        price_components,
        profile: aggregate_profiles(parts),
        house_runs: parts.iter().flat_map(|p| p.house_runs.clone()).collect(),
    }
}

/// The profile of a congestion point: energies summed per ISP, temperatures and the comfort band
/// averaged over the buildings (every building answers the same horizon).
fn aggregate_profiles(parts: &[&ComputedOption]) -> OptionProfile {
    let n = parts.len() as f64;
    let per_isp = |f: fn(&OptionProfile) -> &Vec<f64>, scale: f64| -> Vec<f64> {
        let len = parts.iter().map(|p| f(&p.profile).len()).min().unwrap_or(0);
        (0..len)
            .map(|i| parts.iter().map(|p| f(&p.profile)[i]).sum::<f64>() * scale)
            .collect()
    };
    let mean = |f: fn(&OptionProfile) -> f64| parts.iter().map(|p| f(&p.profile)).sum::<f64>() / n;
    OptionProfile {
        energy_kwh: per_isp(|p| &p.energy_kwh, 1.0),
        indoor_c: per_isp(|p| &p.indoor_c, 1.0 / n),
        baseline_energy_kwh: per_isp(|p| &p.baseline_energy_kwh, 1.0),
        baseline_indoor_c: per_isp(|p| &p.baseline_indoor_c, 1.0 / n),
        comfort_min_c: mean(|p| p.comfort_min_c),
        comfort_max_c: mean(|p| p.comfort_max_c),
    }
    .rounded()
}

/// A D-prognosis: the policy's run of the day without requests, per ISP (W), as the expected
/// demand a day ahead: each ISP the mean of the run over `averaging_s` centred on it (see
/// [`expected_demand`]).
pub fn prognosis(twin: &Twin<'_>, averaging_s: i64) -> anyhow::Result<Vec<i64>> {
    Ok(prognoses(&[twin], averaging_s)?.remove(0).0)
}

/// [`prognosis`] of many twins, their runs together ([`Twin::day_runs_together`]), each with
/// the state its run ends in when made here: the next day's start.
pub fn prognoses(
    twins: &[&Twin<'_>],
    averaging_s: i64,
) -> anyhow::Result<Vec<(Vec<i64>, Option<DayEnd>)>> {
    let runs = Twin::day_runs_together(twins)?;
    Ok(twins
        .iter()
        .zip(runs)
        .map(|(twin, (run, end))| {
            let hours = twin.day.isp_s as f64 / 3600.0;
            let isps = (averaging_s / twin.day.isp_s).max(1) as usize;
            let powers = expected_demand(&run.isp_energy_kwh, isps)
                .iter()
                .map(|e| (e * 1000.0 / hours).round() as i64)
                .collect();
            (powers, end)
        })
        .collect())
}

/// The centred moving mean of `energy_kwh` over `window` ISPs (shortened at the day's edges),
/// scaled so the day's energy stays what the run used. A compressor cycling on and off shows its
/// phase in a single run; which ISPs of tomorrow fall in an "off" part is not predictable, so
/// the prognosis states what is expected of each ISP.
pub fn expected_demand(energy_kwh: &[f64], window: usize) -> Vec<f64> {
    let n = energy_kwh.len();
    if window <= 1 || n == 0 {
        return energy_kwh.to_vec();
    }
    let before = (window - 1) / 2;
    let after = window - 1 - before;
    let mean: Vec<f64> = (0..n)
        .map(|i| {
            let (lo, hi) = (i.saturating_sub(before), (i + after).min(n - 1));
            energy_kwh[lo..=hi].iter().sum::<f64>() / (hi - lo + 1) as f64
        })
        .collect();
    let (total, smoothed) = (energy_kwh.iter().sum::<f64>(), mean.iter().sum::<f64>());
    let scale = if smoothed > 0.0 {
        total / smoothed
    } else {
        1.0
    };
    mean.iter().map(|e| e * scale).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn down(number: usize) -> RequestedIsp {
        RequestedIsp {
            number,
            min_power_w: -3000.0,
            max_power_w: -500.0,
        }
    }

    #[test]
    fn the_expected_demand_spreads_a_cycle_and_keeps_the_energy() {
        let cycling = [0.0, 0.5, 0.5, 0.0, 0.0, 0.5, 0.5, 0.0];
        let e = expected_demand(&cycling, 4);
        assert!((e.iter().sum::<f64>() - 2.0).abs() < 1e-12);
        // Away from the day's edges the cycle's phase is gone: every ISP expects the same.
        assert!(e[1..6].iter().all(|x| (x - e[1]).abs() < 1e-12), "{e:?}");
        assert_eq!(expected_demand(&cycling, 1), cycling.to_vec());
    }

    #[test]
    fn the_price_is_never_below_the_margin_and_adds_a_positive_compensation() {
        let pricing = Pricing::default();
        let cheap = Tradeoffs {
            delivered_kwh: 2.0,
            delta_cost_sek: -0.8,
            ..Tradeoffs::default()
        };
        let (p, c) = price(&cheap, &pricing);
        assert_eq!(p, 1.0, "the margin alone: the household gains");
        assert_eq!(c.household_cost_sek, -0.8);
        let costly = Tradeoffs {
            delivered_kwh: 2.0,
            delta_cost_sek: 0.3,
            delta_discomfort_kh: 0.2,
            delta_co2_kg: 0.1,
            ..Tradeoffs::default()
        };
        assert_eq!(price(&costly, &pricing).0, 1.0 + 0.3 + 0.2 + 0.12);
    }

    #[test]
    fn a_smaller_share_of_the_band_keeps_the_house_nearer_its_middle() {
        let band = GuardSettings::default();
        let all = guard_for_share(&band, 1.0);
        assert_eq!((all.comfort_min_c, all.comfort_max_c), (20.0, 22.0));
        let part = guard_for_share(&band, 0.75);
        assert_eq!((part.comfort_min_c, part.comfort_max_c), (20.5, 21.5));
        let bounds = energy_bounds(&[down(2)], &[1.0; 4], 0.25)[0];
        assert_eq!(
            (bounds.min_energy_kwh, bounds.max_energy_kwh),
            (0.25, 0.875)
        );
    }

    #[test]
    fn a_congestion_point_shares_a_downward_request_by_consumption() {
        let parts = split_bounds(
            &[down(1)],
            &[vec![0.3], vec![0.1], vec![0.0]],
            &[4000.0; 3],
            0.25,
        );
        let maxima: Vec<f64> = parts.iter().map(|p| p[0].max_power_w).collect();
        for (got, want) in maxima.iter().zip([-375.0, -125.0, 0.0]) {
            assert!((got - want).abs() < 1e-9, "{maxima:?}");
        }
        let idle = split_bounds(&[down(1)], &[vec![0.0], vec![0.0]], &[4000.0; 2], 0.25);
        assert_eq!(idle[0][0].min_power_w, -1500.0);
    }

    fn computed(delivered: usize) -> ComputedOption {
        ComputedOption {
            policy: "p".into(),
            band_share: Some(1.0),
            preheat_hours: 0.0,
            deviation_kwh: vec![0.0; 4],
            first_changed: 0,
            listed_deviation_kwh: 0.0125,
            isps: vec![(1, delivered as i64)],
            after_period: None,
            shaped_isps: Vec::new(),
            tradeoffs: Tradeoffs {
                requested_isps: 10,
                delivered_isps: delivered,
                delivered_share: delivered as f64 / 10.0,
                ..Tradeoffs::default()
            },
            price_sek: 0.0,
            price_components: PriceComponents::default(),
            profile: OptionProfile::default(),
            house_runs: Vec::new(),
        }
    }

    #[test]
    fn options_that_deliver_too_little_are_dropped_with_a_reason() {
        let option = computed;
        let settings = OfferSettings::default();
        let kept = qualifying(
            vec![option(8), option(7), option(8)],
            |o| o,
            &settings,
            &[],
            0.25,
        )
        .unwrap();
        assert_eq!(kept.len(), 1, "the repeat is dropped too");
        let priced = |delivered: usize, price_sek: f64| ComputedOption {
            price_sek,
            ..option(delivered)
        };
        let kept = qualifying(
            vec![
                priced(8, 2.0),
                priced(9, 1.0),
                priced(8, 1.5),
                priced(8, 1.5),
            ],
            |o| o,
            &settings,
            &[],
            0.25,
        )
        .unwrap();
        let prices: Vec<f64> = kept.iter().map(|o| o.price_sek).collect();
        assert_eq!(
            prices,
            [1.5, 1.0],
            "the cheaper of the same powers, in its place"
        );
        let none = qualifying(vec![option(7)], |o| o, &settings, &[], 0.25).unwrap_err();
        assert!(
            none.contains("80 %") && none.contains("delivers 7"),
            "{none}"
        );
    }

    #[test]
    fn an_option_that_breaks_an_available_bound_it_lists_is_dropped_naming_isp_and_bound() {
        let settings = OfferSettings::default();
        let cap = RequestedIsp {
            number: 3,
            min_power_w: -10_000.0,
            max_power_w: 1500.0,
        };
        // 0.5 kWh in a quarter-hour is 2 kW above the D-prognosis: over the 1.5 kW cap.
        let over = ComputedOption {
            deviation_kwh: vec![0.0, 0.0, 0.5, 0.0],
            isps: vec![(1, -1000), (3, 2000)],
            ..computed(10)
        };
        let under = ComputedOption {
            deviation_kwh: vec![0.0, 0.0, 0.375, 0.0],
            isps: vec![(1, -1000), (3, 1500)],
            ..computed(10)
        };
        let b = breach(&over, &[cap], 0.25).unwrap();
        assert_eq!((b.number, b.deviation_w, b.max_power_w), (3, 2000, 1500.0));
        assert_eq!(breach(&under, &[cap], 0.25), None, "on the bound is inside");
        let kept = qualifying(
            vec![over.clone(), under.clone()],
            |o| o,
            &settings,
            &[cap],
            0.25,
        )
        .unwrap();
        assert_eq!(kept, vec![under]);
        let none = qualifying(vec![over], |o| o, &settings, &[cap], 0.25).unwrap_err();
        assert!(
            none.contains("ISP 3") && none.contains("+2000 W") && none.contains("1500"),
            "{none}"
        );
    }

    #[test]
    fn every_isp_an_option_changes_is_listed_and_what_follows_the_day_is_summed() {
        let tz = crate::domain::time::parse_time_zone("Europe/Stockholm").unwrap();
        let day = IspDay::new("2024-01-15".parse().unwrap(), tz, 3600).unwrap();
        let requested = [down(19), down(20)];
        // Per ISP (kWh in an hour, so kW): noise before the change, a pre-heating at 17, the
        // requested hours, a rebound at 21–22, small noise, then two hours past midnight.
        let mut deviation = vec![0.3; 24];
        deviation[16] = 1.2;
        deviation[18] = -0.9;
        deviation[19] = -0.01;
        deviation[20] = 1.5;
        deviation[21] = 0.6;
        deviation[22] = 0.04;
        deviation[23] = -0.04;
        deviation.extend([0.4, -0.2, 0.01]);
        let (isps, after) = offered(&deviation, &requested, 16, &day, 0.05);
        assert_eq!(
            isps,
            vec![
                (17, 1200),
                (18, 300),
                (19, -900),
                (20, -10),
                (21, 1500),
                (22, 600)
            ],
            "from the first change on: requested always, others above 50 W"
        );
        let after = after.unwrap();
        assert!((after.energy_kwh - 0.21).abs() < 1e-12);
        assert_eq!(after.peak_w, 400);
        assert_eq!(
            after.ends_s,
            day.end_s + 2 * 3600,
            "the end of the last one above 50 W"
        );
        let (_, none) = offered(&deviation[..24], &requested, 16, &day, 0.05);
        assert_eq!(none, None);
    }

    #[test]
    fn pre_heating_options_are_made_for_requests_to_consume_less_with_time_for_them() {
        let tz = crate::domain::time::parse_time_zone("Europe/Stockholm").unwrap();
        let day = IspDay::new("2024-01-15".parse().unwrap(), tz, 900).unwrap();
        let settings = OfferSettings::default();
        let up = RequestedIsp {
            min_power_w: 500.0,
            max_power_w: 3000.0,
            ..down(70)
        };
        let preheats = |requested: &[RequestedIsp], earliest_s: i64| -> Vec<f64> {
            option_guards(&settings.for_request(requested, &day, earliest_s))
                .iter()
                .map(|g| g.preheat_hours)
                .filter(|h| *h > 0.0)
                .collect()
        };
        assert_eq!(preheats(&[down(70), down(71)], day.start_s), [1.0, 2.0]);
        assert!(preheats(&[up], day.start_s).is_empty());
        // The first requested ISP decides.
        assert!(preheats(&[down(72), up], day.start_s).is_empty());
        // ISP 70 begins at 17:15: after 15:15 only the hour's pre-heating can still be made, after
        // 16:15 none.
        let at_16_15 = day.isp_start_s(66);
        assert_eq!(preheats(&[down(70)], at_16_15 - 1), [1.0]);
        assert!(preheats(&[down(70)], at_16_15 + 1).is_empty());
        let guards = option_guards(&settings.for_request(&[down(70)], &day, day.start_s));
        assert_eq!(
            guards.len(),
            6,
            "three band shares, two pre-heatings, no guard"
        );
        assert_eq!(guards.last().unwrap().band_share, None);
    }

    /// The shipped policies, the embedded data and a day's twin of the study's house.
    struct Fixture {
        data: heatflex_house::Dataset,
        controllers: crate::controllers::Controllers,
        day: IspDay,
    }

    impl Fixture {
        fn new(date: &str) -> Self {
            let tz = crate::domain::time::parse_time_zone("Europe/Stockholm").unwrap();
            Self {
                data: heatflex_house::Dataset::embedded().unwrap(),
                controllers: crate::controllers::Controllers::discover(None).unwrap(),
                day: IspDay::new(date.parse().unwrap(), tz, 900).unwrap(),
            }
        }

        fn twin(&self, policy: &str, settings: &TwinSettings) -> Twin<'_> {
            let inputs = crate::flex::twin::TwinInputs {
                data: &self.data,
                signals: &self.data.signals,
                weather: &self.data.weather,
                controllers: &self.controllers,
                measurement: None,
            };
            let params = heatflex_house::HouseParams::default();
            Twin::warm_up(inputs, params, policy, self.day, settings).unwrap()
        }

        /// `twin`'s D-prognosis as energy per ISP (kWh).
        fn prognosis_kwh(twin: &Twin<'_>, settings: &TwinSettings) -> Vec<f64> {
            prognosis(twin, settings.prognosis_averaging_s)
                .unwrap()
                .iter()
                .map(|w| *w as f64 / 4000.0)
                .collect()
        }

        /// The options for `bounds` under `twin` settings, with the D-prognosis of the twin.
        fn options(
            &self,
            policy: &str,
            twin_settings: TwinSettings,
            bounds: &RequestBounds,
        ) -> Vec<ComputedOption> {
            let twin = self.twin(policy, &twin_settings);
            let prognosis_kwh = Self::prognosis_kwh(&twin, &twin_settings);
            let rules = OptionRules {
                twin: twin_settings,
                offers: OfferSettings::default().for_request(
                    &bounds.requested,
                    &self.day,
                    self.day.start_s,
                ),
                pricing: Pricing::default(),
                guard: GuardSettings::default(),
            };
            compute_options(&twin, bounds, &prognosis_kwh, &rules).unwrap()
        }
    }

    /// A house's options kept in the [`OptionCache`] are what a repeated request gets, without
    /// a run (an entry altered in the cache shows in the answer); the options computed are those
    /// computed without a cache; another D-prognosis, another share of the request or a twin from
    /// another key runs again.
    #[test]
    fn a_repeated_request_gets_the_kept_options_and_a_changed_one_runs_again() {
        let fixture = Fixture::new("2024-01-09");
        let settings = TwinSettings::default();
        let twins = crate::flex::twin::TwinCache::default();
        let inputs = crate::flex::twin::TwinInputs {
            data: &fixture.data,
            signals: &fixture.data.signals,
            weather: &fixture.data.weather,
            controllers: &fixture.controllers,
            measurement: None,
        };
        let twin_of = |key: &str| {
            let params = heatflex_house::HouseParams::default();
            Twin::warm_up_cached(
                inputs,
                params,
                "comfort-flex",
                fixture.day,
                &settings,
                (&twins, key),
            )
            .unwrap()
        };
        let twin = twin_of("house a");
        let bounds = evening_hold();
        let prognosis_kwh = Fixture::prognosis_kwh(&twin, &settings);
        let rules = OptionRules {
            twin: settings,
            offers: OfferSettings::default().for_request(
                &bounds.requested,
                &fixture.day,
                fixture.day.start_s,
            ),
            pricing: Pricing::default(),
            guard: GuardSettings::default(),
        };
        let house = PointHouse {
            twin: &twin,
            bounds: &bounds,
            prognosis_kwh: &prognosis_kwh,
            rules: &rules,
        };
        let cache = OptionCache::with_capacity(8);
        let alone = compute_options(&twin, &bounds, &prognosis_kwh, &rules).unwrap();
        let first = compute_point_options(&[house], &cache).unwrap().remove(0);
        assert_eq!(first, alone);
        assert_eq!(cache.len(), 1);

        // Served from the cache: an altered entry is what comes back.
        let key = OptionCache::key(&house).unwrap();
        let mut altered = first.clone();
        altered[0].price_sek += 1000.0;
        cache.houses.put(key.clone(), Arc::new(altered.clone()));
        let repeated = compute_point_options(&[house], &cache).unwrap().remove(0);
        assert_eq!(repeated, altered);

        // Anything else the options depend on is another key, and runs.
        let mut other_prognosis = prognosis_kwh.clone();
        other_prognosis[70] += 0.1;
        let mut other_bounds = bounds.clone();
        other_bounds.requested[0].min_power_w = -2500.0;
        let other_twin = twin_of("house b");
        let changed = [
            PointHouse {
                prognosis_kwh: &other_prognosis,
                ..house
            },
            PointHouse {
                bounds: &other_bounds,
                ..house
            },
            PointHouse {
                twin: &other_twin,
                ..house
            },
        ];
        for (n, changed) in changed.iter().enumerate() {
            assert_ne!(OptionCache::key(changed).unwrap(), key, "change {n}");
        }
        let again = compute_point_options(&changed, &cache).unwrap();
        assert!(again.iter().all(|options| options[0].price_sek < 1000.0));
        assert_eq!(
            again[2], alone,
            "the same house under another key computes the same"
        );
        assert_eq!(cache.len(), 4);
    }

    fn evening_hold() -> RequestBounds {
        RequestBounds {
            requested: (69..85).map(down).collect(),
            available: Vec::new(),
        }
    }

    /// 9 January 2024, the `comfort` policy, 17:00–21:00 down by 0.5–3 kW: held off from 21 °C the
    /// house reaches the band's lower edge before the window ends; pre-heated for an hour (the
    /// tank charged, the house a little warmer) it holds through, and the energy it took shows
    /// before the window, in ISPs the option lists.
    #[test]
    fn pre_heating_lets_a_long_hold_deliver_and_costs_energy_before_it() {
        let fixture = Fixture::new("2024-01-09");
        let bounds = evening_hold();
        let options = fixture.options("comfort", TwinSettings::default(), &bounds);
        let find = |preheat: f64| {
            options
                .iter()
                .find(|o| o.band_share == Some(1.0) && o.preheat_hours == preheat)
                .unwrap()
        };
        let (held, preheated) = (find(0.0), find(1.0));
        let (a, b) = (&held.tradeoffs, &preheated.tradeoffs);
        let requested = bounds.requested.len();
        assert!(
            b.delivered_isps > a.delivered_isps && b.delivered_isps == requested,
            "{} and {} of {requested} delivered",
            a.delivered_isps,
            b.delivered_isps,
        );
        assert!(
            b.min_indoor_c > a.min_indoor_c,
            "{} vs {}",
            b.min_indoor_c,
            a.min_indoor_c
        );
        // The hour before the window (ISPs 65..68): more energy than the run without requests,
        // and listed.
        let before = |p: &OptionProfile| p.energy_kwh[64..68].iter().sum::<f64>();
        let (with, without) = (before(&preheated.profile), before(&held.profile));
        assert!(with > without + 0.5, "{with} kWh against {without} kWh");
        assert!(
            preheated
                .isps
                .iter()
                .any(|(n, w)| (65..69).contains(n) && *w > 0),
            "{:?}",
            preheated.isps
        );
        assert!(held.isps.iter().all(|(n, _)| *n >= 69), "{:?}", held.isps);
    }

    /// A four-hour hold on 15 January with `comfort-flex`: its recovery shows in the ISPs after
    /// the window, which the option lists; with the ISPs after it capped at 0.4 kW above the
    /// D-prognosis the guard shapes the recovery (and says so), and the options offered keep the
    /// cap in every ISP they list; the policy alone breaks it and is not offered.
    #[test]
    fn the_recovery_is_listed_and_kept_inside_a_tight_available_bound() {
        let fixture = Fixture::new("2024-01-15");
        let free = fixture.options("comfort-flex", TwinSettings::default(), &evening_hold());
        let rebound = |o: &ComputedOption| -> i64 {
            o.isps
                .iter()
                .filter(|(n, _)| *n > 84)
                .map(|(_, w)| *w)
                .max()
                .unwrap_or(0)
        };
        let whole_band = &free[0];
        assert!(
            rebound(whole_band) > 400,
            "the recovery without a cap: {:?}",
            whole_band.isps
        );
        assert!(whole_band.shaped_isps.is_empty());
        let capped = RequestBounds {
            available: (85..97)
                .map(|number| RequestedIsp {
                    number,
                    min_power_w: -10_000.0,
                    max_power_w: 400.0,
                })
                .collect(),
            ..evening_hold()
        };
        let options = fixture.options("comfort-flex", TwinSettings::default(), &capped);
        let settings = OfferSettings::default();
        let offered = qualifying(options.clone(), |o| o, &settings, &capped.available, 0.25);
        let offered = offered.unwrap();
        assert!(!offered.is_empty());
        for o in &offered {
            assert!(rebound(o) <= 400, "{:?}", o.isps);
            assert!(o.band_share.is_some(), "only guarded options keep the cap");
        }
        assert!(
            offered.iter().any(|o| !o.shaped_isps.is_empty()),
            "the guard capped the recovery"
        );
        let alone = options.iter().find(|o| o.band_share.is_none()).unwrap();
        assert!(
            breach(alone, &capped.available, 0.25).is_some(),
            "{:?}",
            alone.isps
        );
    }

    /// What an option still owes the house at a short horizon's end, valued as the electricity
    /// that restores it, against the electricity the same option's run carried on until the
    /// averaged difference vanishes spends after that end (a four-hour hold, `comfort-flex`).
    #[test]
    fn borrowed_heat_is_valued_within_ten_per_cent_of_its_repayment() {
        let fixture = Fixture::new("2024-01-15");
        let short = TwinSettings {
            max_horizon_s: TwinSettings::default().rebound_s,
            ..TwinSettings::default()
        };
        let long = TwinSettings {
            max_horizon_s: 48 * 3600,
            stored_heat_tolerance_kwh: 0.01,
            ..TwinSettings::default()
        };
        let at = |settings| fixture.options("comfort-flex", settings, &evening_hold())[0].clone();
        let (s, l) = (at(short), at(long));
        let (es, el) = (&s.tradeoffs.end_state, &l.tradeoffs.end_state);
        assert!(es.valued_heat_kwh < -0.1, "{es:?}");
        assert!(l.tradeoffs.horizon_hours > s.tradeoffs.horizon_hours);
        let repaid = l.tradeoffs.delta_energy_horizon_kwh - s.tradeoffs.delta_energy_horizon_kwh
            + el.restore_electricity_kwh;
        let valued = es.restore_electricity_kwh;
        eprintln!(
            "valued {valued:.3} kWh at {:.1} h ({es:?}), repaid {repaid:.3} kWh by {:.1} h ({el:?}); cost {:.3} vs {:.3} SEK",
            s.tradeoffs.horizon_hours,
            l.tradeoffs.horizon_hours,
            s.tradeoffs.delta_cost_sek,
            l.tradeoffs.delta_cost_sek
        );
        assert!(
            (valued - repaid).abs() <= 0.1 * repaid.abs(),
            "valued {valued} kWh, repaid {repaid} kWh"
        );
    }
}
