//! The AGR participant: its settings, the processing of received messages (after the endpoint
//! has answered HTTP 200) and the outbox that delivers heatflex's signed replies, in order per
//! peer, retrying with exponential back-off on 5xx, 404, 429, timeouts and refused connections.

use std::time::Duration;

use chrono::{DateTime, SecondsFormat, Utc};

use super::UftpState as AppState;
use super::messages::{self as m, Body, Message, Meta, Role};
use super::xml::Element;
use crate::domain::Owner;
use crate::domain::RejectionReason;
use crate::domain::jobs::Lease;
use crate::domain::keys::PrivateKey;
use crate::domain::records::{Disposition, FlexOffer, FlexRequest, FlexRequestIsp, OfferOption};
use crate::domain::uftp_log::{NewUftpMessage, UftpMessage};
use crate::http::rate_limit::KeyedBuckets;
use crate::service::{NewOrder, ServiceError};
use crate::store::InboundAnswer;

/// Delivery retries (the spec: temporary failures are retried with back-off for at least 1 h).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetryPolicy {
    /// Delay before the first retry; doubles after each failure.
    pub first_delay: Duration,
    pub max_delay: Duration,
    /// A message not delivered this long after it was queued is given up.
    pub give_up_after: Duration,
    /// Timeout of one POST.
    pub request_timeout: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self {
            first_delay: Duration::from_secs(1),
            max_delay: Duration::from_secs(300),
            give_up_after: Duration::from_secs(3600),
            request_timeout: Duration::from_secs(10),
        }
    }
}

impl RetryPolicy {
    /// When to try again after the `attempts`-th failure (counting from 0), or `None` once the
    /// message has waited `give_up_after` since it was queued.
    pub fn next_attempt(
        &self,
        attempts: i64,
        queued: DateTime<Utc>,
        now: DateTime<Utc>,
    ) -> Option<DateTime<Utc>> {
        let delay = self
            .first_delay
            .saturating_mul(2u32.saturating_pow(attempts.clamp(0, 30) as u32))
            .min(self.max_delay);
        let next = now + chrono::Duration::from_std(delay).ok()?;
        let give_up = queued + chrono::Duration::from_std(self.give_up_after).ok()?;
        (next <= give_up).then_some(next)
    }
}

/// Incoming messages per sender domain: a token bucket.
pub use crate::http::rate_limit::RateLimit;

/// The UFTP endpoint's default: 20 messages a second per sender, bursts of 100.
pub const DEFAULT_RATE_LIMIT: RateLimit = RateLimit {
    per_second: 20.0,
    burst: 100.0,
};

/// heatflex's identity as a UFTP participant.
#[derive(Debug, Clone)]
pub struct UftpSettings {
    /// Our Internet domain (SenderDomain of everything we send).
    pub domain: String,
    pub signing_key: PrivateKey,
    pub retry: RetryPolicy,
    pub rate_limit: RateLimit,
    /// How far a received message's TimeStamp may lie from the receiving clock, either way;
    /// beyond it the message is refused ("Invalid Message"), so a captured message cannot be
    /// replayed later.
    pub timestamp_window: Duration,
    /// How long (of the service's clock) a received message, and a peer's outbox, are held by
    /// the process working on them without renewing ([`DEFAULT_LEASE`]).
    pub lease: Duration,
}

/// The default window of a received TimeStamp: three hours, since a sender retries a message
/// that failed for at least an hour (the spec) and clocks drift.
pub const DEFAULT_TIMESTAMP_WINDOW: Duration = Duration::from_secs(3 * 3600);

/// A participant from the configuration file (its fields as the API takes them).
pub type ParticipantSeed = crate::domain::participant::ParticipantEntry;

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ParticipantsFile {
    #[serde(default)]
    participant: Vec<ParticipantSeed>,
}

/// Reads `[[participant]]` tables from a TOML file, each checked as the API checks it.
pub fn read_participants(path: &std::path::Path) -> anyhow::Result<Vec<ParticipantSeed>> {
    let text =
        std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let file: ParticipantsFile =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    for (i, p) in file.participant.iter().enumerate() {
        crate::service::check_participant_entry(p).map_err(|e| {
            anyhow::anyhow!(
                "{}: participant {} ({}): {e}",
                path.display(),
                i + 1,
                e.field().unwrap_or("participant")
            )
        })?;
    }
    Ok(file.participant)
}

/// The running participant: settings, the HTTP client of the outbox, rate limits.
pub struct Agent {
    pub settings: UftpSettings,
    /// What this process holds the messages it received under while it processes them.
    pub inbound_lease: Lease,
    http: reqwest::Client,
    /// Wakes the outbox when a message is queued.
    pub(super) wake: tokio::sync::Notify,
    buckets: KeyedBuckets,
}

impl Agent {
    pub fn new(settings: UftpSettings) -> anyhow::Result<Self> {
        // No redirects: a message goes to the endpoint registered for its recipient and nowhere
        // else (a redirect would carry a signed message to an address nobody registered).
        let http = reqwest::Client::builder()
            .timeout(settings.retry.request_timeout)
            .redirect(reqwest::redirect::Policy::none())
            .build()?;
        Ok(Self {
            inbound_lease: Lease::for_this_process("inbound", settings.lease),
            buckets: KeyedBuckets::new(settings.rate_limit),
            settings,
            http,
            wake: tokio::sync::Notify::new(),
        })
    }

    /// Takes one token of `sender`'s bucket (an authenticated sender), or says how long until
    /// one is there.
    pub fn admit(&self, sender: &str) -> Result<(), std::time::Duration> {
        self.buckets.take(sender)
    }
}

