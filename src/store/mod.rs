//! SQLite persistence (sqlx, runtime-checked queries).
//!
//! The store knows rows and transactions, nothing about HTTP, gRPC or the numerics: it takes
//! and returns the plain domain records below, with JSON documents as [`serde_json::Value`] or
//! text. The schema and its rationale live in `migrations/`; queries are runtime `query`
//! calls (no build-time database), so the store tests against a migrated temporary file are
//! the safety net.

mod blob;
mod group;
pub mod overview;
pub mod systems;
mod tokens;

pub use systems::{SystemRow, VehicleJobRow, VehicleJobStatus, VehicleRow};
pub use tokens::TokenRow;

pub use blob::{decode_f64s, encode_f64s};

use serde_json::Value;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteRow, SqliteSynchronous,
};
use sqlx::{Row, SqlitePool};
use std::collections::BTreeMap;
use std::str::FromStr;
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
    /// Fleet of the tenant (created if missing).
    pub fleet_id: Option<String>,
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

/// The store: a pool of reader connections and one writer connection.
///
/// SQLite has one writer at a time. Several pooled connections writing concurrently make
/// SQLite's busy handler sleep and retry (milliseconds at a time, the p99 of uploads); one
/// writer connection instead queues writers fairly in the pool, in process, without sleeps.
/// Readers use WAL snapshots and never wait for the writer.
#[derive(Clone, Debug)]
pub struct Store {
    pool: SqlitePool,
    writer: SqlitePool,
    /// Group commit of cycle uploads, in [`Durability::Full`] mode.
    group: Option<group::GroupCommit>,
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

fn json_text(v: &Value) -> String {
    v.to_string()
}

fn parse_json(what: &'static str, s: &str) -> Result<Value, StoreError> {
    serde_json::from_str(s).map_err(|e| StoreError::Corrupt {
        what,
        reason: e.to_string(),
    })
}

fn parse_labels(s: &str) -> Result<Labels, StoreError> {
    serde_json::from_str(s).map_err(|e| StoreError::Corrupt {
        what: "labels",
        reason: e.to_string(),
    })
}

fn labels_text(l: &Labels) -> String {
    serde_json::to_string(l).unwrap_or_else(|_| "{}".into())
}

fn cycle_u32(v: i64) -> Result<u32, StoreError> {
    u32::try_from(v).map_err(|_| StoreError::Corrupt {
        what: "cycle",
        reason: format!("{v} out of range"),
    })
}

fn unique_to_duplicate(what: &'static str) -> impl Fn(sqlx::Error) -> StoreError {
    move |e| match &e {
        sqlx::Error::Database(d) if d.is_unique_violation() => StoreError::Duplicate(what),
        _ => StoreError::Sqlx(e),
    }
}

fn motor_from_row(r: &SqliteRow) -> Result<Motor, StoreError> {
    Ok(Motor {
        motor_id: r.try_get("motor_id")?,
        tenant: r.try_get("tenant")?,
        fleet_id: r.try_get("fleet_id")?,
        name: r.try_get("name")?,
        spec: parse_json("motor.spec", &r.try_get::<String, _>("spec")?)?,
        labels: parse_labels(&r.try_get::<String, _>("labels")?)?,
        auto_prognosis: r
            .try_get::<Option<String>, _>("auto_prognosis")?
            .map(|s| parse_json("motor.auto_prognosis", &s))
            .transpose()?,
        created_at: r.try_get("created_at")?,
        retired_at: r.try_get("retired_at")?,
    })
}

fn job_from_row(r: &SqliteRow) -> Result<Job, StoreError> {
    let status: String = r.try_get("status")?;
    Ok(Job {
        job_id: r.try_get("job_id")?,
        motor_id: r.try_get("motor_id")?,
        status: JobStatus::parse(&status).ok_or(StoreError::Corrupt {
            what: "job.status",
            reason: status,
        })?,
        progress: r.try_get("progress")?,
        params: parse_json("job.params", &r.try_get::<String, _>("params")?)?,
        result: r
            .try_get::<Option<String>, _>("result")?
            .map(|s| parse_json("job.result", &s))
            .transpose()?,
        error: r.try_get("error")?,
        attempts: r.try_get("attempts")?,
        cancel_requested: r.try_get::<i64, _>("cancel_requested")? != 0,
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        finished_at: r.try_get("finished_at")?,
    })
}

/// `labels` JSON object contains every pair of `wanted` (checked in Rust: label filters are
/// small and the candidate set is already narrowed by fleet).
fn labels_match(motor: &Labels, fleet: &Labels, wanted: &Labels) -> bool {
    wanted
        .iter()
        .all(|(k, v)| motor.get(k).or_else(|| fleet.get(k)) == Some(v))
}

impl Store {
    /// Opens (creating if missing) the database at `url` (`sqlite://path.db`, `sqlite::memory:`),
    /// with WAL journaling, a busy timeout, foreign keys on, and runs the embedded migrations.
    ///
    /// # Errors
    /// A bad URL, an unreadable file or a failed migration.
    pub async fn open(url: &str, max_connections: u32) -> Result<Self, StoreError> {
        Self::open_with(url, max_connections, Durability::Normal).await
    }

