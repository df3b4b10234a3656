//! The SQLite store (sqlx): one file, migrated on open; every request's records written in one
//! transaction. Bodies are stored as the JSON the API returns, so a read gives back exactly what
//! was answered.

use std::path::Path;
use std::str::FromStr;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};

mod uftp;
pub use uftp::{NewUftpMessage, Participant, UftpMessage};

/// A stored record: id and JSON body.
pub type Body = serde_json::Value;

#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
}

/// A flex-request row looked up by its message id.
#[derive(Debug, Clone)]
pub struct StoredRequest {
    pub id: String,
    pub request: Body,
    pub answer: Body,
}

/// Everything one FlexRequest produces, written together.
#[derive(Debug, Clone)]
pub struct FlexRequestRecords {
    pub request_id: String,
    pub sender: String,
    pub message_id: String,
    pub building_id: String,
    pub request: Body,
    pub answer: Body,
    pub result: String,
    /// A D-prognosis generated for it, if any: (id, building, period, isp_duration, tz, policy, body).
    pub generated_prognosis: Option<PrognosisRecord>,
    /// The offer: (id, d_prognosis_id, expiration, body).
    pub offer: Option<(String, String, String, Body)>,
}

#[derive(Debug, Clone)]
pub struct PrognosisRecord {
    pub id: String,
    pub building_id: String,
    pub period: String,
    pub isp_duration: String,
    pub time_zone: String,
    pub source: &'static str,
    pub policy: Option<String>,
    pub body: Body,
}

/// Outcome of inserting a flex request.
pub enum Inserted {
    New,
    /// Another request with the same sender and message id got there first.
    Duplicate(StoredRequest),
}

fn now() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
}

fn json(text: String) -> Result<Body, sqlx::Error> {
    serde_json::from_str(&text).map_err(|e| sqlx::Error::Decode(Box::new(e)))
}

impl Store {
    /// Opens (creating if missing) and migrates the database file.
    pub async fn open(path: &Path) -> Result<Self, sqlx::Error> {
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

    pub async fn insert_building(
        &self,
        id: &str,
        body: &Body,
        overrides: &Body,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "INSERT INTO buildings (id, name, congestion_point, time_zone, parameters, overrides, created_at, seq)
             VALUES (?, ?, ?, ?, ?, ?, ?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM buildings))",
        )
        .bind(id)
        .bind(body["name"].as_str())
        .bind(body["congestion_point"].as_str())
        .bind(body["time_zone"].as_str())
        .bind(body["parameters"].to_string())
        .bind(overrides.to_string())
        .bind(body["created_at"].as_str())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    fn building_body(row: &sqlx::sqlite::SqliteRow) -> Result<Body, sqlx::Error> {
        Ok(serde_json::json!({
            "id": row.try_get::<String, _>("id")?,
            "name": row.try_get::<String, _>("name")?,
            "congestion_point": row.try_get::<String, _>("congestion_point")?,
            "time_zone": row.try_get::<String, _>("time_zone")?,
            "parameters": json(row.try_get("parameters")?)?,
            "overrides": json(row.try_get("overrides")?)?,
            "created_at": row.try_get::<String, _>("created_at")?,
        }))
    }

