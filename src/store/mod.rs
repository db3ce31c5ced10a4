//! Persistence behind one interface, two backends: SQLite (the default: one file, one
//! writer connection, group commit) and PostgreSQL (several stateless replicas on one
//! database). The app depends on [`Store`] only; which backend serves it is chosen by the
//! database URL (`sqlite:…` or `postgres://…`) in [`Store::connect`].
//!
//! The store knows rows and transactions, nothing about HTTP, gRPC or the numerics: it takes
//! and returns the plain domain records below, with JSON documents as [`serde_json::Value`] or
//! text. The schemas and their rationale live in `migrations/` (SQLite) and
//! `migrations/postgres/`; queries are runtime `query_as` calls mapped with
//! `#[derive(sqlx::FromRow)]` row types ([`rows`]), so the store tests against real databases
//! are the safety net. One file per concern and backend:
//!
//! | concern | SQLite | PostgreSQL |
//! |---|---|---|
//! | connection, migrations | `sqlite/mod.rs` | `postgres/mod.rs` |
//! | fleets and motors | `sqlite/motors.rs` | `postgres/motors.rs` |
//! | cycles | `sqlite/cycles.rs` (+ `group.rs`, group commit) | `postgres/cycles.rs` |
//! | jobs | `sqlite/jobs.rs` | `postgres/jobs.rs` (claims with `SKIP LOCKED`, leases) |
//! | RUL and live state | `sqlite/rul.rs` | `postgres/rul.rs` |
//! | tokens | `sqlite/tokens.rs` | `postgres/tokens.rs` |
//! | overview | `sqlite/overview.rs` | `postgres/overview.rs` |
//!
//! Dispatch is static (an enum, no `sqlx::Any`): the SQLite path keeps its single writer and
//! its prepared-statement cache, the PostgreSQL path uses PostgreSQL's own locking.

/// The job columns every job query selects (a macro, so queries stay `&'static str`:
/// sqlx 0.9 takes only literal SQL unless a string is audited).
macro_rules! job_columns {
    () => {
        "job_id, motor_id, status, progress, params, result, error, attempts, cancel_requested, \
         created_at, started_at, finished_at"
    };
}

/// The motor columns every motor query selects.
macro_rules! motor_columns {
    () => {
        "motor_id, tenant, fleet_id, name, spec, labels, auto_prognosis, created_at, retired_at"
    };
}

mod blob;
pub mod overview;
mod postgres;
mod rows;
mod sqlite;
pub mod systems;
mod tokens;

pub use blob::{decode_f64s, encode_f64s};
pub use postgres::PgStore;
pub use sqlite::SqliteStore;
pub use systems::{SystemRow, VehicleJobRow, VehicleJobStatus, VehicleRow};
pub use tokens::TokenRow;

use crate::core::estimate::CycleData;
use overview::OverviewRow;
use serde_json::Value;
use std::collections::BTreeMap;
use std::time::Duration;

/// Labels: a flat map of string keys to string values.
pub type Labels = BTreeMap<String, String>;

/// A store failure.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// A row that must be unique already exists (the constraint's table is named).
    #[error("duplicate {0}")]
    Duplicate(&'static str),
    /// The job queue holds `capacity` queued jobs already.
    #[error("job queue full ({capacity} queued)")]
    QueueFull {
        /// Configured capacity.
        capacity: u32,
    },
    /// Cycle `cycles[index]` of a batch is stored already with different samples.
    #[error("cycle {cycle} is already stored with different samples")]
    CycleConflict {
        /// Position in the batch.
        index: usize,
        /// Cycle index.
        cycle: u32,
    },
    /// The motor's fleet does not exist (and the insert was not asked to create it).
    #[error("fleet {0} does not exist")]
    MissingFleet(String),
    /// A stored document does not decode (a bug or a hand-edited database).
    #[error("corrupt stored {what}: {reason}")]
    Corrupt {
        /// Which column.
        what: &'static str,
        /// Why it does not decode.
        reason: String,
    },
    /// Any database error.
    #[error(transparent)]
    Sqlx(#[from] sqlx::Error),
}

/// A fleet row.
#[derive(Clone, Debug, PartialEq)]
pub struct Fleet {
    /// Client-chosen id.
    pub fleet_id: String,
    /// Labels.
    pub labels: Labels,
    /// Creation time (RFC 3339, UTC).
    pub created_at: String,
    /// Number of motors in the fleet (retired included).
    pub motors: i64,
}

/// A motor row.
#[derive(Clone, Debug, PartialEq)]
pub struct Motor {
    /// Id.
    pub motor_id: i64,
    /// Tenant the motor belongs to.
    pub tenant: String,
    /// Fleet, if any.
    pub fleet_id: Option<String>,
    /// The spec's name.
    pub name: String,
    /// The MOTOR.json document as stored (validated at creation).
    pub spec: Value,
    /// Labels.
    pub labels: Labels,
    /// Live-RUL options, if the motor opted in.
    pub auto_prognosis: Option<Value>,
    /// Creation time.
    pub created_at: String,
    /// Retirement time, if retired.
    pub retired_at: Option<String>,
}

/// What a new motor row holds.
#[derive(Clone, Debug)]
pub struct NewMotor {
    /// Tenant.
    pub tenant: String,
    /// Fleet of the tenant.
    pub fleet_id: Option<String>,
    /// Create the fleet (with no labels) if it does not exist; otherwise a missing fleet is
    /// [`StoreError::MissingFleet`].
    pub create_fleet: bool,
    /// Name.
    pub name: String,
    /// The validated MOTOR.json document.
    pub spec: Value,
    /// Labels.
    pub labels: Labels,
    /// Live-RUL options.
    pub auto_prognosis: Option<Value>,
}

/// Raw samples of a cycle, as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleSamples {
    /// Cycle index.
    pub cycle: u32,
    /// Sample period (s).
    pub dt: f64,
    /// Voltage samples, little-endian f64 bytes.
    pub voltage: Vec<u8>,
    /// Current samples, little-endian f64 bytes.
    pub current: Vec<u8>,
    /// Speed samples, little-endian f64 bytes.
    pub speed: Vec<u8>,
}