    /// [`Store::open`] with a durability mode.
    ///
    /// # Errors
    /// The file cannot be opened or created, or a migration fails.
    pub async fn open_with(
        url: &str,
        max_connections: u32,
        durability: Durability,
    ) -> Result<Self, StoreError> {
        let sync = match durability {
            Durability::Normal => SqliteSynchronous::Normal,
            Durability::Full => SqliteSynchronous::Full,
        };
        let options = SqliteConnectOptions::from_str(url)?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(sync)
            .busy_timeout(Duration::from_secs(5))
            .foreign_keys(true);
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(options.clone())
            .await?;
        sqlx::migrate!("./migrations")
            .run(&writer)
            .await
            .map_err(|e| StoreError::Sqlx(e.into()))?;
        let pool = SqlitePoolOptions::new()
            .max_connections(max_connections.max(1))
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(options)
            .await?;
        let group =
            (durability == Durability::Full).then(|| group::GroupCommit::start(writer.clone()));
        Ok(Self {
            pool,
            writer,
            group,
        })
    }

    /// Closes the pool (waits for connections to be returned).
    pub async fn close(&self) {
        self.pool.close().await;
        self.writer.close().await;
    }

    /// A trivial query, for readiness checks.
    ///
    /// # Errors
    /// The database is unreachable.
    pub async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("select 1").execute(&self.writer).await?;
        Ok(())
    }

    // ---------------------------------------------------------------- fleets

    /// Creates the fleet or replaces its labels.
    ///
    /// # Errors
    /// Database errors.
    pub async fn put_fleet(
        &self,
        tenant: &str,
        fleet_id: &str,
        labels: &Labels,
    ) -> Result<Fleet, StoreError> {
        sqlx::query("insert into fleet (tenant, fleet_id, labels) values (?1, ?2, ?3) on conflict (tenant, fleet_id) do update set labels = excluded.labels")
            .bind(tenant)
            .bind(fleet_id)
            .bind(labels_text(labels))
            .execute(&self.writer)
            .await?;
        self.get_fleet(tenant, fleet_id)
            .await?
            .ok_or(StoreError::Sqlx(sqlx::Error::RowNotFound))
    }

