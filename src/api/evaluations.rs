//! Season evaluations as jobs: `POST /v1/evaluations` answers 202 with a `Location`; the job runs
//! on a blocking thread (one at a time, the others queue); `GET` gives status, progress and, when
//! done, the results; `DELETE` cancels. Results, tables and pictures are stored in SQLite; a
//! restart marks unfinished jobs failed.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use axum::Json;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use chrono::NaiveDate;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::AppState;
use crate::evaluation::{self, DailyWindow, EvaluationSpec};
use crate::http::extract::ValidJson;
use crate::http::problem::{AppError, Problem};
use crate::plots::{self, Format, PLOTS};
use crate::service::{self, ServiceError};
use crate::store::EvaluationOutput;

/// Running jobs: progress and a cancel flag each, and the queue.
pub struct Jobs {
    running: Mutex<HashMap<String, Arc<JobControl>>>,
    queue: tokio::sync::Semaphore,
}

impl Default for Jobs {
    fn default() -> Self {
        Self::new()
    }
}

impl Jobs {
    pub fn new() -> Self {
        Self {
            running: Mutex::new(HashMap::new()),
            queue: tokio::sync::Semaphore::new(1),
        }
    }

    fn get(&self, id: &str) -> Option<Arc<JobControl>> {
        self.running.lock().ok()?.get(id).cloned()
    }
}

#[derive(Default)]
struct JobControl {
    progress_bits: AtomicU64,
    cancelled: AtomicBool,
}

impl JobControl {
    fn progress(&self) -> f64 {
        f64::from_bits(self.progress_bits.load(Ordering::Relaxed))
    }
}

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

/// An evaluation to run.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewEvaluation {
    pub building_id: String,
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
    /// The congestion schedule (default: the study's 15:00–22:00, 0–0.5 kWh per hour).
    #[serde(default)]
    pub schedule: Option<WindowWire>,
    /// PTU length of the schedule: `PT60M` (the study's).
    #[serde(default)]
    pub isp_duration: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct EvaluationStatus {
    pub id: String,
    pub building_id: String,
    /// `queued`, `running`, `done`, `failed` or `cancelled`.
    pub status: String,
    /// Fraction done, 0..1.
    pub progress: f64,
    pub error: Option<String>,
    pub spec: serde_json::Value,
    /// When done: KPIs per controller, per-day flexibility and regressions.
    pub results: Option<serde_json::Value>,
    /// Downloads (when done).
    pub links: Links,
}

#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Links {
    pub report: String,
    pub kpis_csv: String,
    pub days_csv: String,
    pub plots: Vec<String>,
}

fn links(id: &str) -> Links {
    Links {
        report: format!("/v1/evaluations/{id}/report.md"),
        kpis_csv: format!("/v1/evaluations/{id}/kpis.csv"),
        days_csv: format!("/v1/evaluations/{id}/days.csv"),
        plots: PLOTS
            .iter()
            .flat_map(|p| ["svg", "png"].map(|e| format!("/v1/evaluations/{id}/plots/{p}.{e}")))
            .collect(),
    }
}

async fn status_of(state: &AppState, id: &str) -> Result<EvaluationStatus, AppError> {
    let row = state.services.store.evaluation(id).await?.ok_or_else(|| {
        AppError::from(ServiceError::NotFound {
            what: "evaluation",
            id: id.to_owned(),
            field: None,
        })
    })?;
    let progress = match (&row.status[..], state.jobs.get(id)) {
        ("running", Some(c)) => c.progress(),
        _ => row.progress,
    };
    Ok(EvaluationStatus {
        links: links(&row.id),
        id: row.id,
        building_id: row.building_id,
        status: row.status,
        progress,
        error: row.error,
        spec: row.spec,
        results: row.results,
    })
}

/// Start a season evaluation.
#[utoipa::path(post, path = "/v1/evaluations", tag = "evaluations", request_body = NewEvaluation,
    responses((status = 202, body = EvaluationStatus), (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %body.building_id))]