impl CycleSamples {
    /// Number of samples.
    pub fn samples(&self) -> usize {
        self.speed.len() / 8
    }
}

/// A cycle to insert together with its estimate.
#[derive(Clone, Debug)]
pub struct NewCycle {
    /// The samples.
    pub samples: CycleSamples,
    /// Performance S of the estimate (denormalised for queries).
    pub performance: f64,
    /// The estimate document.
    pub estimate: Value,
}

/// A stored estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredEstimate {
    /// Cycle index.
    pub cycle: u32,
    /// The estimate document.
    pub estimate: Value,
    /// When the cycle was stored (the `cycle.created_at` column: RFC 3339, UTC, ms).
    pub received_at: String,
}

/// What [`Store::store_cycles`] did with one cycle of a batch.
#[derive(Clone, Debug, PartialEq)]
pub struct CycleWrite {
    /// When the row was stored (RFC 3339, UTC, ms): now for a new cycle, the first upload's
    /// time for an identical re-upload.
    pub received_at: String,
    /// `None`: stored by this call; `Some`: stored already with the same samples, and this
    /// is its stored estimate.
    pub existing: Option<Value>,
}

/// A range of receive times (`cycle.created_at`) in the store's RFC 3339 text: `since`
/// inclusive, `until` exclusive. The store compares the text (one fixed-width UTC form, so
/// text order is time order); the app builds the bounds
/// ([`crate::app::time::TimeRange::store_filter`]).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReceivedRange {
    /// Only cycles received at or after this time.
    pub since: Option<String>,
    /// Only cycles received before this time.
    pub until: Option<String>,
}

/// Job status, as stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JobStatus {
    /// Waiting for a worker.
    Queued,
    /// Claimed by a worker.
    Running,
    /// Finished with a result.
    Succeeded,
    /// Finished with an error.
    Failed,
    /// Cancelled by a client.
    Cancelled,
}

impl JobStatus {
    /// The stored / API name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Succeeded => "succeeded",
            Self::Failed => "failed",
            Self::Cancelled => "cancelled",
        }
    }

    /// Parses the stored name.
    pub fn parse(s: &str) -> Option<Self> {
        [
            Self::Queued,
            Self::Running,
            Self::Succeeded,
            Self::Failed,
            Self::Cancelled,
        ]
        .into_iter()
        .find(|x| x.as_str() == s)
    }

    /// True for succeeded, failed and cancelled.
    pub fn is_terminal(self) -> bool {
        matches!(self, Self::Succeeded | Self::Failed | Self::Cancelled)
    }
}

/// A job row.
#[derive(Clone, Debug, PartialEq)]
pub struct Job {
    /// Id.
    pub job_id: i64,
    /// Motor the job is for.
    pub motor_id: i64,
    /// Status.
    pub status: JobStatus,
    /// Progress 0..1.
    pub progress: f64,
    /// Request parameters (seed fixed).
    pub params: Value,
    /// Result document (succeeded jobs).
    pub result: Option<Value>,
    /// Failure reason (failed jobs).
    pub error: Option<String>,
    /// Times a worker claimed the job.
    pub attempts: i64,
    /// A client asked to cancel the running job.
    pub cancel_requested: bool,
    /// Creation time.
    pub created_at: String,
    /// Last claim time.
    pub started_at: Option<String>,
    /// Finish time.
    pub finished_at: Option<String>,
}

