//! The simulation calendar: one clock on which the typical-year weather, the 2024 prices and the
//! 2023 CO₂ series are aligned.
//!
//! Simulation time is seconds since **2024-01-01T00:00:00+01:00** (= 2023-12-31T23:00:00Z), counted
//! in absolute time. It is displayed in the weather file's own zone, UTC+01:00 (Swedish standard
//! time, no daylight saving), so "a day" of the simulation calendar is a UTC+01:00 day. The data
//! cover the whole leap year 2024: 366 days, 8784 hours. How each series is mapped onto this
//! clock is described in `docs/model.md` ("Data alignment").

use chrono::{DateTime, Datelike, Duration, FixedOffset, NaiveDate, TimeZone, Timelike, Utc};

/// Length of the calendar in hours (leap year 2024).
pub const HOURS: usize = 8784;
/// Length of the calendar in seconds.
pub const SECONDS: i64 = HOURS as i64 * 3600;
/// Offset of the simulation clock's display zone from UTC, in seconds (UTC+01:00).
pub const DISPLAY_OFFSET_S: i32 = 3600;

/// The zone in which simulation times are displayed and dates are read.
pub fn display_zone() -> FixedOffset {
    FixedOffset::east_opt(DISPLAY_OFFSET_S).expect("UTC+1 is a valid offset")
}

/// The instant at simulation time zero.
pub fn epoch() -> DateTime<Utc> {
    Utc.with_ymd_and_hms(2023, 12, 31, 23, 0, 0)
        .single()
        .expect("valid instant")
}

/// Simulation seconds of an absolute instant (may lie outside the calendar).
pub fn seconds_of(instant: DateTime<Utc>) -> i64 {
    (instant - epoch()).num_seconds()
}

/// The absolute instant of a simulation time.
pub fn instant_of(sim_s: i64) -> DateTime<Utc> {
    epoch() + Duration::seconds(sim_s)
}

/// The instant of a simulation time in the display zone (UTC+01:00).
pub fn display_time(sim_s: i64) -> DateTime<FixedOffset> {
    instant_of(sim_s).with_timezone(&display_zone())
}

/// Simulation seconds at the start (00:00 UTC+01:00) of a calendar date.
pub fn seconds_of_date(date: NaiveDate) -> i64 {
    let start = NaiveDate::from_ymd_opt(2024, 1, 1).expect("valid date");
    (date - start).num_days() * 86_400
}

/// Index of the day of the 365-day typical weather year that stands for a day of 2024.
///
/// The typical year has no 29 February: that day repeats 28 February, and every later day of
/// 2024 uses the typical-year day of the same month and day of month.
pub fn typical_year_day(day_of_year_2024: u32) -> u32 {
    const FEB_29: u32 = 59; // zero-based day of year of 2024-02-29
    match day_of_year_2024 {
        d if d < FEB_29 => d,
        FEB_29 => FEB_29 - 1,
        d => d - 1,
    }
}

/// Zero-based index of the hour of the typical weather year used for simulation hour `hour`.
pub fn weather_row(hour: usize) -> usize {
    let t = display_time(hour as i64 * 3600);
    let day = typical_year_day(t.ordinal0());
    day as usize * 24 + t.hour() as usize
}

/// Zero-based row of the 2023 hourly UTC CO₂ series used for simulation hour `hour`: the 2023
/// hour with the same UTC month, day and hour (29 February 2024 repeats 28 February).
pub fn co2_row(hour: usize) -> usize {
    let t = instant_of(hour as i64 * 3600);
    // The UTC day of year in 2023 terms: days before the leap day are the same, the leap day
    // repeats 28 February, later days shift by one; the first hour lies in 2023 already.
    let day_2023 = if t.year() == 2023 {
        t.ordinal0()
    } else {
        typical_year_day(t.ordinal0())
    };
    day_2023 as usize * 24 + t.hour() as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epoch_is_local_midnight() {
        assert_eq!(display_time(0).to_rfc3339(), "2024-01-01T00:00:00+01:00");
        assert_eq!(
            display_time(SECONDS).to_rfc3339(),
            "2025-01-01T00:00:00+01:00"
        );
    }

    #[test]
    fn leap_day_repeats_february_28() {
        // 2024-02-29 10:00 (UTC+1) is simulation hour 59*24+10.
        assert_eq!(weather_row(59 * 24 + 10), 58 * 24 + 10);
        assert_eq!(weather_row(58 * 24 + 10), 58 * 24 + 10);
        // 1 March 2024 is day 60 of 2024 and day 59 of the typical year.
        assert_eq!(weather_row(60 * 24), 59 * 24);
        assert_eq!(weather_row(HOURS - 1), 8759);
    }

    #[test]
    fn co2_rows_follow_utc() {
        // Simulation hour 0 is 2023-12-31T23:00Z, the last row of 2023.
        assert_eq!(co2_row(0), 8759);
        // Simulation hour 1 is 2024-01-01T00:00Z.
        assert_eq!(co2_row(1), 0);
        assert_eq!(co2_row(HOURS - 1), 8758);
    }

    #[test]
    fn dates_map_to_seconds() {
        let d = NaiveDate::from_ymd_opt(2024, 4, 1).unwrap();
        assert_eq!(seconds_of_date(d), 91 * 86_400);
    }
}
