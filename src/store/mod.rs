//! The store: the records heatflex keeps and its work items, behind five small traits
//! ([`Records`], [`EvaluationJobs`], [`UftpLog`], [`Accounts`], [`History`]; [`Database`] is all
//! five) that
//! [`Store`] implements on SQLite (one file, the embedded default) and on PostgreSQL (the shared
//! database of several replicas). Callers hand in and get back domain types; rows and JSON
//! columns stay in here. Every business record is read and written under its [`Owner`]: another
//! owner's record is simply not found. Work items are claimed with a [`Lease`]. Each request's
//! records are written in one transaction.
//!
//! The SQL is one text for both backends (`$n` parameters, `ON CONFLICT`, `RETURNING`, times as
//! RFC 3339 text that sorts as time); where the two must differ (how a writer waits its turn, how
//! a claim skips rows another replica holds, where insertion order comes from) [`Backend`] says
//! so. The schemas are two sets of migrations kept in step (`migrations/sqlite`,
//! `migrations/postgres`; a test compares them).

use chrono::NaiveDate;
use serde::Serialize;
use serde::de::DeserializeOwned;
use sqlx::AnyPool;
use sqlx::any::AnyPoolOptions;

use crate::domain::access::{ApiToken, LinkKey};
use crate::domain::jobs::{EvaluationJob, EvaluationOutput, EvaluationText, Lease};
use crate::domain::measurement::Measurement;
use crate::domain::metering::MeteringSent;
use crate::domain::owner::Owner;
use crate::domain::records::{
    Building, DPrognosis, FlexOffer, FlexOrder, FlexRequest, FlexRequestAnswer, StoredFlexRequest,
};
use crate::domain::signals::SubmittedSignals;
use crate::domain::uftp_log::{NewUftpMessage, Participant, UftpMessage};
pub use location::{Backend, DatabaseUrl};

mod accounts;
mod day_ahead;
mod day_states;
mod gateway;
mod history;
mod jobs;
mod location;
mod records;
mod uftp;
mod versions;
mod weather;

/// What the store can fail with.
pub type StoreError = sqlx::Error;

type StoreResult<T> = Result<T, StoreError>;

#[derive(Debug, Clone)]
pub struct Store {
    pool: AnyPool,
    /// Where the store is: its backend, and where the PostgreSQL notices' listener connects on
    /// its own.
    url: DatabaseUrl,
    /// The service's clock, which leases and retry times are written and compared on (the system
    /// clock until [`Store::on_clock`]).
    clock: crate::domain::Clock,
}

type Transaction = sqlx::Transaction<'static, sqlx::Any>;

/// Everything one FlexRequest produces, written together: the request (filed under
/// `building_id`, the building it names or the first on its congestion point), its answer (with
/// the offer, if one was made) and the D-prognoses generated for it.
#[derive(Debug, Clone)]
pub struct FlexRequestRecords {
    pub sender: String,
    pub building_id: String,
    pub request: FlexRequest,
    pub answer: FlexRequestAnswer,
    pub new_prognoses: Vec<DPrognosis>,
}

/// Outcome of inserting a flex request.
pub enum Inserted {
    New,
    /// Another request with the same sender and message id got there first.
    Duplicate(Box<StoredFlexRequest>),
}

/// Outcome of inserting an order.
pub enum OrderInserted {
    New,
    /// The offer was already ordered: the order it has.
    Taken(Box<FlexOrder>),
}