/// Where a motor's latest prognosis came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RulSource {
    /// A finished prognosis job.
    Job,
    /// The live particle filter.
    Live,
}

impl RulSource {
    /// Stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Job => "job",
            Self::Live => "live",
        }
    }
}

/// A motor's latest prognosis.
#[derive(Clone, Debug, PartialEq)]
pub struct RulRecord {
    /// Motor.
    pub motor_id: i64,
    /// Motor's fleet.
    pub fleet_id: Option<String>,
    /// Motor's name.
    pub name: String,
    /// Source.
    pub source: String,
    /// Job, for job results.
    pub job_id: Option<i64>,
    /// The cycle the prognosis was computed at.
    pub current_cycle: u32,
    /// Lower bound of the system RUL interval.
    pub system_rul_lower: f64,
    /// The prognosis document.
    pub result: Value,
    /// Last cycle uploaded for the motor (for the age).
    pub last_cycle: Option<u32>,
    /// When it was written.
    pub updated_at: String,
}

/// A prognosis written as a motor's latest: the full document, the summary the fleet views
/// read (`rul_summary`, a projection of the document) and the numbers the fleet list ranks by
/// ([`Store::rul_page`]).
#[derive(Clone, Copy, Debug)]
pub struct RulDoc<'a> {
    /// The prognosis document.
    pub result: &'a Value,
    /// Its summary.
    pub summary: &'a Value,
    /// The lower bound of its system RUL (+∞ beyond the horizon).
    pub lower: f64,
    /// S at the prognosis cycle.
    pub current: f64,
    /// The failure threshold on S.
    pub threshold: f64,
    /// The median system EOL (`None`: beyond the horizon).
    pub eol_median: Option<u32>,
}

/// A motor's stored live filter ([`Store::get_live`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LiveRecord {
    /// The last cycle folded into the checkpoint.
    pub checkpoint_cycle: u32,
    /// The checkpoint: the filter's state at `checkpoint_cycle`.
    pub state: Vec<u8>,
    /// The cycles folded in after it, ascending, each with its journal entry.
    pub journal: Vec<(u32, Vec<u8>)>,
}

impl LiveRecord {
    /// Its version.
    pub fn version(&self) -> LiveVersion {
        LiveVersion {
            checkpoint_cycle: self.checkpoint_cycle,
            last_cycle: self.journal.last().map_or(self.checkpoint_cycle, |j| j.0),
            journal: self.journal.len() as u64,
        }
    }
}

/// Which live filter is stored: equal versions are the same filter (a checkpoint is
/// rewritten only at a newer cycle, and journal entries are only appended after the newest).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LiveVersion {
    /// The last cycle folded into the checkpoint.
    pub checkpoint_cycle: u32,
    /// The last cycle folded in at all.
    pub last_cycle: u32,
    /// Journal entries after the checkpoint.
    pub journal: u64,
}

/// `remaining` of a [`RiskKey`] beyond the search horizon (or without a prognosis): after every
/// cycle count.
pub const REMAINING_NONE: i64 = 1 << 62;

/// The fleet list's order, computed by the database ([`Store::rul_page`]): `status` 0 failed
/// (S below its threshold, or the median EOL reached by the last uploaded cycle), 1 due (the
/// remaining life at its lower bound, i.e. the system RUL's lower bound less the cycles uploaded
/// since the prognosis, is at most the page's `due_within`), 2 healthy, 3 no prognosis; then
/// `remaining` ([`REMAINING_NONE`] beyond the horizon); then the id. Ordered as the tuple.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct RiskKey {
    /// 0 failed, 1 due, 2 healthy, 3 no prognosis.
    pub status: i64,
    /// The remaining life's lower bound in cycles, or [`REMAINING_NONE`].
    pub remaining: i64,
    /// The motor.
    pub motor_id: i64,
}

/// A page of the fleet list ([`Store::rul_page`]).
#[derive(Clone, Debug, Default)]
pub struct RiskQuery {
    /// Rows strictly after this key.
    pub after: Option<RiskKey>,
    /// At most this many rows.
    pub limit: u32,
    /// The due rule's bound in cycles.
    pub due_within: u32,
}

/// Filter of the RUL and motor lists.
#[derive(Clone, Debug, Default)]
pub struct MotorFilter {
    /// Only motors of this tenant (always applied; empty matches nothing).
    pub tenant: String,
    /// Only motors of this fleet.
    pub fleet_id: Option<String>,
    /// Only motors whose own or fleet labels contain every pair.
    pub labels: Labels,
    /// Include retired motors.
    pub include_retired: bool,
}

