//! An evaluation's pictures:
//!
//! - `regression`: one panel per KPI change (indoor K, cost SEK, CO₂ kg, energy kWh) against the
//!   flexibility provided per day, one colour per policy, with its least-squares line;
//! - `day`: a day's flex response of a policy: demand with requests, the D-prognosis, the allowed
//!   band in requested hours, and the indoor temperature;
//! - `indoor-distribution`: the share of time per 0.1 K of indoor temperature, per policy.

use plotters::prelude::*;

use super::{
    Area, COLOURS, DrawResult, Format, Key, LEGEND_STRIP_PX, Picture, SIZE, err, legend, range,
    render_picture, side_legend,
};
use crate::evaluation::{EvaluationResults, FlexDay, PolicyResult};

/// The plots an evaluation offers.
pub const PLOTS: [&str; 3] = ["regression", "day", "indoor-distribution"];

/// A regression panel: regression key, title, and the daily KPI change it plots.
type Panel = (&'static str, &'static str, fn(&FlexDay) -> f64);

fn regression<DB: DrawingBackend>(root: &Area<'_, DB>, r: &EvaluationResults) -> DrawResult {
    let panels: [Panel; 4] = [
        ("indoor_k", "Δ mean indoor temperature (K)", |d| {
            d.delta_indoor_k
        }),
        ("cost_sek", "Δ cost (SEK)", |d| d.delta_cost_sek),
        ("co2_kg", "Δ CO₂ (kg)", |d| d.delta_co2_kg),
        ("energy_kwh", "Δ electricity (kWh)", |d| d.delta_energy_kwh),
    ];
    let flex: Vec<&PolicyResult> = r.policies.iter().filter(|p| p.flexibility).collect();
    let areas = root.split_evenly((2, 2));
    for (area, (key, label, get)) in areas.iter().zip(panels) {
        let xs = range(
            flex.iter()
                .flat_map(|p| p.days.iter().map(|d| d.flexibility_kwh)),
        );
        let ys = range(flex.iter().flat_map(|p| p.days.iter().map(get)));
        let mut chart = ChartBuilder::on(area)
            .caption(label, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(xs.0..xs.1, ys.0..ys.1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("flexibility provided (kWh/day)")
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(err)?;
        for (i, p) in flex.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(
                    p.days
                        .iter()
                        .map(|d| Circle::new((d.flexibility_kwh, get(d)), 4, colour.filled())),
                )
                .map_err(err)?
                .label(p.policy.clone())
                .legend(move |(x, y)| Circle::new((x, y), 4, colour.filled()));
            if let Some(line) = p.regressions.get(key) {
                chart
                    .draw_series(LineSeries::new(
                        [xs.0, xs.1].map(|x| (x, line.intercept + line.slope * x)),
                        colour.stroke_width(2),
                    ))
                    .map_err(err)?;
            }
        }
        legend(&mut chart)?;
    }
    Ok(())
}

// One picture drawn in order (axes, bounds, series, legend, labels); the steps share the chart's
// coordinate state, so it stays one function.
fn day<DB: DrawingBackend>(root: &Area<'_, DB>, r: &EvaluationResults) -> DrawResult {
    let Some(p) = r.policies.iter().find(|p| p.flexibility) else {
        return root
            .draw(&Text::new(
                "no flexibility policy in this evaluation",
                (40, 40),
                ("sans-serif", 24),
            ))
            .map_err(err);
    };
    // The day with the most flexibility provided.
    let d = p
        .days
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.flexibility_kwh.total_cmp(&b.1.flexibility_kwh))
        .map(|(i, _)| i)
        .unwrap_or(0);
    let hours: Vec<usize> = (d * 24..(d + 1) * 24).collect();
    let hourly = |trace: &[heatflex_env::TraceRow]| -> Vec<f64> {
        hours
            .iter()
            .map(|h| {
                trace
                    .iter()
                    .skip(h * 12)
                    .take(12)
                    .map(|t| t.hp_electric_w * 300.0 / 3.6e6)
                    .sum()
            })
            .collect()
    };
    let demand = hourly(&p.request_trace);
    let prognosis: Vec<f64> = hours
        .iter()
        .map(|h| p.forecast_kwh.get(*h).copied().unwrap_or(0.0))
        .collect();
    let (upper, lower) = root.split_vertically(SIZE.1 * 3 / 5);
    let (upper, upper_key) = upper.split_horizontally(SIZE.0 - LEGEND_STRIP_PX);
    let (lower, lower_key) = lower.split_horizontally(SIZE.0 - LEGEND_STRIP_PX);
    let date = p
        .days
        .get(d)
        .map(|x| x.date.to_string())
        .unwrap_or_default();
    let top = range(
        demand
            .iter()
            .chain(&prognosis)
            .copied()
            .chain([0.0, r.spec.window.max_kwh_per_h]),
    );
    let mut chart = ChartBuilder::on(&upper)
        .caption(
            format!("`{}` on {date}: demand and D-prognosis", p.policy),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..24f64, top.0..top.1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .y_desc("kWh per hour")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    let w = r.spec.window;
    chart
        .draw_series([Rectangle::new(
            [
                (w.start_hour as f64, w.min_kwh_per_h),
                (w.end_hour as f64, w.max_kwh_per_h),
            ],
            GREEN.mix(0.2).filled(),
        )])
        .map_err(err)?;
    let steps = |v: &[f64]| -> Vec<(f64, f64)> {
        v.iter()
            .enumerate()
            .flat_map(|(h, e)| [(h as f64, *e), (h as f64 + 1.0, *e)])
            .collect()
    };
    chart
        .draw_series(LineSeries::new(steps(&prognosis), BLACK.stroke_width(2)))
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(steps(&demand), COLOURS[3].stroke_width(2)))
        .map_err(err)?;
    side_legend(
        &upper_key,
        &[
            (
                "allowed band (requested hours)",
                Key::Band(GREEN.mix(0.4).filled()),
            ),
            ("D-prognosis", Key::Line(BLACK.stroke_width(2))),
            (
                "demand with requests",
                Key::Line(COLOURS[3].stroke_width(2)),
            ),
        ],
    )?;

    let indoor = |trace: &[heatflex_env::TraceRow]| -> Vec<(f64, f64)> {
        trace
            .iter()
            .skip(d * 288)
            .take(288)
            .enumerate()
            .map(|(i, t)| (i as f64 / 12.0, t.indoor_c))
            .collect()
    };
    let (a, b) = (indoor(&p.request_trace), indoor(&p.baseline_trace));
    let ys = range(a.iter().chain(&b).map(|p| p.1));
    let mut chart = ChartBuilder::on(&lower)
        .caption("indoor temperature", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..24f64, ys.0..ys.1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("hour of the day")
        .y_desc("°C")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(b, BLACK.stroke_width(1)))
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(a, COLOURS[3].stroke_width(2)))
        .map_err(err)?;
    side_legend(
        &lower_key,
        &[
            ("without requests", Key::Line(BLACK.stroke_width(1))),
            ("with requests", Key::Line(COLOURS[3].stroke_width(2))),
        ],
    )?;
    Ok(())
}

