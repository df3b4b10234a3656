//! Twins' persisted day starts, under their owner.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use sqlx::Row;

use super::{DayStates, Store, StoreResult, StoredDayState, now};
use crate::domain::owner::Owner;

/// Days of states a house keeps before the newest (a week: the next day's warm-up reads at most
/// the warm-up's days back).
const KEPT_DAYS: i64 = 7;

fn state_of_row(r: &sqlx::any::AnyRow) -> StoreResult<StoredDayState> {
    let date: String = r.try_get("local_date")?;
    let state: String = r.try_get("state")?;
    Ok(StoredDayState {
        key_digest: r.try_get("key_digest")?,
        house_digest: r.try_get("house_digest")?,
        building_id: r.try_get("building_id")?,
        day_start_s: r.try_get("day_start_s")?,
        local_date: date
            .parse()
            .map_err(|e: chrono::ParseError| sqlx::Error::Decode(e.into()))?,
        measurement_id: r.try_get("measurement_id")?,
        state: STANDARD
            .decode(state)
            .map_err(|e| sqlx::Error::Decode(e.into()))?,
    })
}

const COLUMNS: &str =
    "key_digest, house_digest, building_id, day_start_s, local_date, measurement_id, state";

#[async_trait::async_trait]
impl DayStates for Store {
    async fn put_day_state(
        &self,
        owner: &Owner,
        s: &StoredDayState,
    ) -> StoreResult<StoredDayState> {
        let mut tx = self.write_tx().await?;
        sqlx::query(
            "INSERT INTO twin_day_states (key_digest, owner, building_id, house_digest, day_start_s,
                 local_date, measurement_id, state, created_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)
             ON CONFLICT (owner, key_digest) DO NOTHING",
        )
        .bind(&s.key_digest)
        .bind(owner.as_str())
        .bind(&s.building_id)
        .bind(&s.house_digest)
        .bind(s.day_start_s)
        .bind(s.local_date.to_string())
        .bind(s.measurement_id.as_deref())
        .bind(STANDARD.encode(&s.state))
        .bind(now())
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "DELETE FROM twin_day_states WHERE owner = $1 AND building_id = $2 AND house_digest = $3
                 AND day_start_s < $4",
        )
        .bind(owner.as_str())
        .bind(&s.building_id)
        .bind(&s.house_digest)
        .bind(s.day_start_s - KEPT_DAYS * 86_400)
        .execute(&mut *tx)
        .await?;
        let stored = sqlx::query(&format!(
            "SELECT {COLUMNS} FROM twin_day_states WHERE key_digest = $1 AND owner = $2"
        ))
        .bind(&s.key_digest)
        .bind(owner.as_str())
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        state_of_row(&stored)
    }

    async fn day_states(
        &self,
        owner: &Owner,
        building_id: &str,
        (from_s, to_s): (i64, i64),
    ) -> StoreResult<Vec<StoredDayState>> {
        sqlx::query(&format!(
            "SELECT {COLUMNS} FROM twin_day_states
             WHERE owner = $1 AND building_id = $2 AND day_start_s >= $3 AND day_start_s <= $4
             ORDER BY day_start_s DESC, created_at DESC, key_digest"
        ))
        .bind(owner.as_str())
        .bind(building_id)
        .bind(from_s)
        .bind(to_s)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(state_of_row)
        .collect()
    }
}
