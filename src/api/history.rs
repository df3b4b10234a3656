//! A building's history (`/v1/buildings/{id}/history`): meter intervals uploaded as CSV or JSON,
//! read back as stored or aggregated, with the state samples of the same range.

use axum::Json;
use axum::extract::{FromRequest, Path, Request, State};
use axum::response::IntoResponse;
use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::caller::Caller;
use super::measurements::StoredMeasurement;
use crate::domain::history::{Aggregate, Cell, RawRow, Resolution, parse_interval, read_csv};
use crate::http::extract::{ValidQuery, content_type_is, parse_json};
use crate::http::problem::{AppError, Problem};
use crate::service::{self, HistoryUpload};

/// The body limit of an upload: 100,000 rows of every column fit.
pub const HISTORY_BODY_LIMIT_BYTES: usize = 16 * 1024 * 1024;

/// A meter interval as JSON: what the heat pump used from `time` for the upload's interval, and
/// what the house measured over it (blank: `null` or left out).
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HistoryRow {
    /// The interval's start, RFC 3339 with an offset, on the interval's grid.
    #[schema(value_type = String, format = DateTime)]
    pub time: Option<String>,
    /// Heat-pump electricity in the interval, kWh (0 to 30 kW × the interval). Required.
    pub electricity_kwh: Option<f64>,
    /// Mean indoor temperature, °C (0..40).
    #[serde(default)]
    pub indoor_c: Option<f64>,
    /// Mean outdoor temperature, °C (−55..45).
    #[serde(default)]
    pub outdoor_c: Option<f64>,
    /// Mean buffer-tank temperature, °C (5..95).
    #[serde(default)]
    pub tank_c: Option<f64>,
    /// Mean supply temperature, °C (5..95).
    #[serde(default)]
    pub supply_c: Option<f64>,
    /// Heat delivered (a heat meter), kWh.
    #[serde(default)]
    pub heat_kwh: Option<f64>,
}

/// An upload of meter intervals as JSON.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HistoryUploadBody {
    /// The intervals' length (`PT1M`..`PT60M`, `PT1H`); default: the most common step between
    /// rows.
    #[serde(default)]
    #[schema(pattern = r"^PT([1-9]|[1-5][0-9]|60)M$|^PT1H$")]
    pub interval: Option<String>,
    /// 1 to 100,000 intervals, uniform, in order.
    pub rows: Vec<HistoryRow>,
}

/// What an upload stored: every row, new or replacing the stored one with its start.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct HistoryUploaded {
    pub building_id: String,
    /// Rows stored for the first time.
    pub new: usize,
    /// Rows that replaced a stored row with the same start (a meter correction).
    pub replaced: usize,
    /// Seconds.
    pub interval_s: i64,
    #[schema(value_type = String, format = DateTime)]
    pub from: DateTime<Utc>,
    #[schema(value_type = String, format = DateTime)]
    pub to: DateTime<Utc>,
}

/// `interval` of an upload (a JSON body may give it instead).
#[derive(Debug, Clone, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct UploadQuery {
    /// The intervals' length (`PT1M`..`PT60M`, `PT1H`); default: the most common step between
    /// rows.
    #[param(pattern = r"^PT([1-9]|[1-5][0-9]|60)M$|^PT1H$")]
    pub interval: Option<String>,
}

/// An upload's body, CSV (`text/csv`) or JSON, read up to [`HISTORY_BODY_LIMIT_BYTES`].
pub struct UploadBody(pub HistoryUpload);

fn interval_of(text: Option<&str>) -> Result<Option<i64>, AppError> {
    text.map(|t| {
        parse_interval(t).ok_or_else(|| {
            AppError::invalid(
                "interval",
                format!(
                    "`{}` is not an interval of 1 to 60 whole minutes (PT15M, PT1H)",
                    t.escape_debug()
                ),
            )
        })
    })
    .transpose()
}