/// The business records: buildings and what is made from them, each under its owner.
#[async_trait::async_trait]
pub trait Records: Send + Sync {
    /// Registers a building; `false` (and nothing written) when its congestion point already has
    /// buildings of another owner.
    /// Registers a building on a congestion point assigned to `owner` ([`BuildingInsert`]); with
    /// `claim`, a point not yet assigned is assigned to `owner` first (the installation
    /// operator's own registration).
    async fn insert_building(
        &self,
        owner: &Owner,
        b: &Building,
        claim: bool,
    ) -> StoreResult<BuildingInsert>;
    /// Assigns a congestion point to an account (the installation operator's approval).
    async fn assign_congestion_point(
        &self,
        congestion_point: &str,
        owner: &Owner,
    ) -> StoreResult<Assignment>;
    /// Every assigned congestion point: (point, account, when).
    async fn congestion_point_claims(&self) -> StoreResult<Vec<(String, String, String)>>;
    async fn building(&self, owner: &Owner, id: &str) -> StoreResult<Option<Building>>;
    /// A page of the owner's buildings in registration order, and how many there are.
    async fn buildings(
        &self,
        owner: &Owner,
        limit: i64,
        offset: i64,
    ) -> StoreResult<(Vec<Building>, i64)>;
    /// The oldest building on a congestion point and its owner: where a DSO's message goes.
    /// Stores a building's policy and comfort band; false when the owner has no such building.
    async fn update_building_settings(&self, owner: &Owner, b: &Building) -> StoreResult<bool>;
    /// The owner's buildings on a congestion point, in registration order.
    async fn buildings_on_congestion_point(
        &self,
        owner: &Owner,
        congestion_point: &str,
    ) -> StoreResult<Vec<Building>>;
    async fn building_on_congestion_point(
        &self,
        congestion_point: &str,
    ) -> StoreResult<Option<(Owner, String)>>;
    /// The building of the account with this metering point id, if any.
    async fn building_by_ean(&self, owner: &Owner, ean: &str) -> StoreResult<Option<String>>;
    /// Every building with a metering point id on a congestion point, with its account.
    async fn metered_buildings(
        &self,
        congestion_point: &str,
    ) -> StoreResult<Vec<(Owner, Building)>>;
    async fn insert_prognosis(&self, owner: &Owner, p: &DPrognosis) -> StoreResult<()>;
    /// Several D-prognoses, all or none.
    async fn insert_prognoses(&self, owner: &Owner, ps: &[DPrognosis]) -> StoreResult<()>;
    /// A building's D-prognoses of the local days `from..to`, by day, oldest first (at most
    /// `limit`).
    async fn prognoses_between(
        &self,
        owner: &Owner,
        building_id: &str,
        days: (NaiveDate, NaiveDate),
        limit: i64,
    ) -> StoreResult<Vec<DPrognosis>>;
    async fn prognosis(&self, owner: &Owner, id: &str) -> StoreResult<Option<DPrognosis>>;
    /// A building's D-prognoses of one day and ISP duration, newest first (at most 50).
    async fn prognoses_for_day(
        &self,
        owner: &Owner,
        building_id: &str,
        period: NaiveDate,
        isp_duration: &str,
    ) -> StoreResult<Vec<DPrognosis>>;
    async fn flex_request(&self, owner: &Owner, id: &str)
    -> StoreResult<Option<StoredFlexRequest>>;
    /// The owner's request a sender sent under a message id.
    async fn request_by_message(
        &self,
        owner: &Owner,
        sender: &str,
        message_id: &str,
    ) -> StoreResult<Option<StoredFlexRequest>>;
    /// The request, its answer, its offer and a generated prognosis, in one transaction; a
    /// duplicate message (same sender and message id) comes back as [`Inserted::Duplicate`].
    async fn insert_flex_request(
        &self,
        owner: &Owner,
        r: &FlexRequestRecords,
    ) -> StoreResult<Inserted>;
    async fn offer(&self, owner: &Owner, id: &str) -> StoreResult<Option<FlexOffer>>;
    /// Stores an order, with what it dispatches to each building, unless its offer already has
    /// one (an offer is ordered once).
    async fn insert_order(
        &self,
        owner: &Owner,
        order: &FlexOrder,
        period: chrono::NaiveDate,
        dispatch: &[crate::domain::dispatch::OptionDispatch],
    ) -> StoreResult<OrderInserted>;
    async fn order(&self, owner: &Owner, id: &str) -> StoreResult<Option<FlexOrder>>;
    /// The orders of local days (their offers' UFTP Period) in `[from, to)`, by day and id.
    async fn orders_of_days(
        &self,
        owner: &Owner,
        from: chrono::NaiveDate,
        to: chrono::NaiveDate,
    ) -> StoreResult<Vec<FlexOrder>>;
    /// Stores a state sample; one of the same building and instant is replaced instead. The id
    /// kept, and whether the sample is new.
    async fn upsert_measurement(
        &self,
        owner: &Owner,
        m: &Measurement,
    ) -> StoreResult<(String, bool)>;
    /// The owner's latest measurement of each of `building_ids` taken before `before` (a
    /// building without one is left out).
    async fn latest_measurements(
        &self,
        owner: &Owner,
        building_ids: &[&str],
        before: chrono::DateTime<chrono::Utc>,
    ) -> StoreResult<std::collections::HashMap<String, Measurement>>;
    /// Creates or replaces the owner's signals of a zone's day; `true` when new.
    async fn put_signals(&self, owner: &Owner, s: &SubmittedSignals) -> StoreResult<bool>;
    /// The owner's submitted days of a zone from `first` to `last` (inclusive), in date order.
    async fn submitted_signals(
        &self,
        owner: &Owner,
        zone: &str,
        first: NaiveDate,
        last: NaiveDate,
    ) -> StoreResult<Vec<SubmittedSignals>>;
}

/// What registering a building gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BuildingInsert {
    Inserted,
    /// Its congestion point is assigned to another account.
    AnotherAccounts,
    /// Its congestion point is assigned to no account yet.
    NotAssigned,
}

/// What assigning a congestion point gave (with when it was assigned).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Assignment {
    Assigned(String),
    /// It was assigned to this account already.
    Unchanged(String),
    /// It is another account's (named).
    AnotherAccounts(String),
}

/// What processing a received message gave: the response's result, the rejection reason, and
/// the record it made.
#[derive(Debug, Clone, Copy, Default)]
pub struct InboundAnswer<'a> {
    pub result: Option<&'a str>,
    pub reason: Option<&'a str>,
    pub record_id: Option<&'a str>,
}

