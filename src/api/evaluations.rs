//! Season evaluations as jobs: `POST /v1/evaluations` answers 202 with a `Location`; a worker
//! takes queued jobs one at a time (`crate::workers`); `GET` gives status, progress and, when
//! done, the results; `DELETE` cancels. Jobs, results, tables and pictures are kept in the store;
//! a job whose worker stopped (a restart) is taken over once its lease expires.

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use chrono::NaiveDate;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use super::caller::Caller;
use crate::domain::jobs::{EvaluationJob, EvaluationText};
use crate::evaluation::DailyWindow;
use crate::http::extract::ValidJson;
use crate::http::problem::{AppError, Problem};
use crate::plots::{Format, PLOTS};
use crate::service::{self, PortfolioOutline, ServiceError};

/// A daily congestion window of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WindowWire {
    /// First congested hour of each day (0..23).
    pub start_hour: u32,
    /// Hour the window ends (exclusive, 1..24).
    pub end_hour: u32,
    /// Allowed demand in each congested hour (kWh).
    pub min_kwh_per_h: f64,
    pub max_kwh_per_h: f64,
}

/// An evaluation to run: one building's season answering a daily congestion window
/// (`building_id`), or a portfolio of buildings over the season without requests
/// (`building_ids`, at most 10,000; its report summarises the controllers over the buildings
/// and `kpis.csv` has every building's season). Give one of the two.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewEvaluation {
    #[serde(default)]
    pub building_id: Option<String>,
    /// The buildings of a portfolio evaluation, each once.
    #[serde(default)]
    #[schema(min_items = 1, max_items = 10000)]
    pub building_ids: Option<Vec<String>>,
    /// Controllers (default: `rbc` and every shipped policy).
    #[serde(default)]
    pub policies: Option<Vec<String>>,
    /// First day (default 2024-01-01) and the day after the last (default 2024-04-01).
    #[serde(default)]
    #[schema(value_type = Option<String>, format = Date)]
    pub start: Option<NaiveDate>,
    #[serde(default)]
    #[schema(value_type = Option<String>, format = Date)]
    pub end: Option<NaiveDate>,
    /// The congestion schedule (default: the study's 15:00–22:00, 0–0.5 kWh per hour); not
    /// with `building_ids`.
    #[serde(default)]
    pub schedule: Option<WindowWire>,
    /// PTU length of the schedule: `PT60M` (the study's); not with `building_ids`.
    #[serde(default)]
    pub isp_duration: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct EvaluationStatus {
    pub id: String,
    /// The building of a season evaluation; the first of a portfolio's.
    pub building_id: String,
    /// Every building evaluated (one for a season evaluation).
    pub building_ids: Vec<String>,
    /// `queued`, `running`, `done`, `failed` or `cancelled`.
    pub status: String,
    /// Fraction done, 0..1.
    pub progress: f64,
    /// How many times a worker has taken the job: more than 1 when it was taken over after the
    /// worker running it stopped (a restart, a killed replica).
    pub attempts: i64,
    pub error: Option<String>,
    /// What it evaluates; for a portfolio without each house's parameters (`building_ids` names
    /// the buildings).
    pub spec: serde_json::Value,
    /// When done: KPIs per controller, per-day flexibility and regressions. A portfolio's rows
    /// (every building under every controller) are not repeated in the status, which is polled:
    /// they are in `results.json` and `kpis.csv`.
    pub results: Option<serde_json::Value>,
    /// Downloads (when done).
    pub links: Links,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Links {
    pub report: String,
    pub kpis_csv: String,
    /// A season evaluation's days (a portfolio has none).
    pub days_csv: Option<String>,
    /// A season evaluation's pictures (a portfolio has none).
    pub plots: Vec<String>,
}

fn links(id: &str, portfolio: bool) -> Links {
    Links {
        report: format!("/v1/evaluations/{id}/report.md"),
        kpis_csv: format!("/v1/evaluations/{id}/kpis.csv"),
        days_csv: (!portfolio).then(|| format!("/v1/evaluations/{id}/days.csv")),
        plots: if portfolio {
            Vec::new()
        } else {
            PLOTS
                .iter()
                .flat_map(|p| ["svg", "png"].map(|e| format!("/v1/evaluations/{id}/plots/{p}.{e}")))
                .collect()
        },
    }
}

impl From<EvaluationJob> for EvaluationStatus {
    fn from(job: EvaluationJob) -> Self {
        // A portfolio's status lists its buildings, not their houses (nor its rows: results.json).
        let portfolio = PortfolioOutline::of(&job).and_then(Result::ok);
        Self {
            links: links(&job.id, portfolio.is_some()),
            building_ids: portfolio.as_ref().map_or_else(
                || vec![job.building_id.clone()],
                |p| p.buildings.iter().map(|b| b.building_id.clone()).collect(),
            ),
            id: job.id,
            building_id: job.building_id,
            status: job.state.as_str().to_owned(),
            progress: job.progress,
            attempts: job.attempts,
            error: job.error,
            spec: match &portfolio {
                Some(p) => serde_json::json!({
                    "policies": p.policies,
                    "start": p.start,
                    "end": p.end,
                    "buildings": p.buildings.len(),
                }),
                // A season's or calibration's spec is small and shown whole.
                None => job.spec.read().unwrap_or(serde_json::Value::Null),
            },
            results: match portfolio {
                Some(_) => None,
                None => job.results,
            },
        }
    }
}

/// Start a season evaluation.
#[utoipa::path(post, path = "/v1/evaluations", tag = "evaluations", request_body = NewEvaluation,
    responses((status = 202, body = EvaluationStatus), (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = ?body.building_id))]
