//! ISPs of a local day: UFTP numbers the ISPs of `Period` (a date in `TimeZone`) from 1, so a
//! daylight-saving day has 92 or 100 quarter-hours. Everything is mapped to absolute simulation
//! seconds here, once.

use chrono::{NaiveDate, TimeZone};
use chrono_tz::Tz;
use heatflex_house::calendar;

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
}

impl IspDay {
    /// The day `period` in `tz` with ISPs of `isp_s` seconds; `None` when local midnight does not
    /// exist or is ambiguous in that zone.
    pub fn new(period: NaiveDate, tz: Tz, isp_s: i64) -> Option<Self> {
        let midnight = |d: NaiveDate| {
            tz.from_local_datetime(&d.and_hms_opt(0, 0, 0)?)
                .single()
                .map(|t| calendar::seconds_of(t.with_timezone(&chrono::Utc)))
        };
        let start_s = midnight(period)?;
        let end_s = midnight(period.succ_opt()?)?;
        Some(Self {
            start_s,
            end_s,
            isp_s,
        })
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
