//! The UFTP participant registry and the message log, as use cases.

use super::{ServiceError, ServiceResult, Services};
use crate::domain::address::EntityAddress;
use crate::domain::participant::{ParticipantEntry, check_market_time};
use crate::domain::uftp_log::{Participant, UftpMessage};
use crate::domain::{Role, check_participant};

impl Services {
    /// Registers or replaces a participant; `true` when it is new.
    pub async fn put_participant(
        &self,
        entry: ParticipantEntry,
    ) -> ServiceResult<(Participant, bool)> {
        check_participant_entry(&entry)?;
        let entry = ParticipantEntry {
            public_key: entry.public_key.trim().to_owned(),
            ..entry
        };
        let created = self.db.upsert_participant(&entry).await?;
        self.participants_changed.notify_one();
        let participant = self
            .db
            .participant(&entry.domain, &entry.role)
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

    /// UFTP messages received and sent, in order (a page of at most 500): of the congestion
    /// points of `account`'s buildings, or all of them (`None`: the installation operator).
    pub async fn uftp_messages(
        &self,
        account: Option<&crate::domain::Owner>,
        conversation_id: Option<&str>,
        limit: Option<i64>,
        offset: Option<i64>,
    ) -> ServiceResult<Vec<UftpMessage>> {
        let (limit, offset) = super::page(limit, offset, 100, 500)?;
        Ok(self
            .db
            .uftp_messages(account, conversation_id, limit, offset)
            .await?)
    }
}

/// Every check of a registration (the API's and the configuration file's); the error names the
/// field at fault.
pub fn check_participant_entry(p: &ParticipantEntry) -> ServiceResult<()> {
    check_participant(&p.domain, &p.role, &p.public_key, &p.endpoint)?;
    check_congestion_points(&p.role, &p.congestion_points)?;
    check_market_time(&p.time_zone, &p.isp_duration)?;
    Ok(())
}

/// The congestion points a participant is bound to: EntityAddresses, each once, for a DSO only.
fn check_congestion_points(role: &str, points: &[String]) -> ServiceResult<()> {
    if !points.is_empty() && role != Role::Dso.as_str() {
        return Err(ServiceError::invalid(
            "congestion_points",
            "only a DSO is bound to congestion points",
        ));
    }
    for (i, p) in points.iter().enumerate() {
        let field = format!("congestion_points[{i}]");
        p.parse::<EntityAddress>()
            .map_err(|e| ServiceError::invalid(&field, e.to_string()))?;
        if points[..i].contains(p) {
            return Err(ServiceError::invalid(
                field,
                format!("`{p}` is listed twice"),
            ));
        }
    }
    Ok(())
}

fn not_found(domain: &str, role: &str) -> ServiceError {
    ServiceError::not_found("participant", format!("{role}/{domain}"), None)
}