pub(super) fn agent(state: &AppState) -> &Agent {
    state
        .agent
        .as_deref()
        .expect("UFTP processing runs only when UFTP is configured")
}

pub(super) fn timestamp(t: DateTime<Utc>) -> String {
    t.to_rfc3339_opts(SecondsFormat::Millis, true)
}

/// What a message refers to, for the log.
#[derive(Default)]
pub(super) struct Links {
    pub(super) reference: Option<String>,
    pub(super) record: Option<String>,
    pub(super) header: Option<m::FlexHeader>,
}

/// Queues a message to a peer and wakes the outbox; returns its MessageID.
pub(super) async fn send(
    state: &AppState,
    peer_domain: &str,
    peer_role: Role,
    meta: &Meta,
    element: Element,
    links: Links,
) -> Result<String, sqlx::Error> {
    let record = NewUftpMessage {
        peer_domain: peer_domain.to_owned(),
        peer_role: peer_role.as_str().to_owned(),
        message_type: element.name.to_owned(),
        message_id: meta.message_id.clone(),
        conversation_id: meta.conversation_id.clone(),
        reference_message_id: links.reference,
        record_id: links.record,
        congestion_point: links.header.as_ref().map(|h| h.congestion_point.clone()),
        period: links.header.as_ref().map(|h| h.period.to_string()),
        isp_duration: links.header.as_ref().map(|h| h.isp_duration.clone()),
        xml: element.to_document(),
    };
    if state.services.db.enqueue_outbound(&record).await?.is_some() {
        crate::telemetry::uftp_message("out", &record.message_type);
    } else {
        tracing::info!(message_id = %meta.message_id, "already queued by an earlier run");
    }
    agent(state).wake.notify_one();
    Ok(meta.message_id.clone())
}

/// Which MessageID a reply gets.
#[derive(Clone, Copy)]
enum ReplyId {
    /// Derived from the received message and the reply's type: processing the message again after
    /// a crash queues the same message, once, so the peer never gets two answers to one message.
    Derived,
    /// A fresh one: each arrival of a duplicate MessageID gets its own rejection.
    Fresh,
}

/// The metadata of a message sent to `peer` because of `msg` (as `kind`): from us, in the
/// sender's conversation unless `conversation` says otherwise.
fn reply_meta(
    state: &AppState,
    peer: &str,
    msg: &Message,
    kind: &str,
    id: ReplyId,
    conversation: Option<&str>,
) -> Meta {
    let ours = &agent(state).settings.domain;
    let mut meta = m::new_meta(
        ours,
        peer,
        Some(conversation.unwrap_or(&msg.meta.conversation_id)),
    );
    if let ReplyId::Derived = id {
        meta.message_id = m::derived_message_id(ours, peer, &msg.meta.message_id, kind);
    }
    meta
}

/// Sends the response type of `msg` (if it has one), rejected with `reason` or accepted.
async fn respond(
    state: &AppState,
    peer: (&str, Role),
    msg: &Message,
    rejection: Option<&str>,
    record: Option<String>,
    id: ReplyId,
) -> Result<(), sqlx::Error> {
    respond_with(state, peer, msg, rejection, record, id, None).await
}

/// [`respond`], with a FlexSettlementResponse's order statuses (`None`: each of the message's
/// orders disputed with the rejection, or accepted without one).
async fn respond_with(
    state: &AppState,
    peer: (&str, Role),
    msg: &Message,
    rejection: Option<&str>,
    record: Option<String>,
    id: ReplyId,
    statuses: Option<Vec<m::OrderSettlementStatus>>,
) -> Result<(), sqlx::Error> {
    let Some((name, reference_attr)) = msg.kind.response else {
        return Ok(());
    };
    let meta = reply_meta(state, peer.0, msg, name, id, None);
    let element = if name == "FlexSettlementResponse" {
        let statuses = statuses.unwrap_or_else(|| {
            let listed: Vec<Option<String>> = match &msg.body {
                Body::FlexSettlement(s) => {
                    s.orders.iter().map(|o| o.order_reference.clone()).collect()
                }
                _ => Vec::new(),
            };
            // The XSD wants at least one status.
            let listed = if listed.is_empty() {
                vec![None]
            } else {
                listed
            };
            listed
                .into_iter()
                .map(|order_reference| m::OrderSettlementStatus {
                    order_reference,
                    dispute_reason: rejection.map(str::to_owned),
                })
                .collect()
        });
        m::flex_settlement_response(&meta, &msg.meta.message_id, rejection, &statuses)
    } else if name == "TestMessageResponse" {
        // 3.1.0 has no Result on a TestMessageResponse: a rejection cannot be expressed.
        if rejection.is_some() {
            return Ok(());
        }
        m::test_message_response(&meta)
    } else {
        m::response(name, reference_attr, &meta, &msg.meta.message_id, rejection)
    };
    let links = Links {
        reference: Some(msg.meta.message_id.clone()),
        record,
        header: None,
    };
    send(state, peer.0, peer.1, &meta, element, links).await?;
    Ok(())
}

/// A rejection: the standard reason, then what exactly was wrong.
struct Rejection {
    reason: String,
}

impl Rejection {
    fn new(reason: RejectionReason, detail: impl std::fmt::Display) -> Self {
        Self {
            reason: format!("{reason}: {detail}"),
        }
    }

    fn of(e: &ServiceError) -> Self {
        if let ServiceError::Internal(message) = e.untagged() {
            // Internals stay in the log; the peer gets the reference.
            let reference = uuid::Uuid::new_v4().to_string();
            tracing::error!(%reference, %message, "internal error answering a UFTP message");
            return Self::new(
                RejectionReason::InvalidMessage,
                format!("heatflex could not answer (internal error, reference {reference})"),
            );
        }
        let detail = match e.field() {
            Some(field) => format!("{e} (field `{field}`)"),
            None => e.to_string(),
        };
        Self::new(e.rejection_reason(), detail)
    }
}

