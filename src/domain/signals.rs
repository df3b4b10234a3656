//! Day-ahead prices and grid CO₂ intensities an aggregator submits for a local day of a bidding
//! zone, checked when they are made: one value per hour of that day (23, 24 or 25 on DST days) or
//! per quarter-hour (averaged to hours, the twin's resolution), finite and within plausible ranges.

use chrono::{NaiveDate, TimeZone};
use chrono_tz::Tz;

/// The bidding zones heatflex knows: the four Swedish ones, whose local days are Stockholm days.
pub const BIDDING_ZONES: [&str; 4] = ["SE1", "SE2", "SE3", "SE4"];
/// The zone of a building registered without one (the reference data's).
pub const DEFAULT_BIDDING_ZONE: &str = "SE3";

/// Plausible day-ahead prices (SEK/kWh): the Nordic market's harmonised limits are −500 and
/// +4000 EUR/MWh, about −6 and +46 SEK/kWh; a value outside ±100 is a unit error.
pub const PRICE_RANGE_SEK_PER_KWH: (f64, f64) = (-100.0, 100.0);
/// Plausible life-cycle grid intensities (gCO₂eq/kWh): coal-fired generation is about 1000.
pub const CO2_RANGE_G_PER_KWH: (f64, f64) = (0.0, 2000.0);

/// A field of a submission that is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{detail}")]
pub struct SignalError {
    pub field: String,
    pub detail: String,
}

fn refused(field: impl Into<String>, detail: impl Into<String>) -> SignalError {
    SignalError {
        field: field.into(),
        detail: detail.into(),
    }
}

/// Checks a bidding zone's name.
pub fn check_zone(zone: &str) -> Result<(), SignalError> {
    if BIDDING_ZONES.contains(&zone) {
        Ok(())
    } else {
        Err(refused(
            "zone",
            format!(
                "bidding zone `{zone}` is not known (one of {})",
                BIDDING_ZONES.join(", ")
            ),
        ))
    }
}

/// The zone local days of a bidding zone are read in.
pub fn zone_time(_zone: &str) -> Tz {
    chrono_tz::Europe::Stockholm
}

/// Hours of local day `date` in `tz` (23, 24 or 25).
pub fn hours_of_day(date: NaiveDate, tz: Tz) -> Option<usize> {
    let midnight = |d: NaiveDate| tz.from_local_datetime(&d.and_hms_opt(0, 0, 0)?).earliest();
    let (start, end) = (midnight(date)?, midnight(date.succ_opt()?)?);
    Some(((end - start).num_seconds() / 3600) as usize)
}

/// The signals submitted for one local day of a bidding zone, per hour from local midnight.
#[derive(Debug, Clone, PartialEq)]
pub struct SubmittedSignals {
    pub zone: String,
    pub date: NaiveDate,
    pub price_sek_per_kwh: Vec<f64>,
    /// When not given, the reference intensities are used.
    pub co2_g_per_kwh: Option<Vec<f64>>,
    pub updated_at: String,
}

/// One series per hour, or per quarter-hour averaged to hours; every value inside `range`.
fn hourly(
    field: &str,
    values: &[f64],
    hours: usize,
    range: (f64, f64),
) -> Result<Vec<f64>, SignalError> {
    for (i, v) in values.iter().enumerate() {
        if !v.is_finite() || *v < range.0 || *v > range.1 {
            return Err(refused(
                format!("{field}[{i}]"),
                format!("{v} is outside {}..{}", range.0, range.1),
            ));
        }
    }
    if values.len() == hours {
        Ok(values.to_vec())
    } else if values.len() == 4 * hours {
        Ok(values
            .chunks(4)
            .map(|q| q.iter().sum::<f64>() / 4.0)
            .collect())
    } else {
        Err(refused(
            field,
            format!(
                "{} values: the day has {hours} hours (give {hours} hourly or {} quarter-hourly values)",
                values.len(),
                4 * hours
            ),
        ))
    }
}

impl SubmittedSignals {
    /// A checked submission for `date` of `zone`.
    pub fn new(
        zone: &str,
        date: NaiveDate,
        price_sek_per_kwh: &[f64],
        co2_g_per_kwh: Option<&[f64]>,
        updated_at: String,
    ) -> Result<Self, SignalError> {
        check_zone(zone)?;
        let hours = hours_of_day(date, zone_time(zone))
            .ok_or_else(|| refused("date", format!("{date} has no local midnight")))?;
        Ok(Self {
            zone: zone.to_owned(),
            date,
            price_sek_per_kwh: hourly(
                "price_sek_per_kwh",
                price_sek_per_kwh,
                hours,
                PRICE_RANGE_SEK_PER_KWH,
            )?,
            co2_g_per_kwh: co2_g_per_kwh
                .map(|c| hourly("co2_g_per_kwh", c, hours, CO2_RANGE_G_PER_KWH))
                .transpose()?,
            updated_at,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d(s: &str) -> NaiveDate {
        s.parse().unwrap()
    }

    #[test]
    fn a_day_takes_hourly_or_quarter_hourly_values_for_each_of_its_hours() {
        let day = SubmittedSignals::new("SE3", d("2026-12-17"), &[1.0; 24], None, String::new());
        assert_eq!(day.unwrap().price_sek_per_kwh.len(), 24);
        let quarters: Vec<f64> = (0..96).map(|i| (i % 4) as f64).collect();
        let q = SubmittedSignals::new(
            "SE3",
            d("2026-12-17"),
            &quarters,
            Some(&[50.0; 24]),
            String::new(),
        )
        .unwrap();
        assert_eq!(q.price_sek_per_kwh, vec![1.5; 24]);
        // 29 March 2026 has 23 hours in Stockholm, 25 October 25.
        assert!(
            SubmittedSignals::new("SE1", d("2026-03-29"), &[1.0; 23], None, String::new()).is_ok()
        );
        let e = SubmittedSignals::new("SE1", d("2026-03-29"), &[1.0; 24], None, String::new())
            .unwrap_err();
        assert_eq!(e.field, "price_sek_per_kwh");
        assert!(e.detail.contains("23 hours"), "{e}");
        assert!(
            SubmittedSignals::new("SE4", d("2026-10-25"), &[1.0; 25], None, String::new()).is_ok()
        );
    }

    #[test]
    fn bad_values_and_zones_name_the_field() {
        let mut prices = vec![1.0; 24];
        prices[7] = f64::NAN;
        let e = SubmittedSignals::new("SE3", d("2026-12-17"), &prices, None, String::new())
            .unwrap_err();
        assert_eq!(e.field, "price_sek_per_kwh[7]");
        prices[7] = 1000.0;
        let e = SubmittedSignals::new("SE3", d("2026-12-17"), &prices, None, String::new())
            .unwrap_err();
        assert_eq!(e.field, "price_sek_per_kwh[7]");
        let e = SubmittedSignals::new(
            "SE3",
            d("2026-12-17"),
            &[1.0; 24],
            Some(&[-1.0; 24]),
            String::new(),
        )
        .unwrap_err();
        assert_eq!(e.field, "co2_g_per_kwh[0]");
        let e = SubmittedSignals::new("NO1", d("2026-12-17"), &[1.0; 24], None, String::new())
            .unwrap_err();
        assert_eq!(e.field, "zone");
    }
}
