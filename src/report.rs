//! `heatflex report policies`: every shipped policy against the RBC over a season, as the
//! markdown of `docs/policies.md` (generated, never typed), with the study's expectations checked.

use std::fmt::Write as _;

use chrono::NaiveDate;
use heatflex_env::Kpis;
use heatflex_house::{Dataset, HouseParams};

use crate::controllers::Controllers;
use crate::simulate::{FlexSchedule, PlantSpec, SimulationRequest, simulate};

/// One column of the report.
#[derive(Debug, Clone)]
pub struct Column {
    pub name: String,
    pub stage: u8,
    pub mode: String,
    /// KPIs without requests.
    pub kpis: Kpis,
    /// Stage 3: KPIs of the run answering the study's requests.
    pub with_requests: Option<Kpis>,
    /// How the heat pump ran without requests: what its seasonal COP comes from.
    pub operation: Operation,
}

/// How a controller ran the heat pump over the season, from its control-step trace: the COP of
/// the plant depends on the tank temperature the compressor heats against and on its speed
/// (part load leaves the condenser water cooler), so these say where a COP difference comes from.
#[derive(Debug, Clone, Copy, Default)]
pub struct Operation {
    /// Time means (°C).
    pub tank_mean_c: f64,
    pub hp_set_mean_c: f64,
    /// The tank temperature weighted by the heat pump's electricity in each step (°C): what the
    /// compressor heated against when it used its energy.
    pub tank_while_heating_c: f64,
    /// The share of control steps in which the heat pump used electricity.
    pub running_share: f64,
    /// Its mean electric power over those steps (kW).
    pub running_power_kw: f64,
}

impl Operation {
    fn of(trace: &[heatflex_env::trace::TraceRow]) -> Self {
        let n = trace.len().max(1) as f64;
        let running: Vec<&heatflex_env::trace::TraceRow> =
            trace.iter().filter(|r| r.hp_electric_w > 0.0).collect();
        let electric: f64 = running.iter().map(|r| r.hp_electric_w).sum();
        Self {
            tank_mean_c: trace.iter().map(|r| r.tank_c).sum::<f64>() / n,
            hp_set_mean_c: trace.iter().map(|r| r.hp_set_c).sum::<f64>() / n,
            tank_while_heating_c: running
                .iter()
                .map(|r| r.tank_c * r.hp_electric_w)
                .sum::<f64>()
                / electric.max(f64::MIN_POSITIVE),
            running_share: running.len() as f64 / n,
            running_power_kw: electric / running.len().max(1) as f64 / 1000.0,
        }
    }
}

/// A policy's electricity and cost against the RBC's, split into parts that add up exactly.
/// Electricity is the heat pump's heat over the system COP (`E = Q_hp / COP`, the circulation
/// pump included in E), and the heat pump's heat is what the house took plus what the tank lost
/// or kept (`Q_hp = Q_house + L`); cost is electricity times the effective rate (`C = E · r`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapToRbc {
    pub electricity_kwh: f64,
    /// `(Q_house − Q_house,rbc) / COP_rbc`: the house kept warmer or cooler.
    pub from_house_heat_kwh: f64,
    /// `(L − L_rbc) / COP_rbc`: tank losses and the heat left in it at the end.
    pub from_tank_kwh: f64,
    /// `Q_hp · (1/COP − 1/COP_rbc)`: the same heat made at another COP.
    pub from_cop_kwh: f64,
    pub cost_sek: f64,
    /// `(E − E_rbc) · r_rbc`: the electricity difference at the RBC's effective rate.
    pub cost_from_electricity_sek: f64,
    /// `E · (r − r_rbc)`: when the electricity was used, against the price.
    pub cost_from_timing_sek: f64,
}

impl GapToRbc {
    pub fn new(k: &Kpis, rbc: &Kpis) -> Self {
        let tank_loss = |k: &Kpis| k.heat_pump_heat_kwh - k.heat_delivered_kwh;
        let electricity_kwh = k.total_electricity_kwh - rbc.total_electricity_kwh;
        Self {
            electricity_kwh,
            from_house_heat_kwh: (k.heat_delivered_kwh - rbc.heat_delivered_kwh) / rbc.seasonal_cop,
            from_tank_kwh: (tank_loss(k) - tank_loss(rbc)) / rbc.seasonal_cop,
            from_cop_kwh: k.heat_pump_heat_kwh * (1.0 / k.seasonal_cop - 1.0 / rbc.seasonal_cop),
            cost_sek: k.total_cost_sek - rbc.total_cost_sek,
            cost_from_electricity_sek: electricity_kwh * rbc.effective_rate_sek_per_kwh,
            cost_from_timing_sek: k.total_electricity_kwh
                * (k.effective_rate_sek_per_kwh - rbc.effective_rate_sek_per_kwh),
        }
    }
}

