//! Group commit for `--durability full`.
//!
//! With `synchronous = FULL` every commit waits for an fsync of the WAL (milliseconds on a
//! disk, versus microseconds for NORMAL's write without fsync). One commit per upload would
//! cap the upload rate at the fsync rate; instead one task owns the writer for cycle uploads
//! and, whenever it wakes, takes every upload that is waiting (up to [`MAX_GROUP`]) and
//! writes them in one transaction, each inside its own SAVEPOINT: a batch that conflicts
//! rolls back to its savepoint alone (all or nothing per upload, as before), the others
//! commit together, and every client is answered only after the one fsync that made its
//! cycles durable.

use super::Writer;
use super::cycles::store_cycles_on;
use crate::store::{CycleWrite, NewCycle, StoreError};
use tokio::sync::{mpsc, oneshot};

/// Uploads written in one transaction at most.
pub const MAX_GROUP: usize = 256;

type Reply = oneshot::Sender<Result<Vec<CycleWrite>, StoreError>>;

struct Pending {
    motor_id: i64,
    cycles: Vec<NewCycle>,
    reply: Reply,
}

/// The handle uploads send their batches to.
#[derive(Clone, Debug)]
pub struct GroupCommit {
    tx: mpsc::Sender<Pending>,
}

impl std::fmt::Debug for Pending {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pending")
            .field("motor_id", &self.motor_id)
            .field("cycles", &self.cycles.len())
            .finish()
    }
}

impl GroupCommit {
    /// Starts the committing task on the writer.
    pub fn start(writer: Writer) -> Self {
        let (tx, rx) = mpsc::channel(4 * MAX_GROUP);
        tokio::spawn(run(writer, rx));
        Self { tx }
    }

    /// Stores one upload's batch (see [`crate::store::Store::store_cycles`]); returns after the
    /// commit that contains it.
    ///
    /// # Errors
    /// As `store_cycles`; a failed group commit fails every upload in it.
    pub async fn store(
        &self,
        motor_id: i64,
        cycles: Vec<NewCycle>,
    ) -> Result<Vec<CycleWrite>, StoreError> {
        let (reply, rx) = oneshot::channel();
        self.tx
            .send(Pending {
                motor_id,
                cycles,
                reply,
            })
            .await
            .map_err(|_| StoreError::Sqlx(sqlx::Error::PoolClosed))?;
        rx.await
            .map_err(|_| StoreError::Sqlx(sqlx::Error::PoolClosed))?
    }
}

async fn run(writer: Writer, mut rx: mpsc::Receiver<Pending>) {
    while let Some(first) = rx.recv().await {
        let mut group = vec![first];
        while group.len() < MAX_GROUP {
            match rx.try_recv() {
                Ok(p) => group.push(p),
                Err(_) => break,
            }
        }
        match commit_group(&writer, &group).await {
            Ok(results) => {
                for (p, r) in group.into_iter().zip(results) {
                    let _ = p.reply.send(r);
                }
            }
            Err(e) => {
                tracing::error!(error = %e, uploads = group.len(), "group commit failed");
                let text = e.to_string();
                for p in group {
                    let _ = p
                        .reply
                        .send(Err(StoreError::Sqlx(sqlx::Error::Protocol(text.clone()))));
                }
            }
        }
    }
}

/// One transaction for the whole group; per upload a savepoint. Returns each upload's own
/// result (a conflict is that upload's error and leaves nothing of it written).
async fn commit_group(
    writer: &Writer,
    group: &[Pending],
) -> Result<Vec<Result<Vec<CycleWrite>, StoreError>>, StoreError> {
    let mut conn = writer.conn().await?;
    sqlx::query("begin immediate").execute(&mut *conn).await?;
    let mut results = Vec::with_capacity(group.len());
    let body = async {
        for p in group {
            sqlx::query("savepoint upload").execute(&mut *conn).await?;
            match store_cycles_on(&mut conn, p.motor_id, &p.cycles).await {
                Ok(r) => {
                    sqlx::query("release upload").execute(&mut *conn).await?;
                    results.push(Ok(r));
                }
                Err(e @ (StoreError::CycleConflict { .. } | StoreError::Duplicate(_))) => {
                    sqlx::query("rollback to upload")
                        .execute(&mut *conn)
                        .await?;
                    sqlx::query("release upload").execute(&mut *conn).await?;
                    results.push(Err(e));
                }
                // A database error (foreign key: the motor vanished, I/O): that upload
                // fails alone as well.
                Err(e) => {
                    sqlx::query("rollback to upload")
                        .execute(&mut *conn)
                        .await?;
                    sqlx::query("release upload").execute(&mut *conn).await?;
                    results.push(Err(e));
                }
            }
        }
        sqlx::query("commit").execute(&mut *conn).await?;
        Ok::<(), StoreError>(())
    };
    if let Err(e) = body.await {
        let _ = sqlx::query("rollback").execute(&mut *conn).await;
        return Err(e);
    }
    Ok(results)
}
