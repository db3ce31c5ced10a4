//! The fleet overview a dashboard shows: every motor (with or without a prognosis), its
//! status and how much life it has left, riskiest first; and the active jobs.

use super::jobs::Job;
use super::{App, AppError, Principal, records};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{CycleInterval, PrognosisReport};
use crate::store::overview::OverviewRow;
use crate::store::{Labels, MotorFilter, REMAINING_NONE, RiskKey, RiskQuery};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Cycles of remaining life (the lower bound of the system RUL, less the cycles uploaded since
/// the prognosis) at or below which a motor is `due` for maintenance.
pub const DUE_WITHIN_CYCLES: u32 = 100;

/// A motor's state on the dashboard.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MotorStatus {
    /// S is below the failure threshold, or the median EOL has been reached.
    Failed = 0,
    /// The lower bound of the remaining life is within [`DUE_WITHIN_CYCLES`].
    Due = 1,
    /// A prognosis exists and the motor is not due.
    Healthy = 2,
    /// No prognosis yet (no job finished and no live filter result).
    NoPrognosis = 3,
}

impl MotorStatus {
    /// Its rank in the risk order (the store's ranking query uses the same numbers).
    pub fn rank(self) -> u8 {
        self as u8
    }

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

/// What the fleet views read of a prognosis: a projection of [`PrognosisReport`] with the same
/// field names and nesting, so that it is written beside the report at every RUL write
/// (`rul_summary`) and a full stored report decodes into it too (a prognosis written before
/// the summary table existed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PrognosisSummary {
    /// Cycle the prognosis was computed at.
    pub current_cycle: u32,
    /// Interval level of its bounds.
    pub interval: f64,
    /// The system part.
    pub system: SystemSummary,
    /// Per component.
    pub components: Vec<ComponentSummary>,
    /// Critical component.
    pub critical_component: Option<HealthParameter>,
}

/// The system part of a [`PrognosisSummary`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SystemSummary {
    /// Posterior median of S at the prognosis cycle.
    pub current: f64,
    /// Failure threshold on S.
    pub threshold: f64,
    /// System EOL (cycle).
    pub eol: CycleInterval,
    /// System RUL (cycles after the prognosis cycle).
    pub rul: CycleInterval,
}

/// One component of a [`PrognosisSummary`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComponentSummary {
    /// The health parameter.
    pub parameter: HealthParameter,
    /// Its health index (`None`: it cannot fail the system alone).
    pub health_index: Option<f64>,
    /// Cycle its trajectory crosses its threshold.
    pub eol: Option<CycleInterval>,
}

impl From<&PrognosisReport> for PrognosisSummary {
    fn from(r: &PrognosisReport) -> Self {
        Self {
            current_cycle: r.current_cycle,
            interval: r.interval,
            system: SystemSummary {
                current: r.system.current,
                threshold: r.system.threshold,
                eol: r.system.eol,
                rul: r.system.rul,
            },
            components: r
                .components
                .iter()
                .map(|c| ComponentSummary {
                    parameter: c.parameter,
                    health_index: c.health_index,
                    eol: c.eol,
                })
                .collect(),
            critical_component: r.critical_component,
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
    /// What the fleet views need of it.
    pub summary: PrognosisSummary,
    /// The full prognosis document: read for one motor ([`App::motor_overview`]), not for a
    /// fleet ([`App::fleet_overview`]).
    pub report: Option<Arc<PrognosisReport>>,
}

impl LatestPrognosis {
    /// System RUL lower bound less the age: the cycles left at the pessimistic end
    /// (`None`: beyond the search horizon).
    pub fn remaining_lower(&self) -> Option<u32> {
        self.summary
            .system
            .rul
            .lower
            .map(|l| l.saturating_sub(self.age_cycles))
    }

    /// Health index per component, in the report's order.
    pub fn health_index(&self) -> Vec<(HealthParameter, Option<f64>)> {
        self.summary
            .components
            .iter()
            .map(|c| (c.parameter, c.health_index))
            .collect()
    }

    /// System RUL at the prognosis cycle.
    pub fn system_rul(&self) -> CycleInterval {
        self.summary.system.rul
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
                let what = format!("prognosis of motor {}", row.motor_id);
                let summary = records::summary(&what, r.summary)?;
                let report = r
                    .result
                    .map(|v| records::report(&what, v).map(Arc::new))
                    .transpose()?;
                Some(LatestPrognosis {
                    age_cycles: row
                        .last_cycle
                        .map_or(0, |l| l.saturating_sub(r.current_cycle)),
                    source: r.source,
                    job_id: r.job_id,
                    computed_at_cycle: r.current_cycle,
                    age_seconds: r.age_seconds,
                    updated_at: r.updated_at,
                    summary,
                    report,
                })
            }
            None => None,
        };
        let status = match &prognosis {
            None => MotorStatus::NoPrognosis,
            Some(p) => {
                let s = &p.summary.system;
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

    /// [`MotorOverview::risk_key`] with the status as its rank (0 failed … 3 no prognosis):
    /// the position a paged list resumes after ([`App::fleet_page`]).
    pub fn cursor(&self) -> (u8, u64, i64) {
        let (s, r, id) = self.risk_key();
        (s.rank(), r, id)
    }
}

/// One page of the fleet list ([`App::fleet_page`]).
#[derive(Clone, Debug)]
pub struct FleetPage {
    /// The page's motors, riskiest first.
    pub motors: Vec<MotorOverview>,
    /// More motors follow the last one.
    pub more: bool,
}

/// A [`MotorOverview::cursor`] as the store's ranking key (a remaining life beyond the horizon
/// as [`REMAINING_NONE`]).
fn store_key((status, remaining, motor_id): (u8, u64, i64)) -> RiskKey {
    RiskKey {
        status: i64::from(status),
        remaining: i64::try_from(remaining).map_or(REMAINING_NONE, |r| r.min(REMAINING_NONE)),
        motor_id,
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

    /// One page of [`App::fleet_overview`]'s order, ranked by the database so that only the
    /// page's rows are read and decoded: the rows strictly after `after` (a
    /// [`MotorOverview::risk_key`]), at most `limit`, and whether more follow.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown fleet; database errors.
    pub async fn fleet_page(
        &self,
        caller: &Principal,
        filter: &MotorFilter,
        after: Option<(u8, u64, i64)>,
        limit: u32,
    ) -> Result<FleetPage, AppError> {
        if let Some(f) = &filter.fleet_id {
            self.get_fleet(caller, f).await?;
        }
        let filter = MotorFilter {
            tenant: caller.tenant.clone(),
            ..filter.clone()
        };
        let query = RiskQuery {
            after: after.map(store_key),
            limit,
            due_within: DUE_WITHIN_CYCLES,
        };
        let rows = self.store().rul_page(&filter, &query).await?;
        let more = rows.len() > limit as usize;
        let mut motors = Vec::with_capacity(rows.len().min(limit as usize));
        for (key, row) in rows.into_iter().take(limit as usize) {
            let id = row.motor_id;
            match MotorOverview::of(row) {
                Ok(m) => {
                    // The database's rank is this module's rule, written in SQL.
                    debug_assert_eq!(store_key(m.cursor()), key, "motor {id}");
                    motors.push(m);
                }
                Err(e) => {
                    tracing::error!(motor_id = id, error = %e, "skipping motor in the fleet page");
                }
            }
        }
        Ok(FleetPage { motors, more })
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
        let row = self
            .store()
            .overview_motor(&entry.tenant, motor_id)
            .await?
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
