//! The UFTP tables: the participant registry and the message log, which is also the
//! outbox, claimed per peer.

use sqlx::Row;
use sqlx::any::AnyRow;

use super::{InboundAnswer, Store, StoreError, UftpLog, now};
use crate::domain::Owner;
use crate::domain::jobs::Lease;
use crate::domain::metering::MeteringSent;
use crate::domain::participant::ParticipantEntry;
use crate::domain::uftp_log::{NewUftpMessage, Participant, UftpMessage};

impl<'r> sqlx::FromRow<'r, AnyRow> for Participant {
    fn from_row(r: &'r AnyRow) -> Result<Self, StoreError> {
        Ok(Self {
            domain: r.try_get("domain")?,
            role: r.try_get("role")?,
            public_key: r.try_get("public_key")?,
            endpoint: r.try_get("endpoint")?,
            congestion_points: super::decode(&r.try_get::<String, _>("congestion_points")?)?,
            time_zone: r.try_get("time_zone")?,
            isp_duration: r.try_get("isp_duration")?,
            created_at: r.try_get("created_at")?,
            updated_at: r.try_get("updated_at")?,
        })
    }
}

impl<'r> sqlx::FromRow<'r, AnyRow> for UftpMessage {
    fn from_row(r: &'r AnyRow) -> Result<Self, StoreError> {
        Ok(Self {
            seq: r.try_get("seq")?,
            direction: r.try_get("direction")?,
            peer_domain: r.try_get("peer_domain")?,
            peer_role: r.try_get("peer_role")?,
            message_type: r.try_get("message_type")?,
            message_id: r.try_get("message_id")?,
            conversation_id: r.try_get("conversation_id")?,
            reference_message_id: r.try_get("reference_message_id")?,
            record_id: r.try_get("record_id")?,
            congestion_point: r.try_get("congestion_point")?,
            period: r.try_get("period")?,
            isp_duration: r.try_get("isp_duration")?,
            xml: r.try_get("xml")?,
            status: r.try_get("status")?,
            result: r.try_get("result")?,
            rejection_reason: r.try_get("rejection_reason")?,
            attempts: r.try_get("attempts")?,
            next_attempt_at: r.try_get("next_attempt_at")?,
            last_error: r.try_get("last_error")?,
            created_at: r.try_get("created_at")?,
            delivered_at: r.try_get("delivered_at")?,
        })
    }
}

impl Store {
    async fn insert_message<'e, E: sqlx::Executor<'e, Database = sqlx::Any>>(
        &self,
        executor: E,
        direction: &str,
        status: &str,
        m: &NewUftpMessage,
        lease: Option<&Lease>,
    ) -> Result<Option<i64>, StoreError> {
        let at = now();
        let seq: Option<i64> = sqlx::query_scalar(
            "INSERT INTO uftp_messages (direction, peer_domain, peer_role, message_type, message_id,
                 conversation_id, reference_message_id, record_id, congestion_point, period,
                 isp_duration, xml, status, next_attempt_at, created_at, lease_owner, lease_until)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17)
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
        // An outbound message is first due now, on the service's clock as its retries are.
        .bind((direction == "out").then(|| self.clock_now()))
        .bind(&at)
        .bind(lease.map(|l| l.holder.as_str()))
        .bind(lease.map(|l| self.lease_end(l)))
        .fetch_optional(executor)
        .await?;
        Ok(seq)
    }
}