    /// One fleet.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_fleet(
        &self,
        tenant: &str,
        fleet_id: &str,
    ) -> Result<Option<Fleet>, StoreError> {
        let row = sqlx::query(
            "select fleet_id, labels, created_at, \
             (select count(*) from motor m where m.tenant = f.tenant and m.fleet_id = f.fleet_id) as motors \
             from fleet f where tenant = ?1 and fleet_id = ?2",
        )
        .bind(tenant)
        .bind(fleet_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| fleet_from_row(&r)).transpose()
    }

    /// The tenant's fleets, by id.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_fleets(&self, tenant: &str) -> Result<Vec<Fleet>, StoreError> {
        let rows = sqlx::query(
            "select fleet_id, labels, created_at, \
             (select count(*) from motor m where m.tenant = f.tenant and m.fleet_id = f.fleet_id) as motors \
             from fleet f where tenant = ?1 order by fleet_id",
        )
        .bind(tenant)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(fleet_from_row).collect()
    }

    // ---------------------------------------------------------------- motors

    /// Inserts a motor (and its fleet, with no labels, if the fleet does not exist yet).
    ///
    /// # Errors
    /// Database errors.
    pub async fn insert_motor(&self, m: &NewMotor) -> Result<Motor, StoreError> {
        let mut tx = self.writer.begin().await?;
        if let Some(f) = &m.fleet_id {
            sqlx::query(
                "insert into fleet (tenant, fleet_id) values (?1, ?2) on conflict (tenant, fleet_id) do nothing",
            )
            .bind(&m.tenant)
            .bind(f)
            .execute(&mut *tx)
            .await?;
        }
        let row = sqlx::query(
            "insert into motor (tenant, fleet_id, name, spec, labels, auto_prognosis) values (?1, ?2, ?3, ?4, ?5, ?6) \
             returning motor_id, tenant, fleet_id, name, spec, labels, auto_prognosis, created_at, retired_at",
        )
        .bind(&m.tenant)
        .bind(&m.fleet_id)
        .bind(&m.name)
        .bind(json_text(&m.spec))
        .bind(labels_text(&m.labels))
        .bind(m.auto_prognosis.as_ref().map(json_text))
        .fetch_one(&mut *tx)
        .await?;
        let motor = motor_from_row(&row)?;
        tx.commit().await?;
        Ok(motor)
    }

    /// One motor.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_motor(&self, motor_id: i64) -> Result<Option<Motor>, StoreError> {
        let row = sqlx::query(
            "select motor_id, tenant, fleet_id, name, spec, labels, auto_prognosis, created_at, retired_at from motor where motor_id = ?1",
        ).bind(motor_id).fetch_optional(&self.pool).await?;
        row.map(|r| motor_from_row(&r)).transpose()
    }

    /// Motors matching `filter`, by id, after `after` (keyset paging), at most `limit`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_motors(
        &self,
        filter: &MotorFilter,
        after: i64,
        limit: u32,
    ) -> Result<Vec<Motor>, StoreError> {
        // Label filtering happens in Rust, so page by scanning until `limit` matches.
        let mut out = Vec::new();
        let mut cursor = after;
        let fleets: BTreeMap<String, Labels> = self
            .list_fleets(&filter.tenant)
            .await?
            .into_iter()
            .map(|f| (f.fleet_id, f.labels))
            .collect();
        loop {
            let rows = sqlx::query(
                "select motor_id, tenant, fleet_id, name, spec, labels, auto_prognosis, created_at, retired_at from motor \
                 where tenant = ?4 and motor_id > ?1 and (?2 is null or fleet_id = ?2) and (?3 or retired_at is null) \
                 order by motor_id limit 200",
            )
            .bind(cursor)
            .bind(&filter.fleet_id)
            .bind(filter.include_retired)
            .bind(&filter.tenant)
            .fetch_all(&self.pool)
            .await?;
            if rows.is_empty() {
                return Ok(out);
            }
            for r in &rows {
                let m = motor_from_row(r)?;
                cursor = m.motor_id;
                let empty = Labels::new();
                let fl = m
                    .fleet_id
                    .as_ref()
                    .and_then(|f| fleets.get(f))
                    .unwrap_or(&empty);
                if labels_match(&m.labels, fl, &filter.labels) {
                    out.push(m);
                    if out.len() >= limit as usize {
                        return Ok(out);
                    }
                }
            }
        }
    }

    /// Marks a motor retired. Returns false if it was already retired.
    ///
    /// # Errors
    /// Database errors.
    pub async fn retire_motor(&self, motor_id: i64) -> Result<bool, StoreError> {
        let r = sqlx::query(
            "update motor set retired_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') where motor_id = ?1 and retired_at is null",
        )
        .bind(motor_id)
        .execute(&self.writer)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    // ---------------------------------------------------------------- cycles

    /// The stored samples and estimates of `cycles` that exist for the motor.
    ///
    /// # Errors
    /// Database errors.
    pub async fn existing_cycles(
        &self,
        motor_id: i64,
        cycles: &[u32],
    ) -> Result<BTreeMap<u32, (CycleSamples, Value)>, StoreError> {
        let mut out = BTreeMap::new();
        if cycles.is_empty() {
            return Ok(out);
        }
        // One round trip for the common case (a single cycle); batches use a range scan and
        // filter, which is cheap because (motor_id, cycle) is the clustered key.
        let lo = *cycles.iter().min().unwrap_or(&0);
        let hi = *cycles.iter().max().unwrap_or(&0);
        let rows = sqlx::query(
            "select c.cycle, c.dt, c.voltage, c.current, c.speed, c.estimate from cycle c \
             where c.motor_id = ?1 and c.cycle between ?2 and ?3",
        )
        .bind(motor_id)
        .bind(i64::from(lo))
        .bind(i64::from(hi))
        .fetch_all(&self.pool)
        .await?;
        let wanted: std::collections::BTreeSet<u32> = cycles.iter().copied().collect();
        for r in rows {
            let cycle = cycle_u32(r.try_get("cycle")?)?;
            if !wanted.contains(&cycle) {
                continue;
            }
            let samples = CycleSamples {
                cycle,
                dt: r.try_get("dt")?,
                voltage: r.try_get("voltage")?,
                current: r.try_get("current")?,
                speed: r.try_get("speed")?,
            };
            out.insert(
                cycle,
                (
                    samples,
                    parse_json("cycle.estimate", &r.try_get::<String, _>("estimate")?)?,
                ),
            );
        }
        Ok(out)
    }

    /// Stores a batch of cycles with their estimates in one transaction, all or nothing.
    /// A cycle already stored with byte-identical samples is left alone and its stored
    /// estimate returned (`Some`); a new one is inserted (`None`). The insert is tried first
    /// (`on conflict do nothing`), so a new cycle costs no extra read.
    ///
    /// # Errors
    /// [`StoreError::CycleConflict`] if a cycle is stored with different samples; nothing is
    /// written then.
    pub async fn store_cycles(
        &self,
        motor_id: i64,
        cycles: &[NewCycle],
    ) -> Result<Vec<Option<Value>>, StoreError> {
        // Full durability: every upload waiting for the writer shares one fsynced commit.
        if let Some(group) = &self.group {
            return group.store(motor_id, cycles.to_vec()).await;
        }
        // A single cycle is one INSERT in autocommit mode (atomic by itself): one round trip
        // to the writer, the upload hot path. Batches share one transaction, which sqlx rolls
        // back if it is dropped unfinished.
        if cycles.len() == 1 {
            let mut conn = self.writer.acquire().await?;
            return store_cycles_on(&mut conn, motor_id, cycles).await;
        }
        let mut tx = self.writer.begin().await?;
        let out = store_cycles_on(&mut tx, motor_id, cycles).await?;
        tx.commit().await?;
        Ok(out)
    }
}

