//! Twins' persisted day starts, under their owner.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use sqlx::Row;

use std::collections::HashMap;

use super::{DayStates, IDS_PER_STATEMENT, Store, StoreResult, StoredDayState, now, placeholders};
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
    async fn put_day_states(&self, owner: &Owner, states: &[StoredDayState]) -> StoreResult<()> {
        if states.is_empty() {
            return Ok(());
        }
        let mut tx = self.write_tx().await?;
        for s in states {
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
                "DELETE FROM twin_day_states WHERE owner = $1 AND building_id = $2
                     AND house_digest = $3 AND day_start_s < $4",
            )
            .bind(owner.as_str())
            .bind(&s.building_id)
            .bind(&s.house_digest)
            .bind(s.day_start_s - KEPT_DAYS * 86_400)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn day_states_of(
        &self,
        owner: &Owner,
        building_ids: &[&str],
        (from_s, to_s): (i64, i64),
    ) -> StoreResult<HashMap<String, Vec<StoredDayState>>> {
        let mut states: HashMap<String, Vec<StoredDayState>> = HashMap::new();
        for ids in building_ids.chunks(IDS_PER_STATEMENT) {
            let sql = format!(
                "SELECT {COLUMNS} FROM twin_day_states
                 WHERE owner = $1 AND day_start_s >= $2 AND day_start_s <= $3
                     AND building_id IN ({})
                 ORDER BY building_id, day_start_s DESC, created_at DESC, key_digest",
                placeholders(4, ids.len())
            );
            let mut query = sqlx::query(&sql)
                .bind(owner.as_str())
                .bind(from_s)
                .bind(to_s);
            for id in ids {
                query = query.bind(*id);
            }
            for row in query.fetch_all(&self.pool).await? {
                let state = state_of_row(&row)?;
                states
                    .entry(state.building_id.clone())
                    .or_default()
                    .push(state);
            }
        }
        Ok(states)
    }
}
