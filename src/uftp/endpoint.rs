//! `POST /shapeshifter/api/v3/message`: the transport checks of the UFTP message-transport
//! appendix, answered synchronously with its HTTP codes; everything semantic is answered later
//! by a signed reply (see `agent`).

use axum::body::Bytes;
use axum::extract::State;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::UftpState as AppState;
use super::agent;
use super::messages::{self, Body};
use crate::domain::keys::PublicKey;
use crate::domain::uftp_log::NewUftpMessage;
use crate::http::problem::Problem;

/// The path of the endpoint (UFTP convention `/shapeshifter/api/v<MAJOR>/message`).
pub const PATH: &str = "/shapeshifter/api/v3/message";

/// A refusal at the transport level, rendered as problem+json.
struct Refusal {
    status: StatusCode,
    kind: &'static str,
    detail: String,
}

impl Refusal {
    fn new(status: u16, kind: &'static str, detail: impl Into<String>) -> Self {
        Self {
            status: StatusCode::from_u16(status).expect("a valid status code"),
            kind,
            detail: detail.into(),
        }
    }
}

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        let problem = Problem {
            kind: format!("https://heatflex.invalid/problems/uftp-{}", self.kind),
            title: self
                .status
                .canonical_reason()
                .unwrap_or(match self.status.as_u16() {
                    419 => "Sender key lookup failed",
                    _ => "Error",
                })
                .to_owned(),
            status: self.status.as_u16(),
            detail: self.detail,
            field: None,
            reference: None,
        };
        let mut response = (self.status, axum::Json(problem)).into_response();
        response.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        if self.status == StatusCode::TOO_MANY_REQUESTS {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        response
    }
}

fn content_type_ok(headers: &HeaderMap) -> Result<(), Refusal> {
    let value = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    let mut parts = value.split(';').map(str::trim);
    let media = parts.next().unwrap_or("");
    if !media.eq_ignore_ascii_case("text/xml") {
        return Err(Refusal::new(
            400,
            "content-type",
            format!("Content-Type must be text/xml, not `{value}`"),
        ));
    }
    for p in parts {
        if let Some(charset) = p
            .split_once('=')
            .filter(|(k, _)| k.trim().eq_ignore_ascii_case("charset"))
            .map(|(_, v)| v.trim().trim_matches('"'))
            && !charset.eq_ignore_ascii_case("utf-8")
        {
            return Err(Refusal::new(
                400,
                "charset",
                format!("the charset must be utf-8, not `{charset}`"),
            ));
        }
    }
    Ok(())
}

/// Receive a UFTP SignedMessage (heatflex is an AGR). 200 with an empty body means the
/// envelope, sender and signature were accepted; the answer follows as a signed POST to the
/// sender's endpoint.
#[utoipa::path(post, path = "/shapeshifter/api/v3/message", tag = "uftp",
    request_body(content = String, content_type = "text/xml", description = "A SignedMessage whose Body is the base64 of crypto_sign(inner XML)"),
    responses(
        (status = 200, description = "Accepted for processing (empty body)"),
        (status = 400, description = "Malformed or schema-invalid envelope or payload, or wrong content type", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "The signature does not verify", body = Problem, content_type = "application/problem+json"),
        (status = 411, description = "Content-Length missing", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body larger than the limit", body = Problem, content_type = "application/problem+json"),
        (status = 419, description = "No key for the sender's domain and role", body = Problem, content_type = "application/problem+json"),
        (status = 429, description = "Too many messages from this sender", body = Problem, content_type = "application/problem+json"),
        (status = 503, description = "UFTP is not configured on this server", body = Problem, content_type = "application/problem+json")))]