async fn store_cycles_on(
    conn: &mut sqlx::SqliteConnection,
    motor_id: i64,
    cycles: &[NewCycle],
) -> Result<Vec<Option<Value>>, StoreError> {
    {
        let mut out = Vec::with_capacity(cycles.len());
        for (index, c) in cycles.iter().enumerate() {
            let s = &c.samples;
            let r = sqlx::query(
                "insert into cycle (motor_id, cycle, dt, samples, voltage, current, speed, performance, estimate) \
                 values (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9) on conflict (motor_id, cycle) do nothing",
            )
            .bind(motor_id)
            .bind(i64::from(s.cycle))
            .bind(s.dt)
            .bind(s.samples() as i64)
            .bind(&s.voltage)
            .bind(&s.current)
            .bind(&s.speed)
            .bind(c.performance)
            .bind(json_text(&c.estimate))
            .execute(&mut *conn)
            .await?;
            if r.rows_affected() == 1 {
                out.push(None);
                continue;
            }
            let row = sqlx::query(
                "select c.dt, c.voltage, c.current, c.speed, c.estimate from cycle c \
                 where c.motor_id = ?1 and c.cycle = ?2",
            )
            .bind(motor_id)
            .bind(i64::from(s.cycle))
            .fetch_one(&mut *conn)
            .await?;
            let same = row.try_get::<f64, _>("dt")?.to_bits() == s.dt.to_bits()
                && row.try_get::<Vec<u8>, _>("voltage")? == s.voltage
                && row.try_get::<Vec<u8>, _>("current")? == s.current
                && row.try_get::<Vec<u8>, _>("speed")? == s.speed;
            if !same {
                // The caller rolls the batch back: nothing of it is written.
                return Err(StoreError::CycleConflict {
                    index,
                    cycle: s.cycle,
                });
            }
            out.push(Some(parse_json(
                "cycle.estimate",
                &row.try_get::<String, _>("estimate")?,
            )?));
        }
        Ok(out)
    }
}

