//! Systems of motors (issue 9): a group of a tenant's motors with its own failure criterion
//! (`series`, `sum_below {requirement}`, `k_of_n {k}`), whose EOL/RUL comes from the members'
//! latest posteriors pushed through each member's own physics (`core::system`). Also the two
//! per-motor views of the paper's figures the issue asks the service for: a cycle's
//! torque-speed characteristic (Fig. 9a) and a prognosis's decision-function trace (Fig. 10b/d).
//!
//! A system stores only its definition; its RUL is computed on request from what the members'
//! prognoses hold at that moment (the latest succeeded job's stored posterior, else the live
//! filter's cloud), so it is never stale with respect to them. The members share one cycle
//! clock (a satellite's wheels count the same orbits): the system's current cycle is the latest
//! of the members' current cycles, and a member whose fit is older is forecast from its own
//! fit to that cycle.

use super::motors::check_limit;
use super::{App, AppError, Principal};
use crate::core::characteristic::{Characteristic, torque_speed_characteristic};
use crate::core::degradation::HealthPosterior;
use crate::core::degradation::particle::DecisionPoint;
use crate::core::estimate::CycleEstimate;
use crate::core::physics::MotorParams;
use crate::core::physics::performance::Performance;
use crate::core::prognosis::{PrognosisReport, TrendChange};
use crate::core::spec::MotorSpec;
use crate::core::system::{self, Member, MemberForecast, SystemCriterion, SystemPrognosis};
use crate::store::SystemRow;
use serde::{Deserialize, Serialize};

/// Members of one system at most.
pub const MAX_MEMBERS: usize = 64;
/// Joint samples of a system RUL at most (each costs ~2 log₂(horizon) S evaluations per
/// member, and once more per what-if).
pub const MAX_SYSTEM_SAMPLES: usize = 5000;

/// The request of `POST /v1/systems`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CreateSystem {
    /// Label.
    pub name: String,
    /// Member motor ids (of the caller's tenant, distinct, 1..=64).
    pub members: Vec<i64>,
    /// When the system has failed.
    pub criterion: SystemCriterion,
}

/// Options of `GET /v1/systems/{id}/rul`.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemRulOptions {
    /// Interval level (default 0.95).
    pub interval: Option<f64>,
    /// Cycles searched beyond the current one (default 5000).
    pub horizon: Option<u32>,
    /// Joint samples (default 1000, at most [`MAX_SYSTEM_SAMPLES`]).
    pub samples: Option<usize>,
}

/// A system as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SystemView {
    /// Id.
    pub system_id: i64,
    /// Label.
    pub name: String,
    /// Member motor ids.
    pub members: Vec<i64>,
    /// Criterion.
    pub criterion: SystemCriterion,
    /// Creation time (RFC 3339).
    pub created_at: String,
}

impl From<SystemRow> for SystemView {
    fn from(r: SystemRow) -> Self {
        Self {
            system_id: r.system_id,
            name: r.name,
            members: r.members,
            criterion: r.criterion,
            created_at: r.created_at,
        }
    }
}

/// Where a member's forecast came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PosteriorSource {
    /// The stored posterior of the motor's latest succeeded prognosis job.
    Job,
    /// The motor's live particle filter.
    Live,
}

/// One member's input to the system RUL.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MemberSource {
    /// The motor.
    pub motor_id: i64,
    /// Name of the member in the report (`motor <id>`).
    pub member: String,
    /// Where its posterior came from.
    pub source: PosteriorSource,
    /// The job (job posteriors).
    pub job_id: Option<i64>,
    /// The cycle its fit saw last.
    pub fit_cycle: u32,
    /// Posterior samples used.
    pub samples: usize,
}

/// The answer of `GET /v1/systems/{id}/rul`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SystemRul {
    /// The system.
    pub system_id: i64,
    /// Its name.
    pub name: String,
    /// The member motor of the critical member (largest added life when replaced).
    pub critical_motor: Option<i64>,
    /// What each member's forecast is made of.
    pub sources: Vec<MemberSource>,
    /// System EOL/RUL with interval, per member, critical member, replace-one what-ifs.
    pub prognosis: SystemPrognosis,
}

