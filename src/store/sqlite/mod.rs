//! The SQLite backend: connection and migrations.

/// SQLite's `now` as the schema's RFC 3339 text (UTC, milliseconds).
macro_rules! now {
    () => {
        "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')"
    };
}

mod checkpoint;
mod cycles;
mod group;
mod jobs;
mod motors;
mod overview;
mod rul;
mod systems;
mod tokens;

use super::{Durability, StoreError, StoreOptions};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteConnection, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{ConnectOptions as _, Connection as _, SqlitePool};
use std::str::FromStr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::{MappedMutexGuard, Mutex, MutexGuard, Notify};

/// The page size of a database created from now on (an existing one keeps its own until a
/// `VACUUM`). A cycle row is mostly overflow pages (migrations/0091_cycle_layout.sql): small
/// pages waste less of the last one, but every page is a WAL frame of two `pwrite`s, so 2 KiB
/// pages write a 600-sample cycle in half the system calls of 1 KiB pages and waste no more
/// (README, Performance II round 11).
pub const PAGE_SIZE: u32 = 2048;

/// WAL pages after which a commit checkpoints the WAL into the database (`wal_autocheckpoint`):
/// 16 MiB of [`PAGE_SIZE`] pages (8 MiB in a database created with 1 KiB pages in rounds 4 to
/// 10, 32 MiB with 4 KiB pages before migrations/0091_cycle_layout.sql). The background
/// checkpointer ([`checkpoint`]) copies the WAL long before; this bounds the WAL's size, since
/// SQLite starts the WAL over only after a checkpoint that finds no write running.
pub const WAL_AUTOCHECKPOINT_PAGES: u32 = (16 << 20) / PAGE_SIZE;

/// How long a write waits for the writer connection before it fails (`PoolTimedOut`).
const WRITER_TIMEOUT: Duration = Duration::from_secs(30);

/// The one writer connection, behind a fair (FIFO) async mutex instead of a pool of one.
///
/// sqlx's pool pings a connection on its way back to the pool (`return_to_pool`, a spawned
/// task and a round trip to the connection's thread) before the next waiter gets it, so each
/// write on a pool of one cost two extra hand-offs while the other writers queued behind it.
/// The mutex hands the connection over directly. A transaction dropped unfinished still rolls
/// back: sqlx queues the rollback on the connection's thread ahead of the next holder's
/// commands.
#[derive(Clone, Debug)]
pub(super) struct Writer {
    conn: Arc<Mutex<Option<SqliteConnection>>>,
    /// Told after every release, for the background checkpointer.
    wrote: Arc<Notify>,
}

/// The writer connection while held; its release wakes the background checkpointer.
pub(super) struct WriterGuard<'a> {
    conn: MappedMutexGuard<'a, SqliteConnection>,
    wrote: &'a Notify,
}

impl std::ops::Deref for WriterGuard<'_> {
    type Target = SqliteConnection;
    fn deref(&self) -> &SqliteConnection {
        &self.conn
    }
}

impl std::ops::DerefMut for WriterGuard<'_> {
    fn deref_mut(&mut self) -> &mut SqliteConnection {
        &mut self.conn
    }
}

impl Drop for WriterGuard<'_> {
    fn drop(&mut self) {
        self.wrote.notify_one();
    }
}

impl Writer {
    fn new(conn: SqliteConnection) -> Self {
        Self {
            conn: Arc::new(Mutex::new(Some(conn))),
            wrote: Arc::new(Notify::new()),
        }
    }

    /// Waits (in arrival order) for the writer connection.
    ///
    /// # Errors
    /// `PoolTimedOut` after [`WRITER_TIMEOUT`]; `PoolClosed` once the store is closed.
    pub(super) async fn conn(&self) -> Result<WriterGuard<'_>, StoreError> {
        let guard = tokio::time::timeout(WRITER_TIMEOUT, self.conn.lock())
            .await
            .map_err(|_| StoreError::Sqlx(sqlx::Error::PoolTimedOut))?;
        let conn = MutexGuard::try_map(guard, Option::as_mut)
            .map_err(|_| StoreError::Sqlx(sqlx::Error::PoolClosed))?;
        Ok(WriterGuard {
            conn,
            wrote: &self.wrote,
        })
    }

    async fn close(&self) {
        if let Some(conn) = self.conn.lock().await.take() {
            let _ = conn.close().await;
        }
    }
}

/// The SQLite store: a pool of reader connections and one writer connection.
///
/// SQLite has one writer at a time. Several connections writing concurrently make SQLite's
/// busy handler sleep and retry (milliseconds at a time, the p99 of uploads); one writer
/// connection instead queues writers fairly, in process, without sleeps. Readers use WAL
/// snapshots and never wait for the writer.
#[derive(Clone, Debug)]
pub struct SqliteStore {
    pool: SqlitePool,
    writer: Writer,
    /// Group commit of cycle uploads, in [`Durability::Full`] mode.
    group: Option<group::GroupCommit>,
    /// WAL checkpoints beside the writer (a file database; `None` in memory).
    checkpoints: Option<Arc<checkpoint::Checkpointer>>,
}