impl Store {
    /// Inserts cycles and their estimates in one transaction: all or nothing.
    ///
    /// # Errors
    /// [`StoreError::Duplicate`] if a cycle already exists (a concurrent upload won the race);
    /// nothing is written then.
    pub async fn insert_cycles(
        &self,
        motor_id: i64,
        cycles: &[NewCycle],
    ) -> Result<(), StoreError> {
        let mut tx = self.writer.begin().await?;
        for c in cycles {
            let s = &c.samples;
            sqlx::query(
                "insert into cycle (motor_id, cycle, dt, samples, voltage, current, speed, performance, estimate) \
                 values (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            )
            .bind(motor_id)
            .bind(i64::from(s.cycle))
            .bind(s.dt)
            .bind(s.samples() as i64)
            .bind(&s.voltage)
            .bind(&s.current)
            .bind(&s.speed)
            .bind(c.performance)
            .bind(json_text(&c.estimate))
            .execute(&mut *tx)
            .await
            .map_err(unique_to_duplicate("cycle"))?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Estimates of a motor with cycle > `after`, ascending, at most `limit`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_estimates(
        &self,
        motor_id: i64,
        after: Option<u32>,
        limit: u32,
    ) -> Result<Vec<StoredEstimate>, StoreError> {
        let rows = sqlx::query("select cycle, estimate from cycle where motor_id = ?1 and cycle > ?2 order by cycle limit ?3")
            .bind(motor_id)
            .bind(after.map_or(-1, i64::from))
            .bind(i64::from(limit))
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                Ok(StoredEstimate {
                    cycle: cycle_u32(r.try_get("cycle")?)?,
                    estimate: parse_json("cycle.estimate", &r.try_get::<String, _>("estimate")?)?,
                })
            })
            .collect()
    }

    /// Highest cycle index uploaded for the motor.
    ///
    /// # Errors
    /// Database errors.
    pub async fn last_cycle(&self, motor_id: i64) -> Result<Option<u32>, StoreError> {
        let v: Option<i64> = sqlx::query_scalar("select max(cycle) from cycle where motor_id = ?1")
            .bind(motor_id)
            .fetch_one(&self.pool)
            .await?;
        v.map(cycle_u32).transpose()
    }

    // ---------------------------------------------------------------- jobs

    /// Queues a job, unless `capacity` jobs are queued already.
    ///
    /// # Errors
    /// [`StoreError::QueueFull`].
    pub async fn create_job(
        &self,
        motor_id: i64,
        params: &Value,
        capacity: u32,
    ) -> Result<Job, StoreError> {
        // The count and the insert share one write transaction (BEGIN IMMEDIATE semantics are
        // not needed: SQLite serialises writers and the insert re-checks under the lock).
        let mut tx = self.writer.begin().await?;
        let row = sqlx::query(
            "insert into job (motor_id, kind, params) select ?1, 'prognosis', ?2 \
             where (select count(*) from job where status = 'queued') < ?3 returning job_id",
        )
        .bind(motor_id)
        .bind(json_text(params))
        .bind(i64::from(capacity))
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            return Err(StoreError::QueueFull { capacity });
        };
        let job_id: i64 = row.try_get("job_id")?;
        tx.commit().await?;
        self.get_job(job_id)
            .await?
            .ok_or(StoreError::Sqlx(sqlx::Error::RowNotFound))
    }

