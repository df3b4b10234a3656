//! From a FlexRequest to offer options. The building's policy answers the requested ISPs on the
//! twin inside the delivery guard, once for each share of the comfort band the guard may use, for
//! a request to consume less once for each pre-heating time (and once without the guard); each
//! option carries the power it delivers per requested ISP against the D-prognosis,
//! its trade-offs against the policy's own run without requests, and a price. Options that
//! deliver too few of the requested ISPs are not offered. Buildings on one congestion point answer
//! with their share of the bounds and their options are summed. Rules: `docs/api.md`.

use heatflex_env::GuardSettings;
use heatflex_env::flex::CongestedPtu;
use heatflex_house::full_speed_electric_power_w;
use serde::{Deserialize, Serialize};

use crate::domain::IspDay;
use crate::domain::records::{OptionProfile, PriceComponents, Tradeoffs};
use crate::flex::twin::{GuardPlan, Twin, TwinRun, TwinSettings};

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

/// Which options an offer holds.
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
}

impl Default for OfferSettings {
    fn default() -> Self {
        Self {
            band_shares: [1.0, 0.75, 0.5],
            min_delivered_share: 0.8,
            offer_unguarded: true,
            preheat_hours: [1.0, 2.0],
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

/// One requested ISP of the day (1-based number) with its bounds (W, deviation from the
/// D-prognosis, positive = more consumption).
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
    /// Share of the comfort band the guard could use (`None`: the policy without the guard).
    pub band_share: Option<f64>,
    /// Hours the guard pre-heated before the first requested ISP (0: none).
    pub preheat_hours: f64,
    /// Deviation from the D-prognosis per requested ISP (kWh).
    pub deviation_kwh: Vec<f64>,
    /// Offered power per requested ISP: (ISP number, W).
    pub isps: Vec<(usize, i64)>,
    pub tradeoffs: Tradeoffs,
    pub price_sek: f64,
    pub price_components: PriceComponents,
    /// Energy and indoor temperature per ISP of the horizon, with the option and without requests.
    pub profile: OptionProfile,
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

/// Energy of the ISPs of the requested window (first to last requested ISP).
fn window_energy(isp_energy_kwh: &[f64], requested: &[RequestedIsp]) -> f64 {
    let first = requested.iter().map(|r| r.number).min().unwrap_or(1);
    let last = requested.iter().map(|r| r.number).max().unwrap_or(1);
    isp_energy_kwh[first - 1..last.min(isp_energy_kwh.len())]
        .iter()
        .sum()
}

/// Requested ISPs delivered inside their bounds, and the flexibility they deliver (kWh).
fn delivery(requested: &[RequestedIsp], deviation_kwh: &[f64], hours: f64) -> (usize, f64) {
    let tolerance = 1e-9;
    requested
        .iter()
        .zip(deviation_kwh)
        .filter(|(r, d)| {
            (r.min_power_w * hours / 1000.0 - tolerance
                ..=r.max_power_w * hours / 1000.0 + tolerance)
                .contains(*d)
        })
        .fold((0, 0.0), |(n, kwh), (_, d)| (n + 1, kwh + d.abs()))
}

/// The requested range of each requested ISP as absolute energy (kWh) around the forecast.
fn energy_bounds(
    requested: &[RequestedIsp],
    forecast_kwh: &[f64],
    hours: f64,
) -> Vec<CongestedPtu> {
    requested
        .iter()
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
/// plus the household's compensation when positive, so an option that delivers is never free.
pub fn price(tradeoffs: &Tradeoffs, pricing: &Pricing) -> (f64, PriceComponents) {
    let components = PriceComponents {
        margin_sek: pricing.margin_sek_per_kwh * tradeoffs.delivered_kwh,
        household_cost_sek: tradeoffs.delta_cost_sek,
        comfort_sek: pricing.discomfort_sek_per_kh * tradeoffs.delta_discomfort_kh,
        co2_sek: pricing.co2_sek_per_kg * tradeoffs.delta_co2_kg,
    };
    let compensation = components.household_cost_sek + components.comfort_sek + components.co2_sek;
    let total = components.margin_sek + compensation.max(0.0);
    ((total * 10_000.0).round() / 10_000.0, components)
}

/// An option from a run of the twin, against the D-prognosis (`forecast_kwh` per ISP of the
/// horizon) and the policy's run without requests.
fn option_of(
    twin: &Twin<'_>,
    run: &TwinRun,
    baseline: &TwinRun,
    forecast_kwh: &[f64],
    requested: &[RequestedIsp],
    guard: OptionGuard,
    rules: &OptionRules,
) -> ComputedOption {
    let day = twin.day;
    let hours = day.isp_s as f64 / 3600.0;
    let deviation_kwh: Vec<f64> = requested
        .iter()
        .map(|r| run.isp_energy_kwh[r.number - 1] - forecast_kwh[r.number - 1])
        .collect();
    let (delivered, delivered_kwh) = delivery(requested, &deviation_kwh, hours);
    let (a, b) = (&run.kpis, &baseline.kpis);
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
        delta_cost_sek: a.total_cost_sek - b.total_cost_sek,
        delta_co2_kg: a.co2_kg - b.co2_kg,
        requested_isps: requested.len(),
        delivered_isps: delivered,
        delivered_share: share(delivered, requested.len()),
        horizon_hours: (run.horizon.end_s - day.start_s) as f64 / 3600.0,
        window_energy_kwh: window_energy(&run.isp_energy_kwh, requested),
        prognosis_window_energy_kwh: window_energy(forecast_kwh, requested),
        delivered_kwh,
        guard_interventions: run.guard_interventions,
    };
    let (price_sek, price_components) = price(&tradeoffs, &rules.pricing);
    ComputedOption {
        policy: twin.controller.clone(),
        band_share: guard.band_share,
        preheat_hours: guard.preheat_hours,
        isps: power_of(requested, &deviation_kwh, hours),
        deviation_kwh,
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
    }
}

fn share(part: usize, whole: usize) -> f64 {
    if whole == 0 {
        0.0
    } else {
        part as f64 / whole as f64
    }
}

fn power_of(requested: &[RequestedIsp], deviation_kwh: &[f64], hours: f64) -> Vec<(usize, i64)> {
    requested
        .iter()
        .zip(deviation_kwh)
        .map(|(r, d)| (r.number, (d * 1000.0 / hours).round() as i64))
        .collect()
}

/// How the delivery guard runs one option.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OptionGuard {
    /// Share of the comfort band it may use; `None`: no guard.
    band_share: Option<f64>,
    /// Hours of pre-heating before the first requested ISP (0: none).
    preheat_hours: f64,
}

impl OfferSettings {
    /// The settings for one FlexRequest (all its buildings' shares): pre-heating only when its
    /// first requested ISP asks to consume less.
    pub fn for_request(&self, requested: &[RequestedIsp]) -> Self {
        let first_asks_less = requested
            .iter()
            .min_by_key(|r| r.number)
            .is_some_and(|r| r.max_power_w < 0.0);
        Self {
            preheat_hours: if first_asks_less {
                self.preheat_hours
            } else {
                [0.0; 2]
            },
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

/// Every candidate option of the twin's policy for `requested` against `prognosis_kwh` (energy
/// per ISP of the day; the policy's own run fills the rebound window): one per share of the
/// comfort band, one per pre-heating time, then the policy without the guard
/// ([`option_guards`]). Not yet filtered by what they deliver.
pub fn compute_options(
    twin: &Twin<'_>,
    requested: &[RequestedIsp],
    prognosis_kwh: &[f64],
    rules: &OptionRules,
) -> anyhow::Result<Vec<ComputedOption>> {
    let day = twin.day;
    let end = horizon_end(&day, requested, &rules.twin);
    let baseline = twin.baseline(end)?;
    let mut forecast = baseline.isp_energy_kwh.clone();
    forecast[..prognosis_kwh.len()].copy_from_slice(prognosis_kwh);
    let hours = day.isp_s as f64 / 3600.0;
    // The policy sees the request as it was made; the guard holds the same range.
    let congested = energy_bounds(requested, &forecast, hours);
    let guards = option_guards(&rules.offers);
    let plans: Vec<Option<GuardPlan>> = guards
        .iter()
        .map(|g| {
            g.band_share.map(|share| GuardPlan {
                settings: GuardSettings {
                    preheat_s: g.preheat_hours * 3600.0,
                    ..guard_for_share(&rules.guard, share)
                },
                targets: congested.clone(),
            })
        })
        .collect();
    let runs = twin.option_runs(end, &congested, &forecast, &plans)?;
    Ok(guards
        .into_iter()
        .zip(runs)
        .map(|(guard, run)| option_of(twin, &run, &baseline, &forecast, requested, guard, rules))
        .collect())
}

/// The options worth offering: those delivering at least the configured share of the requested
/// ISPs, without repeats (two guards that answered with the same powers: the cheaper stays), or
/// why there are none.
/// `option_of` finds the computed option in a candidate.
pub fn qualifying<T>(
    candidates: Vec<T>,
    option_of: impl Fn(&T) -> &ComputedOption,
    settings: &OfferSettings,
) -> Result<Vec<T>, String> {
    let best = candidates
        .iter()
        .map(&option_of)
        .max_by(|a, b| {
            a.tradeoffs
                .delivered_share
                .total_cmp(&b.tradeoffs.delivered_share)
        })
        .map(|o| (o.tradeoffs.delivered_isps, o.tradeoffs.requested_isps));
    let mut kept: Vec<T> = Vec::new();
    for candidate in candidates {
        let option = option_of(&candidate);
        if option.tradeoffs.delivered_share + 1e-9 < settings.min_delivered_share {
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
/// the minimum); delivery is judged again on the sum against the whole request.
pub fn aggregate(
    parts: &[&ComputedOption],
    requested: &[RequestedIsp],
    hours: f64,
    pricing: &Pricing,
) -> ComputedOption {
    let first = parts[0];
    let n = parts.len() as f64;
    let deviation_kwh: Vec<f64> = (0..requested.len())
        .map(|i| parts.iter().map(|p| p.deviation_kwh[i]).sum())
        .collect();
    let (delivered, delivered_kwh) = delivery(requested, &deviation_kwh, hours);
    let sum = |f: fn(&Tradeoffs) -> f64| parts.iter().map(|p| f(&p.tradeoffs)).sum::<f64>();
    let min = |f: fn(&Tradeoffs) -> f64| {
        parts
            .iter()
            .map(|p| f(&p.tradeoffs))
            .fold(f64::INFINITY, f64::min)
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
        horizon_hours: first.tradeoffs.horizon_hours,
        window_energy_kwh: sum(|t| t.window_energy_kwh),
        prognosis_window_energy_kwh: sum(|t| t.prognosis_window_energy_kwh),
        delivered_kwh,
        guard_interventions: parts.iter().map(|p| p.tradeoffs.guard_interventions).sum(),
    };
    let (price_sek, price_components) = price(&tradeoffs, pricing);
    ComputedOption {
        policy: first.policy.clone(),
        band_share: first.band_share,
        preheat_hours: first.preheat_hours,
        isps: power_of(requested, &deviation_kwh, hours),
        deviation_kwh,
        tradeoffs,
        price_sek,
        price_components,
        profile: aggregate_profiles(parts),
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
    let run = twin.baseline(twin.day.end_s.min(heatflex_house::calendar::SECONDS))?;
    let hours = twin.day.isp_s as f64 / 3600.0;
    let isps = (averaging_s / twin.day.isp_s).max(1) as usize;
    Ok(expected_demand(&run.isp_energy_kwh, isps)
        .iter()
        .map(|e| (e * 1000.0 / hours).round() as i64)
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

    #[test]
    fn options_that_deliver_too_little_are_dropped_with_a_reason() {
        let option = |delivered: usize| ComputedOption {
            policy: "p".into(),
            band_share: Some(1.0),
            preheat_hours: 0.0,
            deviation_kwh: vec![],
            isps: vec![(1, delivered as i64)],
            tradeoffs: Tradeoffs {
                requested_isps: 10,
                delivered_isps: delivered,
                delivered_share: delivered as f64 / 10.0,
                ..Tradeoffs::default()
            },
            price_sek: 0.0,
            price_components: PriceComponents::default(),
            profile: OptionProfile::default(),
        };
        let settings = OfferSettings::default();
        let kept = qualifying(vec![option(8), option(7), option(8)], |o| o, &settings).unwrap();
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
        )
        .unwrap();
        let prices: Vec<f64> = kept.iter().map(|o| o.price_sek).collect();
        assert_eq!(
            prices,
            [1.5, 1.0],
            "the cheaper of the same powers, in its place"
        );
        let none = qualifying(vec![option(7)], |o| o, &settings).unwrap_err();
        assert!(
            none.contains("80 %") && none.contains("delivers 7"),
            "{none}"
        );
    }

    #[test]
    fn pre_heating_options_are_made_for_requests_to_consume_less_only() {
        let settings = OfferSettings::default();
        let up = RequestedIsp {
            min_power_w: 500.0,
            max_power_w: 3000.0,
            ..down(70)
        };
        let preheats = |requested: &[RequestedIsp]| -> Vec<f64> {
            option_guards(&settings.for_request(requested))
                .iter()
                .map(|g| g.preheat_hours)
                .filter(|h| *h > 0.0)
                .collect()
        };
        assert_eq!(preheats(&[down(70), down(71)]), [1.0, 2.0]);
        assert!(preheats(&[up]).is_empty());
        // The first requested ISP decides.
        assert!(preheats(&[down(72), up]).is_empty());
        let guards = option_guards(&settings.for_request(&[down(70)]));
        assert_eq!(
            guards.len(),
            6,
            "three band shares, two pre-heatings, no guard"
        );
        assert_eq!(guards.last().unwrap().band_share, None);
    }

    /// 9 January 2024, the `comfort` policy, 17:00–21:00 down by 0.5–3 kW: held off from 21 °C the
    /// house reaches the band's lower edge before the window ends; pre-heated for an hour (the
    /// tank charged, the house a little warmer) it holds through, and the energy it took shows
    /// before the window.
    #[test]
    fn pre_heating_lets_a_long_hold_deliver_and_costs_energy_before_it() {
        use crate::controllers::Controllers;
        use crate::domain::time::parse_time_zone;
        use crate::flex::twin::TwinInputs;
        use heatflex_house::{Dataset, HouseParams};

        let tz = parse_time_zone("Europe/Stockholm").unwrap();
        let data = Dataset::embedded().unwrap();
        let controllers = Controllers::discover(None).unwrap();
        let rules = OptionRules {
            twin: TwinSettings::default(),
            offers: OfferSettings::default(),
            pricing: Pricing::default(),
            guard: GuardSettings::default(),
        };
        let day = IspDay::new("2024-01-09".parse().unwrap(), tz, 900).unwrap();
        let inputs = TwinInputs {
            data: &data,
            signals: &data.signals,
            controllers: &controllers,
            measurement: None,
        };
        let twin =
            Twin::warm_up(inputs, HouseParams::default(), "comfort", day, &rules.twin).unwrap();
        let prognosis_kwh: Vec<f64> = prognosis(&twin, 7200)
            .unwrap()
            .iter()
            .map(|w| *w as f64 / 4000.0)
            .collect();
        let requested: Vec<RequestedIsp> = (69..85).map(down).collect();
        let rules = OptionRules {
            offers: rules.offers.for_request(&requested),
            ..rules
        };
        let options = compute_options(&twin, &requested, &prognosis_kwh, &rules).unwrap();
        let find = |preheat: f64| {
            options
                .iter()
                .find(|o| o.band_share == Some(1.0) && o.preheat_hours == preheat)
                .unwrap()
        };
        let (held, preheated) = (find(0.0), find(1.0));
        let (a, b) = (&held.tradeoffs, &preheated.tradeoffs);
        assert!(
            b.delivered_isps > a.delivered_isps && b.delivered_isps == requested.len(),
            "{} and {} of {} delivered",
            a.delivered_isps,
            b.delivered_isps,
            requested.len()
        );
        assert!(
            b.min_indoor_c > a.min_indoor_c,
            "{} vs {}",
            b.min_indoor_c,
            a.min_indoor_c
        );
        // The hour before the window (ISPs 65..68): more energy than the run without requests.
        let before = |p: &OptionProfile| p.energy_kwh[64..68].iter().sum::<f64>();
        let (with, without) = (before(&preheated.profile), before(&held.profile));
        assert!(with > without + 0.5, "{with} kWh against {without} kWh");
    }
}
