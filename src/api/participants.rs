//! The UFTP participant registry (`/v1/participants`) and the UFTP message log
//! (`/v1/uftp/messages`): installation-wide, so `admin` only (whoever registers a DSO's key can
//! sign as that DSO).

use axum::Json;
use axum::extract::{Path, State};
use axum::http::StatusCode;
use axum::response::IntoResponse;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};

use super::AppState;
use super::caller::{Admin, Operator};
use super::wire::{Participant, UftpMessage};
use crate::domain::access::Scope;
use crate::domain::participant::ParticipantEntry;
use crate::http::extract::{ValidJson, ValidQuery};
use crate::http::problem::{AppError, Problem};

type Result<T> = std::result::Result<T, AppError>;

/// A participant's key and endpoint.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewParticipant {
    /// Base64 Ed25519 public key (32 bytes, libsodium format).
    #[schema(pattern = r"^[A-Za-z0-9+/]{43}=$")]
    pub public_key: String,
    /// URL their UFTP messages are POSTed to, e.g. `https://dso.example/shapeshifter/api/v3/message`.
    #[schema(pattern = r"^[hH][tT][tT][pP][sS]?://")]
    pub endpoint: String,
    /// For a DSO: the congestion points (UFTP EntityAddresses) it may send FlexRequests for;
    /// a request for any other is refused as Invalid Congestion Point. Default: none.
    #[serde(default)]
    #[schema(max_items = 10000)]
    pub congestion_points: Vec<String>,
    /// For a DSO: the IANA time zone of its market. Its day-ahead D-Prognoses are for its local
    /// day, and `--day-ahead-at` is a local time there. Default `Europe/Stockholm`.
    #[serde(default = "default_time_zone")]
    #[schema(default = "Europe/Stockholm", example = "Europe/Stockholm")]
    pub time_zone: String,
    /// For a DSO: the ISP length of its day-ahead D-Prognoses (`PT15M`, `PT30M`, `PT60M` or
    /// `PT1H`). Default `PT15M`.
    #[serde(default = "default_isp_duration")]
    #[schema(default = "PT15M", example = "PT15M")]
    pub isp_duration: String,
}

fn default_time_zone() -> String {
    crate::domain::participant::DEFAULT_TIME_ZONE.to_owned()
}

fn default_isp_duration() -> String {
    crate::domain::participant::DEFAULT_ISP_DURATION.to_owned()
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct MessageQuery {
    /// Only this conversation (any text without U+0000, which no stored id holds).
    #[param(pattern = r"^[^\x00]*$")]
    pub conversation_id: Option<String>,
    /// Page size, 1..500 (default 100).
    #[param(minimum = 1, maximum = 500)]
    pub limit: Option<i64>,
    /// Messages to skip (default 0).
    #[param(minimum = 0)]
    pub offset: Option<i64>,
}

/// Register or replace a participant (its public key and endpoint).
#[utoipa::path(put, path = "/v1/participants/{role}/{domain}", tag = "uftp",
    params(("role" = String, Path, description = "AGR, CRO or DSO", pattern = "^(AGR|CRO|DSO)$"), ("domain" = String, Path, description = "lower-case Internet domain")),
    request_body = NewParticipant,
    responses((status = 201, body = Participant), (status = 200, body = Participant),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all, fields(%role, %domain))]
pub async fn put_participant(
    State(state): State<AppState>,
    _operator: Operator,
    Path((role, domain)): Path<(String, String)>,
    ValidJson(body): ValidJson<NewParticipant>,
) -> Result<impl IntoResponse> {
    let (participant, created) = state
        .services
        .put_participant(ParticipantEntry {
            domain,
            role,
            public_key: body.public_key,
            endpoint: body.endpoint,
            congestion_points: body.congestion_points,
            time_zone: body.time_zone,
            isp_duration: body.isp_duration,
        })
        .await?;
    let status = super::upserted(created);
    Ok((status, Json(Participant::from(participant))))
}

#[utoipa::path(get, path = "/v1/participants", tag = "uftp",
    responses((status = 200, body = [Participant])))]
