//! Sends the day-ahead D-Prognoses. Every [`DAY_AHEAD_SCAN_EVERY`] of the service's clock, and
//! when a participant changed, each replica queues the congestion points that are due (`Services::day_ahead_due`; a point already
//! queued by another replica is not queued again), then claims due points one at a time under a
//! lease, makes the point's D-prognoses and queues its summed D-Prognosis for the DSO. The
//! message's MessageID derives from the DSO, point, day and ISP length, so a point made again
//! after its replica died is queued once, and its D-Prognosis reaches the DSO once.

use std::time::Duration;

use chrono::NaiveTime;

use super::UftpState as AppState;
use super::agent::{Links, agent, send};
use super::messages::{self as m, Role};
use crate::domain::day_ahead::{DayAheadDue, DayAheadOutcome, DayAheadShard};
use crate::domain::jobs::Lease;
use crate::service::{DayAheadMade, ServiceError};

/// The longest (of the service's clock) between two looks for points that became due (or a
/// lease, if shorter).
pub const DAY_AHEAD_SCAN_EVERY: chrono::Duration = chrono::Duration::minutes(1);

/// Claims of one point before it is failed: a point whose replica died this often while making
/// it (a point too large for a replica's memory, say) stops taking replicas down, and one the
/// store failed this often is given up for the day.
const MAX_ATTEMPTS: i64 = 3;

/// The MessageID (and conversation) of a point's day-ahead D-Prognosis.
fn message_ids(ours: &str, due: &DayAheadDue) -> (String, String) {
    let cause = format!(
        "day-ahead/{}/{}/{}",
        due.key.congestion_point, due.key.period, due.isp_duration
    );
    let dso = &due.key.dso_domain;
    (
        m::derived_message_id(ours, dso, &cause, "DPrognosis"),
        m::derived_message_id(ours, dso, &cause, "DPrognosis conversation"),
    )
}

/// Makes a claimed point's D-prognoses and queues its D-Prognosis. `Err` is a passing failure
/// (of the store, say): the point is left to be taken again when its lease runs out.
async fn make_and_send(state: &AppState, due: &DayAheadDue) -> Result<DayAheadOutcome, String> {
    let ours = agent(state).settings.domain.clone();
    let (message_id, conversation) = message_ids(&ours, due);
    let period = due.key.period.to_string();
    let sent = state
        .services
        .db
        .prognosis_sent(
            &due.key.dso_domain,
            &due.key.congestion_point,
            &period,
            &due.isp_duration,
        )
        .await;
    match sent.map_err(|e| format!("reading the message log: {e}"))? {
        // Queued by this point's earlier holder, which died before it recorded so.
        Some(m) if m.message_id == message_id => {
            return Ok(DayAheadOutcome::Sent {
                prognosis_id: m.record_id.unwrap_or_default(),
                message_id,
            });
        }
        Some(m) => {
            return Ok(DayAheadOutcome::Skipped(format!(
                "a D-Prognosis for {period} went to {} already (message {}, with a FlexOffer)",
                due.key.dso_domain, m.message_id
            )));
        }
        None => {}
    }
    let sum = match state.services.day_ahead_prognoses(due).await {
        Ok(DayAheadMade::Made(sum)) => *sum,
        Ok(DayAheadMade::Nothing(why)) => return Ok(DayAheadOutcome::Skipped(why)),
        Err(e @ (ServiceError::Internal(_) | ServiceError::Busy { .. })) => {
            return Err(e.to_string());
        }
        Err(e) => return Ok(DayAheadOutcome::Failed(e.to_string())),
    };
    let header = m::FlexHeader {
        isp_duration: due.isp_duration.clone(),
        time_zone: due.time_zone.clone(),
        period: due.key.period,
        congestion_point: due.key.congestion_point.clone(),
    };
    let mut meta = m::new_meta(&ours, &due.key.dso_domain, Some(&conversation));
    meta.message_id = message_id;
    let isps = m::runs(
        &sum.isps
            .iter()
            .map(|i| (i.start, i.power))
            .collect::<Vec<_>>(),
    );
    let element = m::d_prognosis(&meta, &header, 1, &isps);
    let links = Links {
        reference: None,
        record: Some(sum.id.clone()),
        header: Some(header),
    };
    let message_id = send(state, &due.key.dso_domain, Role::Dso, &meta, element, links)
        .await
        .map_err(|e| format!("queueing the D-Prognosis: {e}"))?;
    Ok(DayAheadOutcome::Sent {
        prognosis_id: sum.id,
        message_id,
    })
}

