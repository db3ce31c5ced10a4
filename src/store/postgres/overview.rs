//! The dashboard read model (PostgreSQL).

use super::PgStore;
use crate::store::overview::OverviewRow;
use crate::store::rows::{
    BEFORE_ALL, OverviewDbRow, RiskDbRow, matching_keys, overview_rows, risk_page,
};
use crate::store::{MotorFilter, REMAINING_NONE, RiskKey, RiskQuery, StoreError};

/// The overview columns; `$doc` is the full-document column (`r.result`, or `null` for the
/// fleet query, which reads the small summary only).
macro_rules! overview_select {
    ($doc:literal) => {
        concat!(
            "select m.motor_id, m.fleet_id, m.name, m.labels, m.retired_at, \
             coalesce(f.labels, '{}') as fleet_labels, \
             (select max(cycle) from cycle c where c.motor_id = m.motor_id) as last_cycle, \
             (select count(*) from cycle c where c.motor_id = m.motor_id) as cycles, \
             r.source, r.job_id, r.current_cycle, coalesce(s.summary, r.result) as summary, ",
            $doc,
            " as result, r.updated_at, \
             extract(epoch from (clock_timestamp() - r.updated_at::timestamptz))::float8 as age_seconds \
             from motor m left join fleet f on f.tenant = m.tenant and f.fleet_id = m.fleet_id \
             left join rul r on r.motor_id = m.motor_id \
             left join rul_summary s on s.motor_id = m.motor_id "
        )
    };
}

/// The ranking query's text with `$labels` as its label columns (read only for a label
/// filter, so that without one the scan of the motors stays on `motor_rank_idx`): every matching
/// motor's [`RiskKey`] in key order after `$5..$7`, at most `$8` rows (null: all). The
/// numbers come from `rul_rank` and the motor row's `last_cycle`; a motor with a prognosis but
/// no `rul_rank` row (written before it existed) has them read from its documents.
macro_rules! risk_keys {
    ($labels:literal) => {
        concat!(
            "with base as materialized (
  select m.motor_id, ",
            $labels,
            ", m.last_cycle,
    case when k.motor_id is not null then k.current_cycle
         else (select r.current_cycle from rul r where r.motor_id = m.motor_id) end as cc,
    case when k.motor_id is not null then k.lower
         else (select r.system_rul_lower from rul r where r.motor_id = m.motor_id) end as lower,
    case when k.motor_id is not null then k.s_current
         else (select (coalesce(s.summary, r.result)::jsonb #>> '{system,current}')::float8 from rul r left join rul_summary s on s.motor_id = r.motor_id where r.motor_id = m.motor_id) end as s_now,
    case when k.motor_id is not null then k.s_threshold
         else (select (coalesce(s.summary, r.result)::jsonb #>> '{system,threshold}')::float8 from rul r left join rul_summary s on s.motor_id = r.motor_id where r.motor_id = m.motor_id) end as s_thr,
    case when k.motor_id is not null then k.eol_median
         else (select (coalesce(s.summary, r.result)::jsonb #>> '{system,eol,median}')::bigint from rul r left join rul_summary s on s.motor_id = r.motor_id where r.motor_id = m.motor_id) end as eol_med
  from motor m left join rul_rank k on k.motor_id = m.motor_id
  where m.tenant = $1 and ($2::text is null or m.fleet_id = $2) and ($3 or m.retired_at is null)
), aged as (
  select base.*, coalesce(last_cycle, cc) as now_cycle,
    case when cc is null or lower > 4294967295.0 then null
         else greatest(lower::bigint - greatest(coalesce(last_cycle, cc) - cc, 0), 0) end as rem
  from base
), ranked as (
  select motor_id, labels, fleet_labels,
    case when cc is null then 3
         when s_now < s_thr or eol_med <= now_cycle then 0
         when rem <= $4 then 1
         else 2 end::bigint as status,
    coalesce(rem, $9) as remaining
  from aged
)
select motor_id, labels, fleet_labels, status, remaining from ranked
where (status, remaining, motor_id) > ($5, $6, $7)
order by status, remaining, motor_id
limit $8"
        )
    };
}

const RISK_KEYS: &str = risk_keys!("'{}' as labels, '{}' as fleet_labels");
const RISK_KEYS_LABELS: &str = risk_keys!(
    "m.labels, coalesce((select f.labels from fleet f where f.tenant = m.tenant and f.fleet_id = m.fleet_id), '{}') as fleet_labels"
);

impl PgStore {
    pub(crate) async fn rul_page(
        &self,
        filter: &MotorFilter,
        page: &RiskQuery,
    ) -> Result<Vec<(RiskKey, OverviewRow)>, StoreError> {
        // One row more than the page tells the caller whether another page follows.
        let want = page.limit as usize + 1;
        let after = page.after.unwrap_or(BEFORE_ALL);
        let keys = {
            let sql = if filter.labels.is_empty() {
                RISK_KEYS
            } else {
                RISK_KEYS_LABELS
            };
            let rows = sqlx::query_as::<_, RiskDbRow>(sql)
                .bind(&filter.tenant)
                .bind(&filter.fleet_id)
                .bind(filter.include_retired)
                .bind(i64::from(page.due_within))
                .bind(after.status)
                .bind(after.remaining)
                .bind(after.motor_id)
                // Label filters are matched here, on the ranked rows, until the page is full.
                .bind(filter.labels.is_empty().then_some(want as i64))
                .bind(REMAINING_NONE)
                .fetch(&self.pool);
            matching_keys(rows, filter, want).await?
        };
        if keys.is_empty() {
            return Ok(Vec::new());
        }
        let ids: Vec<i64> = keys.iter().map(|k| k.motor_id).collect();
        let rows: Vec<OverviewDbRow> = sqlx::query_as(concat!(
            overview_select!("null::text"),
            "where m.tenant = $1 and m.motor_id = any($2)"
        ))
        .bind(&filter.tenant)
        .bind(&ids)
        .fetch_all(&self.pool)
        .await?;
        risk_page(keys, rows)
    }

    pub(crate) async fn overview(
        &self,
        filter: &MotorFilter,
    ) -> Result<Vec<OverviewRow>, StoreError> {
        let rows: Vec<OverviewDbRow> = sqlx::query_as(concat!(
            overview_select!("null::text"),
            "where m.tenant = $3 and ($1::text is null or m.fleet_id = $1) and ($2 or m.retired_at is null) \
             order by m.motor_id"
        ))
        .bind(&filter.fleet_id)
        .bind(filter.include_retired)
        .bind(&filter.tenant)
        .fetch_all(&self.pool)
        .await?;
        overview_rows(rows, filter)
    }

    pub(crate) async fn overview_motor(
        &self,
        tenant: &str,
        motor_id: i64,
    ) -> Result<Option<OverviewRow>, StoreError> {
        let row: Option<OverviewDbRow> = sqlx::query_as(concat!(
            overview_select!("r.result"),
            "where m.tenant = $1 and m.motor_id = $2"
        ))
        .bind(tenant)
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(OverviewDbRow::into_row_parsed).transpose()
    }
}
