//! Weather locations and the forecasts and observations an aggregator submits per local day of
//! one, and the ones a twin's day reads.

use chrono::NaiveDate;

use super::{ServiceError, ServiceResult, Services, now_text};
use crate::domain::records::Building;
use crate::domain::weather::{
    HourlyWeather, SHIPPED_LOCATION, SubmittedWeather, WeatherError, WeatherKind, WeatherLocation,
    check_location_name,
};
use crate::domain::{IspDay, Owner};
use crate::flex::signals::horizon_dates;

fn invalid(e: WeatherError) -> ServiceError {
    ServiceError::invalid(e.field, e.detail)
}

/// The weather a building's twin of one day reads: its location and what was submitted for the
/// local days the twin simulates.
#[derive(Debug, Clone)]
pub struct DayWeather {
    pub location: WeatherLocation,
    pub submitted: Vec<SubmittedWeather>,
}

impl Services {
    /// Creates or replaces one of the owner's locations; `true` when new.
    pub async fn put_weather_location(
        &self,
        owner: &Owner,
        name: &str,
        latitude_deg: f64,
        longitude_deg: f64,
        time_zone: &str,
    ) -> ServiceResult<(WeatherLocation, bool)> {
        let location =
            WeatherLocation::new(name, latitude_deg, longitude_deg, time_zone, now_text())
                .map_err(|e| {
                    if name == SHIPPED_LOCATION {
                        ServiceError::conflict(Some("name"), e.detail)
                    } else {
                        invalid(e)
                    }
                })?;
        let created = self.db.put_weather_location(owner, &location).await?;
        Ok((location, created))
    }

    /// The shipped location or one of the owner's, if it exists.
    pub(super) async fn find_weather_location(
        &self,
        owner: &Owner,
        name: &str,
    ) -> ServiceResult<Option<WeatherLocation>> {
        if name == SHIPPED_LOCATION {
            return Ok(Some(WeatherLocation::shipped()));
        }
        Ok(self.db.weather_location(owner, name).await?)
    }

    /// The shipped location or one of the owner's.
    pub async fn weather_location(
        &self,
        owner: &Owner,
        name: &str,
    ) -> ServiceResult<WeatherLocation> {
        check_location_name(name).map_err(invalid)?;
        self.find_weather_location(owner, name)
            .await?
            .ok_or_else(|| ServiceError::not_found("weather location", name, None))
    }

    /// The shipped location and the owner's, by name.
    pub async fn weather_locations(&self, owner: &Owner) -> ServiceResult<Vec<WeatherLocation>> {
        let mut all = vec![WeatherLocation::shipped()];
        all.extend(self.db.weather_locations(owner).await?);
        Ok(all)
    }

    /// Stores (or replaces) the owner's weather of one kind for `location`'s local day `date`;
    /// `true` when new.
    pub async fn put_weather(
        &self,
        owner: &Owner,
        (location, date, kind): (&str, NaiveDate, WeatherKind),
        hours: HourlyWeather,
    ) -> ServiceResult<(SubmittedWeather, bool)> {
        let at = self.weather_location(owner, location).await?;
        let today = self
            .settings
            .clock
            .now()
            .with_timezone(&at.tz())
            .date_naive();
        let weather =
            SubmittedWeather::new(&at, date, kind, hours, today, now_text()).map_err(invalid)?;
        let created = self.db.put_weather(owner, &weather).await?;
        Ok((weather, created))
    }

    /// The owner's weather of one kind for `location`'s local day `date`.
    pub async fn weather(
        &self,
        owner: &Owner,
        (location, date, kind): (&str, NaiveDate, WeatherKind),
    ) -> ServiceResult<(WeatherLocation, SubmittedWeather)> {
        let at = self.weather_location(owner, location).await?;
        self.db
            .submitted_weather(owner, location, (date, date))
            .await?
            .into_iter()
            .find(|w| w.kind == kind)
            .map(|w| (at, w))
            .ok_or_else(|| {
                ServiceError::not_found(
                    "weather",
                    format!("{location}/{date}?kind={}", kind.as_str()),
                    None,
                )
            })
    }

    /// The building's location and what the owner submitted for it over the days a twin of
    /// `day` simulates (a day before and after the horizon's, for locations in other zones).
    pub(super) async fn weather_for(
        &self,
        owner: &Owner,
        building: &Building,
        day: &IspDay,
    ) -> ServiceResult<DayWeather> {
        let location = self
            .find_weather_location(owner, &building.weather_location)
            .await?
            .unwrap_or_else(WeatherLocation::shipped);
        let (first, last) = horizon_dates(day, &self.settings.twin);
        let widen = |d: NaiveDate, by: i64| d + chrono::Duration::days(by);
        let submitted = self
            .db
            .submitted_weather(owner, &location.name, (widen(first, -1), widen(last, 1)))
            .await?;
        Ok(DayWeather {
            location,
            submitted,
        })
    }
}