    pub async fn building(&self, id: &str) -> Result<Option<Body>, sqlx::Error> {
        let row = sqlx::query("SELECT * FROM buildings WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(Self::building_body).transpose()
    }

    /// A page of buildings in creation order, and the total count.
    pub async fn buildings(
        &self,
        limit: i64,
        offset: i64,
    ) -> Result<(Vec<Body>, i64), sqlx::Error> {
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
                .map(Self::building_body)
                .collect::<Result<_, _>>()?,
            total,
        ))
    }

    async fn insert_prognosis_in(
        tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
        p: &PrognosisRecord,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "INSERT INTO d_prognoses (id, building_id, period, isp_duration, time_zone, source, policy, body, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&p.id)
        .bind(&p.building_id)
        .bind(&p.period)
        .bind(&p.isp_duration)
        .bind(&p.time_zone)
        .bind(p.source)
        .bind(&p.policy)
        .bind(p.body.to_string())
        .bind(now())
        .execute(&mut **tx)
        .await?;
        Ok(())
    }

    pub async fn insert_prognosis(&self, p: &PrognosisRecord) -> Result<(), sqlx::Error> {
        let mut tx = self.pool.begin().await?;
        Self::insert_prognosis_in(&mut tx, p).await?;
        tx.commit().await
    }

    async fn body_of(&self, sql: &str, id: &str) -> Result<Option<Body>, sqlx::Error> {
        let text: Option<String> = sqlx::query_scalar(sql)
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        text.map(json).transpose()
    }

    pub async fn prognosis(&self, id: &str) -> Result<Option<Body>, sqlx::Error> {
        self.body_of("SELECT body FROM d_prognoses WHERE id = ?", id)
            .await
    }

    pub async fn flex_request(&self, id: &str) -> Result<Option<Body>, sqlx::Error> {
        let row = sqlx::query("SELECT request, answer FROM flex_requests WHERE id = ?")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.map(|r| {
            Ok(serde_json::json!({
                "id": id,
                "request": json(r.try_get("request")?)?,
                "answer": json(r.try_get("answer")?)?,
            }))
        })
        .transpose()
    }

    pub async fn request_by_message(
        &self,
        sender: &str,
        message_id: &str,
    ) -> Result<Option<StoredRequest>, sqlx::Error> {
        let row = sqlx::query(
            "SELECT id, request, answer FROM flex_requests WHERE sender = ? AND message_id = ?",
        )
        .bind(sender)
        .bind(message_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| {
            Ok(StoredRequest {
                id: r.try_get("id")?,
                request: json(r.try_get("request")?)?,
                answer: json(r.try_get("answer")?)?,
            })
        })
        .transpose()
    }

    /// Writes a request, its answer, a generated prognosis and the offer in one transaction.
    pub async fn insert_flex_request(
        &self,
        r: &FlexRequestRecords,
    ) -> Result<Inserted, sqlx::Error> {
        let mut tx = self.pool.begin().await?;
        if let Some(p) = &r.generated_prognosis {
            Self::insert_prognosis_in(&mut tx, p).await?;
        }
        let inserted = sqlx::query(
            "INSERT INTO flex_requests (id, sender, message_id, building_id, request, answer, result, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (sender, message_id) DO NOTHING",
        )
        .bind(&r.request_id)
        .bind(&r.sender)
        .bind(&r.message_id)
        .bind(&r.building_id)
        .bind(r.request.to_string())
        .bind(r.answer.to_string())
        .bind(&r.result)
        .bind(now())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if inserted == 0 {
            tx.rollback().await?;
            let existing = self
                .request_by_message(&r.sender, &r.message_id)
                .await?
                .ok_or(sqlx::Error::RowNotFound)?;
            return Ok(Inserted::Duplicate(existing));
        }
        if let Some((id, prognosis_id, expiration, body)) = &r.offer {
            sqlx::query(
                "INSERT INTO flex_offers (id, flex_request_id, d_prognosis_id, expiration_date_time, body, created_at)
                 VALUES (?, ?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(&r.request_id)
            .bind(prognosis_id)
            .bind(expiration)
            .bind(body.to_string())
            .bind(now())
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(Inserted::New)
    }

    pub async fn offer(&self, id: &str) -> Result<Option<Body>, sqlx::Error> {
        self.body_of("SELECT body FROM flex_offers WHERE id = ?", id)
            .await
    }

    /// Inserts an order; `Ok(false)` when the offer was already ordered.
    pub async fn insert_order(
        &self,
        id: &str,
        offer_id: &str,
        option_reference: &str,
        order_reference: &str,
        activation_factor: f64,
        body: &Body,
    ) -> Result<bool, sqlx::Error> {
        let rows = sqlx::query(
            "INSERT INTO flex_orders (id, flex_offer_id, option_reference, order_reference, activation_factor, body, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (flex_offer_id) DO NOTHING",
        )
        .bind(id)
        .bind(offer_id)
        .bind(option_reference)
        .bind(order_reference)
        .bind(activation_factor)
        .bind(body.to_string())
        .bind(now())
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    pub async fn order(&self, id: &str) -> Result<Option<Body>, sqlx::Error> {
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
                spec: json(r.try_get("spec")?)?,
                status: r.try_get("status")?,
                progress: r.try_get("progress")?,
                error: r.try_get("error")?,
                results: r
                    .try_get::<Option<String>, _>("results")?
                    .map(json)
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
