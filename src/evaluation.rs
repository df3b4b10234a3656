//! Season evaluations (SPEC §5): per controller the season KPIs without requests and, for
//! flexibility policies, with the study's (or a described) congestion schedule against their own
//! D-prognosis; per day the flexibility provided and the matching KPI changes; and a least-squares
//! line per KPI (its slope = the KPI's sensitivity per kWh/day of flexibility).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use chrono::NaiveDate;
use heatflex_env::flex::{CongestedPtu, PtuOutcome};
use heatflex_env::{
    CongestionSchedule, DeliveryGuard, GuardSettings, Kpis, Period, RunOptions, RunOutcome,
    ScheduleSpec, TraceRow, run,
};
use heatflex_house::{Dataset, HouseParams, NativePlant};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

use crate::controllers::Controllers;

/// A daily congestion window: every day from `start_hour` to `end_hour` (local calendar hours),
/// demand allowed in `min_kwh_per_h..max_kwh_per_h`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DailyWindow {
    pub start_hour: u32,
    pub end_hour: u32,
    pub min_kwh_per_h: f64,
    pub max_kwh_per_h: f64,
}

impl DailyWindow {
    /// The study's: 15:00–22:00, 0–500 Wh per hour.
    pub const STUDY: DailyWindow = DailyWindow {
        start_hour: 15,
        end_hour: 22,
        min_kwh_per_h: 0.0,
        max_kwh_per_h: 0.5,
    };

    /// The schedule over a period of whole days (hourly PTUs).
    pub fn schedule(&self, period: Period) -> CongestionSchedule {
        let mut s = CongestionSchedule::none(period.start_s, period.end_s, 3600);
        s.congested = (0..s.ptus)
            .filter(|i| (self.start_hour as usize..self.end_hour as usize).contains(&(i % 24)))
            .map(|index| CongestedPtu {
                index,
                min_energy_kwh: self.min_kwh_per_h,
                max_energy_kwh: self.max_kwh_per_h,
            })
            .collect();
        s
    }
}

/// What to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationSpec {
    pub policies: Vec<String>,
    pub start: NaiveDate,
    pub end: NaiveDate,
    pub window: DailyWindow,
    /// The building's house. Stored with the job: the worker that runs it (perhaps on another
    /// replica, after a takeover) evaluates the house the request named, not the default one.
    #[serde(default)]
    pub params: HouseParams,
}

/// One day of a flexibility policy's season.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FlexDay {
    pub date: NaiveDate,
    /// Σ (D-prognosis − actual) over the day's requested PTUs (kWh; positive = less consumption).
    pub flexibility_kwh: f64,
    /// Σ |D-prognosis − actual| over the requested PTUs answered inside the bounds (kWh).
    pub activated_kwh: f64,
    /// With requests minus without: mean indoor temperature (K), cost (SEK), CO₂ (kg), energy (kWh).
    pub delta_indoor_k: f64,
    pub delta_cost_sek: f64,
    pub delta_co2_kg: f64,
    pub delta_energy_kwh: f64,
}

/// A least-squares line `y = intercept + slope · x`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Regression {
    pub slope: f64,
    pub intercept: f64,
    pub r_squared: f64,
    pub n: usize,
}

/// Ordinary least squares of `y` on `x`; `None` with fewer than two points or no spread in `x`.
pub fn regression(x: &[f64], y: &[f64]) -> Option<Regression> {
    let n = x.len().min(y.len());
    if n < 2 {
        return None;
    }
    let (mx, my) = (
        x[..n].iter().sum::<f64>() / n as f64,
        y[..n].iter().sum::<f64>() / n as f64,
    );
    let sxx: f64 = x[..n].iter().map(|v| (v - mx).powi(2)).sum();
    if sxx <= f64::EPSILON {
        return None;
    }
    let sxy: f64 = x[..n]
        .iter()
        .zip(&y[..n])
        .map(|(a, b)| (a - mx) * (b - my))
        .sum();
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let ss_tot: f64 = y[..n].iter().map(|v| (v - my).powi(2)).sum();
    let ss_res: f64 = x[..n]
        .iter()
        .zip(&y[..n])
        .map(|(a, b)| (b - intercept - slope * a).powi(2))
        .sum();
    Some(Regression {
        slope,
        intercept,
        r_squared: if ss_tot > 0.0 {
            1.0 - ss_res / ss_tot
        } else {
            1.0
        },
        n,
    })
}