fn distribution<DB: DrawingBackend>(root: &Area<'_, DB>, r: &EvaluationResults) -> DrawResult {
    let bin = 0.1;
    let xs = range(r.policies.iter().flat_map(|p| p.indoor_c.iter().copied()));
    let bins = ((xs.1 - xs.0) / bin).ceil() as usize + 1;
    let shares: Vec<Vec<f64>> = r
        .policies
        .iter()
        .map(|p| {
            let mut h = vec![0.0; bins];
            for t in &p.indoor_c {
                h[(((t - xs.0) / bin).floor() as usize).min(bins - 1)] += 1.0;
            }
            let n = p.indoor_c.len().max(1) as f64;
            h.iter().map(|c| c / n * 100.0).collect()
        })
        .collect();
    let top = shares.iter().flatten().copied().fold(1.0, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(root)
        .caption(
            "indoor temperature distribution (share of time per 0.1 K)",
            ("sans-serif", 22),
        )
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xs.0..xs.1, 0f64..top)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("indoor temperature (°C)")
        .y_desc("% of time")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    for (i, (p, h)) in r.policies.iter().zip(&shares).enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let points: Vec<(f64, f64)> = h
            .iter()
            .enumerate()
            .map(|(k, v)| (xs.0 + (k as f64 + 0.5) * bin, *v))
            .collect();
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))
            .map_err(err)?
            .label(p.policy.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 14, y)], colour.stroke_width(2)));
    }
    legend(&mut chart)?;
    Ok(())
}

/// One of an evaluation's plots, by name.
struct Plot<'a> {
    name: &'a str,
    results: &'a EvaluationResults,
}

impl Picture for Plot<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &Area<'_, DB>) -> DrawResult {
        match self.name {
            "regression" => regression(root, self.results),
            "day" => day(root, self.results),
            "indoor-distribution" => distribution(root, self.results),
            other => Err(format!(
                "unknown plot `{other}` (available: {})",
                PLOTS.join(", ")
            )),
        }
    }
}

/// Renders plot `name` of an evaluation.
pub fn render(r: &EvaluationResults, name: &str, format: Format) -> Result<Vec<u8>, String> {
    render_picture(&Plot { name, results: r }, format)
}
