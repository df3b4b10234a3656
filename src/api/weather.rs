//! Weather locations (`/v1/weather-locations`) and the forecasts and observations submitted per
//! local day of one (`/v1/weather/{location}/{date}`).

use axum::Json;
use axum::extract::{Path, State};
use axum::response::IntoResponse;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::caller::Caller;
use super::signals::date_of;
use crate::domain::weather::{HourlyWeather, SubmittedWeather, WeatherKind, WeatherLocation};
use crate::http::extract::{ValidJson, ValidQuery};
use crate::http::problem::{AppError, Problem};

/// Where weather is measured or forecast.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewWeatherLocation {
    /// Degrees north (−90..90).
    #[schema(minimum = -90, maximum = 90)]
    pub latitude_deg: f64,
    /// Degrees east (−180..180).
    #[schema(minimum = -180, maximum = 180)]
    pub longitude_deg: f64,
    /// IANA time zone whose local days the weather is submitted for.
    pub time_zone: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Location {
    pub name: String,
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    pub time_zone: String,
    /// The shipped location (its typical year is the twin's fallback everywhere); it cannot be
    /// changed.
    pub shipped: bool,
    pub updated_at: String,
}

impl From<WeatherLocation> for Location {
    fn from(l: WeatherLocation) -> Self {
        Self {
            name: l.name,
            latitude_deg: l.latitude_deg,
            longitude_deg: l.longitude_deg,
            time_zone: l.time_zone,
            shipped: l.shipped,
            updated_at: l.updated_at,
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct LocationList {
    pub items: Vec<Location>,
}

/// Whether a day is what was forecast or what was observed.
#[derive(Debug, Clone, Copy, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Forecast,
    Observed,
}

impl From<Kind> for WeatherKind {
    fn from(k: Kind) -> Self {
        match k {
            Kind::Forecast => Self::Forecast,
            Kind::Observed => Self::Observed,
        }
    }
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct KindQuery {
    /// `forecast` (the twins of days not yet observed read the latest one) or `observed` (re-runs
    /// of past days read it; a day that has not begun cannot be observed).
    #[param(inline)]
    pub kind: Kind,
}

/// One local day of weather, one value per hour from local midnight of the location (23, 24 or
/// 25 on DST days). Value `i` belongs to the hour starting `i` hours after midnight: the
/// temperature at that start, the irradiances as means over the hour.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewWeather {
    /// Outdoor dry-bulb temperature, °C (−60..50).
    pub outdoor_c: Vec<f64>,
    /// Global horizontal irradiance, W/m² (0..1400).
    pub ghi_w_m2: Vec<f64>,
    /// Direct normal irradiance, W/m², with `dhi_w_m2` (default: global split by Erbs et al.).
    #[serde(default)]
    pub dni_w_m2: Option<Vec<f64>>,
    /// Diffuse horizontal irradiance, W/m², with `dni_w_m2`.
    #[serde(default)]
    pub dhi_w_m2: Option<Vec<f64>>,
}

/// A stored day of weather with the direct and diffuse irradiance the twin takes.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct DayWeather {
    pub location: String,
    #[schema(value_type = String, format = Date)]
    pub date: chrono::NaiveDate,
    pub kind: String,
    pub outdoor_c: Vec<f64>,
    pub ghi_w_m2: Vec<f64>,
    pub dni_w_m2: Vec<f64>,
    pub dhi_w_m2: Vec<f64>,
    /// `submitted`, or `erbs` (split from the global irradiance by Erbs, Klein & Duffie 1982,
    /// the sun at the middle of each hour).
    pub irradiance_split: String,
    pub updated_at: String,
}

impl DayWeather {
    fn of(location: &WeatherLocation, w: SubmittedWeather) -> Self {
        let (dni_w_m2, dhi_w_m2, split) = w.beam_and_diffuse(location);
        Self {
            location: w.location,
            date: w.date,
            kind: w.kind.as_str().to_owned(),
            outdoor_c: w.hours.outdoor_c,
            ghi_w_m2: w.hours.ghi_w_m2,
            dni_w_m2,
            dhi_w_m2,
            irradiance_split: if split { "erbs" } else { "submitted" }.to_owned(),
            updated_at: w.updated_at,
        }
    }
}

/// Create or replace one of the account's weather locations. Buildings name theirs in
/// `weather_location`.
#[utoipa::path(put, path = "/v1/weather-locations/{name}", tag = "weather",
    params(("name" = String, Path, pattern = "^[a-z0-9][a-z0-9-]{0,63}$")),
    request_body = NewWeatherLocation,
    responses((status = 201, body = Location), (status = 200, body = Location),
              (status = 409, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(%name))]
pub async fn put_location(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(name): Path<String>,
    ValidJson(body): ValidJson<NewWeatherLocation>,
) -> Result<impl IntoResponse, AppError> {
    let (location, created) = state
        .services
        .put_weather_location(
            &owner,
            &name,
            body.latitude_deg,
            body.longitude_deg,
            &body.time_zone,
        )
        .await?;
    Ok((super::upserted(created), Json(Location::from(location))))
}

#[utoipa::path(get, path = "/v1/weather-locations/{name}", tag = "weather",
    params(("name" = String, Path, pattern = "^[a-z0-9][a-z0-9-]{0,63}$")),
    responses((status = 200, body = Location), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn get_location(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(name): Path<String>,
) -> Result<Json<Location>, AppError> {
    Ok(Json(
        state.services.weather_location(&owner, &name).await?.into(),
    ))
}

/// The shipped location and the account's.
#[utoipa::path(get, path = "/v1/weather-locations", tag = "weather",
    responses((status = 200, body = LocationList)))]
