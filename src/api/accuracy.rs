//! D-prognosis accuracy: a building's month day by day (`/v1/buildings/{id}/prognosis-accuracy`)
//! and every building's month as a report (`/v1/prognosis-accuracy`, JSON or CSV).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::caller::Caller;
use super::settlements::{MonthQuery, StatementFormat};
use crate::domain::accuracy as domain;
use crate::domain::settlement::four_decimals;
use crate::http::extract::ValidQuery;
use crate::http::problem::{AppError, Problem};
use crate::service::accuracy as service;

type Result<T> = std::result::Result<T, AppError>;

/// D-prognoses against the history over the covered ISPs.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Accuracy {
    /// ISPs the history covers.
    pub isps: usize,
    /// Mean |forecast − actual| per ISP (W).
    pub mae_w: f64,
    /// Mean (forecast − actual) per ISP (W): positive when the prognosis said more than was used.
    pub bias_w: f64,
    /// Σ|forecast − actual| / Σ|actual| (null when nothing was used).
    pub wape: Option<f64>,
    pub forecast_kwh: f64,
    pub actual_kwh: f64,
}

impl From<domain::Accuracy> for Accuracy {
    fn from(a: domain::Accuracy) -> Self {
        Self {
            isps: a.isps,
            mae_w: a.mae_w.round(),
            bias_w: a.bias_w.round(),
            wape: a.wape.map(four_decimals),
            forecast_kwh: four_decimals(a.forecast_kwh),
            actual_kwh: four_decimals(a.actual_kwh),
        }
    }
}

/// A day's first D-prognosis (the day-ahead one, before any revision) against the history.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct DayAccuracy {
    #[schema(value_type = String, format = Date)]
    pub period: String,
    pub d_prognosis_id: String,
    pub isp_duration: String,
    /// `generated` or `aggregator`.
    pub source: String,
    /// ISPs of the day.
    pub day_isps: usize,
    pub accuracy: Accuracy,
}

/// A building's D-prognosis accuracy over a month.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct BuildingAccuracy {
    pub building_id: String,
    pub month: String,
    /// Each local day with a D-prognosis (empty in the report).
    pub days: Vec<DayAccuracy>,
    pub total: Accuracy,
}

fn wire(a: service::BuildingAccuracy, month: &str) -> BuildingAccuracy {
    BuildingAccuracy {
        building_id: a.building_id,
        month: month.to_owned(),
        days: a
            .days
            .into_iter()
            .map(|d| DayAccuracy {
                period: d.period.to_string(),
                d_prognosis_id: d.d_prognosis_id,
                isp_duration: d.isp_duration,
                source: d.source.as_str().into(),
                day_isps: d.day_isps,
                accuracy: d.accuracy.into(),
            })
            .collect(),
        total: a.total.into(),
    }
}

/// How well a building's D-prognoses forecast its meter over a month: each local day's first
/// D-prognosis held against the history ISP by ISP (MAE, bias, WAPE over the covered ISPs).
#[utoipa::path(get, path = "/v1/buildings/{id}/prognosis-accuracy", tag = "settlement",
    params(("id" = String, Path), MonthQuery),
    responses((status = 200, body = BuildingAccuracy),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn get_building_accuracy(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    ValidQuery(query): ValidQuery<MonthQuery>,
) -> Result<Json<BuildingAccuracy>> {
    let a = state
        .services
        .prognosis_accuracy(&owner, &id, &query.month)
        .await?;
    Ok(Json(wire(a, &query.month)))
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ReportQuery {
    /// The month, `YYYY-MM`, of the local days.
    #[param(pattern = r"^[0-9]{4}-(0[1-9]|1[0-2])$")]
    pub month: String,
    /// `json` (default) or `csv` (one line per building).
    #[param(inline)]
    pub format: Option<StatementFormat>,
}

/// Every building's D-prognosis accuracy over a month, one line each.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct AccuracyReport {
    pub month: String,
    pub buildings: Vec<BuildingAccuracy>,
}

fn report_csv(r: &AccuracyReport) -> std::result::Result<String, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "building_id",
        "month",
        "isps",
        "mae_w",
        "bias_w",
        "wape",
        "forecast_kwh",
        "actual_kwh",
    ])?;
    for b in &r.buildings {
        let t = &b.total;
        w.write_record([
            b.building_id.clone(),
            b.month.clone(),
            t.isps.to_string(),
            t.mae_w.to_string(),
            t.bias_w.to_string(),
            t.wape.map(|x| x.to_string()).unwrap_or_default(),
            t.forecast_kwh.to_string(),
            t.actual_kwh.to_string(),
        ])?;
    }
    let bytes = w.into_inner().map_err(|e| e.into_error())?;
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// The account's D-prognosis accuracy report for a month: each building's first D-prognoses of
/// the month's local days against its history; `format=csv` for one line per building.
#[utoipa::path(get, path = "/v1/prognosis-accuracy", tag = "settlement", params(ReportQuery),
    responses((status = 200, description = "JSON, or CSV with format=csv",
               content((AccuracyReport = "application/json"), (String = "text/csv"))),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(month = %query.month))]
pub async fn get_accuracy_report(
    State(state): State<AppState>,
    Caller(owner): Caller,
    ValidQuery(query): ValidQuery<ReportQuery>,
) -> Result<Response> {
    let buildings = state
        .services
        .accuracy_report(&owner, &query.month)
        .await?
        .into_iter()
        .map(|a| wire(a, &query.month))
        .collect();
    let report = AccuracyReport {
        month: query.month.clone(),
        buildings,
    };
    Ok(match query.format.unwrap_or_default() {
        StatementFormat::Json => Json(report).into_response(),
        StatementFormat::Csv => {
            let text = report_csv(&report).map_err(AppError::internal)?;
            ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], text).into_response()
        }
    })
}