    /// One job.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_job(&self, job_id: i64) -> Result<Option<Job>, StoreError> {
        let row = sqlx::query(
            "select job_id, motor_id, status, progress, params, result, error, attempts, cancel_requested, \
             created_at, started_at, finished_at from job where job_id = ?1",
        )
        .bind(job_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| job_from_row(&r)).transpose()
    }

    /// Jobs of a motor, newest first.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_jobs(&self, motor_id: i64, limit: u32) -> Result<Vec<Job>, StoreError> {
        let rows = sqlx::query(
            "select job_id, motor_id, status, progress, params, result, error, attempts, cancel_requested, \
             created_at, started_at, finished_at from job where motor_id = ?1 order by job_id desc limit ?2",
        )
        .bind(motor_id)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(job_from_row).collect()
    }

    /// Atomically claims the oldest queued job: one `UPDATE … RETURNING`, so a job is handed to
    /// exactly one worker even with several processes on the same file.
    ///
    /// # Errors
    /// Database errors.
    pub async fn claim_next_job(&self) -> Result<Option<Job>, StoreError> {
        let row = sqlx::query(
            "update job set status = 'running', attempts = attempts + 1, progress = 0, \
             started_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             where job_id = (select job_id from job where status = 'queued' order by job_id limit 1) and status = 'queued' \
             returning job_id, motor_id, status, progress, params, result, error, attempts, cancel_requested, \
             created_at, started_at, finished_at",
        )
        .fetch_optional(&self.writer)
        .await?;
        row.map(|r| job_from_row(&r)).transpose()
    }

    /// Records progress of a running job.
    ///
    /// # Errors
    /// Database errors.
    pub async fn set_job_progress(&self, job_id: i64, progress: f64) -> Result<(), StoreError> {
        sqlx::query("update job set progress = ?2 where job_id = ?1 and status = 'running'")
            .bind(job_id)
            .bind(progress.clamp(0.0, 1.0))
            .execute(&self.writer)
            .await?;
        Ok(())
    }

    /// Finishes a running job with a result, and makes the result the motor's latest prognosis
    /// in the same transaction. Returns false if the job was no longer running or a cancel
    /// was accepted meanwhile (the caller then finishes it `cancelled`): SQLite serialises
    /// this update and the cancel's, so a cancel answered 200 always ends `cancelled`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn succeed_job(
        &self,
        job: &Job,
        result: &Value,
        posterior: &Value,
        current_cycle: u32,
        rul_lower: f64,
    ) -> Result<bool, StoreError> {
        let mut tx = self.writer.begin().await?;
        let r = sqlx::query(
            "update job set status = 'succeeded', progress = 1, result = ?2, error = null, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             where job_id = ?1 and status = 'running' and cancel_requested = 0",
        )
        .bind(job.job_id)
        .bind(json_text(result))
        .execute(&mut *tx)
        .await?;
        if r.rows_affected() != 1 {
            return Ok(false);
        }
        sqlx::query("insert into posterior (job_id, posterior) values (?1, ?2) on conflict (job_id) do update set posterior = excluded.posterior")
            .bind(job.job_id)
            .bind(json_text(posterior))
            .execute(&mut *tx)
            .await?;
        upsert_rul(
            &mut tx,
            job.motor_id,
            RulSource::Job,
            Some(job.job_id),
            current_cycle,
            rul_lower,
            result,
        )
        .await?;
        tx.commit().await?;
        Ok(true)
    }

    /// Finishes a running job as failed (or cancelled) with a reason.
    ///
    /// # Errors
    /// Database errors.
    pub async fn finish_job(
        &self,
        job_id: i64,
        status: JobStatus,
        error: Option<&str>,
    ) -> Result<(), StoreError> {
        // A failure after an accepted cancel ends `cancelled` too (the cancel was answered 200).
        sqlx::query(
            "update job set \
             status = case when ?2 = 'failed' and cancel_requested = 1 then 'cancelled' else ?2 end, \
             error = case when ?2 = 'failed' and cancel_requested = 1 then 'cancelled by request' else ?3 end, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             where job_id = ?1 and status in ('running', 'queued')",
        )
        .bind(job_id)
        .bind(status.as_str())
        .bind(error)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    /// Puts a running job back in the queue (the worker stopped for a shutdown).
    ///
    /// # Errors
    /// Database errors.
    pub async fn requeue_job(&self, job_id: i64) -> Result<(), StoreError> {
        sqlx::query("update job set status = 'queued', progress = 0 where job_id = ?1 and status = 'running'")
            .bind(job_id)
            .execute(&self.writer)
            .await?;
        Ok(())
    }

    /// At startup: jobs left `running` by a previous process were interrupted; each such row
    /// counts one more `interruption`. Those with a cancel request become `cancelled`; those
    /// interrupted `max_attempts` times (the process died that often while running them: a
    /// fit that crashes its worker) become `failed` with the reason; the others go back to
    /// `queued`. Graceful shutdowns ([`Store::requeue_job`]) are not interruptions. Returns
    /// how many were re-queued.
    ///
    /// # Errors
    /// Database errors.
    pub async fn recover_jobs(&self, max_attempts: u32) -> Result<u64, StoreError> {
        let mut tx = self.writer.begin().await?;
        sqlx::query(
            "update job set status = 'cancelled', error = 'cancelled by request', \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') where status = 'running' and cancel_requested = 1",
        )
        .execute(&mut *tx)
        .await?;
        sqlx::query("update job set interruptions = interruptions + 1 where status = 'running'")
            .execute(&mut *tx)
            .await?;
        let failed = sqlx::query(
            "update job set status = 'failed', \
             error = 'the worker process stopped ' || interruptions || ' times while running this job \
             (crash or kill); not retried after ' || ?1 || ' attempts (serve --job-max-attempts)', \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') where status = 'running' and interruptions >= ?1",
        )
        .bind(i64::from(max_attempts.max(1)))
        .execute(&mut *tx)
        .await?;
        if failed.rows_affected() > 0 {
            tracing::warn!(
                jobs = failed.rows_affected(),
                max_attempts,
                "jobs failed after repeatedly stopping the worker process"
            );
        }
        let r =
            sqlx::query("update job set status = 'queued', progress = 0 where status = 'running'")
                .execute(&mut *tx)
                .await?;
        tx.commit().await?;
        Ok(r.rows_affected())
    }

    /// Cancels a job: a queued job becomes `cancelled` at once, a running one gets its
    /// cancel flag set (the worker stops at its next progress report). Returns the job after
    /// the change, or `None` if it does not exist.
    ///
    /// # Errors
    /// Database errors.
    pub async fn cancel_job(&self, job_id: i64) -> Result<Option<Job>, StoreError> {
        let mut tx = self.writer.begin().await?;
        sqlx::query(
            "update job set status = 'cancelled', error = 'cancelled by request', \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') where job_id = ?1 and status = 'queued'",
        )
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
        sqlx::query("update job set cancel_requested = 1 where job_id = ?1 and status = 'running'")
            .bind(job_id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        self.get_job(job_id).await
    }

    /// True if a client asked to cancel the job.
    ///
    /// # Errors
    /// Database errors.
    pub async fn is_cancel_requested(&self, job_id: i64) -> Result<bool, StoreError> {
        let v: Option<i64> =
            sqlx::query_scalar("select cancel_requested from job where job_id = ?1")
                .bind(job_id)
                .fetch_optional(&self.pool)
                .await?;
        Ok(v.unwrap_or(1) != 0)
    }

    /// The latest succeeded job of a motor.
    ///
    /// # Errors
    /// Database errors.
    pub async fn latest_succeeded_job(&self, motor_id: i64) -> Result<Option<Job>, StoreError> {
        let row = sqlx::query(
            "select job_id, motor_id, status, progress, params, result, error, attempts, cancel_requested, \
             created_at, started_at, finished_at from job where motor_id = ?1 and status = 'succeeded' \
             order by job_id desc limit 1",
        )
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| job_from_row(&r)).transpose()
    }

    /// The posterior stored with a succeeded job.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_posterior(&self, job_id: i64) -> Result<Option<Value>, StoreError> {
        let text: Option<String> =
            sqlx::query_scalar("select posterior from posterior where job_id = ?1")
                .bind(job_id)
                .fetch_optional(&self.pool)
                .await?;
        text.map(|t| parse_json("posterior.posterior", &t))
            .transpose()
    }

    // ---------------------------------------------------------------- RUL and live filter

    /// Writes a live-filter state and the RUL it produced, in one transaction.
    ///
    /// # Errors
    /// Database errors.
    pub async fn put_live(
        &self,
        motor_id: i64,
        last_cycle: u32,
        state: &[u8],
        rul: Option<(&Value, f64)>,
    ) -> Result<(), StoreError> {
        let mut tx = self.writer.begin().await?;
        sqlx::query(
            "insert into live_filter (motor_id, last_cycle, state) values (?1, ?2, ?3) on conflict (motor_id) do update \
             set last_cycle = excluded.last_cycle, state = excluded.state, updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
        )
        .bind(motor_id)
        .bind(i64::from(last_cycle))
        .bind(state)
        .execute(&mut *tx)
        .await?;
        if let Some((result, lower)) = rul {
            upsert_rul(
                &mut tx,
                motor_id,
                RulSource::Live,
                None,
                last_cycle,
                lower,
                result,
            )
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// The live-filter state of a motor: (last cycle, state bytes: the binary state, or the
    /// JSON text an older version wrote, which the column still holds for such motors).
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_live(&self, motor_id: i64) -> Result<Option<(u32, Vec<u8>)>, StoreError> {
        let row = sqlx::query(
            "select last_cycle, cast(state as blob) as state from live_filter where motor_id = ?1",
        )
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| {
            Ok((
                cycle_u32(r.try_get("last_cycle")?)?,
                r.try_get::<Vec<u8>, _>("state")?,
            ))
        })
        .transpose()
    }

    /// A motor's latest prognosis.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_rul(&self, motor_id: i64) -> Result<Option<RulRecord>, StoreError> {
        let row = sqlx::query(
            "select r.motor_id, m.fleet_id, m.name, r.source, r.job_id, r.current_cycle, r.system_rul_lower, r.result, r.updated_at, \
             (select max(cycle) from cycle c where c.motor_id = r.motor_id) as last_cycle \
             from rul r join motor m using (motor_id) where r.motor_id = ?1",
        )
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| rul_from_row(&r)).transpose()
    }

    /// Latest prognoses of the motors matching `filter`, ordered by the lower bound of the
    /// system RUL (most urgent first), at most `limit`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_rul(
        &self,
        filter: &MotorFilter,
        limit: u32,
    ) -> Result<Vec<RulRecord>, StoreError> {
        let rows = sqlx::query(
            "select r.motor_id, m.fleet_id, m.name, m.labels, coalesce(f.labels, '{}') as fleet_labels, r.source, r.job_id, \
             r.current_cycle, r.system_rul_lower, r.result, r.updated_at, \
             (select max(cycle) from cycle c where c.motor_id = r.motor_id) as last_cycle \
             from rul r join motor m using (motor_id) left join fleet f on f.tenant = m.tenant and f.fleet_id = m.fleet_id \
             where m.tenant = ?3 and (?1 is null or m.fleet_id = ?1) and (?2 or m.retired_at is null) \
             order by r.system_rul_lower, r.motor_id",
        )
        .bind(&filter.fleet_id)
        .bind(filter.include_retired)
        .bind(&filter.tenant)
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for r in &rows {
            let ml = parse_labels(&r.try_get::<String, _>("labels")?)?;
            let fl = parse_labels(&r.try_get::<String, _>("fleet_labels")?)?;
            if labels_match(&ml, &fl, &filter.labels) {
                out.push(rul_from_row(r)?);
                if out.len() >= limit as usize {
                    break;
                }
            }
        }
        Ok(out)
    }
}

