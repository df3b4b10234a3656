//! Weather an aggregator submits for a local day of a weather location, as forecast or as
//! observed, and the locations themselves. Checked when made: one value per hour of the local day
//! (23, 24 or 25 on DST days), each within physical bounds.
//!
//! Hour convention (stated in docs/model.md): value `i` belongs to the hour that starts `i` hours
//! after local midnight. The temperature is the instantaneous value at that start (what forecast
//! services give for a valid time); the irradiances are means over the hour from that start
//! (interval-start labelling; data labelled by the hour's end move one place earlier).

use chrono::{NaiveDate, TimeZone};
use chrono_tz::Tz;

use super::signals::hours_of_day;
use super::time::parse_time_zone;

/// The location every building has unless it names another: the station of the shipped typical
/// year (IWEC, WMO 024600), coordinates from its EPW header.
pub const SHIPPED_LOCATION: &str = "stockholm-arlanda";
pub const SHIPPED_LATITUDE_DEG: f64 = 59.65;
pub const SHIPPED_LONGITUDE_DEG: f64 = 17.95;
pub const SHIPPED_TIME_ZONE: &str = "Europe/Stockholm";

/// Plausible outdoor temperatures (°C): the Swedish record low is −52.6 °C, the high 38 °C.
pub const OUTDOOR_RANGE_C: (f64, f64) = (-60.0, 50.0);
/// Plausible hourly mean irradiances (W/m²): none exceeds the solar constant (1367 W/m²) by
/// more than a cloud-enhancement margin.
pub const IRRADIANCE_RANGE_W_M2: (f64, f64) = (0.0, 1400.0);

/// A field of a submission that is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{detail}")]
pub struct WeatherError {
    pub field: String,
    pub detail: String,
}

fn refused(field: impl Into<String>, detail: impl Into<String>) -> WeatherError {
    WeatherError {
        field: field.into(),
        detail: detail.into(),
    }
}

/// Where weather was measured or forecast: coordinates for the sun, a zone for the local days.
#[derive(Debug, Clone, PartialEq)]
pub struct WeatherLocation {
    pub name: String,
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    pub time_zone: String,
    /// `true` for the shipped location (it cannot be changed).
    pub shipped: bool,
    pub updated_at: String,
}

impl WeatherLocation {
    /// The shipped location.
    pub fn shipped() -> Self {
        Self {
            name: SHIPPED_LOCATION.to_owned(),
            latitude_deg: SHIPPED_LATITUDE_DEG,
            longitude_deg: SHIPPED_LONGITUDE_DEG,
            time_zone: SHIPPED_TIME_ZONE.to_owned(),
            shipped: true,
            updated_at: String::new(),
        }
    }

    /// A checked location of an account.
    pub fn new(
        name: &str,
        latitude_deg: f64,
        longitude_deg: f64,
        time_zone: &str,
        updated_at: String,
    ) -> Result<Self, WeatherError> {
        check_location_name(name)?;
        if name == SHIPPED_LOCATION {
            return Err(refused(
                "name",
                format!("`{SHIPPED_LOCATION}` is the shipped location and cannot be changed"),
            ));
        }
        if !latitude_deg.is_finite() || !(-90.0..=90.0).contains(&latitude_deg) {
            return Err(refused(
                "latitude_deg",
                format!("{latitude_deg} is outside -90..90"),
            ));
        }
        if !longitude_deg.is_finite() || !(-180.0..=180.0).contains(&longitude_deg) {
            return Err(refused(
                "longitude_deg",
                format!("{longitude_deg} is outside -180..180"),
            ));
        }
        if parse_time_zone(time_zone).is_none() {
            return Err(refused(
                "time_zone",
                format!("time zone `{time_zone}` is not supported"),
            ));
        }
        Ok(Self {
            name: name.to_owned(),
            latitude_deg,
            longitude_deg,
            time_zone: time_zone.to_owned(),
            shipped: false,
            updated_at,
        })
    }

    /// The zone its local days are read in.
    pub fn tz(&self) -> Tz {
        parse_time_zone(&self.time_zone).unwrap_or(chrono_tz::Europe::Stockholm)
    }
}

