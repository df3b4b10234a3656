//! The outside signals of a twin's day: the weather of the reference calendar's day with the same
//! month and day (the typical year, by day of year), and prices and CO₂ intensities by the hour.
//! For a date of another year, each real hour takes the reference year's value of the same local
//! hour on the reference day (`domain::time::reference_signal_date`: same ISO weekday and week),
//! so that a Tuesday evening peak stays a Tuesday evening peak. Which source was used is stated on
//! every D-prognosis and offer.

use std::sync::Arc;

use chrono::{Datelike, NaiveDate, TimeZone, Timelike};
use chrono_tz::Tz;
use heatflex_house::data::PriceHour;
use heatflex_house::{Dataset, Signals, WeatherSeries, calendar};

use crate::domain::IspDay;
use crate::domain::records::SignalSources;
use crate::domain::signals::SubmittedSignals;
use crate::domain::time::reference_signal_date;
use crate::domain::weather::{SubmittedWeather, WeatherKind, WeatherLocation, submitted_hour};
use crate::flex::offers::RESTORE_SIGNALS_S;

use super::twin::TwinSettings;

/// The day-ahead market zone of the reference series, and the zone its local days are read in.
pub const REFERENCE_ZONE: &str = "SE3";
pub const REFERENCE_ZONE_TIME: Tz = chrono_tz::Europe::Stockholm;

/// What a twin's day reads from outside the house: its prices and CO₂ intensities, and its
/// weather.
#[derive(Debug, Clone)]
pub struct DayOutside {
    pub signals: Arc<Signals>,
    pub weather: Arc<WeatherSeries>,
}

/// The local days (of the reference zone) a twin of `day` reads: warm-up, day, the longest
/// horizon after it and the day whose prices value what an option still owes at its end.
pub fn horizon_dates(day: &IspDay, settings: &TwinSettings) -> (NaiveDate, NaiveDate) {
    let (first_s, last_s) = horizon_seconds(day, settings);
    let date = |s: i64| {
        day.instant_of(s)
            .with_timezone(&REFERENCE_ZONE_TIME)
            .date_naive()
    };
    (date(first_s), date(last_s))
}

fn horizon_seconds(day: &IspDay, settings: &TwinSettings) -> (i64, i64) {
    (
        (day.start_s - settings.warmup_days * 86_400).max(0),
        (day.end_s + settings.rebound_s.max(settings.max_horizon_s) + RESTORE_SIGNALS_S)
            .min(calendar::SECONDS),
    )
}

/// The signals of `day`'s twin (warm-up, day, horizon and the valuation's day after it), and
/// where they came from: each hour
/// takes what the aggregator submitted for that hour of its local day in `zone`, else the
/// reference series by the rule of this module.
pub fn day_signals(
    data: &Dataset,
    day: &IspDay,
    settings: &TwinSettings,
    zone: &str,
    submitted: &[SubmittedSignals],
) -> (Arc<Signals>, SignalSources) {
    let tz = REFERENCE_ZONE_TIME;
    let weather = typical_weather(day);
    let reference = reference_signal_date(day.date);
    let rule = if reference == day.date {
        format!("reference series of {reference} ({REFERENCE_ZONE})")
    } else {
        format!(
            "reference series of {reference} ({REFERENCE_ZONE}, the same ISO weekday and week of {})",
            reference.year()
        )
    };
    if day.shift_days == 0 && submitted.is_empty() {
        let sources = SignalSources {
            weather,
            price: rule.clone(),
            co2: rule,
        };
        return (Arc::clone(&data.signals), sources);
    }
    let (first_s, last_s) = horizon_seconds(day, settings);
    let hours = (first_s / 3600) as usize..(last_s as usize).div_ceil(3600);
    let day_hours = (day.start_s / 3600) as usize..(day.end_s / 3600) as usize;
    let (mut price_given, mut co2_given) = (0, 0);
    let signals = data.signals.remapped(|h| {
        if !hours.contains(&h) {
            return None;
        }
        let real = day.instant_of(h as i64 * 3600).with_timezone(&tz);
        let date = real.date_naive();
        let mut signal = data.signals.hour(reference_hour(tz, date, real.hour()));
        if let Some(given) = submitted.iter().find(|s| s.date == date) {
            let index = hour_index(tz, date, real.with_timezone(&chrono::Utc));
            if let Some(p) = given.price_sek_per_kwh.get(index) {
                // Submitted prices are in SEK only; the EUR column is not used by the twin.
                signal.price = PriceHour {
                    sek_per_kwh: *p,
                    eur_per_mwh: f64::NAN,
                };
                price_given += usize::from(day_hours.contains(&h));
            }
            if let Some(c) = given.co2_g_per_kwh.as_ref().and_then(|c| c.get(index)) {
                signal.co2_g_per_kwh = *c;
                co2_given += usize::from(day_hours.contains(&h));
            }
        }
        Some(signal)
    });
    let source = |given: usize| match given {
        0 => rule.clone(),
        n if n == day_hours.len() => format!("submitted ({zone}) for every hour of the day"),
        n => format!(
            "submitted ({zone}) for {n} of the day's {} hours, the others from the {rule}",
            day_hours.len()
        ),
    };
    let sources = SignalSources {
        weather,
        price: source(price_given),
        co2: source(co2_given),
    };
    (Arc::new(signals), sources)
}

