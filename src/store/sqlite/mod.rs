//! The SQLite backend: connection and migrations.

/// SQLite's `now` as the schema's RFC 3339 text (UTC, milliseconds).
macro_rules! now {
    () => {
        "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')"
    };
}

mod cycles;
mod group;
mod jobs;
mod motors;
mod overview;
mod rul;
mod systems;
mod tokens;

use super::{Durability, StoreError, StoreOptions};
use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use std::str::FromStr;
use std::time::Duration;

/// WAL pages after which a commit checkpoints the WAL into the database (`wal_autocheckpoint`):
/// 4 MiB of our 1 KiB pages (16 MiB in a database created with 4 KiB pages before
/// migrations/0091_cycle_layout.sql, which keeps its pages until a `VACUUM`).
pub const WAL_AUTOCHECKPOINT_PAGES: u32 = 4096;

/// The SQLite store: a pool of reader connections and one writer connection.
///
/// SQLite has one writer at a time. Several pooled connections writing concurrently make
/// SQLite's busy handler sleep and retry (milliseconds at a time, the p99 of uploads); one
/// writer connection instead queues writers fairly in the pool, in process, without sleeps.
/// Readers use WAL snapshots and never wait for the writer.
#[derive(Clone, Debug)]
pub struct SqliteStore {
    pool: SqlitePool,
    writer: SqlitePool,
    /// Group commit of cycle uploads, in [`Durability::Full`] mode.
    group: Option<group::GroupCommit>,
}

impl SqliteStore {
    /// Opens (creating if missing) the database at `url` (`sqlite://path.db`,
    /// `sqlite::memory:`), with WAL journaling, a busy timeout, foreign keys on (and 1 KiB
    /// pages for a new file), and runs the embedded migrations.
    pub(super) async fn open(url: &str, options: &StoreOptions) -> Result<Self, StoreError> {
        let sync = match options.durability {
            Durability::Normal => SqliteSynchronous::Normal,
            Durability::Full => SqliteSynchronous::Full,
        };
        let connect = SqliteConnectOptions::from_str(url)?
            .create_if_missing(true)
            // For a new database only (an existing one keeps its own): a cycle row is mostly
            // overflow pages, and small pages waste less of the last one
            // (migrations/0091_cycle_layout.sql).
            .page_size(1024)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(sync)
            .busy_timeout(Duration::from_secs(5))
            // A checkpoint (and its fsync of the database file) once per 4 MiB of WAL, as
            // SQLite's default of 1,000 pages gives with its default 4 KiB pages; with our 1 KiB
            // pages that default checkpointed 4× as often, inside the commit of one upload in a
            // few dozen, and was the live RUL's p99 (README, Performance II round 7).
            .pragma("wal_autocheckpoint", WAL_AUTOCHECKPOINT_PAGES.to_string())
            .foreign_keys(true);
        // No ping before each acquire (sqlx's default `test_before_acquire`): an embedded
        // connection cannot be lost the way a network one can, and the ping is a round trip
        // to the connection's worker thread ahead of every statement run on the pool.
        let writer = SqlitePoolOptions::new()
            .max_connections(1)
            .test_before_acquire(false)
            .acquire_timeout(Duration::from_secs(30))
            .connect_with(connect.clone())
            .await?;
        sqlx::migrate!("./migrations")
            .run(&writer)
            .await
            .map_err(|e| StoreError::Sqlx(e.into()))?;
        let pool = SqlitePoolOptions::new()
            .max_connections(options.max_connections.max(1))
            .test_before_acquire(false)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(connect)
            .await?;
        let group = (options.durability == Durability::Full)
            .then(|| group::GroupCommit::start(writer.clone()));
        Ok(Self {
            pool,
            writer,
            group,
        })
    }

    pub(super) async fn close(&self) {
        self.pool.close().await;
        self.writer.close().await;
    }

    pub(super) async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("select 1").execute(&self.writer).await?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{SqliteStore, WAL_AUTOCHECKPOINT_PAGES};
    use crate::store::StoreOptions;

    /// The writer (which commits, so checkpoints) and the readers all carry the setting.
    #[tokio::test]
    async fn every_connection_checkpoints_after_4_mib_of_wal() {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("wal.db").display());
        let s = SqliteStore::open(&url, &StoreOptions::default())
            .await
            .unwrap();
        for pool in [&s.writer, &s.pool] {
            let (pages,): (i64,) = sqlx::query_as("pragma wal_autocheckpoint")
                .fetch_one(pool)
                .await
                .unwrap();
            assert_eq!(pages, i64::from(WAL_AUTOCHECKPOINT_PAGES));
            let (size,): (i64,) = sqlx::query_as("pragma page_size")
                .fetch_one(pool)
                .await
                .unwrap();
            assert_eq!(pages * size, 4 << 20);
        }
    }
}
