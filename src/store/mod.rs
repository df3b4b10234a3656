//! The SQLite store (sqlx): one file, migrated on open; every request's records written in one
//! transaction. Callers hand in and get back the domain's records; rows and JSON columns stay in
//! here.

use std::path::Path;
use std::str::FromStr;

use serde::Serialize;
use serde::de::DeserializeOwned;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};

use crate::domain::records::{
    Building, DPrognosis, FlexOffer, FlexOrder, FlexRequest, FlexRequestAnswer, StoredFlexRequest,
};

mod uftp;
pub use uftp::{NewUftpMessage, Participant, UftpMessage};

/// A JSON column of the store.
pub type Body = serde_json::Value;

/// What the store can fail with.
pub type StoreError = sqlx::Error;

#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

/// Everything one FlexRequest produces, written together: the request, its answer (with the
/// offer, if one was made) and a D-prognosis generated for it.
#[derive(Debug, Clone)]
pub struct FlexRequestRecords {
    pub sender: String,
    pub request: FlexRequest,
    pub answer: FlexRequestAnswer,
    pub generated_prognosis: Option<DPrognosis>,
}

/// Outcome of inserting a flex request.
pub enum Inserted {
    New,
    /// Another request with the same sender and message id got there first.
    Duplicate(Box<StoredFlexRequest>),
}

/// The records the use cases keep, whatever database holds them: the SQLite [`Store`] implements
/// it. Callers hand in and get back the domain's records; a duplicate FlexRequest message comes
/// back as [`Inserted::Duplicate`].
#[async_trait::async_trait]
pub trait Records: Send + Sync {
    async fn insert_building(&self, b: &Building) -> Result<(), StoreError>;
    async fn building(&self, id: &str) -> Result<Option<Building>, StoreError>;
    /// A page of buildings in registration order, and how many there are.
    async fn buildings(&self, limit: i64, offset: i64) -> Result<(Vec<Building>, i64), StoreError>;
    async fn insert_prognosis(&self, p: &DPrognosis) -> Result<(), StoreError>;
    async fn prognosis(&self, id: &str) -> Result<Option<DPrognosis>, StoreError>;
    async fn flex_request(&self, id: &str) -> Result<Option<StoredFlexRequest>, StoreError>;
    async fn request_by_message(
        &self,
        sender: &str,
        message_id: &str,
    ) -> Result<Option<StoredFlexRequest>, StoreError>;
    /// The request, its answer, its offer and a generated prognosis, in one transaction.
    async fn insert_flex_request(&self, r: &FlexRequestRecords) -> Result<Inserted, StoreError>;
    async fn offer(&self, id: &str) -> Result<Option<FlexOffer>, StoreError>;
    /// `Ok(false)` when the offer was already ordered.
    async fn insert_order(&self, order: &FlexOrder) -> Result<bool, StoreError>;
    async fn order(&self, id: &str) -> Result<Option<FlexOrder>, StoreError>;
}

fn now() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
}

fn decode<T: DeserializeOwned>(text: &str) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|e| sqlx::Error::Decode(Box::new(e)))
}

fn encode<T: Serialize>(value: &T) -> Result<String, StoreError> {
    serde_json::to_string(value).map_err(|e| sqlx::Error::Encode(Box::new(e)))
}

