//! Gateways of real houses: their registrations, their telemetry (state samples in the
//! building's history, with what the house reported besides), what each order dispatches to each
//! building, and the instructions' statuses.

use chrono::{DateTime, Utc};
use sqlx::Row;

use super::{
    Gateways, StatusPut, Store, StoreResult, TelemetryUpserted, decode, decode_error, encode,
    parse_time, timestamp,
};
use crate::domain::Owner;
use crate::domain::dispatch::{
    Applied, GatewayMode, GatewayRegistration, InstructionStatus, OptionDispatch, TelemetrySample,
};

fn sample_of_row(r: &sqlx::any::AnyRow) -> StoreResult<TelemetrySample> {
    let at: String = r.try_get("measured_at")?;
    let mode: Option<String> = r.try_get("mode")?;
    let applied: Option<String> = r.try_get("applied")?;
    let power: Option<f64> = r.try_get("power_w")?;
    Ok(TelemetrySample {
        measured_at: parse_time(&at)?,
        indoor_c: r.try_get("indoor_c")?,
        tank_c: r.try_get("tank_c")?,
        outdoor_c: r.try_get("outdoor_c")?,
        power_w: power.unwrap_or(0.0),
        // A sample the measurements endpoint wrote has no mode: the house ran on its own.
        mode: match mode {
            Some(m) => GatewayMode::parse(&m)
                .ok_or_else(|| decode_error(format!("`{m}` is not a gateway mode")))?,
            None => GatewayMode::Local,
        },
        applied: applied.as_deref().map(decode::<Applied>).transpose()?,
    })
}

