//! Systems, vehicles, flights and vehicle jobs (SQLite). The single writer connection
//! serialises writes; a flight batch is one transaction.

use super::SqliteStore;
use crate::core::system::SystemCriterion;
use crate::core::vehicle::{FlightEstimate, HoverFlight, VehicleSpec};
use crate::store::systems::{
    SystemRow, VehicleJobRow, VehicleJobStatus, VehicleRow, corrupt, flight_of, log_blob,
};
use crate::store::{StoreError, cycle_u32};
use sqlx::Connection as _;
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

fn vehicle_from_row(r: &SqliteRow) -> Result<VehicleRow, StoreError> {
    let spec: VehicleSpec = serde_json::from_str(&r.try_get::<String, _>("spec")?)
        .map_err(|e| corrupt("vehicle.spec", e))?;
    Ok(VehicleRow {
        vehicle_id: r.try_get("vehicle_id")?,
        tenant: r.try_get("tenant")?,
        spec,
        created_at: r.try_get("created_at")?,
    })
}

fn job_from_row(r: &SqliteRow) -> Result<VehicleJobRow, StoreError> {
    let status: String = r.try_get("status")?;
    Ok(VehicleJobRow {
        vehicle_job_id: r.try_get("vehicle_job_id")?,
        vehicle_id: r.try_get("vehicle_id")?,
        status: VehicleJobStatus::parse(&status).ok_or(StoreError::Corrupt {
            what: "vehicle_job.status",
            reason: status,
        })?,
        params: r.try_get("params")?,
        result: r.try_get("result")?,
        error: r.try_get("error")?,
        attempts: r.try_get("attempts")?,
        created_at: r.try_get("created_at")?,
        finished_at: r.try_get("finished_at")?,
    })
}

impl SqliteStore {
    // ------------------------------------------------------------ systems

    /// Inserts a system with its members (one transaction).
    ///
    /// # Errors
    /// Database errors (an unknown motor is a foreign-key error: check members first).
    pub(crate) async fn insert_system(
        &self,
        tenant: &str,
        name: &str,
        criterion: &SystemCriterion,
        members: &[i64],
    ) -> Result<SystemRow, StoreError> {
        let text = serde_json::to_string(criterion).map_err(|e| corrupt("system.criterion", e))?;
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        let (id, created_at): (i64, String) = sqlx::query_as(
            "insert into system (tenant, name, criterion) values (?1, ?2, ?3) \
             returning system_id, created_at",
        )
        .bind(tenant)
        .bind(name)
        .bind(&text)
        .fetch_one(&mut *tx)
        .await?;
        for (k, m) in members.iter().enumerate() {
            sqlx::query(
                "insert into system_member (system_id, position, motor_id) values (?1, ?2, ?3)",
            )
            .bind(id)
            .bind(k as i64)
            .bind(m)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(SystemRow {
            system_id: id,
            tenant: tenant.to_owned(),
            name: name.to_owned(),
            criterion: criterion.clone(),
            members: members.to_vec(),
            created_at,
        })
    }

    async fn system_members(&self, system_id: i64) -> Result<Vec<i64>, StoreError> {
        Ok(sqlx::query_scalar(
            "select motor_id from system_member where system_id = ?1 order by position",
        )
        .bind(system_id)
        .fetch_all(&self.pool)
        .await?)
    }

    fn system_of_row(r: &SqliteRow, members: Vec<i64>) -> Result<SystemRow, StoreError> {
        let criterion: SystemCriterion =
            serde_json::from_str(&r.try_get::<String, _>("criterion")?)
                .map_err(|e| corrupt("system.criterion", e))?;
        Ok(SystemRow {
            system_id: r.try_get("system_id")?,
            tenant: r.try_get("tenant")?,
            name: r.try_get("name")?,
            criterion,
            members,
            created_at: r.try_get("created_at")?,
        })
    }

    /// A system by id.
    ///
    /// # Errors
    /// Database errors, a corrupt criterion.
    pub(crate) async fn get_system(&self, system_id: i64) -> Result<Option<SystemRow>, StoreError> {
        let row = sqlx::query(
            "select system_id, tenant, name, criterion, created_at from system where system_id = ?1",
        )
        .bind(system_id)
        .fetch_optional(&self.pool)
        .await?;
        match row {
            None => Ok(None),
            Some(r) => {
                let members = self.system_members(system_id).await?;
                Ok(Some(Self::system_of_row(&r, members)?))
            }
        }
    }

    /// A tenant's systems by id, after `after`, at most `limit`.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn list_systems(
        &self,
        tenant: &str,
        after: i64,
        limit: u32,
    ) -> Result<Vec<SystemRow>, StoreError> {
        let rows = sqlx::query(
            "select system_id, tenant, name, criterion, created_at from system \
             where tenant = ?1 and system_id > ?2 order by system_id limit ?3",
        )
        .bind(tenant)
        .bind(after)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::with_capacity(rows.len());
        for r in rows {
            let id: i64 = r.try_get("system_id")?;
            let members = self.system_members(id).await?;
            out.push(Self::system_of_row(&r, members)?);
        }
        Ok(out)
    }

