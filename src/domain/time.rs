//! ISPs of a local day: UFTP numbers the ISPs of `Period` (a date in `TimeZone`) from 1, so a
//! daylight-saving day has 92 or 100 quarter-hours. The day's instants are real (any date, any
//! zone UFTP admits); the twin simulates them on the reference calendar (the year 2024 of the
//! data), shifted by whole days onto the same month and day, so the weather is the typical year's
//! for that day of the year. Everything is mapped to simulation seconds here, once.

use chrono::{Datelike, NaiveDate, TimeZone, Weekday};
use chrono_tz::Tz;
use heatflex_house::calendar;

/// The instant local day `day` starts in `tz`, if its midnight exists once there.
pub fn local_midnight(tz: Tz, day: NaiveDate) -> Option<chrono::DateTime<chrono::Utc>> {
    tz.from_local_datetime(&day.and_hms_opt(0, 0, 0)?)
        .single()
        .map(|t| t.with_timezone(&chrono::Utc))
}

/// ISP durations heatflex accepts.
pub const SUPPORTED_DURATIONS: [&str; 4] = ["PT15M", "PT30M", "PT60M", "PT1H"];

/// Parses an ISO-8601 ISP duration (`PT15M`, `PT30M`, `PT60M`/`PT1H`) to seconds.
pub fn parse_isp_duration(text: &str) -> Option<i64> {
    IspDuration::parse(text).map(IspDuration::seconds)
}

/// The length of an ISP, one of those heatflex accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct IspDuration(i64);

impl IspDuration {
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "PT15M" => Some(Self(900)),
            "PT30M" => Some(Self(1800)),
            "PT60M" | "PT1H" => Some(Self(3600)),
            _ => None,
        }
    }

    pub fn seconds(self) -> i64 {
        self.0
    }

    /// The length in hours (to turn power over an ISP into energy).
    pub fn hours(self) -> f64 {
        self.0 as f64 / 3600.0
    }
}

/// The year of the reference calendar (weather, prices and CO₂ of the shipped data).
pub const REFERENCE_YEAR: i32 = 2024;

/// Parses a time zone (IANA name, the UFTP pattern `(Africa|America|Australia|Europe|Pacific)/…`).
pub fn parse_time_zone(text: &str) -> Option<Tz> {
    let continent = text.split('/').next()?;
    if !["Africa", "America", "Australia", "Europe", "Pacific"].contains(&continent) {
        return None;
    }
    text.parse().ok()
}

/// The ISPs of one local day.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IspDay {
    /// Simulation seconds of the day's local midnight.
    pub start_s: i64,
    /// Simulation seconds of the next local midnight.
    pub end_s: i64,
    pub isp_s: i64,
    /// The requested local date.
    pub date: NaiveDate,
    /// Whole days between the real instants and the simulation calendar: a real instant is
    /// `calendar::instant_of(sim_s) + shift_days` days.
    pub shift_days: i64,
}

impl IspDay {
    /// The day `period` in `tz` with ISPs of `isp_s` seconds; `None` when local midnight does not
    /// exist or is ambiguous in that zone.
    ///
    /// The day is simulated on the reference calendar's day of the same month and day (29 February
    /// stays 29 February: the reference year is a leap year). A day whose instants would fall off
    /// the calendar's ends (1 January or 31 December in a zone far from UTC+01:00) is moved one
    /// day inwards.
    pub fn new(period: NaiveDate, tz: Tz, isp_s: i64) -> Option<Self> {
        let midnight = |d: NaiveDate| local_midnight(tz, d).map(calendar::seconds_of);
        let (real_start_s, real_end_s) = (midnight(period)?, midnight(period.succ_opt()?)?);
        let reference = NaiveDate::from_ymd_opt(REFERENCE_YEAR, period.month(), period.day())?;
        let mut shift_days = (period - reference).num_days();
        if real_start_s - shift_days * 86_400 < 0 {
            shift_days -= 1;
        }
        if real_end_s - shift_days * 86_400 > calendar::SECONDS {
            shift_days += 1;
        }
        Some(Self {
            start_s: real_start_s - shift_days * 86_400,
            end_s: real_end_s - shift_days * 86_400,
            isp_s,
            date: period,
            shift_days,
        })
    }

    /// The real instant of a simulation time of this day's twin.
    pub fn instant_of(&self, sim_s: i64) -> chrono::DateTime<chrono::Utc> {
        calendar::instant_of(sim_s) + chrono::Duration::days(self.shift_days)
    }

    /// The simulation time of a real instant on this day's twin (the inverse of
    /// [`IspDay::instant_of`]).
    pub fn sim_s_of(&self, instant: chrono::DateTime<chrono::Utc>) -> i64 {
        calendar::seconds_of(instant) - self.shift_days * 86_400
    }

    /// Number of ISPs in the day (92/96/100 quarter-hours around DST changes).
    pub fn count(&self) -> usize {
        ((self.end_s - self.start_s) / self.isp_s) as usize
    }

    /// Simulation seconds at the start of ISP `number` (1-based).
    pub fn isp_start_s(&self, number: usize) -> i64 {
        self.start_s + (number as i64 - 1) * self.isp_s
    }