/// The source of a day's weather that nobody submitted.
fn typical_weather(day: &IspDay) -> String {
    let weather_date = calendar::display_time((day.start_s + day.end_s) / 2).date_naive();
    format!(
        "typical year (IWEC Stockholm Arlanda) of {} {}",
        weather_date.format("%B"),
        weather_date.day()
    )
}

/// The weather of `day`'s twin and where it came from: each hour of the twin's days takes the
/// observation submitted for that hour of its local day at `location`, else the forecast, else
/// the typical year (`heatflex_house::WeatherSeries::with_given_hours` says what an hour's values
/// stand for). Only the shipped typical year exists: a location elsewhere falls back to it too.
pub fn day_weather(
    data: &Dataset,
    day: &IspDay,
    settings: &TwinSettings,
    location: &WeatherLocation,
    submitted: &[SubmittedWeather],
) -> (Arc<WeatherSeries>, String) {
    let typical = typical_weather(day);
    if submitted.is_empty() {
        return (Arc::clone(&data.weather), typical);
    }
    let tz = location.tz();
    let (first_s, last_s) = horizon_seconds(day, settings);
    let hours = (first_s / 3600) as usize..(last_s as usize).div_ceil(3600);
    let day_hours = (day.start_s / 3600) as usize..(day.end_s / 3600) as usize;
    let (mut observed, mut forecast) = (0, 0);
    let mut forecast_hours = Vec::new();
    let site = (location.latitude_deg, location.longitude_deg);
    let series = data.weather.with_given_hours(site, |h| {
        if !hours.contains(&h) {
            return None;
        }
        let start = day.instant_of(h as i64 * 3600);
        let (given, index) = submitted_hour(submitted, tz, start)?;
        if given.kind == WeatherKind::Forecast {
            forecast_hours.push(h);
        }
        if day_hours.contains(&h) {
            match given.kind {
                WeatherKind::Observed => observed += 1,
                WeatherKind::Forecast => forecast += 1,
            }
        }
        Some((
            start + chrono::Duration::minutes(30),
            given.given_hour(index),
        ))
    });
    let total = day_hours.len();
    let at = &location.name;
    let source = match (observed, forecast) {
        (0, 0) => typical,
        (n, 0) if n == total => format!("observed at {at} for every hour of the day"),
        (0, n) if n == total => format!("forecast for {at} for every hour of the day"),
        (o, f) => {
            let mut parts = Vec::new();
            if o > 0 {
                parts.push(format!("observed at {at} for {o}"));
            }
            if f > 0 {
                parts.push(format!("forecast for {at} for {f}"));
            }
            let rest = if o + f < total {
                format!(", the others from the {typical}")
            } else {
                String::new()
            };
            format!("{} of the day's {total} hours{rest}", parts.join(", "))
        }
    };
    (
        Arc::new(series.marking_forecast_hours(forecast_hours)),
        source,
    )
}

