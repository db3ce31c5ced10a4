//! The PostgreSQL backend: connection, migrations and the replica's identity.
//!
//! Every replica is stateless towards the database: it holds a connection pool, its
//! replica id and its job lease settings, nothing else. PostgreSQL's row locks do what the
//! single writer does for SQLite: a claim takes its job row with `FOR UPDATE SKIP LOCKED`,
//! concurrent inserts of the same cycle wait for each other's commit, upserts of the live
//! state and the RUL re-check their `where` on the newest row version.

/// The schema's RFC 3339 text of the current time (a function of the migration).
macro_rules! now {
    () => {
        "motor_phm_now()"
    };
}

mod cycles;
mod jobs;
mod motors;
mod overview;
mod rul;
mod systems;
mod tokens;

use super::{StoreError, StoreOptions};
use sqlx::PgPool;
use sqlx::postgres::PgPoolOptions;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// The PostgreSQL store.
#[derive(Clone, Debug)]
pub struct PgStore {
    pool: PgPool,
    /// This replica's name in `job.claimed_by`.
    replica_id: Arc<str>,
    /// How long a claim lasts without a heartbeat.
    lease: Duration,
    /// `--job-max-attempts`, learnt from [`PgStore::recover_jobs`] at startup and applied to
    /// the expired leases every claim recovers.
    max_attempts: Arc<AtomicU32>,
}

impl PgStore {
    /// Connects and runs the embedded PostgreSQL migrations (`migrations/postgres/`; sqlx
    /// holds an advisory lock while migrating, so replicas starting together are safe).
    pub(super) async fn open(url: &str, options: &StoreOptions) -> Result<Self, StoreError> {
        let pool = PgPoolOptions::new()
            .max_connections(options.max_connections.max(1))
            .acquire_timeout(Duration::from_secs(10))
            .connect(url)
            .await?;
        sqlx::migrate!("./migrations/postgres")
            .run(&pool)
            .await
            .map_err(|e| StoreError::Sqlx(e.into()))?;
        let replica_id = match &options.replica_id {
            Some(id) if !id.is_empty() => id.clone(),
            _ => random_replica_id(),
        };
        tracing::info!(
            replica_id,
            lease_secs = options.job_lease.as_secs_f64(),
            "PostgreSQL store"
        );
        Ok(Self {
            pool,
            replica_id: replica_id.into(),
            lease: options.job_lease.max(Duration::from_millis(100)),
            max_attempts: Arc::new(AtomicU32::new(5)),
        })
    }

    pub(super) async fn close(&self) {
        self.pool.close().await;
    }

    pub(super) async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("select 1").execute(&self.pool).await?;
        Ok(())
    }

    /// The job lease.
    pub(super) fn job_lease(&self) -> Duration {
        self.lease
    }

    /// This replica's id (`job.claimed_by`).
    pub fn replica_id(&self) -> &str {
        &self.replica_id
    }

    fn lease_millis(&self) -> f64 {
        self.lease.as_secs_f64() * 1000.0
    }

    fn max_attempts(&self) -> i64 {
        i64::from(self.max_attempts.load(Ordering::Relaxed).max(1))
    }
}

fn random_replica_id() -> String {
    let mut b = [0u8; 6];
    if getrandom::fill(&mut b).is_err() {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        b.copy_from_slice(&nanos.to_le_bytes()[..6]);
    }
    format!("replica-{}-{}", std::process::id(), hex::encode(b))
}

/// A deadlock or serialisation failure: the transaction may simply be retried.
fn is_retryable(e: &StoreError) -> bool {
    match e {
        StoreError::Sqlx(sqlx::Error::Database(d)) => {
            matches!(d.code().as_deref(), Some("40P01" | "40001"))
        }
        _ => false,
    }
}
