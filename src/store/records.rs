//! The business records: buildings, D-prognoses, FlexRequests with their answers,
//! offers and orders, each row carrying its owner.

use sqlx::Row;
use sqlx::any::AnyRow;

use super::{
    Assignment, BuildingInsert, FlexRequestRecords, Inserted, OrderInserted, Records, Store,
    StoreResult, decode, encode, now,
};
use chrono::NaiveDate;

use crate::domain::measurement::Measurement;
use crate::domain::owner::Owner;
use crate::domain::records::{
    Building, DPrognosis, FlexOffer, FlexOrder, FlexRequestAnswer, StoredFlexRequest,
};
use crate::domain::signals::SubmittedSignals;

fn building_of_row(row: &AnyRow) -> StoreResult<Building> {
    Ok(Building {
        id: row.try_get("id")?,
        name: row.try_get("name")?,
        congestion_point: row.try_get("congestion_point")?,
        time_zone: row.try_get("time_zone")?,
        bidding_zone: row.try_get("bidding_zone")?,
        weather_location: row.try_get("weather_location")?,
        parameters: decode(row.try_get("parameters")?)?,
        overrides: decode(row.try_get("overrides")?)?,
        policy: row.try_get("policy")?,
        comfort_min_c: row.try_get("comfort_min_c")?,
        comfort_max_c: row.try_get("comfort_max_c")?,
        ean: row.try_get("ean")?,
        created_at: row.try_get("created_at")?,
    })
}

/// A request as [`REQUEST_COLUMNS`] read it: its answer with the offer put back, which is
/// stored once, in `flex_offers` (answers stored before that carry their own copy).
fn stored_request(row: &AnyRow) -> StoreResult<StoredFlexRequest> {
    let mut answer: FlexRequestAnswer = decode(row.try_get("answer")?)?;
    if answer.offer.is_none() {
        let offer: Option<String> = row.try_get("offer")?;
        answer.offer = offer.as_deref().map(decode).transpose()?;
    }
    Ok(StoredFlexRequest {
        id: row.try_get("id")?,
        request: decode(row.try_get("request")?)?,
        answer,
    })
}

/// A stored request's columns for [`stored_request`], from `flex_requests r` with its offer.
const REQUEST_COLUMNS: &str =
    "SELECT r.id, r.request, r.answer, o.body AS offer FROM flex_requests r
     LEFT JOIN flex_offers o ON o.flex_request_id = r.id AND o.owner = r.owner";

/// The columns of a D-prognosis row bound per record, besides its `seq`.
const PROGNOSIS_COLUMNS: usize = 10;

/// D-prognoses per INSERT: at most 550 bound parameters.
const PROGNOSES_PER_STATEMENT: usize = 50;

impl Store {
    /// Inserts `ps` in the open transaction, a few statements for many (a point's hundreds,
    /// one round trip each). On SQLite each `seq` follows the table's highest, read once: the
    /// write transaction holds the file's lock until it commits.
    async fn insert_prognoses_in(
        &self,
        tx: &mut super::Transaction,
        owner: &Owner,
        ps: &[DPrognosis],
    ) -> StoreResult<()> {
        if ps.is_empty() {
            return Ok(());
        }
        let mut last_seq: Option<i64> = match self.backend() {
            super::Backend::Sqlite => Some(
                sqlx::query_scalar("SELECT COALESCE(MAX(seq), 0) FROM d_prognoses")
                    .fetch_one(&mut **tx)
                    .await?,
            ),
            super::Backend::Postgres => None,
        };
        let columns = PROGNOSIS_COLUMNS + usize::from(last_seq.is_some());
        for chunk in ps.chunks(PROGNOSES_PER_STATEMENT) {
            let rows: Vec<String> = (0..chunk.len())
                .map(|k| {
                    let first = 1 + k * columns;
                    let seq = match last_seq {
                        Some(_) => format!("${}", first + PROGNOSIS_COLUMNS),
                        None => self.next_seq("d_prognoses"),
                    };
                    format!("({}, {seq})", super::placeholders(first, PROGNOSIS_COLUMNS))
                })
                .collect();
            let sql = format!(
                "INSERT INTO d_prognoses (id, owner, building_id, period, isp_duration, time_zone, source, policy, body, created_at, seq)
                 VALUES {}",
                rows.join(", ")
            );
            let created_at = now();
            let mut query = sqlx::query(&sql);
            for p in chunk {
                query = query
                    .bind(&p.id)
                    .bind(owner.as_str())
                    .bind(&p.building_id)
                    .bind(p.period.to_string())
                    .bind(&p.isp_duration)
                    .bind(&p.time_zone)
                    .bind(p.source.as_str())
                    .bind(&p.policy)
                    .bind(encode(p)?)
                    .bind(created_at.clone());
                if let Some(seq) = last_seq.as_mut() {
                    *seq += 1;
                    query = query.bind(*seq);
                }
            }
            query.execute(&mut **tx).await?;
        }
        Ok(())
    }

