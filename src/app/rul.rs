//! Latest RUL per motor (from jobs and the live particle filter), fleet RUL lists, what-if.

use super::numerics::{self, CycleEstimate, PrognosisParams, ReportSummary, WhatIf};
use super::{App, AppError, AutoPrognosis, MotorEntry, Principal, motors::check_limit};
use crate::core::physics::HealthParameter;
use crate::store::{MotorFilter, RulRecord};
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// A motor's latest prognosis and how old it is.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RulView {
    /// Motor.
    pub motor_id: i64,
    /// Motor's name.
    pub name: String,
    /// Motor's fleet.
    pub fleet: Option<String>,
    /// `job` or `live`.
    pub source: String,
    /// Job that computed it (job results).
    pub job_id: Option<i64>,
    /// Cycle the prognosis was computed at.
    pub computed_at_cycle: u32,
    /// Last cycle uploaded.
    pub last_cycle: Option<u32>,
    /// Cycles uploaded since (`last_cycle − computed_at_cycle`, 0 if none).
    pub age_cycles: u32,
    /// System RUL `{median, lower, upper}` (cycles from `computed_at_cycle`; `null` = beyond
    /// the search horizon), as in the prognosis document.
    pub system_rul: Value,
    /// System EOL `{median, lower, upper}` (cycle), as in the prognosis document.
    pub system_eol: Value,
    /// The same bounds as numbers (beyond the horizon = infinity), for ranking.
    #[serde(skip)]
    pub summary: ReportSummary,
    /// When it was written (RFC 3339).
    pub updated_at: String,
    /// The full prognosis document (the CLI's `prognose` output).
    pub result: Value,
}

impl RulView {
    fn of(r: RulRecord) -> Result<Self, AppError> {
        let summary = ReportSummary::of(&r.result)?;
        Ok(Self {
            motor_id: r.motor_id,
            name: r.name,
            fleet: r.fleet_id,
            source: r.source,
            job_id: r.job_id,
            computed_at_cycle: r.current_cycle,
            last_cycle: r.last_cycle,
            age_cycles: r
                .last_cycle
                .map_or(0, |l| l.saturating_sub(r.current_cycle)),
            system_rul: r
                .result
                .pointer("/system/rul")
                .cloned()
                .unwrap_or(Value::Null),
            system_eol: r
                .result
                .pointer("/system/eol")
                .cloned()
                .unwrap_or(Value::Null),
            summary,
            updated_at: r.updated_at,
            result: r.result,
        })
    }
}

/// The request of `POST /v1/motors/{id}/what-if`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WhatIfRequest {
    /// Health parameters whose components are replaced.
    pub replace: Vec<String>,
    /// `frozen` (default) or `restart`.
    #[serde(default)]
    pub mode: Option<String>,
    /// Replacement cycle (default: the fit's current cycle).
    #[serde(default)]
    pub at_cycle: Option<u32>,
}

impl App {
    /// Advances the live filter of a motor over freshly stored cycles (called by the upload
    /// under the motor's upload lock). Cycles not newer than the filter's last cycle
    /// (backfill) are not fed to it: the filter moves forward only.
    pub(crate) async fn advance_live_filter(
        &self,
        entry: &MotorEntry,
        auto: &AutoPrognosis,
        mut new: Vec<(u32, CycleEstimate)>,
    ) -> Result<Option<Value>, AppError> {
        let motor_id = entry.row.motor_id;
        let state = self.store().get_live(motor_id).await?;
        let last = state.as_ref().map(|(c, _)| *c);
        new.retain(|(c, _)| last.is_none_or(|l| *c > l));
        new.sort_by_key(|(c, _)| *c);
        let Some(&(newest, _)) = new.last() else {
            return Ok(None);
        };
        let history = if state.is_none() {
            let first_new = new[0].0;
            let mut h = self.all_estimates(motor_id, None).await?;
            h.retain(|(c, _)| *c < first_new);
            h
        } else {
            Vec::new()
        };
        let spec = entry.spec.clone();
        let auto = auto.clone();
        let stepped = tokio::task::spawn_blocking(move || {
            numerics::live_step(&spec, &auto, state.map(|(_, s)| s), &history, &new)
        })
        .await??;
        let Some((state, report)) = stepped else {
            return Ok(None);
        };
        let rul = match &report {
            Some(r) => Some((r, ReportSummary::of(r)?.system.rul.lower)),
            None => None,
        };
        self.store().put_live(motor_id, newest, &state, rul).await?;
        Ok(report)
    }

