//! The dashboard read model (PostgreSQL).

use super::PgStore;
use crate::store::overview::OverviewRow;
use crate::store::rows::{
    BEFORE_ALL, OverviewDbRow, RiskDbRow, matching_keys, overview_rows, risk_class,
    risk_label_columns, risk_page, risk_variant,
};
use crate::store::{MotorFilter, RiskKey, RiskQuery, StoreError};

/// The overview columns; `$doc` is the full-document column (`r.result`, or `null` for the
/// fleet query, which reads the small summary only).
macro_rules! overview_select {
    ($doc:literal) => {
        concat!(
            "select m.motor_id, m.fleet_id, m.name, m.labels, m.retired_at, \
             coalesce(f.labels, '{}') as fleet_labels, \
             m.last_cycle, \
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
/// filter, so that without one the scan stays on a covering index) and `$fleet` as its fleet
/// condition (`$2::text is null`, or `m.fleet_id = $2` for the fleet's own index): the matching
/// motors' [`RiskKey`]s in key order after `$5..$7` (the cursor's class, see [`risk_class`]), at
/// most `$8` rows (null: all). The key is stored on the motor row (migration 0093) and the
/// status of class 1 is split here by the page's `due_within` (`$4`).
macro_rules! risk_keys {
    ($labels:expr, $fleet:literal) => {
        concat!(
            "select m.motor_id, ",
            $labels,
            ",
  case when m.rank_class = 1 then case when m.rank_remaining <= $4 then 1 else 2 end
       else m.rank_class end::bigint as status,
  m.rank_remaining as remaining
from motor m
where m.tenant = $1 and ",
            $fleet,
            " and ($3 or m.retired_at is null)
  and (m.rank_class, m.rank_remaining, m.motor_id) > ($5, $6, $7)
order by m.rank_class, m.rank_remaining, m.motor_id
limit $8"
        )
    };
}

/// The ranking query without and with a fleet, then the same with the label columns (the
/// order of [`risk_variant`]).
const RISK_KEYS: [&str; 4] = [
    risk_keys!("'{}' as labels, '{}' as fleet_labels", "$2::text is null"),
    risk_keys!("'{}' as labels, '{}' as fleet_labels", "m.fleet_id = $2"),
    risk_keys!(risk_label_columns!(), "$2::text is null"),
    risk_keys!(risk_label_columns!(), "m.fleet_id = $2"),
];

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
            let sql = RISK_KEYS[risk_variant(filter)];
            let rows = sqlx::query_as::<_, RiskDbRow>(sql)
                .bind(&filter.tenant)
                .bind(&filter.fleet_id)
                .bind(filter.include_retired)
                .bind(i64::from(page.due_within))
                .bind(risk_class(after.status))
                .bind(after.remaining)
                .bind(after.motor_id)
                // Label filters are matched here, on the ranked rows, until the page is full.
                .bind(filter.labels.is_empty().then_some(want as i64))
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