/// One controller's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyResult {
    pub policy: String,
    pub flexibility: bool,
    pub kpis: Kpis,
    /// Flexibility policies: the season answering the requests.
    pub kpis_with_requests: Option<Kpis>,
    pub days: Vec<FlexDay>,
    /// KPI change per kWh/day of flexibility: `indoor_k`, `cost_sek`, `co2_kg`, `energy_kwh`.
    pub regressions: BTreeMap<String, Regression>,
    /// Indoor temperature every control step without requests (for the distribution plot).
    #[serde(skip)]
    pub indoor_c: Vec<f64>,
    /// Traces of both runs (for the day plot).
    #[serde(skip)]
    pub baseline_trace: Vec<TraceRow>,
    #[serde(skip)]
    pub request_trace: Vec<TraceRow>,
    #[serde(skip)]
    pub forecast_kwh: Vec<f64>,
    #[serde(skip)]
    pub outcomes: Vec<PtuOutcome>,
}

/// Results of an evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationResults {
    pub spec: EvaluationSpec,
    pub policies: Vec<PolicyResult>,
}

/// What a season run answers: a congestion schedule against a D-prognosis, inside the delivery
/// guard when `guard` is given.
pub(crate) struct Requests {
    pub schedule: ScheduleSpec,
    pub forecast: Option<heatflex_env::Forecast>,
    pub guard: Option<GuardSettings>,
}

impl Requests {
    pub(crate) fn none() -> Self {
        Self {
            schedule: ScheduleSpec::None,
            forecast: None,
            guard: None,
        }
    }
}

/// One season run of `policy` from the initial state; with a guard, inside the delivery guard
/// holding the schedule's congested PTUs (returns the control steps it changed).
pub(crate) fn season(
    data: &Dataset,
    controllers: &Controllers,
    spec: &EvaluationSpec,
    period: Period,
    policy: &str,
    requests: Requests,
) -> anyhow::Result<(RunOutcome, usize)> {
    let Requests {
        schedule,
        forecast,
        guard,
    } = requests;
    let mut plant = NativePlant::new(
        spec.params,
        Arc::clone(&data.weather),
        period.start_s as f64,
    )?;
    let targets = match &schedule {
        ScheduleSpec::Fixed(s) => Some(s.clone()),
        _ => None,
    };
    // A controller that plans (the MPC) knows the requests from the start, as the service's does.
    let setting = crate::controllers::RunSetting {
        params: &spec.params,
        weather: &data.weather,
        signals: &data.signals,
        period,
        requests: targets.as_ref(),
    };
    let mut controller = controllers.build_for_run(policy, setting)?;
    let options = RunOptions {
        mode: controllers.mode_of(policy),
        schedule,
        forecast,
        keep_trace: true,
    };
    let simulate = |c: &mut dyn heatflex_env::Controller| {
        run(&mut plant, c, &data.signals, &spec.params, period, options)
    };
    Ok(match (guard, targets) {
        (Some(settings), Some(targets)) => {
            let mut guarded =
                DeliveryGuard::new(controller.as_mut(), spec.params, settings, targets);
            let outcome = simulate(&mut guarded)?;
            (outcome, guarded.interventions())
        }
        _ => (simulate(controller.as_mut())?, 0),
    })
}

/// Per-day sums of a trace (control steps of 300 s): (mean indoor, cost, CO₂, energy).
fn daily(trace: &[TraceRow], period: Period) -> Vec<(f64, f64, f64, f64)> {
    let days = ((period.end_s - period.start_s) / 86_400) as usize;
    let mut out = vec![(0.0, 0.0, 0.0, 0.0); days];
    let per_day = 288.0;
    for r in trace {
        let d = ((r.time_s as i64 - period.start_s) / 86_400) as usize;
        if let Some(o) = out.get_mut(d) {
            let kwh = r.hp_electric_w * 300.0 / 3.6e6;
            o.0 += r.indoor_c / per_day;
            o.1 += kwh * r.price_sek_per_kwh;
            o.2 += kwh * r.co2_g_per_kwh / 1000.0;
            o.3 += kwh;
        }
    }
    out
}

