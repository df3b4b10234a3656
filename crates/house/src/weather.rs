//! Boundary conditions on the simulation calendar: weather for the plant, prices and CO₂
//! intensity for the controllers and KPIs.

use std::path::Path;
use std::sync::Arc;

use chrono::{DateTime, Datelike, Timelike, Utc};

use crate::calendar::{self, HOURS};
use crate::data::{self, DataError, EpwYear, Location, PriceHour};
use crate::solar::{self, Facade, SunPosition};

/// Albedo of the ground in front of the windows (–). 0.2 is the customary value for grass and
/// bare ground (Duffie & Beckman, Table 2.15.1); snow (0.7) is not modelled.
pub const GROUND_ALBEDO: f64 = 0.2;

/// Weather on the simulation calendar, prepared once so that a plant step only indexes arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct WeatherSeries {
    location: Location,
    /// Outdoor dry-bulb temperature at instants `j * 3600 s`, `j = 0..=hours`.
    temperature_samples_c: Vec<f64>,
    /// Hourly mean global horizontal irradiance of each simulation hour (W/m²).
    ghi_w_m2: Vec<f64>,
    /// Hourly mean irradiance on the four vertical facades, in `Facade` order (W/m²).
    facade_w_m2: Vec<[f64; 4]>,
    /// Hours whose weather is a submitted forecast (sorted): a forecast made of this weather
    /// keeps them as they are ([`WeatherSeries::with_temperature_errors`]).
    forecast_hours: Vec<usize>,
}

impl WeatherSeries {
    /// Maps a typical year onto the simulation calendar (see `calendar::weather_row`). The
    /// temperature of an EPW row is its value at the end of the hour; the sample at the calendar's
    /// start is the typical year's last row (the year is taken as cyclic there). Irradiance on the
    /// facades uses the sun position at the middle of the hour.
    pub fn from_epw(epw: &EpwYear, ground_albedo: f64) -> Self {
        let loc = epw.location;
        let mut temperature_samples_c = Vec::with_capacity(HOURS + 1);
        temperature_samples_c.push(epw.hours[epw.hours.len() - 1].dry_bulb_c);
        let mut ghi_w_m2 = Vec::with_capacity(HOURS);
        let mut facade_w_m2 = Vec::with_capacity(HOURS);
        for hour in 0..HOURS {
            let row = calendar::weather_row(hour);
            let h = epw.hours[row];
            temperature_samples_c.push(h.dry_bulb_c);
            ghi_w_m2.push(h.ghi_w_m2);
            let day_of_year = (row / 24) as u32 + 1;
            let mid_hour = (row % 24) as f64 + 0.5;
            let sun = solar::sun_position(
                day_of_year,
                mid_hour,
                loc.latitude_deg,
                loc.longitude_deg,
                loc.utc_offset_h,
            );
            facade_w_m2.push(Facade::ALL.map(|f| {
                solar::vertical_irradiance(
                    f,
                    sun,
                    h.ghi_w_m2,
                    h.dni_w_m2,
                    h.dhi_w_m2,
                    ground_albedo,
                )
            }));
        }
        Self {
            location: loc,
            temperature_samples_c,
            ghi_w_m2,
            facade_w_m2,
            forecast_hours: Vec::new(),
        }
    }

    /// Constant weather over the whole calendar (for tests and steady-state checks).
    pub fn constant(temperature_c: f64, ghi_w_m2: f64, facade_w_m2: [f64; 4]) -> Self {
        Self {
            location: Location {
                latitude_deg: 59.65,
                longitude_deg: 17.95,
                utc_offset_h: 1.0,
            },
            temperature_samples_c: vec![temperature_c; HOURS + 1],
            ghi_w_m2: vec![ghi_w_m2; HOURS],
            facade_w_m2: vec![facade_w_m2; HOURS],
            forecast_hours: Vec::new(),
        }
    }

    pub fn location(&self) -> Location {
        self.location
    }

