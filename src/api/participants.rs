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
use super::caller::Admin;
use super::wire::{Participant, UftpMessage};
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
    _admin: Admin,
    Path((role, domain)): Path<(String, String)>,
    ValidJson(body): ValidJson<NewParticipant>,
) -> Result<impl IntoResponse> {
    let (participant, created) = state
        .services
        .put_participant(&domain, &role, &body.public_key, &body.endpoint)
        .await?;
    let status = super::upserted(created);
    Ok((status, Json(Participant::from(participant))))
}

#[utoipa::path(get, path = "/v1/participants", tag = "uftp",
    responses((status = 200, body = [Participant])))]
pub async fn list_participants(
    State(state): State<AppState>,
    _admin: Admin,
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
    _admin: Admin,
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
    _admin: Admin,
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
    _admin: Admin,
    ValidQuery(q): ValidQuery<MessageQuery>,
) -> Result<Json<Vec<UftpMessage>>> {
    Ok(Json(
        state
            .services
            .uftp_messages(q.conversation_id.as_deref(), q.limit, q.offset)
            .await?
            .into_iter()
            .map(UftpMessage::from)
            .collect(),
    ))
}
