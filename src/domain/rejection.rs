//! The reasons a request can be refused, as UFTP 3.1.0 names them (`RejectionReason`). The JSON
//! API shows the same refusals as problem documents; UFTP peers get the reason text.

use std::fmt;

/// A UFTP rejection reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectionReason {
    InvalidMessage,
    InvalidSender,
    UnknownRecipient,
    DuplicateIdentifier,
    InvalidCongestionPoint,
    IspDurationRejected,
    TimeZoneRejected,
    PeriodOutOfBounds,
    IspsOutOfBounds,
    IspConflict,
    RequestedPowerDiscrepancy,
    ReferenceMessageExpired,
    ReferencePeriodMismatch,
    UnknownReference,
    AlreadySubmitted,
}

impl RejectionReason {
    /// The reason's text as UFTP spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::InvalidMessage => "Invalid Message",
            Self::InvalidSender => "Invalid Sender",
            Self::UnknownRecipient => "Unknown Recipient",
            Self::DuplicateIdentifier => "Duplicate Identifier",
            Self::InvalidCongestionPoint => "Invalid Congestion Point",
            Self::IspDurationRejected => "ISP Duration Rejected",
            Self::TimeZoneRejected => "TimeZone Rejected",
            Self::PeriodOutOfBounds => "Period Out Of Bounds",
            Self::IspsOutOfBounds => "ISPs Out Of Bounds",
            Self::IspConflict => "ISP Conflict",
            Self::RequestedPowerDiscrepancy => "Requested Power Discrepancy",
            Self::ReferenceMessageExpired => "Reference Message Expired",
            Self::ReferencePeriodMismatch => "Reference Period Mismatch",
            Self::UnknownReference => "Unknown Reference",
            Self::AlreadySubmitted => "Already Submitted",
        }
    }
}

impl fmt::Display for RejectionReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reasons_are_spelt_as_uftp_spells_them() {
        assert_eq!(
            RejectionReason::TimeZoneRejected.as_str(),
            "TimeZone Rejected"
        );
        assert_eq!(
            RejectionReason::IspsOutOfBounds.to_string(),
            "ISPs Out Of Bounds"
        );
        assert_eq!(
            RejectionReason::DuplicateIdentifier.as_str(),
            "Duplicate Identifier"
        );
    }
}
