//! The dashboard read model (SQLite).

use super::SqliteStore;
use crate::store::overview::OverviewRow;
use crate::store::rows::{OverviewDbRow, overview_rows};
use crate::store::{MotorFilter, StoreError};

impl SqliteStore {
    pub(crate) async fn overview(
        &self,
        filter: &MotorFilter,
    ) -> Result<Vec<OverviewRow>, StoreError> {
        let rows: Vec<OverviewDbRow> = sqlx::query_as(
            "select m.motor_id, m.fleet_id, m.name, m.labels, m.retired_at, \
             coalesce(f.labels, '{}') as fleet_labels, \
             (select max(cycle) from cycle c where c.motor_id = m.motor_id) as last_cycle, \
             (select count(*) from cycle c where c.motor_id = m.motor_id) as cycles, \
             r.source, r.job_id, r.current_cycle, r.result, r.updated_at, \
             (julianday('now') - julianday(r.updated_at)) * 86400.0 as age_seconds \
             from motor m left join fleet f on f.tenant = m.tenant and f.fleet_id = m.fleet_id \
             left join rul r on r.motor_id = m.motor_id \
             where m.tenant = ?3 and (?1 is null or m.fleet_id = ?1) and (?2 or m.retired_at is null) \
             order by m.motor_id",
        )
        .bind(&filter.fleet_id)
        .bind(filter.include_retired)
        .bind(&filter.tenant)
        .fetch_all(&self.pool)
        .await?;
        overview_rows(rows, filter)
    }
}
