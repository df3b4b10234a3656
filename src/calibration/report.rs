//! A calibration's files: `report.json`, `report.md`, `fit.svg`, `fit.png`, `series.csv` and
//! `building.toml`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context;

use super::{Outcome, Report};
use crate::plots::calibration::CalibrationPicture;

/// The picture of an outcome.
pub fn picture(outcome: &Outcome) -> CalibrationPicture {
    let p = &outcome.prepared;
    let daily_kwh = (0..p.days as usize)
        .map(|d| {
            let hours = d * 24..(d + 1) * 24;
            let coverage: f64 = hours
                .clone()
                .map(|h| p.hours[h].map_or(0.0, |m| m.coverage))
                .sum::<f64>()
                / 24.0;
            let complete = coverage >= super::stats::MIN_DAY_COVERAGE;
            let metered = complete.then(|| {
                hours
                    .clone()
                    .filter_map(|h| p.hours[h])
                    .map(|m| m.values.electricity_kwh)
                    .sum()
            });
            // Over the time the meter covers, as the statistics compare them.
            let sum = |twin: &[super::TwinHour]| {
                hours
                    .clone()
                    .map(|h| twin[h].electricity_kwh * p.hours[h].map_or(1.0, |m| m.coverage))
                    .sum::<f64>()
            };
            (metered, sum(&outcome.calibrated), sum(&outcome.base))
        })
        .collect();
    let hourly_indoor_c = p
        .hours
        .iter()
        .zip(&outcome.calibrated)
        .map(|(m, c)| (m.and_then(|m| m.values.indoor_c), c.indoor_c))
        .collect();
    CalibrationPicture {
        title: "Calibration: metered against the twin (validation days shaded)".into(),
        daily_kwh,
        hourly_indoor_c,
        validation_from_day: (p.days - p.validate_days) as f64,
    }
}

fn pct(v: f64) -> String {
    format!("{v:.1} %")
}

fn kelvin(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{v:.2} K"))
}

/// The report as Markdown.
pub fn markdown(r: &Report) -> String {
    let mut md = String::from("# Calibration report\n\n");
    let h = &r.history;
    let _ = writeln!(
        md,
        "History {} to {}: {} days ({} warm-up, {} fitted in {} blocks of 6 h, {} validation). Outdoor temperature measured in {:.0} % of hours; heat meter: {}; tank or supply temperatures: {}; indoor temperatures: {}.\n",
        h.from.to_rfc3339(),
        h.to.to_rfc3339(),
        h.days,
        h.warmup_days,
        h.fit_days - h.warmup_days,
        h.fit_blocks,
        h.validate_days,
        100.0 * h.outdoor_share,
        if h.heat_meter { "yes" } else { "no" },
        if h.water_temperatures { "yes" } else { "no" },
        if h.indoor_temperatures { "yes" } else { "no" },
    );
    let w = &h.weather;
    let _ = writeln!(
        md,
        "Weather of the {} hours: outdoor temperature from the history in {}, from the weather submitted for the location in {}, the typical year's in the other {}; irradiance submitted in {}, the typical year's in the rest.\n",
        w.hours,
        w.temperature_history,
        w.temperature_submitted,
        w.hours - w.temperature_history - w.temperature_submitted,
        w.irradiance_submitted
    );
    let _ = writeln!(md, "Method: {}.\n", r.method);
    md.push_str("## Fitted parameters\n\n| parameter | fitted | ± s.e. | base | flags |\n| --- | --- | --- | --- | --- |\n");
    for f in &r.fitted {
        let mut flags = Vec::new();
        if f.at_bound {
            flags.push("at a bound".to_owned());
        }
        if !f.correlated_with.is_empty() {
            flags.push(format!(
                "correlated > 0.95 with {}",
                f.correlated_with.join(", ")
            ));
        }
        if !f.identifiable {
            flags.push("not identifiable from these data".to_owned());
        }
        let _ = writeln!(
            md,
            "| `{}` | {:.4} | {} | {:.4} | {} |",
            f.name,
            f.value,
            f.standard_error
                .map_or_else(|| "–".into(), |se| format!("{se:.3}")),
            f.base,
            flags.join("; ")
        );
    }
    for held in &r.held {
        let _ = writeln!(
            md,
            "| `{}` | {:.4} (held) | – | {:.4} | {} |",
            held.name, held.value, held.value, held.reason
        );
    }
    let sel = &r.optimiser.selection;
    let _ = write!(
        md,
        "\nFitted twice, the twin's thermostat as the house's hysteresis and as a proportional thermostat on the same band; kept: the {} fit (daily CV(RMSE) on the fitting days, predicted day by day with the hysteresis: {} for the hysteresis fit, {} for the band-proportional fit).\n",
        sel.thermostat.name(),
        pct(sel.hysteresis_fit_daily_cv_rmse_pct),
        pct(sel.band_proportional_fit_daily_cv_rmse_pct)
    );
    md.push_str("\n## Validation days (ASHRAE Guideline 14)\n\nScored on the validation days only. Free run: both twins run on from the history's first hour without a reset. Day by day: each day predicted as a day-ahead D-prognosis is, from the data up to ");
    let _ = write!(
        md,
        "{} h before it (the twin started {} h before then from the measured state, with the thermostat state that fits those hours).\n\n",
        super::PROGNOSIS_LEAD_H,
        super::STATE_FIT_H
    );
    md.push_str("| twin | hourly CV(RMSE) | hourly NMBE | daily CV(RMSE) | daily NMBE | indoor RMSE (hourly) | indoor RMSE (daily mean) |\n| --- | --- | --- | --- | --- | --- | --- |\n");
    let (c, b) = (&r.validation.calibrated, &r.validation.base);
    let (dc, db) = (&r.day_by_day.calibrated, &r.day_by_day.base);
    for (name, v) in [
        ("calibrated, free run", c),
        ("base, free run", b),
        ("calibrated, day by day", dc),
        ("base, day by day", db),
    ] {
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {} | {} |",
            pct(v.hourly_cv_rmse_pct),
            pct(v.hourly_nmbe_pct),
            pct(v.daily_cv_rmse_pct),
            pct(v.daily_nmbe_pct),
            kelvin(v.indoor_rmse_k),
            kelvin(v.daily_indoor_rmse_k)
        );
    }
    let _ = writeln!(
        md,
        "\nGuideline 14 calls a model calibrated at CV(RMSE) ≤ 30 % and |NMBE| ≤ 10 % on hourly data (≤ 15 % and ≤ 5 % on monthly data). NMBE is positive when the twin under-predicts. {} hours and {} days (each covered ≥ 90 %) were scored.\n\nOptimiser: {} Nelder–Mead iterations, {} twin runs, cost {:.3} over {} residuals.",
        c.hours,
        c.days,
        r.optimiser.iterations,
        r.optimiser.twin_runs,
        r.optimiser.cost,
        r.optimiser.residuals
    );
    md
}