/// Season evaluations as jobs, claimed with a lease.
#[async_trait::async_trait]
pub trait EvaluationJobs: Send + Sync {
    /// Queues `job` unless `owner` already has `max_active` jobs queued or running (`false`).
    async fn insert_evaluation(
        &self,
        owner: &Owner,
        job: &EvaluationJob,
        max_active: usize,
    ) -> StoreResult<bool>;
    async fn evaluation(&self, owner: &Owner, id: &str) -> StoreResult<Option<EvaluationJob>>;
    /// Takes a queued job, or a running one whose lease has expired (its worker died), and marks
    /// it running under `lease`: round-robin by account (the account whose last job was claimed
    /// longest ago, or never, first; its oldest job). Jobs taken `max_attempts` times already are failed
    /// instead of taken again.
    async fn claim_evaluation(
        &self,
        lease: &Lease,
        max_attempts: i64,
    ) -> StoreResult<Option<EvaluationJob>>;
    /// Extends the lease and records progress; `false` when the job is no longer this worker's
    /// (cancelled, or taken over after the lease expired).
    async fn renew_evaluation(&self, id: &str, lease: &Lease, progress: f64) -> StoreResult<bool>;
    /// Stores the results and pictures of a job this worker holds, in one transaction.
    async fn finish_evaluation(
        &self,
        id: &str,
        lease: &Lease,
        out: &EvaluationOutput,
    ) -> StoreResult<bool>;
    async fn fail_evaluation(&self, id: &str, lease: &Lease, error: &str) -> StoreResult<bool>;
    /// Splits a job this worker holds into shards (`(first, count)` of its buildings), unless it
    /// is split already (by an earlier holder); `false` when the job is no longer this worker's.
    async fn split_evaluation(
        &self,
        id: &str,
        lease: &Lease,
        shards: &[(usize, usize)],
    ) -> StoreResult<bool>;
    /// Takes a queued shard of a running job (only of job `of`, if given), or one whose lease ran
    /// out with fewer than `max_attempts` claims, under `lease`.
    async fn claim_evaluation_shard(
        &self,
        lease: &Lease,
        of: Option<&str>,
        max_attempts: i64,
    ) -> StoreResult<Option<crate::domain::jobs::EvaluationShard>>;
    /// Extends a held shard's lease; `false` when it was lost (or its job ended).
    async fn renew_evaluation_shard(
        &self,
        id: &str,
        shard: i64,
        lease: &Lease,
    ) -> StoreResult<bool>;
    /// Records how a held shard ended: its rows (JSON), done, or the error its houses' seasons
    /// failed with; `false` when the lease was lost.
    async fn end_evaluation_shard(
        &self,
        id: &str,
        shard: i64,
        lease: &Lease,
        ended: Result<&str, &str>,
    ) -> StoreResult<bool>;
    /// How far the job's shards are (`max_attempts`: what makes a shard exhausted).
    async fn shard_progress(
        &self,
        id: &str,
        max_attempts: i64,
    ) -> StoreResult<crate::domain::jobs::ShardProgress>;
    /// The rows (JSON) of the job's shards, in shard order; every shard must be done.
    async fn shard_rows(&self, id: &str) -> StoreResult<Vec<String>>;
    /// Hands every [`WorkNotice`] of any replica on this database (this one's included) to
    /// `notice` as it comes, until the connection fails; once it listens, it hands over one of
    /// each kind first (what was sent before then reached no one here). On SQLite, whose one
    /// process tells its own workers directly, it returns at once.
    async fn watch_work(
        &self,
        notice: &(dyn Fn(crate::domain::jobs::WorkNotice) + Send + Sync),
    ) -> StoreResult<()>;
    /// The number of jobs in each state, of all owners (for operators' metrics).
    async fn evaluation_counts(&self) -> StoreResult<Vec<(String, i64)>>;
    /// Cancels a queued or running job; `None` when the owner has no such job, `Some(false)`
    /// when it has already ended.
    async fn cancel_evaluation(&self, owner: &Owner, id: &str) -> StoreResult<Option<bool>>;
    async fn evaluation_text(
        &self,
        owner: &Owner,
        id: &str,
        which: EvaluationText,
    ) -> StoreResult<Option<String>>;
    async fn evaluation_plot(
        &self,
        owner: &Owner,
        id: &str,
        name: &str,
        format: &str,
    ) -> StoreResult<Option<Vec<u8>>>;
}

