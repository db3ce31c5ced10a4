//! Latest prognoses and the live particle-filter state (SQLite).

use super::SqliteStore;
use crate::store::rows::{LiveFoldRow, LiveRow, LiveVersionRow, RulListRow, RulRow, filter_rul};
use crate::store::{
    LiveRecord, LiveVersion, MotorFilter, RulDoc, RulRecord, RulSource, StoreError, json_text,
};
use sqlx::Connection as _;

macro_rules! rul_select {
    () => {
        "select r.motor_id, m.fleet_id, m.name, r.source, r.job_id, r.current_cycle, \
     r.system_rul_lower, r.result, r.updated_at, \
     (select max(cycle) from cycle c where c.motor_id = r.motor_id) as last_cycle"
    };
}

impl SqliteStore {
    pub(crate) async fn put_live(
        &self,
        motor_id: i64,
        last_cycle: u32,
        state: &[u8],
        rul: Option<RulDoc<'_>>,
    ) -> Result<bool, StoreError> {
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        let written = sqlx::query(concat!("insert into live_filter (motor_id, last_cycle, state) values (?1, ?2, ?3) on conflict (motor_id) do update \
             set last_cycle = excluded.last_cycle, state = excluded.state, updated_at = ", now!(), " \
             where excluded.last_cycle > live_filter.last_cycle"))
        .bind(motor_id)
        .bind(i64::from(last_cycle))
        .bind(state)
        .execute(&mut *tx)
        .await?;
        let written = written.rows_affected() == 1;
        if written {
            sqlx::query("delete from live_fold where motor_id = ?1 and cycle <= ?2")
                .bind(motor_id)
                .bind(i64::from(last_cycle))
                .execute(&mut *tx)
                .await?;
            if let Some(rul) = rul {
                upsert_rul(&mut tx, motor_id, RulSource::Live, None, last_cycle, rul).await?;
            }
        }
        tx.commit().await?;
        Ok(written)
    }

    pub(crate) async fn put_live_folds(
        &self,
        motor_id: i64,
        folds: &[(u32, Vec<u8>)],
        rul: Option<RulDoc<'_>>,
    ) -> Result<bool, StoreError> {
        let (Some(first), Some(newest)) = (folds.first(), folds.last()) else {
            return Ok(false);
        };
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        // One entry (an upload of one new cycle, the hot path): the checks, the entry and the
        // RUL in one command to the connection's thread instead of five.
        if let [(cycle, entry)] = folds {
            let sql = if rul.is_some() {
                APPEND_FOLD_WITH_RUL
            } else {
                APPEND_FOLD
            };
            let mut q = sqlx::query(sql)
                .bind(motor_id)
                .bind(i64::from(*cycle))
                .bind(entry);
            if let Some(rul) = rul {
                q = q
                    .bind(rul.lower)
                    .bind(json_text(rul.result))
                    .bind(json_text(rul.summary))
                    .bind(rul.current)
                    .bind(rul.threshold)
                    .bind(rul.eol_median.map(i64::from))
                    .bind(RulSource::Live.as_str());
                // sqlx binds the numbers a statement leaves out below its highest (?3, ?5 and
                // ?6 in the `rul_rank` upsert) to arguments from a count shared by the
                // statements of a query, and stops binding where that count passes the last
                // argument, leaving the statement's remaining parameters NULL. NULLs past the
                // last one used keep the count within the arguments (service_store's live
                // journal test fails without them).
                for _ in 0..APPEND_FOLD_PADDING {
                    q = q.bind(None::<i64>);
                }
            }
            // Every statement after the first writes only if the first did.
            let written = q.execute(&mut *tx).await?.rows_affected() > 0;
            tx.commit().await?;
            return Ok(written);
        }
        // Several entries, ascending: the first under the same rule (newer than the checkpoint
        // and the journal), or nothing is written; then the others after it.
        let appended = sqlx::query(APPEND_FOLD)
            .bind(motor_id)
            .bind(i64::from(first.0))
            .bind(&first.1)
            .execute(&mut *tx)
            .await?
            .rows_affected()
            == 1;
        if !appended {
            return Ok(false);
        }
        for (cycle, entry) in &folds[1..] {
            sqlx::query("insert into live_fold (motor_id, cycle, entry) values (?1, ?2, ?3)")
                .bind(motor_id)
                .bind(i64::from(*cycle))
                .bind(entry)
                .execute(&mut *tx)
                .await?;
        }
        if let Some(rul) = rul {
            upsert_rul(&mut tx, motor_id, RulSource::Live, None, newest.0, rul).await?;
        }
        tx.commit().await?;
        Ok(true)
    }

