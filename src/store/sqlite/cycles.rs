//! Cycles (SQLite): the upload write path and the estimate and sample reads.

use super::SqliteStore;
use crate::core::estimate::CycleData;
use crate::store::rows::{CycleDataRow, EstimateRow, StoredCycleRow, convert};
use crate::store::{
    CycleWrite, NewCycle, ReceivedRange, StoreError, StoredEstimate, cycle_u32, json_text,
};
use sqlx::Connection as _;
use std::collections::HashMap;
use std::sync::LazyLock;

impl SqliteStore {
    pub(crate) async fn store_cycles(
        &self,
        motor_id: i64,
        cycles: &[NewCycle],
    ) -> Result<Vec<CycleWrite>, StoreError> {
        // Full durability: every upload waiting for the writer shares one fsynced commit.
        if let Some(group) = &self.group {
            return group.store(motor_id, cycles.to_vec()).await;
        }
        // A single cycle is one INSERT in autocommit mode (atomic by itself): one round trip
        // to the writer, the upload hot path. Batches share one transaction, which sqlx rolls
        // back if it is dropped unfinished.
        if cycles.len() == 1 {
            let mut conn = self.writer.conn().await?;
            return store_cycles_on(&mut conn, motor_id, cycles).await;
        }
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        let out = store_cycles_on(&mut tx, motor_id, cycles).await?;
        tx.commit().await?;
        Ok(out)
    }

    pub(crate) async fn list_estimates(
        &self,
        motor_id: i64,
        after: Option<u32>,
        received: &ReceivedRange,
        limit: u32,
    ) -> Result<Vec<StoredEstimate>, StoreError> {
        let rows: Vec<EstimateRow> = sqlx::query_as(
            "select cycle, estimate, created_at from cycle where motor_id = ?1 and cycle > ?2 \
             and (?3 is null or created_at >= ?3) and (?4 is null or created_at < ?4) \
             order by cycle limit ?5",
        )
        .bind(motor_id)
        .bind(after.map_or(-1, i64::from))
        .bind(received.since.as_deref())
        .bind(received.until.as_deref())
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }

    pub(crate) async fn last_cycle(&self, motor_id: i64) -> Result<Option<u32>, StoreError> {
        let v: Option<i64> = sqlx::query_scalar("select max(cycle) from cycle where motor_id = ?1")
            .bind(motor_id)
            .fetch_one(&self.pool)
            .await?;
        v.map(cycle_u32).transpose()
    }

    pub(crate) async fn cycle_data(
        &self,
        motor_id: i64,
        cycle: Option<u32>,
    ) -> Result<Option<(u32, CycleData)>, StoreError> {
        let row: Option<CycleDataRow> = sqlx::query_as(
            "select cycle, dt, voltage, current, speed from cycle \
             where motor_id = ?1 and (?2 is null or cycle = ?2) order by cycle desc limit 1",
        )
        .bind(motor_id)
        .bind(cycle.map(i64::from))
        .fetch_optional(&self.pool)
        .await?;
        row.map(TryInto::try_into).transpose()
    }
}

/// Rows of one multi-row insert at most (9 parameters each, far below SQLite's 32,766).
const INSERT_ROWS: usize = 64;

/// `insert into cycle … values (…), (…) on conflict do nothing returning cycle, created_at`
/// for 1 to [`INSERT_ROWS`] rows (index `rows - 1`), written once.
static INSERT_SQL: LazyLock<Vec<String>> = LazyLock::new(|| {
    (1..=INSERT_ROWS)
        .map(|rows| {
            let values: Vec<String> = (0..rows)
                .map(|r| {
                    let params: Vec<String> = (1..=9).map(|k| format!("?{}", 9 * r + k)).collect();
                    format!("({})", params.join(", "))
                })
                .collect();
            format!(
                "insert into cycle (motor_id, cycle, dt, samples, voltage, current, speed, performance, estimate) \
                 values {} on conflict (motor_id, cycle) do nothing returning cycle, created_at",
                values.join(", ")
            )
        })
        .collect()
});

/// The batch on one connection (a transaction, a savepoint, or autocommit for one cycle).
///
/// The new cycles go in with one statement per [`INSERT_ROWS`] cycles, one round trip to the
/// connection's thread each instead of one per cycle (a gRPC stream of 50 cycles held the
/// writer for 50 round trips). The cycles it did not insert were stored already: each is read
/// back and compared, in upload order, so a conflict names the first differing cycle.
pub(super) async fn store_cycles_on(
    conn: &mut sqlx::SqliteConnection,
    motor_id: i64,
    cycles: &[NewCycle],
) -> Result<Vec<CycleWrite>, StoreError> {
    let mut inserted: HashMap<u32, String> = HashMap::with_capacity(cycles.len());
    for chunk in cycles.chunks(INSERT_ROWS) {
        let sql: &'static str = &INSERT_SQL[chunk.len() - 1];
        let mut q = sqlx::query_as::<_, (i64, String)>(sql);
        for c in chunk {
            let s = &c.samples;
            q = q
                .bind(motor_id)
                .bind(i64::from(s.cycle))
                .bind(s.dt)
                .bind(s.samples() as i64)
                .bind(&s.voltage)
                .bind(&s.current)
                .bind(&s.speed)
                .bind(c.performance)
                .bind(json_text(&c.estimate));
        }
        for (cycle, received_at) in q.fetch_all(&mut *conn).await? {
            inserted.insert(cycle_u32(cycle)?, received_at);
        }
    }
    let mut out = Vec::with_capacity(cycles.len());
    for (index, c) in cycles.iter().enumerate() {
        let s = &c.samples;
        if let Some(received_at) = inserted.remove(&s.cycle) {
            out.push(CycleWrite {
                received_at,
                existing: None,
            });
            continue;
        }
        let row: StoredCycleRow = sqlx::query_as(
            "select dt, voltage, current, speed, estimate, created_at from cycle where motor_id = ?1 and cycle = ?2",
        )
        .bind(motor_id)
        .bind(i64::from(s.cycle))
        .fetch_one(&mut *conn)
        .await?;
        if !row.same_samples(s) {
            // The caller rolls the batch back: nothing of it is written.
            return Err(StoreError::CycleConflict {
                index,
                cycle: s.cycle,
            });
        }
        out.push(CycleWrite {
            existing: Some(row.estimate()?),
            received_at: row.created_at,
        });
    }
    Ok(out)
}