pub async fn list_locations(
    State(state): State<AppState>,
    Caller(owner): Caller,
) -> Result<Json<LocationList>, AppError> {
    let items = state.services.weather_locations(&owner).await?;
    Ok(Json(LocationList {
        items: items.into_iter().map(Location::from).collect(),
    }))
}

/// Submit (or replace) the forecast or the observation of a location's local day: the twins of
/// the account's buildings at that location take each hour's observation, else its forecast,
/// else the typical year's, and their D-prognoses and offers say which.
#[utoipa::path(put, path = "/v1/weather/{location}/{date}", tag = "weather",
    params(("location" = String, Path, pattern = "^[a-z0-9][a-z0-9-]{0,63}$"),
           ("date" = String, Path, description = "local day of the location, YYYY-MM-DD"), KindQuery),
    request_body = NewWeather,
    responses((status = 201, body = DayWeather), (status = 200, body = DayWeather),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(%location, %date))]
pub async fn put_weather(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path((location, date)): Path<(String, String)>,
    ValidQuery(query): ValidQuery<KindQuery>,
    ValidJson(body): ValidJson<NewWeather>,
) -> Result<impl IntoResponse, AppError> {
    let date = date_of(&date)?;
    let hours = HourlyWeather {
        outdoor_c: body.outdoor_c,
        ghi_w_m2: body.ghi_w_m2,
        dni_w_m2: body.dni_w_m2,
        dhi_w_m2: body.dhi_w_m2,
    };
    let services = &state.services;
    let (weather, created) = services
        .put_weather(&owner, (&location, date, query.kind.into()), hours)
        .await?;
    let at = services.weather_location(&owner, &location).await?;
    Ok((super::upserted(created), Json(DayWeather::of(&at, weather))))
}

#[utoipa::path(get, path = "/v1/weather/{location}/{date}", tag = "weather",
    params(("location" = String, Path, pattern = "^[a-z0-9][a-z0-9-]{0,63}$"), ("date" = String, Path), KindQuery),
    responses((status = 200, body = DayWeather), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn get_weather(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path((location, date)): Path<(String, String)>,
    ValidQuery(query): ValidQuery<KindQuery>,
) -> Result<Json<DayWeather>, AppError> {
    let date = date_of(&date)?;
    let (at, weather) = state
        .services
        .weather(&owner, (&location, date, query.kind.into()))
        .await?;
    Ok(Json(DayWeather::of(&at, weather)))
}