/// The study's RBC at one heating-curve offset.
#[derive(Debug, Clone)]
pub struct SweepRow {
    pub offset_steps: i32,
    pub kpis: Kpis,
}

/// The study's RBC (20/22 °C pump hysteresis) at every heating-curve offset −3..=+3 over
/// `start..end` on the default house: the study chose −1 as the offset with the smallest average
/// setpoint deviation that keeps energy use below that of higher offsets.
pub fn offset_sweep(
    data: &Dataset,
    start: NaiveDate,
    end: NaiveDate,
) -> anyhow::Result<Vec<SweepRow>> {
    let params = HouseParams::default();
    let period = heatflex_env::Period::from_dates(start, end)?;
    let study = heatflex_env::Rbc::default();
    (-3..=3)
        .map(|offset_steps| {
            let mut rbc = heatflex_env::Rbc::with_band(
                study.on_at_or_below_c,
                study.off_at_or_above_c,
                offset_steps,
            );
            let mut plant = heatflex_house::NativePlant::new(
                params,
                std::sync::Arc::clone(&data.weather),
                period.start_s as f64,
            )?;
            let out = heatflex_env::run(
                &mut plant,
                &mut rbc,
                &data.signals,
                &params,
                period,
                heatflex_env::RunOptions::default(),
            )?;
            Ok(SweepRow {
                offset_steps,
                kpis: out.kpis,
            })
        })
        .collect()
}

/// The sweep as a markdown table, with the study's reason for −1 checked.
fn sweep_section(sweep: &[SweepRow], checks: &mut Checks) -> String {
    let mut s = String::from(
        "\n## The RBC's heating-curve offset\n\n\
         The study's RBC (pump on at or below 20 °C, off at or above 22 °C) at every offset; one \
         step = 3 K of supply temperature. The study keeps −1.\n\n\
         | offset (steps) | average setpoint deviation (K) | mean absolute deviation (K) | 90 % range (K) \
         | mean indoor (°C) | discomfort (K·h) | electricity (kWh) | cost (SEK) | seasonal COP |\n\
         | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    for r in sweep {
        let k = &r.kpis;
        let _ = writeln!(
            s,
            "| {:+} | {:+.3} | {:.3} | {:.3} | {:.2} | {:.1} | {:.1} | {:.1} | {:.2} |",
            r.offset_steps,
            k.avg_setpoint_deviation_k,
            k.avg_abs_setpoint_deviation_k,
            k.central_range_90_k,
            k.indoor_mean_c,
            k.tdis_tot_kh,
            k.total_electricity_kwh,
            k.total_cost_sek,
            k.seasonal_cop
        );
    }
    let best_by = |get: fn(&Kpis) -> f64| {
        sweep
            .iter()
            .min_by(|a, b| get(&a.kpis).total_cmp(&get(&b.kpis)))
            .map(|r| r.offset_steps)
    };
    let signed = best_by(|k| k.avg_setpoint_deviation_k.abs());
    let absolute = best_by(|k| k.avg_abs_setpoint_deviation_k);
    let _ = writeln!(
        s,
        "
Smallest magnitude of the average (signed) setpoint deviation: offset {}; smallest mean absolute deviation: offset {}.",
        signed.map_or("–".into(), |o| format!("{o:+}")),
        absolute.map_or("–".into(), |o| format!("{o:+}")),
    );
    if let Some(minus_one) = sweep.iter().find(|r| r.offset_steps == -1) {
        let higher_use_more = sweep
            .iter()
            .filter(|r| r.offset_steps > -1)
            .all(|r| r.kpis.total_electricity_kwh > minus_one.kpis.total_electricity_kwh);
        checks.check(
            signed == Some(-1) && higher_use_more,
            format!(
                "Offset −1 has the smallest average setpoint deviation among −3..+3 (here: offset {}) and uses less electricity than every higher offset ({:.1} kWh at −1; higher offsets use more: {higher_use_more})",
                signed.map_or("–".into(), |o| format!("{o:+}")),
                minus_one.kpis.total_electricity_kwh
            ),
        );
    }
    s
}