/// Location names: lower-case letters, digits and dashes, 1..64, starting with a letter or digit.
pub fn check_location_name(name: &str) -> Result<(), WeatherError> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && name
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        && !name.starts_with('-');
    if ok {
        Ok(())
    } else {
        Err(refused(
            "name",
            format!("`{name}` is not a location name (a-z, 0-9 and -, 1..64 characters)"),
        ))
    }
}

/// Forecast or observation: both are kept for a day; an observation wins where both exist.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WeatherKind {
    Forecast,
    Observed,
}

impl WeatherKind {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Forecast => "forecast",
            Self::Observed => "observed",
        }
    }

    pub fn parse(text: &str) -> Result<Self, WeatherError> {
        match text {
            "forecast" => Ok(Self::Forecast),
            "observed" => Ok(Self::Observed),
            other => Err(refused(
                "kind",
                format!("`{other}` is not a weather kind (forecast or observed)"),
            )),
        }
    }
}

/// The hourly values of a submitted day, per hour from local midnight.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HourlyWeather {
    pub outdoor_c: Vec<f64>,
    pub ghi_w_m2: Vec<f64>,
    /// Direct normal and diffuse horizontal irradiance, given together or not at all.
    pub dni_w_m2: Option<Vec<f64>>,
    pub dhi_w_m2: Option<Vec<f64>>,
}

/// A checked day of weather of one kind at one location.
#[derive(Debug, Clone, PartialEq)]
pub struct SubmittedWeather {
    pub location: String,
    pub date: NaiveDate,
    pub kind: WeatherKind,
    pub hours: HourlyWeather,
    pub updated_at: String,
}

fn series(
    field: &str,
    values: &[f64],
    hours: usize,
    (lo, hi): (f64, f64),
) -> Result<(), WeatherError> {
    if values.len() != hours {
        return Err(refused(
            field,
            format!(
                "{} values: the day has {hours} local hours (one value per hour from local midnight)",
                values.len()
            ),
        ));
    }
    for (i, v) in values.iter().enumerate() {
        if !v.is_finite() || *v < lo || *v > hi {
            return Err(refused(
                format!("{field}[{i}]"),
                format!("{v} is outside {lo}..{hi}"),
            ));
        }
    }
    Ok(())
}

impl SubmittedWeather {
    /// A checked day of `location` (its local day `date`). An observation is of a day that has
    /// begun at `today` (the location's local date now); a forecast may be of any day.
    pub fn new(
        location: &WeatherLocation,
        date: NaiveDate,
        kind: WeatherKind,
        hours: HourlyWeather,
        today: NaiveDate,
        updated_at: String,
    ) -> Result<Self, WeatherError> {
        if kind == WeatherKind::Observed && date > today {
            return Err(refused(
                "date",
                format!(
                    "{date} has not begun at {} ({today}): it can be forecast, not observed",
                    location.name
                ),
            ));
        }
        let n = hours_of_day(date, location.tz())
            .ok_or_else(|| refused("date", format!("{date} has no local midnight")))?;
        series("outdoor_c", &hours.outdoor_c, n, OUTDOOR_RANGE_C)?;
        series("ghi_w_m2", &hours.ghi_w_m2, n, IRRADIANCE_RANGE_W_M2)?;
        match (&hours.dni_w_m2, &hours.dhi_w_m2) {
            (None, None) => {}
            (Some(dni), Some(dhi)) => {
                series("dni_w_m2", dni, n, IRRADIANCE_RANGE_W_M2)?;
                series("dhi_w_m2", dhi, n, IRRADIANCE_RANGE_W_M2)?;
                // Diffuse is part of global; a margin for the sensors' own errors.
                for (i, (d, g)) in dhi.iter().zip(&hours.ghi_w_m2).enumerate() {
                    if *d > g * 1.1 + 10.0 {
                        return Err(refused(
                            format!("dhi_w_m2[{i}]"),
                            format!("diffuse {d} W/m² exceeds the global {g} W/m²"),
                        ));
                    }
                }
            }
            (Some(_), None) => {
                return Err(refused(
                    "dhi_w_m2",
                    "give the diffuse irradiance with the direct one (or neither: global is split by Erbs et al.)",
                ));
            }
            (None, Some(_)) => {
                return Err(refused(
                    "dni_w_m2",
                    "give the direct irradiance with the diffuse one (or neither: global is split by Erbs et al.)",
                ));
            }
        }
        Ok(Self {
            location: location.name.clone(),
            date,
            kind,
            hours,
            updated_at,
        })
    }