/// What an acknowledged write survives (`serve --durability`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Durability {
    /// WAL with `synchronous = NORMAL`: a commit is written to the WAL without an fsync. An
    /// acknowledged write survives a crash or kill of the process, but the last commits
    /// may be lost on a power cut or kernel crash (the database stays consistent).
    #[default]
    Normal,
    /// WAL with `synchronous = FULL`: every commit is fsynced before it is acknowledged, so
    /// it survives a power cut too. Concurrent uploads are grouped into one commit (one
    /// fsync) to keep the throughput.
    Full,
}

/// How a store is opened ([`Store::connect`]).
#[derive(Clone, Debug)]
pub struct StoreOptions {
    /// Connections in the pool (SQLite: reader connections beside the one writer).
    pub max_connections: u32,
    /// SQLite only: what an acknowledged write survives. PostgreSQL commits are as durable
    /// as the server's `synchronous_commit` makes them.
    pub durability: Durability,
    /// PostgreSQL only: this replica's name in `job.claimed_by`. A replica restarted under
    /// the same name takes its interrupted jobs back at once instead of waiting for their
    /// leases to expire. Default: a random name per process.
    pub replica_id: Option<String>,
    /// PostgreSQL only: how long a claimed job stays leased without a heartbeat. A running
    /// job whose replica stopped renewing it (crash, kill, partition) goes back to the
    /// queue after this and is claimed by another replica.
    pub job_lease: Duration,
}

impl Default for StoreOptions {
    fn default() -> Self {
        Self {
            max_connections: 8,
            durability: Durability::Normal,
            replica_id: None,
            job_lease: Duration::from_secs(30),
        }
    }
}

/// The store the app depends on: one of the two backends, chosen by the URL scheme.
#[derive(Clone, Debug)]
pub enum Store {
    /// One SQLite file: a pool of readers and one writer connection.
    Sqlite(SqliteStore),
    /// A PostgreSQL database, possibly shared by several replicas.
    Postgres(PgStore),
}

pub(crate) fn json_text(v: &Value) -> String {
    v.to_string()
}

pub(crate) fn parse_json(what: &'static str, s: &str) -> Result<Value, StoreError> {
    serde_json::from_str(s).map_err(|e| StoreError::Corrupt {
        what,
        reason: e.to_string(),
    })
}

pub(crate) fn parse_labels(s: &str) -> Result<Labels, StoreError> {
    serde_json::from_str(s).map_err(|e| StoreError::Corrupt {
        what: "labels",
        reason: e.to_string(),
    })
}

pub(crate) fn labels_text(l: &Labels) -> String {
    serde_json::to_string(l).unwrap_or_else(|_| "{}".into())
}

pub(crate) fn cycle_u32(v: i64) -> Result<u32, StoreError> {
    u32::try_from(v).map_err(|_| StoreError::Corrupt {
        what: "cycle",
        reason: format!("{v} out of range"),
    })
}

/// `labels` JSON object contains every pair of `wanted` (checked in Rust: label filters are
/// small and the candidate set is already narrowed by fleet).
pub(crate) fn labels_match(motor: &Labels, fleet: &Labels, wanted: &Labels) -> bool {
    wanted
        .iter()
        .all(|(k, v)| motor.get(k).or_else(|| fleet.get(k)) == Some(v))
}

/// The motors of `rows` (ascending id, already narrowed by tenant, fleet and retirement) whose
/// labels match, at most `limit`; `fleets` maps fleet ids to their labels.
pub(crate) fn matching_motors(
    rows: impl IntoIterator<Item = Motor>,
    fleets: &BTreeMap<String, Labels>,
    wanted: &Labels,
    out: &mut Vec<Motor>,
    limit: usize,
) {
    let empty = Labels::new();
    for m in rows {
        if out.len() >= limit {
            return;
        }
        let fl = m
            .fleet_id
            .as_ref()
            .and_then(|f| fleets.get(f))
            .unwrap_or(&empty);
        if labels_match(&m.labels, fl, wanted) {
            out.push(m);
        }
    }
}

impl Store {
    /// Opens (creating if missing) the SQLite database at `url` (`sqlite://path.db`,
    /// `sqlite::memory:`) or connects to the PostgreSQL database at `postgres://…`, and runs
    /// that backend's embedded migrations.
    ///
    /// # Errors
    /// A bad URL, an unreadable file, an unreachable server or a failed migration.
    pub async fn open(url: &str, max_connections: u32) -> Result<Self, StoreError> {
        Self::open_with(url, max_connections, Durability::Normal).await
    }

