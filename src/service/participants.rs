//! The UFTP participant registry and the message log, as use cases.

use super::{ServiceError, ServiceResult, Services};
use crate::domain::check_participant;
use crate::domain::uftp_log::{Participant, UftpMessage};

impl Services {
    /// Registers or replaces a participant; `true` when it is new.
    pub async fn put_participant(
        &self,
        domain: &str,
        role: &str,
        public_key: &str,
        endpoint: &str,
    ) -> ServiceResult<(Participant, bool)> {
        check_participant(domain, role, public_key, endpoint)?;
        let created = self
            .db
            .upsert_participant(domain, role, public_key.trim(), endpoint)
            .await?;
        let participant = self
            .db
            .participant(domain, role)
            .await?
            .ok_or_else(|| ServiceError::internal("participant vanished"))?;
        Ok((participant, created))
    }

    pub async fn participants(&self) -> ServiceResult<Vec<Participant>> {
        Ok(self.db.participants().await?)
    }

    pub async fn participant(&self, domain: &str, role: &str) -> ServiceResult<Participant> {
        self.db
            .participant(domain, role)
            .await?
            .ok_or_else(|| not_found(domain, role))
    }

    pub async fn delete_participant(&self, domain: &str, role: &str) -> ServiceResult<()> {
        if self.db.delete_participant(domain, role).await? {
            Ok(())
        } else {
            Err(not_found(domain, role))
        }
    }

    /// UFTP messages received and sent, in order (a page of at most 500).
    pub async fn uftp_messages(
        &self,
        conversation_id: Option<&str>,
        limit: Option<i64>,
        offset: Option<i64>,
    ) -> ServiceResult<Vec<UftpMessage>> {
        let (limit, offset) = super::page(limit, offset, 100, 500)?;
        Ok(self
            .db
            .uftp_messages(conversation_id, limit, offset)
            .await?)
    }
}

fn not_found(domain: &str, role: &str) -> ServiceError {
    ServiceError::not_found("participant", format!("{role}/{domain}"), None)
}
