//! WAL checkpoints off the writer's path.
//!
//! SQLite's automatic checkpoint runs inside the commit that finds the WAL past
//! `wal_autocheckpoint` pages: the one writer connection copies the WAL's pages into the
//! database and waits for the fsyncs, while every upload queued behind it waits too. Under
//! steady uploads it also fell behind: the WAL grew to 129 MB during a 10⁴-cycle HTTP run,
//! far ahead of the database file (README, Performance II round 10).
//!
//! Instead a connection of its own runs `PRAGMA wal_checkpoint(PASSIVE)` [`DELAY`] after the
//! writer is released: a passive checkpoint takes no writer lock, so the writer keeps
//! appending while the pages are copied and synced. The writer's own automatic checkpoint
//! stays as the bound on the WAL's size: SQLite starts the WAL over only when a write begins
//! with every frame copied, which steady writes rarely allow, so when the WAL reaches
//! [`super::WAL_AUTOCHECKPOINT_PAGES`] the writer copies what is left (the frames since the
//! last passive checkpoint, not the whole WAL) and the next write starts the WAL over.
//!
//! A passive checkpoint syncs the WAL before it copies, but SQLite syncs the database file
//! only when a checkpoint has copied the whole WAL, which under steady writes is the writer's
//! own at [`super::WAL_AUTOCHECKPOINT_PAGES`]: that one fsync then wrote back the 16 MiB the
//! passive checkpoints had copied, 20-31 ms with every upload queued behind it, once per
//! 700-900 uploads (README, Performance II round 11). So after each checkpoint that copied
//! frames the checkpointer also syncs the database file itself (`fdatasync`, on a blocking
//! thread), and the writer's fsync finds little left to write. An extra sync is never unsafe:
//! it only makes durable early what SQLite would make durable later.

use sqlx::sqlite::{SqliteConnectOptions, SqliteConnection};
use sqlx::{ConnectOptions as _, Connection as _};
use std::fs::File;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;

/// How long after a write the checkpoint starts: the writes of that time share it (and its
/// two fsyncs).
const DELAY: Duration = Duration::from_millis(5);

/// What the task has done, counted.
#[derive(Debug, Default)]
struct Counts {
    /// Syncs of the database file.
    syncs: AtomicU64,
    /// Wake-ups handled (a checkpoint tried, and its sync if it copied frames).
    rounds: AtomicU64,
}

/// The background checkpointer: woken by the writer's releases, stopped by [`Self::stop`].
#[derive(Debug)]
pub(super) struct Checkpointer {
    stop: CancellationToken,
    /// Syncs of the database file and checkpoint rounds done so far (read by the tests).
    #[cfg_attr(not(test), expect(dead_code, reason = "read by the tests"))]
    counts: Arc<Counts>,
    task: tokio::sync::Mutex<Option<tokio::task::JoinHandle<()>>>,
}

impl Checkpointer {
    /// Opens its connection and starts the task.
    ///
    /// # Errors
    /// The connection's.
    pub(super) async fn start(
        connect: &SqliteConnectOptions,
        wrote: Arc<Notify>,
    ) -> Result<Self, sqlx::Error> {
        let conn = connect.connect().await?;
        // Opened for writing only so that the sync is allowed everywhere; nothing is written.
        let db = std::fs::OpenOptions::new()
            .write(true)
            .open(connect.get_filename())
            .map_err(sqlx::Error::Io)?;
        let stop = CancellationToken::new();
        let counts = Arc::new(Counts::default());
        let task = tokio::spawn(run(conn, Arc::new(db), wrote, counts.clone(), stop.clone()));
        Ok(Self {
            stop,
            counts,
            task: tokio::sync::Mutex::new(Some(task)),
        })
    }

    /// Syncs of the database file done so far.
    #[cfg(test)]
    pub(super) fn syncs(&self) -> u64 {
        self.counts.syncs.load(Ordering::SeqCst)
    }

    /// Wake-ups handled so far.
    #[cfg(test)]
    pub(super) fn rounds(&self) -> u64 {
        self.counts.rounds.load(Ordering::SeqCst)
    }

    /// Stops the task after its checkpoint in progress, and closes its connection.
    pub(super) async fn stop(&self) {
        self.stop.cancel();
        if let Some(task) = self.task.lock().await.take() {
            let _ = task.await;
        }
    }
}

async fn run(
    mut conn: SqliteConnection,
    db: Arc<File>,
    wrote: Arc<Notify>,
    counts: Arc<Counts>,
    stop: CancellationToken,
) {
    // Frames of the WAL copied at the last checkpoint (it starts over with the WAL).
    let mut copied = 0;
    loop {
        tokio::select! {
            () = stop.cancelled() => break,
            () = wrote.notified() => {}
        }
        tokio::select! {
            () = stop.cancelled() => break,
            () = tokio::time::sleep(DELAY) => {}
        }
        // (busy, frames in the WAL, frames copied); a failure is logged and the next write
        // tries again, while the writer's own checkpoint still bounds the WAL.
        let r: Result<(i64, i64, i64), _> = sqlx::query_as("pragma wal_checkpoint(PASSIVE)")
            .fetch_one(&mut conn)
            .await;
        match r {
            Err(e) => tracing::warn!(error = %e, "background WAL checkpoint failed"),
            Ok((_, _, now)) => {
                if now != copied && now > 0 {
                    let db = db.clone();
                    match tokio::task::spawn_blocking(move || db.sync_data()).await {
                        Ok(Ok(())) => {
                            counts.syncs.fetch_add(1, Ordering::SeqCst);
                        }
                        Ok(Err(e)) => tracing::warn!(error = %e, "background database sync failed"),
                        Err(e) => tracing::warn!(error = %e, "background database sync panicked"),
                    }
                }
                copied = now;
            }
        }
        counts.rounds.fetch_add(1, Ordering::SeqCst);
    }
    let _ = conn.close().await;
}
