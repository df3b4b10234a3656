//! Portfolio evaluations spread over workers and replicas. The worker that claims a portfolio
//! job splits it into shards of [`JobSettings::portfolio_shard_buildings`] consecutive buildings
//! (`evaluation_shards`), then works them off itself; every other worker of every replica on the
//! database that finds no job to claim takes a shard of a running portfolio instead. Each shard
//! is held under a lease renewed while it runs, so a shard whose replica died is taken over when
//! its lease runs out. A shard's rows are its buildings' rows of the whole job (a building's
//! season does not depend on the others'), so the holder's merge, in shard order, gives the rows
//! of the job run in one piece.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use super::evaluations::JobSettings;
use super::{ServiceError, ServiceResult, Services, keep_renewing};
use crate::domain::jobs::{EvaluationOutput, EvaluationShard, Lease, WorkNotice};
use crate::portfolio::{self, PortfolioJobSpec, PortfolioProgress, PortfolioRow};

/// Consecutive runs of `buildings` of at most `per_shard` each: `(first, count)`.
pub fn shard_ranges(buildings: usize, per_shard: usize) -> Vec<(usize, usize)> {
    let per_shard = per_shard.max(1);
    (0..buildings)
        .step_by(per_shard)
        .map(|first| (first, per_shard.min(buildings - first)))
        .collect()
}

impl Services {
    /// An idle evaluation worker's step: runs one shard of a running portfolio job, if any.
    /// `Ok(false)` when there was none.
    pub async fn run_next_shard(&self, lease: &Lease) -> ServiceResult<bool> {
        let max_attempts = self.settings.jobs.max_attempts;
        let Some(shard) = self
            .db
            .claim_evaluation_shard(lease, None, max_attempts)
            .await?
        else {
            return Ok(false);
        };
        self.run_shard(shard, lease, Arc::default()).await?;
        Ok(true)
    }

    /// Runs a claimed shard, its lease renewed meanwhile, and stores its rows (or its error).
    /// A shard whose lease is lost on the way (its job cancelled, or the lease run out and taken
    /// over) stops at its next control step and stores nothing.
    async fn run_shard(
        &self,
        shard: EvaluationShard,
        lease: &Lease,
        progress: Arc<PortfolioProgress>,
    ) -> ServiceResult<()> {
        let id = shard.evaluation_id.clone();
        tracing::info!(evaluation = %id, shard = shard.shard, attempt = shard.attempts, "evaluation shard started");
        let spec = match shard.spec.read::<PortfolioJobSpec>() {
            Ok(spec) => spec,
            Err(e) => {
                return Err(ServiceError::internal(format!(
                    "a shard of a job that is no portfolio: {e}"
                )));
            }
        };
        let end = (shard.first + shard.count).min(spec.buildings.len());
        let part = PortfolioJobSpec {
            buildings: spec.buildings[shard.first.min(end)..end].to_vec(),
            ..spec
        };
        let heartbeat = {
            let (db, lease, progress) = (self.db.clone(), lease.clone(), Arc::clone(&progress));
            let (id, n) = (id.clone(), shard.shard);
            keep_renewing(
                self.settings.jobs.heartbeat(&self.settings.clock),
                "an evaluation shard",
                move || {
                    let (db, lease, progress, id) =
                        (db.clone(), lease.clone(), Arc::clone(&progress), id.clone());
                    async move {
                        let kept = db.renew_evaluation_shard(&id, n, &lease).await;
                        if matches!(kept, Ok(false)) {
                            progress.stop.store(true, Ordering::Relaxed);
                        }
                        kept
                    }
                },
            )
        };
        let (data, controllers) = (Arc::clone(&self.data), Arc::clone(&self.controllers));
        let threads = self.settings.jobs.threads();
        let core = self.admission.job_core().await?;
        let watched = Arc::clone(&progress);
        let rows = tokio::task::spawn_blocking(move || {
            let _core = core;
            portfolio::evaluate_portfolio(&data, &controllers, &part.run_spec(threads), &watched)
                .map_err(|e| format!("{e:#}"))
        })
        .await
        .map_err(ServiceError::internal)?;
        heartbeat.abort();
        if progress.stop.load(Ordering::Relaxed) {
            tracing::info!(evaluation = %id, shard = shard.shard, "evaluation shard stopped: its lease was lost");
            return Ok(());
        }
        let rows = match rows {
            Ok(rows) => Ok(serde_json::to_string(&rows).map_err(ServiceError::internal)?),
            Err(error) => {
                tracing::error!(evaluation = %id, shard = shard.shard, %error, "evaluation shard failed");
                Err(error)
            }
        };
        let stored = self
            .db
            .end_evaluation_shard(
                &id,
                shard.shard,
                lease,
                rows.as_deref().map_err(String::as_str),
            )
            .await?;
        if stored {
            // This process's holder now; another replica's hears it from the database.
            self.wake_for(WorkNotice::ShardEnded);
        } else {
            tracing::warn!(evaluation = %id, shard = shard.shard, "shard finished, but no longer this worker's");
        }
        Ok(())
    }

