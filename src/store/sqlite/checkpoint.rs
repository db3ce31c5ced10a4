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

use sqlx::sqlite::{SqliteConnectOptions, SqliteConnection};
use sqlx::{ConnectOptions as _, Connection as _};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::Notify;
use tokio_util::sync::CancellationToken;

/// How long after a write the checkpoint starts: the writes of that time share it (and its
/// two fsyncs).
const DELAY: Duration = Duration::from_millis(5);

/// The background checkpointer: woken by the writer's releases, stopped by [`Self::stop`].
#[derive(Debug)]
pub(super) struct Checkpointer {
    stop: CancellationToken,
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
        let stop = CancellationToken::new();
        let task = tokio::spawn(run(conn, wrote, stop.clone()));
        Ok(Self {
            stop,
            task: tokio::sync::Mutex::new(Some(task)),
        })
    }

    /// Stops the task after its checkpoint in progress, and closes its connection.
    pub(super) async fn stop(&self) {
        self.stop.cancel();
        if let Some(task) = self.task.lock().await.take() {
            let _ = task.await;
        }
    }
}

async fn run(mut conn: SqliteConnection, wrote: Arc<Notify>, stop: CancellationToken) {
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
        if let Err(e) = r {
            tracing::warn!(error = %e, "background WAL checkpoint failed");
        }
    }
    let _ = conn.close().await;
}
