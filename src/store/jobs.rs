//! Evaluation jobs. A job is claimed by one worker at a time under a lease; its results
//! and pictures are written in one transaction, and only by the worker that holds it.

use sqlx::Row;
use sqlx::any::AnyRow;

use super::{Backend, DatabaseUrl, EvaluationJobs, Store, StoreResult, decode, now};
use crate::domain::jobs::{
    EvaluationJob, EvaluationOutput, EvaluationShard, EvaluationText, JobState, JsonText, Lease,
    ShardProgress, WorkNotice,
};
use crate::domain::owner::Owner;

const JOB_COLUMNS: &str = "id, building_id, spec, status, progress, error, results, attempts";

fn job_of_row(r: &AnyRow) -> StoreResult<EvaluationJob> {
    let status: String = r.try_get("status")?;
    Ok(EvaluationJob {
        id: r.try_get("id")?,
        building_id: r.try_get("building_id")?,
        spec: JsonText::stored(r.try_get("spec")?),
        state: JobState::parse(&status)
            .ok_or_else(|| sqlx::Error::Decode(format!("job status `{status}`").into()))?,
        progress: r.try_get("progress")?,
        error: r.try_get("error")?,
        results: r
            .try_get::<Option<String>, _>("results")?
            .as_deref()
            .map(decode)
            .transpose()?,
        attempts: r.try_get("attempts")?,
    })
}

/// The PostgreSQL channel that carries [`WorkNotice`]s between replicas.
const WORK_CHANNEL: &str = "heatflex_work";

impl Store {
    /// Sends `notice` to every replica's [`EvaluationJobs::watch_work`] on PostgreSQL, which
    /// delivers it when the statement's transaction commits (and drops it on a rollback);
    /// nothing on SQLite.
    async fn notify_work<'c, E>(&self, on: E, notice: WorkNotice) -> StoreResult<()>
    where
        E: sqlx::Executor<'c, Database = sqlx::Any>,
    {
        if self.backend() == Backend::Postgres {
            sqlx::query(&format!("NOTIFY {WORK_CHANNEL}, '{}'", notice.as_str()))
                .execute(on)
                .await?;
        }
        Ok(())
    }
}

#[async_trait::async_trait]
impl EvaluationJobs for Store {
    async fn insert_evaluation(
        &self,
        owner: &Owner,
        job: &EvaluationJob,
        max_active: usize,
    ) -> StoreResult<bool> {
        let t = now();
        // One statement, so that the count and the insert see the same table (on SQLite's single
        // writer exactly; on PostgreSQL two concurrent inserts may each see the other missing).
        let inserted = sqlx::query(
            "INSERT INTO evaluations (id, owner, building_id, spec, status, progress, created_at, updated_at)
             SELECT $1, $2, $3, $4, $5, 0, $6, $7
             WHERE (SELECT COUNT(*) FROM evaluations
                    WHERE owner = $2 AND status IN ('queued', 'running')) < $8",
        )
        .bind(&job.id)
        .bind(owner.as_str())
        .bind(&job.building_id)
        .bind(job.spec.as_str())
        .bind(job.state.as_str())
        .bind(&t)
        .bind(&t)
        .bind(i64::try_from(max_active).unwrap_or(i64::MAX))
        .execute(&self.pool)
        .await?
        .rows_affected();
        if inserted == 1 {
            self.notify_work(&self.pool, WorkNotice::Queued).await?;
        }
        Ok(inserted == 1)
    }

    async fn evaluation(&self, owner: &Owner, id: &str) -> StoreResult<Option<EvaluationJob>> {
        let row = sqlx::query(&format!(
            "SELECT {JOB_COLUMNS} FROM evaluations WHERE id = $1 AND owner = $2"
        ))
        .bind(id)
        .bind(owner.as_str())
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(job_of_row).transpose()
    }