/// What processing a message gave: accepted (with the record made) or rejected.
type Processed = Result<Option<String>, Rejection>;

/// Replies to a duplicate MessageID without processing it again.
pub async fn reject_duplicate(state: &AppState, peer: (&str, Role), msg: &Message) {
    let rejection = Rejection::new(
        RejectionReason::DuplicateIdentifier,
        format!(
            "MessageID {} was already received from {}",
            msg.meta.message_id, peer.0
        ),
    );
    if let Err(e) = respond(
        state,
        peer,
        msg,
        Some(&rejection.reason),
        None,
        ReplyId::Fresh,
    )
    .await
    {
        tracing::error!(error = %e, "cannot queue the duplicate rejection");
    }
}

/// A received message as it is held for processing: its row, the lease its processing holds
/// it under, and when it was received.
pub struct Held {
    pub seq: i64,
    pub lease: Lease,
    pub received_at: DateTime<Utc>,
}

/// Processes a logged message (after HTTP 200 was answered) and records the outcome. The lease
/// is renewed while it runs, so that a slow answer (a large congestion point) is not taken over
/// and started again in parallel; only the lease's holder records the outcome.
#[tracing::instrument(skip_all, fields(seq = held.seq, kind = msg.kind.name, message_id = %msg.meta.message_id))]
pub async fn process(state: AppState, held: Held, peer: (String, Role), msg: Message) {
    let heartbeat = {
        let (db, seq, lease) = (state.services.db.clone(), held.seq, held.lease.clone());
        let beat = state.services.settings.clock.real_span(lease.duration / 3);
        crate::service::keep_renewing(beat, "a received message", move || {
            let (db, lease) = (db.clone(), lease.clone());
            async move { db.renew_inbound(seq, &lease).await }
        })
    };
    let peer_ref = (peer.0.as_str(), peer.1);
    let outcome = match check_routing(&state, peer_ref, &msg, held.received_at) {
        Err(r) => Err(r),
        Ok(()) => dispatch(&state, peer_ref, &msg).await,
    };
    let stored = match &outcome {
        Ok(record) => {
            let answer = InboundAnswer {
                result: msg.kind.response.map(|_| "Accepted"),
                reason: None,
                record_id: record.as_deref(),
            };
            state
                .services
                .db
                .finish_inbound(held.seq, &held.lease, answer)
                .await
        }
        Err(rejection) => {
            tracing::info!(reason = %rejection.reason, "rejected");
            match respond(
                &state,
                peer_ref,
                &msg,
                Some(&rejection.reason),
                None,
                ReplyId::Derived,
            )
            .await
            {
                Ok(()) => {
                    let answer = InboundAnswer {
                        result: Some("Rejected"),
                        reason: Some(&rejection.reason),
                        record_id: None,
                    };
                    state
                        .services
                        .db
                        .finish_inbound(held.seq, &held.lease, answer)
                        .await
                }
                Err(e) => Err(e),
            }
        }
    };
    heartbeat.abort();
    match stored {
        Ok(true) => {}
        Ok(false) => tracing::warn!(
            "the message's lease was lost before its processing ended: the holder's outcome stands"
        ),
        Err(e) => tracing::error!(error = %e, "cannot record the outcome of a UFTP message"),
    }
}

/// Processes again the received messages whose processing did not finish and whose lease has
/// expired (their process stopped: this one before a restart, or another replica).
pub async fn take_over_inbound(state: &AppState) -> Result<usize, sqlx::Error> {
    let lease = agent(state).inbound_lease.for_one();
    let pending = state.services.db.claim_inbound(&lease).await?;
    let n = pending.len();
    for row in pending {
        let Some(role) = Role::parse(&row.peer_role) else {
            continue;
        };
        let received_at = DateTime::parse_from_rfc3339(&row.created_at)
            .map_or_else(|_| Utc::now(), |t| t.with_timezone(&Utc));
        match m::parse_message(&row.xml) {
            Ok(msg) => {
                let held = Held {
                    seq: row.seq,
                    lease: lease.clone(),
                    received_at,
                };
                tokio::spawn(process(state.clone(), held, (row.peer_domain, role), msg));
            }
            Err(e) => tracing::error!(seq = row.seq, error = %e, "stored message no longer parses"),
        }
    }
    Ok(n)
}

/// Whether a message's TimeStamp lies within the window of the clock that received it.
pub fn timely(agent: &Agent, msg: &Message, received_at: DateTime<Utc>) -> bool {
    let window = chrono::Duration::from_std(agent.settings.timestamp_window)
        .unwrap_or(chrono::Duration::MAX);
    (msg.meta.time_stamp.with_timezone(&Utc) - received_at).abs() <= window
}

