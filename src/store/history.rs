//! Each building's history: meter intervals upserted by their start, in one transaction per
//! upload, and the state samples (`measurements`) read over a range.

use std::collections::HashSet;

use chrono::{DateTime, Utc};
use sqlx::Row;

use super::{History, IntervalsUpserted, Store, StoreResult, parse_time, timestamp};
use crate::domain::history::{MeterBatch, MeterInterval, StoredInterval};
use crate::domain::measurement::Measurement;
use crate::domain::owner::Owner;

/// Rows per `INSERT` statement: 11 parameters each, well inside both backends' limits.
const ROWS_PER_STATEMENT: usize = 400;

/// A stored interval that starts this long before an upload may still overlap it (the longest
/// interval accepted).
const LONGEST_INTERVAL_S: i64 = crate::domain::history::INTERVAL_RANGE_S.1;

/// An optional value bound as text and cast in SQL: sqlx's Any driver sends a NULL `f64` as a
/// float4 parameter, which PostgreSQL then caches for the statement (see `upsert_measurement`);
/// a NULL text has no such trouble, and a float's shortest text reads back as the same float.
fn optional(v: Option<f64>) -> Option<String> {
    v.map(|v| v.to_string())
}

pub(super) fn measurement_of_row(r: &sqlx::any::AnyRow) -> StoreResult<Measurement> {
    let at: String = r.try_get("measured_at")?;
    Ok(Measurement {
        id: r.try_get("id")?,
        building_id: r.try_get("building_id")?,
        measured_at: parse_time(&at)?,
        indoor_c: r.try_get("indoor_c")?,
        tank_c: r.try_get("tank_c")?,
        power_w: r.try_get("power_w")?,
        created_at: r.try_get("created_at")?,
    })
}