    pub(crate) async fn get_live(&self, motor_id: i64) -> Result<Option<LiveRecord>, StoreError> {
        // One read transaction: both reads see one snapshot (a checkpoint written in
        // between deletes entries).
        let mut tx = self.pool.begin().await?;
        let row: Option<LiveRow> = sqlx::query_as(
            "select last_cycle, cast(state as blob) as state from live_filter where motor_id = ?1",
        )
        .bind(motor_id)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(row) = row else {
            return Ok(None);
        };
        let journal: Vec<LiveFoldRow> = sqlx::query_as(
            "select j.cycle, j.entry from live_fold j join live_filter f using (motor_id) \
             where j.motor_id = ?1 and j.cycle > f.last_cycle order by j.cycle",
        )
        .bind(motor_id)
        .fetch_all(&mut *tx)
        .await?;
        tx.commit().await?;
        row.record(journal).map(Some)
    }

    pub(crate) async fn live_version(
        &self,
        motor_id: i64,
    ) -> Result<Option<LiveVersion>, StoreError> {
        let row: Option<LiveVersionRow> = sqlx::query_as(
            "select f.last_cycle as checkpoint_cycle, coalesce(max(j.cycle), f.last_cycle) as last_cycle, \
             count(j.cycle) as journal from live_filter f \
             left join live_fold j on j.motor_id = f.motor_id and j.cycle > f.last_cycle \
             where f.motor_id = ?1 group by f.motor_id, f.last_cycle",
        )
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(TryInto::try_into).transpose()
    }

    pub(crate) async fn get_rul(&self, motor_id: i64) -> Result<Option<RulRecord>, StoreError> {
        let row: Option<RulRow> = sqlx::query_as(concat!(
            rul_select!(),
            " from rul r join motor m using (motor_id) where r.motor_id = ?1"
        ))
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(RulRecord::try_from).transpose()
    }

    pub(crate) async fn list_rul(
        &self,
        filter: &MotorFilter,
        limit: u32,
    ) -> Result<Vec<RulRecord>, StoreError> {
        let rows: Vec<RulListRow> = sqlx::query_as(concat!(rul_select!(), ", m.labels, coalesce(f.labels, '{}') as fleet_labels \
             from rul r join motor m using (motor_id) left join fleet f on f.tenant = m.tenant and f.fleet_id = m.fleet_id \
             where m.tenant = ?3 and (?1 is null or m.fleet_id = ?1) and (?2 or m.retired_at is null) \
             order by r.system_rul_lower, r.motor_id limit ?4"))
        .bind(&filter.fleet_id)
        .bind(filter.include_retired)
        .bind(&filter.tenant)
        // Without a label filter the page is the first `limit` rows; label filters are
        // matched here after the query (`filter_rul`), so then every row is read (-1: no limit).
        .bind(if filter.labels.is_empty() { i64::from(limit) } else { -1 })
        .fetch_all(&self.pool)
        .await?;
        filter_rul(rows, filter, limit)
    }
}

/// `rul`'s conflict rule: a prognosis never replaces one computed at a later cycle (a slow
/// refit finishing after the live filter moved on).
macro_rules! rul_upsert {
    () => {
        concat!(
            " on conflict (motor_id) do update set source = excluded.source, job_id = excluded.job_id, \
             current_cycle = excluded.current_cycle, system_rul_lower = excluded.system_rul_lower, result = excluded.result, \
             updated_at = ",
            now!(),
            " where excluded.current_cycle >= rul.current_cycle"
        )
    };
}

/// The summary's, under the same rule, so it is always the summary of the `rul` row.
macro_rules! rul_summary_upsert {
    () => {
        " on conflict (motor_id) do update set current_cycle = excluded.current_cycle, summary = excluded.summary \
         where excluded.current_cycle >= rul_summary.current_cycle"
    };
}