/// Works on one claimed shard, its lease renewed meanwhile, and records how it ended.
async fn work(state: &AppState, lease: &Lease, shard: DayAheadShard) {
    let key = shard.due.key.clone();
    let heartbeat = {
        let (db, key, lease) = (state.services.db.clone(), key.clone(), lease.clone());
        let beat = state.services.settings.clock.real_span(lease.duration / 3);
        crate::service::keep_renewing(beat, "a day-ahead point", move || {
            let (db, key, lease) = (db.clone(), key.clone(), lease.clone());
            async move { db.renew_day_ahead(&key, &lease).await }
        })
    };
    let made = make_and_send(state, &shard.due).await;
    heartbeat.abort();
    let outcome = match made {
        Ok(outcome) => outcome,
        Err(why) => {
            tracing::warn!(
                congestion_point = %key.congestion_point, period = %key.period, reason = %why,
                "a day-ahead point is left to be taken again when its lease runs out"
            );
            return;
        }
    };
    let status = outcome.status().as_str();
    match state
        .services
        .db
        .finish_day_ahead(&key, lease, &outcome)
        .await
    {
        Ok(true) => {
            crate::telemetry::day_ahead_point(status);
            match &outcome {
                DayAheadOutcome::Failed(why) => tracing::error!(
                    dso = %key.dso_domain, congestion_point = %key.congestion_point,
                    period = %key.period, reason = %why, "day-ahead D-Prognosis failed"
                ),
                _ => tracing::info!(
                    dso = %key.dso_domain, congestion_point = %key.congestion_point,
                    period = %key.period, status, "day-ahead point done"
                ),
            }
        }
        Ok(false) => tracing::warn!(
            congestion_point = %key.congestion_point, period = %key.period,
            "the day-ahead point's lease was lost before it ended: the new holder's outcome stands"
        ),
        Err(e) => tracing::error!(error = %e, "recording a day-ahead point"),
    }
}

/// Queues the points that are due and works them off, until the store closes.
pub async fn run_day_ahead(state: AppState, at: NaiveTime) {
    let Some(agent_ref) = state.agent.clone() else {
        return;
    };
    let clock = state.services.settings.clock;
    let lease = Lease::for_this_process("day-ahead", agent_ref.settings.lease);
    // A point whose holder died is taken over within a lease of its lease running out.
    let every = clock
        .real_span(
            DAY_AHEAD_SCAN_EVERY
                .to_std()
                .unwrap_or_default()
                .min(lease.duration),
        )
        .max(Duration::from_millis(100));
    loop {
        match state.services.day_ahead_due(at).await {
            Ok(due) => match state.services.db.queue_day_ahead(&due).await {
                Ok(0) => {}
                Ok(queued) => tracing::info!(queued, "day-ahead points queued"),
                Err(sqlx::Error::PoolClosed) => return,
                Err(e) => tracing::error!(error = %e, "queueing day-ahead points"),
            },
            Err(e) => tracing::error!(error = %e, "finding the day-ahead points due"),
        }
        loop {
            match state
                .services
                .db
                .claim_day_ahead(&lease, MAX_ATTEMPTS)
                .await
            {
                Ok(Some(shard)) => work(&state, &lease, shard).await,
                Ok(None) => break,
                Err(sqlx::Error::PoolClosed) => return,
                Err(e) => {
                    tracing::error!(error = %e, "claiming a day-ahead point");
                    break;
                }
            }
        }
        tokio::select! {
            _ = state.services.participants_changed.notified() => {}
            _ = tokio::time::sleep(every) => {}
        }
    }
}