    async fn claim_evaluation(
        &self,
        lease: &Lease,
        max_attempts: i64,
    ) -> StoreResult<Option<EvaluationJob>> {
        let (t, clock_t) = (now(), self.clock_now());
        let mut tx = self.write_tx().await?;
        sqlx::query(
            "UPDATE evaluations SET status = 'failed', lease_owner = NULL, updated_at = $1,
                 error = 'interrupted ' || attempts || ' times (its worker stopped before it finished)'
             WHERE status = 'running' AND lease_until < $3 AND attempts >= $2",
        )
        .bind(&t)
        .bind(max_attempts)
        .bind(&clock_t)
        .execute(&mut *tx)
        .await?;
        let row = sqlx::query(&format!(
            "UPDATE evaluations SET status = 'running', lease_owner = $1, lease_until = $2,
                 attempts = attempts + 1, updated_at = $3, claimed_at = $3
             WHERE id = (SELECT e.id FROM evaluations e
                         WHERE e.status = 'queued' OR (e.status = 'running' AND e.lease_until < $4)
                         ORDER BY (SELECT MAX(c.claimed_at) FROM evaluations c
                                   WHERE c.owner = e.owner) IS NOT NULL,
                                  (SELECT MAX(c.claimed_at) FROM evaluations c
                                   WHERE c.owner = e.owner),
                                  e.created_at, e.id
                         LIMIT 1{})
             RETURNING {JOB_COLUMNS}",
            self.skip_locked()
        ))
        .bind(&lease.holder)
        .bind(self.lease_end(lease))
        .bind(&t)
        .bind(&clock_t)
        .fetch_optional(&mut *tx)
        .await?;
        let job = row.as_ref().map(job_of_row).transpose()?;
        tx.commit().await?;
        Ok(job)
    }

