//! Work items of the store: season evaluations run as jobs, and the UFTP outbox. Both are taken by
//! claim-with-lease: a worker holds an item until its lease expires and renews it while working;
//! a worker that dies (a killed replica) loses the item to the next one that asks.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Where an evaluation job stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

impl JobState {
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }

    pub const ALL: [JobState; 5] = [
        JobState::Queued,
        JobState::Running,
        JobState::Done,
        JobState::Failed,
        JobState::Cancelled,
    ];

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|state| state.as_str() == s)
    }

    /// Queued and running jobs can still be cancelled.
    pub fn is_open(self) -> bool {
        matches!(self, JobState::Queued | JobState::Running)
    }
}

/// A JSON document kept as the text it is stored as, read into a type only where one is needed:
/// a portfolio job's spec holds every house's parameters (about a megabyte for a thousand), and
/// a status poll or a shard's claim should not build all of it as a `serde_json::Value`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JsonText(String);

impl JsonText {
    pub fn of(value: &impl serde::Serialize) -> serde_json::Result<Self> {
        serde_json::to_string(value).map(Self)
    }

    /// Text the store wrote with [`JsonText::as_str`].
    pub fn stored(text: String) -> Self {
        Self(text)
    }

    pub fn as_str(&self) -> &str {
        &self.0
    }

    pub fn read<T: serde::de::DeserializeOwned>(&self) -> serde_json::Result<T> {
        serde_json::from_str(&self.0)
    }
}

/// A season evaluation: what to evaluate and, once done, the results (JSON documents whose shape
/// the evaluation module owns).
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationJob {
    pub id: String,
    pub building_id: String,
    pub spec: JsonText,
    pub state: JobState,
    /// Fraction done, 0..1.
    pub progress: f64,
    pub error: Option<String>,
    pub results: Option<serde_json::Value>,
    /// How many times a worker has taken it (a job taken over after a crash counts again).
    pub attempts: i64,
}

/// What a finished evaluation stores besides its results.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationOutput {
    pub results: serde_json::Value,
    pub report: String,
    pub kpis_csv: String,
    /// A season's days (a portfolio has none).
    pub days_csv: Option<String>,
    /// (name, format, bytes) of each picture.
    pub plots: Vec<(String, String, Vec<u8>)>,
}

/// A finished evaluation's text artefacts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EvaluationText {
    Report,
    KpisCsv,
    DaysCsv,
}

impl EvaluationText {
    /// The file it is downloaded as.
    pub fn file(self) -> &'static str {
        match self {
            EvaluationText::Report => "report.md",
            EvaluationText::KpisCsv => "kpis.csv",
            EvaluationText::DaysCsv => "days.csv",
        }
    }
}

/// A worker's claim: who holds an item, and for how long without renewal.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lease {
    /// The worker's name, unique per process (`{host}-{pid}-{random}`).
    pub holder: String,
    pub duration: Duration,
}

impl Lease {
    /// A lease for a worker of this process.
    pub fn for_this_process(kind: &str, duration: Duration) -> Self {
        Self {
            holder: format!(
                "{kind}-{}-{}",
                std::process::id(),
                &uuid::Uuid::new_v4().simple().to_string()[..8]
            ),
            duration,
        }
    }

    /// A lease of the same worker and length under a holder of its own: one piece of work
    /// (a received message) that this worker must not mistake for another of its own.
    pub fn for_one(&self) -> Self {
        Self {
            holder: format!(
                "{}.{}",
                self.holder,
                &uuid::Uuid::new_v4().simple().to_string()[..8]
            ),
            duration: self.duration,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_states_round_trip_and_only_open_ones_cancel() {
        for s in ["queued", "running", "done", "failed", "cancelled"] {
            assert_eq!(JobState::parse(s).unwrap().as_str(), s);
        }
        assert_eq!(JobState::parse("paused"), None);
        assert!(JobState::Running.is_open() && JobState::Queued.is_open());
        assert!(!JobState::Done.is_open() && !JobState::Cancelled.is_open());
    }

    #[test]
    fn leases_of_two_workers_differ() {
        let d = Duration::from_secs(30);
        assert_ne!(
            Lease::for_this_process("evaluations", d).holder,
            Lease::for_this_process("evaluations", d).holder
        );
    }
}

/// A shard of a portfolio evaluation: `count` of its buildings from index `first`, claimed by
/// one worker at a time (of any replica) under a lease.
#[derive(Debug, Clone, PartialEq)]
pub struct EvaluationShard {
    pub evaluation_id: String,
    pub shard: i64,
    pub first: usize,
    pub count: usize,
    /// Claims so far, this one included.
    pub attempts: i64,
    /// The evaluation's stored spec.
    pub spec: JsonText,
}

/// What one replica tells the others (and itself) about evaluation work, so that idle workers
/// and a portfolio's holder wake at once instead of at their next poll.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorkNotice {
    /// A job was queued, or a portfolio split into shards: there is work to claim.
    Queued,
    /// A shard ended (done or failed): its job's holder may merge or fail it.
    ShardEnded,
}

impl WorkNotice {
    /// The notice's name on the wire (PostgreSQL's `NOTIFY` payload).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::ShardEnded => "shard_ended",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [Self::Queued, Self::ShardEnded]
            .into_iter()
            .find(|n| n.as_str() == s)
    }
}

/// How far a split evaluation's shards are.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ShardProgress {
    pub total: i64,
    pub done: i64,
    /// Shards whose lease ran out after `max_attempts` claims: the evaluation fails.
    pub exhausted: i64,
    /// The first failed shard and its error: the evaluation fails with it.
    pub failure: Option<(i64, String)>,
}