#[async_trait::async_trait]
impl UftpLog for Store {
    /// Creates or replaces a participant; `true` when it is new.
    async fn upsert_participant(&self, p: &ParticipantEntry) -> Result<bool, StoreError> {
        let mut tx = self.write_tx().await?;
        let existed: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM participants WHERE domain = $1 AND role = $2")
                .bind(&p.domain)
                .bind(&p.role)
                .fetch_optional(&mut *tx)
                .await?;
        let at = now();
        sqlx::query(
            "INSERT INTO participants (domain, role, public_key, endpoint, created_at, updated_at,
                 congestion_points, time_zone, isp_duration)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)
             ON CONFLICT (domain, role) DO UPDATE SET public_key = excluded.public_key,
                 endpoint = excluded.endpoint, updated_at = excluded.updated_at,
                 congestion_points = excluded.congestion_points,
                 time_zone = excluded.time_zone, isp_duration = excluded.isp_duration",
        )
        .bind(&p.domain)
        .bind(&p.role)
        .bind(&p.public_key)
        .bind(&p.endpoint)
        .bind(&at)
        .bind(&at)
        .bind(super::encode(&p.congestion_points)?)
        .bind(&p.time_zone)
        .bind(&p.isp_duration)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(existed.is_none())
    }

    async fn participant(
        &self,
        domain: &str,
        role: &str,
    ) -> Result<Option<Participant>, StoreError> {
        sqlx::query_as("SELECT * FROM participants WHERE domain = $1 AND role = $2")
            .bind(domain)
            .bind(role)
            .fetch_optional(&self.pool)
            .await
    }

    async fn participants(&self) -> Result<Vec<Participant>, StoreError> {
        sqlx::query_as("SELECT * FROM participants ORDER BY domain, role")
            .fetch_all(&self.pool)
            .await
    }

    async fn set_settlement_contract(
        &self,
        domain: &str,
        role: &str,
        contract: &str,
    ) -> Result<bool, StoreError> {
        let rows = sqlx::query(
            "UPDATE participants SET settlement_contract = $1, updated_at = $2
             WHERE domain = $3 AND role = $4",
        )
        .bind(contract)
        .bind(now())
        .bind(domain)
        .bind(role)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    async fn settlement_contract(
        &self,
        domain: &str,
        role: &str,
    ) -> Result<Option<String>, StoreError> {
        let contract: Option<Option<String>> = sqlx::query_scalar(
            "SELECT settlement_contract FROM participants WHERE domain = $1 AND role = $2",
        )
        .bind(domain)
        .bind(role)
        .fetch_optional(&self.pool)
        .await?;
        Ok(contract.flatten())
    }

    async fn delete_participant(&self, domain: &str, role: &str) -> Result<bool, StoreError> {
        let rows = sqlx::query("DELETE FROM participants WHERE domain = $1 AND role = $2")
            .bind(domain)
            .bind(role)
            .execute(&self.pool)
            .await?
            .rows_affected();
        Ok(rows == 1)
    }

    async fn insert_inbound(
        &self,
        m: &NewUftpMessage,
        lease: &Lease,
    ) -> Result<Option<i64>, StoreError> {
        self.insert_message(&self.pool, "in", "received", m, Some(lease))
            .await
    }

    /// Queues a message for delivery, once per MessageID and peer.
    async fn enqueue_outbound(&self, m: &NewUftpMessage) -> Result<Option<i64>, StoreError> {
        self.insert_message(&self.pool, "out", "pending", m, None)
            .await
    }

    async fn renew_inbound(&self, seq: i64, lease: &Lease) -> Result<bool, StoreError> {
        let rows = sqlx::query(
            "UPDATE uftp_messages SET lease_until = $1
             WHERE seq = $2 AND lease_owner = $3 AND status = 'received'",
        )
        .bind(self.lease_end(lease))
        .bind(seq)
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    /// Records heatflex's answer to a received message, by the lease's holder only.
    async fn finish_inbound(
        &self,
        seq: i64,
        lease: &Lease,
        answer: InboundAnswer<'_>,
    ) -> Result<bool, StoreError> {
        let rows = sqlx::query(
            "UPDATE uftp_messages SET status = 'processed', result = $1, rejection_reason = $2,
                 record_id = COALESCE($3, record_id), lease_owner = NULL, lease_until = NULL
             WHERE seq = $4 AND lease_owner = $5 AND status = 'received'",
        )
        .bind(answer.result)
        .bind(answer.reason)
        .bind(answer.record_id)
        .bind(seq)
        .bind(&lease.holder)
        .execute(&self.pool)
        .await?
        .rows_affected();
        Ok(rows == 1)
    }

    async fn claim_inbound(&self, lease: &Lease) -> Result<Vec<UftpMessage>, StoreError> {
        // One statement: on PostgreSQL a replica claiming at the same time waits for the rows
        // this one updates, then finds their leases current and leaves them.
        let t = self.clock_now();
        let mut claimed: Vec<UftpMessage> = sqlx::query_as(
            "UPDATE uftp_messages SET lease_owner = $1, lease_until = $2
             WHERE direction = 'in' AND status = 'received' AND (lease_until IS NULL OR lease_until < $3)
             RETURNING *",
        )
        .bind(&lease.holder)
        .bind(self.lease_end(lease))
        .bind(&t)
        .fetch_all(&self.pool)
        .await?;
        claimed.sort_by_key(|m| m.seq);
        Ok(claimed)
    }

    async fn outbox_depth(&self) -> Result<i64, StoreError> {
        Ok(sqlx::query_scalar(
            "SELECT COUNT(*) FROM uftp_messages WHERE direction = 'out' AND status = 'pending'",
        )
        .fetch_one(&self.pool)
        .await?)
    }

    async fn claim_outbox(&self, lease: &Lease) -> Result<Vec<UftpMessage>, StoreError> {
        let t = self.clock_now();
        // Claims run one at a time across replicas: each takes and releases several peers' leases,
        // and two claims interleaving could each wait for a lease row the other holds.
        let mut tx = self.exclusive_tx("outbox claim").await?;
        sqlx::query(
            "DELETE FROM outbox_leases WHERE lease_until < $1 OR (lease_owner = $2 AND peer_domain NOT IN
                 (SELECT peer_domain FROM uftp_messages WHERE direction = 'out' AND status = 'pending'))",
        )
        .bind(&t)
        .bind(&lease.holder)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO outbox_leases (peer_domain, lease_owner, lease_until)
             SELECT DISTINCT peer_domain, $1, $2 FROM uftp_messages WHERE direction = 'out' AND status = 'pending'
             ON CONFLICT (peer_domain) DO UPDATE SET lease_until = excluded.lease_until
                 WHERE outbox_leases.lease_owner = excluded.lease_owner",
        )
        .bind(&lease.holder)
        .bind(self.lease_end(lease))
        .execute(&mut *tx)
        .await?;
        let heads = sqlx::query_as(
            "SELECT m.* FROM uftp_messages m JOIN outbox_leases l ON l.peer_domain = m.peer_domain
             WHERE l.lease_owner = $1 AND m.direction = 'out' AND m.status = 'pending'
               AND m.seq = (SELECT MIN(seq) FROM uftp_messages o WHERE o.direction = 'out'
                            AND o.status = 'pending' AND o.peer_domain = m.peer_domain
                            AND o.peer_role = m.peer_role)
             ORDER BY m.seq",
        )
        .bind(&lease.holder)
        .fetch_all(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(heads)
    }

    async fn delivered(&self, seq: i64) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE uftp_messages SET status = 'delivered', attempts = attempts + 1,
                 delivered_at = $1, next_attempt_at = NULL, last_error = NULL WHERE seq = $2",
        )
        .bind(now())
        .bind(seq)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// A failed attempt: retried at `next_attempt_at`, or given up when that is `None`.
    async fn delivery_failed(
        &self,
        seq: i64,
        error: &str,
        next_attempt_at: Option<&str>,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "UPDATE uftp_messages SET attempts = attempts + 1, last_error = $1,
                 next_attempt_at = $2, status = CASE WHEN $3 IS NULL THEN 'failed' ELSE status END
             WHERE seq = $4",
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
    async fn sent_message(
        &self,
        peer_domain: &str,
        message_id: &str,
    ) -> Result<Option<UftpMessage>, StoreError> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages WHERE direction = 'out' AND peer_domain = $1 AND message_id = $2",
        )
        .bind(peer_domain)
        .bind(message_id)
        .fetch_optional(&self.pool)
        .await
    }

    /// Stores a peer's answer to a message heatflex sent; `false` if no such message.
    async fn record_peer_answer(
        &self,
        peer_domain: &str,
        message_id: &str,
        result: &str,
        reason: Option<&str>,
    ) -> Result<bool, StoreError> {
        let rows = sqlx::query(
            "UPDATE uftp_messages SET result = $1, rejection_reason = $2
             WHERE direction = 'out' AND peer_domain = $3 AND message_id = $4",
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
    async fn prognosis_sent(
        &self,
        peer_domain: &str,
        congestion_point: &str,
        period: &str,
        isp_duration: &str,
    ) -> Result<Option<UftpMessage>, StoreError> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages WHERE direction = 'out' AND message_type = 'D-Prognosis'
               AND peer_domain = $1 AND congestion_point = $2 AND period = $3 AND isp_duration = $4
             ORDER BY seq DESC LIMIT 1",
        )
        .bind(peer_domain)
        .bind(congestion_point)
        .bind(period)
        .bind(isp_duration)
        .fetch_optional(&self.pool)
        .await
    }

    async fn latest_flex_requester(
        &self,
        congestion_point: &str,
        domains: &[String],
    ) -> Result<Option<String>, StoreError> {
        if domains.is_empty() {
            return Ok(None);
        }
        let listed = (0..domains.len())
            .map(|i| format!("${}", i + 2))
            .collect::<Vec<_>>()
            .join(", ");
        let sql = format!(
            "SELECT peer_domain FROM uftp_messages WHERE direction = 'in'
               AND message_type = 'FlexRequest' AND peer_role = 'DSO' AND congestion_point = $1
               AND peer_domain IN ({listed})
             ORDER BY seq DESC LIMIT 1"
        );
        let mut query = sqlx::query_scalar(&sql).bind(congestion_point);
        for d in domains {
            query = query.bind(d);
        }
        query.fetch_optional(&self.pool).await
    }

    /// Messages in order, optionally of one conversation.
    async fn uftp_messages(
        &self,
        account: Option<&Owner>,
        conversation_id: Option<&str>,
        limit: i64,
        offset: i64,
    ) -> Result<Vec<UftpMessage>, StoreError> {
        sqlx::query_as(
            "SELECT * FROM uftp_messages WHERE ($1 IS NULL OR conversation_id = $1)
                 AND ($4 IS NULL OR congestion_point IN
                      (SELECT congestion_point FROM buildings WHERE owner = $4))
             ORDER BY seq LIMIT $2 OFFSET $3",
        )
        .bind(conversation_id)
        .bind(limit)
        .bind(offset)
        .bind(account.map(Owner::as_str))
        .fetch_all(&self.pool)
        .await
    }

    async fn latest_meterings(
        &self,
        dso_domain: &str,
        ean: &str,
        from: &str,
    ) -> Result<Vec<(String, i64, String)>, StoreError> {
        sqlx::query_as(
            "SELECT s.period, s.revision, s.digest FROM metering_sent s
             WHERE s.dso_domain = $1 AND s.ean = $2 AND s.period >= $3
               AND s.revision = (SELECT MAX(l.revision) FROM metering_sent l
                                 WHERE l.dso_domain = s.dso_domain AND l.ean = s.ean
                                   AND l.period = s.period)
             ORDER BY s.period",
        )
        .bind(dso_domain)
        .bind(ean)
        .bind(from)
        .fetch_all(&self.pool)
        .await
    }

    async fn record_metering(
        &self,
        owner: &Owner,
        sent: &MeteringSent,
        message: &NewUftpMessage,
    ) -> Result<bool, StoreError> {
        let mut tx = self.write_tx().await?;
        let inserted = sqlx::query(
            "INSERT INTO metering_sent (dso_domain, owner, building_id, ean, period, revision,
                 digest, message_id, created_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9)
             ON CONFLICT (dso_domain, ean, period, revision) DO NOTHING",
        )
        .bind(&sent.dso_domain)
        .bind(owner.as_str())
        .bind(&sent.building_id)
        .bind(&sent.ean)
        .bind(&sent.period)
        .bind(sent.revision)
        .bind(&sent.digest)
        .bind(&sent.message_id)
        .bind(&sent.created_at)
        .execute(&mut *tx)
        .await?
        .rows_affected()
            == 1;
        if inserted {
            self.insert_message(&mut *tx, "out", "pending", message, None)
                .await?;
        }
        tx.commit().await?;
        Ok(inserted)
    }

    async fn meterings_sent(
        &self,
        owner: &Owner,
        building_id: &str,
        (from, to): (&str, &str),
    ) -> Result<Vec<MeteringSent>, StoreError> {
        let rows = sqlx::query(
            "SELECT s.*, m.result, m.rejection_reason FROM metering_sent s
             LEFT JOIN uftp_messages m ON m.direction = 'out' AND m.peer_domain = s.dso_domain
                 AND m.message_id = s.message_id
             WHERE s.owner = $1 AND s.building_id = $2 AND s.period >= $3 AND s.period < $4
             ORDER BY s.period, s.dso_domain, s.revision",
        )
        .bind(owner.as_str())
        .bind(building_id)
        .bind(from)
        .bind(to)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(MeteringSent {
                    dso_domain: r.try_get("dso_domain")?,
                    building_id: r.try_get("building_id")?,
                    ean: r.try_get("ean")?,
                    period: r.try_get("period")?,
                    revision: r.try_get("revision")?,
                    digest: r.try_get("digest")?,
                    message_id: r.try_get("message_id")?,
                    created_at: r.try_get("created_at")?,
                    result: r.try_get("result")?,
                    rejection_reason: r.try_get("rejection_reason")?,
                })
            })
            .collect()
    }
}
