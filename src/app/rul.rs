//! Latest RUL per motor (from jobs and the live particle filter), fleet RUL lists, what-if.

use super::motors::{MotorQuery, check_limit};
use super::numerics::{self, CycleEstimate, WhatIf};
use super::{App, AppError, AutoPrognosis, MotorEntry, Principal, records};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{CycleInterval, PrognosisReport, ReplacementMode, WhatIfResult};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Where a motor's latest prognosis came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RulSource {
    /// A finished prognosis job.
    Job,
    /// The live particle filter (motors with `auto_prognosis`).
    Live,
}

impl RulSource {
    /// The API name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Job => "job",
            Self::Live => "live",
        }
    }

    /// Parses the API (and stored) name.
    pub fn parse(s: &str) -> Option<Self> {
        [Self::Job, Self::Live]
            .into_iter()
            .find(|v| v.as_str() == s)
    }
}

/// A motor's latest prognosis and how old it is.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct RulView {
    /// Motor.
    pub motor_id: i64,
    /// Motor's name.
    pub name: String,
    /// Motor's fleet.
    pub fleet: Option<String>,
    /// Where the prognosis came from.
    pub source: RulSource,
    /// Job that computed it (job results).
    pub job_id: Option<i64>,
    /// Cycle the prognosis was computed at.
    pub computed_at_cycle: u32,
    /// Last cycle uploaded.
    pub last_cycle: Option<u32>,
    /// Cycles uploaded since (`last_cycle − computed_at_cycle`, 0 if none).
    pub age_cycles: u32,
    /// System RUL (cycles from `computed_at_cycle`; a `null` bound is beyond the search
    /// horizon), as in the prognosis document.
    pub system_rul: CycleInterval,
    /// System EOL (cycle; `null` = beyond the horizon), as in the prognosis document.
    pub system_eol: CycleInterval,
    /// When it was written (RFC 3339).
    pub updated_at: String,
    /// The full prognosis document (the CLI's `prognose` output).
    #[schema(value_type = PrognosisReport)]
    pub result: Arc<PrognosisReport>,
}

/// The live RUL an upload refreshed: the system part of the live filter's new report.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct LiveRul {
    /// Cycle the prognosis was computed at.
    pub computed_at_cycle: u32,
    /// System RUL (cycles from `computed_at_cycle`; `null` bound = beyond the horizon).
    pub system_rul: CycleInterval,
    /// System EOL (cycle; `null` bound = beyond the horizon).
    pub system_eol: CycleInterval,
}

impl LiveRul {
    /// The summary of a live report.
    pub fn of(r: &PrognosisReport) -> Self {
        Self {
            computed_at_cycle: r.current_cycle,
            system_rul: r.system.rul,
            system_eol: r.system.eol,
        }
    }
}

/// The request of `POST /v1/motors/{id}/what-if` and gRPC `WhatIf`.
#[derive(Clone, Debug, PartialEq, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"replace": ["load_torque"], "mode": "frozen"}))]
pub struct WhatIfRequest {
    /// Health parameters whose components are replaced: `torque_constant`, `load_torque`,
    /// `friction` (each one of the motor's, no repeats).
    #[schema(min_items = 1, max_items = 3, value_type = Vec<HealthParameter>)]
    pub replace: Vec<String>,
    /// `frozen` (default: the replaced parameter stays nominal) or `restart` (it degrades
    /// again from the replacement cycle).
    #[serde(default)]
    pub mode: Option<ReplacementMode>,
    /// Replacement cycle (default: the fit's current cycle; not earlier).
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
    ) -> Result<Option<LiveRul>, AppError> {
        let motor_id = entry.motor_id;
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
        let docs = report.as_ref().map(records::rul_docs).transpose()?;
        let rul = docs.as_ref().map(records::RulDocs::as_doc);
        self.store().put_live(motor_id, newest, &state, rul).await?;
        Ok(report.as_ref().map(LiveRul::of))
    }

    /// The latest prognosis of a motor with its age in cycles.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown motor; [`AppError::Infeasible`] for a motor
    /// without any prognosis yet (the motor exists: its RUL is not known yet, which the fleet
    /// list shows as status `no_prognosis`).
    pub async fn get_rul(&self, caller: &Principal, motor_id: i64) -> Result<RulView, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        let r = self.store().get_rul(motor_id).await?.ok_or_else(|| {
            AppError::infeasible(format!(
                "motor {motor_id} has no prognosis yet: run a prognosis job{}",
                if entry.auto_prognosis.is_some() {
                    " or upload more cycles (its live prognosis starts once enough cycles are in)"
                } else {
                    " or create the motor with auto_prognosis"
                }
            ))
        })?;
        records::rul_view(r)
    }

    /// Latest prognoses of the matching motors, most urgent (lowest system RUL lower bound)
    /// first.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown fleet; [`AppError::InvalidInput`] for a bad limit.
    pub async fn list_rul(
        &self,
        caller: &Principal,
        query: &MotorQuery,
        limit: u32,
    ) -> Result<Vec<RulView>, AppError> {
        check_limit(limit)?;
        let filter = query.filter(caller)?;
        if let Some(f) = &filter.fleet_id {
            self.get_fleet(caller, f).await?;
        }
        self.store()
            .list_rul(&filter, limit)
            .await?
            .into_iter()
            .map(records::rul_view)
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
    ) -> Result<WhatIfResult, AppError> {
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
        let mode = request.mode.unwrap_or(ReplacementMode::Frozen);
        let job = self
            .store()
            .latest_succeeded_job(motor_id)
            .await?
            .ok_or_else(|| {
                AppError::infeasible(format!(
                    "motor {motor_id} has no finished prognosis: run one first"
                ))
            })?;
        let job_id = job.job_id;
        let job = records::job(job)?;
        let mut params = job.params;
        let current_cycle = job
            .result
            .as_ref()
            .ok_or_else(|| AppError::internal(format!("succeeded job {job_id} has no result")))?
            .current_cycle;
        params.current_cycle = Some(current_cycle);
        if let Some(at) = request.at_cycle
            && at < current_cycle
        {
            return Err(AppError::invalid(
                "at_cycle",
                format!("must not be before the fit's current cycle {current_cycle}"),
            ));
        }
        let posterior = self.store().get_posterior(job_id).await?.ok_or_else(|| {
            AppError::infeasible(format!(
                "the posterior of job {job_id} is not stored: run a new prognosis"
            ))
        })?;
        let what = WhatIf {
            replace,
            mode,
            at_cycle: request.at_cycle,
        };
        let spec = entry.spec.clone();
        // Decoding a stored posterior (10^4 samples) is CPU work too: off the runtime.
        tokio::task::spawn_blocking(move || {
            let posterior = records::posterior(job_id, posterior)?;
            numerics::what_if(&spec, &posterior, &params, &what)
        })
        .await?
    }
}