/// Whether reading a body failed at its length limit (`http_body_util::LengthLimitError`,
/// somewhere in the error's chain).
fn is_length_limit(e: &axum::Error) -> bool {
    let mut source: Option<&dyn std::error::Error> = Some(e);
    while let Some(s) = source {
        if s.to_string() == "length limit exceeded" {
            return true;
        }
        source = s.source();
    }
    false
}

impl<S: Send + Sync> FromRequest<S> for UploadBody {
    type Rejection = AppError;

    async fn from_request(req: Request, _state: &S) -> Result<Self, Self::Rejection> {
        let csv = content_type_is(req.headers(), "text/csv");
        if !csv && !content_type_is(req.headers(), "application/json") {
            return Err(AppError::UnsupportedMediaType {
                accepted: "text/csv or application/json",
            });
        }
        let query = req.uri().query().unwrap_or("").to_owned();
        let too_large = AppError::TooLarge {
            limit: HISTORY_BODY_LIMIT_BYTES,
        };
        let bytes = match axum::body::to_bytes(req.into_body(), HISTORY_BODY_LIMIT_BYTES).await {
            Ok(bytes) => bytes,
            // A body past the limit (read up to it, so the client gets the answer instead of a
            // reset connection); anything else is a body that could not be read.
            Err(e) if is_length_limit(&e) => return Err(too_large),
            Err(e) => {
                return Err(AppError::Malformed {
                    detail: format!("the body could not be read: {e}"),
                });
            }
        };
        // Up to 16 MiB of CSV or JSON to parse: CPU work, off the async runtime.
        tokio::task::spawn_blocking(move || parse_upload(&bytes, csv, &query))
            .await
            .map_err(AppError::internal)?
            .map(Self)
    }
}

/// The rows and interval of an upload's body (`csv`: `text/csv`, else JSON) and query.
fn parse_upload(bytes: &[u8], csv: bool, query: &str) -> Result<HistoryUpload, AppError> {
    let ValidQuery(q) = ValidQuery::<UploadQuery>::parse(query)?;
    if csv {
        let rows = read_csv(bytes).map_err(|e| AppError::invalid(e.field(), e.detail.clone()))?;
        return Ok(HistoryUpload {
            rows,
            interval_s: interval_of(q.interval.as_deref())?,
        });
    }
    let body: HistoryUploadBody = parse_json(bytes)?;
    let rows = body
        .rows
        .into_iter()
        .map(|r| RawRow {
            time: r.time,
            cells: [
                r.electricity_kwh,
                r.indoor_c,
                r.outdoor_c,
                r.tank_c,
                r.supply_c,
                r.heat_kwh,
            ]
            .map(|v| v.map(Cell::Number)),
        })
        .collect();
    if let (Some(a), Some(b)) = (&body.interval, &q.interval)
        && a != b
    {
        return Err(AppError::invalid(
            "interval",
            format!(
                "the query says `{}` and the body `{}`: give one",
                b.escape_debug(),
                a.escape_debug()
            ),
        ));
    }
    Ok(HistoryUpload {
        rows,
        interval_s: interval_of(body.interval.or(q.interval).as_deref())?,
    })
}