    // ------------------------------------------------------------ vehicles

    /// Inserts a vehicle.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn insert_vehicle(
        &self,
        tenant: &str,
        spec: &VehicleSpec,
    ) -> Result<VehicleRow, StoreError> {
        let text = serde_json::to_string(spec).map_err(|e| corrupt("vehicle.spec", e))?;
        let (id, created_at): (i64, String) = sqlx::query_as(
            "insert into vehicle (tenant, name, spec) values (?1, ?2, ?3) \
             returning vehicle_id, created_at",
        )
        .bind(tenant)
        .bind(&spec.name)
        .bind(&text)
        .fetch_one(&mut *self.writer.conn().await?)
        .await?;
        Ok(VehicleRow {
            vehicle_id: id,
            tenant: tenant.to_owned(),
            spec: spec.clone(),
            created_at,
        })
    }

    /// A vehicle by id.
    ///
    /// # Errors
    /// Database errors, a corrupt document.
    pub(crate) async fn get_vehicle(
        &self,
        vehicle_id: i64,
    ) -> Result<Option<VehicleRow>, StoreError> {
        sqlx::query(
            "select vehicle_id, tenant, spec, created_at from vehicle where vehicle_id = ?1",
        )
        .bind(vehicle_id)
        .fetch_optional(&self.pool)
        .await?
        .map(|r| vehicle_from_row(&r))
        .transpose()
    }

    /// A tenant's vehicles.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn list_vehicles(
        &self,
        tenant: &str,
        after: i64,
        limit: u32,
    ) -> Result<Vec<VehicleRow>, StoreError> {
        sqlx::query(
            "select vehicle_id, tenant, spec, created_at from vehicle \
             where tenant = ?1 and vehicle_id > ?2 order by vehicle_id limit ?3",
        )
        .bind(tenant)
        .bind(after)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(vehicle_from_row)
        .collect()
    }

    /// Stores flights with their estimates in one transaction, all or nothing. A flight stored
    /// with a byte-identical log is left alone and its stored estimate returned (`Some`).
    ///
    /// # Errors
    /// [`StoreError::CycleConflict`] if a flight is stored with a different log.
    pub(crate) async fn store_flights(
        &self,
        vehicle_id: i64,
        flights: &[(HoverFlight, FlightEstimate)],
    ) -> Result<Vec<Option<FlightEstimate>>, StoreError> {
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        let mut out = Vec::with_capacity(flights.len());
        for (index, (f, e)) in flights.iter().enumerate() {
            let blob = log_blob(f);
            let estimate = serde_json::to_string(e).map_err(|e| corrupt("flight estimate", e))?;
            let inserted = sqlx::query(
                "insert into vehicle_flight (vehicle_id, flight, dt, samples, log, estimate) \
                 values (?1, ?2, ?3, ?4, ?5, ?6) on conflict do nothing",
            )
            .bind(vehicle_id)
            .bind(i64::from(f.flight))
            .bind(f.dt)
            .bind(f.altitude.len() as i64)
            .bind(&blob)
            .bind(&estimate)
            .execute(&mut *tx)
            .await?
            .rows_affected();
            if inserted == 1 {
                for j in 0..4 {
                    sqlx::query(
                        "insert into rotor_estimate (vehicle_id, flight, rotor, friction_mean, \
                         friction_std, max_thrust) values (?1, ?2, ?3, ?4, ?5, ?6)",
                    )
                    .bind(vehicle_id)
                    .bind(i64::from(f.flight))
                    .bind(j as i64 + 1)
                    .bind(e.friction[j].mean)
                    .bind(e.friction[j].std)
                    .bind(e.max_thrust[j])
                    .execute(&mut *tx)
                    .await?;
                }
                out.push(None);
                continue;
            }
            let (dt, stored_blob, stored_estimate): (f64, Vec<u8>, String) = sqlx::query_as(
                "select dt, log, estimate from vehicle_flight where vehicle_id = ?1 and flight = ?2",
            )
            .bind(vehicle_id)
            .bind(i64::from(f.flight))
            .fetch_one(&mut *tx)
            .await?;
            if dt.to_bits() != f.dt.to_bits() || stored_blob != blob {
                return Err(StoreError::CycleConflict {
                    index,
                    cycle: f.flight,
                });
            }
            out.push(Some(
                serde_json::from_str(&stored_estimate)
                    .map_err(|e| corrupt("vehicle_flight.estimate", e))?,
            ));
        }
        tx.commit().await?;
        Ok(out)
    }

    /// A vehicle's flight estimates in flight order, from `after` (exclusive; `None` from the
    /// start), at most `limit`.
    ///
    /// # Errors
    /// Database errors, a corrupt estimate.
    pub(crate) async fn list_flight_estimates(
        &self,
        vehicle_id: i64,
        after: Option<u32>,
        limit: u32,
    ) -> Result<Vec<FlightEstimate>, StoreError> {
        let rows: Vec<String> = sqlx::query_scalar(
            "select estimate from vehicle_flight where vehicle_id = ?1 and flight > ?2 \
             order by flight limit ?3",
        )
        .bind(vehicle_id)
        .bind(after.map_or(-1, i64::from))
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|t| serde_json::from_str(t).map_err(|e| corrupt("vehicle_flight.estimate", e)))
            .collect()
    }

    /// One rotor's per-flight estimates: (flight, friction mean, friction std, max thrust).
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn rotor_estimates(
        &self,
        vehicle_id: i64,
        rotor: u8,
    ) -> Result<Vec<(u32, f64, f64, f64)>, StoreError> {
        let rows = sqlx::query(
            "select flight, friction_mean, friction_std, max_thrust from rotor_estimate \
             where vehicle_id = ?1 and rotor = ?2 order by flight",
        )
        .bind(vehicle_id)
        .bind(i64::from(rotor))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok((
                    cycle_u32(r.try_get("flight")?)?,
                    r.try_get("friction_mean")?,
                    r.try_get("friction_std")?,
                    r.try_get("max_thrust")?,
                ))
            })
            .collect()
    }

    /// The last stored flight of a vehicle.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn last_flight(&self, vehicle_id: i64) -> Result<Option<u32>, StoreError> {
        let v: Option<i64> =
            sqlx::query_scalar("select max(flight) from vehicle_flight where vehicle_id = ?1")
                .bind(vehicle_id)
                .fetch_one(&self.pool)
                .await?;
        v.map(cycle_u32).transpose()
    }

    /// A stored flight's raw log.
    ///
    /// # Errors
    /// Database errors, a corrupt blob.
    pub(crate) async fn get_flight(
        &self,
        vehicle_id: i64,
        flight: u32,
    ) -> Result<Option<HoverFlight>, StoreError> {
        let row: Option<(f64, i64, Vec<u8>)> = sqlx::query_as(
            "select dt, samples, log from vehicle_flight where vehicle_id = ?1 and flight = ?2",
        )
        .bind(vehicle_id)
        .bind(i64::from(flight))
        .fetch_optional(&self.pool)
        .await?;
        row.map(|(dt, n, blob)| flight_of(flight, dt, n as usize, &blob))
            .transpose()
    }

    // ------------------------------------------------------------ vehicle jobs

    /// Queues a vehicle prognosis job.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn create_vehicle_job(
        &self,
        vehicle_id: i64,
        params: &str,
    ) -> Result<VehicleJobRow, StoreError> {
        let r =
            sqlx::query("insert into vehicle_job (vehicle_id, params) values (?1, ?2) returning *")
                .bind(vehicle_id)
                .bind(params)
                .fetch_one(&mut *self.writer.conn().await?)
                .await?;
        job_from_row(&r)
    }

    /// A vehicle job by id.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn get_vehicle_job(
        &self,
        id: i64,
    ) -> Result<Option<VehicleJobRow>, StoreError> {
        sqlx::query("select * from vehicle_job where vehicle_job_id = ?1")
            .bind(id)
            .fetch_optional(&self.pool)
            .await?
            .map(|r| job_from_row(&r))
            .transpose()
    }

    /// Claims a queued vehicle job (`queued` → `running`, attempts + 1); `None` if it is not
    /// queued (another claim won).
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn claim_vehicle_job(
        &self,
        id: i64,
    ) -> Result<Option<VehicleJobRow>, StoreError> {
        sqlx::query(
            "update vehicle_job set status = 'running', attempts = attempts + 1 \
             where vehicle_job_id = ?1 and status = 'queued' returning *",
        )
        .bind(id)
        .fetch_optional(&mut *self.writer.conn().await?)
        .await?
        .map(|r| job_from_row(&r))
        .transpose()
    }

    /// Finishes a running vehicle job with a result or an error.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn finish_vehicle_job(
        &self,
        id: i64,
        result: Result<&str, &str>,
    ) -> Result<(), StoreError> {
        let (status, result, error) = match result {
            Ok(r) => ("succeeded", Some(r), None),
            Err(e) => ("failed", None, Some(e)),
        };
        sqlx::query(
            "update vehicle_job set status = ?2, result = ?3, error = ?4, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             where vehicle_job_id = ?1 and status = 'running'",
        )
        .bind(id)
        .bind(status)
        .bind(result)
        .bind(error)
        .execute(&mut *self.writer.conn().await?)
        .await?;
        Ok(())
    }

    /// Puts vehicle jobs left `running` by a stopped process back to `queued` and returns the
    /// ids of every queued job, oldest first.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn recover_vehicle_jobs(&self) -> Result<Vec<i64>, StoreError> {
        sqlx::query("update vehicle_job set status = 'queued' where status = 'running'")
            .execute(&mut *self.writer.conn().await?)
            .await?;
        Ok(sqlx::query_scalar(
            "select vehicle_job_id from vehicle_job where status = 'queued' order by vehicle_job_id",
        )
        .fetch_all(&mut *self.writer.conn().await?)
        .await?)
    }

    /// The latest succeeded job of a vehicle.
    ///
    /// # Errors
    /// Database errors.
    pub(crate) async fn latest_vehicle_result(
        &self,
        vehicle_id: i64,
    ) -> Result<Option<VehicleJobRow>, StoreError> {
        sqlx::query(
            "select * from vehicle_job where vehicle_id = ?1 and status = 'succeeded' \
             order by vehicle_job_id desc limit 1",
        )
        .bind(vehicle_id)
        .fetch_optional(&self.pool)
        .await?
        .map(|r| job_from_row(&r))
        .transpose()
    }
}