/// The UFTP participant registry and the message log, which is also the outbox (claimed per
/// peer, so each peer's messages leave in order).
#[async_trait::async_trait]
pub trait UftpLog: Send + Sync {
    /// Creates or replaces a participant; `true` when it is new.
    async fn upsert_participant(
        &self,
        participant: &crate::domain::participant::ParticipantEntry,
    ) -> StoreResult<bool>;
    async fn participant(&self, domain: &str, role: &str) -> StoreResult<Option<Participant>>;
    async fn participants(&self) -> StoreResult<Vec<Participant>>;
    async fn delete_participant(&self, domain: &str, role: &str) -> StoreResult<bool>;
    /// Sets a participant's settlement contract (JSON); `false` when there is no such participant.
    async fn set_settlement_contract(
        &self,
        domain: &str,
        role: &str,
        contract: &str,
    ) -> StoreResult<bool>;
    /// A participant's settlement contract (JSON), if one was set.
    async fn settlement_contract(&self, domain: &str, role: &str) -> StoreResult<Option<String>>;
    /// Logs a received message, held under `lease` while this worker processes it; `None` when
    /// the sender already sent this MessageID.
    async fn insert_inbound(&self, m: &NewUftpMessage, lease: &Lease) -> StoreResult<Option<i64>>;
    /// Queues a message for delivery; `None` when a message with its MessageID is already queued
    /// for that peer (the same reply made again when a message is processed again after a crash).
    async fn enqueue_outbound(&self, m: &NewUftpMessage) -> StoreResult<Option<i64>>;
    /// Extends the lease of a received message this worker is processing; `false` when it no
    /// longer holds it (another took it over, or it is finished).
    async fn renew_inbound(&self, seq: i64, lease: &Lease) -> StoreResult<bool>;
    /// Records heatflex's answer to a received message, if `lease` still holds it; `false`
    /// (and nothing written) when it does not.
    async fn finish_inbound(
        &self,
        seq: i64,
        lease: &Lease,
        answer: InboundAnswer<'_>,
    ) -> StoreResult<bool>;
    /// Takes over received messages whose processing did not finish and whose lease has expired
    /// (the worker that received them stopped first), in order.
    async fn claim_inbound(&self, lease: &Lease) -> StoreResult<Vec<UftpMessage>>;
    /// Claims every peer with pending messages that no other worker holds (or whose holder's
    /// lease expired), releases this worker's peers with nothing pending, and returns the oldest
    /// pending message of each peer this worker now holds.
    async fn claim_outbox(&self, lease: &Lease) -> StoreResult<Vec<UftpMessage>>;
    async fn delivered(&self, seq: i64) -> StoreResult<()>;
    /// A failed attempt: retried at `next_attempt_at`, or given up when that is `None`.
    async fn delivery_failed(
        &self,
        seq: i64,
        error: &str,
        next_attempt_at: Option<&str>,
    ) -> StoreResult<()>;
    /// A message heatflex sent to a peer, by its MessageID.
    async fn sent_message(
        &self,
        peer_domain: &str,
        message_id: &str,
    ) -> StoreResult<Option<UftpMessage>>;
    /// Stores a peer's answer to a message heatflex sent; `false` if no such message.
    async fn record_peer_answer(
        &self,
        peer_domain: &str,
        message_id: &str,
        result: &str,
        reason: Option<&str>,
    ) -> StoreResult<bool>;
    /// The latest D-Prognosis sent to a peer for a congestion point, day and ISP duration.
    async fn prognosis_sent(
        &self,
        peer_domain: &str,
        congestion_point: &str,
        period: &str,
        isp_duration: &str,
    ) -> StoreResult<Option<UftpMessage>>;
    /// Of the DSOs `domains`, the one whose FlexRequest for `congestion_point` was received
    /// last.
    async fn latest_flex_requester(
        &self,
        congestion_point: &str,
        domains: &[String],
    ) -> StoreResult<Option<String>>;
    /// Messages queued and not yet delivered, to all peers.
    async fn outbox_depth(&self) -> StoreResult<i64>;
    /// Messages in order, optionally of one conversation; with `account`, only those of the
    /// congestion points its buildings sit on.
    async fn uftp_messages(
        &self,
        account: Option<&Owner>,
        conversation_id: Option<&str>,
        limit: i64,
        offset: i64,
    ) -> StoreResult<Vec<UftpMessage>>;
    /// The latest revision of each day's Metering message sent to a DSO for a metering point,
    /// from day `from` (`YYYY-MM-DD`) on: (day, revision, digest of its values).
    async fn latest_meterings(
        &self,
        dso_domain: &str,
        ean: &str,
        from: &str,
    ) -> StoreResult<Vec<(String, i64, String)>>;
    /// Records a Metering revision and queues its message, together; `false` (nothing written)
    /// when that revision was recorded already (by another replica).
    async fn record_metering(
        &self,
        owner: &Owner,
        sent: &MeteringSent,
        message: &NewUftpMessage,
    ) -> StoreResult<bool>;
    /// The Metering revisions sent for a building's local days `from..to` (`YYYY-MM-DD`), with
    /// the DSOs' answers.
    async fn meterings_sent(
        &self,
        owner: &Owner,
        building_id: &str,
        days: (&str, &str),
    ) -> StoreResult<Vec<MeteringSent>>;
}

/// Aggregator accounts and their API tokens (stored by the SHA-256 of the secret), and the key
/// that signs short-lived links.
#[async_trait::async_trait]
pub trait Accounts: Send + Sync {
    /// `false` when the account exists already.
    async fn create_account(&self, name: &Owner) -> StoreResult<bool>;
    /// Every account with its creation time.
    async fn accounts(&self) -> StoreResult<Vec<(Owner, String)>>;
    /// Stores a token under the digest of its secret; `false` when its account does not exist.
    async fn insert_token(&self, token: &ApiToken, digest: &str) -> StoreResult<bool>;
    /// The unrevoked token whose secret has this digest.
    async fn token_by_digest(&self, digest: &str) -> StoreResult<Option<ApiToken>>;
    /// Tokens (revoked ones too), of one account or all.
    async fn tokens(&self, account: Option<&Owner>) -> StoreResult<Vec<ApiToken>>;
    /// `false` when there is no such unrevoked token.
    async fn revoke_token(&self, id: &str) -> StoreResult<bool>;
    /// Tokens ever made (revoked ones too): zero only on a fresh database.
    async fn token_count(&self) -> StoreResult<i64>;
    /// The link-signing key, made on first use.
    async fn link_key(&self) -> StoreResult<LinkKey>;
}