/// The envelope and addressing checks the spec asks for after the signature.
fn check_routing(
    state: &AppState,
    peer: (&str, Role),
    msg: &Message,
    received_at: DateTime<Utc>,
) -> Result<(), Rejection> {
    if !timely(agent(state), msg, received_at) {
        return Err(Rejection::new(
            RejectionReason::InvalidMessage,
            format!(
                "TimeStamp {} is more than {} minutes from the time it was received ({})",
                msg.meta.time_stamp.to_rfc3339(),
                agent(state).settings.timestamp_window.as_secs() / 60,
                timestamp(received_at)
            ),
        ));
    }
    if msg.meta.sender_domain != peer.0 {
        return Err(Rejection::new(
            RejectionReason::InvalidSender,
            format!(
                "SenderDomain {} differs from the SignedMessage's {}",
                msg.meta.sender_domain, peer.0
            ),
        ));
    }
    if !msg.kind.agr_accepts {
        return Err(Rejection::new(
            RejectionReason::InvalidMessage,
            format!("'{}' is not a message an AGR accepts", msg.kind.name),
        ));
    }
    if msg.meta.recipient_domain != agent(state).settings.domain {
        return Err(Rejection::new(
            RejectionReason::UnknownRecipient,
            format!(
                "RecipientDomain {} is not this participant ({})",
                msg.meta.recipient_domain,
                agent(state).settings.domain
            ),
        ));
    }
    let from_dso_only = !matches!(msg.kind.name, "TestMessage" | "TestMessageResponse")
        && !msg.kind.name.starts_with("AGRPortfolio");
    if from_dso_only && peer.1 != Role::Dso {
        return Err(Rejection::new(
            RejectionReason::InvalidSender,
            format!(
                "{} comes from a DSO, not a {}",
                msg.kind.name,
                peer.1.as_str()
            ),
        ));
    }
    Ok(())
}

async fn dispatch(state: &AppState, peer: (&str, Role), msg: &Message) -> Processed {
    let internal = |e: sqlx::Error| {
        tracing::error!(error = %e, "store");
        Rejection::new(
            RejectionReason::InvalidMessage,
            "heatflex could not store the message",
        )
    };
    match (&msg.body, msg.kind.name) {
        (Body::FlexRequest(request), _) => on_flex_request(state, peer, msg, request).await,
        (Body::FlexOrder(order), _) => on_flex_order(state, peer, msg, order).await,
        (Body::FlexSettlement(settlement), _) => {
            on_flex_settlement(state, peer, msg, settlement).await
        }
        (Body::Answer(answer), _) => {
            let reference = answer.reference.as_deref().unwrap_or_default();
            let known = state
                .services
                .db
                .record_peer_answer(
                    peer.0,
                    reference,
                    answer.result.as_deref().unwrap_or_default(),
                    answer.rejection_reason.as_deref(),
                )
                .await
                .map_err(internal)?;
            if !known {
                tracing::warn!(reference, "an answer to a message heatflex did not send");
            }
            Ok(None)
        }
        (_, "TestMessage") => {
            respond(state, peer, msg, None, None, ReplyId::Derived)
                .await
                .map_err(internal)?;
            Ok(None)
        }
        (_, "FlexReservationUpdate") => Err(Rejection::new(
            RejectionReason::InvalidMessage,
            "heatflex holds no reservation contracts",
        )),
        // TestMessageResponse and the rest: logged, nothing to answer.
        _ => Ok(None),
    }
}

/// A DSO's FlexSettlement, checked order by order and ISP by ISP against heatflex's settlement
/// of the same orders from the history (`docs/settlement.md`): each order Accepted, or Disputed
/// naming the ISPs and both values; Rejected ("Missing Settlement Items") when an order of the
/// DSO in the period is not listed.
async fn on_flex_settlement(
    state: &AppState,
    peer: (&str, Role),
    msg: &Message,
    settlement: &m::FlexSettlement,
) -> Processed {
    use crate::domain::settlement::{StatedIsp, StatedOrder, dispute_reason, disputes};
    let failed = |e: ServiceError| Rejection::of(&e);
    let internal = |e: sqlx::Error| Rejection::of(&ServiceError::from(e));
    if settlement.period_end < settlement.period_start {
        return Err(Rejection::new(
            RejectionReason::InvalidMessage,
            format!(
                "PeriodEnd {} is before PeriodStart {}",
                settlement.period_end, settlement.period_start
            ),
        ));
    }
    // Every account with a building on the DSO's congestion points, and its orders of the DSO in
    // the period.
    let points = state
        .services
        .db
        .participant(peer.0, Role::Dso.as_str())
        .await
        .map_err(internal)?
        .map(|p| p.congestion_points)
        .unwrap_or_default();
    let mut owners: Vec<Owner> = Vec::new();
    for point in &points {
        if let Some((owner, _)) = state
            .services
            .db
            .building_on_congestion_point(point)
            .await
            .map_err(internal)?
            && !owners.contains(&owner)
        {
            owners.push(owner);
        }
    }
    let mut ours = Vec::new();
    for owner in &owners {
        ours.extend(
            state
                .services
                .dso_settlements(
                    owner,
                    peer.0,
                    (settlement.period_start, settlement.period_end),
                )
                .await
                .map_err(failed)?,
        );
    }
    let mut matched = vec![false; ours.len()];
    let mut statuses = Vec::new();
    for listed in &settlement.orders {
        let found = ours.iter().position(|o| {
            Some(&o.order_reference) == listed.order_reference.as_ref()
                && o.period == listed.period
                && o.congestion_point == listed.congestion_point
        });
        let reason = match found {
            None => Some(format!(
                "heatflex has no order {} of {} on {} from {}",
                listed
                    .order_reference
                    .as_deref()
                    .unwrap_or("(no OrderReference)"),
                listed.period,
                listed.congestion_point,
                peer.0
            )),
            Some(k) => {
                matched[k] = true;
                let stated = StatedOrder {
                    isps: listed
                        .isps
                        .iter()
                        .flat_map(|i| {
                            (i.start..i.start + i.duration).map(move |start| StatedIsp {
                                start,
                                baseline_w: i.baseline_power as f64,
                                ordered_w: i.ordered_flex_power as f64,
                                actual_w: i.actual_power as f64,
                                delivered_w: i.delivered_flex_power as f64,
                                deficiency_w: i.power_deficiency as f64,
                            })
                        })
                        .collect(),
                    price: listed.price,
                    penalty: listed.penalty,
                    net: listed.net_settlement,
                };
                // heatflex's figures are whole watts on the wire, as the DSO's.
                let mut rounded = ours[k].totals.clone();
                for i in &mut rounded.isps {
                    *i = i.in_whole_watts();
                }
                dispute_reason(&disputes(&rounded, &stated, &ours[k].contract))
            }
        };
        if let Some(r) = &reason {
            tracing::info!(order = ?listed.order_reference, reason = %r, "FlexSettlement disputed");
        }
        statuses.push(m::OrderSettlementStatus {
            order_reference: listed.order_reference.clone(),
            dispute_reason: reason,
        });
    }
    let missing: Vec<&str> = ours
        .iter()
        .zip(&matched)
        .filter(|(_, m)| !**m)
        .map(|(o, _)| o.order_reference.as_str())
        .collect();
    let rejection =
        (!missing.is_empty()).then(|| format!("Missing Settlement Items: {}", missing.join(", ")));
    if statuses.is_empty() {
        statuses.push(m::OrderSettlementStatus {
            order_reference: None,
            dispute_reason: rejection.clone(),
        });
    }
    respond_with(
        state,
        peer,
        msg,
        rejection.as_deref(),
        None,
        ReplyId::Derived,
        Some(statuses),
    )
    .await
    .map_err(internal)?;
    Ok(None)
}