    /// A portfolio job this worker holds: split, its shards worked off here and by any idle
    /// worker elsewhere, and merged once every one is done. `progress` is the fraction of shards
    /// done, and of the steps of the shard this worker runs; `cancelled` (the job's heartbeat lost
    /// it) stops it.
    pub(super) async fn evaluate_portfolio_job(
        &self,
        job_id: &str,
        spec: PortfolioJobSpec,
        lease: &Lease,
        progress: Arc<AtomicU64>,
        cancelled: Arc<AtomicBool>,
    ) -> Result<EvaluationOutput, String> {
        let jobs: JobSettings = self.settings.jobs;
        let shards = shard_ranges(spec.buildings.len(), jobs.portfolio_shard_buildings);
        let text = |e: ServiceError| e.to_string();
        if !self
            .db
            .split_evaluation(job_id, lease, &shards)
            .await
            .map_err(|e| text(e.into()))?
        {
            return Err("the job is no longer this worker's".into());
        }
        // This process's idle workers take shards now; another replica's hear it from the
        // database.
        self.wake_for(WorkNotice::Queued);
        // Control steps of one building's season under every controller (a shard's progress).
        let steps_per_building = spec
            .run_spec(1)
            .total_steps()
            .map_err(|e| format!("{e:#}"))?
            / spec.buildings.len().max(1) as u64;
        let mut done_before = 0;
        loop {
            if cancelled.load(Ordering::Relaxed) {
                return Err("stopped: cancelled or taken over".into());
            }
            // Listening before the shards are looked at, so that a shard ending in between
            // still wakes the wait below.
            let shard_ended = self.shards_changed.notified();
            tokio::pin!(shard_ended);
            shard_ended.as_mut().enable();
            let claimed = self
                .db
                .claim_evaluation_shard(lease, Some(job_id), jobs.max_attempts)
                .await
                .map_err(|e| text(e.into()))?;
            let worked = claimed.is_some();
            if let Some(shard) = claimed {
                // While its own shard runs, the job's progress follows that shard's steps too.
                let own = Arc::new(PortfolioProgress::default());
                let watcher = {
                    let (own, progress) = (Arc::clone(&own), Arc::clone(&progress));
                    let (done, total) = (done_before as f64, shards.len().max(1) as f64);
                    let steps = steps_per_building * shard.count as u64;
                    tokio::spawn(async move {
                        loop {
                            let fraction = 0.99 * (done + own.fraction(steps)) / total;
                            let shown = f64::from_bits(progress.load(Ordering::Relaxed));
                            progress.store(fraction.max(shown).to_bits(), Ordering::Relaxed);
                            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                        }
                    })
                };
                let ran = self.run_shard(shard, lease, own).await;
                watcher.abort();
                ran.map_err(text)?;
            }
            let state = self
                .db
                .shard_progress(job_id, jobs.max_attempts)
                .await
                .map_err(|e| text(e.into()))?;
            if let Some((shard, error)) = state.failure {
                return Err(format!("shard {shard}: {error}"));
            }
            if state.exhausted > 0 {
                return Err(format!(
                    "{} of its shards were interrupted {} times (their workers stopped before they finished)",
                    state.exhausted, jobs.max_attempts
                ));
            }
            done_before = state.done;
            // Written by the job's heartbeat; never back (the merge adds the last step).
            let fraction = 0.99 * state.done as f64 / state.total.max(1) as f64;
            let shown = f64::from_bits(progress.load(Ordering::Relaxed));
            progress.store(fraction.max(shown).to_bits(), Ordering::Relaxed);
            if state.done == state.total {
                break;
            }
            if !worked {
                // The rest is held by other workers: look again when one of their shards ends,
                // or at the poll (a shard's lease may run out, a notice be lost).
                tokio::select! {
                    _ = shard_ended => {}
                    _ = tokio::time::sleep(jobs.poll.max(std::time::Duration::from_millis(10))) => {}
                }
            }
        }
        let parts = self
            .db
            .shard_rows(job_id)
            .await
            .map_err(|e| text(e.into()))?;
        // Thousands of buildings' rows decoded, summarised and written out: off the runtime.
        tokio::task::spawn_blocking(move || merge(&parts, &spec))
            .await
            .map_err(|e| e.to_string())?
    }
}

/// The job's output from its shards' rows (JSON, in shard order).
fn merge(parts: &[String], spec: &PortfolioJobSpec) -> Result<EvaluationOutput, String> {
    let mut rows: Vec<PortfolioRow> =
        Vec::with_capacity(spec.buildings.len() * spec.policies.len());
    for part in parts {
        rows.extend(
            serde_json::from_str::<Vec<PortfolioRow>>(part)
                .map_err(|e| format!("a shard's stored rows: {e}"))?,
        );
    }
    let report = portfolio::portfolio_markdown(
        &rows,
        &spec.policies,
        spec.start,
        spec.end,
        "POST /v1/evaluations",
    );
    Ok(EvaluationOutput {
        results: serde_json::json!({
            "portfolio": serde_json::to_value(&rows).map_err(|e| e.to_string())?
        }),
        report,
        kpis_csv: portfolio::portfolio_csv(&rows),
        days_csv: None,
        plots: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::shard_ranges;

    #[test]
    fn shards_cover_every_building_once_in_order() {
        assert_eq!(shard_ranges(0, 50), vec![]);
        assert_eq!(shard_ranges(3, 50), vec![(0, 3)]);
        assert_eq!(shard_ranges(120, 50), vec![(0, 50), (50, 50), (100, 20)]);
        assert_eq!(shard_ranges(4, 0), vec![(0, 1), (1, 1), (2, 1), (3, 1)]);
    }
}