#[async_trait::async_trait]
impl Gateways for Store {
    async fn put_gateway(
        &self,
        owner: &Owner,
        building_id: &str,
        registration: &GatewayRegistration,
    ) -> StoreResult<bool> {
        let mut tx = self.exclusive_tx(&format!("gateway:{building_id}")).await?;
        let existed: Option<String> = sqlx::query_scalar(
            "SELECT updated_at FROM gateways WHERE owner = $1 AND building_id = $2",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .fetch_optional(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO gateways (owner, building_id, registration, updated_at)
             VALUES ($1, $2, $3, $4)
             ON CONFLICT (owner, building_id)
             DO UPDATE SET registration = excluded.registration, updated_at = excluded.updated_at",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(encode(registration)?)
        .bind(&registration.updated_at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(existed.is_none())
    }

    async fn gateway(
        &self,
        owner: &Owner,
        building_id: &str,
    ) -> StoreResult<Option<GatewayRegistration>> {
        let text: Option<String> = sqlx::query_scalar(
            "SELECT registration FROM gateways WHERE owner = $1 AND building_id = $2",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .fetch_optional(&self.pool)
        .await?;
        text.as_deref().map(decode).transpose()
    }

    async fn upsert_telemetry(
        &self,
        owner: &Owner,
        building_id: &str,
        samples: &[(String, TelemetrySample)],
        received_at: &str,
    ) -> StoreResult<TelemetryUpserted> {
        // Samples of one building take turns (as `upsert_measurement`), so the counts are exact;
        // the whole batch is one transaction: all of it is stored, or none.
        let mut tx = self.exclusive_tx(&format!("samples:{building_id}")).await?;
        let mut counts = TelemetryUpserted::default();
        for (id, s) in samples {
            let at = timestamp(s.measured_at);
            let stored: Option<String> = sqlx::query_scalar(
                "SELECT id FROM measurements
                 WHERE owner = $1 AND building_id = $2 AND measured_at = $3",
            )
            .bind(owner.as_str())
            .bind(building_id)
            .bind(&at)
            .fetch_optional(&mut *tx)
            .await?;
            let applied = s.applied.as_ref().map(encode).transpose()?;
            // The optional outdoor temperature goes as text cast in SQL (see `history::optional`).
            let outdoor = s.outdoor_c.map(|v| v.to_string());
            match stored {
                Some(kept) => {
                    sqlx::query(
                        "UPDATE measurements SET indoor_c = $1, tank_c = $2, power_w = $3,
                             outdoor_c = CAST($4 AS DOUBLE PRECISION), mode = $5, applied = $6,
                             created_at = $7
                         WHERE id = $8",
                    )
                    .bind(s.indoor_c)
                    .bind(s.tank_c)
                    .bind(s.power_w)
                    .bind(outdoor)
                    .bind(s.mode.as_str())
                    .bind(applied)
                    .bind(received_at)
                    .bind(kept)
                    .execute(&mut *tx)
                    .await?;
                    counts.replaced += 1;
                }
                None => {
                    sqlx::query(
                        "INSERT INTO measurements (id, owner, building_id, measured_at, indoor_c,
                             tank_c, power_w, outdoor_c, mode, applied, created_at)
                         VALUES ($1, $2, $3, $4, $5, $6, $7, CAST($8 AS DOUBLE PRECISION), $9,
                             $10, $11)",
                    )
                    .bind(id)
                    .bind(owner.as_str())
                    .bind(building_id)
                    .bind(&at)
                    .bind(s.indoor_c)
                    .bind(s.tank_c)
                    .bind(s.power_w)
                    .bind(outdoor)
                    .bind(s.mode.as_str())
                    .bind(applied)
                    .bind(received_at)
                    .execute(&mut *tx)
                    .await?;
                    counts.new += 1;
                }
            }
        }
        tx.commit().await?;
        Ok(counts)
    }

    async fn latest_telemetry(
        &self,
        owner: &Owner,
        building_id: &str,
        at_or_before: DateTime<Utc>,
    ) -> StoreResult<Option<TelemetrySample>> {
        let row = sqlx::query(
            "SELECT * FROM measurements WHERE owner = $1 AND building_id = $2 AND measured_at <= $3
             ORDER BY measured_at DESC LIMIT 1",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(timestamp(at_or_before))
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(sample_of_row).transpose()
    }

    async fn telemetry_between(
        &self,
        owner: &Owner,
        building_id: &str,
        from: DateTime<Utc>,
        to: DateTime<Utc>,
    ) -> StoreResult<Vec<TelemetrySample>> {
        sqlx::query(
            "SELECT * FROM measurements
             WHERE owner = $1 AND building_id = $2 AND measured_at >= $3 AND measured_at < $4
             ORDER BY measured_at",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(timestamp(from))
        .bind(timestamp(to))
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(sample_of_row)
        .collect()
    }

    async fn dispatch_between(
        &self,
        owner: &Owner,
        building_id: &str,
        from: DateTime<Utc>,
        to: DateTime<Utc>,
    ) -> StoreResult<Vec<(String, OptionDispatch)>> {
        sqlx::query(
            "SELECT order_id, dispatch FROM order_dispatch
             WHERE owner = $1 AND building_id = $2 AND ends_at > $3 AND starts_at < $4
             ORDER BY starts_at, order_id",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(timestamp(from))
        .bind(timestamp(to))
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| {
            let text: String = r.try_get("dispatch")?;
            Ok((r.try_get("order_id")?, decode(&text)?))
        })
        .collect()
    }

    async fn order_dispatches(
        &self,
        owner: &Owner,
        order_id: &str,
    ) -> StoreResult<Vec<OptionDispatch>> {
        sqlx::query_scalar::<_, String>(
            "SELECT dispatch FROM order_dispatch WHERE owner = $1 AND order_id = $2
             ORDER BY building_id",
        )
        .bind(owner.as_str())
        .bind(order_id)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|text| decode(text))
        .collect()
    }

    async fn put_instruction_status(
        &self,
        owner: &Owner,
        building_id: &str,
        instruction_id: &str,
        status: InstructionStatus,
        reason: Option<&str>,
    ) -> StoreResult<StatusPut> {
        let mut tx = self
            .exclusive_tx(&format!("instructions:{building_id}"))
            .await?;
        let before: Option<String> = sqlx::query_scalar(
            "SELECT status FROM instruction_statuses
             WHERE owner = $1 AND building_id = $2 AND instruction_id = $3",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(instruction_id)
        .fetch_optional(&mut *tx)
        .await?;
        let before = before
            .map(|b| {
                InstructionStatus::parse(&b)
                    .ok_or_else(|| decode_error(format!("`{b}` is not an instruction status")))
            })
            .transpose()?;
        if !status.may_follow(before) {
            return Ok(StatusPut::Refused {
                current: before.unwrap_or(status),
            });
        }
        sqlx::query(
            "INSERT INTO instruction_statuses
                 (owner, building_id, instruction_id, status, reason, reported_at)
             VALUES ($1, $2, $3, $4, $5, $6)
             ON CONFLICT (owner, building_id, instruction_id)
             DO UPDATE SET status = excluded.status, reason = excluded.reason,
                 reported_at = excluded.reported_at",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(instruction_id)
        .bind(status.as_str())
        .bind(reason)
        .bind(super::now())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(StatusPut::Stored { previous: before })
    }

    async fn record_served(
        &self,
        owner: &Owner,
        building_id: &str,
        steps: &[(String, DateTime<Utc>, f64)],
    ) -> StoreResult<()> {
        let mut tx = self.write_tx().await?;
        let served_at = super::now();
        for (id, at, power) in steps {
            sqlx::query(
                "INSERT INTO served_instructions
                     (owner, building_id, instruction_id, execution_time, expected_power_w, served_at)
                 VALUES ($1, $2, $3, $4, $5, $6)
                 ON CONFLICT (owner, building_id, instruction_id)
                 DO UPDATE SET expected_power_w = excluded.expected_power_w,
                     served_at = excluded.served_at",
            )
            .bind(owner.as_str())
            .bind(building_id)
            .bind(id)
            .bind(timestamp(*at))
            .bind(*power)
            .bind(&served_at)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn served_between(
        &self,
        owner: &Owner,
        building_id: &str,
        from: DateTime<Utc>,
        to: DateTime<Utc>,
    ) -> StoreResult<Vec<(DateTime<Utc>, f64)>> {
        sqlx::query(
            "SELECT execution_time, expected_power_w FROM served_instructions
             WHERE owner = $1 AND building_id = $2 AND execution_time >= $3
               AND execution_time < $4
             ORDER BY execution_time",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(timestamp(from))
        .bind(timestamp(to))
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| {
            let at: String = r.try_get("execution_time")?;
            Ok((parse_time(&at)?, r.try_get("expected_power_w")?))
        })
        .collect()
    }

    async fn instruction_statuses(
        &self,
        owner: &Owner,
        building_id: &str,
        first: &str,
        last: &str,
    ) -> StoreResult<Vec<(String, InstructionStatus, Option<String>)>> {
        sqlx::query(
            "SELECT instruction_id, status, reason FROM instruction_statuses
             WHERE owner = $1 AND building_id = $2 AND instruction_id >= $3
               AND instruction_id <= $4
             ORDER BY instruction_id",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(first)
        .bind(last)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| {
            let status: String = r.try_get("status")?;
            Ok((
                r.try_get("instruction_id")?,
                InstructionStatus::parse(&status)
                    .ok_or_else(|| decode_error(format!("`{status}` is not a status")))?,
                r.try_get("reason")?,
            ))
        })
        .collect()
    }
}