    /// A copy whose hourly temperature samples from `first_sample` on (the sample at
    /// `first_sample · 3600 s`, then each hour's) have `errors_k` added: a forecast made of this
    /// weather and an error model. Samples past the calendar are left out, and so are the hours
    /// of a submitted forecast ([`WeatherSeries::marking_forecast_hours`]): the forecast is
    /// what a controller knows of them.
    pub fn with_temperature_errors(&self, first_sample: usize, errors_k: &[f64]) -> Self {
        let mut copy = self.clone();
        for ((hour, sample), error) in copy
            .temperature_samples_c
            .iter_mut()
            .enumerate()
            .skip(first_sample)
            .zip(errors_k)
        {
            if self.forecast_hours.binary_search(&hour).is_err() {
                *sample += error;
            }
        }
        copy
    }

    /// This weather with `hours` (calendar hours) marked as a submitted forecast's.
    pub fn marking_forecast_hours(mut self, mut hours: Vec<usize>) -> Self {
        hours.sort_unstable();
        hours.dedup();
        self.forecast_hours = hours;
        self
    }

    /// The hours marked as a submitted forecast's.
    pub fn forecast_hours(&self) -> &[usize] {
        &self.forecast_hours
    }

    /// A copy in which each calendar hour for which `given` returns a weather hour takes it: its
    /// temperature as the sample at the hour's start, its irradiance as the hour's, on the facades
    /// of a site at `latitude_deg`/`longitude_deg` with the sun at the middle of the hour (the
    /// real instant `given` returns with it, which for a day of another year is not the
    /// calendar's). Irradiance given as global only is split by Erbs et al. (`solar::erbs_split`).
    pub fn with_given_hours(
        &self,
        (latitude_deg, longitude_deg): (f64, f64),
        mut given: impl FnMut(usize) -> Option<(DateTime<Utc>, GivenHour)>,
    ) -> Self {
        let mut out = self.clone();
        for hour in 0..HOURS {
            let Some((mid_hour, h)) = given(hour) else {
                continue;
            };
            let sun = sun_at(mid_hour, (latitude_deg, longitude_deg));
            let (dni, dhi) = h
                .beam_diffuse_w_m2
                .unwrap_or_else(|| solar::erbs_split(h.ghi_w_m2, sun, mid_hour.ordinal()));
            out.temperature_samples_c[hour] = h.temperature_c;
            out.ghi_w_m2[hour] = h.ghi_w_m2;
            out.facade_w_m2[hour] = Facade::ALL
                .map(|f| solar::vertical_irradiance(f, sun, h.ghi_w_m2, dni, dhi, GROUND_ALBEDO));
        }
        out
    }

    fn hour_of(&self, t_s: f64) -> usize {
        hour_index(t_s, self.ghi_w_m2.len())
    }

    /// Outdoor temperature at simulation time `t_s`, linear between the hourly samples.
    pub fn temperature_c(&self, t_s: f64) -> f64 {
        let j = self.hour_of(t_s);
        let frac = (t_s / 3600.0 - j as f64).clamp(0.0, 1.0);
        let a = self.temperature_samples_c[j];
        let b = self.temperature_samples_c[j + 1];
        a + (b - a) * frac
    }

    /// Global horizontal irradiance during the hour that contains `t_s` (W/m²).
    pub fn ghi_w_m2(&self, t_s: f64) -> f64 {
        self.ghi_w_m2[self.hour_of(t_s)]
    }

    /// Irradiance on the four facades during the hour that contains `t_s` (W/m², `Facade` order).
    pub fn facade_w_m2(&self, t_s: f64) -> [f64; 4] {
        self.facade_w_m2[self.hour_of(t_s)]
    }
}

/// The sun's position at a real instant over a site (latitude, longitude east positive).
pub fn sun_at(instant: DateTime<Utc>, (latitude_deg, longitude_deg): (f64, f64)) -> SunPosition {
    let utc_h = instant.hour() as f64 + instant.minute() as f64 / 60.0;
    solar::sun_position(instant.ordinal(), utc_h, latitude_deg, longitude_deg, 0.0)
}

/// The direct normal and diffuse horizontal irradiance (W/m²) the twin takes for an hour with
/// global irradiance `ghi` only, the sun at `mid_hour` over `site` (`solar::erbs_split`).
pub fn erbs_split_at(ghi: f64, mid_hour: DateTime<Utc>, site: (f64, f64)) -> (f64, f64) {
    solar::erbs_split(ghi, sun_at(mid_hour, site), mid_hour.ordinal())
}