async fn on_flex_request(
    state: &AppState,
    peer: (&str, Role),
    msg: &Message,
    request: &m::FlexRequest,
) -> Processed {
    let header = &request.header;
    let internal = |e: sqlx::Error| Rejection::of(&ServiceError::from(e));
    let (owner, sent) = route(state, peer.0, header).await?;
    let body = flex_request_of(
        peer.0,
        msg,
        request,
        sent.as_ref().and_then(|s| s.record_id.clone()),
    );
    // Accepted with HTTP 200 already: it waits for its account's slot rather than be refused.
    let _slot = state
        .services
        .admission
        .wait(&owner)
        .await
        .map_err(|e| Rejection::of(&e))?;
    let answer = match state.services.answer_flex_request(&owner, body).await {
        Ok(answered) => answered.answer(),
        Err(e) => return Err(Rejection::of(&e)),
    };
    if !answer.accepted() {
        let reason = answer
            .response
            .rejection_reason
            .clone()
            .unwrap_or_else(|| RejectionReason::InvalidMessage.as_str().into());
        tracing::info!(flex_request = %answer.id, %reason, "FlexRequest rejected");
        return Err(Rejection { reason });
    }
    respond(
        state,
        peer,
        msg,
        None,
        Some(answer.id.clone()),
        ReplyId::Derived,
    )
    .await
    .map_err(internal)?;
    // The D-prognosis the answer refers to, sent once per congestion point and day.
    let prognosis_message_id = match (sent, &answer.d_prognosis_id) {
        (Some(s), _) => s.message_id,
        (None, Some(prognosis_id)) => {
            send_prognosis(state, peer, msg, &owner, prognosis_id, header)
                .await
                .map_err(|e| Rejection::of(&e))?
        }
        (None, None) => {
            return Err(Rejection::new(
                RejectionReason::InvalidMessage,
                "an accepted answer names no D-prognosis",
            ));
        }
    };
    let Some(offer) = answer.offer else {
        // Accepted, and nothing to offer: no FlexOffer; the reason is stored with the request.
        tracing::info!(
            flex_request = %answer.id,
            reason = answer.no_offer_reason.as_deref().unwrap_or(""),
            "FlexRequest accepted without an offer"
        );
        return Ok(Some(answer.id));
    };
    let meta = reply_meta(state, peer.0, msg, "FlexOffer", ReplyId::Derived, None);
    let element = m::flex_offer(
        &meta,
        header,
        offer.expiration_date_time,
        &msg.meta.message_id,
        Some(&prognosis_message_id),
        &offer.currency,
        &offer_options(&offer),
    );
    let links = Links {
        reference: Some(msg.meta.message_id.clone()),
        record: Some(offer.id.clone()),
        header: Some(header.clone()),
    };
    send(state, peer.0, peer.1, &meta, element, links)
        .await
        .map_err(internal)?;
    // The received FlexRequest's record is the stored request (its answer names the offer).
    Ok(Some(answer.id))
}

/// The account whose buildings sit on the request's congestion point (the account of the first
/// building registered there; its buildings on that point answer together), and the D-prognosis
/// already sent to this DSO for the same congestion point and day (the offer then refers to it).
async fn route(
    state: &AppState,
    dso: &str,
    header: &m::FlexHeader,
) -> Result<(Owner, Option<UftpMessage>), Rejection> {
    let internal = |e: sqlx::Error| Rejection::of(&ServiceError::from(e));
    let bound = state
        .services
        .db
        .participant(dso, Role::Dso.as_str())
        .await
        .map_err(internal)?
        .is_some_and(|p| p.congestion_points.contains(&header.congestion_point));
    if !bound {
        return Err(Rejection::new(
            RejectionReason::InvalidCongestionPoint,
            format!(
                "{dso} is not bound to {} (the installation operator binds a DSO to its \
                 congestion points: PUT /v1/participants/DSO/{dso} with `congestion_points`)",
                header.congestion_point
            ),
        ));
    }
    let Some((owner, _)) = state
        .services
        .db
        .building_on_congestion_point(&header.congestion_point)
        .await
        .map_err(internal)?
    else {
        return Err(Rejection::new(
            RejectionReason::InvalidCongestionPoint,
            format!(
                "no building is registered on {} (FlexRequest@CongestionPoint)",
                header.congestion_point
            ),
        ));
    };
    let period = header.period.to_string();
    let sent = state
        .services
        .db
        .prognosis_sent(dso, &header.congestion_point, &period, &header.isp_duration)
        .await
        .map_err(internal)?;
    Ok((owner, sent))
}