/// Simulates the RBC and every shipped policy over `start..end`.
pub fn columns(
    data: &Dataset,
    controllers: &Controllers,
    start: NaiveDate,
    end: NaiveDate,
) -> anyhow::Result<Vec<Column>> {
    let entries: Vec<(String, u8, String, bool)> =
        std::iter::once(("rbc".into(), 0, "rbc".into(), false))
            .chain(controllers.manifest().into_iter().flat_map(|m| {
                m.policies
                    .iter()
                    .map(|p| (p.name.clone(), p.stage, p.mode.clone(), p.flexibility))
            }))
            .collect();
    entries
        .into_iter()
        .map(|(name, stage, mode, flexibility)| {
            column(
                data,
                controllers,
                (name, stage, mode, flexibility),
                start,
                end,
            )
        })
        .collect()
}

/// The MPCs and the perfect-foresight optima over `start..end` (minutes each for a season).
pub fn optimum_columns(
    data: &Dataset,
    controllers: &Controllers,
    start: NaiveDate,
    end: NaiveDate,
) -> anyhow::Result<Vec<Column>> {
    ["mpc", "mpc-energy"]
        .iter()
        .chain(&heatflex_env::Objective::NAMES)
        .map(|name| {
            let entry = ((*name).to_owned(), 0, "reference".to_owned(), false);
            column(data, controllers, entry, start, end)
        })
        .collect()
}

/// One controller's column: its run without requests with its trace, and a flexibility
/// policy's run answering the study's requests.
fn column(
    data: &Dataset,
    controllers: &Controllers,
    (name, stage, mode, flexibility): (String, u8, String, bool),
    start: NaiveDate,
    end: NaiveDate,
) -> anyhow::Result<Column> {
    let request = |flex_schedule| SimulationRequest {
        controller: name.clone(),
        plant: PlantSpec::Native,
        flex_schedule,
        start,
        end,
        params: HouseParams::default(),
        keep_trace: flex_schedule == FlexSchedule::None,
    };
    // The run without requests (a stage-3 policy's D-prognosis run), with its trace.
    let own = simulate(data, controllers, &request(FlexSchedule::None))?.outcome;
    let with_requests = if flexibility {
        Some(
            simulate(data, controllers, &request(FlexSchedule::Study))?
                .outcome
                .kpis,
        )
    } else {
        None
    };
    Ok(Column {
        name,
        stage,
        mode,
        kpis: own.kpis,
        with_requests,
        operation: Operation::of(&own.trace),
    })
}

/// How far each controller is from the optima: the RBC at offsets −2, −1 and 0, the policies and
/// the optima, with their KPIs and their distance from the optimum of each objective.
fn limit_section(cols: &[Column], sweep: &[SweepRow], optima: &[Column]) -> String {
    let optimum = |name: &str| optima.iter().find(|c| c.name == name).map(|c| c.kpis);
    let (Some(energy), Some(cost)) = (optimum("optimum-energy"), optimum("optimum-cost")) else {
        return String::new();
    };
    let mut rows: Vec<(String, Kpis)> = sweep
        .iter()
        .filter(|r| (-2..=0).contains(&r.offset_steps))
        .map(|r| (format!("`rbc` at offset {:+}", r.offset_steps), r.kpis))
        .collect();
    rows.extend(
        cols.iter()
            .filter(|c| c.name != "rbc")
            .chain(optima)
            .map(|c| (format!("`{}`", c.name), c.kpis)),
    );
    let mut s = String::from(
        "\n## The limit of control\n\n\
         Every controller against the perfect-foresight optima on the same twin and season, \
         without requests: `optimum-energy` minimises the heat pump's electricity, \
         `optimum-cost` its cost, both with the indoor temperature held in 20–22 °C. How they are \
         computed and how close to optimal they are: [controllers.md, *The optimum*](controllers.md#the-optimum). \
         The MPCs (`mpc` for cost, `mpc-energy` for electricity) plan the same programme each \
         day on the prices published by then and a weather forecast with error, holding \
         21–22 °C ([controllers.md, *The MPC*](controllers.md#the-mpc)). \
         Distance from an optimum: how much more of that optimum's objective the controller \
         used, in % of the optimum's.\n\n\
         | controller | electricity (kWh) | cost (SEK) | CO₂ (kg) | 15-min peak (kW) | mean indoor (°C) \
         | mean absolute deviation (K) | discomfort (K·h) | seasonal COP | from `optimum-energy` (%) | from `optimum-cost` (%) |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |\n",
    );
    let distance = |value: f64, best: f64| 100.0 * (value - best) / best;
    for (name, k) in &rows {
        let _ = writeln!(
            s,
            "| {name} | {:.1} | {:.1} | {:.2} | {:.2} | {:.2} | {:.3} | {:.2} | {:.2} | {:+.1} | {:+.1} |",
            k.total_electricity_kwh,
            k.total_cost_sek,
            k.co2_kg,
            k.pele_tot_kw,
            k.indoor_mean_c,
            k.avg_abs_setpoint_deviation_k,
            k.tdis_tot_kh,
            k.seasonal_cop,
            distance(k.total_electricity_kwh, energy.total_electricity_kwh),
            distance(k.total_cost_sek, cost.total_cost_sek),
        );
    }
    s
}