/// A motor member's forecast: its posterior pushed through its own physics (S per sample
/// and cycle), its own failure threshold and healthy S.
struct MotorForecast {
    perf: Performance,
    nominal: MotorParams,
    posterior: HealthPosterior,
    threshold: f64,
    initial: f64,
}

impl MotorForecast {
    fn new(spec: &MotorSpec, posterior: HealthPosterior) -> Self {
        let (initial, threshold) = spec.initial_performance_and_threshold();
        Self {
            perf: spec.performance_model(),
            nominal: spec.model,
            posterior,
            threshold,
            initial,
        }
    }
}

impl MemberForecast for MotorForecast {
    fn samples(&self) -> usize {
        self.posterior.len()
    }
    fn performance(&self, s: usize, t: u32) -> f64 {
        let mut p = self.nominal;
        for (j, c) in self.posterior.components.iter().enumerate() {
            p.set(
                c.parameter,
                c.model.value(self.posterior.theta(s, j), f64::from(t)),
            );
        }
        let v = self.perf.evaluate(&p);
        // A non-finite S (a sample driven far outside the physics) counts as failed.
        if v.is_finite() { v } else { f64::NEG_INFINITY }
    }
    fn threshold(&self) -> f64 {
        self.threshold
    }
    fn initial(&self) -> f64 {
        self.initial
    }
}

/// At most `n` samples, evenly spaced through the posterior.
fn thin(mut p: HealthPosterior, n: usize) -> HealthPosterior {
    if p.samples.len() > n {
        let k = p.samples.len();
        p.samples = (0..n).map(|i| p.samples[i * k / n].clone()).collect();
    }
    p
}

/// The trace of a prognosis's decision function (eq 18) and what the fit flagged.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DecisionTrace {
    /// The job.
    pub job_id: i64,
    /// Its motor.
    pub motor_id: i64,
    /// The fitting method (`skpf` carries a decision function; the others an empty trace).
    pub method: String,
    /// d_k per cycle, the threshold in force and whether it was crossed.
    pub points: Vec<DecisionPoint>,
    /// Cycles the decision function flagged.
    pub flagged: Vec<u32>,
    /// The first flagged cycle.
    pub first_flagged: Option<u32>,
    /// The fit's trend-change check (every method).
    pub trend_change: Option<TrendChange>,
    /// The fit's warnings.
    pub warnings: Vec<String>,
}

/// The torque-speed characteristic of one stored cycle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CycleCharacteristic {
    /// The motor.
    pub motor_id: i64,
    /// The cycle.
    pub cycle: u32,
    /// The cycle's health estimate the model curve is drawn at.
    pub estimate: CycleEstimate,
    /// Measured points, the model curve and the continuous model torque.
    #[serde(flatten)]
    pub characteristic: Characteristic,
}

impl App {
    /// Creates a system of the caller's motors.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for a bad name, criterion or member list;
    /// [`AppError::NotFound`] for a member that is not one of the tenant's motors.
    pub async fn create_system(
        &self,
        caller: &Principal,
        req: CreateSystem,
    ) -> Result<SystemView, AppError> {
        let name = req.name.trim();
        if name.is_empty() || name.len() > 200 {
            return Err(AppError::invalid("name", "must be 1-200 characters"));
        }
        if req.members.is_empty() || req.members.len() > MAX_MEMBERS {
            return Err(AppError::invalid(
                "members",
                format!("a system has 1..={MAX_MEMBERS} member motors"),
            ));
        }
        for (i, m) in req.members.iter().enumerate() {
            if req.members[..i].contains(m) {
                return Err(AppError::invalid(
                    format!("members[{i}]"),
                    format!("motor {m} is listed twice"),
                ));
            }
            self.motor_of(caller, *m).await.map_err(|e| match e {
                AppError::NotFound { .. } => {
                    AppError::not_found("motor", format!("{m} (members[{i}])"))
                }
                other => other,
            })?;
        }
        req.criterion
            .validate(req.members.len())
            .map_err(|r| AppError::invalid(criterion_field(&req.criterion), r))?;
        if let SystemCriterion::SumBelow { requirement } = req.criterion
            && requirement <= 0.0
        {
            return Err(AppError::invalid(
                "criterion.requirement",
                format!("must be > 0, got {requirement}"),
            ));
        }
        let row = self
            .store()
            .insert_system(&caller.tenant, name, &req.criterion, &req.members)
            .await?;
        Ok(row.into())
    }