/// Hours from local midnight of `date` in `tz` to `instant` (counting real hours across DST).
fn hour_index(tz: Tz, date: NaiveDate, instant: chrono::DateTime<chrono::Utc>) -> usize {
    let midnight = tz
        .from_local_datetime(&date.and_hms_opt(0, 0, 0).expect("midnight"))
        .earliest()
        .map(|t| t.with_timezone(&chrono::Utc))
        .unwrap_or(instant);
    ((instant - midnight).num_seconds().max(0) / 3600) as usize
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
        let (signals, sources) = day_signals(&data, &d, &TwinSettings::default(), "SE3", &[]);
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
        let (signals, sources) = day_signals(&data, &d, &TwinSettings::default(), "SE3", &[]);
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

    #[test]
    fn submitted_hours_replace_the_reference_and_the_sources_count_them() {
        let data = Dataset::embedded().unwrap();
        let tz = parse_time_zone("Europe/Stockholm").unwrap();
        let date: NaiveDate = "2026-12-17".parse().unwrap();
        let prices: Vec<f64> = (0..24).map(|h| h as f64).collect();
        let given = SubmittedSignals::new("SE3", date, &prices, None, String::new()).unwrap();
        let d = day("2026-12-17");
        let settings = TwinSettings::default();
        let (signals, sources) =
            day_signals(&data, &d, &settings, "SE3", std::slice::from_ref(&given));
        assert_eq!(sources.price, "submitted (SE3) for every hour of the day");
        assert!(
            sources.co2.starts_with("reference series of 2024-12-19"),
            "{sources:?}"
        );
        let local_18 = tz
            .from_local_datetime(&date.and_hms_opt(18, 0, 0).unwrap())
            .single()
            .unwrap();
        let sim_s =
            calendar::seconds_of(local_18.with_timezone(&chrono::Utc)) - d.shift_days * 86_400;
        assert_eq!(signals.price_sek_per_kwh(sim_s as f64), 18.0);
        // A New York day spans two Stockholm days: only the hours of the submitted one count.
        let ny = IspDay::new(date, parse_time_zone("America/New_York").unwrap(), 900).unwrap();
        let (_, sources) = day_signals(&data, &ny, &settings, "SE3", &[given]);
        assert!(
            sources
                .price
                .starts_with("submitted (SE3) for 18 of the day's 24 hours"),
            "{sources:?}"
        );
    }

    /// The hours of a submitted forecast are marked as such in the twin's weather (a planning
    /// controller takes them as they are); an observation's hours are not.
    #[test]
    fn a_submitted_forecast_marks_its_hours_and_an_observation_does_not() {
        use crate::domain::weather::{
            HourlyWeather, SubmittedWeather, WeatherKind, WeatherLocation,
        };
        let data = Dataset::embedded().unwrap();
        let location = WeatherLocation::shipped();
        let settings = TwinSettings::default();
        let submitted = |date: &str, kind| SubmittedWeather {
            location: location.name.clone(),
            date: date.parse().unwrap(),
            kind,
            hours: HourlyWeather {
                outdoor_c: vec![-7.0; 24],
                ghi_w_m2: vec![0.0; 24],
                dni_w_m2: None,
                dhi_w_m2: None,
            },
            updated_at: String::new(),
        };
        let d = day("2026-12-17");
        let forecast = [submitted("2026-12-17", WeatherKind::Forecast)];
        let (series, _) = day_weather(&data, &d, &settings, &location, &forecast);
        let first = (d.start_s / 3600) as usize;
        assert_eq!(
            series.forecast_hours().len(),
            24,
            "{:?}",
            series.forecast_hours()
        );
        assert_eq!(series.forecast_hours()[0], first);
        let observed = [submitted("2026-12-17", WeatherKind::Observed)];
        let (series, source) = day_weather(&data, &d, &settings, &location, &observed);
        assert!(series.forecast_hours().is_empty());
        assert!(source.starts_with("observed at"), "{source}");
    }
}
