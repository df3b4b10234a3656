//! Sends the Metering messages a DSO's programme asks for (`service::metering` says which are
//! due): each revision is recorded and queued in one transaction, under a MessageID derived from
//! the metering point, day and revision, so replicas scanning at once send it once. The scan runs
//! when meter intervals or a contract change (after [`METERING_SETTLE`]), and every
//! [`METERING_SCAN_EVERY`] of the service's clock (for gateway samples, and for days that end).

use super::UftpState as AppState;
use super::messages::{self as m, Role};
use crate::domain::metering::MeteringSent;
use crate::domain::uftp_log::NewUftpMessage;
use crate::service::metering::MeteringDue;

/// The longest (of the service's clock) between two scans without a change that wakes one.
pub const METERING_SCAN_EVERY: chrono::Duration = chrono::Duration::minutes(10);

/// How long a scan waits after a change woke it (system time), so that a burst of uploads costs
/// one scan.
const METERING_SETTLE: std::time::Duration = std::time::Duration::from_millis(500);

/// Records and queues one Metering revision; `false` when it was recorded already.
async fn send_metering(
    state: &AppState,
    ours: &str,
    due: &MeteringDue,
) -> Result<bool, sqlx::Error> {
    let cause = format!("{}/{}/{}", due.ean, due.period, due.revision);
    let mut meta = m::new_meta(
        ours,
        &due.dso_domain,
        Some(&m::derived_message_id(
            ours,
            &due.dso_domain,
            &cause,
            "Metering conversation",
        )),
    );
    meta.message_id = m::derived_message_id(ours, &due.dso_domain, &cause, "Metering");
    let element = m::metering(
        &meta,
        &due.ean.uftp_ean(),
        due.period,
        (&due.time_zone, &due.isp_duration),
        due.revision,
        &due.values,
    );
    let message = NewUftpMessage {
        peer_domain: due.dso_domain.clone(),
        peer_role: Role::Dso.as_str().to_owned(),
        message_type: "Metering".to_owned(),
        message_id: meta.message_id.clone(),
        conversation_id: meta.conversation_id.clone(),
        reference_message_id: None,
        record_id: Some(due.building_id.clone()),
        congestion_point: Some(due.congestion_point.clone()),
        period: Some(due.period.to_string()),
        isp_duration: Some(due.isp_duration.clone()),
        xml: element.to_document(),
    };
    let sent = MeteringSent {
        dso_domain: due.dso_domain.clone(),
        building_id: due.building_id.clone(),
        ean: due.ean.to_string(),
        period: due.period.to_string(),
        revision: due.revision,
        digest: due.values.digest(),
        message_id: meta.message_id.clone(),
        created_at: super::agent::timestamp(state.services.settings.clock.now()),
        result: None,
        rejection_reason: None,
    };
    let recorded = state
        .services
        .db
        .record_metering(&due.owner, &sent, &message)
        .await?;
    if recorded {
        crate::telemetry::uftp_message("out", "Metering");
    }
    Ok(recorded)
}

/// Scans for due Metering revisions and sends them until the store closes.
pub async fn run_metering(state: AppState) {
    let Some(agent) = state.agent.clone() else {
        return;
    };
    let clock = state.services.settings.clock;
    let every = clock
        .real_span(METERING_SCAN_EVERY.to_std().unwrap_or_default())
        .max(std::time::Duration::from_secs(1));
    let mut changed = state.services.history_changed.subscribe();
    loop {
        match state.services.metering_due().await {
            Ok(due) => {
                let mut queued = 0;
                for d in &due {
                    match send_metering(&state, &agent.settings.domain, d).await {
                        Ok(true) => queued += 1,
                        Ok(false) => {}
                        Err(sqlx::Error::PoolClosed) => return,
                        Err(e) => {
                            tracing::error!(error = %e, ean = %d.ean, period = %d.period, "queueing a Metering message")
                        }
                    }
                }
                if queued > 0 {
                    tracing::info!(queued, "Metering messages queued");
                    agent.wake.notify_one();
                }
            }
            Err(e) => tracing::error!(error = %e, "finding the Metering messages due"),
        }
        tokio::select! {
            Ok(()) = changed.changed() => tokio::time::sleep(METERING_SETTLE).await,
            _ = tokio::time::sleep(every) => {}
        }
    }
}
