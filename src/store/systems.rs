//! Systems of motors, vehicles, their hover flights, per-rotor estimates and vehicle prognosis
//! jobs (`migrations/0080_systems_vehicles.sql`). Returns domain types: the criterion, the
//! vehicle document and the flight estimates are parsed here, once.

use super::blob::{decode_f64s, encode_f64s};
use super::{Store, StoreError, cycle_u32};
use crate::core::system::SystemCriterion;
use crate::core::vehicle::{FlightEstimate, HoverFlight, VehicleSpec};
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

/// A stored system.
#[derive(Clone, Debug, PartialEq)]
pub struct SystemRow {
    /// Id.
    pub system_id: i64,
    /// Tenant.
    pub tenant: String,
    /// Name.
    pub name: String,
    /// Failure criterion.
    pub criterion: SystemCriterion,
    /// Member motors, in the given order.
    pub members: Vec<i64>,
    /// Creation time.
    pub created_at: String,
}

/// A stored vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleRow {
    /// Id.
    pub vehicle_id: i64,
    /// Tenant.
    pub tenant: String,
    /// The validated vehicle document.
    pub spec: VehicleSpec,
    /// Creation time.
    pub created_at: String,
}

/// Status of a vehicle prognosis job.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VehicleJobStatus {
    /// Waiting.
    Queued,
    /// Running.
    Running,
    /// Finished with a result.
    Succeeded,
    /// Finished with an error.
    Failed,
}

impl VehicleJobStatus {
    /// Stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Succeeded => "succeeded",
            Self::Failed => "failed",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        [Self::Queued, Self::Running, Self::Succeeded, Self::Failed]
            .into_iter()
            .find(|x| x.as_str() == s)
    }
}

/// A vehicle prognosis job row (`params` and `result` are the app's documents as JSON text).
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleJobRow {
    /// Id.
    pub vehicle_job_id: i64,
    /// Vehicle.
    pub vehicle_id: i64,
    /// Status.
    pub status: VehicleJobStatus,
    /// Options with the seed fixed (JSON).
    pub params: String,
    /// Result document (JSON), succeeded jobs.
    pub result: Option<String>,
    /// Failure reason.
    pub error: Option<String>,
    /// Claims.
    pub attempts: i64,
    /// Creation time.
    pub created_at: String,
    /// Finish time.
    pub finished_at: Option<String>,
}

fn corrupt(what: &'static str, e: impl std::fmt::Display) -> StoreError {
    StoreError::Corrupt {
        what,
        reason: e.to_string(),
    }
}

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

/// The raw log of a flight as one channel-major blob (12 channels).
fn log_blob(f: &HoverFlight) -> Vec<u8> {
    let mut v = Vec::with_capacity(12 * f.altitude.len());
    for ch in [
        &f.altitude,
        &f.roll,
        &f.pitch,
        &f.yaw,
        &f.altitude_rate,
        &f.roll_rate,
        &f.pitch_rate,
        &f.yaw_rate,
    ] {
        v.extend_from_slice(ch);
    }
    for j in 0..4 {
        v.extend(f.voltage.iter().map(|u| u[j]));
    }
    encode_f64s(&v)
}

/// The flight back from its stored blob.
fn flight_of(flight: u32, dt: f64, n: usize, blob: &[u8]) -> Result<HoverFlight, StoreError> {
    let v = decode_f64s(blob).ok_or_else(|| corrupt("vehicle_flight.log", "length"))?;
    if v.len() != 12 * n {
        return Err(corrupt(
            "vehicle_flight.log",
            format!("{} values for {n} samples", v.len()),
        ));
    }
    let ch = |k: usize| v[k * n..(k + 1) * n].to_vec();
    Ok(HoverFlight {
        flight,
        dt,
        altitude: ch(0),
        roll: ch(1),
        pitch: ch(2),
        yaw: ch(3),
        altitude_rate: ch(4),
        roll_rate: ch(5),
        pitch_rate: ch(6),
        yaw_rate: ch(7),
        voltage: (0..n)
            .map(|i| std::array::from_fn(|j| v[(8 + j) * n + i]))
            .collect(),
    })
}

impl Store {
    // ------------------------------------------------------------ systems