    /// Direct normal and diffuse horizontal irradiance of every hour, and how they were had:
    /// as submitted, or split from the global irradiance by Erbs et al. with the sun at the middle
    /// of each hour at `location` (what the twin takes, `heatflex_house::weather::erbs_split_at`).
    pub fn beam_and_diffuse(&self, location: &WeatherLocation) -> (Vec<f64>, Vec<f64>, bool) {
        if let (Some(dni), Some(dhi)) = (&self.hours.dni_w_m2, &self.hours.dhi_w_m2) {
            return (dni.clone(), dhi.clone(), false);
        }
        let tz = location.tz();
        let midnight = tz
            .from_local_datetime(&self.date.and_hms_opt(0, 0, 0).expect("midnight"))
            .earliest()
            .map(|t| t.with_timezone(&chrono::Utc));
        let site = (location.latitude_deg, location.longitude_deg);
        let (dni, dhi) = self
            .hours
            .ghi_w_m2
            .iter()
            .enumerate()
            .map(|(i, ghi)| match midnight {
                Some(m) => {
                    let mid = m + chrono::Duration::minutes(60 * i as i64 + 30);
                    heatflex_house::weather::erbs_split_at(*ghi, mid, site)
                }
                None => (0.0, *ghi),
            })
            .unzip();
        (dni, dhi, true)
    }

    /// The given direct normal and diffuse irradiance of local hour `i`, if any.
    pub fn beam_diffuse(&self, i: usize) -> Option<(f64, f64)> {
        let dni = self.hours.dni_w_m2.as_ref()?.get(i)?;
        let dhi = self.hours.dhi_w_m2.as_ref()?.get(i)?;
        Some((*dni, *dhi))
    }
}

/// The submitted hour holding `instant` at a location in `tz`: the observation of that local
/// hour if there is one, else the forecast; with its index from local midnight.
pub fn submitted_hour(
    submitted: &[SubmittedWeather],
    tz: Tz,
    instant: chrono::DateTime<chrono::Utc>,
) -> Option<(&SubmittedWeather, usize)> {
    let date = instant.with_timezone(&tz).date_naive();
    let midnight = tz
        .from_local_datetime(&date.and_hms_opt(0, 0, 0)?)
        .earliest()?
        .with_timezone(&chrono::Utc);
    let index = ((instant - midnight).num_seconds().max(0) / 3600) as usize;
    let of_kind = |kind: WeatherKind| {
        submitted
            .iter()
            .find(|w| w.date == date && w.kind == kind && index < w.hours.outdoor_c.len())
    };
    of_kind(WeatherKind::Observed)
        .or_else(|| of_kind(WeatherKind::Forecast))
        .map(|w| (w, index))
}