use crate::evaluation::KpiRow;

const ROWS: [KpiRow; 12] = [
    ("Average setpoint deviation (signed)", "K", |k| {
        k.avg_setpoint_deviation_k
    }),
    ("Mean absolute setpoint deviation", "K", |k| {
        k.avg_abs_setpoint_deviation_k
    }),
    ("90 % central range of indoor temperature", "K", |k| {
        k.central_range_90_k
    }),
    ("Mean indoor temperature", "°C", |k| k.indoor_mean_c),
    ("Total electricity cost", "SEK", |k| k.total_cost_sek),
    ("Effective electricity rate", "SEK/kWh", |k| {
        k.effective_rate_sek_per_kwh
    }),
    ("Total electricity use", "kWh", |k| k.total_electricity_kwh),
    ("CO₂-equivalent emissions", "kg", |k| k.co2_kg),
    ("Effective emissions", "g/kWh", |k| {
        k.effective_co2_g_per_kwh
    }),
    ("Thermal discomfort tdis_tot", "K·h", |k| k.tdis_tot_kh),
    ("Peak 15-min power pele_tot", "kW", |k| k.pele_tot_kw),
    ("Seasonal COP", "–", |k| k.seasonal_cop),
];

/// Whether a policy's recorded training hash is the code's for the weights it was trained with:
/// a curriculum's `[reward]` table (`reward_overrides` in its provenance) is part of that.
fn trained_on_this_code(provenance: &serde_json::Map<String, serde_json::Value>) -> bool {
    let Some(training) = provenance.get("training") else {
        return false;
    };
    let hash = match serde_json::from_value::<heatflex_env::RewardWeights>(
        training["reward_overrides"].clone(),
    ) {
        Ok(weights) => heatflex_env::spec::training_hash_with(&weights),
        Err(_) => heatflex_env::spec::training_hash(),
    };
    training["training_hash"].as_str() == Some(hash.as_str())
}

/// The checked expectations as markdown bullets, and how many were not met.
#[derive(Default)]
struct Checks {
    text: String,
    unmet: usize,
}

impl Checks {
    fn check(&mut self, ok: bool, text: String) {
        self.unmet += usize::from(!ok);
        let _ = writeln!(
            self.text,
            "- {} {text}",
            if ok { "✅" } else { "❌ (not met)" }
        );
    }
}

