//! Twins' persisted day starts, under their owner.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use sqlx::Row;

use std::collections::HashMap;

use super::{DayStates, IDS_PER_STATEMENT, Store, StoreResult, StoredDayState, now, placeholders};
use crate::domain::owner::Owner;

/// Days of states a building keeps before the newest it is given (a week: the next day's warm-up
/// reads at most the warm-up's days back).
const KEPT_DAYS: i64 = 7;

/// The columns an inserted state binds.
const INSERTED_COLUMNS: usize = 9;

/// States per INSERT: 900 bound parameters, well within SQLite's and PostgreSQL's limits.
const STATES_PER_STATEMENT: usize = 100;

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
        // A point's hundreds of states go in a few statements: one round trip to the store each.
        let mut tx = self.write_tx().await?;
        for chunk in states.chunks(STATES_PER_STATEMENT) {
            let rows: Vec<String> = (0..chunk.len())
                .map(|k| {
                    format!(
                        "({})",
                        placeholders(1 + k * INSERTED_COLUMNS, INSERTED_COLUMNS)
                    )
                })
                .collect();
            let sql = format!(
                "INSERT INTO twin_day_states (key_digest, owner, building_id, house_digest, day_start_s,
                     local_date, measurement_id, state, created_at)
                 VALUES {}
                 ON CONFLICT (owner, key_digest) DO NOTHING",
                rows.join(", ")
            );
            let created_at = now();
            let mut query = sqlx::query(&sql);
            for s in chunk {
                query = query
                    .bind(&s.key_digest)
                    .bind(owner.as_str())
                    .bind(&s.building_id)
                    .bind(&s.house_digest)
                    .bind(s.day_start_s)
                    .bind(s.local_date.to_string())
                    .bind(s.measurement_id.as_deref())
                    .bind(STANDARD.encode(&s.state))
                    .bind(created_at.clone());
            }
            query.execute(&mut *tx).await?;
            // Each building keeps the states of the week before its newest: one DELETE for the
            // buildings of the same newest day (a point's are all the same).
            let mut newest: HashMap<&str, i64> = HashMap::new();
            for s in chunk {
                let day = newest
                    .entry(s.building_id.as_str())
                    .or_insert(s.day_start_s);
                *day = (*day).max(s.day_start_s);
            }
            let mut by_day: std::collections::BTreeMap<i64, Vec<&str>> = Default::default();
            for (building, day) in newest {
                by_day.entry(day).or_default().push(building);
            }
            for (day, buildings) in by_day {
                let sql = format!(
                    "DELETE FROM twin_day_states WHERE owner = $1 AND day_start_s < $2
                         AND building_id IN ({})",
                    placeholders(3, buildings.len())
                );
                let mut query = sqlx::query(&sql)
                    .bind(owner.as_str())
                    .bind(day - KEPT_DAYS * 86_400);
                for b in buildings {
                    query = query.bind(b);
                }
                query.execute(&mut *tx).await?;
            }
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