/// The service's FlexRequest of a DSO's message, for the congestion point's buildings.
fn flex_request_of(
    sender: &str,
    msg: &Message,
    request: &m::FlexRequest,
    d_prognosis_id: Option<String>,
) -> FlexRequest {
    let header = &request.header;
    FlexRequest {
        message_id: msg.meta.message_id.clone(),
        conversation_id: msg.meta.conversation_id.clone(),
        sender_domain: Some(sender.to_owned()),
        period: header.period,
        isp_duration: header.isp_duration.clone(),
        time_zone: header.time_zone.clone(),
        congestion_point: header.congestion_point.clone(),
        revision: request.revision,
        expiration_date_time: request.expiration,
        isps: request
            .isps
            .iter()
            .map(|i| FlexRequestIsp {
                disposition: match i.disposition {
                    m::Disposition::Requested => Disposition::Requested,
                    m::Disposition::Available => Disposition::Available,
                },
                min_power: i.min_power,
                max_power: i.max_power,
                start: i.start,
                duration: i.duration,
            })
            .collect(),
        building_id: None,
        d_prognosis_id,
        policies: None,
    }
}

/// An offer's options as FlexOffer elements (ISPs of equal power merged into runs).
fn offer_options(offer: &FlexOffer) -> Vec<m::OfferOption> {
    offer
        .options
        .iter()
        .map(|o| m::OfferOption {
            option_reference: o.option_reference.clone(),
            price: o.price,
            min_activation_factor: o.min_activation_factor,
            isps: m::runs(
                &o.isps
                    .iter()
                    .map(|i| (i.start, i.power))
                    .collect::<Vec<_>>(),
            ),
        })
        .collect()
}

/// Sends the D-prognosis an offer refers to (revision 1, a new conversation).
async fn send_prognosis(
    state: &AppState,
    peer: (&str, Role),
    request: &Message,
    owner: &Owner,
    prognosis_id: &str,
    header: &m::FlexHeader,
) -> Result<String, ServiceError> {
    let prognosis = state.services.prognosis(owner, prognosis_id, None).await?;
    let isps = m::runs(
        &prognosis
            .isps
            .iter()
            .map(|i| (i.start, i.power))
            .collect::<Vec<_>>(),
    );
    // A D-prognosis opens its own conversation; its MessageID still derives from the FlexRequest
    // that made it go out, so a FlexRequest processed again does not send a second one.
    let conversation = m::derived_message_id(
        &agent(state).settings.domain,
        peer.0,
        &request.meta.message_id,
        "DPrognosis conversation",
    );
    let meta = reply_meta(
        state,
        peer.0,
        request,
        "DPrognosis",
        ReplyId::Derived,
        Some(&conversation),
    );
    let element = m::d_prognosis(&meta, header, 1, &isps);
    let links = Links {
        reference: None,
        record: Some(prognosis.id.clone()),
        header: Some(header.clone()),
    };
    Ok(send(state, peer.0, peer.1, &meta, element, links).await?)
}

/// Power per ISP number of a list of ISP elements.
fn per_isp(isps: &[m::PowerIsp]) -> Vec<(i64, i64)> {
    let mut out: Vec<(i64, i64)> = isps
        .iter()
        .flat_map(|i| (i.start..i.start + i.duration).map(move |n| (n, i.power)))
        .collect();
    out.sort_unstable();
    out
}

async fn on_flex_order(
    state: &AppState,
    peer: (&str, Role),
    msg: &Message,
    order: &m::FlexOrder,
) -> Processed {
    let internal = |e: sqlx::Error| Rejection::of(&ServiceError::from(e));
    let Some(offer_message_id) = &order.flex_offer_message_id else {
        return Err(Rejection::new(
            RejectionReason::UnknownReference,
            "FlexOrder@FlexOfferMessageID is required: heatflex takes no unsolicited orders",
        ));
    };
    let sent = state
        .services
        .db
        .sent_message(peer.0, offer_message_id)
        .await
        .map_err(internal)?
        .filter(|s: &UftpMessage| s.message_type == "FlexOffer");
    let Some(offer_id) = sent.and_then(|s| s.record_id) else {
        return Err(Rejection::new(
            RejectionReason::UnknownReference,
            format!("no FlexOffer {offer_message_id} was sent to {}", peer.0),
        ));
    };
    // The offer belongs to the owner of the building on the order's congestion point.
    let owner = state
        .services
        .db
        .building_on_congestion_point(&order.header.congestion_point)
        .await
        .map_err(internal)?
        .map(|(owner, _)| owner);
    let offer = match owner.as_ref() {
        Some(owner) => state
            .services
            .db
            .offer(owner, &offer_id)
            .await
            .map_err(internal)?,
        None => None,
    };
    let (offer, owner) = match (offer, owner) {
        (Some(offer), Some(owner)) => (offer, owner),
        _ => {
            return Err(Rejection::new(
                RejectionReason::UnknownReference,
                "the offer is not stored",
            ));
        }
    };
    let option = ordered_option(&offer, order, offer_message_id)?;
    let factor = order.activation_factor;
    let placed = state
        .services
        .place_order(
            &owner,
            NewOrder {
                flex_offer_id: offer.id.clone(),
                option_reference: option.option_reference.clone(),
                order_reference: order.order_reference.clone(),
                activation_factor: Some(factor),
            },
        )
        .await
        .map_err(|e| Rejection::of(&e))?
        .order();
    respond(
        state,
        peer,
        msg,
        None,
        Some(placed.id.clone()),
        ReplyId::Derived,
    )
    .await
    .map_err(internal)?;
    Ok(Some(placed.id))
}