pub async fn create_evaluation(
    State(state): State<AppState>,
    ValidJson(body): ValidJson<NewEvaluation>,
) -> Result<Response, AppError> {
    let spec = state
        .services
        .evaluation_spec(service::NewEvaluation {
            building_id: body.building_id.clone(),
            policies: body.policies.clone(),
            start: body.start,
            end: body.end,
            isp_duration: body.isp_duration.clone(),
            window: body.schedule.map(|w| DailyWindow {
                start_hour: w.start_hour,
                end_hour: w.end_hour,
                min_kwh_per_h: w.min_kwh_per_h,
                max_kwh_per_h: w.max_kwh_per_h,
            }),
        })
        .await?;
    let id = uuid::Uuid::new_v4().to_string();
    state
        .services
        .store
        .insert_evaluation(
            &id,
            &body.building_id,
            &serde_json::to_value(&spec).map_err(AppError::internal)?,
        )
        .await?;
    spawn_job(state.clone(), id.clone(), spec);
    let status = status_of(&state, &id).await?;
    let mut headers = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/evaluations/{id}")) {
        headers.insert(header::LOCATION, v);
    }
    Ok((StatusCode::ACCEPTED, headers, Json(status)).into_response())
}

fn spawn_job(state: AppState, id: String, spec: EvaluationSpec) {
    let control = Arc::new(JobControl::default());
    if let Ok(mut running) = state.jobs.running.lock() {
        running.insert(id.clone(), Arc::clone(&control));
    }
    tokio::spawn(async move {
        let outcome = run_job(&state, &id, spec, &control).await;
        if let Err(e) = outcome {
            if control.cancelled.load(Ordering::Relaxed) {
                tracing::info!(evaluation = %id, "cancelled");
            } else {
                tracing::error!(evaluation = %id, error = %e, "evaluation failed");
                let _ = state
                    .services
                    .store
                    .set_evaluation_status(&id, "failed", control.progress(), Some(&e))
                    .await;
            }
        }
        if let Ok(mut running) = state.jobs.running.lock() {
            running.remove(&id);
        }
    });
}

async fn run_job(
    state: &AppState,
    id: &str,
    spec: EvaluationSpec,
    control: &Arc<JobControl>,
) -> Result<(), String> {
    let _turn = state
        .jobs
        .queue
        .acquire()
        .await
        .map_err(|e| e.to_string())?;
    if control.cancelled.load(Ordering::Relaxed) {
        return Err("cancelled".into());
    }
    if !state
        .services
        .store
        .set_evaluation_status(id, "running", 0.0, None)
        .await
        .map_err(|e| e.to_string())?
    {
        return Err("cancelled".into());
    }
    let (data, controllers, ctl) = (
        Arc::clone(&state.services.data),
        Arc::clone(&state.services.controllers),
        Arc::clone(control),
    );
    let out = tokio::task::spawn_blocking(move || -> Result<EvaluationOutput, String> {
        let results = evaluation::evaluate(&data, &controllers, &spec, |f| {
            ctl.progress_bits
                .store((f * 0.95).to_bits(), Ordering::Relaxed);
            !ctl.cancelled.load(Ordering::Relaxed)
        })
        .map_err(|e| format!("{e:#}"))?;
        let mut pictures = Vec::new();
        for plot in PLOTS {
            for (ext, format) in [("svg", Format::Svg), ("png", Format::Png)] {
                pictures.push((
                    plot.to_owned(),
                    ext.to_owned(),
                    plots::render(&results, plot, format)?,
                ));
            }
        }
        Ok(EvaluationOutput {
            results: serde_json::to_value(&results).map_err(|e| e.to_string())?,
            report: results.markdown("POST /v1/evaluations"),
            kpis_csv: results.kpi_csv(),
            days_csv: results.days_csv(),
            plots: pictures,
        })
    })
    .await
    .map_err(|e| e.to_string())??;
    state
        .services
        .store
        .finish_evaluation(id, &out)
        .await
        .map_err(|e| e.to_string())?;
    Ok(())
}

