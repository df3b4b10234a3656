//! The trace of a run: one row per control step, and its CSV form.

use heatflex_house::calendar;
use serde::Serialize;

/// One row of the trace: the state at the end of a control step and what happened during it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TraceRow {
    /// Start of the control step (simulation seconds).
    pub time_s: f64,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub supply_c: f64,
    pub hp_set_c: f64,
    pub pump_modulation: f64,
    /// Mean over the control step.
    pub hp_electric_w: f64,
    /// Mean heat delivered to the load over the control step.
    pub heat_delivered_w: f64,
    pub outdoor_c: f64,
    pub ghi_w_m2: f64,
    pub price_sek_per_kwh: f64,
    pub co2_g_per_kwh: f64,
}

/// Writes the trace as CSV (one row per control step, times in the calendar's UTC+01:00).
pub fn write_trace_csv(rows: &[TraceRow], out: &mut dyn std::io::Write) -> std::io::Result<()> {
    writeln!(
        out,
        "time,indoor_c,tank_c,supply_c,hp_set_c,pump_modulation,hp_electric_w,heat_delivered_w,outdoor_c,ghi_w_m2,price_sek_per_kwh,co2_g_per_kwh"
    )?;
    for r in rows {
        writeln!(
            out,
            "{},{:.4},{:.4},{:.4},{:.2},{:.1},{:.2},{:.2},{:.3},{:.1},{:.5},{:.2}",
            calendar::display_time(r.time_s.round() as i64).to_rfc3339(),
            r.indoor_c,
            r.tank_c,
            r.supply_c,
            r.hp_set_c,
            r.pump_modulation,
            r.hp_electric_w,
            r.heat_delivered_w,
            r.outdoor_c,
            r.ghi_w_m2,
            r.price_sek_per_kwh,
            r.co2_g_per_kwh,
        )?;
    }
    Ok(())
}