    async fn system_of(&self, caller: &Principal, system_id: i64) -> Result<SystemRow, AppError> {
        match self.store().get_system(system_id).await? {
            Some(s) if s.tenant == caller.tenant => Ok(s),
            _ => Err(AppError::not_found("system", system_id)),
        }
    }

    /// One system.
    ///
    /// # Errors
    /// [`AppError::NotFound`] (also for another tenant's system).
    pub async fn get_system(
        &self,
        caller: &Principal,
        system_id: i64,
    ) -> Result<SystemView, AppError> {
        Ok(self.system_of(caller, system_id).await?.into())
    }

    /// The caller's systems by id.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] for a bad limit.
    pub async fn list_systems(
        &self,
        caller: &Principal,
        after: i64,
        limit: u32,
    ) -> Result<Vec<SystemView>, AppError> {
        check_limit(limit)?;
        Ok(self
            .store()
            .list_systems(&caller.tenant, after, limit)
            .await?
            .into_iter()
            .map(SystemView::from)
            .collect())
    }

    /// A member motor's latest posterior: the latest succeeded job's stored samples, else
    /// its live filter's cloud.
    async fn member_posterior(
        &self,
        motor_id: i64,
        samples: usize,
    ) -> Result<(HealthPosterior, PosteriorSource, Option<i64>), AppError> {
        if let Some(job) = self.store().latest_succeeded_job(motor_id).await?
            && let Some(p) = self.store().get_posterior(job.job_id).await?
        {
            let post: HealthPosterior = serde_json::from_value(p)
                .map_err(|e| AppError::internal(format!("stored posterior: {e}")))?;
            return Ok((thin(post, samples), PosteriorSource::Job, Some(job.job_id)));
        }
        if let Some((_, state)) = self.store().get_live(motor_id).await? {
            let post = tokio::task::spawn_blocking(move || {
                super::numerics::live_posterior(&state, samples)
            })
            .await??;
            return Ok((post, PosteriorSource::Live, None));
        }
        Err(AppError::infeasible(format!(
            "member motor {motor_id} has no prognosis yet: run one (POST /v1/motors/{motor_id}/prognoses) first"
        )))
    }

    /// The system EOL/RUL from its members' latest posteriors.
    ///
    /// # Errors
    /// [`AppError::NotFound`]; [`AppError::InvalidInput`] for bad options;
    /// [`AppError::Infeasible`] if a member has no prognosis.
    pub async fn system_rul(
        &self,
        caller: &Principal,
        system_id: i64,
        opts: SystemRulOptions,
    ) -> Result<SystemRul, AppError> {
        let sys = self.system_of(caller, system_id).await?;
        let interval = opts.interval.unwrap_or(0.95);
        if !(interval > 0.0 && interval < 1.0) {
            return Err(AppError::invalid(
                "interval",
                format!("must be in (0, 1), got {interval}"),
            ));
        }
        let horizon = opts.horizon.unwrap_or(5000);
        if !(1..=100_000).contains(&horizon) {
            return Err(AppError::invalid(
                "horizon",
                format!("must be within 1..=100000, got {horizon}"),
            ));
        }
        let samples = opts.samples.unwrap_or(1000);
        if !(10..=MAX_SYSTEM_SAMPLES).contains(&samples) {
            return Err(AppError::invalid(
                "samples",
                format!("must be within 10..={MAX_SYSTEM_SAMPLES}, got {samples}"),
            ));
        }
        let mut forecasts = Vec::with_capacity(sys.members.len());
        let mut sources = Vec::with_capacity(sys.members.len());
        for &m in &sys.members {
            let entry = self.motor_entry(m).await?;
            let (post, source, job_id) = self.member_posterior(m, samples).await?;
            sources.push(MemberSource {
                motor_id: m,
                member: member_name(m),
                source,
                job_id,
                fit_cycle: post.current_cycle,
                samples: post.len(),
            });
            forecasts.push(MotorForecast::new(&entry.spec, post));
        }
        let current = sources.iter().map(|s| s.fit_cycle).max().unwrap_or(0);
        let criterion = sys.criterion.clone();
        let names: Vec<String> = sys.members.iter().map(|m| member_name(*m)).collect();
        let prognosis = tokio::task::spawn_blocking(move || {
            let members: Vec<Member<'_>> = forecasts
                .iter()
                .zip(names)
                .map(|(f, name)| Member {
                    name,
                    forecast: f as &dyn MemberForecast,
                })
                .collect();
            system::system_prognosis(
                &criterion,
                &members,
                current,
                horizon,
                interval,
                Some(samples),
            )
        })
        .await?
        .map_err(|r| AppError::invalid(criterion_field(&sys.criterion), r))?;
        let critical_motor = prognosis
            .critical_member
            .as_ref()
            .and_then(|n| sources.iter().find(|s| &s.member == n).map(|s| s.motor_id));
        Ok(SystemRul {
            system_id,
            name: sys.name,
            critical_motor,
            sources,
            prognosis,
        })
    }