/// The option of `offer` a DSO's FlexOrder orders, after checking that the order matches the
/// offer (congestion point, period, currency, ISPs and price of the option at its factor).
// One check after another, each with its own rejection text: splitting them would only scatter
// the list the spec gives.
fn ordered_option<'a>(
    offer: &'a FlexOffer,
    order: &m::FlexOrder,
    offer_message_id: &str,
) -> Result<&'a OfferOption, Rejection> {
    let h = &order.header;
    if h.congestion_point != offer.congestion_point {
        return Err(Rejection::new(
            RejectionReason::InvalidCongestionPoint,
            format!(
                "FlexOrder@CongestionPoint {} differs from the offer's {}",
                h.congestion_point, offer.congestion_point
            ),
        ));
    }
    if h.period != offer.period
        || h.isp_duration != offer.isp_duration
        || h.time_zone != offer.time_zone
    {
        return Err(Rejection::new(
            RejectionReason::ReferencePeriodMismatch,
            format!(
                "FlexOrder Period/ISP-Duration/TimeZone {} {} {} differ from the offer's {} {} {}",
                h.period,
                h.isp_duration,
                h.time_zone,
                offer.period,
                offer.isp_duration,
                offer.time_zone
            ),
        ));
    }
    if order.currency != offer.currency {
        return Err(Rejection::new(
            RejectionReason::InvalidMessage,
            format!(
                "FlexOrder@Currency {} differs from the offer's {}",
                order.currency, offer.currency
            ),
        ));
    }
    let option = match &order.option_reference {
        Some(r) => offer.options.iter().find(|o| &o.option_reference == r),
        None if offer.options.len() == 1 => offer.options.first(),
        None => None,
    };
    let Some(option) = option else {
        return Err(Rejection::new(
            RejectionReason::UnknownReference,
            format!(
                "FlexOrder@OptionReference {:?} names no option of offer {offer_message_id}",
                order.option_reference
            ),
        ));
    };
    let factor = order.activation_factor;
    // Bounded before they are expanded one by one (a Duration may be any integer).
    crate::service::check_isp_runs(
        h.period,
        &h.isp_duration,
        &h.time_zone,
        order.isps.iter().map(|i| (i.start, i.duration)),
    )
    .map_err(|e| Rejection::of(&e))?;
    // The same rule as the order the service will store: the option scaled by the factor.
    let expected: Vec<(i64, i64)> = option
        .isps_for(factor)
        .iter()
        .map(|i| (i.start, i.power))
        .collect();
    if per_isp(&order.isps) != expected {
        return Err(Rejection::new(
            RejectionReason::InvalidMessage,
            format!(
                "FlexOrder ISPs differ from option {} scaled by ActivationFactor {factor}",
                option.option_reference
            ),
        ));
    }
    let price = option.price_for(factor);
    if (order.price - price).abs() > 0.000_05 {
        return Err(Rejection::new(
            RejectionReason::InvalidMessage,
            format!(
                "FlexOrder@Price {} differs from the option's {} for ActivationFactor {factor}",
                m::price_text(order.price),
                m::price_text(price)
            ),
        ));
    }
    Ok(option)
}

/// How long a received message, and a peer's outbox, are held by the process working on them
/// without renewing (it renews at a third of this while it works), so that only a dead process's
/// work is taken over, at most this long after it died.
pub const DEFAULT_LEASE: Duration = Duration::from_secs(30);

/// Takes over, while the server runs, the received messages of processes that died before they
/// finished them (a restart of this one, or another replica on the database).
pub async fn run_inbound_takeover(state: AppState) {
    loop {
        match take_over_inbound(&state).await {
            Ok(0) => {}
            Ok(n) => tracing::info!(
                taken_over = n,
                "UFTP messages whose receiver stopped before processing them are processed here"
            ),
            Err(sqlx::Error::PoolClosed) => return,
            Err(e) => tracing::error!(error = %e, "taking over received UFTP messages"),
        }
        let clock = state.services.settings.clock;
        tokio::time::sleep(clock.real_span(agent(&state).settings.lease / 6)).await;
    }
}

/// The longest the outbox sleeps (system time) without looking for new messages.
const OUTBOX_IDLE: Duration = Duration::from_secs(30);

