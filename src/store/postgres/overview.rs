//! The dashboard read model (PostgreSQL).

use super::PgStore;
use crate::store::overview::OverviewRow;
use crate::store::rows::{OverviewDbRow, overview_rows};
use crate::store::{MotorFilter, StoreError};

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

impl PgStore {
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