    /// [`Store::open`] with a durability mode.
    ///
    /// # Errors
    /// As [`Store::open`].
    pub async fn open_with(
        url: &str,
        max_connections: u32,
        durability: Durability,
    ) -> Result<Self, StoreError> {
        Self::connect(
            url,
            &StoreOptions {
                max_connections,
                durability,
                ..StoreOptions::default()
            },
        )
        .await
    }

    /// Opens the backend the URL names: `postgres://` or `postgresql://` is PostgreSQL,
    /// anything else SQLite.
    ///
    /// # Errors
    /// As [`Store::open`].
    pub async fn connect(url: &str, options: &StoreOptions) -> Result<Self, StoreError> {
        if is_postgres_url(url) {
            Ok(Self::Postgres(PgStore::open(url, options).await?))
        } else {
            Ok(Self::Sqlite(SqliteStore::open(url, options).await?))
        }
    }

    /// Closes the pools (waits for connections to be returned).
    pub async fn close(&self) {
        match self {
            Self::Sqlite(s) => s.close().await,
            Self::Postgres(s) => s.close().await,
        }
    }

    /// `sqlite` or `postgres`.
    pub fn backend(&self) -> &'static str {
        match self {
            Self::Sqlite(_) => "sqlite",
            Self::Postgres(_) => "postgres",
        }
    }

    /// The lease of a claimed job, if this backend uses leases (PostgreSQL): the job runner
    /// renews it ([`Store::renew_job_lease`]) at a third of this while the job runs.
    pub fn job_lease(&self) -> Option<Duration> {
        match self {
            Self::Sqlite(_) => None,
            Self::Postgres(s) => Some(s.job_lease()),
        }
    }
}

/// True for a PostgreSQL URL.
pub fn is_postgres_url(url: &str) -> bool {
    url.starts_with("postgres://") || url.starts_with("postgresql://")
}