impl SubmittedWeather {
    /// Hour `i` as the twin takes it.
    pub fn given_hour(&self, i: usize) -> heatflex_house::GivenHour {
        heatflex_house::GivenHour {
            temperature_c: self.hours.outdoor_c[i],
            ghi_w_m2: self.hours.ghi_w_m2[i],
            beam_diffuse_w_m2: self.beam_diffuse(i),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn day(n: usize) -> HourlyWeather {
        HourlyWeather {
            outdoor_c: vec![-5.0; n],
            ghi_w_m2: vec![50.0; n],
            dni_w_m2: None,
            dhi_w_m2: None,
        }
    }

    fn d(s: &str) -> NaiveDate {
        s.parse().unwrap()
    }

    #[test]
    fn a_day_has_one_value_per_local_hour_within_bounds() {
        let at = WeatherLocation::shipped();
        let today = d("2026-12-21");
        let ok = SubmittedWeather::new(
            &at,
            d("2026-12-22"),
            WeatherKind::Forecast,
            day(24),
            today,
            String::new(),
        );
        assert!(ok.is_ok());
        // The autumn DST day has 25 hours.
        let dst = SubmittedWeather::new(
            &at,
            d("2026-10-25"),
            WeatherKind::Observed,
            day(24),
            today,
            String::new(),
        );
        assert_eq!(dst.unwrap_err().field, "outdoor_c");
        let mut hot = day(24);
        hot.outdoor_c[7] = 80.0;
        let e = SubmittedWeather::new(
            &at,
            d("2026-12-20"),
            WeatherKind::Observed,
            hot,
            today,
            String::new(),
        );
        assert_eq!(e.unwrap_err().field, "outdoor_c[7]");
        let mut dark = day(24);
        dark.ghi_w_m2[3] = -1.0;
        let e = SubmittedWeather::new(
            &at,
            d("2026-12-20"),
            WeatherKind::Observed,
            dark,
            today,
            String::new(),
        );
        assert_eq!(e.unwrap_err().field, "ghi_w_m2[3]");
    }

    #[test]
    fn the_future_is_forecast_and_split_irradiance_comes_whole() {
        let at = WeatherLocation::shipped();
        let today = d("2026-12-21");
        let e = SubmittedWeather::new(
            &at,
            d("2026-12-22"),
            WeatherKind::Observed,
            day(24),
            today,
            String::new(),
        );
        assert_eq!(e.unwrap_err().field, "date");
        let mut half = day(24);
        half.dni_w_m2 = Some(vec![0.0; 24]);
        let e = SubmittedWeather::new(
            &at,
            d("2026-12-20"),
            WeatherKind::Observed,
            half,
            today,
            String::new(),
        );
        assert_eq!(e.unwrap_err().field, "dhi_w_m2");
        let mut split = day(24);
        split.dni_w_m2 = Some(vec![10.0; 24]);
        split.dhi_w_m2 = Some(vec![40.0; 24]);
        let ok = SubmittedWeather::new(
            &at,
            d("2026-12-20"),
            WeatherKind::Observed,
            split,
            today,
            String::new(),
        )
        .unwrap();
        assert_eq!(ok.beam_diffuse(5), Some((10.0, 40.0)));
        let mut too_diffuse = day(24);
        too_diffuse.dni_w_m2 = Some(vec![0.0; 24]);
        too_diffuse.dhi_w_m2 = Some(vec![90.0; 24]);
        let e = SubmittedWeather::new(
            &at,
            d("2026-12-20"),
            WeatherKind::Observed,
            too_diffuse,
            today,
            String::new(),
        );
        assert_eq!(e.unwrap_err().field, "dhi_w_m2[0]");
    }

    #[test]
    fn locations_are_checked_and_the_shipped_one_is_kept() {
        let ok = WeatherLocation::new("lulea", 65.58, 22.15, "Europe/Stockholm", String::new());
        assert!(ok.is_ok());
        for (name, lat, lon, tz, field) in [
            ("stockholm-arlanda", 59.0, 18.0, "Europe/Stockholm", "name"),
            ("Lulea", 65.0, 22.0, "Europe/Stockholm", "name"),
            ("", 65.0, 22.0, "Europe/Stockholm", "name"),
            ("x", 95.0, 22.0, "Europe/Stockholm", "latitude_deg"),
            ("x", 65.0, f64::NAN, "Europe/Stockholm", "longitude_deg"),
            ("x", 65.0, 22.0, "Mars/Olympus", "time_zone"),
        ] {
            let e = WeatherLocation::new(name, lat, lon, tz, String::new()).unwrap_err();
            assert_eq!(e.field, field, "{name} {lat} {lon} {tz}");
        }
        assert_eq!(WeatherKind::parse("observed"), Ok(WeatherKind::Observed));
        assert_eq!(WeatherKind::parse("typical").unwrap_err().field, "kind");
    }
}
