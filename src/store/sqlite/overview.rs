//! The dashboard read model (SQLite).

use super::SqliteStore;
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
             (julianday('now') - julianday(r.updated_at)) * 86400.0 as age_seconds \
             from motor m left join fleet f on f.tenant = m.tenant and f.fleet_id = m.fleet_id \
             left join rul r on r.motor_id = m.motor_id \
             left join rul_summary s on s.motor_id = m.motor_id "
        )
    };
}

/// One arm of the ranking query: the motors matching the filter whose key is after the cursor
/// in the way `$after` says, in key order. `$labels` are its label columns (read only for a
/// label filter, so that without one the scan stays on a covering index) and `$fleet` its
/// fleet condition (`?2 is null`, or `m.fleet_id = ?2` for the fleet's own index). The key is
/// stored on the motor row (migration 0093); the status of class 1 is split here by the page's
/// `due_within` (`?4`).
macro_rules! risk_arm {
    ($labels:expr, $fleet:expr, $after:expr) => {
        concat!(
            "select m.motor_id, ",
            $labels,
            ", case when m.rank_class = 1 then case when m.rank_remaining <= ?4 then 1 else 2 end \
               else m.rank_class end as status, \
             m.rank_remaining as remaining, m.rank_class as rank_class \
             from motor m where m.tenant = ?1 and ",
            $fleet,
            " and (?3 or m.retired_at is null) and ",
            $after
        )
    };
}

/// The ranking query: every matching motor's [`RiskKey`] in key order after the cursor `?5..?7`
/// (its status as the stored class, see [`risk_class`]), at most `?8` rows (-1: all). "After"
/// is three arms, each one index seek, merged in order: the cursor's own class and remaining
/// life with a greater id, its class with a greater remaining life, a greater class. (SQLite
/// cannot seek a row value that ends in the rowid, and seeks `(a, b) > (x, y)` as `>=` and
/// skips the equal run: paging through motors of equal keys, such as the many without a
/// prognosis, would read every earlier one.)
macro_rules! risk_keys {
    ($labels:expr, $fleet:expr) => {
        concat!(
            risk_arm!(
                $labels,
                $fleet,
                "m.rank_class = ?5 and m.rank_remaining = ?6 and m.motor_id > ?7"
            ),
            " union all ",
            risk_arm!(
                $labels,
                $fleet,
                "m.rank_class = ?5 and m.rank_remaining > ?6"
            ),
            " union all ",
            risk_arm!($labels, $fleet, "m.rank_class > ?5"),
            " order by rank_class, remaining, motor_id limit ?8"
        )
    };
}

/// The ranking query without and with a fleet, then the same with the label columns (the
/// order of [`risk_variant`]).
const RISK_KEYS: [&str; 4] = [
    risk_keys!("'{}' as labels, '{}' as fleet_labels", "?2 is null"),
    risk_keys!("'{}' as labels, '{}' as fleet_labels", "m.fleet_id = ?2"),
    risk_keys!(risk_label_columns!(), "?2 is null"),
    risk_keys!(risk_label_columns!(), "m.fleet_id = ?2"),
];

impl SqliteStore {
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
                .bind(if filter.labels.is_empty() {
                    want as i64
                } else {
                    -1
                })
                .fetch(&self.pool);
            matching_keys(rows, filter, want).await?
        };
        if keys.is_empty() {
            return Ok(Vec::new());
        }
        let ids = serde_json::to_string(&keys.iter().map(|k| k.motor_id).collect::<Vec<_>>())
            .map_err(|e| StoreError::Corrupt {
                what: "motor ids",
                reason: e.to_string(),
            })?;
        let rows: Vec<OverviewDbRow> = sqlx::query_as(concat!(
            overview_select!("null"),
            "where m.tenant = ?1 and m.motor_id in (select value from json_each(?2))"
        ))
        .bind(&filter.tenant)
        .bind(ids)
        .fetch_all(&self.pool)
        .await?;
        risk_page(keys, rows)
    }

    pub(crate) async fn overview(
        &self,
        filter: &MotorFilter,
    ) -> Result<Vec<OverviewRow>, StoreError> {
        let rows: Vec<OverviewDbRow> = sqlx::query_as(concat!(
            overview_select!("null"),
            "where m.tenant = ?3 and (?1 is null or m.fleet_id = ?1) and (?2 or m.retired_at is null) \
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
            "where m.tenant = ?1 and m.motor_id = ?2"
        ))
        .bind(tenant)
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(OverviewDbRow::into_row_parsed).transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::RISK_KEYS;
    use crate::store::sqlite::tests::open_in_tempdir;

    /// Every variant of the ranking query is index seeks merged in key order: no scan of the
    /// motors and no sort, so a page costs the same at any fleet size and cursor.
    #[tokio::test]
    async fn the_ranking_query_seeks_and_never_sorts() {
        let (_dir, s) = open_in_tempdir().await;
        for sql in RISK_KEYS {
            let plan: Vec<(i64, i64, i64, String)> =
                sqlx::query_as(sqlx::AssertSqlSafe(format!("explain query plan {sql}")))
                    .bind("t")
                    .bind(None::<String>)
                    .bind(false)
                    .bind(30)
                    .bind(1)
                    .bind(100)
                    .bind(7)
                    .bind(101)
                    .fetch_all(&s.pool)
                    .await
                    .unwrap();
            let steps: Vec<&str> = plan.iter().map(|p| p.3.as_str()).collect();
            assert!(
                steps.iter().any(|d| d.starts_with("MERGE")),
                "{steps:?}\n{sql}"
            );
            assert!(
                steps
                    .iter()
                    .all(|d| !d.contains("TEMP B-TREE") && !d.starts_with("SCAN m")),
                "{steps:?}\n{sql}"
            );
            let seeks = steps
                .iter()
                .filter(|d| {
                    d.starts_with("SEARCH m USING COVERING INDEX motor_")
                        || d.starts_with("SEARCH m USING INDEX motor_")
                })
                .count();
            assert_eq!(seeks, 3, "{steps:?}\n{sql}");
        }
    }
}