/// What upserting an upload of meter intervals gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntervalsUpserted {
    Done {
        new: usize,
        replaced: usize,
    },
    /// Nothing written: a stored interval of another length overlaps the upload (its energy would
    /// be counted twice).
    OtherInterval {
        start: chrono::DateTime<chrono::Utc>,
        interval_s: i64,
    },
}

/// Each building's history: meter intervals and state samples, under its owner.
#[async_trait::async_trait]
pub trait History: Send + Sync {
    /// Stores an upload in one transaction, a row with a stored start replacing it.
    async fn upsert_intervals(
        &self,
        owner: &Owner,
        building_id: &str,
        batch: &crate::domain::history::MeterBatch,
    ) -> StoreResult<IntervalsUpserted>;
    /// The intervals starting in `[from, to)`, in order.
    async fn intervals(
        &self,
        owner: &Owner,
        building_id: &str,
        range: (chrono::DateTime<chrono::Utc>, chrono::DateTime<chrono::Utc>),
    ) -> StoreResult<Vec<crate::domain::history::StoredInterval>>;
    /// The state samples taken in `[from, to)`, in order, at most `limit`.
    async fn measurements(
        &self,
        owner: &Owner,
        building_id: &str,
        range: (chrono::DateTime<chrono::Utc>, chrono::DateTime<chrono::Utc>),
        limit: i64,
    ) -> StoreResult<Vec<Measurement>>;
    /// Removes intervals and samples older than `before` (the retention setting); how many.
    async fn prune_history(&self, before: chrono::DateTime<chrono::Utc>) -> StoreResult<u64>;
}

/// Weather locations and the days of weather submitted for them, under their owner.
#[async_trait::async_trait]
pub trait Weather: Send + Sync {
    /// Creates or replaces a location; `true` when new.
    async fn put_weather_location(
        &self,
        owner: &Owner,
        location: &crate::domain::weather::WeatherLocation,
    ) -> StoreResult<bool>;
    async fn weather_location(
        &self,
        owner: &Owner,
        name: &str,
    ) -> StoreResult<Option<crate::domain::weather::WeatherLocation>>;
    /// The owner's locations by name.
    async fn weather_locations(
        &self,
        owner: &Owner,
    ) -> StoreResult<Vec<crate::domain::weather::WeatherLocation>>;
    /// Creates or replaces a day of one kind; `true` when new.
    async fn put_weather(
        &self,
        owner: &Owner,
        weather: &crate::domain::weather::SubmittedWeather,
    ) -> StoreResult<bool>;
    /// The days of both kinds submitted for `location` from `first` to `last` (inclusive).
    async fn submitted_weather(
        &self,
        owner: &Owner,
        location: &str,
        dates: (NaiveDate, NaiveDate),
    ) -> StoreResult<Vec<crate::domain::weather::SubmittedWeather>>;
}

/// One parameter set a building has had.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ParameterVersion {
    pub version: i64,
    pub parameters: std::collections::BTreeMap<String, f64>,
    /// `registration` or `calibration <id>`.
    pub source: String,
    pub created_at: String,
}

/// What applying a parameter set gave.
#[derive(Debug, Clone, PartialEq)]
pub enum ParametersApplied {
    /// The new version and the one it replaced.
    Applied {
        version: i64,
        previous: i64,
    },
    /// A version from this source exists already (nothing written).
    AlreadyApplied(i64),
    NoBuilding,
}

/// The parameter sets of each building, under its owner.
#[async_trait::async_trait]
pub trait ParameterVersions: Send + Sync {
    /// In one transaction: keeps the building's current set as version 1 if it has no versions
    /// yet, stores `parameters` as the next version from `source`, and makes them the building's.
    async fn apply_parameters(
        &self,
        owner: &Owner,
        building_id: &str,
        parameters: &std::collections::BTreeMap<String, f64>,
        source: &str,
    ) -> StoreResult<ParametersApplied>;
    /// The building's versions, oldest first (empty: it has its registration's set only).
    async fn parameter_versions(
        &self,
        owner: &Owner,
        building_id: &str,
    ) -> StoreResult<Vec<ParameterVersion>>;
}

/// What storing a batch of telemetry gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TelemetryUpserted {
    pub new: usize,
    pub replaced: usize,
}

/// What reporting an instruction's status gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusPut {
    /// Stored, after the status it had (none: the first report).
    Stored {
        previous: Option<crate::domain::dispatch::InstructionStatus>,
    },
    /// Refused: the status cannot follow the one it has.
    Refused {
        current: crate::domain::dispatch::InstructionStatus,
    },
}