// The season loop (each controller without, then with requests) and the assembly of its results;
// the closures share the progress and cancel state, so it stays one function.
/// Runs an evaluation; `progress` gets the fraction done after each run (and may stop it by
/// returning false).
pub fn evaluate(
    data: &Dataset,
    controllers: &Controllers,
    spec: &EvaluationSpec,
    mut progress: impl FnMut(f64) -> bool,
) -> anyhow::Result<EvaluationResults> {
    let period = heatflex_env::Period::from_dates(spec.start, spec.end)?;
    let flex_of = |p: &str| {
        controllers
            .manifest()
            .and_then(|m| m.entry(p))
            .is_some_and(|e| e.flexibility)
    };
    let total: usize = spec
        .policies
        .iter()
        .map(|p| if flex_of(p) { 2 } else { 1 })
        .sum();
    let mut done = 0usize;
    let mut step = |done: &mut usize| -> anyhow::Result<()> {
        *done += 1;
        if progress(*done as f64 / total as f64) {
            Ok(())
        } else {
            anyhow::bail!("cancelled")
        }
    };
    let mut results = Vec::new();
    for policy in &spec.policies {
        let (baseline, _) = season(data, controllers, spec, period, policy, Requests::none())?;
        step(&mut done)?;
        let flexibility = flex_of(policy);
        let mut result = PolicyResult {
            policy: policy.clone(),
            flexibility,
            kpis: baseline.kpis,
            kpis_with_requests: None,
            days: Vec::new(),
            regressions: BTreeMap::new(),
            indoor_c: baseline.trace.iter().map(|r| r.indoor_c).collect(),
            baseline_trace: Vec::new(),
            request_trace: Vec::new(),
            forecast_kwh: baseline.realised.energy_kwh.clone(),
            outcomes: Vec::new(),
        };
        if flexibility {
            let schedule = spec.window.schedule(period);
            let (answered, _) = season(
                data,
                controllers,
                spec,
                period,
                policy,
                Requests {
                    schedule: ScheduleSpec::Fixed(schedule),
                    forecast: Some(baseline.realised.clone()),
                    guard: None,
                },
            )?;
            step(&mut done)?;
            let (with, without) = (
                daily(&answered.trace, period),
                daily(&baseline.trace, period),
            );
            let days = with.len();
            let mut flex_per_day = vec![0.0; days];
            let mut activated_per_day = vec![0.0; days];
            for o in &answered.ptu_outcomes {
                let d = o.index / 24;
                if d < days {
                    flex_per_day[d] += o.deviation_kwh;
                    if o.inside {
                        activated_per_day[d] += o.deviation_kwh.abs();
                    }
                }
            }
            result.days = (0..days)
                .map(|d| FlexDay {
                    date: spec.start + chrono::Duration::days(d as i64),
                    flexibility_kwh: flex_per_day[d],
                    activated_kwh: activated_per_day[d],
                    delta_indoor_k: with[d].0 - without[d].0,
                    delta_cost_sek: with[d].1 - without[d].1,
                    delta_co2_kg: with[d].2 - without[d].2,
                    delta_energy_kwh: with[d].3 - without[d].3,
                })
                .collect();
            let x: Vec<f64> = result.days.iter().map(|d| d.flexibility_kwh).collect();
            let series: [DaySeries; 4] = [
                ("indoor_k", |d| d.delta_indoor_k),
                ("cost_sek", |d| d.delta_cost_sek),
                ("co2_kg", |d| d.delta_co2_kg),
                ("energy_kwh", |d| d.delta_energy_kwh),
            ];
            for (name, get) in series {
                let y: Vec<f64> = result.days.iter().map(get).collect();
                if let Some(r) = regression(&x, &y) {
                    result.regressions.insert(name.into(), r);
                }
            }
            result.kpis_with_requests = Some(answered.kpis);
            result.outcomes = answered.ptu_outcomes;
            result.request_trace = answered.trace;
        }
        result.baseline_trace = baseline.trace;
        results.push(result);
    }
    Ok(EvaluationResults {
        spec: spec.clone(),
        policies: results,
    })
}

