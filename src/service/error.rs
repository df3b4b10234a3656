//! The one error type of the use cases. Each face renders it in its own wire format: the JSON API
//! as problem+json naming the field, the UFTP agent as a rejection reason with the detail.

use crate::domain::RejectionReason;

#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    #[error("{detail}")]
    Invalid { field: String, detail: String },
    #[error("{what} `{id}` does not exist")]
    NotFound {
        what: &'static str,
        id: String,
        /// The request field that named it, when the reference came in a request body.
        field: Option<String>,
    },
    #[error("{detail}")]
    Conflict {
        field: Option<String>,
        detail: String,
    },
    #[error("{0}")]
    Internal(String),
    /// The service cannot take the work now (its simulation queue is full for this account);
    /// the same request may succeed after `retry_after_s`.
    #[error("{detail}")]
    Busy { detail: String, retry_after_s: u64 },
    /// The account is at one of its caps (queued jobs); it may try again after
    /// `retry_after_s`, or after it freed one.
    #[error("{detail}")]
    AtCap { detail: String, retry_after_s: u64 },
    /// An error UFTP reports with a specific rejection reason; JSON clients see `source`.
    #[error("{source}")]
    Tagged {
        reason: RejectionReason,
        source: Box<ServiceError>,
    },
}

pub type ServiceResult<T> = Result<T, ServiceError>;

impl ServiceError {
    pub fn invalid(field: impl Into<String>, detail: impl Into<String>) -> Self {
        ServiceError::Invalid {
            field: field.into(),
            detail: detail.into(),
        }
    }

    pub fn internal(e: impl std::fmt::Display) -> Self {
        ServiceError::Internal(e.to_string())
    }

    pub fn not_found(what: &'static str, id: impl Into<String>, field: Option<&str>) -> Self {
        ServiceError::NotFound {
            what,
            id: id.into(),
            field: field.map(str::to_owned),
        }
    }

    pub fn conflict(field: Option<&str>, detail: impl Into<String>) -> Self {
        ServiceError::Conflict {
            field: field.map(str::to_owned),
            detail: detail.into(),
        }
    }

    /// Tags the error with the UFTP rejection reason it stands for.
    pub fn reason(self, reason: RejectionReason) -> Self {
        ServiceError::Tagged {
            reason,
            source: Box::new(self),
        }
    }

    /// The UFTP rejection reason ("Invalid Message" unless tagged).
    pub fn rejection_reason(&self) -> RejectionReason {
        match self {
            ServiceError::Tagged { reason, .. } => *reason,
            _ => RejectionReason::InvalidMessage,
        }
    }

    /// The error without its UFTP tag.
    pub fn untagged(&self) -> &ServiceError {
        match self {
            ServiceError::Tagged { source, .. } => source.untagged(),
            other => other,
        }
    }

    /// The request field at fault, if any.
    pub fn field(&self) -> Option<&str> {
        match self.untagged() {
            ServiceError::Invalid { field, .. } => Some(field),
            ServiceError::NotFound { field, .. } | ServiceError::Conflict { field, .. } => {
                field.as_deref()
            }
            _ => None,
        }
    }
}

impl From<crate::domain::participant::ParticipantError> for ServiceError {
    fn from(e: crate::domain::participant::ParticipantError) -> Self {
        ServiceError::invalid(e.field, e.detail)
    }
}

impl From<crate::store::StoreError> for ServiceError {
    fn from(e: crate::store::StoreError) -> Self {
        ServiceError::internal(format!("database: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tag_keeps_the_field_and_message() {
        let e = ServiceError::invalid("isps[0].start", "ISP 99 is outside 1..96")
            .reason(RejectionReason::IspsOutOfBounds);
        assert_eq!(e.field(), Some("isps[0].start"));
        assert_eq!(e.rejection_reason(), RejectionReason::IspsOutOfBounds);
        assert_eq!(e.to_string(), "ISP 99 is outside 1..96");
        let plain = ServiceError::not_found("building", "b1", None);
        assert_eq!(plain.rejection_reason(), RejectionReason::InvalidMessage);
        assert_eq!(plain.field(), None);
    }
}