/// Houses' gateways, under their owner: registrations, telemetry, dispatched orders and the
/// instructions' statuses.
#[async_trait::async_trait]
pub trait Gateways: Send + Sync {
    /// Creates or replaces a building's gateway registration; `true` when new.
    async fn put_gateway(
        &self,
        owner: &Owner,
        building_id: &str,
        registration: &crate::domain::dispatch::GatewayRegistration,
    ) -> StoreResult<bool>;
    async fn gateway(
        &self,
        owner: &Owner,
        building_id: &str,
    ) -> StoreResult<Option<crate::domain::dispatch::GatewayRegistration>>;
    /// Stores telemetry samples (each with the id it gets if new) as state samples, in one
    /// transaction; a sample of a stored instant replaces it.
    async fn upsert_telemetry(
        &self,
        owner: &Owner,
        building_id: &str,
        samples: &[(String, crate::domain::dispatch::TelemetrySample)],
        received_at: &str,
    ) -> StoreResult<TelemetryUpserted>;
    /// The latest state sample at or before an instant, as telemetry.
    async fn latest_telemetry(
        &self,
        owner: &Owner,
        building_id: &str,
        at_or_before: chrono::DateTime<chrono::Utc>,
    ) -> StoreResult<Option<crate::domain::dispatch::TelemetrySample>>;
    /// The state samples of a building from `from` (inclusive) to `to` (exclusive), as telemetry,
    /// in time order.
    async fn telemetry_between(
        &self,
        owner: &Owner,
        building_id: &str,
        from: chrono::DateTime<chrono::Utc>,
        to: chrono::DateTime<chrono::Utc>,
    ) -> StoreResult<Vec<crate::domain::dispatch::TelemetrySample>>;
    /// What the owner's orders dispatch to a building between two instants (by order id).
    async fn dispatch_between(
        &self,
        owner: &Owner,
        building_id: &str,
        from: chrono::DateTime<chrono::Utc>,
        to: chrono::DateTime<chrono::Utc>,
    ) -> StoreResult<Vec<(String, crate::domain::dispatch::OptionDispatch)>>;
    /// Every building's dispatch of one of the owner's orders, by building id.
    async fn order_dispatches(
        &self,
        owner: &Owner,
        order_id: &str,
    ) -> StoreResult<Vec<crate::domain::dispatch::OptionDispatch>>;
    /// Records an instruction's status if it may follow the one stored.
    async fn put_instruction_status(
        &self,
        owner: &Owner,
        building_id: &str,
        instruction_id: &str,
        status: crate::domain::dispatch::InstructionStatus,
        reason: Option<&str>,
    ) -> StoreResult<StatusPut>;
    /// Records what a served plan expects of each step (instruction id, its time, W), replacing
    /// what an earlier plan expected of the same steps.
    async fn record_served(
        &self,
        owner: &Owner,
        building_id: &str,
        steps: &[(String, chrono::DateTime<chrono::Utc>, f64)],
    ) -> StoreResult<()>;
    /// What the plans served for a building expected of its steps from `from` to `to`
    /// (exclusive), by execution time.
    async fn served_between(
        &self,
        owner: &Owner,
        building_id: &str,
        from: chrono::DateTime<chrono::Utc>,
        to: chrono::DateTime<chrono::Utc>,
    ) -> StoreResult<Vec<(chrono::DateTime<chrono::Utc>, f64)>>;
    /// The statuses of a building's instructions with ids from `first` to `last`.
    async fn instruction_statuses(
        &self,
        owner: &Owner,
        building_id: &str,
        first: &str,
        last: &str,
    ) -> StoreResult<
        Vec<(
            String,
            crate::domain::dispatch::InstructionStatus,
            Option<String>,
        )>,
    >;
}

/// A twin's persisted day start (`migrations/*/20261225000000_twin_day_states.sql`).
#[derive(Debug, Clone, PartialEq)]
pub struct StoredDayState {
    /// SHA-256 of everything the warm-up read (the twin cache's key).
    pub key_digest: String,
    /// SHA-256 of the house as simulated: parameters, bidding zone, weather location, policy.
    pub house_digest: String,
    pub building_id: String,
    /// Simulation seconds of the day's start.
    pub day_start_s: i64,
    pub local_date: NaiveDate,
    pub measurement_id: Option<String>,
    /// `heatflex_house::NativePlant::state_bytes`.
    pub state: Vec<u8>,
}

/// Twins' persisted day starts.
#[async_trait::async_trait]
pub trait DayStates: Send + Sync {
    /// Stores each of `states` unless a state is stored under its key already (another
    /// replica's), in one transaction, and prunes each house's states of days more than a week
    /// before it.
    async fn put_day_states(&self, owner: &Owner, states: &[StoredDayState]) -> StoreResult<()>;
    /// The stored day starts of each of `building_ids` with a start in `from_s..=to_s`, per
    /// building the newest day first, then the latest written (a building without any is left
    /// out).
    async fn day_states_of(
        &self,
        owner: &Owner,
        building_ids: &[&str],
        (from_s, to_s): (i64, i64),
    ) -> StoreResult<std::collections::HashMap<String, Vec<StoredDayState>>>;
}

/// The day-ahead run's shards, one per DSO, congestion point and local day.
#[async_trait::async_trait]
pub trait DayAhead: Send + Sync {
    /// Queues the points found due that are not queued yet (by any replica); how many were new.
    async fn queue_day_ahead(
        &self,
        due: &[crate::domain::day_ahead::DayAheadDue],
    ) -> StoreResult<usize>;
    /// Takes the next queued shard, or one whose holder's lease ran out, under `lease`. A shard
    /// taken `max_attempts` times already whose lease ran out is failed instead.
    async fn claim_day_ahead(
        &self,
        lease: &Lease,
        max_attempts: i64,
    ) -> StoreResult<Option<crate::domain::day_ahead::DayAheadShard>>;
    /// Extends the lease on a shard still held; `false` when it was lost.
    async fn renew_day_ahead(
        &self,
        key: &crate::domain::day_ahead::DayAheadKey,
        lease: &Lease,
    ) -> StoreResult<bool>;
    /// Records a held shard's outcome; `false` when the lease was lost (the new holder's stands).
    async fn finish_day_ahead(
        &self,
        key: &crate::domain::day_ahead::DayAheadKey,
        lease: &Lease,
        outcome: &crate::domain::day_ahead::DayAheadOutcome,
    ) -> StoreResult<bool>;
    /// The shards of local day `period` (or the latest 1,000), by DSO and point.
    async fn day_ahead_shards(
        &self,
        period: Option<NaiveDate>,
    ) -> StoreResult<Vec<crate::domain::day_ahead::DayAheadShard>>;
}