    async fn renew_evaluation(&self, id: &str, lease: &Lease, progress: f64) -> StoreResult<bool> {
        let rows = sqlx::query(
            "UPDATE evaluations SET progress = $1, lease_until = $2, updated_at = $3
             WHERE id = $4 AND status = 'running' AND lease_owner = $5",
        )
        .bind(progress)
        .bind(self.lease_end(lease))
        .bind(now())
        .bind(id)
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    async fn finish_evaluation(
        &self,
        id: &str,
        lease: &Lease,
        out: &EvaluationOutput,
    ) -> StoreResult<bool> {
        let mut tx = self.write_tx().await?;
        let rows = sqlx::query(
            "UPDATE evaluations SET status = 'done', progress = 1, results = $1, report = $2, kpis_csv = $3,
                 days_csv = $4, lease_owner = NULL, updated_at = $5
             WHERE id = $6 AND status = 'running' AND lease_owner = $7",
        )
        .bind(out.results.to_string())
        .bind(&out.report)
        .bind(&out.kpis_csv)
        .bind(&out.days_csv)
        .bind(now())
        .bind(id)
        .bind(&lease.holder)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if rows != 1 {
            tx.rollback().await?;
            return Ok(false);
        }
        for (name, format, bytes) in &out.plots {
            sqlx::query(
                "INSERT INTO evaluation_plots (evaluation_id, name, format, bytes) VALUES ($1, $2, $3, $4)",
            )
            .bind(id)
            .bind(name)
            .bind(format)
            .bind(bytes)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(true)
    }

    async fn fail_evaluation(&self, id: &str, lease: &Lease, error: &str) -> StoreResult<bool> {
        let rows = sqlx::query(
            "UPDATE evaluations SET status = 'failed', error = $1, lease_owner = NULL, updated_at = $2
             WHERE id = $3 AND status = 'running' AND lease_owner = $4",
        )
        .bind(error)
        .bind(now())
        .bind(id)
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    async fn split_evaluation(
        &self,
        id: &str,
        lease: &Lease,
        shards: &[(usize, usize)],
    ) -> StoreResult<bool> {
        let mut tx = self.write_tx().await?;
        let held: Option<i64> = sqlx::query_scalar(
            "SELECT 1 FROM evaluations WHERE id = $1 AND status = 'running' AND lease_owner = $2",
        )
        .bind(id)
        .bind(&lease.holder)
        .fetch_optional(&mut *tx)
        .await?;
        if held.is_none() {
            tx.rollback().await?;
            return Ok(false);
        }
        let t = now();
        for (n, (first, count)) in shards.iter().enumerate() {
            sqlx::query(
                "INSERT INTO evaluation_shards (evaluation_id, shard, first_building, buildings,
                     status, updated_at)
                 VALUES ($1, $2, $3, $4, 'queued', $5)
                 ON CONFLICT (evaluation_id, shard) DO NOTHING",
            )
            .bind(id)
            .bind(n as i64)
            .bind(*first as i64)
            .bind(*count as i64)
            .bind(&t)
            .execute(&mut *tx)
            .await?;
        }
        // Every replica's idle workers take the new shards at once, not at their next poll.
        self.notify_work(&mut *tx, WorkNotice::Queued).await?;
        tx.commit().await?;
        Ok(true)
    }

    async fn claim_evaluation_shard(
        &self,
        lease: &Lease,
        of: Option<&str>,
        max_attempts: i64,
    ) -> StoreResult<Option<EvaluationShard>> {
        let (t, clock_t) = (now(), self.clock_now());
        // PostgreSQL: lock the shard row only (the job's row stays free for its holder's
        // heartbeat), skipping shards another replica's open claim holds.
        let lock = match self.backend() {
            super::Backend::Sqlite => "",
            super::Backend::Postgres => " FOR UPDATE OF s SKIP LOCKED",
        };
        let mut tx = self.write_tx().await?;
        let row = sqlx::query(&format!(
            "UPDATE evaluation_shards SET status = 'running', lease_owner = $1, lease_until = $2,
                 attempts = attempts + 1, updated_at = $3
             WHERE (evaluation_id, shard) =
                   (SELECT s.evaluation_id, s.shard FROM evaluation_shards s
                    JOIN evaluations e ON e.id = s.evaluation_id
                    WHERE e.status = 'running' AND ($5 = '' OR s.evaluation_id = $5)
                      AND (s.status = 'queued'
                           OR (s.status = 'running' AND s.lease_until < $4 AND s.attempts < $6))
                    ORDER BY e.claimed_at, s.evaluation_id, s.shard
                    LIMIT 1{lock})
             RETURNING evaluation_id, shard, first_building, buildings, attempts"
        ))
        .bind(&lease.holder)
        .bind(self.lease_end(lease))
        .bind(&t)
        .bind(&clock_t)
        .bind(of.unwrap_or(""))
        .bind(max_attempts)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            tx.commit().await?;
            return Ok(None);
        };
        let evaluation_id: String = row.try_get("evaluation_id")?;
        let spec: String = sqlx::query_scalar("SELECT spec FROM evaluations WHERE id = $1")
            .bind(&evaluation_id)
            .fetch_one(&mut *tx)
            .await?;
        let shard = EvaluationShard {
            evaluation_id,
            shard: row.try_get("shard")?,
            first: row.try_get::<i64, _>("first_building")? as usize,
            count: row.try_get::<i64, _>("buildings")? as usize,
            attempts: row.try_get("attempts")?,
            spec: JsonText::stored(spec),
        };
        tx.commit().await?;
        Ok(Some(shard))
    }

    async fn renew_evaluation_shard(
        &self,
        id: &str,
        shard: i64,
        lease: &Lease,
    ) -> StoreResult<bool> {
        let rows = sqlx::query(
            "UPDATE evaluation_shards SET lease_until = $1, updated_at = $2
             WHERE evaluation_id = $3 AND shard = $4 AND status = 'running' AND lease_owner = $5
               AND EXISTS (SELECT 1 FROM evaluations e WHERE e.id = $3 AND e.status = 'running')",
        )
        .bind(self.lease_end(lease))
        .bind(now())
        .bind(id)
        .bind(shard)
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    async fn end_evaluation_shard(
        &self,
        id: &str,
        shard: i64,
        lease: &Lease,
        ended: Result<&str, &str>,
    ) -> StoreResult<bool> {
        let (status, rows, error) = match ended {
            Ok(rows) => ("done", Some(rows), None),
            Err(error) => ("failed", None, Some(error)),
        };
        let ended = sqlx::query(
            "UPDATE evaluation_shards SET status = $1, rows = $2, error = $3, lease_owner = NULL,
                 lease_until = NULL, updated_at = $4
             WHERE evaluation_id = $5 AND shard = $6 AND status = 'running' AND lease_owner = $7",
        )
        .bind(status)
        .bind(rows)
        .bind(error)
        .bind(now())
        .bind(id)
        .bind(shard)
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        if ended == 1 {
            self.notify_work(&self.pool, WorkNotice::ShardEnded).await?;
        }
        Ok(ended == 1)
    }

    async fn shard_progress(&self, id: &str, max_attempts: i64) -> StoreResult<ShardProgress> {
        let (total, done, exhausted): (i64, i64, i64) = sqlx::query_as(
            "SELECT COUNT(*),
                    COALESCE(SUM(CASE WHEN status = 'done' THEN 1 ELSE 0 END), 0),
                    COALESCE(SUM(CASE WHEN status = 'running' AND lease_until < $2
                                       AND attempts >= $3 THEN 1 ELSE 0 END), 0)
             FROM evaluation_shards WHERE evaluation_id = $1",
        )
        .bind(id)
        .bind(self.clock_now())
        .bind(max_attempts)
        .fetch_one(&self.pool)
        .await?;
        let failure: Option<(i64, String)> = sqlx::query_as(
            "SELECT shard, error FROM evaluation_shards
             WHERE evaluation_id = $1 AND status = 'failed' ORDER BY shard LIMIT 1",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(ShardProgress {
            total,
            done,
            exhausted,
            failure,
        })
    }

    async fn shard_rows(&self, id: &str) -> StoreResult<Vec<String>> {
        sqlx::query_scalar(
            "SELECT rows FROM evaluation_shards WHERE evaluation_id = $1 AND status = 'done'
             ORDER BY shard",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await
    }

    async fn watch_work(&self, notice: &(dyn Fn(WorkNotice) + Send + Sync)) -> StoreResult<()> {
        let DatabaseUrl::Postgres(url) = &self.url else {
            return Ok(());
        };
        let mut listener = sqlx::postgres::PgListener::connect(url).await?;
        listener.listen(WORK_CHANNEL).await?;
        // What was queued or ended before this connection listened told no one here (a replica
        // just started, or this connection made again): the workers look once now, and every
        // notice from here on reaches them.
        notice(WorkNotice::Queued);
        notice(WorkNotice::ShardEnded);
        loop {
            // A lost connection is made again on the next `recv` (what was sent meanwhile is
            // lost: the workers' polls find it).
            let sent = listener.recv().await?;
            if let Some(n) = WorkNotice::parse(sent.payload()) {
                notice(n);
            }
        }
    }

    async fn evaluation_counts(&self) -> StoreResult<Vec<(String, i64)>> {
        Ok(sqlx::query_as(
            "SELECT status, COUNT(*) FROM evaluations GROUP BY status ORDER BY status",
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn cancel_evaluation(&self, owner: &Owner, id: &str) -> StoreResult<Option<bool>> {
        let mut tx = self.write_tx().await?;
        let exists: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM evaluations WHERE id = $1 AND owner = $2")
                .bind(id)
                .bind(owner.as_str())
                .fetch_optional(&mut *tx)
                .await?;
        if exists.is_none() {
            return Ok(None);
        }
        let rows = sqlx::query(
            "UPDATE evaluations SET status = 'cancelled', error = 'cancelled by the client',
                 lease_owner = NULL, updated_at = $1
             WHERE id = $2 AND owner = $3 AND status IN ('queued', 'running')",
        )
        .bind(now())
        .bind(id)
        .bind(owner.as_str())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(Some(rows == 1))
    }

    async fn evaluation_text(
        &self,
        owner: &Owner,
        id: &str,
        which: EvaluationText,
    ) -> StoreResult<Option<String>> {
        let column = match which {
            EvaluationText::Report => "report",
            EvaluationText::KpisCsv => "kpis_csv",
            EvaluationText::DaysCsv => "days_csv",
        };
        let row = sqlx::query(&format!(
            "SELECT {column} AS text FROM evaluations WHERE id = $1 AND owner = $2"
        ))
        .bind(id)
        .bind(owner.as_str())
        .fetch_optional(&self.pool)
        .await?;
        Ok(row
            .map(|r| r.try_get::<Option<String>, _>("text"))
            .transpose()?
            .flatten())
    }

    async fn evaluation_plot(
        &self,
        owner: &Owner,
        id: &str,
        name: &str,
        format: &str,
    ) -> StoreResult<Option<Vec<u8>>> {
        sqlx::query_scalar(
            "SELECT p.bytes FROM evaluation_plots p JOIN evaluations e ON e.id = p.evaluation_id
             WHERE p.evaluation_id = $1 AND e.owner = $2 AND p.name = $3 AND p.format = $4",
        )
        .bind(id)
        .bind(owner.as_str())
        .bind(name)
        .bind(format)
        .fetch_optional(&self.pool)
        .await
    }
}
