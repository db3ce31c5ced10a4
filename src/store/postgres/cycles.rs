//! Cycles (PostgreSQL): the upload write path and the estimate and sample reads.
//!
//! Several replicas may store cycles of the same motor at once. The insert is
//! `on conflict do nothing` on the primary key (motor_id, cycle): a second insert of a cycle
//! another transaction has inserted but not committed waits for that commit, then does
//! nothing, and the comparison that follows reads the committed row (READ COMMITTED takes a
//! new snapshot per statement). So a cycle is stored once, and a re-upload of it is either
//! answered with the stored estimate or refused as a conflict, never duplicated or lost.

use super::{PgStore, is_retryable};
use crate::core::estimate::CycleData;
use crate::store::rows::{CycleDataRow, EstimateRow, StoredCycleRow, convert};
use crate::store::{
    CycleWrite, NewCycle, ReceivedRange, StoreError, StoredEstimate, cycle_u32, json_text,
};

impl PgStore {
    pub(crate) async fn store_cycles(
        &self,
        motor_id: i64,
        cycles: &[NewCycle],
    ) -> Result<Vec<CycleWrite>, StoreError> {
        // One cycle: one INSERT in autocommit mode (atomic by itself), one round trip.
        if cycles.len() == 1 {
            let mut conn = self.pool.acquire().await?;
            return store_cycles_on(&mut conn, motor_id, cycles).await;
        }
        // Two batches inserting overlapping cycles in different orders can deadlock; the
        // database aborts one of them, which is then simply retried.
        let mut attempt = 0;
        loop {
            let mut tx = self.pool.begin().await?;
            match store_cycles_on(&mut tx, motor_id, cycles).await {
                Ok(out) => {
                    tx.commit().await?;
                    return Ok(out);
                }
                Err(e) if is_retryable(&e) && attempt < 5 => attempt += 1,
                Err(e) => return Err(e),
            }
        }
    }

    pub(crate) async fn list_estimates(
        &self,
        motor_id: i64,
        after: Option<u32>,
        received: &ReceivedRange,
        limit: u32,
    ) -> Result<Vec<StoredEstimate>, StoreError> {
        let rows: Vec<EstimateRow> = sqlx::query_as(
            // `collate "C"`: byte order, which is time order for the one fixed-width UTC
            // form the column holds, whatever the database's default collation.
            "select cycle, estimate, created_at from cycle where motor_id = $1 and cycle > $2 \
             and ($3::text is null or created_at >= $3 collate \"C\") \
             and ($4::text is null or created_at < $4 collate \"C\") \
             order by cycle limit $5",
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
        let v: Option<i64> = sqlx::query_scalar("select max(cycle) from cycle where motor_id = $1")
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
             where motor_id = $1 and ($2::bigint is null or cycle = $2) order by cycle desc limit 1",
        )
        .bind(motor_id)
        .bind(cycle.map(i64::from))
        .fetch_optional(&self.pool)
        .await?;
        row.map(TryInto::try_into).transpose()
    }
}

/// Inserts one cycle (nothing on a conflict) and returns its `created_at`.
const INSERT: &str = "insert into cycle (motor_id, cycle, dt, samples, voltage, current, speed, performance, estimate) \
     values ($1, $2, $3, $4, $5, $6, $7, $8, $9) on conflict (motor_id, cycle) do nothing \
     returning created_at";

/// [`INSERT`] that also moves the motor's `last_cycle` and with it its fleet-list key
/// (migration 0093), in the same statement (a one-cycle
/// upload runs in autocommit mode). The update runs after the insert, so the motor row's lock
/// is the statement's last.
const INSERT_ONE: &str = "with ins as (insert into cycle (motor_id, cycle, dt, samples, voltage, current, speed, performance, estimate) \
     values ($1, $2, $3, $4, $5, $6, $7, $8, $9) on conflict (motor_id, cycle) do nothing \
     returning cycle, created_at), \
     upd as (update motor set last_cycle = greatest(coalesce(motor.last_cycle, -1), ins.cycle), \
     (rank_class, rank_remaining) = (select v.rank_class, v.rank_remaining \
     from motor_risk(motor.motor_id, greatest(coalesce(motor.last_cycle, -1), ins.cycle)) v) \
     from ins where motor.motor_id = $1) \
     select created_at from ins";

async fn store_cycles_on(
    conn: &mut sqlx::PgConnection,
    motor_id: i64,
    cycles: &[NewCycle],
) -> Result<Vec<CycleWrite>, StoreError> {
    let single = cycles.len() == 1;
    let mut out = Vec::with_capacity(cycles.len());
    let mut newest: Option<u32> = None;
    for (index, c) in cycles.iter().enumerate() {
        let s = &c.samples;
        let inserted: Option<String> = sqlx::query_scalar(if single { INSERT_ONE } else { INSERT })
            .bind(motor_id)
            .bind(i64::from(s.cycle))
            .bind(s.dt)
            .bind(s.samples() as i64)
            .bind(&s.voltage)
            .bind(&s.current)
            .bind(&s.speed)
            .bind(c.performance)
            .bind(json_text(&c.estimate))
            .fetch_optional(&mut *conn)
            .await?;
        if let Some(received_at) = inserted {
            newest = newest.max(Some(s.cycle));
            out.push(CycleWrite {
                received_at,
                existing: None,
            });
            continue;
        }
        let row: StoredCycleRow = sqlx::query_as(
            "select dt, voltage, current, speed, estimate, created_at from cycle where motor_id = $1 and cycle = $2",
        )
        .bind(motor_id)
        .bind(i64::from(s.cycle))
        .fetch_one(&mut *conn)
        .await?;
        if !row.same_samples(s) {
            // The caller rolls the transaction back: nothing of the batch is written.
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
    // A batch moves the motor's last cycle once, after its inserts (see INSERT_ONE for one
    // cycle): the motor row's lock is the transaction's last, so it cannot close a deadlock.
    if let (false, Some(newest)) = (single, newest) {
        sqlx::query(
            "update motor set last_cycle = greatest(coalesce(last_cycle, -1), $2), \
             (rank_class, rank_remaining) = (select v.rank_class, v.rank_remaining \
             from motor_risk(motor_id, greatest(coalesce(last_cycle, -1), $2)) v) where motor_id = $1",
        )
        .bind(motor_id)
        .bind(i64::from(newest))
        .execute(&mut *conn)
        .await?;
    }
    Ok(out)
}
