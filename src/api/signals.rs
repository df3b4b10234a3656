//! Day-ahead prices and CO₂ intensities per local day of a bidding zone (`/v1/signals`).

use axum::Json;
use axum::extract::{Path, State};
use axum::response::IntoResponse;
use chrono::NaiveDate;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::caller::Caller;
use crate::domain::signals::SubmittedSignals;
use crate::http::extract::ValidJson;
use crate::http::problem::{AppError, Problem};
use crate::service::ServiceError;

/// A day's prices and (optionally) CO₂ intensities, one value per hour from local midnight of the
/// zone (23, 24 or 25 on DST days) or per quarter-hour (averaged to hours).
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewSignals {
    /// Day-ahead prices, SEK/kWh.
    pub price_sek_per_kwh: Vec<f64>,
    /// Life-cycle grid intensities, gCO₂eq/kWh (default: the reference series).
    #[serde(default)]
    pub co2_g_per_kwh: Option<Vec<f64>>,
}

/// A stored day of signals, per hour from local midnight of the zone.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct DaySignals {
    pub zone: String,
    #[schema(value_type = String, format = Date)]
    pub date: NaiveDate,
    pub price_sek_per_kwh: Vec<f64>,
    pub co2_g_per_kwh: Option<Vec<f64>>,
    pub updated_at: String,
}

impl From<SubmittedSignals> for DaySignals {
    fn from(s: SubmittedSignals) -> Self {
        Self {
            zone: s.zone,
            date: s.date,
            price_sek_per_kwh: s.price_sek_per_kwh,
            co2_g_per_kwh: s.co2_g_per_kwh,
            updated_at: s.updated_at,
        }
    }
}

pub(super) fn date_of(text: &str) -> Result<NaiveDate, AppError> {
    text.parse().map_err(|_| {
        AppError::from(ServiceError::invalid(
            "date",
            format!("`{text}` is not a date (YYYY-MM-DD)"),
        ))
    })
}

/// Submit (or replace) the prices and CO₂ intensities of a bidding zone's local day: the twins of
/// the account's buildings in that zone use them instead of the reference series.
#[utoipa::path(put, path = "/v1/signals/{zone}/{date}", tag = "signals",
    params(("zone" = String, Path, description = "SE1, SE2, SE3 or SE4"), ("date" = String, Path, description = "local day of the zone, YYYY-MM-DD")),
    request_body = NewSignals,
    responses((status = 201, body = DaySignals), (status = 200, body = DaySignals),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(%zone, %date))]
pub async fn put_signals(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path((zone, date)): Path<(String, String)>,
    ValidJson(body): ValidJson<NewSignals>,
) -> Result<impl IntoResponse, AppError> {
    let date = date_of(&date)?;
    let (signals, created) = state
        .services
        .put_signals(
            &owner,
            &zone,
            date,
            &body.price_sek_per_kwh,
            body.co2_g_per_kwh.as_deref(),
        )
        .await?;
    let status = super::upserted(created);
    Ok((status, Json(DaySignals::from(signals))))
}

#[utoipa::path(get, path = "/v1/signals/{zone}/{date}", tag = "signals",
    params(("zone" = String, Path), ("date" = String, Path)),
    responses((status = 200, body = DaySignals), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn get_signals(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path((zone, date)): Path<(String, String)>,
) -> Result<Json<DaySignals>, AppError> {
    let date = date_of(&date)?;
    Ok(Json(
        state.services.signals(&owner, &zone, date).await?.into(),
    ))
}
