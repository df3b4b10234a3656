//! The UFTP tables: the participant registry and the message log, which is also the outbox.

use serde::Serialize;
use utoipa::ToSchema;

use super::{Store, now};

/// A participant heatflex trades with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, sqlx::FromRow, ToSchema)]
pub struct Participant {
    pub domain: String,
    /// `AGR`, `CRO` or `DSO`.
    pub role: String,
    /// Base64 Ed25519 public key (32 bytes).
    pub public_key: String,
    /// URL their messages are POSTed to.
    pub endpoint: String,
    pub created_at: String,
    pub updated_at: String,
}

/// A UFTP message received or sent, with its delivery and answer.
#[derive(Debug, Clone, Serialize, sqlx::FromRow, ToSchema)]
pub struct UftpMessage {
    pub seq: i64,
    /// `in` or `out`.
    pub direction: String,
    pub peer_domain: String,
    pub peer_role: String,
    pub message_type: String,
    pub message_id: String,
    pub conversation_id: String,
    /// The message this one answers or refers to.
    pub reference_message_id: Option<String>,
    /// heatflex's record: the D-prognosis, offer or order id.
    pub record_id: Option<String>,
    pub congestion_point: Option<String>,
    pub period: Option<String>,
    pub isp_duration: Option<String>,
    /// The inner payload exactly as signed.
    pub xml: String,
    /// in: `received`, `processed`; out: `pending`, `delivered`, `failed`.
    pub status: String,
    /// in: heatflex's answer; out: the peer's answer.
    pub result: Option<String>,
    pub rejection_reason: Option<String>,
    pub attempts: i64,
    pub next_attempt_at: Option<String>,
    pub last_error: Option<String>,
    pub created_at: String,
    pub delivered_at: Option<String>,
}

/// A message to log.
#[derive(Debug, Clone, Default)]
pub struct NewUftpMessage {
    pub peer_domain: String,
    pub peer_role: String,
    pub message_type: String,
    pub message_id: String,
    pub conversation_id: String,
    pub reference_message_id: Option<String>,
    pub record_id: Option<String>,
    pub congestion_point: Option<String>,
    pub period: Option<String>,
    pub isp_duration: Option<String>,
    pub xml: String,
}

impl Store {
    /// Creates or replaces a participant; `true` when it is new.
    pub async fn upsert_participant(
        &self,
        domain: &str,
        role: &str,
        public_key: &str,
        endpoint: &str,
    ) -> Result<bool, sqlx::Error> {
        let mut tx = self.pool.begin().await?;
        let existed: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM participants WHERE domain = ? AND role = ?")
                .bind(domain)
                .bind(role)
                .fetch_optional(&mut *tx)
                .await?;
        let at = now();
        sqlx::query(
            "INSERT INTO participants (domain, role, public_key, endpoint, created_at, updated_at)
             VALUES (?, ?, ?, ?, ?, ?)
             ON CONFLICT (domain, role) DO UPDATE SET public_key = excluded.public_key,
                 endpoint = excluded.endpoint, updated_at = excluded.updated_at",
        )
        .bind(domain)
        .bind(role)
        .bind(public_key)
        .bind(endpoint)
        .bind(&at)
        .bind(&at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(existed.is_none())
    }

    pub async fn participant(
        &self,
        domain: &str,
        role: &str,
    ) -> Result<Option<Participant>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM participants WHERE domain = ? AND role = ?")
            .bind(domain)
            .bind(role)
            .fetch_optional(&self.pool)
            .await
    }

    pub async fn participants(&self) -> Result<Vec<Participant>, sqlx::Error> {
        sqlx::query_as("SELECT * FROM participants ORDER BY domain, role")
            .fetch_all(&self.pool)
            .await
    }

    pub async fn delete_participant(&self, domain: &str, role: &str) -> Result<bool, sqlx::Error> {
        let rows = sqlx::query("DELETE FROM participants WHERE domain = ? AND role = ?")
            .bind(domain)
            .bind(role)
            .execute(&self.pool)
            .await?
            .rows_affected();
        Ok(rows == 1)
    }

    async fn insert_message(
        &self,
        direction: &str,
        status: &str,
        m: &NewUftpMessage,
    ) -> Result<Option<i64>, sqlx::Error> {
        let at = now();
        let seq: Option<i64> = sqlx::query_scalar(
            "INSERT INTO uftp_messages (direction, peer_domain, peer_role, message_type, message_id,
                 conversation_id, reference_message_id, record_id, congestion_point, period,
                 isp_duration, xml, status, next_attempt_at, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
             ON CONFLICT (direction, peer_domain, message_id) DO NOTHING RETURNING seq",
        )
        .bind(direction)
        .bind(&m.peer_domain)
        .bind(&m.peer_role)
        .bind(&m.message_type)
        .bind(&m.message_id)
        .bind(&m.conversation_id)
        .bind(&m.reference_message_id)
        .bind(&m.record_id)
        .bind(&m.congestion_point)
        .bind(&m.period)
        .bind(&m.isp_duration)
        .bind(&m.xml)
        .bind(status)
        .bind((direction == "out").then(|| at.clone()))
        .bind(&at)
        .fetch_optional(&self.pool)
        .await?;
        Ok(seq)
    }

    /// Logs a received message; `None` when the sender already sent this MessageID.
    pub async fn insert_inbound(&self, m: &NewUftpMessage) -> Result<Option<i64>, sqlx::Error> {
        self.insert_message("in", "received", m).await
    }