fn fleet_from_row(r: &SqliteRow) -> Result<Fleet, StoreError> {
    Ok(Fleet {
        fleet_id: r.try_get("fleet_id")?,
        labels: parse_labels(&r.try_get::<String, _>("labels")?)?,
        created_at: r.try_get("created_at")?,
        motors: r.try_get("motors")?,
    })
}

fn rul_from_row(r: &SqliteRow) -> Result<RulRecord, StoreError> {
    Ok(RulRecord {
        motor_id: r.try_get("motor_id")?,
        fleet_id: r.try_get("fleet_id")?,
        name: r.try_get("name")?,
        source: r.try_get("source")?,
        job_id: r.try_get("job_id")?,
        current_cycle: cycle_u32(r.try_get("current_cycle")?)?,
        system_rul_lower: r.try_get("system_rul_lower")?,
        result: parse_json("rul.result", &r.try_get::<String, _>("result")?)?,
        last_cycle: r
            .try_get::<Option<i64>, _>("last_cycle")?
            .map(cycle_u32)
            .transpose()?,
        updated_at: r.try_get("updated_at")?,
    })
}

async fn upsert_rul(
    tx: &mut sqlx::Transaction<'static, sqlx::Sqlite>,
    motor_id: i64,
    source: RulSource,
    job_id: Option<i64>,
    current_cycle: u32,
    lower: f64,
    result: &Value,
) -> Result<(), StoreError> {
    // A prognosis never replaces one computed at a later cycle (a slow refit finishing after
    // the live filter moved on).
    sqlx::query(
        "insert into rul (motor_id, source, job_id, current_cycle, system_rul_lower, result) values (?1, ?2, ?3, ?4, ?5, ?6) \
         on conflict (motor_id) do update set source = excluded.source, job_id = excluded.job_id, \
         current_cycle = excluded.current_cycle, system_rul_lower = excluded.system_rul_lower, result = excluded.result, \
         updated_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') where excluded.current_cycle >= rul.current_cycle",
    )
    .bind(motor_id)
    .bind(source.as_str())
    .bind(job_id)
    .bind(i64::from(current_cycle))
    .bind(lower)
    .bind(json_text(result))
    .execute(&mut **tx)
    .await?;
    Ok(())
}
