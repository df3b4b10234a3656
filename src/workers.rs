//! Background workers of a running server: the season-evaluation worker (woken by the
//! database's work notices), the D-prognosis accuracy gauges, the UFTP outbox, the Metering scan,
//! the day-ahead run and the take-over of UFTP messages a stopped process received but did not
//! finish. All take their work from the store under a lease (Metering: under a unique revision),
//! so several processes on one database share it and a dead one's work is taken over.

use std::time::Duration;

use crate::domain::jobs::Lease;
use crate::service::Services;
use crate::uftp::{UftpState, agent, day_ahead, metering};

/// Running workers; stopped when the server stops.
pub struct Workers {
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

/// Starts the evaluation workers, and the UFTP workers when heatflex speaks UFTP.
pub fn start(services: Services, uftp: UftpState) -> Workers {
    // Each worker holds its own lease, so the jobs it runs are told apart in the database.
    let mut tasks: Vec<_> = (0..services.settings.jobs.workers.max(1))
        .map(|_| tokio::spawn(run_evaluations(services.clone())))
        .collect();
    tasks.push(tokio::spawn(pass_on_work_notices(services.clone())));
    tasks.push(tokio::spawn(run_accuracy_gauges(services.clone())));
    if uftp.agent.is_some() {
        // Received messages of a stopped process (this one before a restart, or another
        // replica) are taken over once their lease expires; the outbox is claimed per peer.
        tasks.push(tokio::spawn(agent::run_inbound_takeover(uftp.clone())));
        tasks.push(tokio::spawn(metering::run_metering(uftp.clone())));
        if let Some(at) = services.settings.day_ahead_at {
            tasks.push(tokio::spawn(day_ahead::run_day_ahead(uftp.clone(), at)));
        }
        tasks.push(tokio::spawn(agent::run_outbox(uftp)));
    }
    Workers { tasks }
}

impl Workers {
    pub fn stop(self) {
        for task in self.tasks {
            task.abort();
        }
    }
}

/// Runs evaluation jobs one at a time, as they are queued or their leases expire, and shards of
/// running portfolio jobs when no job waits (a server runs `JobSettings::workers` of these).
async fn run_evaluations(services: Services) {
    let settings = services.settings.jobs;
    let lease = Lease::for_this_process("evaluations", settings.lease);
    loop {
        match services.run_next_evaluation(&lease).await {
            Ok(true) => continue,
            Ok(false) => {}
            Err(e) => tracing::error!(error = %e, "evaluation worker"),
        }
        // No job to take: a shard of a portfolio another worker (of any replica) split.
        match services.run_next_shard(&lease).await {
            Ok(true) => continue,
            Ok(false) => {}
            Err(e) => tracing::error!(error = %e, "evaluation worker (shard)"),
        }
        tokio::select! {
            _ = services.evaluation_wake.notified() => {}
            _ = tokio::time::sleep(settings.poll.max(Duration::from_millis(10))) => {}
        }
    }
}

/// How long after a lost connection the work notices are listened for again.
const NOTICES_RETRY: Duration = Duration::from_secs(5);

/// Wakes this process's evaluation workers and portfolio holders on the database's work notices,
/// which every replica on a PostgreSQL database sends (a job queued, a portfolio split, a shard
/// ended): another replica's idle worker takes a new portfolio's shards at once, not at its next
/// poll. On SQLite there is one process, which wakes its own workers.
async fn pass_on_work_notices(services: Services) {
    let wake = |notice| services.wake_for(notice);
    loop {
        match services.db.watch_work(&wake).await {
            Ok(()) => return,
            Err(e) => {
                tracing::warn!(error = %e, "work notices lost; the workers poll meanwhile");
                tokio::time::sleep(NOTICES_RETRY).await;
            }
        }
    }
}

/// The longest (of the service's clock) between two updates of the D-prognosis accuracy gauges
/// without a change of the history.
const ACCURACY_EVERY: Duration = Duration::from_secs(3600);

/// How long after a history change the accuracy gauges are computed again: a fleet's burst of
/// uploads costs one pass over every building, not one per upload.
const ACCURACY_SETTLE: Duration = Duration::from_secs(30);

/// Keeps the `/metrics` D-prognosis accuracy distributions up to date: at start, within
/// [`ACCURACY_SETTLE`] after the history changes, and hourly.
async fn run_accuracy_gauges(services: Services) {
    let mut changed = services.history_changed.subscribe();
    let every = services
        .settings
        .clock
        .real_span(ACCURACY_EVERY)
        .max(Duration::from_secs(1));
    loop {
        match services.accuracy_spread().await {
            Ok(spread) => crate::telemetry::prognosis_accuracy(spread.buildings, &spread.quantiles),
            Err(e) => tracing::warn!(error = %e, "D-prognosis accuracy gauges"),
        }
        tokio::select! {
            Ok(()) = changed.changed() => tokio::time::sleep(ACCURACY_SETTLE).await,
            _ = tokio::time::sleep(every) => {}
        }
    }
}