impl Store {
    /// Opens (creating if missing) and migrates the database file.
    pub async fn open(path: &Path) -> Result<Self, StoreError> {
        let options = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(std::time::Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(options)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Self { pool })
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    fn building_of_row(row: &sqlx::sqlite::SqliteRow) -> Result<Building, StoreError> {
        Ok(Building {
            id: row.try_get("id")?,
            name: row.try_get("name")?,
            congestion_point: row.try_get("congestion_point")?,
            time_zone: row.try_get("time_zone")?,
            parameters: decode(row.try_get("parameters")?)?,
            overrides: decode(row.try_get("overrides")?)?,
            created_at: row.try_get("created_at")?,
        })
    }

    async fn insert_prognosis_in(
        tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
        p: &DPrognosis,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO d_prognoses (id, building_id, period, isp_duration, time_zone, source, policy, body, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&p.id)
        .bind(&p.building_id)
        .bind(p.period.to_string())
        .bind(&p.isp_duration)
        .bind(&p.time_zone)
        .bind(p.source.as_str())
        .bind(&p.policy)
        .bind(encode(p)?)
        .bind(now())
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    async fn body_of<T: DeserializeOwned>(
        &self,
        sql: &str,
        id: &str,
    ) -> Result<Option<T>, StoreError> {
        let text: Option<String> = sqlx::query_scalar(sql)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        text.as_deref().map(decode).transpose()
    }

    fn stored_request(row: &sqlx::sqlite::SqliteRow) -> Result<StoredFlexRequest, StoreError> {
        Ok(StoredFlexRequest {
            id: row.try_get("id")?,
            request: decode(row.try_get("request")?)?,
            answer: decode(row.try_get("answer")?)?,
        })
    }
}

#[async_trait::async_trait]
impl Records for Store {
    async fn insert_building(&self, b: &Building) -> Result<(), StoreError> {
        sqlx::query(
            "INSERT INTO buildings (id, name, congestion_point, time_zone, parameters, overrides, created_at, seq)
             VALUES (?, ?, ?, ?, ?, ?, ?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM buildings))",
        )
        .bind(&b.id)
        .bind(&b.name)
        .bind(&b.congestion_point)
        .bind(&b.time_zone)
        .bind(encode(&b.parameters)?)
        .bind(encode(&b.overrides)?)
        .bind(&b.created_at)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    async fn building(&self, id: &str) -> Result<Option<Building>, StoreError> {
        let row = sqlx::query("SELECT * FROM buildings WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(Self::building_of_row).transpose()
    }

    /// A page of buildings in creation order, and the total count.
    async fn buildings(&self, limit: i64, offset: i64) -> Result<(Vec<Building>, i64), StoreError> {
        let rows = sqlx::query("SELECT * FROM buildings ORDER BY seq LIMIT ? OFFSET ?")
            .bind(limit)
            .bind(offset)
            .fetch_all(&self.pool)
            .await?;
        let total: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM buildings")
            .fetch_one(&self.pool)
            .await?;
        Ok((
            rows.iter()
                .map(Self::building_of_row)
                .collect::<Result<_, _>>()?,
            total,
        ))
    }

    async fn insert_prognosis(&self, p: &DPrognosis) -> Result<(), StoreError> {
        let mut tx = self.pool.begin().await?;
        Self::insert_prognosis_in(&mut tx, p).await?;
        tx.commit().await
    }

    async fn prognosis(&self, id: &str) -> Result<Option<DPrognosis>, StoreError> {
        self.body_of("SELECT body FROM d_prognoses WHERE id = ?", id)
            .await
    }

    async fn flex_request(&self, id: &str) -> Result<Option<StoredFlexRequest>, StoreError> {
        let row = sqlx::query("SELECT id, request, answer FROM flex_requests WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(Self::stored_request).transpose()
    }

    async fn request_by_message(
        &self,
        sender: &str,
        message_id: &str,
    ) -> Result<Option<StoredFlexRequest>, StoreError> {
        let row = sqlx::query(
            "SELECT id, request, answer FROM flex_requests WHERE sender = ? AND message_id = ?",
        )
        .bind(sender)
        .bind(message_id)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(Self::stored_request).transpose()
    }

    /// Writes a request, its answer, a generated prognosis and the offer in one transaction.
    async fn insert_flex_request(&self, r: &FlexRequestRecords) -> Result<Inserted, StoreError> {
        let mut tx = self.pool.begin().await?;
        if let Some(p) = &r.generated_prognosis {
            Self::insert_prognosis_in(&mut tx, p).await?;
        }
        let result = if r.answer.accepted() {
            "Accepted"
        } else {
            "Rejected"
        };
        let inserted = sqlx::query(
            "INSERT INTO flex_requests (id, sender, message_id, building_id, request, answer, result, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (sender, message_id) DO NOTHING",
        )
        .bind(&r.answer.id)
        .bind(&r.sender)
        .bind(&r.request.message_id)
        .bind(&r.request.building_id)
        .bind(encode(&r.request)?)
        .bind(encode(&r.answer)?)
        .bind(result)
        .bind(now())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if inserted == 0 {
            tx.rollback().await?;
            let existing = self
                .request_by_message(&r.sender, &r.request.message_id)
                .await?
                .ok_or(sqlx::Error::RowNotFound)?;
            return Ok(Inserted::Duplicate(Box::new(existing)));
        }
        if let Some(offer) = &r.answer.offer {
            sqlx::query(
                "INSERT INTO flex_offers (id, flex_request_id, d_prognosis_id, expiration_date_time, body, created_at)
                 VALUES (?, ?, ?, ?, ?, ?)",
            )
            .bind(&offer.id)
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

    async fn offer(&self, id: &str) -> Result<Option<FlexOffer>, StoreError> {
        self.body_of("SELECT body FROM flex_offers WHERE id = ?", id)
            .await
    }

    /// Inserts an order; `Ok(false)` when the offer was already ordered.
    async fn insert_order(&self, order: &FlexOrder) -> Result<bool, StoreError> {
        let rows = sqlx::query(
            "INSERT INTO flex_orders (id, flex_offer_id, option_reference, order_reference, activation_factor, body, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (flex_offer_id) DO NOTHING",
        )
        .bind(&order.id)
        .bind(&order.flex_offer_id)
        .bind(&order.option_reference)
        .bind(&order.order_reference)
        .bind(order.activation_factor)
        .bind(encode(order)?)
        .bind(now())
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    async fn order(&self, id: &str) -> Result<Option<FlexOrder>, StoreError> {
        self.body_of("SELECT body FROM flex_orders WHERE id = ?", id)
            .await
    }
}

/// A stored evaluation (without its pictures).
#[derive(Debug, Clone)]
pub struct EvaluationRow {
    pub id: String,
    pub building_id: String,
    pub spec: Body,
    pub status: String,
    pub progress: f64,
    pub error: Option<String>,
    pub results: Option<Body>,
}

/// What a finished evaluation stores.
pub struct EvaluationOutput {
    pub results: Body,
    pub report: String,
    pub kpis_csv: String,
    pub days_csv: String,
    pub plots: Vec<(String, String, Vec<u8>)>,
}

impl Store {
    pub async fn insert_evaluation(
        &self,
        id: &str,
        building_id: &str,
        spec: &Body,
    ) -> Result<(), sqlx::Error> {
        let t = now();
        sqlx::query(
            "INSERT INTO evaluations (id, building_id, spec, status, progress, created_at, updated_at)
             VALUES (?, ?, ?, 'queued', 0, ?, ?)",
        )
        .bind(id)
        .bind(building_id)
        .bind(spec.to_string())
        .bind(&t)
        .bind(&t)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Sets the status (and progress and error) of an evaluation that is not finished yet.
    pub async fn set_evaluation_status(
        &self,
        id: &str,
        status: &str,
        progress: f64,
        error: Option<&str>,
    ) -> Result<bool, sqlx::Error> {
        let rows = sqlx::query(
            "UPDATE evaluations SET status = ?, progress = ?, error = ?, updated_at = ?
             WHERE id = ? AND status IN ('queued', 'running')",
        )
        .bind(status)
        .bind(progress)
        .bind(error)
        .bind(now())
        .bind(id)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    /// Stores a finished evaluation's results and pictures in one transaction.
    pub async fn finish_evaluation(
        &self,
        id: &str,
        out: &EvaluationOutput,
    ) -> Result<bool, sqlx::Error> {
        let mut tx = self.pool.begin().await?;
        let rows = sqlx::query(
            "UPDATE evaluations SET status = 'done', progress = 1, results = ?, report = ?, kpis_csv = ?, days_csv = ?, updated_at = ?
             WHERE id = ? AND status = 'running'",
        )
        .bind(out.results.to_string())
        .bind(&out.report)
        .bind(&out.kpis_csv)
        .bind(&out.days_csv)
        .bind(now())
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if rows != 1 {
            tx.rollback().await?;
            return Ok(false);
        }
        for (name, format, bytes) in &out.plots {
            sqlx::query("INSERT INTO evaluation_plots (evaluation_id, name, format, bytes) VALUES (?, ?, ?, ?)")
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

    pub async fn evaluation(&self, id: &str) -> Result<Option<EvaluationRow>, sqlx::Error> {
        let row = sqlx::query("SELECT id, building_id, spec, status, progress, error, results FROM evaluations WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| {
            Ok(EvaluationRow {
                id: r.try_get("id")?,
                building_id: r.try_get("building_id")?,
                spec: decode(r.try_get("spec")?)?,
                status: r.try_get("status")?,
                progress: r.try_get("progress")?,
                error: r.try_get("error")?,
                results: r
                    .try_get::<Option<String>, _>("results")?
                    .as_deref()
                    .map(decode)
                    .transpose()?,
            })
        })
        .transpose()
    }

    /// A finished evaluation's text artefact: `report`, `kpis_csv` or `days_csv`.
    pub async fn evaluation_text(
        &self,
        id: &str,
        column: &str,
    ) -> Result<Option<String>, sqlx::Error> {
        let sql = match column {
            "report" => "SELECT report FROM evaluations WHERE id = ?",
            "kpis_csv" => "SELECT kpis_csv FROM evaluations WHERE id = ?",
            _ => "SELECT days_csv FROM evaluations WHERE id = ?",
        };
        let v: Option<Option<String>> = sqlx::query_scalar(sql)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        Ok(v.flatten())
    }

    pub async fn evaluation_plot(
        &self,
        id: &str,
        name: &str,
        format: &str,
    ) -> Result<Option<Vec<u8>>, sqlx::Error> {
        sqlx::query_scalar("SELECT bytes FROM evaluation_plots WHERE evaluation_id = ? AND name = ? AND format = ?")
            .bind(id)
            .bind(name)
            .bind(format)
            .fetch_optional(&self.pool)
            .await
    }

    /// Jobs never survive a restart: those left queued or running are marked failed.
    pub async fn fail_unfinished_evaluations(&self) -> Result<u64, sqlx::Error> {
        Ok(sqlx::query(
            "UPDATE evaluations SET status = 'failed', error = 'interrupted: the server restarted', updated_at = ?
             WHERE status IN ('queued', 'running')",
        )
        .bind(now())
        .execute(&self.pool)
        .await?
        .rows_affected())
    }
}