#[tracing::instrument(skip_all)]
pub async fn receive(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Response {
    match accept(&state, &headers, body).await {
        Ok(()) => StatusCode::OK.into_response(),
        Err(refusal) => {
            // The detail may quote the sender's bytes: escaped, so no control character reaches
            // the log as itself.
            tracing::info!(status = refusal.status.as_u16(), detail = %refusal.detail.escape_debug(), "UFTP message refused");
            refusal.into_response()
        }
    }
}

async fn accept(
    state: &AppState,
    headers: &HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> Result<(), Refusal> {
    let Some(agent_ref) = state.agent.as_deref() else {
        return Err(Refusal::new(
            503,
            "not-configured",
            "UFTP is not configured: start heatflex with --uftp-domain and a signing key",
        ));
    };
    let text = read_body(headers, body)?;
    let envelope = messages::parse_envelope(&text)
        .map_err(|e| Refusal::new(400, "envelope", format!("SignedMessage: {e}")))?;
    let received_at = chrono::Utc::now();
    let inner = open_signed(state, &envelope).await?;
    // Charged only once the signature verifies: the domain an envelope claims is not the
    // sender until then, and an unsigned flood naming a DSO must not spend that DSO's bucket.
    if let Err(wait) = agent_ref.admit(&envelope.sender_domain) {
        return Err(Refusal::new(
            429,
            "rate-limited",
            format!(
                "too many messages from {}; retry in {} s",
                envelope.sender_domain,
                crate::http::rate_limit::retry_after_secs(wait)
            ),
        ));
    }
    let message = messages::parse_message(&inner)
        .map_err(|e| Refusal::new(400, "payload", format!("payload: {e}")))?;
    let lease = agent_ref.inbound_lease.for_one();
    let seq = state
        .services
        .db
        .insert_inbound(&inbound_record(&envelope, &message, inner), &lease)
        .await
        .map_err(|e| Refusal::new(500, "store", format!("store: {e}")))?;
    crate::telemetry::uftp_message("in", message.kind.name);
    let peer = (envelope.sender_domain, envelope.sender_role);
    let state = state.clone();
    match seq {
        Some(seq) => {
            let held = agent::Held {
                seq,
                lease,
                received_at,
            };
            tokio::spawn(agent::process(state, held, peer, message));
        }
        // A known MessageID whose TimeStamp is out of its window: a replay of a captured
        // message, which gets no signed answer (each would be one more message for its sender).
        None if !agent::timely(agent_ref, &message, received_at) => {
            return Err(Refusal::new(
                400,
                "stale",
                format!(
                    "MessageID {} was already received, and its TimeStamp is outside the window",
                    message.meta.message_id.escape_debug()
                ),
            ));
        }
        None => {
            tokio::spawn(async move {
                agent::reject_duplicate(&state, (&peer.0, peer.1), &message).await;
            });
        }
    }
    Ok(())
}

/// The transport checks of the body: length given, `text/xml` in UTF-8, within the limit.
fn read_body(headers: &HeaderMap, body: Result<Bytes, BytesRejection>) -> Result<String, Refusal> {
    if !headers.contains_key(header::CONTENT_LENGTH) {
        return Err(Refusal::new(
            411,
            "length-required",
            "Content-Length is required",
        ));
    }
    content_type_ok(headers)?;
    let bytes = body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            Refusal::new(
                413,
                "too-large",
                format!(
                    "the message is larger than {} bytes",
                    crate::http::body_limit()
                ),
            )
        } else {
            Refusal::new(400, "body", e.body_text())
        }
    })?;
    String::from_utf8(bytes.to_vec())
        .map_err(|_| Refusal::new(400, "encoding", "the body is not UTF-8"))
}

/// The signed payload, verified with the key registered for the sender's domain and role.
async fn open_signed(state: &AppState, envelope: &messages::Envelope) -> Result<String, Refusal> {
    let participant = state
        .services
        .db
        .participant(&envelope.sender_domain, envelope.sender_role.as_str())
        .await
        .map_err(|e| Refusal::new(500, "store", format!("store: {e}")))?
        .ok_or_else(|| {
            Refusal::new(
                419,
                "unknown-sender",
                format!(
                    "no key is registered for {} as {}",
                    envelope.sender_domain,
                    envelope.sender_role.as_str()
                ),
            )
        })?;
    let key = PublicKey::from_base64(&participant.public_key)
        .map_err(|e| Refusal::new(419, "unknown-sender", format!("registered key: {e}")))?;
    let inner = key.open(&envelope.body).map_err(|e| {
        Refusal::new(
            401,
            "signature",
            format!(
                "SignedMessage@Body: {e} with the key of {}",
                envelope.sender_domain
            ),
        )
    })?;
    String::from_utf8(inner)
        .map_err(|_| Refusal::new(400, "encoding", "the signed payload is not UTF-8"))
}

/// The log row of a received message.
fn inbound_record(
    envelope: &messages::Envelope,
    message: &messages::Message,
    inner: String,
) -> NewUftpMessage {
    let header = match &message.body {
        Body::FlexRequest(r) => Some(&r.header),
        Body::FlexOrder(o) => Some(&o.header),
        _ => None,
    };
    NewUftpMessage {
        peer_domain: envelope.sender_domain.clone(),
        peer_role: envelope.sender_role.as_str().to_owned(),
        message_type: message.kind.name.to_owned(),
        message_id: message.meta.message_id.clone(),
        conversation_id: message.meta.conversation_id.clone(),
        reference_message_id: match &message.body {
            Body::FlexOrder(o) => o.flex_offer_message_id.clone(),
            Body::Answer(a) => a.reference.clone(),
            _ => None,
        },
        record_id: None,
        congestion_point: header.map(|h| h.congestion_point.clone()),
        period: header.map(|h| h.period.to_string()),
        isp_duration: header.map(|h| h.isp_duration.clone()),
        xml: inner,
    }
}