impl SqliteStore {
    /// Opens (creating if missing) the database at `url` (`sqlite://path.db`,
    /// `sqlite::memory:`), with WAL journaling, a busy timeout, foreign keys on (and
    /// [`PAGE_SIZE`] pages for a new file), and runs the embedded migrations.
    pub(super) async fn open(url: &str, options: &StoreOptions) -> Result<Self, StoreError> {
        let sync = match options.durability {
            Durability::Normal => SqliteSynchronous::Normal,
            Durability::Full => SqliteSynchronous::Full,
        };
        let connect = SqliteConnectOptions::from_str(url)?
            .create_if_missing(true)
            // For a new database only (an existing one keeps its own).
            .page_size(PAGE_SIZE)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(sync)
            .busy_timeout(Duration::from_secs(5))
            // The writer's own checkpoint only once the WAL holds 16 MiB; the background
            // checkpointer copies it long before, off the writer's path (README, Performance
            // II rounds 7 and 10).
            .pragma("wal_autocheckpoint", WAL_AUTOCHECKPOINT_PAGES.to_string())
            .foreign_keys(true);
        let mut writer = connect.connect().await?;
        sqlx::migrate!("./migrations")
            .run(&mut writer)
            .await
            .map_err(|e| StoreError::Sqlx(e.into()))?;
        let writer = Writer::new(writer);
        // No ping before each acquire (sqlx's default `test_before_acquire`): an embedded
        // connection cannot be lost the way a network one can, and the ping is a round trip
        // to the connection's worker thread ahead of every statement run on the pool.
        let pool = SqlitePoolOptions::new()
            .max_connections(options.max_connections.max(1))
            .test_before_acquire(false)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(connect.clone())
            .await?;
        let group = (options.durability == Durability::Full)
            .then(|| group::GroupCommit::start(writer.clone()));
        let in_memory = connect.get_filename().as_os_str() == ":memory:";
        let checkpoints = if in_memory {
            None
        } else {
            Some(Arc::new(
                checkpoint::Checkpointer::start(&connect, writer.wrote.clone()).await?,
            ))
        };
        Ok(Self {
            pool,
            writer,
            group,
            checkpoints,
        })
    }

    pub(super) async fn close(&self) {
        if let Some(c) = &self.checkpoints {
            c.stop().await;
        }
        self.pool.close().await;
        self.writer.close().await;
    }

    pub(super) async fn ping(&self) -> Result<(), StoreError> {
        sqlx::query("select 1")
            .execute(&mut *self.writer.conn().await?)
            .await?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{PAGE_SIZE, SqliteStore, WAL_AUTOCHECKPOINT_PAGES};
    use crate::store::StoreOptions;
    use std::time::{Duration, Instant};

    /// A store on a new file database in a directory of its own (removed when dropped).
    pub(super) async fn open_in_tempdir() -> (tempfile::TempDir, SqliteStore) {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("test.db").display());
        let s = SqliteStore::open(&url, &StoreOptions::default())
            .await
            .unwrap();
        (dir, s)
    }

    /// The background checkpointer copies the WAL into the database file and then syncs the
    /// file itself, so that the writer's own checkpoint finds little to write back; a wake-up
    /// with nothing new to copy syncs nothing.
    #[tokio::test]
    async fn the_checkpointer_syncs_the_database_file_after_copying() {
        let (_dir, s) = open_in_tempdir().await;
        let checkpoints = s.checkpoints.clone().unwrap();
        sqlx::query("create table t (b blob not null)")
            .execute(&mut *s.writer.conn().await.unwrap())
            .await
            .unwrap();
        let before = checkpoints.syncs();
        for _ in 0..50 {
            // Each guard's release wakes the checkpointer.
            sqlx::query("insert into t (b) values (zeroblob(20000))")
                .execute(&mut *s.writer.conn().await.unwrap())
                .await
                .unwrap();
        }
        // Wakes the checkpointer without writing and waits for a round that ends after the
        // wake-up. The round after that one began after every write, so it copied the WAL's
        // last frames.
        let round = || async {
            let r = checkpoints.rounds();
            drop(s.writer.conn().await.unwrap());
            let deadline = Instant::now() + Duration::from_secs(10);
            while checkpoints.rounds() == r {
                assert!(
                    Instant::now() < deadline,
                    "no checkpoint round after a wake-up"
                );
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        };
        round().await;
        round().await;
        let settled = checkpoints.syncs();
        assert!(settled > before, "no sync of the database file");
        round().await;
        assert_eq!(checkpoints.syncs(), settled, "a sync with nothing copied");
        s.close().await;
    }

    /// The writer (which commits, so checkpoints) and the readers all carry the setting.
    #[tokio::test]
    async fn every_connection_checkpoints_after_16_mib_of_wal() {
        let (_dir, s) = open_in_tempdir().await;
        let mut writer = s.writer.conn().await.unwrap();
        let mut reader = s.pool.acquire().await.unwrap();
        for conn in [&mut *writer, &mut *reader] {
            let (pages,): (i64,) = sqlx::query_as("pragma wal_autocheckpoint")
                .fetch_one(&mut *conn)
                .await
                .unwrap();
            assert_eq!(pages, i64::from(WAL_AUTOCHECKPOINT_PAGES));
            let (size,): (i64,) = sqlx::query_as("pragma page_size")
                .fetch_one(&mut *conn)
                .await
                .unwrap();
            assert_eq!(size, i64::from(PAGE_SIZE));
            assert_eq!(pages * size, 16 << 20);
        }
    }
}