    /// Whether the whole day lies inside the data.
    pub fn inside_data(&self) -> bool {
        self.start_s >= 0 && self.end_s <= calendar::SECONDS
    }
}

/// The reference day whose day-ahead prices and CO₂ intensities stand for `date` when none were
/// submitted: the day of the reference year with the same ISO weekday in the same ISO week (week
/// 53 uses week 52), so that weekday and season patterns match; a date of the reference year is
/// its own reference.
pub fn reference_signal_date(date: NaiveDate) -> NaiveDate {
    if date.year() == REFERENCE_YEAR {
        return date;
    }
    let week = date.iso_week().week().min(52);
    NaiveDate::from_isoywd_opt(REFERENCE_YEAR, week, date.weekday())
        .or_else(|| NaiveDate::from_isoywd_opt(REFERENCE_YEAR, 52, Weekday::Sun))
        .expect("week 52 of the reference year exists")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dst_days_have_92_and_100_quarter_hours() {
        let tz = parse_time_zone("Europe/Stockholm").unwrap();
        let d = |s: &str| s.parse::<NaiveDate>().unwrap();
        assert_eq!(IspDay::new(d("2024-01-15"), tz, 900).unwrap().count(), 96);
        assert_eq!(IspDay::new(d("2024-03-31"), tz, 900).unwrap().count(), 92);
        assert_eq!(IspDay::new(d("2024-10-27"), tz, 900).unwrap().count(), 100);
        assert_eq!(IspDay::new(d("2024-10-27"), tz, 3600).unwrap().count(), 25);
        // 2024-01-01 00:00 Stockholm is the simulation calendar's t = 0.
        let jan1 = IspDay::new(d("2024-01-01"), tz, 900).unwrap();
        assert_eq!(jan1.start_s, 0);
        // A summer day starts an hour earlier on the UTC+01:00 calendar.
        let june = IspDay::new(d("2024-06-01"), tz, 900).unwrap();
        assert_eq!(june.start_s % 86_400, 86_400 - 3600);
    }

    #[test]
    fn any_date_maps_onto_the_reference_calendar_with_its_own_isps() {
        let d = |s: &str| s.parse::<NaiveDate>().unwrap();
        let sthlm = parse_time_zone("Europe/Stockholm").unwrap();
        let ams = parse_time_zone("Europe/Amsterdam").unwrap();
        // 2026-12-17 is simulated on 2024-12-17, 730 days earlier, at the same instants of day.
        let day = IspDay::new(d("2026-12-17"), sthlm, 900).unwrap();
        let reference = IspDay::new(d("2024-12-17"), sthlm, 900).unwrap();
        assert_eq!(
            (day.start_s, day.end_s),
            (reference.start_s, reference.end_s)
        );
        assert_eq!(day.shift_days, 730);
        assert_eq!(
            day.instant_of(day.start_s).to_rfc3339(),
            "2026-12-16T23:00:00+00:00"
        );
        // DST days of 2026 (29 March, 25 October) have 92 and 100 ISPs in both zones, although
        // the same dates of 2024 were ordinary days.
        for tz in [sthlm, ams] {
            assert_eq!(IspDay::new(d("2026-03-29"), tz, 900).unwrap().count(), 92);
            assert_eq!(IspDay::new(d("2026-10-25"), tz, 900).unwrap().count(), 100);
        }
        // Leap day and the calendar's ends.
        assert_eq!(
            IspDay::new(d("2028-02-29"), sthlm, 3600).unwrap().count(),
            24
        );
        let ny = parse_time_zone("America/New_York").unwrap();
        let dec31 = IspDay::new(d("2027-12-31"), ny, 900).unwrap();
        assert!(dec31.inside_data(), "moved inwards: {dec31:?}");
        assert_eq!(dec31.count(), 96);
        assert!(
            IspDay::new(d("2027-01-01"), sthlm, 900)
                .unwrap()
                .inside_data()
        );
    }

    #[test]
    fn reference_signal_dates_keep_weekday_and_week() {
        let d = |s: &str| s.parse::<NaiveDate>().unwrap();
        // Thursday of ISO week 51.
        assert_eq!(reference_signal_date(d("2026-12-17")), d("2024-12-19"));
        assert_eq!(reference_signal_date(d("2024-01-15")), d("2024-01-15"));
        // 2026-12-31 is Thursday of ISO week 53: week 52 of 2024.
        assert_eq!(reference_signal_date(d("2026-12-31")), d("2024-12-26"));
        for date in [d("2025-06-01"), d("2027-01-01"), d("2030-03-04")] {
            let r = reference_signal_date(date);
            assert_eq!((r.year(), r.weekday()), (2024, date.weekday()));
        }
    }

    #[test]
    fn zones_and_durations() {
        assert!(parse_time_zone("UTC").is_none());
        assert!(parse_time_zone("Europe/Nowhere").is_none());
        assert!(parse_time_zone("Europe/Amsterdam").is_some());
        assert_eq!(parse_isp_duration("PT15M"), Some(900));
        assert_eq!(parse_isp_duration("PT5M"), None);
        assert_eq!(
            IspDuration::parse("PT1H").map(IspDuration::hours),
            Some(1.0)
        );
    }
}