    /// Inserts a system with its members (one transaction).
    ///
    /// # Errors
    /// Database errors (an unknown motor is a foreign-key error: check members first).
    pub async fn insert_system(
        &self,
        tenant: &str,
        name: &str,
        criterion: &SystemCriterion,
        members: &[i64],
    ) -> Result<SystemRow, StoreError> {
        let text = serde_json::to_string(criterion).map_err(|e| corrupt("system.criterion", e))?;
        let mut tx = self.writer.begin().await?;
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
    pub async fn get_system(&self, system_id: i64) -> Result<Option<SystemRow>, StoreError> {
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
    pub async fn list_systems(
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
    pub async fn insert_vehicle(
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
        .fetch_one(&self.writer)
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
    pub async fn get_vehicle(&self, vehicle_id: i64) -> Result<Option<VehicleRow>, StoreError> {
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
    pub async fn list_vehicles(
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
    pub async fn store_flights(
        &self,
        vehicle_id: i64,
        flights: &[(HoverFlight, FlightEstimate)],
    ) -> Result<Vec<Option<FlightEstimate>>, StoreError> {
        let mut tx = self.writer.begin().await?;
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
    pub async fn list_flight_estimates(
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
    pub async fn rotor_estimates(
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
    pub async fn last_flight(&self, vehicle_id: i64) -> Result<Option<u32>, StoreError> {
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
    pub async fn get_flight(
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
    pub async fn create_vehicle_job(
        &self,
        vehicle_id: i64,
        params: &str,
    ) -> Result<VehicleJobRow, StoreError> {
        let r =
            sqlx::query("insert into vehicle_job (vehicle_id, params) values (?1, ?2) returning *")
                .bind(vehicle_id)
                .bind(params)
                .fetch_one(&self.writer)
                .await?;
        job_from_row(&r)
    }

    /// A vehicle job by id.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_vehicle_job(&self, id: i64) -> Result<Option<VehicleJobRow>, StoreError> {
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
    pub async fn claim_vehicle_job(&self, id: i64) -> Result<Option<VehicleJobRow>, StoreError> {
        sqlx::query(
            "update vehicle_job set status = 'running', attempts = attempts + 1 \
             where vehicle_job_id = ?1 and status = 'queued' returning *",
        )
        .bind(id)
        .fetch_optional(&self.writer)
        .await?
        .map(|r| job_from_row(&r))
        .transpose()
    }

    /// Finishes a running vehicle job with a result or an error.
    ///
    /// # Errors
    /// Database errors.
    pub async fn finish_vehicle_job(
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
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    /// Puts vehicle jobs left `running` by a stopped process back to `queued` and returns the
    /// ids of every queued job, oldest first.
    ///
    /// # Errors
    /// Database errors.
    pub async fn recover_vehicle_jobs(&self) -> Result<Vec<i64>, StoreError> {
        sqlx::query("update vehicle_job set status = 'queued' where status = 'running'")
            .execute(&self.writer)
            .await?;
        Ok(sqlx::query_scalar(
            "select vehicle_job_id from vehicle_job where status = 'queued' order by vehicle_job_id",
        )
        .fetch_all(&self.writer)
        .await?)
    }

    /// The latest succeeded job of a vehicle.
    ///
    /// # Errors
    /// Database errors.
    pub async fn latest_vehicle_result(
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

impl Store {
    /// A stored motor cycle's samples (decoded) and its estimate document.
    ///
    /// # Errors
    /// Database errors, a corrupt blob.
    pub async fn cycle_with_estimate(
        &self,
        motor_id: i64,
        cycle: u32,
    ) -> Result<Option<(crate::core::estimate::CycleData, serde_json::Value)>, StoreError> {
        let mut m = self.existing_cycles(motor_id, &[cycle]).await?;
        let Some((s, estimate)) = m.remove(&cycle) else {
            return Ok(None);
        };
        let ch = |b: &[u8]| decode_f64s(b).ok_or_else(|| corrupt("cycle samples", "length"));
        Ok(Some((
            crate::core::estimate::CycleData {
                dt: s.dt,
                voltage: ch(&s.voltage)?,
                current: ch(&s.current)?,
                speed: ch(&s.speed)?,
            },
            estimate,
        )))
    }
}