    /// Queues a message for delivery.
    pub async fn enqueue_outbound(&self, m: &NewUftpMessage) -> Result<i64, sqlx::Error> {
        self.insert_message("out", "pending", m)
            .await?
            .ok_or(sqlx::Error::RowNotFound)
    }

    /// Records heatflex's answer to a received message.
    pub async fn finish_inbound(
        &self,
        seq: i64,
        result: Option<&str>,
        reason: Option<&str>,
        record_id: Option<&str>,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "UPDATE uftp_messages SET status = 'processed', result = ?, rejection_reason = ?,
                 record_id = COALESCE(?, record_id) WHERE seq = ?",
        )
        .bind(result)
        .bind(reason)
        .bind(record_id)
        .bind(seq)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Received messages whose processing did not finish (the service stopped first).
    pub async fn unprocessed_inbound(&self) -> Result<Vec<UftpMessage>, sqlx::Error> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages WHERE direction = 'in' AND status = 'received' ORDER BY seq",
        )
        .fetch_all(&self.pool)
        .await
    }

    /// The oldest pending message of each peer: delivery is in order per peer.
    pub async fn outbox_heads(&self) -> Result<Vec<UftpMessage>, sqlx::Error> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages m WHERE direction = 'out' AND status = 'pending'
               AND seq = (SELECT MIN(seq) FROM uftp_messages o WHERE o.direction = 'out'
                          AND o.status = 'pending' AND o.peer_domain = m.peer_domain
                          AND o.peer_role = m.peer_role)
             ORDER BY seq",
        )
        .fetch_all(&self.pool)
        .await
    }

    pub async fn delivered(&self, seq: i64) -> Result<(), sqlx::Error> {
        sqlx::query(
            "UPDATE uftp_messages SET status = 'delivered', attempts = attempts + 1,
                 delivered_at = ?, next_attempt_at = NULL, last_error = NULL WHERE seq = ?",
        )
        .bind(now())
        .bind(seq)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// A failed attempt: retried at `next_attempt_at`, or given up when that is `None`.
    pub async fn delivery_failed(
        &self,
        seq: i64,
        error: &str,
        next_attempt_at: Option<&str>,
    ) -> Result<(), sqlx::Error> {
        sqlx::query(
            "UPDATE uftp_messages SET attempts = attempts + 1, last_error = ?,
                 next_attempt_at = ?, status = CASE WHEN ? IS NULL THEN 'failed' ELSE status END
             WHERE seq = ?",
        )
        .bind(error)
        .bind(next_attempt_at)
        .bind(next_attempt_at)
        .bind(seq)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// A message heatflex sent to `peer`, by its MessageID.
    pub async fn sent_message(
        &self,
        peer_domain: &str,
        message_id: &str,
    ) -> Result<Option<UftpMessage>, sqlx::Error> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages WHERE direction = 'out' AND peer_domain = ? AND message_id = ?",
        )
        .bind(peer_domain)
        .bind(message_id)
        .fetch_optional(&self.pool)
        .await
    }

    /// Stores a peer's answer to a message heatflex sent; `false` if no such message.
    pub async fn record_peer_answer(
        &self,
        peer_domain: &str,
        message_id: &str,
        result: &str,
        reason: Option<&str>,
    ) -> Result<bool, sqlx::Error> {
        let rows = sqlx::query(
            "UPDATE uftp_messages SET result = ?, rejection_reason = ?
             WHERE direction = 'out' AND peer_domain = ? AND message_id = ?",
        )
        .bind(result)
        .bind(reason)
        .bind(peer_domain)
        .bind(message_id)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    /// The latest D-Prognosis sent to `peer` for a congestion point, day and ISP duration.
    pub async fn prognosis_sent(
        &self,
        peer_domain: &str,
        congestion_point: &str,
        period: &str,
        isp_duration: &str,
    ) -> Result<Option<UftpMessage>, sqlx::Error> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages WHERE direction = 'out' AND message_type = 'D-Prognosis'
               AND peer_domain = ? AND congestion_point = ? AND period = ? AND isp_duration = ?
             ORDER BY seq DESC LIMIT 1",
        )
        .bind(peer_domain)
        .bind(congestion_point)
        .bind(period)
        .bind(isp_duration)
        .fetch_optional(&self.pool)
        .await
    }

    /// Messages in order, optionally of one conversation.
    pub async fn uftp_messages(
        &self,
        conversation_id: Option<&str>,
        limit: i64,
        offset: i64,
    ) -> Result<Vec<UftpMessage>, sqlx::Error> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages WHERE (?1 IS NULL OR conversation_id = ?1)
             ORDER BY seq LIMIT ?2 OFFSET ?3",
        )
        .bind(conversation_id)
        .bind(limit)
        .bind(offset)
        .fetch_all(&self.pool)
        .await
    }

    /// The oldest building of a congestion point.
    pub async fn building_of_congestion_point(
        &self,
        congestion_point: &str,
    ) -> Result<Option<String>, sqlx::Error> {
        sqlx::query_scalar(
            "SELECT id FROM buildings WHERE congestion_point = ? ORDER BY seq LIMIT 1",
        )
        .bind(congestion_point)
        .fetch_optional(&self.pool)
        .await
    }
}