pub async fn list_participants(
    State(state): State<AppState>,
    _operator: Operator,
) -> Result<Json<Vec<Participant>>> {
    Ok(Json(
        state
            .services
            .participants()
            .await?
            .into_iter()
            .map(Participant::from)
            .collect(),
    ))
}

#[utoipa::path(get, path = "/v1/participants/{role}/{domain}", tag = "uftp",
    params(("role" = String, Path), ("domain" = String, Path)),
    responses((status = 200, body = Participant), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn get_participant(
    State(state): State<AppState>,
    _operator: Operator,
    Path((role, domain)): Path<(String, String)>,
) -> Result<Json<Participant>> {
    Ok(Json(
        state.services.participant(&domain, &role).await?.into(),
    ))
}

#[utoipa::path(delete, path = "/v1/participants/{role}/{domain}", tag = "uftp",
    params(("role" = String, Path), ("domain" = String, Path)),
    responses((status = 204), (status = 404, body = Problem, content_type = "application/problem+json")))]
pub async fn delete_participant(
    State(state): State<AppState>,
    _operator: Operator,
    Path((role, domain)): Path<(String, String)>,
) -> Result<StatusCode> {
    state.services.delete_participant(&domain, &role).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// UFTP messages received and sent, in order, with delivery state and the peer's answers.
#[utoipa::path(get, path = "/v1/uftp/messages", tag = "uftp", params(MessageQuery),
    responses((status = 200, body = [UftpMessage]), (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn list_messages(
    State(state): State<AppState>,
    Admin(caller): Admin,
    ValidQuery(q): ValidQuery<MessageQuery>,
) -> Result<Json<Vec<UftpMessage>>> {
    // An account's admin sees the messages of its own congestion points; the operator all.
    let account = (!caller.scope.allows(Scope::Operator)).then_some(&caller.account);
    Ok(Json(
        state
            .services
            .uftp_messages(account, q.conversation_id.as_deref(), q.limit, q.offset)
            .await?
            .into_iter()
            .map(UftpMessage::from)
            .collect(),
    ))
}

/// Which account a congestion point is assigned to.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewAssignment {
    /// The account whose buildings may sit on the congestion point.
    #[schema(pattern = r"^[a-z0-9][a-z0-9_-]{0,63}$")]
    pub account: String,
}

/// A congestion point and the account it is assigned to.
#[derive(Debug, Clone, serde::Serialize, ToSchema)]
pub struct CongestionPointAssignment {
    pub congestion_point: String,
    pub account: String,
    pub assigned_at: String,
    /// The point's DSO, which gets its day-ahead D-Prognoses: the DSO participant bound to it
    /// (`congestion_points`); of several bound to it, the one whose FlexRequest for it came
    /// last. Absent: no DSO is bound, or several are and none has sent a request.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dso: Option<String>,
}

impl From<(String, String, String)> for CongestionPointAssignment {
    fn from((congestion_point, account, assigned_at): (String, String, String)) -> Self {
        Self {
            congestion_point,
            account,
            assigned_at,
            dso: None,
        }
    }
}

/// Assign a congestion point to an account (the installation operator's approval): only that
/// account may register buildings on it, and a DSO's FlexRequest for it reaches that account.
#[utoipa::path(put, path = "/v1/congestion-points/{entity_address}", tag = "uftp",
    params(("entity_address" = String, Path, description = "UFTP EntityAddress", pattern = r"^(ean\.[0-9]{12,34}|ea1\.[0-9]{4}-[0-9]{2}\..+:.*)$")),
    request_body = NewAssignment,
    responses((status = 201, description = "Assigned", body = CongestionPointAssignment),
              (status = 200, description = "Assigned to this account already", body = CongestionPointAssignment),
              (status = 409, description = "Assigned to another account", body = Problem, content_type = "application/problem+json"),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn assign_congestion_point(
    State(state): State<AppState>,
    _operator: Operator,
    Path(entity_address): Path<String>,
    ValidJson(body): ValidJson<NewAssignment>,
) -> Result<impl IntoResponse> {
    let (assigned_at, created) = state
        .services
        .assign_congestion_point(&entity_address, &body.account)
        .await?;
    let dso = state
        .services
        .point_dsos()
        .await?
        .remove(&entity_address)
        .map(|d| d.domain);
    let assignment = CongestionPointAssignment {
        congestion_point: entity_address,
        account: body.account,
        assigned_at,
        dso,
    };
    Ok((super::upserted(created), Json(assignment)))
}

/// Every assigned congestion point, with its account and its DSO.
#[utoipa::path(get, path = "/v1/congestion-points", tag = "uftp",
    responses((status = 200, body = [CongestionPointAssignment])))]
pub async fn list_congestion_points(
    State(state): State<AppState>,
    _operator: Operator,
) -> Result<Json<Vec<CongestionPointAssignment>>> {
    let dsos = state.services.point_dsos().await?;
    Ok(Json(
        state
            .services
            .congestion_point_claims()
            .await?
            .into_iter()
            .map(|claim| {
                let mut point = CongestionPointAssignment::from(claim);
                point.dso = dsos.get(&point.congestion_point).map(|d| d.domain.clone());
                point
            })
            .collect(),
    ))
}

/// One congestion point of a day-ahead run: its DSO, its local day and how far it got.
#[derive(Debug, Clone, serde::Serialize, ToSchema)]
pub struct DayAheadPoint {
    pub dso_domain: String,
    pub congestion_point: String,
    /// The DSO's local day the D-Prognosis is for.
    #[schema(value_type = String, format = Date)]
    pub period: chrono::NaiveDate,
    pub time_zone: String,
    pub isp_duration: String,
    /// `queued`, `running` (a replica holds it), `sent` (its D-Prognosis is queued for the
    /// DSO), `skipped` or `failed` (`detail` says why).
    #[schema(value_type = String)]
    pub status: crate::domain::day_ahead::DayAheadStatus,
    /// Claims so far: more than one when a replica died holding it.
    pub attempts: i64,
    /// The point's summed D-prognosis (`GET /v1/d-prognoses/{id}` of the point's account).
    pub prognosis_id: Option<String>,
    /// The UFTP D-Prognosis message (`GET /v1/uftp/messages`).
    pub message_id: Option<String>,
    pub detail: Option<String>,
    pub created_at: String,
    pub updated_at: String,
}

impl From<crate::domain::day_ahead::DayAheadShard> for DayAheadPoint {
    fn from(s: crate::domain::day_ahead::DayAheadShard) -> Self {
        Self {
            dso_domain: s.due.key.dso_domain,
            congestion_point: s.due.key.congestion_point,
            period: s.due.key.period,
            time_zone: s.due.time_zone,
            isp_duration: s.due.isp_duration,
            status: s.status,
            attempts: s.attempts,
            prognosis_id: s.prognosis_id,
            message_id: s.message_id,
            detail: s.detail,
            created_at: s.created_at,
            updated_at: s.updated_at,
        }
    }
}

#[derive(Debug, Clone, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct DayAheadQuery {
    /// Only this local day (`YYYY-MM-DD`); without it, the latest 1,000 points.
    #[param(value_type = Option<String>, format = Date)]
    pub period: Option<chrono::NaiveDate>,
}

/// The day-ahead runs (`--day-ahead-at`): every congestion point due, by day, DSO and point.
#[utoipa::path(get, path = "/v1/day-ahead", tag = "uftp", params(DayAheadQuery),
    responses((status = 200, body = [DayAheadPoint]),
              (status = 422, body = Problem, content_type = "application/problem+json")))]
pub async fn list_day_ahead(
    State(state): State<AppState>,
    _operator: Operator,
    ValidQuery(q): ValidQuery<DayAheadQuery>,
) -> Result<Json<Vec<DayAheadPoint>>> {
    Ok(Json(
        state
            .services
            .day_ahead_shards(q.period)
            .await?
            .into_iter()
            .map(DayAheadPoint::from)
            .collect(),
    ))
}