    /// The decision-function trace, flagged cycles and trend-change check of a finished
    /// prognosis job.
    ///
    /// # Errors
    /// [`AppError::NotFound`]; [`AppError::Infeasible`] for a job without a result.
    pub async fn decision_trace(
        &self,
        caller: &Principal,
        job_id: i64,
    ) -> Result<DecisionTrace, AppError> {
        let job = self.get_job(caller, job_id).await?;
        let result = job.result.ok_or_else(|| {
            AppError::infeasible(format!(
                "job {job_id} is {}: it has no result yet",
                job.status.as_str()
            ))
        })?;
        let report: PrognosisReport = serde_json::from_value(result)
            .map_err(|e| AppError::internal(format!("job result: {e}")))?;
        let points = report.fit.decision.unwrap_or_default();
        let mut flagged: Vec<u32> = report.fit.anomalies.unwrap_or_else(|| {
            points
                .iter()
                .filter(|p| p.anomaly)
                .map(|p| p.cycle)
                .collect()
        });
        flagged.sort_unstable();
        Ok(DecisionTrace {
            job_id,
            motor_id: job.motor_id,
            method: report.method.as_str().to_owned(),
            first_flagged: flagged.first().copied(),
            points,
            flagged,
            trend_change: report.fit.trend_change,
            warnings: report.fit.warnings,
        })
    }

    /// The torque-speed characteristic (Fig. 9a) of a stored cycle at its estimated health.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown motor or cycle.
    pub async fn cycle_characteristic(
        &self,
        caller: &Principal,
        motor_id: i64,
        cycle: u32,
    ) -> Result<CycleCharacteristic, AppError> {
        let entry = self.motor_of(caller, motor_id).await?;
        let (data, estimate) = self
            .store()
            .cycle_with_estimate(motor_id, cycle)
            .await?
            .ok_or_else(|| AppError::not_found("cycle", format!("{cycle} of motor {motor_id}")))?;
        let estimate: CycleEstimate = serde_json::from_value(estimate)
            .map_err(|e| AppError::internal(format!("stored estimate: {e}")))?;
        let spec = entry.spec.clone();
        let est = estimate.clone();
        let characteristic =
            tokio::task::spawn_blocking(move || torque_speed_characteristic(&spec, &data, &est))
                .await?;
        let finite = |v: &[crate::core::characteristic::TorqueSpeedPoint]| {
            v.iter()
                .all(|p| p.speed.is_finite() && p.torque.is_finite())
        };
        if !(finite(&characteristic.measured)
            && finite(&characteristic.model)
            && finite(&characteristic.model_continuous))
        {
            return Err(AppError::infeasible(format!(
                "the characteristic of cycle {cycle} is not finite"
            )));
        }
        Ok(CycleCharacteristic {
            motor_id,
            cycle,
            estimate,
            characteristic,
        })
    }
}

/// A member's name in system reports.
pub fn member_name(motor_id: i64) -> String {
    format!("motor {motor_id}")
}

fn criterion_field(c: &SystemCriterion) -> &'static str {
    match c {
        SystemCriterion::Series => "criterion",
        SystemCriterion::SumBelow { .. } => "criterion.requirement",
        SystemCriterion::KOfN { .. } => "criterion.k",
    }
}
