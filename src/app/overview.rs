//! The fleet overview a dashboard shows: every motor (with or without a prognosis), its
//! status and how much life it has left, riskiest first; and the active jobs.

use super::jobs::Job;
use super::{App, AppError, Principal, records};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{CycleInterval, PrognosisReport};
use crate::store::overview::OverviewRow;
use crate::store::{Labels, MotorFilter};
use serde::Serialize;
use std::sync::Arc;

/// Cycles of remaining life (the lower bound of the system RUL, less the cycles uploaded since
/// the prognosis) at or below which a motor is `due` for maintenance.
pub const DUE_WITHIN_CYCLES: u32 = 100;

/// A motor's state on the dashboard.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorStatus {
    /// S is below the failure threshold, or the median EOL has been reached.
    Failed,
    /// The lower bound of the remaining life is within [`DUE_WITHIN_CYCLES`].
    Due,
    /// A prognosis exists and the motor is not due.
    Healthy,
    /// No prognosis yet (no job finished and no live filter result).
    NoPrognosis,
}

impl MotorStatus {
    /// The API name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Failed => "failed",
            Self::Due => "due",
            Self::Healthy => "healthy",
            Self::NoPrognosis => "no_prognosis",
        }
    }
}

/// The latest prognosis of a motor, typed.
#[derive(Clone, Debug, PartialEq)]
pub struct LatestPrognosis {
    /// `job` or `live`.
    pub source: String,
    /// Job that computed it.
    pub job_id: Option<i64>,
    /// Cycle it was computed at.
    pub computed_at_cycle: u32,
    /// Cycles uploaded since.
    pub age_cycles: u32,
    /// Seconds since it was written.
    pub age_seconds: f64,
    /// When it was written (RFC 3339).
    pub updated_at: String,
    /// The prognosis document.
    pub report: Arc<PrognosisReport>,
}

impl LatestPrognosis {
    /// System RUL lower bound less the age: the cycles left at the pessimistic end
    /// (`None`: beyond the search horizon).
    pub fn remaining_lower(&self) -> Option<u32> {
        self.report
            .system
            .rul
            .lower
            .map(|l| l.saturating_sub(self.age_cycles))
    }

    /// Health index per component, in the report's order.
    pub fn health_index(&self) -> Vec<(HealthParameter, Option<f64>)> {
        self.report
            .components
            .iter()
            .map(|c| (c.parameter, c.health_index))
            .collect()
    }

    /// System RUL at the prognosis cycle.
    pub fn system_rul(&self) -> CycleInterval {
        self.report.system.rul
    }
}

/// One motor of the overview.
#[derive(Clone, Debug, PartialEq)]
pub struct MotorOverview {
    /// Id.
    pub motor_id: i64,
    /// Name.
    pub name: String,
    /// Fleet.
    pub fleet: Option<String>,
    /// The motor's labels.
    pub labels: Labels,
    /// Last uploaded cycle.
    pub last_cycle: Option<u32>,
    /// Cycles stored.
    pub cycles: i64,
    /// Status.
    pub status: MotorStatus,
    /// Latest prognosis.
    pub prognosis: Option<LatestPrognosis>,
}

impl MotorOverview {
    fn of(row: OverviewRow) -> Result<Self, AppError> {
        let prognosis = match row.rul {
            Some(r) => {
                let report: PrognosisReport =
                    records::report(&format!("prognosis of motor {}", row.motor_id), r.result)?;
                Some(LatestPrognosis {
                    age_cycles: row
                        .last_cycle
                        .map_or(0, |l| l.saturating_sub(r.current_cycle)),
                    source: r.source,
                    job_id: r.job_id,
                    computed_at_cycle: r.current_cycle,
                    age_seconds: r.age_seconds,
                    updated_at: r.updated_at,
                    report: Arc::new(report),
                })
            }
            None => None,
        };
        let status = match &prognosis {
            None => MotorStatus::NoPrognosis,
            Some(p) => {
                let s = &p.report.system;
                let now = row.last_cycle.unwrap_or(p.computed_at_cycle);
                if s.current < s.threshold || s.eol.median.is_some_and(|e| e <= now) {
                    MotorStatus::Failed
                } else if p.remaining_lower().is_some_and(|r| r <= DUE_WITHIN_CYCLES) {
                    MotorStatus::Due
                } else {
                    MotorStatus::Healthy
                }
            }
        };
        Ok(Self {
            motor_id: row.motor_id,
            name: row.name,
            fleet: row.fleet_id,
            labels: row.labels,
            last_cycle: row.last_cycle,
            cycles: row.cycles,
            status,
            prognosis,
        })
    }

    /// The risk order key: status (failed, due, healthy, no prognosis), then the remaining
    /// life's lower bound (beyond the horizon last), then the id.
    pub fn risk_key(&self) -> (MotorStatus, u64, i64) {
        let remaining = self
            .prognosis
            .as_ref()
            .and_then(LatestPrognosis::remaining_lower)
            .map_or(u64::MAX, u64::from);
        (self.status, remaining, self.motor_id)
    }
}

impl App {
    /// Every motor matching `filter`, with or without a prognosis, riskiest first
    /// ([`MotorOverview::risk_key`]).
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown fleet; database errors.
    pub async fn fleet_overview(
        &self,
        caller: &Principal,
        filter: &MotorFilter,
    ) -> Result<Vec<MotorOverview>, AppError> {
        if let Some(f) = &filter.fleet_id {
            self.get_fleet(caller, f).await?;
        }
        let filter = MotorFilter {
            tenant: caller.tenant.clone(),
            ..filter.clone()
        };
        let mut out = Vec::new();
        for row in self.store().overview(&filter).await? {
            let id = row.motor_id;
            match MotorOverview::of(row) {
                Ok(m) => out.push(m),
                // One unreadable row must not take the whole dashboard down.
                Err(e) => {
                    tracing::error!(motor_id = id, error = %e, "skipping motor in the overview")
                }
            }
        }
        out.sort_by_key(MotorOverview::risk_key);
        Ok(out)
    }

    /// The overview of one motor.
    ///
    /// # Errors
    /// [`AppError::NotFound`].
    pub async fn motor_overview(
        &self,
        caller: &Principal,
        motor_id: i64,
    ) -> Result<MotorOverview, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        let filter = MotorFilter {
            tenant: entry.tenant.clone(),
            fleet_id: entry.fleet.clone(),
            include_retired: true,
            ..MotorFilter::default()
        };
        let row = self
            .store()
            .overview(&filter)
            .await?
            .into_iter()
            .find(|r| r.motor_id == motor_id)
            .ok_or_else(|| AppError::not_found("motor", motor_id))?;
        MotorOverview::of(row)
    }

    /// Queued and running jobs, oldest first.
    ///
    /// # Errors
    /// Database errors.
    pub async fn active_jobs(&self, caller: &Principal) -> Result<Vec<Job>, AppError> {
        let mut out = Vec::new();
        for job in self.store().active_jobs(200).await? {
            if self.motor_of(caller, job.motor_id).await.is_ok() {
                out.push(records::job(job)?);
            }
        }
        Ok(out)
    }
}