/// A KPI row: name, unit and how to read it.
pub type KpiRow = (&'static str, &'static str, fn(&Kpis) -> f64);
/// A daily series: name and how to read it from a day.
type DaySeries = (&'static str, fn(&FlexDay) -> f64);

/// The KPI rows of the study's table.
pub const KPI_ROWS: [KpiRow; 13] = [
    ("avg_setpoint_deviation_k", "K", |k| {
        k.avg_setpoint_deviation_k
    }),
    ("avg_abs_setpoint_deviation_k", "K", |k| {
        k.avg_abs_setpoint_deviation_k
    }),
    ("central_range_90_k", "K", |k| k.central_range_90_k),
    ("total_cost_sek", "SEK", |k| k.total_cost_sek),
    ("effective_rate_sek_per_kwh", "SEK/kWh", |k| {
        k.effective_rate_sek_per_kwh
    }),
    ("total_electricity_kwh", "kWh", |k| k.total_electricity_kwh),
    ("co2_kg", "kg", |k| k.co2_kg),
    ("effective_co2_g_per_kwh", "g/kWh", |k| {
        k.effective_co2_g_per_kwh
    }),
    ("tdis_tot_kh", "K·h", |k| k.tdis_tot_kh),
    ("ener_tot_kwh_per_m2", "kWh/m²", |k| k.ener_tot_kwh_per_m2),
    ("cost_tot_sek_per_m2", "SEK/m²", |k| k.cost_tot_sek_per_m2),
    ("emis_tot_kg_per_m2", "kg/m²", |k| k.emis_tot_kg_per_m2),
    ("pele_tot_kw", "kW", |k| k.pele_tot_kw),
];

impl EvaluationResults {
    /// The KPI table as CSV: one row per KPI, one column per controller (and per flexibility
    /// policy a column with requests).
    pub fn kpi_csv(&self) -> String {
        let mut header = vec!["kpi".to_owned(), "unit".to_owned()];
        for p in &self.policies {
            header.push(p.policy.clone());
            if p.kpis_with_requests.is_some() {
                header.push(format!("{} (requests)", p.policy));
            }
        }
        let mut out = header.join(",") + "\n";
        let flex_rows: [KpiRow; 2] = [
            ("flex_response_rate", "1", |k| {
                k.flex_response_rate.unwrap_or(f64::NAN)
            }),
            ("flex_activated_kwh", "kWh", |k| {
                k.flex_activated_kwh.unwrap_or(f64::NAN)
            }),
        ];
        for (name, unit, get) in KPI_ROWS.iter().chain(flex_rows.iter()) {
            let mut row = vec![name.to_string(), unit.to_string()];
            for p in &self.policies {
                row.push(format!("{:.6}", get(&p.kpis)));
                if let Some(k) = &p.kpis_with_requests {
                    row.push(format!("{:.6}", get(k)));
                }
            }
            out.push_str(&(row.join(",") + "\n"));
        }
        out.replace("NaN", "")
    }

    /// Per-day flexibility of every flexibility policy as CSV.
    pub fn days_csv(&self) -> String {
        let mut out = String::from(
            "policy,date,flexibility_kwh,activated_kwh,delta_indoor_k,delta_cost_sek,delta_co2_kg,delta_energy_kwh\n",
        );
        for p in &self.policies {
            for d in &p.days {
                let _ = writeln!(
                    out,
                    "{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
                    p.policy,
                    d.date,
                    d.flexibility_kwh,
                    d.activated_kwh,
                    d.delta_indoor_k,
                    d.delta_cost_sek,
                    d.delta_co2_kg,
                    d.delta_energy_kwh
                );
            }
        }
        out
    }

    /// The report: the KPI table in the study's layout, and the regression lines.
    pub fn markdown(&self, command: &str) -> String {
        let mut s = format!(
            "# Season evaluation {} .. {}\n\nGenerated by `{command}`. Native plant; flexibility policies answer a daily \
             {:02}:00–{:02}:00 window allowing {}–{} kWh per hour, against their own D-prognosis (their run without requests).\n\n",
            self.spec.start,
            self.spec.end,
            self.spec.window.start_hour,
            self.spec.window.end_hour,
            self.spec.window.min_kwh_per_h,
            self.spec.window.max_kwh_per_h
        );
        let mut cols = Vec::new();
        for p in &self.policies {
            cols.push((format!("`{}`", p.policy), p.kpis));
            if let Some(k) = p.kpis_with_requests {
                cols.push((format!("`{}` + requests", p.policy), k));
            }
        }
        let _ = writeln!(
            s,
            "| KPI | unit | {} |",
            cols.iter()
                .map(|c| c.0.as_str())
                .collect::<Vec<_>>()
                .join(" | ")
        );
        let _ = writeln!(s, "| --- | --- |{}", " ---: |".repeat(cols.len()));
        for (name, unit, get) in KPI_ROWS {
            let _ = writeln!(
                s,
                "| {name} | {unit} | {} |",
                cols.iter()
                    .map(|c| format!("{:.3}", get(&c.1)))
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
        }
        let flex: Vec<&PolicyResult> = self.policies.iter().filter(|p| p.flexibility).collect();
        if !flex.is_empty() {
            s.push_str("\n## Flexibility and its cost per kWh/day\n\n");
            s.push_str("| policy | response rate | activated kWh | indoor K per kWh/day | cost SEK per kWh/day | CO₂ kg per kWh/day | energy kWh per kWh/day |\n");
            s.push_str("| --- | ---: | ---: | ---: | ---: | ---: | ---: |\n");
            for p in flex {
                let k = p.kpis_with_requests.unwrap_or_default();
                let slope = |n: &str| {
                    p.regressions
                        .get(n)
                        .map(|r| format!("{:.4} (R² {:.2}, n {})", r.slope, r.r_squared, r.n))
                        .unwrap_or_else(|| "–".into())
                };
                let _ = writeln!(
                    s,
                    "| `{}` | {:.1} % | {:.1} | {} | {} | {} | {} |",
                    p.policy,
                    k.flex_response_rate.unwrap_or(0.0) * 100.0,
                    k.flex_activated_kwh.unwrap_or(0.0),
                    slope("indoor_k"),
                    slope("cost_sek"),
                    slope("co2_kg"),
                    slope("energy_kwh")
                );
            }
            s.push_str("\nFlexibility per day = Σ (D-prognosis − actual) over the requested hours (kWh, positive = less consumption); each slope is the change of the daily KPI (with requests − without) per kWh/day of it.\n");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regression_recovers_a_known_line() {
        let x: Vec<f64> = (0..50).map(|i| i as f64 * 0.2).collect();
        let y: Vec<f64> = x.iter().map(|v| 1.5 - 0.75 * v).collect();
        let r = regression(&x, &y).unwrap();
        assert!((r.slope + 0.75).abs() < 1e-12 && (r.intercept - 1.5).abs() < 1e-12);
        assert!((r.r_squared - 1.0).abs() < 1e-12 && r.n == 50);
        // With noise of known size the slope stays close and R² drops below 1.
        let noisy: Vec<f64> = y
            .iter()
            .enumerate()
            .map(|(i, v)| v + if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let r = regression(&x, &noisy).unwrap();
        assert!((r.slope + 0.75).abs() < 0.01 && r.r_squared < 1.0 && r.r_squared > 0.95);
        assert!(regression(&[1.0], &[2.0]).is_none());
        assert!(regression(&[1.0, 1.0], &[2.0, 3.0]).is_none());
    }

    #[test]
    fn study_window_matches_the_study_schedule() {
        let period =
            Period::from_dates("2024-01-01".parse().unwrap(), "2024-01-08".parse().unwrap())
                .unwrap();
        assert_eq!(
            DailyWindow::STUDY.schedule(period),
            CongestionSchedule::study(period.start_s, period.end_s)
        );
    }
}