/// One hour of weather from outside the typical year: a forecast or an observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GivenHour {
    /// Outdoor dry-bulb temperature at the hour's start (°C).
    pub temperature_c: f64,
    /// Mean global horizontal irradiance over the hour (W/m²).
    pub ghi_w_m2: f64,
    /// Mean direct normal and diffuse horizontal irradiance over the hour (W/m²), when measured
    /// or forecast; else the global irradiance is split by a decomposition model.
    pub beam_diffuse_w_m2: Option<(f64, f64)>,
}

/// Index of the hour that contains `t_s` among `hours` (clamped to them). The cast truncates,
/// which is the floor for the non-negative times the `max` leaves (NaN becomes 0 either way):
/// `floor` is a libm call on baseline x86-64, and this runs in every sub-step.
fn hour_index(t_s: f64, hours: usize) -> usize {
    ((t_s / 3600.0).max(0.0) as usize).min(hours - 1)
}

/// One hour's price and grid intensity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HourSignal {
    pub price: PriceHour,
    pub co2_g_per_kwh: f64,
}

/// Hourly price and grid-intensity series on the simulation calendar.
#[derive(Debug, Clone, PartialEq)]
pub struct Signals {
    price: Vec<PriceHour>,
    co2_g_per_kwh: Vec<f64>,
}

impl Signals {
    /// Aligns the 2024 price series (already on the calendar) and the 2023 CO₂ series (same UTC
    /// month, day and hour; see `calendar::co2_row`).
    pub fn new(price: Vec<PriceHour>, co2_2023: &[f64]) -> Self {
        assert_eq!(price.len(), HOURS, "price series must cover the calendar");
        let co2_g_per_kwh = (0..HOURS).map(|h| co2_2023[calendar::co2_row(h)]).collect();
        Self {
            price,
            co2_g_per_kwh,
        }
    }

    /// A copy in which each calendar hour takes the price and intensity `hour_signal` gives it
    /// (`None`: the hour keeps its own). For a day that is not the calendar's own: reference hours
    /// of another day, or values an aggregator submitted.
    pub fn remapped(&self, mut hour_signal: impl FnMut(usize) -> Option<HourSignal>) -> Self {
        let mut out = self.clone();
        for h in 0..HOURS {
            if let Some(s) = hour_signal(h) {
                out.price[h] = s.price;
                out.co2_g_per_kwh[h] = s.co2_g_per_kwh;
            }
        }
        out
    }

    /// The price and intensity of calendar hour `hour` (clamped to the calendar).
    pub fn hour(&self, hour: usize) -> HourSignal {
        let h = hour.min(HOURS - 1);
        HourSignal {
            price: self.price[h],
            co2_g_per_kwh: self.co2_g_per_kwh[h],
        }
    }

    /// Index of the calendar hour that contains `t_s` (clamped to the calendar).
    pub fn hour_of(t_s: f64) -> usize {
        hour_index(t_s, HOURS)
    }

    /// Day-ahead price (SEK/kWh) of the hour containing `t_s`.
    pub fn price_sek_per_kwh(&self, t_s: f64) -> f64 {
        self.price[Self::hour_of(t_s)].sek_per_kwh
    }

    /// Day-ahead price (EUR/MWh) of the hour containing `t_s`.
    pub fn price_eur_per_mwh(&self, t_s: f64) -> f64 {
        self.price[Self::hour_of(t_s)].eur_per_mwh
    }

    /// Life-cycle grid carbon intensity (gCO₂eq/kWh) of the hour containing `t_s`.
    pub fn co2_g_per_kwh(&self, t_s: f64) -> f64 {
        self.co2_g_per_kwh[Self::hour_of(t_s)]
    }
}

/// Paths of the data files inside a data folder.
pub const WEATHER_FILE: &str = "weather/SWE_Stockholm.Arlanda.024600_IWEC.epw";
pub const PRICE_FILE: &str = "prices/se3_2024_hourly.csv";
pub const CO2_FILE: &str = "co2/se3_2023_hourly.csv";