/// Everything a running service keeps.
pub trait Database:
    Records
    + EvaluationJobs
    + UftpLog
    + Accounts
    + History
    + Weather
    + ParameterVersions
    + Gateways
    + DayStates
    + DayAhead
{
}

impl<T> Database for T where
    T: Records
        + EvaluationJobs
        + UftpLog
        + Accounts
        + History
        + Weather
        + ParameterVersions
        + Gateways
        + DayStates
        + DayAhead
{
}

fn now() -> String {
    timestamp(chrono::Utc::now())
}

fn timestamp(t: chrono::DateTime<chrono::Utc>) -> String {
    t.to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
}

/// A stored RFC 3339 time.
fn parse_time(text: &str) -> StoreResult<chrono::DateTime<chrono::Utc>> {
    chrono::DateTime::parse_from_rfc3339(text)
        .map(|t| t.with_timezone(&chrono::Utc))
        .map_err(|e| sqlx::Error::Decode(e.into()))
}

/// A stored value that does not read as its type.
fn decode_error(e: String) -> StoreError {
    sqlx::Error::Decode(e.into())
}

fn decode<T: DeserializeOwned>(text: &str) -> StoreResult<T> {
    serde_json::from_str(text).map_err(|e| sqlx::Error::Decode(Box::new(e)))
}

fn encode<T: Serialize>(value: &T) -> StoreResult<String> {
    serde_json::to_string(value).map_err(|e| sqlx::Error::Encode(Box::new(e)))
}

/// Building ids are listed in a statement this many at a time (within every backend's limit on
/// bound parameters).
pub(crate) const IDS_PER_STATEMENT: usize = 500;