    /// The latest prognosis of a motor with its age in cycles.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown motor or one without any prognosis yet.
    pub async fn get_rul(&self, caller: &Principal, motor_id: i64) -> Result<RulView, AppError> {
        self.motor_of(caller, motor_id).await?;
        let r = self
            .store()
            .get_rul(motor_id)
            .await?
            .ok_or_else(|| AppError::not_found("prognosis of motor", motor_id))?;
        RulView::of(r)
    }

    /// Latest prognoses of the matching motors, most urgent (lowest system RUL lower bound)
    /// first.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown fleet; [`AppError::InvalidInput`] for a bad limit.
    pub async fn list_rul(
        &self,
        caller: &Principal,
        filter: &MotorFilter,
        limit: u32,
    ) -> Result<Vec<RulView>, AppError> {
        check_limit(limit)?;
        if let Some(f) = &filter.fleet_id {
            self.get_fleet(caller, f).await?;
        }
        let filter = MotorFilter {
            tenant: caller.tenant.clone(),
            ..filter.clone()
        };
        self.store()
            .list_rul(&filter, limit)
            .await?
            .into_iter()
            .map(RulView::of)
            .collect()
    }

    /// What-if replacement on the motor's latest fit.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for an unknown health parameter or mode;
    /// [`AppError::Infeasible`] if the motor has no finished prognosis.
    pub async fn what_if(
        &self,
        caller: &Principal,
        motor_id: i64,
        request: WhatIfRequest,
    ) -> Result<Value, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        if request.replace.is_empty() {
            return Err(AppError::invalid(
                "replace",
                "name at least one health parameter",
            ));
        }
        let mut replace = Vec::new();
        for (i, name) in request.replace.iter().enumerate() {
            let p = HealthParameter::parse(name).ok_or_else(|| {
                AppError::invalid(format!("replace[{i}]"), format!("unknown health parameter {name:?}: use torque_constant, load_torque or friction"))
            })?;
            if !entry.spec.health_parameters.contains(&p) {
                return Err(AppError::invalid(
                    format!("replace[{i}]"),
                    format!("{name} is not a health parameter of this motor"),
                ));
            }
            if replace.contains(&p) {
                return Err(AppError::invalid(
                    format!("replace[{i}]"),
                    format!("{name} is listed twice"),
                ));
            }
            replace.push(p);
        }
        let mode = request.mode.unwrap_or_else(|| "frozen".to_owned());
        if mode != "frozen" && mode != "restart" {
            return Err(AppError::invalid(
                "mode",
                format!("{mode:?} is not one of frozen, restart"),
            ));
        }
        let job = self
            .store()
            .latest_succeeded_job(motor_id)
            .await?
            .ok_or_else(|| {
                AppError::infeasible(format!(
                    "motor {motor_id} has no finished prognosis: run one first"
                ))
            })?;
        let mut params: PrognosisParams = serde_json::from_value(job.params.clone())
            .map_err(|e| AppError::internal(format!("job params: {e}")))?;
        let summary = ReportSummary::of(job.result.as_ref().unwrap_or(&Value::Null))?;
        params.current_cycle = Some(summary.current_cycle);
        if let Some(at) = request.at_cycle
            && at < summary.current_cycle
        {
            return Err(AppError::invalid(
                "at_cycle",
                format!(
                    "must not be before the fit's current cycle {}",
                    summary.current_cycle
                ),
            ));
        }
        let posterior = self
            .store()
            .get_posterior(job.job_id)
            .await?
            .ok_or_else(|| {
                AppError::infeasible(format!(
                    "the posterior of job {} is not stored: run a new prognosis",
                    job.job_id
                ))
            })?;
        let what = WhatIf {
            replace,
            mode,
            at_cycle: request.at_cycle,
        };
        let spec = entry.spec.clone();
        tokio::task::spawn_blocking(move || numerics::what_if(&spec, &posterior, &params, &what))
            .await?
    }
}
