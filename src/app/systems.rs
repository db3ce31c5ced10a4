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
use crate::core::prognosis::TrendChange;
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
#[derive(Clone, Debug, PartialEq, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CreateSystem {
    /// Label, 1-200 characters, not only white space.
    #[schema(min_length = 1, max_length = 200, pattern = "\\S")]
    pub name: String,
    /// Member motor ids (of the caller's tenant, distinct, 1..=64).
    #[schema(min_items = 1, max_items = 64)]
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
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PosteriorSource {
    /// The stored posterior of the motor's latest succeeded prognosis job.
    Job,
    /// The motor's live particle filter.
    Live,
}

/// One member's input to the system RUL.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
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
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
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
        if name.is_empty() || name.chars().count() > 200 {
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
        if let Some(post) = self.live_posterior(motor_id, samples).await? {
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
        let fit = result.fit.clone();
        let points = fit.decision.unwrap_or_default();
        let mut flagged: Vec<u32> = fit.anomalies.unwrap_or_else(|| {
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
            method: result.method.as_str().to_owned(),
            first_flagged: flagged.first().copied(),
            points,
            flagged,
            trend_change: fit.trend_change,
            warnings: fit.warnings,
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
        let missing = || AppError::not_found("cycle", format!("{cycle} of motor {motor_id}"));
        let (_, data) = self
            .store()
            .cycle_data(motor_id, Some(cycle))
            .await?
            .ok_or_else(missing)?;
        let stored = self
            .store()
            .list_estimates(
                motor_id,
                cycle.checked_sub(1),
                &crate::store::ReceivedRange::default(),
                1,
            )
            .await?
            .into_iter()
            .find(|e| e.cycle == cycle)
            .ok_or_else(missing)?;
        let estimate =
            super::records::estimate(motor_id, cycle, stored.estimate).ok_or_else(|| {
                AppError::infeasible(format!(
                    "the stored estimate of cycle {cycle} is unreadable"
                ))
            })?;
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

/// The request of `POST /v1/systems/maintenance-plan`: the fleet plan's parameters
/// ([`super::planning::PlanRequest`]) over systems instead of motors.
#[derive(Clone, Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SystemPlanRequest {
    /// Systems to plan (default: every system of the tenant, at most 1000).
    #[serde(default)]
    #[schema(max_items = 1000)]
    pub systems: Option<Vec<i64>>,
    /// Planning horizon (cycles from each system's current cycle), 1..=1000000.
    #[schema(minimum = 1, maximum = 1000000)]
    pub horizon: u32,
    /// Window length (cycles), 1..=horizon; default horizon / 4, at least 1.
    #[serde(default)]
    #[schema(minimum = 1, maximum = 1000000)]
    pub window: Option<u32>,
    /// Member replacements per window, at least 1.
    #[schema(minimum = 1)]
    pub capacity: u32,
    /// Largest acceptable probability of the system failing before service, in (0, 1).
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 1.0)]
    pub risk_tolerance: f64,
}

/// One planned member replacement of a system.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct PlannedSystemService {
    /// The system.
    pub system_id: i64,
    /// Its name.
    pub name: String,
    /// The member motor to replace (the critical member).
    pub replace_motor: Option<i64>,
    /// Window index.
    pub window: u32,
    /// First cycle of the window (relative to the system's current cycle).
    pub window_start: u32,
    /// One past its last cycle.
    pub window_end: u32,
    /// P(system fails within the horizon) without service.
    pub risk_without_service: f64,
    /// P(system fails before the end of the assigned window).
    pub risk_before_service: f64,
    /// P(system fails within the horizon with the member replaced now).
    pub risk_after_service: Option<f64>,
    /// True if even the first window is riskier than the tolerance.
    pub exceeds_tolerance: bool,
}

/// A maintenance plan over systems.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SystemMaintenancePlan {
    /// Horizon (cycles).
    pub horizon: u32,
    /// Window length.
    pub window: u32,
    /// Number of windows.
    pub windows: u32,
    /// Capacity per window.
    pub capacity: u32,
    /// Tolerance.
    pub risk_tolerance: f64,
    /// Planned replacements, most at-risk first.
    pub services: Vec<PlannedSystemService>,
    /// Systems needing service that found no free window: (system, risk, deadline window).
    pub unscheduled: Vec<(i64, f64, u32)>,
    /// Systems within tolerance over the horizon, with their risk.
    pub no_action: Vec<(i64, f64)>,
    /// Systems with a member without a prognosis (not planned).
    pub without_prognosis: Vec<i64>,
}

/// P(EOL − current ≤ t) from the system RUL quantiles (a split normal through the median and
/// the interval bounds, as the motor plan does; bounds beyond the horizon as it treats them).
fn rul_risk(rul: &crate::core::prognosis::CycleInterval, level: f64) -> impl Fn(f64) -> f64 {
    let q = super::planning::Quantiles::from(*rul);
    let d = super::planning::SplitNormal::fit(q, level);
    move |t| d.cdf(t).clamp(0.0, 1.0)
}