pub async fn create_evaluation(
    State(state): State<AppState>,
    Caller(owner): Caller,
    ValidJson(body): ValidJson<NewEvaluation>,
) -> Result<Response, AppError> {
    let job = state
        .services
        .create_evaluation(
            &owner,
            service::NewEvaluation {
                building_id: body.building_id,
                building_ids: body.building_ids,
                policies: body.policies,
                start: body.start,
                end: body.end,
                isp_duration: body.isp_duration,
                window: body.schedule.map(|w| DailyWindow {
                    start_hour: w.start_hour,
                    end_hour: w.end_hour,
                    min_kwh_per_h: w.min_kwh_per_h,
                    max_kwh_per_h: w.max_kwh_per_h,
                }),
            },
        )
        .await?;
    let mut headers = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/evaluations/{}", job.id)) {
        headers.insert(header::LOCATION, v);
    }
    Ok((
        StatusCode::ACCEPTED,
        headers,
        Json(EvaluationStatus::from(job)),
    )
        .into_response())
}

#[utoipa::path(get, path = "/v1/evaluations/{id}", tag = "evaluations", params(("id" = String, Path)),
    responses((status = 200, body = EvaluationStatus), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_evaluation(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<EvaluationStatus>, AppError> {
    Ok(Json(state.services.evaluation(&owner, &id).await?.into()))
}

/// Cancel a queued or running evaluation.
#[utoipa::path(delete, path = "/v1/evaluations/{id}", tag = "evaluations", params(("id" = String, Path)),
    responses((status = 200, body = EvaluationStatus), (status = 404, body = Problem, content_type = "application/problem+json"), (status = 409, body = Problem, content_type = "application/problem+json")))]
pub async fn cancel_evaluation(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
) -> Result<Json<EvaluationStatus>, AppError> {
    Ok(Json(
        state.services.cancel_evaluation(&owner, &id).await?.into(),
    ))
}

fn typed(content_type: &'static str, body: impl IntoResponse) -> Response {
    let mut r = body.into_response();
    r.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    r
}

/// A finished evaluation's report (markdown) or tables (CSV): `report.md`, `kpis.csv`, `days.csv`.
/// A browser reaches it with a bearer token or a signed link from `POST /v1/links`.
#[utoipa::path(get, path = "/v1/evaluations/{id}/{file}", tag = "evaluations", params(("id" = String, Path), ("file" = String, Path, description = "report.md, kpis.csv or days.csv"), ("account" = Option<String>, Query, description = "signed link (POST /v1/links): its account"), ("expires" = Option<i64>, Query, description = "signed link: expiry, Unix seconds"), ("signature" = Option<String>, Query, description = "signed link: HMAC-SHA256, base64url")),
    responses((status = 200, content_type = "text/csv"), (status = 404, body = Problem, content_type = "application/problem+json"), (status = 409, body = Problem, content_type = "application/problem+json")))]
pub async fn evaluation_file(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let (which, content_type) = match file.as_str() {
        "report.md" => (EvaluationText::Report, "text/markdown; charset=utf-8"),
        "kpis.csv" => (EvaluationText::KpisCsv, "text/csv; charset=utf-8"),
        "days.csv" => (EvaluationText::DaysCsv, "text/csv; charset=utf-8"),
        "results.json" => {
            let job = state.services.finished_evaluation(&owner, &id).await?;
            return Ok(Json(job.results).into_response());
        }
        other => {
            return Err(AppError::from(ServiceError::NotFound {
                what: "evaluation file",
                id: other.to_owned(),
                field: None,
            }));
        }
    };
    let text = state.services.evaluation_text(&owner, &id, which).await?;
    Ok(typed(content_type, text))
}

/// A picture of a finished evaluation: `regression`, `day` or `indoor-distribution`, `.svg` or `.png`.
/// A browser's `<img src>` reaches it with a signed link from `POST /v1/links`.
#[utoipa::path(get, path = "/v1/evaluations/{id}/plots/{file}", tag = "evaluations", params(("id" = String, Path), ("file" = String, Path, description = "e.g. regression.svg"), ("account" = Option<String>, Query, description = "signed link (POST /v1/links): its account"), ("expires" = Option<i64>, Query, description = "signed link: expiry, Unix seconds"), ("signature" = Option<String>, Query, description = "signed link: HMAC-SHA256, base64url")),
    responses((status = 200, content_type = "image/svg+xml"), (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 409, description = "The evaluation has not finished", body = Problem, content_type = "application/problem+json")))]
pub async fn evaluation_plot(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let (name, ext) = file.rsplit_once('.').unwrap_or((file.as_str(), ""));
    let bytes = state
        .services
        .evaluation_plot(&owner, &id, name, ext)
        .await?;
    let format = Format::parse(ext).unwrap_or(Format::Svg);
    Ok(typed(format.content_type(), bytes))
}