/// Delivers queued messages until the store closes: the oldest pending message of each peer
/// this worker holds, peers in parallel. Due times and the lease are on the service's clock.
pub async fn run_outbox(state: AppState) {
    let agent_ref = agent(&state);
    let clock = state.services.settings.clock;
    // The settings' lease, which startup has put on the clock (`Clock::lease_span`). A live
    // worker renews it at a third of that while it waits or delivers, so it never loses a peer.
    let lease = Lease::for_this_process("outbox", agent_ref.settings.lease);
    let renew_every = clock.real_span(lease.duration / 3);
    loop {
        let heads = match state.services.db.claim_outbox(&lease).await {
            Ok(h) => h,
            Err(sqlx::Error::PoolClosed) => return,
            Err(e) => {
                tracing::error!(error = %e, "outbox");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        let now = clock.now();
        let mut next_due: Option<DateTime<Utc>> = None;
        let mut deliveries = tokio::task::JoinSet::new();
        for head in heads {
            let due = head
                .next_attempt_at
                .as_deref()
                .and_then(|t| DateTime::parse_from_rfc3339(t).ok())
                .map(|t| t.with_timezone(&Utc))
                .unwrap_or(now);
            if due <= now {
                deliveries.spawn(deliver(state.clone(), head));
            } else {
                next_due = Some(next_due.map_or(due, |d| d.min(due)));
            }
        }
        if !deliveries.is_empty() {
            // A peer slower than the lease (a fast clock's lease is a few seconds of system time)
            // keeps its holder: the claim renews this worker's leases.
            let mut renewal = tokio::time::interval(renew_every);
            renewal.tick().await;
            loop {
                tokio::select! {
                    done = deliveries.join_next() => if done.is_none() { break },
                    _ = renewal.tick() => {
                        if let Err(e) = state.services.db.claim_outbox(&lease).await {
                            tracing::warn!(error = %e, "renewing the outbox's lease");
                        }
                    }
                }
            }
            continue;
        }
        let wait = next_due
            .map(|d| clock.real_duration(d - now))
            .unwrap_or(OUTBOX_IDLE)
            .min(OUTBOX_IDLE)
            .min(renew_every);
        tokio::select! {
            _ = agent_ref.wake.notified() => {}
            _ = tokio::time::sleep(wait) => {}
        }
    }
}

/// Whether a failed POST is worth retrying (the spec: 5xx, timeouts and 404 are temporary).
fn temporary(status: reqwest::StatusCode) -> bool {
    status.is_server_error()
        || status == reqwest::StatusCode::NOT_FOUND
        || status == reqwest::StatusCode::TOO_MANY_REQUESTS
}

/// The bytes of a refusal's body that are kept for the log: at most this many are read.
const ERROR_BODY_BYTES: usize = 1024;

/// The start of an error response's body, as text: reads at most [`ERROR_BODY_BYTES`] of it, so
/// a peer answering with an endless body cannot hold the outbox or its memory.
async fn error_body_start(mut response: reqwest::Response) -> String {
    let mut kept = Vec::new();
    while kept.len() < ERROR_BODY_BYTES {
        match response.chunk().await {
            Ok(Some(chunk)) => {
                let room = ERROR_BODY_BYTES - kept.len();
                kept.extend_from_slice(&chunk[..chunk.len().min(room)]);
            }
            Ok(None) | Err(_) => break,
        }
    }
    String::from_utf8_lossy(&kept).into_owned()
}

async fn deliver(state: AppState, message: UftpMessage) {
    let agent = agent(&state);
    let settings = &agent.settings;
    let outcome: Result<(), (String, bool)> = async {
        let participant = state
            .services
            .db
            .participant(&message.peer_domain, &message.peer_role)
            .await
            .map_err(|e| (format!("store: {e}"), true))?
            .ok_or_else(|| {
                (
                    format!(
                        "{} ({}) is not a registered participant",
                        message.peer_domain, message.peer_role
                    ),
                    true,
                )
            })?;
        let body = settings.signing_key.seal(message.xml.as_bytes());
        let envelope = m::envelope_xml(&settings.domain, Role::Agr, &body);
        let response = agent
            .http
            .post(&participant.endpoint)
            .header(reqwest::header::CONTENT_TYPE, "text/xml; charset=utf-8")
            .body(envelope)
            .send()
            .await
            .map_err(|e| (format!("POST {}: {e}", participant.endpoint), true))?;
        let status = response.status();
        if status == reqwest::StatusCode::OK {
            return Ok(());
        }
        let text = error_body_start(response).await;
        Err((
            format!("HTTP {status}: {}", text.escape_debug()),
            temporary(status),
        ))
    }
    .await;
    let stored = match outcome {
        Ok(()) => {
            crate::telemetry::uftp_delivery("delivered");
            state.services.db.delivered(message.seq).await
        }
        Err((error, retry)) => {
            // Retries run on the service's clock: the time it read when the message was queued
            // (stored in system time) and now.
            let clock = state.services.settings.clock;
            let queued = DateTime::parse_from_rfc3339(&message.created_at)
                .map(|t| clock.at(t.with_timezone(&Utc)))
                .unwrap_or_else(|_| clock.now());
            let next = retry
                .then(|| {
                    settings
                        .retry
                        .next_attempt(message.attempts, queued, clock.now())
                })
                .flatten()
                .map(timestamp);
            tracing::warn!(seq = message.seq, %error, retry = next.is_some(), "UFTP delivery failed");
            crate::telemetry::uftp_delivery(if next.is_some() { "retry" } else { "failed" });
            state
                .services
                .db
                .delivery_failed(message.seq, &error, next.as_deref())
                .await
        }
    };
    if let Err(e) = stored {
        tracing::error!(error = %e, "cannot record a delivery");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retries_back_off_exponentially_up_to_the_cap_then_give_up() {
        let policy = RetryPolicy::default();
        let queued = Utc::now();
        let delays: Vec<i64> = (0..11)
            .map(|n| (policy.next_attempt(n, queued, queued).unwrap() - queued).num_seconds())
            .collect();
        assert_eq!(delays, [1, 2, 4, 8, 16, 32, 64, 128, 256, 300, 300]);
        let late = queued + chrono::Duration::seconds(3500);
        assert_eq!(policy.next_attempt(20, queued, late), None, "past one hour");
        assert!(policy.next_attempt(0, queued, late).is_some());
    }

    #[test]
    fn the_rate_limit_admits_a_burst_then_refuses() {
        let key = PrivateKey::generate();
        let agent = Agent::new(UftpSettings {
            domain: "agr.heatflex.test".into(),
            signing_key: key,
            retry: RetryPolicy::default(),
            rate_limit: RateLimit {
                per_second: 0.001,
                burst: 3.0,
            },
            timestamp_window: DEFAULT_TIMESTAMP_WINDOW,
            lease: DEFAULT_LEASE,
        })
        .unwrap();
        let admitted: Vec<bool> = (0..4)
            .map(|_| agent.admit("dso.heatflex.test").is_ok())
            .collect();
        assert_eq!(admitted, [true, true, true, false]);
        assert!(
            agent.admit("other.heatflex.test").is_ok(),
            "buckets are per sender"
        );
    }
}