/// `$first, $first+1, …` for `count` bound parameters.
pub(crate) fn placeholders(first: usize, count: usize) -> String {
    (first..first + count)
        .map(|i| format!("${i}"))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Store {
    /// Connects to the database and brings its schema up to date: a SQLite file is created if
    /// missing; a PostgreSQL database must exist (its tables are made on first start).
    pub async fn open(url: &DatabaseUrl) -> StoreResult<Self> {
        sqlx::any::install_default_drivers();
        let backend = url.backend();
        let pool = match backend {
            Backend::Sqlite => {
                AnyPoolOptions::new()
                    .max_connections(4)
                    .after_connect(|conn, _| {
                        Box::pin(async move {
                            // Readers do not wait for the writer; a writer waits its turn (up to
                            // 10 s) instead of failing at once; a commit is durable at the next
                            // checkpoint, which WAL makes safe against corruption. Checkpoints
                            // run in the background ([`Store::run_checkpoints`]); a commit does
                            // one itself only past 10,000 pages of log, should they fall behind.
                            use sqlx::Executor;
                            for pragma in [
                                "PRAGMA journal_mode = WAL",
                                "PRAGMA synchronous = NORMAL",
                                "PRAGMA foreign_keys = ON",
                                "PRAGMA busy_timeout = 10000",
                                "PRAGMA wal_autocheckpoint = 10000",
                            ] {
                                conn.execute(pragma).await?;
                            }
                            Ok(())
                        })
                    })
                    .connect(&url.connection_string())
                    .await?
            }
            Backend::Postgres => {
                // One connection first: the pool would report a refused connection, a wrong
                // password or a missing database only as a timeout.
                use sqlx::Connection;
                sqlx::AnyConnection::connect(&url.connection_string())
                    .await?
                    .close()
                    .await?;
                AnyPoolOptions::new()
                    .max_connections(8)
                    .acquire_timeout(std::time::Duration::from_secs(10))
                    .connect(&url.connection_string())
                    .await?
            }
        };
        match backend {
            // On a connection of its own without foreign-key enforcement: a migration that
            // rebuilds a table (SQLite cannot drop or change a constraint in place) copies it and
            // replaces the old one, which enforcement would refuse for the rows that refer to it.
            Backend::Sqlite => {
                use sqlx::{Connection, Executor};
                let mut conn = sqlx::AnyConnection::connect(&url.connection_string()).await?;
                conn.execute("PRAGMA busy_timeout = 10000").await?;
                conn.execute("PRAGMA foreign_keys = OFF").await?;
                sqlx::migrate!("./migrations/sqlite").run(&mut conn).await?;
                conn.close().await?;
            }
            // Replicas starting together migrate one at a time (the migrator takes a database
            // lock).
            Backend::Postgres => sqlx::migrate!("./migrations/postgres").run(&pool).await?,
        }
        Ok(Self {
            pool,
            url: url.clone(),
            clock: crate::domain::Clock::system(),
        })
    }

    /// The same store with its leases and retry times on `clock`, the service's.
    pub fn on_clock(self, clock: crate::domain::Clock) -> Self {
        Self { clock, ..self }
    }

    /// The service's time now, as leases and retry times are stored.
    fn clock_now(&self) -> String {
        timestamp(self.clock.now())
    }

    /// The end of a lease taken now, on the service's clock.
    fn lease_end(&self, lease: &Lease) -> String {
        timestamp(self.clock.now() + lease.duration)
    }

    pub fn backend(&self) -> Backend {
        self.url.backend()
    }

    /// The newest migration applied, and how many are.
    pub async fn schema_version(&self) -> StoreResult<(i64, i64)> {
        sqlx::query_as("SELECT MAX(version), COUNT(*) FROM _sqlx_migrations WHERE success")
            .fetch_one(&self.pool)
            .await
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Copies a SQLite file's write-ahead log into the database every second, away from the
    /// requests: a commit that had to checkpoint itself (every 1,000 pages by default, about 75
    /// answered FlexRequests) waited for the file's fsync, tens of milliseconds. Passive: it
    /// never blocks a reader or the writer. Returns when the pool closes; PostgreSQL needs none.
    pub async fn run_checkpoints(self) {
        if self.backend() != Backend::Sqlite {
            return;
        }
        loop {
            tokio::time::sleep(std::time::Duration::from_secs(1)).await;
            match sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
                .execute(&self.pool)
                .await
            {
                Ok(_) => {}
                Err(sqlx::Error::PoolClosed) => return,
                Err(e) => tracing::warn!(error = %e, "SQLite checkpoint"),
            }
        }
    }

    /// A transaction for a read followed by a write. On SQLite it takes the write lock when it
    /// begins (`BEGIN IMMEDIATE`): a deferred transaction that reads first and writes later fails
    /// at once (SQLITE_BUSY, no waiting) when another connection wrote in between, as the
    /// lease-claiming workers do all the time; an immediate one waits its turn under the busy
    /// timeout instead, and every such transaction runs alone. On PostgreSQL writers run side by
    /// side: where a read decides a write, [`Store::exclusive_tx`] or a row lock keeps them apart.
    async fn write_tx(&self) -> StoreResult<Transaction> {
        match self.backend() {
            Backend::Sqlite => self.pool.begin_with("BEGIN IMMEDIATE").await,
            Backend::Postgres => self.pool.begin().await,
        }
    }

    /// The system instant at which the service clock asked for (`start`, `speed`) read `start`:
    /// the stored anchor when it was asked for before (a restart, a replica), else now, stored.
    pub async fn clock_anchor(
        &self,
        start: chrono::DateTime<chrono::Utc>,
        speed: f64,
    ) -> StoreResult<(chrono::DateTime<chrono::Utc>, bool)> {
        let requested = timestamp(start);
        let mut tx = self.exclusive_tx("service_clock").await?;
        let stored = sqlx::query(
            "SELECT requested_start, speed, real_anchor FROM service_clock WHERE id = 1",
        )
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(row) = stored {
            use sqlx::Row;
            let (was, was_speed, anchor): (String, f64, String) = (
                row.try_get("requested_start")?,
                row.try_get("speed")?,
                row.try_get("real_anchor")?,
            );
            if was == requested && was_speed == speed {
                tx.rollback().await?;
                return Ok((parse_time(&anchor)?, false));
            }
        }
        let anchor = chrono::Utc::now();
        sqlx::query(
            "INSERT INTO service_clock (id, requested_start, speed, real_anchor, updated_at)
             VALUES (1, $1, $2, $3, $4)
             ON CONFLICT (id) DO UPDATE SET requested_start = excluded.requested_start,
                 speed = excluded.speed, real_anchor = excluded.real_anchor,
                 updated_at = excluded.updated_at",
        )
        .bind(&requested)
        .bind(speed)
        .bind(timestamp(anchor))
        .bind(now())
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok((anchor, true))
    }

    /// A write transaction that runs alone among those with the same `key`, whichever replica
    /// runs them (PostgreSQL: a transaction-scoped advisory lock on the key's hash; SQLite:
    /// every write transaction runs alone already).
    async fn exclusive_tx(&self, key: &str) -> StoreResult<Transaction> {
        let mut tx = self.write_tx().await?;
        if self.backend() == Backend::Postgres {
            sqlx::query("SELECT 1 FROM (SELECT pg_advisory_xact_lock(hashtext($1))) AS locked")
                .bind(key)
                .execute(&mut *tx)
                .await?;
        }
        Ok(tx)
    }

    /// How a claim's `SELECT` skips rows that another replica's open claim holds (PostgreSQL);
    /// SQLite runs one claim at a time and has no row locks.
    fn skip_locked(&self) -> &'static str {
        match self.backend() {
            Backend::Sqlite => "",
            Backend::Postgres => " FOR UPDATE SKIP LOCKED",
        }
    }

    /// The next insertion number of `table` (its `seq` column): one more than the largest on
    /// SQLite, whose writers take turns; the table's sequence on PostgreSQL, whose concurrent
    /// writers would otherwise pick the same number.
    fn next_seq(&self, table: &str) -> String {
        match self.backend() {
            Backend::Sqlite => format!("(SELECT COALESCE(MAX(seq), 0) + 1 FROM {table})"),
            Backend::Postgres => format!("nextval('{table}_seq')"),
        }
    }
}
