//! The day-ahead run: each day at `--day-ahead-at` (local to each DSO), every congestion point
//! bound to a DSO gets its buildings' summed D-Prognosis for the DSO's next local day, sent over
//! UFTP. The run is split into shards, one per DSO, point and day, that any replica may claim
//! under a lease (`migrations/*/20261227000000_day_ahead.sql`).

use chrono::NaiveDate;
use serde::Serialize;

/// Where a point's day-ahead D-Prognosis stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DayAheadStatus {
    /// Found due, not yet taken by a replica.
    Queued,
    /// A replica holds it under a lease.
    Running,
    /// The D-Prognosis is made and queued for the DSO.
    Sent,
    /// Nothing to send: see `detail` (no building on the point, or a D-Prognosis for the day sent
    /// already).
    Skipped,
    /// It could not be made: see `detail`. A failed point is not tried again that day.
    Failed,
}

impl DayAheadStatus {
    pub const ALL: [DayAheadStatus; 5] = [
        DayAheadStatus::Queued,
        DayAheadStatus::Running,
        DayAheadStatus::Sent,
        DayAheadStatus::Skipped,
        DayAheadStatus::Failed,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            DayAheadStatus::Queued => "queued",
            DayAheadStatus::Running => "running",
            DayAheadStatus::Sent => "sent",
            DayAheadStatus::Skipped => "skipped",
            DayAheadStatus::Failed => "failed",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|state| state.as_str() == s)
    }
}

/// What a day-ahead shard is for: a DSO, one of its congestion points, and its local day.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DayAheadKey {
    pub dso_domain: String,
    pub congestion_point: String,
    pub period: NaiveDate,
}

/// A point due for its day-ahead D-Prognosis, in its DSO's market time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DayAheadDue {
    pub key: DayAheadKey,
    pub time_zone: String,
    pub isp_duration: String,
}

/// One shard of a day-ahead run, as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct DayAheadShard {
    pub due: DayAheadDue,
    pub status: DayAheadStatus,
    /// Claims so far (more than one: a replica died holding it, or its lease ran out).
    pub attempts: i64,
    /// The replica's lease holder that has it, or had it last.
    pub lease_owner: Option<String>,
    /// The point's summed D-prognosis.
    pub prognosis_id: Option<String>,
    /// The D-Prognosis message that carried it.
    pub message_id: Option<String>,
    pub detail: Option<String>,
    pub created_at: String,
    pub updated_at: String,
}

/// How a claimed shard ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DayAheadOutcome {
    Sent {
        prognosis_id: String,
        message_id: String,
    },
    Skipped(String),
    Failed(String),
}

impl DayAheadOutcome {
    pub fn status(&self) -> DayAheadStatus {
        match self {
            DayAheadOutcome::Sent { .. } => DayAheadStatus::Sent,
            DayAheadOutcome::Skipped(_) => DayAheadStatus::Skipped,
            DayAheadOutcome::Failed(_) => DayAheadStatus::Failed,
        }
    }
}