    /// The JSON body of the owner's record `id`; `sql` selects `body` by `id` and `owner`.
    async fn owned_body<T: serde::de::DeserializeOwned>(
        &self,
        sql: &str,
        owner: &Owner,
        id: &str,
    ) -> StoreResult<Option<T>> {
        let text: Option<String> = sqlx::query_scalar(sql)
            .bind(id)
            .bind(owner.as_str())
            .fetch_optional(&self.pool)
            .await?;
        text.as_deref().map(decode).transpose()
    }
}

#[async_trait::async_trait]
impl Records for Store {
    async fn insert_building(
        &self,
        owner: &Owner,
        b: &Building,
        claim: bool,
    ) -> StoreResult<BuildingInsert> {
        // The claim, its check and the insert in a transaction that runs alone among those of its
        // congestion point, so that two accounts registering on one point at once (on any
        // replicas) cannot both get it.
        let mut tx = self
            .exclusive_tx(&format!("congestion point {}", b.congestion_point))
            .await?;
        if claim {
            sqlx::query(
                "INSERT INTO congestion_point_claims (congestion_point, owner, assigned_at)
                 VALUES ($1, $2, $3) ON CONFLICT (congestion_point) DO NOTHING",
            )
            .bind(&b.congestion_point)
            .bind(owner.as_str())
            .bind(now())
            .execute(&mut *tx)
            .await?;
        }
        let claimed_by: Option<String> = sqlx::query_scalar(
            "SELECT owner FROM congestion_point_claims WHERE congestion_point = $1",
        )
        .bind(&b.congestion_point)
        .fetch_optional(&mut *tx)
        .await?;
        match claimed_by {
            None => return Ok(BuildingInsert::NotAssigned),
            Some(o) if o != owner.as_str() => return Ok(BuildingInsert::AnotherAccounts),
            Some(_) => {}
        }
        sqlx::query(&format!(
            "INSERT INTO buildings (id, owner, name, congestion_point, time_zone, bidding_zone, weather_location, parameters, overrides, policy, comfort_min_c, comfort_max_c, created_at, ean, seq)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, {})",
            self.next_seq("buildings")
        ))
        .bind(&b.id)
        .bind(owner.as_str())
        .bind(&b.name)
        .bind(&b.congestion_point)
        .bind(&b.time_zone)
        .bind(&b.bidding_zone)
        .bind(&b.weather_location)
        .bind(encode(&b.parameters)?)
        .bind(encode(&b.overrides)?)
        .bind(&b.policy)
        .bind(b.comfort_min_c)
        .bind(b.comfort_max_c)
        .bind(&b.created_at)
        .bind(&b.ean)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(BuildingInsert::Inserted)
    }

    async fn assign_congestion_point(
        &self,
        congestion_point: &str,
        owner: &Owner,
    ) -> StoreResult<Assignment> {
        let mut tx = self
            .exclusive_tx(&format!("congestion point {congestion_point}"))
            .await?;
        let claimed: Option<(String, String)> = sqlx::query_as(
            "SELECT owner, assigned_at FROM congestion_point_claims WHERE congestion_point = $1",
        )
        .bind(congestion_point)
        .fetch_optional(&mut *tx)
        .await?;
        let outcome = match claimed {
            Some((o, at)) if o == owner.as_str() => Assignment::Unchanged(at),
            Some((o, _)) => Assignment::AnotherAccounts(o),
            None => {
                let at = now();
                sqlx::query(
                    "INSERT INTO congestion_point_claims (congestion_point, owner, assigned_at)
                     VALUES ($1, $2, $3)",
                )
                .bind(congestion_point)
                .bind(owner.as_str())
                .bind(&at)
                .execute(&mut *tx)
                .await?;
                Assignment::Assigned(at)
            }
        };
        tx.commit().await?;
        Ok(outcome)
    }

