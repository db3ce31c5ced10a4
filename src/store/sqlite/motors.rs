//! Fleets and motors (SQLite).

use super::SqliteStore;
use crate::store::rows::{FleetRow, MotorRow, convert};
use crate::store::{
    Fleet, Labels, Motor, MotorFilter, NewMotor, StoreError, json_text, labels_text,
    matching_motors,
};
use sqlx::Connection as _;
use std::collections::BTreeMap;

macro_rules! fleet_select {
    () => {
        "select fleet_id, labels, created_at, \
     (select count(*) from motor m where m.tenant = f.tenant and m.fleet_id = f.fleet_id) as motors \
     from fleet f"
    };
}

impl SqliteStore {
    pub(crate) async fn put_fleet(
        &self,
        tenant: &str,
        fleet_id: &str,
        labels: &Labels,
    ) -> Result<Fleet, StoreError> {
        sqlx::query("insert into fleet (tenant, fleet_id, labels) values (?1, ?2, ?3) on conflict (tenant, fleet_id) do update set labels = excluded.labels")
            .bind(tenant)
            .bind(fleet_id)
            .bind(labels_text(labels))
            .execute(&mut *self.writer.conn().await?)
            .await?;
        // Read back on the writer: a reader's snapshot could predate the write.
        let row: FleetRow = sqlx::query_as(concat!(
            fleet_select!(),
            " where tenant = ?1 and fleet_id = ?2"
        ))
        .bind(tenant)
        .bind(fleet_id)
        .fetch_one(&mut *self.writer.conn().await?)
        .await?;
        row.try_into()
    }

    pub(crate) async fn get_fleet(
        &self,
        tenant: &str,
        fleet_id: &str,
    ) -> Result<Option<Fleet>, StoreError> {
        let row: Option<FleetRow> = sqlx::query_as(concat!(
            fleet_select!(),
            " where tenant = ?1 and fleet_id = ?2"
        ))
        .bind(tenant)
        .bind(fleet_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(Fleet::try_from).transpose()
    }

    pub(crate) async fn list_fleets(&self, tenant: &str) -> Result<Vec<Fleet>, StoreError> {
        let rows: Vec<FleetRow> = sqlx::query_as(concat!(
            fleet_select!(),
            " where tenant = ?1 order by fleet_id"
        ))
        .bind(tenant)
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }

    pub(crate) async fn insert_motor(&self, m: &NewMotor) -> Result<Motor, StoreError> {
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        if let Some(f) = &m.fleet_id {
            if m.create_fleet {
                sqlx::query(
                    "insert into fleet (tenant, fleet_id) values (?1, ?2) on conflict (tenant, fleet_id) do nothing",
                )
                .bind(&m.tenant)
                .bind(f)
                .execute(&mut *tx)
                .await?;
            } else {
                // Fleets are never deleted, so a fleet seen here is still there at the commit.
                let found: Option<i32> =
                    sqlx::query_scalar("select 1 from fleet where tenant = ?1 and fleet_id = ?2")
                        .bind(&m.tenant)
                        .bind(f)
                        .fetch_optional(&mut *tx)
                        .await?;
                if found.is_none() {
                    return Err(StoreError::MissingFleet(f.clone()));
                }
            }
        }
        let row: MotorRow = sqlx::query_as(concat!("insert into motor (tenant, fleet_id, name, spec, labels, auto_prognosis) values (?1, ?2, ?3, ?4, ?5, ?6) \
             returning ", motor_columns!()))
        .bind(&m.tenant)
        .bind(&m.fleet_id)
        .bind(&m.name)
        .bind(json_text(&m.spec))
        .bind(labels_text(&m.labels))
        .bind(m.auto_prognosis.as_ref().map(json_text))
        .fetch_one(&mut *tx)
        .await?;
        let motor = Motor::try_from(row)?;
        tx.commit().await?;
        Ok(motor)
    }

    pub(crate) async fn get_motor(&self, motor_id: i64) -> Result<Option<Motor>, StoreError> {
        let row: Option<MotorRow> = sqlx::query_as(concat!(
            "select ",
            motor_columns!(),
            " from motor where motor_id = ?1"
        ))
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(Motor::try_from).transpose()
    }

    pub(crate) async fn list_motors(
        &self,
        filter: &MotorFilter,
        after: i64,
        limit: u32,
    ) -> Result<Vec<Motor>, StoreError> {
        // Label filtering happens in Rust, so page by scanning until `limit` matches.
        let mut out = Vec::new();
        let mut cursor = after;
        let fleets: BTreeMap<String, Labels> = self
            .list_fleets(&filter.tenant)
            .await?
            .into_iter()
            .map(|f| (f.fleet_id, f.labels))
            .collect();
        loop {
            let rows: Vec<MotorRow> = sqlx::query_as(concat!("select ", motor_columns!(), " from motor \
                 where tenant = ?4 and motor_id > ?1 and (?2 is null or fleet_id = ?2) and (?3 or retired_at is null) \
                 order by motor_id limit 200"))
            .bind(cursor)
            .bind(&filter.fleet_id)
            .bind(filter.include_retired)
            .bind(&filter.tenant)
            .fetch_all(&self.pool)
            .await?;
            let page: Vec<Motor> = convert(rows)?;
            let Some(last) = page.last() else {
                return Ok(out);
            };
            cursor = last.motor_id;
            matching_motors(page, &fleets, &filter.labels, &mut out, limit as usize);
            if out.len() >= limit as usize {
                return Ok(out);
            }
        }
    }

    pub(crate) async fn retire_motor(&self, motor_id: i64) -> Result<bool, StoreError> {
        let r = sqlx::query(concat!(
            "update motor set retired_at = ",
            now!(),
            " where motor_id = ?1 and retired_at is null"
        ))
        .bind(motor_id)
        .execute(&mut *self.writer.conn().await?)
        .await?;
        Ok(r.rows_affected() == 1)
    }
}