#[utoipa::path(get, path = "/v1/evaluations/{id}", tag = "evaluations", params(("id" = String, Path)),
    responses((status = 200, body = EvaluationStatus), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_evaluation(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<EvaluationStatus>, AppError> {
    Ok(Json(status_of(&state, &id).await?))
}

/// Cancel a queued or running evaluation.
#[utoipa::path(delete, path = "/v1/evaluations/{id}", tag = "evaluations", params(("id" = String, Path)),
    responses((status = 200, body = EvaluationStatus), (status = 404, body = Problem, content_type = "application/problem+json"), (status = 409, body = Problem, content_type = "application/problem+json")))]
pub async fn cancel_evaluation(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<EvaluationStatus>, AppError> {
    let current = status_of(&state, &id).await?;
    if let Some(c) = state.jobs.get(&id) {
        c.cancelled.store(true, Ordering::Relaxed);
    }
    if !state
        .services
        .store
        .set_evaluation_status(
            &id,
            "cancelled",
            current.progress,
            Some("cancelled by the client"),
        )
        .await?
    {
        return Err(AppError::from(ServiceError::Conflict {
            field: None,
            detail: format!(
                "evaluation {id} is {} and cannot be cancelled",
                current.status
            ),
        }));
    }
    Ok(Json(status_of(&state, &id).await?))
}

async fn finished(state: &AppState, id: &str) -> Result<(), AppError> {
    let s = status_of(state, id).await?;
    if s.status != "done" {
        return Err(AppError::from(ServiceError::Conflict {
            field: None,
            detail: format!("evaluation {id} is {}, not done", s.status),
        }));
    }
    Ok(())
}

fn typed(content_type: &'static str, body: impl IntoResponse) -> Response {
    let mut r = body.into_response();
    r.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    r
}

/// A finished evaluation's report (markdown) or tables (CSV): `report.md`, `kpis.csv`, `days.csv`.
#[utoipa::path(get, path = "/v1/evaluations/{id}/{file}", tag = "evaluations", params(("id" = String, Path), ("file" = String, Path, description = "report.md, kpis.csv or days.csv")),
    responses((status = 200, content_type = "text/csv"), (status = 404, body = Problem, content_type = "application/problem+json"), (status = 409, body = Problem, content_type = "application/problem+json")))]
pub async fn evaluation_file(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let (column, content_type) = match file.as_str() {
        "report.md" => ("report", "text/markdown; charset=utf-8"),
        "kpis.csv" => ("kpis_csv", "text/csv; charset=utf-8"),
        "days.csv" => ("days_csv", "text/csv; charset=utf-8"),
        "results.json" => {
            finished(&state, &id).await?;
            return Ok(Json(status_of(&state, &id).await?.results).into_response());
        }
        other => {
            return Err(AppError::from(ServiceError::NotFound {
                what: "evaluation file",
                id: other.to_owned(),
                field: None,
            }));
        }
    };
    finished(&state, &id).await?;
    let text = state
        .services
        .store
        .evaluation_text(&id, column)
        .await?
        .unwrap_or_default();
    Ok(typed(content_type, text))
}

/// A picture of a finished evaluation: `regression`, `day` or `indoor-distribution`, `.svg` or `.png`.
#[utoipa::path(get, path = "/v1/evaluations/{id}/plots/{file}", tag = "evaluations", params(("id" = String, Path), ("file" = String, Path, description = "e.g. regression.svg")),
    responses((status = 200, content_type = "image/svg+xml"), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn evaluation_plot(
    State(state): State<AppState>,
    Path((id, file)): Path<(String, String)>,
) -> Result<Response, AppError> {
    let (name, ext) = file.rsplit_once('.').unwrap_or((file.as_str(), ""));
    let format = Format::parse(ext)
        .filter(|_| PLOTS.contains(&name))
        .ok_or_else(|| {
            AppError::from(ServiceError::NotFound {
                what: "plot",
                id: file.clone(),
                field: None,
            })
        })?;
    finished(&state, &id).await?;
    let bytes = state
        .services
        .store
        .evaluation_plot(&id, name, ext)
        .await?
        .ok_or_else(|| {
            AppError::from(ServiceError::NotFound {
                what: "plot",
                id: file.clone(),
                field: None,
            })
        })?;
    Ok(typed(format.content_type(), bytes))
}