    async fn congestion_point_claims(&self) -> StoreResult<Vec<(String, String, String)>> {
        sqlx::query_as(
            "SELECT congestion_point, owner, assigned_at FROM congestion_point_claims
             ORDER BY congestion_point",
        )
        .fetch_all(&self.pool)
        .await
    }

    async fn update_building_settings(&self, owner: &Owner, b: &Building) -> StoreResult<bool> {
        let updated = sqlx::query(
            "UPDATE buildings SET policy = $1, comfort_min_c = $2, comfort_max_c = $3, weather_location = $4, ean = $5 WHERE id = $6 AND owner = $7",
        )
        .bind(&b.policy)
        .bind(b.comfort_min_c)
        .bind(b.comfort_max_c)
        .bind(&b.weather_location)
        .bind(&b.ean)
        .bind(&b.id)
        .bind(owner.as_str())
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(updated == 1)
    }

    async fn buildings_on_congestion_point(
        &self,
        owner: &Owner,
        congestion_point: &str,
    ) -> StoreResult<Vec<Building>> {
        let rows = sqlx::query(
            "SELECT * FROM buildings WHERE owner = $1 AND congestion_point = $2 ORDER BY seq",
        )
        .bind(owner.as_str())
        .bind(congestion_point)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(building_of_row).collect()
    }

    async fn building(&self, owner: &Owner, id: &str) -> StoreResult<Option<Building>> {
        let row = sqlx::query("SELECT * FROM buildings WHERE id = $1 AND owner = $2")
            .bind(id)
            .bind(owner.as_str())
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(building_of_row).transpose()
    }

    async fn buildings(
        &self,
        owner: &Owner,
        limit: i64,
        offset: i64,
    ) -> StoreResult<(Vec<Building>, i64)> {
        let rows =
            sqlx::query("SELECT * FROM buildings WHERE owner = $1 ORDER BY seq LIMIT $2 OFFSET $3")
                .bind(owner.as_str())
                .bind(limit)
                .bind(offset)
                .fetch_all(&self.pool)
                .await?;
        let total: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM buildings WHERE owner = $1")
            .bind(owner.as_str())
            .fetch_one(&self.pool)
            .await?;
        Ok((
            rows.iter().map(building_of_row).collect::<Result<_, _>>()?,
            total,
        ))
    }

