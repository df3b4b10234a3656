//! The study's RBC with other hysteresis thresholds and heating-curve offsets, Jan 1 – Apr 1 2024
//! on the native plant: what electricity a rule-based controller needs for a given mean indoor
//! temperature. The study's RBC is the first row. A sensitivity check for the reading of the
//! evaluation (docs/results-reading.md), not a controller the service offers.
//!
//!     cargo run --release -p heatflex-env --example rbc_sweep

use std::sync::Arc;

use heatflex_env::{Period, Rbc, RunOptions, run};
use heatflex_house::{Dataset, HouseParams, NativePlant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let data = Dataset::embedded()?;
    let params = HouseParams::default();
    let period = Period::from_dates("2024-01-01".parse()?, "2024-04-01".parse()?)?;
    println!(
        "| on at or below (°C) | off at or above (°C) | offset (steps) | mean indoor (°C) | setpoint deviation (K) | discomfort (K·h) | electricity (kWh) | cost (SEK) | CO₂ (kg) | seasonal COP |"
    );
    println!("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    let study = Rbc::default();
    let mut variants = vec![(
        study.on_at_or_below_c,
        study.off_at_or_above_c,
        study.offset_steps,
    )];
    // The study's 2 K band, moved, at three heating-curve offsets.
    for offset in [-1, 0, 1] {
        for on in [19.0, 19.5, 20.0, 20.5, 21.0] {
            if (on, offset) != (study.on_at_or_below_c, study.offset_steps) {
                variants.push((on, on + 2.0, offset));
            }
        }
    }
    for (on, off, offset) in variants {
        let mut rbc = Rbc::with_band(on, off, offset);
        let mut plant = NativePlant::new(params, Arc::clone(&data.weather), period.start_s as f64)?;
        let out = run(
            &mut plant,
            &mut rbc,
            &data.signals,
            &params,
            period,
            RunOptions::default(),
        )?;
        let k = &out.kpis;
        println!(
            "| {on:.1} | {off:.1} | {offset:+} | {:.2} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
            k.indoor_mean_c,
            k.avg_setpoint_deviation_k,
            k.tdis_tot_kh,
            k.total_electricity_kwh,
            k.total_cost_sek,
            k.co2_kg,
            k.seasonal_cop
        );
    }
    Ok(())
}