/// Everything from outside the house that a simulation needs.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub weather: Arc<WeatherSeries>,
    pub signals: Arc<Signals>,
}

impl Dataset {
    /// Loads the three files from a data folder laid out as the project's `data/`.
    pub fn from_dir(dir: &Path) -> Result<Self, DataError> {
        let epw = data::load_epw(&dir.join(WEATHER_FILE))?;
        let price = data::load_prices(&dir.join(PRICE_FILE))?;
        let co2 = data::load_co2(&dir.join(CO2_FILE))?;
        Ok(Self::from_parts(&epw, price, &co2))
    }

    fn from_parts(epw: &EpwYear, price: Vec<PriceHour>, co2: &[f64]) -> Self {
        Self {
            weather: Arc::new(WeatherSeries::from_epw(epw, GROUND_ALBEDO)),
            signals: Arc::new(Signals::new(price, co2)),
        }
    }

    /// The data files shipped with heatflex, compiled into the binary.
    #[cfg(feature = "embedded-data")]
    pub fn embedded() -> Result<Self, DataError> {
        macro_rules! shipped {
            ($path:literal) => {
                (
                    include_str!(concat!("../../../data/", $path)),
                    concat!("data/", $path),
                )
            };
        }
        let (w, wn) = shipped!("weather/SWE_Stockholm.Arlanda.024600_IWEC.epw");
        let (p, pn) = shipped!("prices/se3_2024_hourly.csv");
        let (c, cn) = shipped!("co2/se3_2023_hourly.csv");
        let epw = data::parse_epw(w, wn)?;
        let price = data::parse_prices(p, pn)?;
        let co2 = data::parse_co2(c, cn)?;
        Ok(Self::from_parts(&epw, price, &co2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_forecast_made_of_the_weather_keeps_the_hours_of_a_submitted_forecast() {
        let marked =
            WeatherSeries::constant(0.0, 0.0, [0.0; 4]).marking_forecast_hours(vec![12, 10]);
        assert_eq!(marked.forecast_hours(), &[10, 12]);
        let errors = [1.0; 5];
        let forecast = marked.with_temperature_errors(9, &errors);
        let samples: Vec<f64> = (9..14).map(|h| forecast.temperature_samples_c[h]).collect();
        assert_eq!(samples, [1.0, 0.0, 1.0, 0.0, 1.0]);
    }

    #[test]
    fn given_hours_replace_only_their_own_samples_and_sunlit_facades_follow_the_sun() {
        let base = WeatherSeries::constant(0.0, 0.0, [0.0; 4]);
        // Calendar hour 12 is 2024-01-01 11:00–12:00 UTC+1; its middle 10:30 UTC.
        let mid = calendar::instant_of(12 * 3600 + 1800);
        let hour = GivenHour {
            temperature_c: -12.0,
            ghi_w_m2: 150.0,
            beam_diffuse_w_m2: None,
        };
        let given = base.with_given_hours((59.65, 17.95), |h| (h == 12).then_some((mid, hour)));
        assert_eq!(given.temperature_c(12.0 * 3600.0), -12.0);
        assert_eq!(
            given.temperature_c(12.5 * 3600.0),
            -6.0,
            "halfway to the next sample"
        );
        assert_eq!(given.temperature_c(11.0 * 3600.0), 0.0);
        assert_eq!(given.ghi_w_m2(12.5 * 3600.0), 150.0);
        assert_eq!(given.ghi_w_m2(13.5 * 3600.0), 0.0);
        let [south, east, west, north] = given.facade_w_m2(12.5 * 3600.0);
        assert!(
            south > east && south > west && south > north,
            "{south} {east} {west} {north}"
        );
        // A measured split is used as given: all diffuse lights every facade alike.
        let diffuse = GivenHour {
            beam_diffuse_w_m2: Some((0.0, 150.0)),
            ..hour
        };
        let d = base.with_given_hours((59.65, 17.95), |h| (h == 12).then_some((mid, diffuse)));
        let f = d.facade_w_m2(12.5 * 3600.0);
        assert!(f.iter().all(|v| (v - f[0]).abs() < 1e-9), "{f:?}");
    }
}