    async fn building_on_congestion_point(
        &self,
        congestion_point: &str,
    ) -> StoreResult<Option<(Owner, String)>> {
        let row = sqlx::query(
            "SELECT owner, id FROM buildings WHERE congestion_point = $1 ORDER BY seq LIMIT 1",
        )
        .bind(congestion_point)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| {
            let owner =
                Owner::parse(r.try_get("owner")?).map_err(|e| sqlx::Error::Decode(e.into()))?;
            Ok((owner, r.try_get("id")?))
        })
        .transpose()
    }

    async fn building_by_ean(&self, owner: &Owner, ean: &str) -> StoreResult<Option<String>> {
        sqlx::query_scalar("SELECT id FROM buildings WHERE owner = $1 AND ean = $2")
            .bind(owner.as_str())
            .bind(ean)
            .fetch_optional(&self.pool)
            .await
    }

    async fn metered_buildings(
        &self,
        congestion_point: &str,
    ) -> StoreResult<Vec<(Owner, Building)>> {
        let rows = sqlx::query(
            "SELECT * FROM buildings WHERE congestion_point = $1 AND ean IS NOT NULL ORDER BY seq",
        )
        .bind(congestion_point)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let owner =
                    Owner::parse(r.try_get("owner")?).map_err(|e| sqlx::Error::Decode(e.into()))?;
                Ok((owner, building_of_row(r)?))
            })
            .collect()
    }

    async fn insert_prognosis(&self, owner: &Owner, p: &DPrognosis) -> StoreResult<()> {
        self.insert_prognoses(owner, std::slice::from_ref(p)).await
    }

    async fn insert_prognoses(&self, owner: &Owner, ps: &[DPrognosis]) -> StoreResult<()> {
        let mut tx = self.write_tx().await?;
        self.insert_prognoses_in(&mut tx, owner, ps).await?;
        tx.commit().await
    }

    async fn prognoses_between(
        &self,
        owner: &Owner,
        building_id: &str,
        (from, to): (NaiveDate, NaiveDate),
        limit: i64,
    ) -> StoreResult<Vec<DPrognosis>> {
        let bodies: Vec<String> = sqlx::query_scalar(
            "SELECT body FROM d_prognoses
             WHERE owner = $1 AND building_id = $2 AND period >= $3 AND period < $4
             ORDER BY period, created_at, seq LIMIT $5",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(from.to_string())
        .bind(to.to_string())
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        bodies.iter().map(|b| decode(b)).collect()
    }

    async fn prognosis(&self, owner: &Owner, id: &str) -> StoreResult<Option<DPrognosis>> {
        self.owned_body(
            "SELECT body FROM d_prognoses WHERE id = $1 AND owner = $2",
            owner,
            id,
        )
        .await
    }

    async fn prognoses_for_day(
        &self,
        owner: &Owner,
        building_id: &str,
        period: NaiveDate,
        isp_duration: &str,
    ) -> StoreResult<Vec<DPrognosis>> {
        let bodies: Vec<String> = sqlx::query_scalar(
            "SELECT body FROM d_prognoses
             WHERE owner = $1 AND building_id = $2 AND period = $3 AND isp_duration = $4
             ORDER BY created_at DESC, seq DESC LIMIT 50",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(period.to_string())
        .bind(isp_duration)
        .fetch_all(&self.pool)
        .await?;
        bodies.iter().map(|b| decode(b)).collect()
    }

    async fn flex_request(
        &self,
        owner: &Owner,
        id: &str,
    ) -> StoreResult<Option<StoredFlexRequest>> {
        let row = sqlx::query(&format!(
            "{REQUEST_COLUMNS} WHERE r.id = $1 AND r.owner = $2"
        ))
        .bind(id)
        .bind(owner.as_str())
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(stored_request).transpose()
    }

    async fn request_by_message(
        &self,
        owner: &Owner,
        sender: &str,
        message_id: &str,
    ) -> StoreResult<Option<StoredFlexRequest>> {
        let row = sqlx::query(&format!(
            "{REQUEST_COLUMNS} WHERE r.sender = $1 AND r.message_id = $2 AND r.owner = $3"
        ))
        .bind(sender)
        .bind(message_id)
        .bind(owner.as_str())
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(stored_request).transpose()
    }

    async fn insert_flex_request(
        &self,
        owner: &Owner,
        r: &FlexRequestRecords,
    ) -> StoreResult<Inserted> {
        let mut tx = self.write_tx().await?;
        self.insert_prognoses_in(&mut tx, owner, &r.new_prognoses)
            .await?;
        let result = if r.answer.accepted() {
            "Accepted"
        } else {
            "Rejected"
        };
        let inserted = sqlx::query(
            "INSERT INTO flex_requests (id, owner, sender, message_id, building_id, request, answer, result, created_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) ON CONFLICT (owner, sender, message_id) DO NOTHING",
        )
        .bind(&r.answer.id)
        .bind(owner.as_str())
        .bind(&r.sender)
        .bind(&r.request.message_id)
        .bind(&r.building_id)
        .bind(encode(&r.request)?)
        .bind(encode(&r.answer.without_offer())?)
        .bind(result)
        .bind(now())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if inserted == 0 {
            tx.rollback().await?;
            // Unique per owner: the conflict is this owner's own request (a concurrent copy).
            let existing = self
                .request_by_message(owner, &r.sender, &r.request.message_id)
                .await?
                .ok_or(sqlx::Error::RowNotFound)?;
            return Ok(Inserted::Duplicate(Box::new(existing)));
        }
        if let Some(offer) = &r.answer.offer {
            sqlx::query(
                "INSERT INTO flex_offers (id, owner, flex_request_id, d_prognosis_id, expiration_date_time, body, created_at)
                 VALUES ($1, $2, $3, $4, $5, $6, $7)",
            )
            .bind(&offer.id)
            .bind(owner.as_str())
            .bind(&r.answer.id)
            .bind(&offer.d_prognosis_id)
            .bind(offer.expiration_date_time.to_rfc3339())
            .bind(encode(offer)?)
            .bind(now())
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(Inserted::New)
    }

    async fn offer(&self, owner: &Owner, id: &str) -> StoreResult<Option<FlexOffer>> {
        self.owned_body(
            "SELECT body FROM flex_offers WHERE id = $1 AND owner = $2",
            owner,
            id,
        )
        .await
    }

    async fn insert_order(
        &self,
        owner: &Owner,
        order: &FlexOrder,
        period: chrono::NaiveDate,
        dispatch: &[crate::domain::dispatch::OptionDispatch],
    ) -> StoreResult<OrderInserted> {
        // The order and what it dispatches are written together or not at all.
        let mut tx = self.write_tx().await?;
        let rows = sqlx::query(
            "INSERT INTO flex_orders (id, owner, flex_offer_id, option_reference, order_reference, activation_factor, body, created_at, period)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9) ON CONFLICT (flex_offer_id) DO NOTHING",
        )
        .bind(&order.id)
        .bind(owner.as_str())
        .bind(&order.flex_offer_id)
        .bind(&order.option_reference)
        .bind(&order.order_reference)
        .bind(order.activation_factor)
        .bind(encode(order)?)
        .bind(now())
        .bind(period.to_string())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if rows == 1 {
            for d in dispatch {
                sqlx::query(
                    "INSERT INTO order_dispatch
                         (owner, order_id, building_id, starts_at, ends_at, dispatch)
                     VALUES ($1, $2, $3, $4, $5, $6)",
                )
                .bind(owner.as_str())
                .bind(&order.id)
                .bind(&d.building_id)
                .bind(super::timestamp(d.starts_at))
                .bind(super::timestamp(d.ends_at))
                .bind(encode(d)?)
                .execute(&mut *tx)
                .await?;
            }
            tx.commit().await?;
            return Ok(OrderInserted::New);
        }
        tx.rollback().await?;
        let taken = self
            .owned_body(
                "SELECT body FROM flex_orders WHERE flex_offer_id = $1 AND owner = $2",
                owner,
                &order.flex_offer_id,
            )
            .await?
            .ok_or(sqlx::Error::RowNotFound)?;
        Ok(OrderInserted::Taken(Box::new(taken)))
    }

    async fn upsert_measurement(
        &self,
        owner: &Owner,
        m: &Measurement,
    ) -> StoreResult<(String, bool)> {
        // A missing power is the literal NULL, in a statement text of its own, never a bound
        // NULL: sqlx 0.8.6's Any driver sends a NULL f64 as a float4 parameter (its NULL
        // mapping of `Real` and `Double` is swapped, transact-rs/sqlx#4284), PostgreSQL prepares
        // and caches the statement with that type, and the next measurement with a power on the
        // same connection is refused ("incorrect binary data format in bind parameter").
        let power = |n: usize| {
            if m.power_w.is_some() {
                format!("${n}")
            } else {
                "NULL".to_owned()
            }
        };
        // Samples of one building take turns, so the one read is the one replaced.
        let mut tx = self
            .exclusive_tx(&format!("samples:{}", m.building_id))
            .await?;
        let at = super::timestamp(m.measured_at);
        let stored: Option<String> = sqlx::query_scalar(
            "SELECT id FROM measurements WHERE owner = $1 AND building_id = $2 AND measured_at = $3",
        )
        .bind(owner.as_str())
        .bind(&m.building_id)
        .bind(&at)
        .fetch_optional(&mut *tx)
        .await?;
        let kept = match stored {
            Some(id) => {
                let sql = format!(
                    "UPDATE measurements SET indoor_c = $1, tank_c = $2, created_at = $3, power_w = {}
                     WHERE id = $4",
                    power(5)
                );
                let mut query = sqlx::query(&sql)
                    .bind(m.indoor_c)
                    .bind(m.tank_c)
                    .bind(&m.created_at)
                    .bind(&id);
                if let Some(power_w) = m.power_w {
                    query = query.bind(power_w);
                }
                query.execute(&mut *tx).await?;
                (id, false)
            }
            None => {
                let sql = format!(
                    "INSERT INTO measurements (id, owner, building_id, measured_at, indoor_c, tank_c, created_at, power_w)
                     VALUES ($1, $2, $3, $4, $5, $6, $7, {})",
                    power(8)
                );
                let mut query = sqlx::query(&sql)
                    .bind(&m.id)
                    .bind(owner.as_str())
                    .bind(&m.building_id)
                    .bind(&at)
                    .bind(m.indoor_c)
                    .bind(m.tank_c)
                    .bind(&m.created_at);
                if let Some(power_w) = m.power_w {
                    query = query.bind(power_w);
                }
                query.execute(&mut *tx).await?;
                (m.id.clone(), true)
            }
        };
        tx.commit().await?;
        Ok(kept)
    }

    async fn latest_measurements(
        &self,
        owner: &Owner,
        building_ids: &[&str],
        before: chrono::DateTime<chrono::Utc>,
    ) -> StoreResult<std::collections::HashMap<String, Measurement>> {
        let mut latest = std::collections::HashMap::new();
        for ids in building_ids.chunks(super::IDS_PER_STATEMENT) {
            // A building's samples have one instant each (the unique index), so the newest of a
            // building is the one row with its maximum; the index answers both.
            let listed = super::placeholders(3, ids.len());
            let sql = format!(
                "SELECT m.* FROM measurements m
                 JOIN (SELECT building_id, MAX(measured_at) AS latest FROM measurements
                       WHERE owner = $1 AND measured_at < $2 AND building_id IN ({listed})
                       GROUP BY building_id) l
                   ON m.building_id = l.building_id AND m.measured_at = l.latest
                 WHERE m.owner = $1"
            );
            let mut query = sqlx::query(&sql)
                .bind(owner.as_str())
                .bind(super::timestamp(before));
            for id in ids {
                query = query.bind(*id);
            }
            for row in query.fetch_all(&self.pool).await? {
                let m = super::history::measurement_of_row(&row)?;
                latest.insert(m.building_id.clone(), m);
            }
        }
        Ok(latest)
    }

    async fn put_signals(&self, owner: &Owner, s: &SubmittedSignals) -> StoreResult<bool> {
        let mut tx = self.write_tx().await?;
        let existed: Option<i64> = sqlx::query_scalar(
            "SELECT 1 FROM signals WHERE owner = $1 AND zone = $2 AND date = $3",
        )
        .bind(owner.as_str())
        .bind(&s.zone)
        .bind(s.date.to_string())
        .fetch_optional(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO signals (owner, zone, date, price_sek_per_kwh, co2_g_per_kwh, created_at, updated_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7)
             ON CONFLICT (owner, zone, date) DO UPDATE SET price_sek_per_kwh = excluded.price_sek_per_kwh,
                 co2_g_per_kwh = excluded.co2_g_per_kwh, updated_at = excluded.updated_at",
        )
        .bind(owner.as_str())
        .bind(&s.zone)
        .bind(s.date.to_string())
        .bind(encode(&s.price_sek_per_kwh)?)
        .bind(s.co2_g_per_kwh.as_ref().map(encode).transpose()?)
        .bind(&s.updated_at)
        .bind(&s.updated_at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(existed.is_none())
    }

    async fn submitted_signals(
        &self,
        owner: &Owner,
        zone: &str,
        first: NaiveDate,
        last: NaiveDate,
    ) -> StoreResult<Vec<SubmittedSignals>> {
        let rows = sqlx::query(
            "SELECT zone, date, price_sek_per_kwh, co2_g_per_kwh, updated_at FROM signals
             WHERE owner = $1 AND zone = $2 AND date BETWEEN $3 AND $4 ORDER BY date",
        )
        .bind(owner.as_str())
        .bind(zone)
        .bind(first.to_string())
        .bind(last.to_string())
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let date: String = r.try_get("date")?;
                Ok(SubmittedSignals {
                    zone: r.try_get("zone")?,
                    date: date
                        .parse()
                        .map_err(|e: chrono::ParseError| sqlx::Error::Decode(e.into()))?,
                    price_sek_per_kwh: decode(r.try_get("price_sek_per_kwh")?)?,
                    co2_g_per_kwh: r
                        .try_get::<Option<String>, _>("co2_g_per_kwh")?
                        .as_deref()
                        .map(decode)
                        .transpose()?,
                    updated_at: r.try_get("updated_at")?,
                })
            })
            .collect()
    }

    async fn order(&self, owner: &Owner, id: &str) -> StoreResult<Option<FlexOrder>> {
        self.owned_body(
            "SELECT body FROM flex_orders WHERE id = $1 AND owner = $2",
            owner,
            id,
        )
        .await
    }

    async fn orders_of_days(
        &self,
        owner: &Owner,
        from: chrono::NaiveDate,
        to: chrono::NaiveDate,
    ) -> StoreResult<Vec<FlexOrder>> {
        let bodies: Vec<String> = sqlx::query_scalar(
            "SELECT body FROM flex_orders WHERE owner = $1 AND period >= $2 AND period < $3
             ORDER BY period, id",
        )
        .bind(owner.as_str())
        .bind(from.to_string())
        .bind(to.to_string())
        .fetch_all(&self.pool)
        .await?;
        bodies.iter().map(|b| decode(b)).collect()
    }
}