/// The calibrated house as `--building` and the API take it.
pub fn building_toml(r: &Report) -> String {
    toml_of(&r.parameters)
}

/// A parameter set as TOML, one `name = value` per line.
pub fn toml_of(parameters: &std::collections::BTreeMap<String, f64>) -> String {
    let mut text =
        String::from("# Calibrated house parameters (heatflex calibrate); see report.md.\n");
    for (name, value) in parameters {
        let _ = writeln!(text, "{name} = {value:?}");
    }
    text
}

/// The hourly series of an outcome as CSV: metered and simulated electricity and indoor
/// temperature (the twins' energies over the time the meter covers).
pub fn series_csv(outcome: &Outcome) -> String {
    let p = &outcome.prepared;
    let mut text = String::from(
        "time,coverage,electricity_kwh,calibrated_kwh,base_kwh,indoor_c,calibrated_indoor_c,validation\n",
    );
    let validation_from = (p.validation_start_s() / 3600) as usize;
    for (h, m) in p.hours.iter().enumerate() {
        let (c, b) = (&outcome.calibrated[h], &outcome.base[h]);
        let start = p.start + chrono::Duration::hours(h as i64);
        let coverage = m.map_or(0.0, |m| m.coverage);
        let cell = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.3}"));
        let _ = writeln!(
            text,
            "{},{coverage:.2},{},{:.3},{:.3},{},{:.2},{}",
            start.to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
            cell(m.map(|m| m.values.electricity_kwh)),
            c.electricity_kwh * coverage,
            b.electricity_kwh * coverage,
            cell(m.and_then(|m| m.values.indoor_c)),
            c.indoor_c,
            h >= validation_from
        );
    }
    text
}

/// The outcome's picture in `format`.
pub fn render(outcome: &Outcome, format: crate::plots::Format) -> anyhow::Result<Vec<u8>> {
    crate::plots::calibration::render(&picture(outcome), format).map_err(anyhow::Error::msg)
}

/// Writes the six files into `dir` (created if missing).
pub fn write(outcome: &Outcome, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let r = &outcome.report;
    let files = [
        ("report.json", serde_json::to_string_pretty(r)?.into_bytes()),
        ("report.md", markdown(r).into_bytes()),
        ("building.toml", building_toml(r).into_bytes()),
        ("series.csv", series_csv(outcome).into_bytes()),
        ("fit.svg", render(outcome, crate::plots::Format::Svg)?),
        ("fit.png", render(outcome, crate::plots::Format::Png)?),
    ];
    for (name, bytes) in files {
        let path = dir.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