// A list of the study's statements, each an independent check with its numbers.
/// The study's expectations (issue text, SPEC §3), each with its numbers.
fn expectations(cols: &[Column]) -> Checks {
    let mut s = Checks::default();
    let find = |n: &str| cols.iter().find(|c| c.name == n);
    let Some(rbc) = find("rbc") else {
        return s;
    };
    let magnitude = |c: &Column| c.kpis.avg_setpoint_deviation_k.abs();
    let smallest = cols
        .iter()
        .filter(|c| c.name != "rbc")
        .all(|c| magnitude(rbc) <= magnitude(c));
    s.check(
        smallest,
        format!(
            "The RBC has the smallest average setpoint deviation of all controllers ({:+.3} K; the policies: {})",
            rbc.kpis.avg_setpoint_deviation_k,
            cols.iter()
                .filter(|c| c.name != "rbc")
                .map(|c| format!("`{}` {:+.3}", c.name, c.kpis.avg_setpoint_deviation_k))
                .collect::<Vec<_>>()
                .join(", ")
        ),
    );
    for c in cols.iter().filter(|c| c.stage == 2) {
        let (k, r) = (&c.kpis, &rbc.kpis);
        s.check(
            k.total_electricity_kwh < r.total_electricity_kwh
                && k.total_cost_sek < r.total_cost_sek
                && k.effective_rate_sek_per_kwh < r.effective_rate_sek_per_kwh
                && k.co2_kg < r.co2_kg,
            format!(
                "`{}` uses less electricity ({:.1} vs {:.1} kWh) with a lower cost ({:.1} vs {:.1} SEK), effective rate ({:.3} vs {:.3} SEK/kWh) and CO₂ ({:.1} vs {:.1} kg) than the RBC",
                c.name,
                k.total_electricity_kwh,
                r.total_electricity_kwh,
                k.total_cost_sek,
                r.total_cost_sek,
                k.effective_rate_sek_per_kwh,
                r.effective_rate_sek_per_kwh,
                k.co2_kg,
                r.co2_kg
            ),
        );
    }
    if let Some(c) = find("comfort") {
        s.check(
            c.kpis.central_range_90_k < rbc.kpis.central_range_90_k,
            format!(
                "`comfort` keeps a tighter indoor distribution than the RBC (90 % range {:.2} vs {:.2} K)",
                c.kpis.central_range_90_k, rbc.kpis.central_range_90_k
            ),
        );
    }
    if let Some(e) = find("economy") {
        let others: Vec<&Column> = cols
            .iter()
            .filter(|c| c.stage == 2 && c.name != "economy")
            .collect();
        let cheapest = others
            .iter()
            .all(|o| e.kpis.total_cost_sek <= o.kpis.total_cost_sek)
            && e.kpis.total_cost_sek <= rbc.kpis.total_cost_sek;
        s.check(
            cheapest,
            format!(
                "`economy` is the cheapest ({:.1} SEK)",
                e.kpis.total_cost_sek
            ),
        );
    }
    if let (Some(env), Some(eco)) = (find("environment"), find("economy")) {
        let lowest = cols
            .iter()
            .filter(|c| c.stage == 2 || c.name == "rbc")
            .all(|o| env.kpis.effective_co2_g_per_kwh <= o.kpis.effective_co2_g_per_kwh + 1e-9);
        s.check(
            lowest
                && env.kpis.avg_abs_setpoint_deviation_k < eco.kpis.avg_abs_setpoint_deviation_k,
            format!(
                "`environment` has the lowest effective CO₂ ({:.2} g/kWh) with better comfort than `economy` ({:.3} vs {:.3} K mean absolute deviation)",
                env.kpis.effective_co2_g_per_kwh,
                env.kpis.avg_abs_setpoint_deviation_k,
                eco.kpis.avg_abs_setpoint_deviation_k
            ),
        );
    }
    for c in cols.iter().filter(|c| c.stage == 3) {
        let twin_name = c.name.trim_end_matches("-flex");
        let (Some(twin), Some(req)) = (find(twin_name), c.with_requests) else {
            continue;
        };
        let (key, get): (&str, fn(&Kpis) -> f64) = match c.mode.as_str() {
            "economy" => ("total cost", |k| k.total_cost_sek),
            "environment" => ("effective CO₂", |k| k.effective_co2_g_per_kwh),
            _ => ("mean absolute setpoint deviation", |k| {
                k.avg_abs_setpoint_deviation_k
            }),
        };
        let (mine, theirs) = (get(&c.kpis), get(&twin.kpis));
        let near = (mine - theirs).abs() <= 0.1 * theirs.abs();
        let rate = req.flex_response_rate.unwrap_or(0.0);
        s.check(
            near && rate > 0.2,
            format!(
                "`{}` keeps its {key} near `{twin_name}` ({mine:.3} vs {theirs:.3}, within 10 %: {near}) and answers requests (response rate {:.1} %, {:.1} kWh activated)",
                c.name,
                rate * 100.0,
                req.flex_activated_kwh.unwrap_or(0.0)
            ),
        );
    }
    s
}

/// The six policies of the curriculum.
pub const EXPECTED: [&str; 6] = [
    "comfort",
    "economy",
    "environment",
    "comfort-flex",
    "economy-flex",
    "environment-flex",
];

