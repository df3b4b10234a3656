//! The outside signals of a twin's day: the weather of the reference calendar's day with the same
//! month and day (the typical year, by day of year), and prices and CO₂ intensities by the hour.
//! For a date of another year, each real hour takes the reference year's value of the same local
//! hour on the reference day (`domain::time::reference_signal_date`: same ISO weekday and week),
//! so that a Tuesday evening peak stays a Tuesday evening peak. Which source was used is stated on
//! every D-prognosis and offer.

use std::sync::Arc;

use chrono::{Datelike, NaiveDate, TimeZone, Timelike};
use chrono_tz::Tz;
use heatflex_house::{Dataset, Signals, calendar};

use crate::domain::IspDay;
use crate::domain::records::SignalSources;
use crate::domain::time::reference_signal_date;

use super::twin::TwinSettings;

/// The day-ahead market zone of the reference series, and the zone its local days are read in.
pub const REFERENCE_ZONE: &str = "SE3";
pub const REFERENCE_ZONE_TIME: Tz = chrono_tz::Europe::Stockholm;

/// The signals of `day`'s twin (warm-up, day and rebound), and where they came from.
pub fn day_signals(
    data: &Dataset,
    day: &IspDay,
    settings: &TwinSettings,
) -> (Arc<Signals>, SignalSources) {
    let tz = REFERENCE_ZONE_TIME;
    let weather_date = calendar::display_time((day.start_s + day.end_s) / 2).date_naive();
    let weather = format!(
        "typical year (IWEC Stockholm Arlanda) of {} {}",
        weather_date.format("%B"),
        weather_date.day()
    );
    let reference = reference_signal_date(day.date);
    if day.shift_days == 0 {
        let own = format!("reference series of {reference} ({REFERENCE_ZONE})");
        return (
            Arc::clone(&data.signals),
            SignalSources {
                weather,
                price: own.clone(),
                co2: own,
            },
        );
    }
    let first = ((day.start_s - (settings.warmup_days + 1) * 86_400).max(0) / 3600) as usize;
    let last = ((day.end_s + settings.rebound_s + 86_400).min(calendar::SECONDS) / 3600) as usize;
    let signals = data.signals.remapped(|h| {
        (first..last).contains(&h).then(|| {
            let real = day.instant_of(h as i64 * 3600).with_timezone(&tz);
            let reference_hour = reference_hour(tz, real.date_naive(), real.hour());
            data.signals.hour(reference_hour)
        })
    });
    let rule = format!(
        "reference series of {reference} ({REFERENCE_ZONE}, the same ISO weekday and week of {})",
        reference.year()
    );
    (
        Arc::new(signals),
        SignalSources {
            weather,
            price: rule.clone(),
            co2: rule,
        },
    )
}

/// The calendar hour holding local hour `hour` of the reference day of `date` in `tz` (on a DST
/// day without that hour, the hour after it).
fn reference_hour(tz: Tz, date: NaiveDate, hour: u32) -> usize {
    let reference = reference_signal_date(date);
    let local = reference.and_hms_opt(hour, 0, 0).expect("hour of a day");
    let instant = tz
        .from_local_datetime(&local)
        .earliest()
        .or_else(|| {
            tz.from_local_datetime(&(local + chrono::Duration::hours(1)))
                .earliest()
        })
        .expect("a local hour exists within two hours")
        .with_timezone(&chrono::Utc);
    (calendar::seconds_of(instant).max(0) / 3600) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::time::parse_time_zone;

    fn day(date: &str) -> IspDay {
        IspDay::new(
            date.parse().unwrap(),
            parse_time_zone("Europe/Stockholm").unwrap(),
            900,
        )
        .unwrap()
    }

    #[test]
    fn a_day_of_the_reference_year_keeps_its_own_signals() {
        let data = Dataset::embedded().unwrap();
        let d = day("2024-01-15");
        let (signals, sources) = day_signals(&data, &d, &TwinSettings::default());
        assert!(Arc::ptr_eq(&signals, &data.signals));
        assert!(sources.price.contains("2024-01-15"), "{sources:?}");
        assert!(sources.weather.contains("January 15"), "{sources:?}");
    }

    #[test]
    fn another_year_takes_the_same_weekday_and_local_hour_of_the_reference_week() {
        let data = Dataset::embedded().unwrap();
        let tz = parse_time_zone("Europe/Stockholm").unwrap();
        // Thursday 2026-12-17 → Thursday 2024-12-19; 18:00 local on both.
        let d = day("2026-12-17");
        let (signals, sources) = day_signals(&data, &d, &TwinSettings::default());
        assert!(sources.price.contains("2024-12-19"), "{sources:?}");
        let at = |date: &str, hour: u32| {
            let local = date
                .parse::<NaiveDate>()
                .unwrap()
                .and_hms_opt(hour, 0, 0)
                .unwrap();
            tz.from_local_datetime(&local)
                .single()
                .unwrap()
                .with_timezone(&chrono::Utc)
        };
        let twin_s = calendar::seconds_of(at("2026-12-17", 18)) - d.shift_days * 86_400;
        let reference_s = calendar::seconds_of(at("2024-12-19", 18));
        assert_eq!(
            signals.price_sek_per_kwh(twin_s as f64),
            data.signals.price_sek_per_kwh(reference_s as f64)
        );
        assert_eq!(
            signals.co2_g_per_kwh(twin_s as f64),
            data.signals.co2_g_per_kwh(reference_s as f64)
        );
        assert_ne!(
            signals.price_sek_per_kwh(twin_s as f64),
            data.signals.price_sek_per_kwh(twin_s as f64),
            "not the 2024-12-17 price"
        );
    }
}