/// Upload meter intervals: `text/csv` with a header row (`time`, `electricity_kwh`, and any of
/// `indoor_c`, `outdoor_c`, `tank_c`, `supply_c`, `heat_kwh`), or JSON. Rows are upserted by
/// their start; a bad row is a 422 naming it (`rows[i].column`) and nothing is stored.
#[utoipa::path(post, path = "/v1/buildings/{id}/history", tag = "buildings",
    params(("id" = String, Path), UploadQuery),
    request_body(content(
        (HistoryUploadBody = "application/json"),
        (String = "text/csv", example = "time,electricity_kwh,indoor_c\n2025-12-01T00:00:00+01:00,0.31,21.2\n2025-12-01T00:15:00+01:00,0.29,\n")
    )),
    responses((status = 200, body = HistoryUploaded),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 413, body = Problem, content_type = "application/problem+json"),
              (status = 415, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn upload_history(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    UploadBody(upload): UploadBody,
) -> Result<impl IntoResponse, AppError> {
    let written = state.services.record_history(&owner, &id, upload).await?;
    Ok(Json(HistoryUploaded {
        building_id: id,
        new: written.new,
        replaced: written.replaced,
        interval_s: written.interval_s,
        from: written.from,
        to: written.to,
    }))
}

/// The range and resolution of a read.
#[derive(Debug, Clone, Deserialize, IntoParams)]
#[serde(deny_unknown_fields)]
#[into_params(parameter_in = Query)]
pub struct HistoryQuery {
    /// Start of the range (RFC 3339), inclusive.
    #[param(value_type = String, format = DateTime)]
    pub from: DateTime<Utc>,
    /// End of the range (RFC 3339), exclusive; at most 366 days after `from`.
    #[param(value_type = String, format = DateTime)]
    pub to: DateTime<Utc>,
    /// `PT15M`, `PT1H` or `P1D` (local days of the building's time zone); default: as stored.
    #[param(pattern = r"^(PT15M|PT1H|P1D)$")]
    pub resolution: Option<String>,
}

/// An interval as stored, or a bucket of them.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct HistoryInterval {
    #[schema(value_type = String, format = DateTime)]
    pub time: DateTime<Utc>,
    /// Seconds (a local day: 82,800 to 90,000).
    pub duration_s: i64,
    /// The share of the interval that stored intervals cover (gaps lower it).
    pub coverage: f64,
    /// The sum over the stored intervals, kWh.
    pub electricity_kwh: f64,
    /// Means over the stored intervals that have them, °C.
    pub indoor_c: Option<f64>,
    pub outdoor_c: Option<f64>,
    pub tank_c: Option<f64>,
    pub supply_c: Option<f64>,
    /// The sum, when every stored interval in it has a heat reading, kWh.
    pub heat_kwh: Option<f64>,
}

impl From<Aggregate> for HistoryInterval {
    fn from(a: Aggregate) -> Self {
        let v = a.values;
        Self {
            time: v.start,
            duration_s: a.duration_s,
            coverage: a.coverage,
            electricity_kwh: v.electricity_kwh,
            indoor_c: v.indoor_c,
            outdoor_c: v.outdoor_c,
            tank_c: v.tank_c,
            supply_c: v.supply_c,
            heat_kwh: v.heat_kwh,
        }
    }
}

/// A building's history over a range.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct BuildingHistory {
    pub building_id: String,
    #[schema(value_type = String, format = DateTime)]
    pub from: DateTime<Utc>,
    #[schema(value_type = String, format = DateTime)]
    pub to: DateTime<Utc>,
    /// `PT15M`, `PT1H`, `P1D`, or `null`: as stored.
    pub resolution: Option<String>,
    pub intervals: Vec<HistoryInterval>,
    /// The state samples (measurements) taken in the range.
    pub samples: Vec<StoredMeasurement>,
}

/// Read a building's meter intervals (as stored or aggregated) and state samples over a range.
#[utoipa::path(get, path = "/v1/buildings/{id}/history", tag = "buildings",
    params(("id" = String, Path), HistoryQuery),
    responses((status = 200, body = BuildingHistory),
              (status = 404, body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(building = %id))]
pub async fn get_history(
    State(state): State<AppState>,
    Caller(owner): Caller,
    Path(id): Path<String>,
    ValidQuery(q): ValidQuery<HistoryQuery>,
) -> Result<impl IntoResponse, AppError> {
    let resolution = q
        .resolution
        .as_deref()
        .map(|r| {
            Resolution::parse(r).ok_or_else(|| {
                AppError::invalid(
                    "resolution",
                    format!("`{}` is not PT15M, PT1H or P1D", r.escape_debug()),
                )
            })
        })
        .transpose()?;
    let view: service::HistoryView = state
        .services
        .history(&owner, &id, (q.from, q.to), resolution)
        .await?;
    Ok(Json(BuildingHistory {
        building_id: id,
        from: q.from,
        to: q.to,
        resolution: view.resolution.map(|r| r.as_str().to_owned()),
        intervals: view.intervals.into_iter().map(Into::into).collect(),
        samples: view.samples.into_iter().map(Into::into).collect(),
    }))
}