#[async_trait::async_trait]
impl History for Store {
    async fn upsert_intervals(
        &self,
        owner: &Owner,
        building_id: &str,
        batch: &MeterBatch,
    ) -> StoreResult<IntervalsUpserted> {
        let (first, end) = batch.span();
        // Uploads to one building take turns, so the count of replaced rows is exact.
        let mut tx = self.exclusive_tx(&format!("history:{building_id}")).await?;
        let stored = sqlx::query(
            "SELECT start_at, interval_s FROM meter_intervals
             WHERE owner = $1 AND building_id = $2 AND start_at >= $3 AND start_at < $4",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(timestamp(
            first - chrono::Duration::seconds(LONGEST_INTERVAL_S),
        ))
        .bind(timestamp(end))
        .fetch_all(&mut *tx)
        .await?;
        let starts: HashSet<i64> = batch.rows().iter().map(|r| r.start.timestamp()).collect();
        let mut replaced = 0;
        for row in &stored {
            let start = parse_time(row.try_get("start_at")?)?;
            let interval_s: i64 = row.try_get("interval_s")?;
            let overlaps = start < end && start + chrono::Duration::seconds(interval_s) > first;
            if !overlaps {
                continue;
            }
            if interval_s != batch.interval_s() {
                return Ok(IntervalsUpserted::OtherInterval { start, interval_s });
            }
            if starts.contains(&start.timestamp()) {
                replaced += 1;
            }
        }
        let received_at = super::now();
        for chunk in batch.rows().chunks(ROWS_PER_STATEMENT) {
            let values: Vec<String> = (0..chunk.len())
                .map(|i| {
                    let p = |k: usize| format!("${}", i * 11 + k);
                    let cast = |k: usize| format!("CAST({} AS DOUBLE PRECISION)", p(k));
                    format!(
                        "({}, {}, {}, {}, {}, {}, {}, {}, {}, {}, {})",
                        p(1),
                        p(2),
                        p(3),
                        p(4),
                        p(5),
                        cast(6),
                        cast(7),
                        cast(8),
                        cast(9),
                        cast(10),
                        p(11)
                    )
                })
                .collect();
            let sql = format!(
                "INSERT INTO meter_intervals (owner, building_id, start_at, interval_s, electricity_kwh,
                     indoor_c, outdoor_c, tank_c, supply_c, heat_kwh, received_at)
                 VALUES {}
                 ON CONFLICT (owner, building_id, start_at) DO UPDATE SET
                     interval_s = excluded.interval_s, electricity_kwh = excluded.electricity_kwh,
                     indoor_c = excluded.indoor_c, outdoor_c = excluded.outdoor_c,
                     tank_c = excluded.tank_c, supply_c = excluded.supply_c,
                     heat_kwh = excluded.heat_kwh, received_at = excluded.received_at",
                values.join(", ")
            );
            let mut query = sqlx::query(&sql);
            for r in chunk {
                query = query
                    .bind(owner.as_str())
                    .bind(building_id)
                    .bind(timestamp(r.start))
                    .bind(batch.interval_s())
                    .bind(r.electricity_kwh)
                    .bind(optional(r.indoor_c))
                    .bind(optional(r.outdoor_c))
                    .bind(optional(r.tank_c))
                    .bind(optional(r.supply_c))
                    .bind(optional(r.heat_kwh))
                    .bind(&received_at);
            }
            query.execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(IntervalsUpserted::Done {
            new: batch.rows().len() - replaced,
            replaced,
        })
    }

    async fn intervals(
        &self,
        owner: &Owner,
        building_id: &str,
        (from, to): (DateTime<Utc>, DateTime<Utc>),
    ) -> StoreResult<Vec<StoredInterval>> {
        let rows = sqlx::query(
            "SELECT * FROM meter_intervals
             WHERE owner = $1 AND building_id = $2 AND start_at >= $3 AND start_at < $4
             ORDER BY start_at",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(timestamp(from))
        .bind(timestamp(to))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(StoredInterval {
                    interval_s: r.try_get("interval_s")?,
                    row: MeterInterval {
                        start: parse_time(r.try_get("start_at")?)?,
                        electricity_kwh: r.try_get("electricity_kwh")?,
                        indoor_c: r.try_get("indoor_c")?,
                        outdoor_c: r.try_get("outdoor_c")?,
                        tank_c: r.try_get("tank_c")?,
                        supply_c: r.try_get("supply_c")?,
                        heat_kwh: r.try_get("heat_kwh")?,
                    },
                })
            })
            .collect()
    }

    async fn measurements(
        &self,
        owner: &Owner,
        building_id: &str,
        (from, to): (DateTime<Utc>, DateTime<Utc>),
        limit: i64,
    ) -> StoreResult<Vec<Measurement>> {
        let rows = sqlx::query(
            "SELECT * FROM measurements
             WHERE owner = $1 AND building_id = $2 AND measured_at >= $3 AND measured_at < $4
             ORDER BY measured_at LIMIT $5",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(timestamp(from))
        .bind(timestamp(to))
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(measurement_of_row).collect()
    }

    async fn prune_history(&self, before: DateTime<Utc>) -> StoreResult<u64> {
        // Building by building, along the key: one statement over the whole table would scan it
        // under SQLite's write lock.
        let buildings = sqlx::query("SELECT owner, id FROM buildings")
            .fetch_all(&self.pool)
            .await?;
        let before = timestamp(before);
        let mut removed = 0;
        for b in &buildings {
            let (owner, id): (String, String) = (b.try_get("owner")?, b.try_get("id")?);
            for table in ["meter_intervals", "measurements"] {
                let time = if table == "meter_intervals" {
                    "start_at"
                } else {
                    "measured_at"
                };
                removed += sqlx::query(&format!(
                    "DELETE FROM {table} WHERE owner = $1 AND building_id = $2 AND {time} < $3"
                ))
                .bind(&owner)
                .bind(&id)
                .bind(&before)
                .execute(&self.pool)
                .await?
                .rows_affected();
            }
        }
        Ok(removed)
    }
}