impl App {
    /// Plans member replacements over systems: each system's RUL distribution (from
    /// [`App::system_rul`]) gives its risk per window; a system needing service is placed in
    /// the latest window before its deadline with free capacity, most at-risk first (the fleet
    /// plan's job sequencing with deadlines); the member replaced is the critical member.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the field; [`AppError::NotFound`] for a listed
    /// system that is not the tenant's.
    pub async fn plan_systems(
        &self,
        caller: &Principal,
        req: SystemPlanRequest,
    ) -> Result<SystemMaintenancePlan, AppError> {
        if req.horizon == 0 || req.horizon > 1_000_000 {
            return Err(AppError::invalid(
                "horizon",
                "must be within 1..=1000000 cycles",
            ));
        }
        if req.capacity == 0 {
            return Err(AppError::invalid(
                "capacity",
                "must be at least 1 replacement per window",
            ));
        }
        if !(req.risk_tolerance > 0.0 && req.risk_tolerance < 1.0) {
            return Err(AppError::invalid(
                "risk_tolerance",
                format!("must be in (0, 1), got {}", req.risk_tolerance),
            ));
        }
        let window = req.window.unwrap_or((req.horizon / 4).max(1));
        if window == 0 || window > req.horizon {
            return Err(AppError::invalid(
                "window",
                "must be within 1..=horizon cycles",
            ));
        }
        let windows = req.horizon.div_ceil(window);
        let ids: Vec<i64> = match req.systems {
            Some(ids) => ids,
            None => self
                .list_systems(caller, 0, super::motors::MAX_PAGE)
                .await?
                .into_iter()
                .map(|s| s.system_id)
                .collect(),
        };
        struct Candidate {
            system_id: i64,
            name: String,
            replace: Option<i64>,
            risk_at: Vec<f64>,
            risk_horizon: f64,
            risk_after: Option<f64>,
            deadline: u32,
            exceeds: bool,
        }
        let mut candidates = Vec::new();
        let mut no_action = Vec::new();
        let mut without_prognosis = Vec::new();
        for id in ids {
            let r = match self
                .system_rul(caller, id, SystemRulOptions::default())
                .await
            {
                Ok(r) => r,
                Err(AppError::Infeasible { .. }) => {
                    without_prognosis.push(id);
                    continue;
                }
                Err(e) => return Err(e),
            };
            let level = r.prognosis.interval;
            let risk = rul_risk(&r.prognosis.rul, level);
            let risk_horizon = risk(f64::from(req.horizon));
            if risk_horizon <= req.risk_tolerance {
                no_action.push((id, risk_horizon));
                continue;
            }
            let risk_at: Vec<f64> = (0..windows)
                .map(|w| risk(f64::from(((w + 1) * window).min(req.horizon))))
                .collect();
            let safe = risk_at.iter().rposition(|p| *p <= req.risk_tolerance);
            let current = r.prognosis.current_cycle;
            let risk_after = r
                .prognosis
                .critical_member
                .as_ref()
                .and_then(|m| r.prognosis.what_if.iter().find(|w| &w.replace == m))
                .map(|w| {
                    let f = |x: Option<u32>| x.map(|v| v.saturating_sub(current));
                    let rul = crate::core::prognosis::CycleInterval {
                        median: f(w.system_eol.median),
                        lower: f(w.system_eol.lower),
                        upper: f(w.system_eol.upper),
                    };
                    rul_risk(&rul, level)(f64::from(req.horizon))
                });
            candidates.push(Candidate {
                system_id: id,
                name: r.name,
                replace: r.critical_motor,
                risk_at,
                risk_horizon,
                risk_after,
                deadline: safe.map_or(0, |w| w as u32),
                exceeds: safe.is_none(),
            });
        }
        candidates.sort_by(|a, b| {
            b.risk_horizon
                .total_cmp(&a.risk_horizon)
                .then(a.system_id.cmp(&b.system_id))
        });
        let mut load = vec![0u32; windows as usize];
        let mut services = Vec::new();
        let mut unscheduled = Vec::new();
        for c in candidates {
            match (0..=c.deadline)
                .rev()
                .find(|w| load[*w as usize] < req.capacity)
            {
                Some(w) => {
                    load[w as usize] += 1;
                    services.push(PlannedSystemService {
                        system_id: c.system_id,
                        name: c.name,
                        replace_motor: c.replace,
                        window: w,
                        window_start: w * window,
                        window_end: ((w + 1) * window).min(req.horizon),
                        risk_without_service: c.risk_horizon,
                        risk_before_service: c.risk_at[w as usize],
                        risk_after_service: c.risk_after,
                        exceeds_tolerance: c.exceeds,
                    });
                }
                None => unscheduled.push((c.system_id, c.risk_horizon, c.deadline)),
            }
        }
        Ok(SystemMaintenancePlan {
            horizon: req.horizon,
            window,
            windows,
            capacity: req.capacity,
            risk_tolerance: req.risk_tolerance,
            services,
            unscheduled,
            no_action,
            without_prognosis,
        })
    }
}
