//! Calibrations of a building's twin to its history, as jobs: `POST /v1/buildings/{id}/calibrations`
//! answers 202 with a `Location`; `GET /v1/calibrations/{id}` gives status, progress and, when
//! done, the report; its files; `POST /v1/calibrations/{id}/apply` makes the fitted parameters the
//! building's (the previous set kept as a version, `GET /v1/buildings/{id}/parameter-versions`).

use std::collections::BTreeMap;

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::caller::Caller;
use super::wire::Building;
use crate::domain::jobs::EvaluationJob;
use crate::http::extract::ValidJson;
use crate::http::problem::{AppError, Problem};
use crate::service;

/// A calibration to run over the building's stored history in `[from, to)`.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewCalibration {
    #[schema(value_type = String, format = DateTime)]
    pub from: DateTime<Utc>,
    #[schema(value_type = String, format = DateTime)]
    pub to: DateTime<Utc>,
    /// The last days, scored and not fitted (1..60, default 7). At least 14 days must remain.
    #[serde(default)]
    #[schema(minimum = 1, maximum = 60)]
    pub validate_days: Option<i64>,
}

/// A calibration job.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Calibration {
    pub id: String,
    pub building_id: String,
    /// queued, running, done, failed or cancelled.
    pub status: String,
    /// 0..1.
    pub progress: f64,
    pub attempts: i64,
    /// Why it failed: the history problem it met, named.
    pub error: Option<String>,
    /// When done: the report (fitted values with standard errors and flags, held parameters,
    /// Guideline 14 statistics of the calibrated and the base twin, the whole parameter set).
    pub report: Option<serde_json::Value>,
    /// The files of a finished calibration.
    pub files: Vec<String>,
    /// Where to apply it.
    pub apply: String,
}

impl From<EvaluationJob> for Calibration {
    fn from(job: EvaluationJob) -> Self {
        let id = &job.id;
        Self {
            files: [
                "report.md",
                "series.csv",
                "building.toml",
                "fit.svg",
                "fit.png",
            ]
            .map(|f| format!("/v1/calibrations/{id}/{f}"))
            .to_vec(),
            apply: format!("/v1/calibrations/{id}/apply"),
            id: job.id,
            building_id: job.building_id,
            status: job.state.as_str().to_owned(),
            progress: job.progress,
            attempts: job.attempts,
            error: job.error,
            report: job.results,
        }
    }
}

/// What applying a calibration did.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct AppliedCalibration {
    pub building: Building,
    /// The version the building's parameters now are.
    pub version: i64,
    /// The version they replaced (kept).
    pub previous_version: i64,
}

/// One parameter set a building has had.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ParameterVersion {
    pub version: i64,
    pub parameters: BTreeMap<String, f64>,
    /// `registration` or `calibration <id>`.
    pub source: String,
    pub created_at: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ParameterVersions {
    /// Oldest first; the last is the building's.
    pub items: Vec<ParameterVersion>,
}

/// Start a calibration of the building's twin to its history: checked at once (a 422 names the
/// problem of a history that cannot be calibrated on), run by a job worker. Nothing is applied
/// until `POST /v1/calibrations/{id}/apply`.
#[utoipa::path(post, path = "/v1/buildings/{id}/calibrations", tag = "buildings",
    params(("id" = String, Path)), request_body = NewCalibration,
    responses((status = 202, body = Calibration), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json"),
              (status = 429, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn create_calibration(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    ValidJson(body): ValidJson<NewCalibration>,
) -> Result<Response, AppError> {
    let job = state
        .services
        .create_calibration(
            &owner,
            &id,
            service::NewCalibration {
                from: body.from,
                to: body.to,
                validate_days: body.validate_days,
            },
        )
        .await?;
    let mut headers = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/calibrations/{}", job.id)) {
        headers.insert(header::LOCATION, v);
    }
    Ok((StatusCode::ACCEPTED, headers, Json(Calibration::from(job))).into_response())
}

#[utoipa::path(get, path = "/v1/calibrations/{id}", tag = "buildings", params(("id" = String, Path)),
    responses((status = 200, body = Calibration), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_calibration(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<Calibration>, AppError> {
    Ok(Json(state.services.calibration(&owner, &id).await?.into()))
}

/// A finished calibration's file: `report.md`, `series.csv` (hourly metered and simulated),
/// `building.toml` (the whole fitted set, as `--building` takes it), `fit.svg` or `fit.png`.
#[utoipa::path(get, path = "/v1/calibrations/{id}/{file}", tag = "buildings",
    params(("id" = String, Path), ("file" = String, Path, description = "report.md, series.csv, building.toml, fit.svg or fit.png")),
    responses((status = 200, content_type = "text/markdown"), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 409, description = "The calibration has not finished", body = Problem, content_type = "application/problem+json")))]
pub async fn calibration_file(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let (content_type, bytes) = state.services.calibration_file(&owner, &id, &file).await?;
    Ok(([(header::CONTENT_TYPE, content_type)], bytes).into_response())
}

/// Make a finished calibration's parameters the building's. The previous set is kept as a
/// version; D-prognoses already made stay as they are, later ones and offers use the new set.
/// A calibration is applied once (409 after).
#[utoipa::path(post, path = "/v1/calibrations/{id}/apply", tag = "buildings", params(("id" = String, Path)),
    responses((status = 200, body = AppliedCalibration), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 409, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(calibration = %id))]
pub async fn apply_calibration(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<AppliedCalibration>, AppError> {
    let applied = state.services.apply_calibration(&owner, &id).await?;
    Ok(Json(AppliedCalibration {
        building: applied.building.into(),
        version: applied.version,
        previous_version: applied.previous_version,
    }))
}

/// The parameter sets the building has had, oldest first.
#[utoipa::path(get, path = "/v1/buildings/{id}/parameter-versions", tag = "buildings", params(("id" = String, Path)),
    responses((status = 200, body = ParameterVersions), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn parameter_versions(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<ParameterVersions>, AppError> {
    let items = state
        .services
        .parameter_versions(&owner, &id)
        .await?
        .into_iter()
        .map(|v| ParameterVersion {
            version: v.version,
            parameters: v.parameters,
            source: v.source,
            created_at: v.created_at,
        })
        .collect();
    Ok(Json(ParameterVersions { items }))
}
