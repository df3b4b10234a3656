//! Measurements of a real house (`/v1/buildings/{id}/measurements`): its twin starts each day from
//! the latest one before the day.

use axum::Json;
use axum::extract::{Path, State};
use axum::response::IntoResponse;
use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::caller::Caller;
use crate::domain::measurement::Measurement;
use crate::http::extract::ValidJson;
use crate::http::problem::{AppError, Problem};
use crate::service;

/// A measurement: indoor and tank temperature at an instant, optionally the electric power.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewMeasurement {
    #[schema(value_type = String, format = DateTime)]
    pub measured_at: DateTime<Utc>,
    /// °C, 0..40.
    #[schema(minimum = 0, maximum = 40)]
    pub indoor_c: f64,
    /// °C, 5..95.
    #[schema(minimum = 5, maximum = 95)]
    pub tank_c: f64,
    /// W, 0..30000.
    #[serde(default)]
    #[schema(minimum = 0, maximum = 30000)]
    pub power_w: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct StoredMeasurement {
    pub id: String,
    pub building_id: String,
    #[schema(value_type = String, format = DateTime)]
    pub measured_at: DateTime<Utc>,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub power_w: Option<f64>,
    pub created_at: String,
}

impl From<Measurement> for StoredMeasurement {
    fn from(m: Measurement) -> Self {
        Self {
            id: m.id,
            building_id: m.building_id,
            measured_at: m.measured_at,
            indoor_c: m.indoor_c,
            tank_c: m.tank_c,
            power_w: m.power_w,
            created_at: m.created_at,
        }
    }
}

/// Record a measurement (a state sample) of the house: 201; one of the same `measured_at` is
/// replaced (a retry or a correction), keeping its id: 200.
#[utoipa::path(post, path = "/v1/buildings/{id}/measurements", tag = "buildings", params(("id" = String, Path)),
    request_body = NewMeasurement,
    responses((status = 201, body = StoredMeasurement), (status = 200, body = StoredMeasurement), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn create_measurement(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    ValidJson(body): ValidJson<NewMeasurement>,
) -> Result<impl IntoResponse, AppError> {
    let (m, new) = state
        .services
        .record_measurement(
            &owner,
            &id,
            service::NewMeasurement {
                measured_at: body.measured_at,
                indoor_c: body.indoor_c,
                tank_c: body.tank_c,
                power_w: body.power_w,
            },
        )
        .await?;
    Ok((super::upserted(new), Json(StoredMeasurement::from(m))))
}