/// Delegates each listed method to the backend (static dispatch).
macro_rules! delegate {
    ($( $(#[$m:meta])* pub async fn $name:ident(&self $(, $arg:ident : $ty:ty)* $(,)?) -> $ret:ty; )*) => {
        impl Store {
            $(
                $(#[$m])*
                pub async fn $name(&self $(, $arg: $ty)*) -> $ret {
                    match self {
                        Self::Sqlite(s) => s.$name($($arg),*).await,
                        Self::Postgres(s) => s.$name($($arg),*).await,
                    }
                }
            )*
        }
    };
}

delegate! {
    /// A trivial query, for readiness checks.
    ///
    /// # Errors
    /// The database is unreachable.
    pub async fn ping(&self) -> Result<(), StoreError>;

    // ------------------------------------------------------------ fleets and motors

    /// Creates the fleet or replaces its labels.
    ///
    /// # Errors
    /// Database errors.
    pub async fn put_fleet(&self, tenant: &str, fleet_id: &str, labels: &Labels) -> Result<Fleet, StoreError>;

    /// One fleet.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_fleet(&self, tenant: &str, fleet_id: &str) -> Result<Option<Fleet>, StoreError>;

    /// The tenant's fleets, by id.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_fleets(&self, tenant: &str) -> Result<Vec<Fleet>, StoreError>;

    /// Inserts a motor; its fleet, if it does not exist yet, is created (with no labels) when
    /// `create_fleet` is set, and is an error otherwise (one transaction either way).
    ///
    /// # Errors
    /// [`StoreError::MissingFleet`]; database errors.
    pub async fn insert_motor(&self, m: &NewMotor) -> Result<Motor, StoreError>;

    /// One motor.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_motor(&self, motor_id: i64) -> Result<Option<Motor>, StoreError>;

    /// Motors matching `filter`, by id, after `after` (keyset paging), at most `limit`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_motors(&self, filter: &MotorFilter, after: i64, limit: u32) -> Result<Vec<Motor>, StoreError>;

    /// Marks a motor retired. Returns false if it was already retired.
    ///
    /// # Errors
    /// Database errors.
    pub async fn retire_motor(&self, motor_id: i64) -> Result<bool, StoreError>;

    // ------------------------------------------------------------ cycles

    /// Stores a batch of cycles with their estimates in one transaction, all or nothing.
    /// A cycle already stored with byte-identical samples (and dt) is left alone and its
    /// stored estimate returned (`existing: Some`); a new one is inserted (`None`). Either
    /// way the row's receive time comes back. The insert is tried
    /// first (`on conflict do nothing`), so a new cycle costs no extra read. Concurrent
    /// uploads of the same cycle (other tasks, other replicas) store it once: the loser's
    /// insert waits for the winner's commit and then finds its row.
    ///
    /// # Errors
    /// [`StoreError::CycleConflict`] if a cycle is stored with different samples; nothing is
    /// written then.
    pub async fn store_cycles(&self, motor_id: i64, cycles: &[NewCycle]) -> Result<Vec<CycleWrite>, StoreError>;

    /// Estimates of a motor with cycle > `after` received within `received`, ascending by
    /// cycle, at most `limit`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_estimates(&self, motor_id: i64, after: Option<u32>, received: &ReceivedRange, limit: u32) -> Result<Vec<StoredEstimate>, StoreError>;

    /// Highest cycle index uploaded for the motor.
    ///
    /// # Errors
    /// Database errors.
    pub async fn last_cycle(&self, motor_id: i64) -> Result<Option<u32>, StoreError>;

    /// The samples of one stored cycle (`None`: the motor's last cycle), decoded.
    ///
    /// # Errors
    /// Database errors; [`StoreError::Corrupt`] for an undecodable blob.
    pub async fn cycle_data(&self, motor_id: i64, cycle: Option<u32>) -> Result<Option<(u32, CycleData)>, StoreError>;

    // ------------------------------------------------------------ jobs

    /// Queues a job, unless `capacity` jobs are queued already.
    ///
    /// # Errors
    /// [`StoreError::QueueFull`].
    pub async fn create_job(&self, motor_id: i64, params: &Value, capacity: u32) -> Result<Job, StoreError>;

    /// One job.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_job(&self, job_id: i64) -> Result<Option<Job>, StoreError>;

    /// Jobs of a motor, newest first.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_jobs(&self, motor_id: i64, limit: u32) -> Result<Vec<Job>, StoreError>;

    /// Atomically claims the oldest queued job, so a job is handed to exactly one worker
    /// (SQLite: one `UPDATE … RETURNING` on the single writer; PostgreSQL: `FOR UPDATE SKIP
    /// LOCKED`, after re-queueing running jobs whose lease expired).
    ///
    /// # Errors
    /// Database errors.
    pub async fn claim_next_job(&self) -> Result<Option<Job>, StoreError>;

    /// Renews the lease of a job this process runs (PostgreSQL; SQLite has no leases and
    /// answers `Some(false)`). Returns `None` if the job is no longer this replica's (it
    /// finished, or its lease expired and it was re-queued), else whether a client asked to
    /// cancel it (possibly through another replica).
    ///
    /// # Errors
    /// Database errors.
    pub async fn renew_job_lease(&self, job_id: i64) -> Result<Option<bool>, StoreError>;

    /// Records progress of a running job.
    ///
    /// # Errors
    /// Database errors.
    pub async fn set_job_progress(&self, job_id: i64, progress: f64) -> Result<(), StoreError>;

    /// Finishes a running job with a result, and makes the result the motor's latest prognosis
    /// in the same transaction. Returns false if the job was no longer running (for this
    /// claim: PostgreSQL fences on the claim's attempt) or a cancel was accepted meanwhile
    /// (the caller then finishes it `cancelled`): the database serialises this update and the
    /// cancel's, so a cancel answered 200 always ends `cancelled`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn succeed_job(&self, job: &Job, posterior: &Value, current_cycle: u32, rul: RulDoc<'_>) -> Result<bool, StoreError>;

    /// Finishes a running job as failed (or cancelled) with a reason.
    ///
    /// # Errors
    /// Database errors.
    pub async fn finish_job(&self, job_id: i64, status: JobStatus, error: Option<&str>) -> Result<(), StoreError>;

    /// Puts a running job back in the queue (the worker stopped for a shutdown).
    ///
    /// # Errors
    /// Database errors.
    pub async fn requeue_job(&self, job_id: i64) -> Result<(), StoreError>;

    /// At startup: jobs left `running` by a previous process were interrupted; each such row
    /// counts one more `interruption`. Those with a cancel request become `cancelled`; those
    /// interrupted `max_attempts` times (the process died that often while running them: a
    /// fit that crashes its worker) become `failed` with the reason; the others go back to
    /// `queued`. Graceful shutdowns ([`Store::requeue_job`]) are not interruptions. Returns
    /// how many were re-queued. On PostgreSQL "left by a previous process" means claimed
    /// under this replica's id or with an expired lease (other replicas' live jobs are
    /// left alone), and the same recovery runs before every claim for expired leases.
    ///
    /// # Errors
    /// Database errors.
    pub async fn recover_jobs(&self, max_attempts: u32) -> Result<u64, StoreError>;

    /// Cancels a job: a queued job becomes `cancelled` at once, a running one gets its
    /// cancel flag set (the worker stops at its next progress report). Returns the job after
    /// the change, or `None` if it does not exist.
    ///
    /// # Errors
    /// Database errors.
    pub async fn cancel_job(&self, job_id: i64) -> Result<Option<Job>, StoreError>;

    /// The latest succeeded job of a motor.
    ///
    /// # Errors
    /// Database errors.
    pub async fn latest_succeeded_job(&self, motor_id: i64) -> Result<Option<Job>, StoreError>;

    /// Succeeded prognosis jobs of a motor, oldest first (the job part of the RUL history).
    ///
    /// # Errors
    /// Database errors.
    pub async fn succeeded_jobs(&self, motor_id: i64, limit: u32) -> Result<Vec<Job>, StoreError>;

    /// The posterior stored with a succeeded job.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_posterior(&self, job_id: i64) -> Result<Option<Value>, StoreError>;

    /// Number of jobs in each status (every status listed, zeros included): of one tenant's
    /// motors, or of the whole database with `None`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn job_counts(&self, tenant: Option<&str>) -> Result<Vec<(JobStatus, i64)>, StoreError>;

    /// Queued and running jobs, oldest first (at most `limit`).
    ///
    /// # Errors
    /// Database errors.
    pub async fn active_jobs(&self, limit: u32) -> Result<Vec<Job>, StoreError>;

    // ------------------------------------------------------------ RUL and live filter

    /// Writes a live-filter checkpoint (the whole state) and the RUL it produced, in one
    /// transaction, and deletes the journal entries it covers; answers whether it wrote. The
    /// state never goes backwards: a write for a cycle not newer than the stored
    /// checkpoint's (a slower concurrent upload, possibly through another replica) changes
    /// nothing.
    ///
    /// # Errors
    /// Database errors.
    pub async fn put_live(&self, motor_id: i64, last_cycle: u32, state: &[u8], rul: Option<RulDoc<'_>>) -> Result<bool, StoreError>;

    /// Appends cycles folded into a motor's live filter to its journal (ascending cycles, each
    /// with its entry) and writes the RUL the filter then produced, in one transaction. Only
    /// after a checkpoint and only forwards: if the motor has no checkpoint, or the first cycle
    /// is not after the newest cycle of its checkpoint and journal, nothing is written and the
    /// answer is `false`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn put_live_folds(&self, motor_id: i64, folds: &[(u32, Vec<u8>)], rul: Option<RulDoc<'_>>) -> Result<bool, StoreError>;

    /// A motor's live filter as stored: its checkpoint and the journal entries after it,
    /// read at one point in time. The checkpoint is the binary state, or the JSON text an
    /// older version wrote, which the column still holds for such motors.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_live(&self, motor_id: i64) -> Result<Option<LiveRecord>, StoreError>;

    /// Which live filter a motor has stored (cheap: no state is read), to tell whether a
    /// cached copy is still the stored one.
    ///
    /// # Errors
    /// Database errors.
    pub async fn live_version(&self, motor_id: i64) -> Result<Option<LiveVersion>, StoreError>;

    /// A motor's latest prognosis.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_rul(&self, motor_id: i64) -> Result<Option<RulRecord>, StoreError>;

    /// Latest prognoses of the motors matching `filter`, ordered by the lower bound of the
    /// system RUL (most urgent first), at most `limit`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_rul(&self, filter: &MotorFilter, limit: u32) -> Result<Vec<RulRecord>, StoreError>;

    // ------------------------------------------------------------ overview

    /// Every motor matching `filter` (ascending id) with its last cycle, cycle count and
    /// latest prognosis.
    ///
    /// # Errors
    /// Database errors; [`StoreError::Corrupt`] for an undecodable row.
    pub async fn overview(&self, filter: &MotorFilter) -> Result<Vec<OverviewRow>, StoreError>;

    /// One motor of the tenant as [`Store::overview`] reads it, with the full prognosis
    /// document as well ([`overview::OverviewRul::result`]).
    ///
    /// # Errors
    /// Database errors; [`StoreError::Corrupt`] for an undecodable row.
    pub async fn overview_motor(&self, tenant: &str, motor_id: i64) -> Result<Option<OverviewRow>, StoreError>;

    /// One page of the motors matching `filter` in [`RiskKey`] order, ranked by the database:
    /// the key is stored on the motor row, kept by every upload and prognosis write, and
    /// indexed, so that the page is a range scan of its own rows (no document is read); only the
    /// page's rows are then read as [`Store::overview`] reads them. Label filters are matched on
    /// the ranked rows until the page is full.
    ///
    /// # Errors
    /// Database errors; [`StoreError::Corrupt`] for undecodable labels or rows.
    pub async fn rul_page(&self, filter: &MotorFilter, page: &RiskQuery) -> Result<Vec<(RiskKey, OverviewRow)>, StoreError>;

    // ------------------------------------------------------------ tokens

    /// The server's HMAC key; `fresh` is stored first if there is none yet (so concurrent first
    /// starts agree on one key).
    ///
    /// # Errors
    /// Database errors.
    pub async fn auth_key(&self, fresh: &[u8]) -> Result<Vec<u8>, StoreError>;

    /// Inserts a token row (its hash computed by the caller).
    ///
    /// # Errors
    /// Database errors.
    pub async fn insert_token(&self, tenant: &str, role: &str, hash: &[u8], label: Option<&str>) -> Result<TokenRow, StoreError>;

    /// One token by id.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_token(&self, token_id: i64) -> Result<Option<TokenRow>, StoreError>;

    /// Every token, by id (revoked ones included).
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_tokens(&self) -> Result<Vec<TokenRow>, StoreError>;

    /// Marks a token revoked; false if it does not exist or was revoked already.
    ///
    /// # Errors
    /// Database errors.
    pub async fn revoke_token(&self, token_id: i64) -> Result<bool, StoreError>;

    /// Number of tokens ever created (revoked included): zero means a first start.
    ///
    /// # Errors
    /// Database errors.
    pub async fn count_tokens(&self) -> Result<i64, StoreError>;
}

// Systems, vehicles, flights and vehicle jobs (issue 9; `sqlite/systems.rs`,
// `postgres/systems.rs`).
delegate! {
    /// Inserts a system with its members (one transaction).
    pub async fn insert_system(&self, tenant: &str, name: &str, criterion: &crate::core::system::SystemCriterion, members: &[i64]) -> Result<SystemRow, StoreError>;
    /// A system by id.
    pub async fn get_system(&self, system_id: i64) -> Result<Option<SystemRow>, StoreError>;
    /// A tenant's systems by id, after `after`, at most `limit`.
    pub async fn list_systems(&self, tenant: &str, after: i64, limit: u32) -> Result<Vec<SystemRow>, StoreError>;
    /// Inserts a vehicle.
    pub async fn insert_vehicle(&self, tenant: &str, spec: &crate::core::vehicle::VehicleSpec) -> Result<VehicleRow, StoreError>;
    /// A vehicle by id.
    pub async fn get_vehicle(&self, vehicle_id: i64) -> Result<Option<VehicleRow>, StoreError>;
    /// A tenant's vehicles.
    pub async fn list_vehicles(&self, tenant: &str, after: i64, limit: u32) -> Result<Vec<VehicleRow>, StoreError>;
    /// Stores flights with their estimates in one transaction (identical re-upload: the stored
    /// estimate; a different log: [`StoreError::CycleConflict`]).
    pub async fn store_flights(&self, vehicle_id: i64, flights: &[(crate::core::vehicle::HoverFlight, crate::core::vehicle::FlightEstimate)]) -> Result<Vec<Option<crate::core::vehicle::FlightEstimate>>, StoreError>;
    /// A vehicle's flight estimates in flight order after `after`, at most `limit`.
    pub async fn list_flight_estimates(&self, vehicle_id: i64, after: Option<u32>, limit: u32) -> Result<Vec<crate::core::vehicle::FlightEstimate>, StoreError>;
    /// One rotor's per-flight estimates: (flight, friction mean, friction std, max thrust).
    pub async fn rotor_estimates(&self, vehicle_id: i64, rotor: u8) -> Result<Vec<(u32, f64, f64, f64)>, StoreError>;
    /// The last stored flight of a vehicle.
    pub async fn last_flight(&self, vehicle_id: i64) -> Result<Option<u32>, StoreError>;
    /// A stored flight's raw log.
    pub async fn get_flight(&self, vehicle_id: i64, flight: u32) -> Result<Option<crate::core::vehicle::HoverFlight>, StoreError>;
    /// Queues a vehicle prognosis job.
    pub async fn create_vehicle_job(&self, vehicle_id: i64, params: &str) -> Result<VehicleJobRow, StoreError>;
    /// A vehicle job by id.
    pub async fn get_vehicle_job(&self, id: i64) -> Result<Option<VehicleJobRow>, StoreError>;
    /// Claims a queued vehicle job (`None`: not queued any more).
    pub async fn claim_vehicle_job(&self, id: i64) -> Result<Option<VehicleJobRow>, StoreError>;
    /// Finishes a running vehicle job with a result or an error.
    pub async fn finish_vehicle_job(&self, id: i64, result: Result<&str, &str>) -> Result<(), StoreError>;
    /// Re-queues vehicle jobs left running and returns every queued one, oldest first.
    pub async fn recover_vehicle_jobs(&self) -> Result<Vec<i64>, StoreError>;
    /// The latest succeeded job of a vehicle.
    pub async fn latest_vehicle_result(&self, vehicle_id: i64) -> Result<Option<VehicleJobRow>, StoreError>;
}