/// And that of the numbers the fleet list ranks by (`rul_page`), in their narrow table.
macro_rules! rul_rank_upsert {
    () => {
        " on conflict (motor_id) do update set current_cycle = excluded.current_cycle, lower = excluded.lower, \
         s_current = excluded.s_current, s_threshold = excluded.s_threshold, eol_median = excluded.eol_median \
         where excluded.current_cycle >= rul_rank.current_cycle"
    };
}

/// One journal entry appended after the checkpoint and the newest entry (?1 motor, ?2 cycle,
/// ?3 entry); nothing when the cycle is not newer or there is no checkpoint.
macro_rules! append_fold {
    () => {
        "insert into live_fold (motor_id, cycle, entry) select ?1, ?2, ?3 from live_filter f \
         where f.motor_id = ?1 and ?2 > max(f.last_cycle, \
         coalesce((select max(j.cycle) from live_fold j where j.motor_id = ?1), f.last_cycle))"
    };
}

/// [`append_fold!`] alone (a filter without a report yet, or the first of several entries).
const APPEND_FOLD: &str = append_fold!();

/// [`append_fold!`] then the live RUL at its cycle (?4 lower, ?5 document, ?6 summary, ?7 S
/// now, ?8 threshold, ?9 median EOL, ?10 source), as one command. Each statement runs only if
/// the one before it wrote its row (`changes()`): the rule of `put_live_folds` (no RUL without
/// its entry) and of [`upsert_rul`] (no summary or rank without their `rul` row).
const APPEND_FOLD_WITH_RUL: &str = concat!(
    append_fold!(),
    ";",
    "insert into rul (motor_id, source, job_id, current_cycle, system_rul_lower, result) \
     select ?1, ?10, null, ?2, ?4, ?5 where changes() = 1",
    rul_upsert!(),
    ";",
    "insert into rul_summary (motor_id, current_cycle, summary) select ?1, ?2, ?6 where changes() = 1",
    rul_summary_upsert!(),
    ";",
    "insert into rul_rank (motor_id, current_cycle, lower, s_current, s_threshold, eol_median) \
     select ?1, ?2, ?4, ?7, ?8, ?9 where changes() = 1",
    rul_rank_upsert!(),
);

/// Unused arguments after [`APPEND_FOLD_WITH_RUL`]'s ten. Its statements leave out
/// 0 + 5 + 3 + 3 = 11 numbers below their highest, one more than its arguments; the rest is
/// room for edits.
const APPEND_FOLD_PADDING: usize = 32;

pub(super) async fn upsert_rul(
    tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
    motor_id: i64,
    source: RulSource,
    job_id: Option<i64>,
    current_cycle: u32,
    rul: RulDoc<'_>,
) -> Result<(), StoreError> {
    sqlx::query(concat!(
        "insert into rul (motor_id, source, job_id, current_cycle, system_rul_lower, result) values (?1, ?2, ?3, ?4, ?5, ?6)",
        rul_upsert!()
    ))
    .bind(motor_id)
    .bind(source.as_str())
    .bind(job_id)
    .bind(i64::from(current_cycle))
    .bind(rul.lower)
    .bind(json_text(rul.result))
    .execute(&mut **tx)
    .await?;
    sqlx::query(concat!(
        "insert into rul_summary (motor_id, current_cycle, summary) values (?1, ?2, ?3)",
        rul_summary_upsert!()
    ))
    .bind(motor_id)
    .bind(i64::from(current_cycle))
    .bind(json_text(rul.summary))
    .execute(&mut **tx)
    .await?;
    sqlx::query(concat!(
        "insert into rul_rank (motor_id, current_cycle, lower, s_current, s_threshold, eol_median) \
         values (?1, ?2, ?3, ?4, ?5, ?6)",
        rul_rank_upsert!()
    ))
    .bind(motor_id)
    .bind(i64::from(current_cycle))
    .bind(rul.lower)
    .bind(rul.current)
    .bind(rul.threshold)
    .bind(rul.eol_median.map(i64::from))
    .execute(&mut **tx)
    .await?;
    Ok(())
}
