//! The day-ahead run's shards: queued by the first replica that finds a point due, claimed by
//! any under a lease (`FOR UPDATE SKIP LOCKED` on PostgreSQL, so replicas claiming at once take
//! different points), renewed while it is worked on, taken over when it runs out.

use sqlx::Row;
use sqlx::any::AnyRow;

use super::{DayAhead, Store, StoreResult, decode_error, now};
use crate::domain::day_ahead::{
    DayAheadDue, DayAheadKey, DayAheadOutcome, DayAheadShard, DayAheadStatus,
};
use crate::domain::jobs::Lease;

const COLUMNS: &str = "dso_domain, congestion_point, period, time_zone, isp_duration, status, \
                       attempts, lease_owner, prognosis_id, message_id, detail, created_at, updated_at";

fn shard_of_row(r: &AnyRow) -> StoreResult<DayAheadShard> {
    let period: String = r.try_get("period")?;
    let status: String = r.try_get("status")?;
    Ok(DayAheadShard {
        due: DayAheadDue {
            key: DayAheadKey {
                dso_domain: r.try_get("dso_domain")?,
                congestion_point: r.try_get("congestion_point")?,
                period: period
                    .parse()
                    .map_err(|e: chrono::ParseError| decode_error(e.to_string()))?,
            },
            time_zone: r.try_get("time_zone")?,
            isp_duration: r.try_get("isp_duration")?,
        },
        status: DayAheadStatus::parse(&status)
            .ok_or_else(|| decode_error(format!("day-ahead status `{status}`")))?,
        attempts: r.try_get("attempts")?,
        lease_owner: r.try_get("lease_owner")?,
        prognosis_id: r.try_get("prognosis_id")?,
        message_id: r.try_get("message_id")?,
        detail: r.try_get("detail")?,
        created_at: r.try_get("created_at")?,
        updated_at: r.try_get("updated_at")?,
    })
}

#[async_trait::async_trait]
impl DayAhead for Store {
    async fn queue_day_ahead(&self, due: &[DayAheadDue]) -> StoreResult<usize> {
        if due.is_empty() {
            return Ok(0);
        }
        let mut tx = self.write_tx().await?;
        let at = now();
        let mut queued = 0;
        for d in due {
            queued += sqlx::query(
                "INSERT INTO day_ahead_shards (dso_domain, congestion_point, period, time_zone,
                     isp_duration, status, created_at, updated_at)
                 VALUES ($1, $2, $3, $4, $5, 'queued', $6, $6)
                 ON CONFLICT (dso_domain, congestion_point, period) DO NOTHING",
            )
            .bind(&d.key.dso_domain)
            .bind(&d.key.congestion_point)
            .bind(d.key.period.to_string())
            .bind(&d.time_zone)
            .bind(&d.isp_duration)
            .bind(&at)
            .execute(&mut *tx)
            .await?
            .rows_affected() as usize;
        }
        tx.commit().await?;
        Ok(queued)
    }

    async fn claim_day_ahead(
        &self,
        lease: &Lease,
        max_attempts: i64,
    ) -> StoreResult<Option<DayAheadShard>> {
        let (t, clock_t) = (now(), self.clock_now());
        let mut tx = self.write_tx().await?;
        sqlx::query(
            "UPDATE day_ahead_shards SET status = 'failed', lease_owner = NULL, updated_at = $1,
                 detail = 'taken ' || attempts || ' times without an outcome (its replica stopped, or the store failed, each time)'
             WHERE status = 'running' AND lease_until < $3 AND attempts >= $2",
        )
        .bind(&t)
        .bind(max_attempts)
        .bind(&clock_t)
        .execute(&mut *tx)
        .await?;
        let row = sqlx::query(&format!(
            "UPDATE day_ahead_shards SET status = 'running', lease_owner = $1, lease_until = $2,
                 attempts = attempts + 1, updated_at = $3
             WHERE (dso_domain, congestion_point, period) =
                   (SELECT s.dso_domain, s.congestion_point, s.period FROM day_ahead_shards s
                    WHERE s.status = 'queued' OR (s.status = 'running' AND s.lease_until < $4)
                    ORDER BY s.period, s.created_at, s.dso_domain, s.congestion_point
                    LIMIT 1{})
             RETURNING {COLUMNS}",
            self.skip_locked()
        ))
        .bind(&lease.holder)
        .bind(self.lease_end(lease))
        .bind(&t)
        .bind(&clock_t)
        .fetch_optional(&mut *tx)
        .await?;
        let shard = row.as_ref().map(shard_of_row).transpose()?;
        tx.commit().await?;
        Ok(shard)
    }

    async fn renew_day_ahead(&self, key: &DayAheadKey, lease: &Lease) -> StoreResult<bool> {
        let renewed = sqlx::query(
            "UPDATE day_ahead_shards SET lease_until = $1, updated_at = $2
             WHERE dso_domain = $3 AND congestion_point = $4 AND period = $5
               AND status = 'running' AND lease_owner = $6",
        )
        .bind(self.lease_end(lease))
        .bind(now())
        .bind(&key.dso_domain)
        .bind(&key.congestion_point)
        .bind(key.period.to_string())
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(renewed == 1)
    }

    async fn finish_day_ahead(
        &self,
        key: &DayAheadKey,
        lease: &Lease,
        outcome: &DayAheadOutcome,
    ) -> StoreResult<bool> {
        let (prognosis_id, message_id, detail) = match outcome {
            DayAheadOutcome::Sent {
                prognosis_id,
                message_id,
            } => (Some(prognosis_id), Some(message_id), None),
            DayAheadOutcome::Skipped(why) | DayAheadOutcome::Failed(why) => (None, None, Some(why)),
        };
        let finished = sqlx::query(
            "UPDATE day_ahead_shards SET status = $1, prognosis_id = $2, message_id = $3,
                 detail = $4, lease_until = NULL, updated_at = $5
             WHERE dso_domain = $6 AND congestion_point = $7 AND period = $8
               AND status = 'running' AND lease_owner = $9",
        )
        .bind(outcome.status().as_str())
        .bind(prognosis_id)
        .bind(message_id)
        .bind(detail)
        .bind(now())
        .bind(&key.dso_domain)
        .bind(&key.congestion_point)
        .bind(key.period.to_string())
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(finished == 1)
    }

    async fn day_ahead_shards(
        &self,
        period: Option<chrono::NaiveDate>,
    ) -> StoreResult<Vec<DayAheadShard>> {
        let rows = match period {
            Some(p) => {
                sqlx::query(&format!(
                    "SELECT {COLUMNS} FROM day_ahead_shards WHERE period = $1
                     ORDER BY period, dso_domain, congestion_point"
                ))
                .bind(p.to_string())
                .fetch_all(&self.pool)
                .await?
            }
            None => {
                sqlx::query(&format!(
                    "SELECT {COLUMNS} FROM day_ahead_shards
                     ORDER BY period DESC, dso_domain, congestion_point LIMIT 1000"
                ))
                .fetch_all(&self.pool)
                .await?
            }
        };
        rows.iter().map(shard_of_row).collect()
    }
}