/// Which of the six are shipped, and how each shipped one was trained (from the manifest).
fn status(controllers: &Controllers) -> String {
    let mut s = String::from("\n## Status of the shipped policies\n\n");
    let shipped: Vec<String> = controllers
        .manifest()
        .map(|m| m.names().iter().map(|n| n.to_string()).collect())
        .unwrap_or_default();
    let missing: Vec<&str> = EXPECTED
        .iter()
        .copied()
        .filter(|n| !shipped.iter().any(|s| s == n))
        .collect();
    if missing.is_empty() {
        s.push_str("All six policies of the curriculum are shipped.\n");
    } else {
        let _ = writeln!(
            s,
            "Not shipped yet (training in progress): {}.",
            missing
                .iter()
                .map(|n| format!("`{n}`"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if let Some(m) = controllers.manifest() {
        let current = heatflex_env::spec::training_hash();
        let stale: Vec<&str> = m
            .policies
            .iter()
            .filter(|p| !trained_on_this_code(&p.provenance))
            .map(|p| p.name.as_str())
            .collect();
        if !stale.is_empty() {
            let _ = writeln!(
                s,
                "\n**Trained on another house or reward set** than the code's (training hash `{}`, docs/training.md): {}. Their figures above are those policies on today's house.\n",
                &current[..12],
                stale
                    .iter()
                    .map(|n| format!("`{n}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        for p in &m.policies {
            let t = &p.provenance["training"];
            let shortened = match t["shortened"].as_array() {
                Some(list) if !list.is_empty() => list
                    .iter()
                    .filter_map(|v| v.as_str())
                    .collect::<Vec<_>>()
                    .join("; "),
                _ => "full curriculum".into(),
            };
            let _ = writeln!(
                s,
                "- `{}` (stage {}, {}): {shortened}; training time {:.0} s; command `{}`; selection: {}",
                p.name,
                p.stage,
                p.mode,
                t["training_time_s"].as_f64().unwrap_or(0.0),
                t["command"].as_str().unwrap_or("?"),
                t["selection"].as_str().unwrap_or("?")
            );
        }
    }
    s
}

/// A row of a report table: label, unit, and how to read the value from a column's item.
type Row<T> = (&'static str, &'static str, fn(&T) -> f64);

/// A markdown table of the report: a column per item, headed by its controller's name (`names`),
/// a row per entry of `rows`, each value written by `format`.
fn table<T>(
    s: &mut String,
    corner: &str,
    names: &[&str],
    items: &[T],
    rows: &[Row<T>],
    format: fn(f64) -> String,
) {
    let header: Vec<String> = names.iter().map(|n| format!("`{n}`")).collect();
    let _ = writeln!(s, "| {corner} | unit | {} |", header.join(" | "));
    let _ = writeln!(s, "| --- | --- |{}", " ---: |".repeat(names.len()));
    for (label, unit, get) in rows {
        let values: Vec<String> = items.iter().map(|item| format(get(item))).collect();
        let _ = writeln!(s, "| {label} | {unit} | {} |", values.join(" | "));
    }
}

/// Each policy's electricity and cost against the RBC's, decomposed ([`GapToRbc`]), and how each
/// controller ran the heat pump ([`Operation`]).
fn gap_section(cols: &[Column]) -> String {
    let Some(rbc) = cols.iter().find(|c| c.name == "rbc") else {
        return String::new();
    };
    let policies: Vec<&Column> = cols.iter().filter(|c| c.name != "rbc").collect();
    let mut s = String::from(
        "\n## Where the electricity and cost differ from the RBC\n\n\
         Without requests. The parts add up to the difference: electricity is the heat pump's heat \
         over the seasonal COP (circulation pump included), `E = Q_hp / COP`, and the heat pump's \
         heat is what the house took plus what the tank lost or kept, `Q_hp = Q_house + L`; so \
         `ΔE = ΔQ_house / COP_rbc + ΔL / COP_rbc + Q_hp · (1/COP − 1/COP_rbc)`. Cost is electricity \
         times the effective rate: `ΔC = ΔE · r_rbc + E · (r − r_rbc)`, the second part being \
         when the electricity was used against the price.\n\n",
    );
    let rows: [Row<GapToRbc>; 7] = [
        ("Electricity", "kWh", |g| g.electricity_kwh),
        ("… from the heat the house took", "kWh", |g| {
            g.from_house_heat_kwh
        }),
        ("… from tank losses and storage", "kWh", |g| {
            g.from_tank_kwh
        }),
        ("… from the seasonal COP", "kWh", |g| g.from_cop_kwh),
        ("Cost", "SEK", |g| g.cost_sek),
        ("… from the electricity (at the RBC's rate)", "SEK", |g| {
            g.cost_from_electricity_sek
        }),
        ("… from timing against the price", "SEK", |g| {
            g.cost_from_timing_sek
        }),
    ];
    let gaps: Vec<GapToRbc> = policies
        .iter()
        .map(|c| GapToRbc::new(&c.kpis, &rbc.kpis))
        .collect();
    let names: Vec<&str> = policies.iter().map(|c| c.name.as_str()).collect();
    table(&mut s, "against the RBC", &names, &gaps, &rows, |v| {
        format!("{v:+.1}")
    });
    s.push_str(
        "\nHow each controller ran the heat pump. Its COP falls with the tank temperature the \
         compressor heats against and with its speed (at full speed the condenser water leaves \
         hotter): the tank temperature weighted by the heat pump's electricity, and the mean \
         electric power in the steps it ran, say which.\n\n",
    );
    let rows: [Row<Column>; 8] = [
        ("Heat the house took", "kWh", |c| c.kpis.heat_delivered_kwh),
        ("Heat pump heat", "kWh", |c| c.kpis.heat_pump_heat_kwh),
        ("Seasonal COP", "–", |c| c.kpis.seasonal_cop),
        ("Mean `hpSet`", "°C", |c| c.operation.hp_set_mean_c),
        ("Mean tank temperature", "°C", |c| c.operation.tank_mean_c),
        (
            "Tank temperature while heating (electricity-weighted)",
            "°C",
            |c| c.operation.tank_while_heating_c,
        ),
        ("Steps with the heat pump running", "%", |c| {
            c.operation.running_share * 100.0
        }),
        ("Mean electric power while running", "kW", |c| {
            c.operation.running_power_kw
        }),
    ];
    let names: Vec<&str> = cols.iter().map(|c| c.name.as_str()).collect();
    table(&mut s, "operation", &names, cols, &rows, |v| {
        format!("{v:.2}")
    });
    s
}

/// The markdown report.
pub fn markdown(
    cols: &[Column],
    sweep: &[SweepRow],
    optima: &[Column],
    controllers: &Controllers,
    start: NaiveDate,
    end: NaiveDate,
    command: &str,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Shipped policies against the rule-based benchmark\n");
    let _ = writeln!(
        s,
        "*For readers checking the shipped policies against the RBC and the study: every KPI over \
         the season, where each policy's gap to the RBC comes from, and which of the study's \
         statements hold on this house.*\n"
    );
    let _ = writeln!(
        s,
        "Generated by `{command}`: do not edit by hand. Native plant, {start} .. {end} (end exclusive), \
         policies run by the Rust ONNX runtime as deterministic policies. Stage-3 policies are shown \
         without requests (their D-prognosis run) and, below, answering the study's daily \
         15:00–22:00, 0–500 Wh/h requests. Provenance of each policy: `policies/manifest.json`.\n"
    );
    let three = |v: f64| format!("{v:.3}");
    let names: Vec<&str> = cols.iter().map(|c| c.name.as_str()).collect();
    let kpis: Vec<Kpis> = cols.iter().map(|c| c.kpis).collect();
    table(&mut s, "KPI", &names, &kpis, &ROWS, three);
    let flex: Vec<(&str, Kpis)> = cols
        .iter()
        .filter_map(|c| c.with_requests.map(|k| (c.name.as_str(), k)))
        .collect();
    if !flex.is_empty() {
        let _ = writeln!(s, "\n## Answering the study's requests\n");
        let rows: [KpiRow; 2] = [
            ("Response rate", "%", |k| {
                k.flex_response_rate.unwrap_or(0.0) * 100.0
            }),
            ("Flexibility activated", "kWh", |k| {
                k.flex_activated_kwh.unwrap_or(0.0)
            }),
        ];
        let rows: Vec<KpiRow> = rows.into_iter().chain(ROWS).collect();
        let (names, kpis): (Vec<&str>, Vec<Kpis>) = flex.into_iter().unzip();
        table(&mut s, "KPI", &names, &kpis, &rows, three);
    }
    s.push_str(&gap_section(cols));
    let mut checks = expectations(cols);
    if !sweep.is_empty() {
        s.push_str(&sweep_section(sweep, &mut checks));
    }
    s.push_str(&limit_section(cols, sweep, optima));
    let _ = writeln!(s, "\n## The study's expectations\n");
    s.push_str(&checks.text);
    if checks.unmet > 0 {
        s.push_str(
            "\nWhy the unmet ones fall short, with the numbers, and what was and was not tried: \
             [results.md, *What they say*](results.md#what-they-say).\n",
        );
    }
    s.push_str(&status(controllers));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kpis(house: f64, hp_heat: f64, electricity: f64, rate: f64) -> Kpis {
        Kpis {
            heat_delivered_kwh: house,
            heat_pump_heat_kwh: hp_heat,
            total_electricity_kwh: electricity,
            seasonal_cop: hp_heat / electricity,
            effective_rate_sek_per_kwh: rate,
            total_cost_sek: electricity * rate,
            ..Kpis::default()
        }
    }

    #[test]
    fn a_policy_trained_with_its_curriculums_reward_table_is_on_this_code() {
        use serde_json::json;
        let default = heatflex_env::spec::training_hash();
        let overrides = json!({"w_electricity": 1.0});
        let with = heatflex_env::spec::training_hash_with(
            &serde_json::from_value(overrides.clone()).unwrap(),
        );
        assert_ne!(default, with);
        let object = |v: serde_json::Value| v.as_object().unwrap().clone();
        let provenance = |hash: &str, overrides: serde_json::Value| {
            object(json!({"training": {"training_hash": hash, "reward_overrides": overrides}}))
        };
        let without_overrides = object(json!({"training": {"training_hash": default}}));
        assert!(trained_on_this_code(&without_overrides));
        assert!(!trained_on_this_code(&object(json!({}))));
        assert!(trained_on_this_code(&provenance(&default, json!({}))));
        assert!(trained_on_this_code(&provenance(&with, overrides.clone())));
        assert!(!trained_on_this_code(&provenance(&default, overrides)));
        assert!(!trained_on_this_code(&provenance("0123", json!({}))));
    }

    #[test]
    fn the_parts_of_the_gap_add_up_to_the_difference() {
        let rbc = kpis(5100.0, 5364.0, 1282.3, 0.638);
        let policy = kpis(5050.0, 5306.0, 1431.7, 0.584);
        let g = GapToRbc::new(&policy, &rbc);
        let parts = g.from_house_heat_kwh + g.from_tank_kwh + g.from_cop_kwh;
        assert!((parts - g.electricity_kwh).abs() < 1e-9, "{parts} vs {g:?}");
        assert!((g.electricity_kwh - 149.4).abs() < 1e-9);
        // Less heat taken and a lower COP: the COP carries more than the whole gap.
        assert!(g.from_house_heat_kwh < 0.0 && g.from_cop_kwh > g.electricity_kwh);
        let cost = g.cost_from_electricity_sek + g.cost_from_timing_sek;
        assert!((cost - g.cost_sek).abs() < 1e-9, "{cost} vs {g:?}");
        assert!(g.cost_from_timing_sek < 0.0);
    }

    #[test]
    fn operation_weights_the_tank_by_the_electricity_used() {
        let row = |tank_c, hp_electric_w| heatflex_env::trace::TraceRow {
            time_s: 0.0,
            indoor_c: 21.0,
            tank_c,
            supply_c: tank_c,
            hp_set_c: 38.0,
            pump_modulation: 1.0,
            hp_electric_w,
            heat_delivered_w: 0.0,
            outdoor_c: 0.0,
            ghi_w_m2: 0.0,
            price_sek_per_kwh: 0.0,
            co2_g_per_kwh: 0.0,
        };
        let op = Operation::of(&[row(36.0, 0.0), row(38.0, 1000.0), row(41.0, 3000.0)]);
        assert!((op.tank_mean_c - 115.0 / 3.0).abs() < 1e-12);
        assert!((op.tank_while_heating_c - (38.0 + 3.0 * 41.0) / 4.0).abs() < 1e-12);
        assert!((op.running_share - 2.0 / 3.0).abs() < 1e-12);
        assert!((op.running_power_kw - 2.0).abs() < 1e-12);
        assert_eq!(op.hp_set_mean_c, 38.0);
    }
}
