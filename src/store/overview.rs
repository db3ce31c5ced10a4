//! Read models for dashboards and metrics: every motor with its last cycle and latest
//! prognosis in one query, job counts by status, and the active jobs.

use super::{
    Job, JobStatus, Labels, MotorFilter, Store, StoreError, cycle_u32, job_from_row, labels_match,
    parse_json, parse_labels,
};
use crate::core::estimate::CycleData;
use serde_json::Value;
use sqlx::Row;

/// A motor's latest prognosis as the overview reads it.
#[derive(Clone, Debug, PartialEq)]
pub struct OverviewRul {
    /// `job` or `live`.
    pub source: String,
    /// Job that computed it (job results).
    pub job_id: Option<i64>,
    /// Cycle the prognosis was computed at.
    pub current_cycle: u32,
    /// The prognosis document.
    pub result: Value,
    /// When it was written (RFC 3339).
    pub updated_at: String,
    /// Seconds since it was written (by the database clock).
    pub age_seconds: f64,
}

/// One motor of the overview.
#[derive(Clone, Debug, PartialEq)]
pub struct OverviewRow {
    /// Id.
    pub motor_id: i64,
    /// Fleet.
    pub fleet_id: Option<String>,
    /// Name.
    pub name: String,
    /// The motor's own labels.
    pub labels: Labels,
    /// Retired?
    pub retired: bool,
    /// Last cycle uploaded.
    pub last_cycle: Option<u32>,
    /// Cycles stored.
    pub cycles: i64,
    /// Latest prognosis.
    pub rul: Option<OverviewRul>,
}

impl Store {
    /// Every motor matching `filter` (ascending id) with its last cycle, cycle count and
    /// latest prognosis.
    ///
    /// # Errors
    /// Database errors; [`StoreError::Corrupt`] for an undecodable row.
    pub async fn overview(&self, filter: &MotorFilter) -> Result<Vec<OverviewRow>, StoreError> {
        let rows = sqlx::query(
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
        let mut out = Vec::with_capacity(rows.len());
        for r in &rows {
            let labels = parse_labels(&r.try_get::<String, _>("labels")?)?;
            let fleet_labels = parse_labels(&r.try_get::<String, _>("fleet_labels")?)?;
            if !labels_match(&labels, &fleet_labels, &filter.labels) {
                continue;
            }
            let source: Option<String> = r.try_get("source")?;
            let rul = match source {
                Some(source) => Some(OverviewRul {
                    source,
                    job_id: r.try_get("job_id")?,
                    current_cycle: cycle_u32(r.try_get("current_cycle")?)?,
                    result: parse_json("rul.result", &r.try_get::<String, _>("result")?)?,
                    updated_at: r.try_get("updated_at")?,
                    age_seconds: r.try_get::<f64, _>("age_seconds")?.max(0.0),
                }),
                None => None,
            };
            out.push(OverviewRow {
                motor_id: r.try_get("motor_id")?,
                fleet_id: r.try_get("fleet_id")?,
                name: r.try_get("name")?,
                labels,
                retired: r.try_get::<Option<String>, _>("retired_at")?.is_some(),
                last_cycle: r
                    .try_get::<Option<i64>, _>("last_cycle")?
                    .map(cycle_u32)
                    .transpose()?,
                cycles: r.try_get("cycles")?,
                rul,
            });
        }
        Ok(out)
    }

    /// Number of jobs in each status (every status listed, zeros included): of one tenant's
    /// motors, or of the whole database with `None`.
    ///
    /// # Errors
    /// Database errors.
    pub async fn job_counts(
        &self,
        tenant: Option<&str>,
    ) -> Result<Vec<(JobStatus, i64)>, StoreError> {
        let rows = sqlx::query(
            "select j.status, count(*) as n from job j join motor m using (motor_id) \
             where ?1 is null or m.tenant = ?1 group by j.status",
        )
        .bind(tenant)
        .fetch_all(&self.pool)
        .await?;
        let mut counts: Vec<(JobStatus, i64)> = [
            JobStatus::Queued,
            JobStatus::Running,
            JobStatus::Succeeded,
            JobStatus::Failed,
            JobStatus::Cancelled,
        ]
        .into_iter()
        .map(|s| (s, 0))
        .collect();
        for r in &rows {
            let status: String = r.try_get("status")?;
            let n: i64 = r.try_get("n")?;
            if let Some(c) = counts.iter_mut().find(|(s, _)| s.as_str() == status) {
                c.1 = n;
            }
        }
        Ok(counts)
    }

    /// Queued and running jobs, oldest first (at most `limit`).
    ///
    /// # Errors
    /// Database errors.
    pub async fn active_jobs(&self, limit: u32) -> Result<Vec<Job>, StoreError> {
        let rows = sqlx::query(
            "select * from job where status in ('queued', 'running') order by job_id limit ?1",
        )
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(job_from_row).collect()
    }

    /// The samples of one stored cycle (`None`: the motor's last cycle), decoded.
    ///
    /// # Errors
    /// Database errors; [`StoreError::Corrupt`] for an undecodable blob.
    pub async fn cycle_data(
        &self,
        motor_id: i64,
        cycle: Option<u32>,
    ) -> Result<Option<(u32, CycleData)>, StoreError> {
        let row = sqlx::query(
            "select cycle, dt, voltage, current, speed from cycle \
             where motor_id = ?1 and (?2 is null or cycle = ?2) order by cycle desc limit 1",
        )
        .bind(motor_id)
        .bind(cycle.map(i64::from))
        .fetch_optional(&self.pool)
        .await?;
        let Some(r) = row else { return Ok(None) };
        let decode = |col: &'static str| -> Result<Vec<f64>, StoreError> {
            let bytes: Vec<u8> = r.try_get(col)?;
            super::blob::decode_f64s(&bytes).ok_or(StoreError::Corrupt {
                what: col,
                reason: format!("{} bytes is not a whole number of f64", bytes.len()),
            })
        };
        Ok(Some((
            cycle_u32(r.try_get("cycle")?)?,
            CycleData {
                dt: r.try_get("dt")?,
                voltage: decode("voltage")?,
                current: decode("current")?,
                speed: decode("speed")?,
            },
        )))
    }

    /// Succeeded prognosis jobs of a motor with their prognosis cycle, result and finish
    /// time, oldest first (the job part of the RUL history).
    ///
    /// # Errors
    /// Database errors.
    pub async fn succeeded_jobs(&self, motor_id: i64, limit: u32) -> Result<Vec<Job>, StoreError> {
        let rows = sqlx::query(
            "select * from job where motor_id = ?1 and status = 'succeeded' order by job_id limit ?2",
        )
        .bind(motor_id)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(job_from_row).collect()
    }
}
