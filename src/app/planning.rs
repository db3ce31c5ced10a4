//! Maintenance planning for a fleet.
//!
//! # Algorithm
//! For each active motor of the fleet with a prognosis, the system RUL distribution is
//! rebuilt from its median and interval bounds as a split normal (two half-normals joined at
//! the median, each matching one bound at the interval level) and conditioned on the motor
//! having survived the cycles uploaded since the prognosis. That gives F(t), the probability
//! of failing within t cycles from now. The horizon is cut into windows of `window` cycles;
//! servicing in window w is "safe" if F(end of w) ≤ `risk_tolerance` (the service may happen
//! anywhere in the window, so the end counts). A motor needs service if F(horizon) exceeds
//! the tolerance; its deadline is the last safe window (window 0 if none is safe, flagged
//! `exceeds_tolerance`). Motors are then placed greedily by decreasing risk F(horizon), each
//! in the latest free window not after its deadline (job sequencing with deadlines: with
//! unit-size jobs and per-window capacity this maximises the total risk removed, and
//! serving late uses up the component's life). Motors that find no free window are
//! reported unscheduled with their risk. The component replaced is the single replacement
//! the prognosis ranks best (largest system EOL in its what-if list, `frozen` mode first),
//! else its critical component; the risk left after service is the probability that the
//! what-if system EOL falls within the horizon.

use super::motors::{MAX_PAGE, MotorQuery};
use super::{App, AppError, Principal, records};
use crate::core::physics::HealthParameter;
use crate::core::prognosis::{CycleInterval, PrognosisReport, ReplacementMode};
use serde::{Deserialize, Serialize};

/// The request of `POST /v1/fleets/{id}/maintenance-plan` and gRPC `PlanMaintenance`.
#[derive(Clone, Debug, PartialEq, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"horizon": 400, "window": 100, "capacity": 1, "risk_tolerance": 0.05}))]
pub struct PlanRequest {
    /// Planning horizon (cycles from each motor's last uploaded cycle), 1..=1000000.
    #[schema(minimum = 1, maximum = 1000000)]
    pub horizon: u32,
    /// Window length (cycles), 1..=horizon; default: horizon / 4, at least 1.
    #[serde(default)]
    #[schema(minimum = 1, maximum = 1000000)]
    pub window: Option<u32>,
    /// Replacements per window, at least 1.
    #[schema(minimum = 1)]
    pub capacity: u32,
    /// Largest acceptable probability of failure before service, in (0, 1).
    #[schema(exclusive_minimum = 0.0, exclusive_maximum = 1.0)]
    pub risk_tolerance: f64,
}

impl PlanRequest {
    /// Checks the request; returns the window length.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the field.
    pub fn window(&self) -> Result<u32, AppError> {
        if self.horizon == 0 || self.horizon > 1_000_000 {
            return Err(AppError::invalid(
                "horizon",
                "must be within 1..=1000000 cycles",
            ));
        }
        if self.capacity == 0 {
            return Err(AppError::invalid(
                "capacity",
                "must be at least 1 replacement per window",
            ));
        }
        if !(self.risk_tolerance > 0.0 && self.risk_tolerance < 1.0) {
            return Err(AppError::invalid(
                "risk_tolerance",
                format!("must be in (0, 1), got {}", self.risk_tolerance),
            ));
        }
        let window = self.window.unwrap_or((self.horizon / 4).max(1));
        if window == 0 || window > self.horizon {
            return Err(AppError::invalid(
                "window",
                "must be within 1..=horizon cycles",
            ));
        }
        Ok(window)
    }
}

/// Median and interval bounds of a cycle count as numbers, "beyond the search horizon"
/// (`None` in a [`CycleInterval`]) as `f64::INFINITY`, so the risk computations need no
/// special case. Internal to planning: nothing infinite is served.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Quantiles {
    /// Median.
    pub median: f64,
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
}

impl From<CycleInterval> for Quantiles {
    fn from(c: CycleInterval) -> Self {
        let f = |x: Option<u32>| x.map_or(f64::INFINITY, f64::from);
        Self {
            median: f(c.median),
            lower: f(c.lower),
            upper: f(c.upper),
        }
    }
}

/// One planned replacement.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct PlannedService {
    /// Motor.
    pub motor_id: i64,
    /// Motor name.
    pub name: String,
    /// Components (health parameters) to replace.
    pub replace: Vec<HealthParameter>,
    /// Window index (0 = the next `window` cycles).
    pub window: u32,
    /// First cycle of the window, relative to the motor's last uploaded cycle.
    pub window_start: u32,
    /// One past the last cycle of the window (relative).
    pub window_end: u32,
    /// Probability of failing within the horizon without service (the ranking key).
    pub risk_without_service: f64,
    /// Probability of failing before the end of the assigned window (before service).
    pub risk_before_service: f64,
    /// Probability of failing within the horizon after the replacement (from the what-if
    /// distribution), if the prognosis carries one.
    pub risk_after_service: Option<f64>,
    /// True if even the first window is riskier than the tolerance.
    pub exceeds_tolerance: bool,
}

/// A motor that needs service but found no free window.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Unscheduled {
    /// Motor.
    pub motor_id: i64,
    /// Motor name.
    pub name: String,
    /// Probability of failing within the horizon.
    pub risk_without_service: f64,
    /// Its deadline window.
    pub deadline_window: u32,
}

/// The plan.
#[derive(Clone, Debug, PartialEq, Serialize, utoipa::ToSchema)]
pub struct MaintenancePlan {
    /// Fleet.
    pub fleet: String,
    /// Horizon (cycles).
    pub horizon: u32,
    /// Window length (cycles).
    pub window: u32,
    /// Number of windows.
    pub windows: u32,
    /// Capacity per window.
    pub capacity: u32,
    /// Tolerance.
    pub risk_tolerance: f64,
    /// Planned replacements, most at-risk first.
    pub services: Vec<PlannedService>,
    /// Motors needing service that did not fit, most at-risk first.
    pub unscheduled: Vec<Unscheduled>,
    /// Motors within tolerance over the whole horizon: `[motor_id, risk]` pairs.
    #[schema(value_type = Vec<Vec<f64>>)]
    pub no_action: Vec<(i64, f64)>,
    /// Active motors of the fleet without any prognosis (not planned).
    pub without_prognosis: Vec<i64>,
}

/// Standard normal CDF (complementary error function, Numerical Recipes `erfcc`, |ε| < 1.2e-7).
pub fn normal_cdf(x: f64) -> f64 {
    let z = (x / std::f64::consts::SQRT_2).abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 {
        1.0 - 0.5 * erfc
    } else {
        0.5 * erfc
    }
}

/// Inverse of [`normal_cdf`] by bisection (enough for planning precision).
pub fn normal_quantile(p: f64) -> f64 {
    let (mut lo, mut hi) = (-10.0, 10.0);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if normal_cdf(mid) < p {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// A split-normal distribution matching a median and two interval bounds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SplitNormal {
    median: f64,
    lower: f64,
    level: f64,
    sigma_lower: f64,
    sigma_upper: f64,
}

impl SplitNormal {
    /// Fits the median and the `level` interval `[lower, upper]`. Bounds beyond the core's
    /// search horizon are infinite: an infinite upper bound mirrors the lower half; with an
    /// infinite median only the mass below the lower bound, (1 − level)/2, is known and
    /// [`SplitNormal::cdf`] steps to it at the lower bound (conservative); an infinite lower
    /// bound means no failure within the horizon at all.
    pub fn fit(q: Quantiles, level: f64) -> Self {
        let z = normal_quantile(0.5 + level / 2.0).max(1e-6);
        let sigma_lower = ((q.median - q.lower) / z).max(1e-9);
        let sigma_upper = if q.upper.is_finite() {
            ((q.upper - q.median) / z).max(1e-9)
        } else {
            sigma_lower
        };
        Self {
            median: q.median,
            lower: q.lower,
            level,
            sigma_lower,
            sigma_upper,
        }
    }

    /// P(X ≤ x).
    pub fn cdf(&self, x: f64) -> f64 {
        if !self.lower.is_finite() {
            return 0.0;
        }
        if !self.median.is_finite() {
            return if x >= self.lower {
                (1.0 - self.level) / 2.0
            } else {
                0.0
            };
        }
        let s = if x < self.median {
            self.sigma_lower
        } else {
            self.sigma_upper
        };
        normal_cdf((x - self.median) / s)
    }
}

/// A motor of the fleet with its latest prognosis, as the planner sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanMotor {
    /// Motor.
    pub motor_id: i64,
    /// Name.
    pub name: String,
    /// Its latest prognosis.
    pub report: std::sync::Arc<PrognosisReport>,
    /// Cycles uploaded since the prognosis.
    pub age_cycles: u32,
    /// Last uploaded cycle.
    pub last_cycle: Option<u32>,
}

struct Candidate {
    motor_id: i64,
    name: String,
    replace: Vec<HealthParameter>,
    risk_at: Vec<f64>,
    risk_horizon: f64,
    risk_after: Option<f64>,
    deadline: u32,
    exceeds: bool,
}

/// The replacement a prognosis ranks best and its system EOL distribution.
fn best_replacement(report: &PrognosisReport) -> (Vec<HealthParameter>, Option<Quantiles>) {
    let mut best: Option<(bool, f64, Vec<HealthParameter>, Quantiles)> = None;
    for w in &report.what_if {
        if w.replace.len() != 1 {
            continue;
        }
        let frozen = w.mode == ReplacementMode::Frozen;
        let eol = Quantiles::from(w.system_eol);
        let better = match &best {
            None => true,
            Some((bf, bm, _, _)) => (frozen && !bf) || (frozen == *bf && eol.median > *bm),
        };
        if better {
            best = Some((frozen, eol.median, w.replace.clone(), eol));
        }
    }
    match best {
        Some((_, _, r, q)) => (r, Some(q)),
        None => (report.critical_component.into_iter().collect(), None),
    }
}

/// Risk figures of one motor: `None` if it is within tolerance over the whole horizon (with
/// that risk), else the candidate for a service slot.
fn assess(
    m: PlanMotor,
    req: &PlanRequest,
    window: u32,
    windows: u32,
) -> Result<Candidate, (i64, f64)> {
    let level = m.report.interval;
    let dist = SplitNormal::fit(m.report.system.rul.into(), level);
    let age = f64::from(m.age_cycles);
    let survived = (1.0 - dist.cdf(age)).max(1e-12);
    // P(fail within t cycles from now | alive now).
    let risk = |t: f64| ((dist.cdf(age + t) - dist.cdf(age)) / survived).clamp(0.0, 1.0);
    let risk_horizon = risk(f64::from(req.horizon));
    if risk_horizon <= req.risk_tolerance {
        return Err((m.motor_id, risk_horizon));
    }
    let risk_at: Vec<f64> = (0..windows)
        .map(|w| risk(f64::from(((w + 1) * window).min(req.horizon))))
        .collect();
    let safe = risk_at.iter().rposition(|p| *p <= req.risk_tolerance);
    let (replace, after) = best_replacement(&m.report);
    let now = f64::from(m.last_cycle.unwrap_or(m.report.current_cycle));
    let risk_after = after.map(|q| {
        let d = SplitNormal::fit(q, level);
        d.cdf(now + f64::from(req.horizon))
    });
    Ok(Candidate {
        motor_id: m.motor_id,
        name: m.name,
        replace,
        risk_at,
        risk_horizon,
        risk_after,
        deadline: safe.map_or(0, |w| w as u32),
        exceeds: safe.is_none(),
    })
}

/// The scheduling itself (see the module docs), a pure function of the fleet's prognoses:
/// no database, no clock.
///
/// # Errors
/// [`AppError::InvalidInput`] for a bad request ([`PlanRequest::window`]).
pub fn schedule(
    fleet: &str,
    req: &PlanRequest,
    motors: Vec<PlanMotor>,
    without_prognosis: Vec<i64>,
) -> Result<MaintenancePlan, AppError> {
    let window = req.window()?;
    let windows = req.horizon.div_ceil(window);
    let mut candidates = Vec::new();
    let mut no_action = Vec::new();
    for m in motors {
        match assess(m, req, window, windows) {
            Ok(c) => candidates.push(c),
            Err(ok) => no_action.push(ok),
        }
    }
    candidates.sort_by(|a, b| {
        b.risk_horizon
            .total_cmp(&a.risk_horizon)
            .then(a.motor_id.cmp(&b.motor_id))
    });
    let mut load = vec![0u32; windows as usize];
    let mut services = Vec::new();
    let mut unscheduled = Vec::new();
    for c in candidates {
        let slot = (0..=c.deadline)
            .rev()
            .find(|w| load[*w as usize] < req.capacity);
        match slot {
            Some(w) => {
                load[w as usize] += 1;
                services.push(PlannedService {
                    motor_id: c.motor_id,
                    name: c.name,
                    replace: c.replace,
                    window: w,
                    window_start: w * window,
                    window_end: ((w + 1) * window).min(req.horizon),
                    risk_without_service: c.risk_horizon,
                    risk_before_service: c.risk_at[w as usize],
                    risk_after_service: c.risk_after,
                    exceeds_tolerance: c.exceeds,
                });
            }
            None => unscheduled.push(Unscheduled {
                motor_id: c.motor_id,
                name: c.name,
                risk_without_service: c.risk_horizon,
                deadline_window: c.deadline,
            }),
        }
    }
    Ok(MaintenancePlan {
        fleet: fleet.to_owned(),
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

impl App {
    /// Plans component replacements for a fleet (see the module docs for the algorithm):
    /// reads the fleet's motors and latest prognoses, then [`schedule`]s them.
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown fleet; [`AppError::InvalidInput`] naming the
    /// field for a zero horizon, capacity or window, or a tolerance outside
    /// (0, 1).
    pub async fn plan_maintenance(
        &self,
        caller: &Principal,
        fleet_id: &str,
        req: PlanRequest,
    ) -> Result<MaintenancePlan, AppError> {
        req.window()?;
        self.get_fleet(caller, fleet_id).await?;
        let filter = MotorQuery {
            fleet: Some(fleet_id.to_owned()),
            ..MotorQuery::default()
        }
        .filter(caller)?;
        let motors = self.store().list_motors(&filter, 0, MAX_PAGE).await?;
        let ruls = self.store().list_rul(&filter, MAX_PAGE).await?;
        let without_prognosis = motors
            .iter()
            .map(|m| m.motor_id)
            .filter(|id| !ruls.iter().any(|r| r.motor_id == *id))
            .collect();
        let motors = ruls
            .into_iter()
            .map(|r| {
                let v = records::rul_view(r)?;
                Ok(PlanMotor {
                    motor_id: v.motor_id,
                    name: v.name,
                    age_cycles: v.age_cycles,
                    last_cycle: v.last_cycle,
                    report: v.result,
                })
            })
            .collect::<Result<Vec<_>, AppError>>()?;
        schedule(fleet_id, &req, motors, without_prognosis)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_cdf_and_quantile() {
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.959_964) - 0.975).abs() < 1e-6);
        assert!((normal_quantile(0.975) - 1.959_964).abs() < 1e-4);
    }

    #[test]
    fn split_normal_matches_its_quantiles() {
        let d = SplitNormal::fit(
            Quantiles {
                median: 100.0,
                lower: 80.0,
                upper: 150.0,
            },
            0.9,
        );
        assert!((d.cdf(100.0) - 0.5).abs() < 1e-7);
        assert!((d.cdf(80.0) - 0.05).abs() < 1e-4);
        assert!((d.cdf(150.0) - 0.95).abs() < 1e-4);
    }

    /// A prognosis report with this system RUL (at cycle 100) and these what-if scenarios
    /// (`(replace, mode, system EOL median, lower, upper)`).
    fn report(
        rul: (Option<u32>, Option<u32>, Option<u32>),
        what_if: &[(&str, &str, u32, u32, u32)],
    ) -> PrognosisReport {
        let q = |x: Option<u32>| x.map(|v| v + 100);
        let what_if = what_if
            .iter()
            .map(|(p, mode, m, l, u)| {
                serde_json::json!({"replace": [p], "mode": mode, "at_cycle": 100,
                    "system_eol": {"median": m, "lower": l, "upper": u},
                    "system_rul": {"median": m - 100, "lower": l - 100, "upper": u - 100},
                    "added_life": null, "samples": 100})
            })
            .collect::<Vec<_>>();
        serde_json::from_value(serde_json::json!({
            "current_cycle": 100, "interval": 0.9, "method": "mcmc", "seed": 1,
            "integrator": "euler",
            "system": {"initial": 1.0, "current": 0.9, "threshold": 0.7,
                "eol": {"median": q(rul.0), "lower": q(rul.1), "upper": q(rul.2)},
                "rul": {"median": rul.0, "lower": rul.1, "upper": rul.2},
                "survival": [], "beyond_horizon": 0.0},
            "components": [], "critical_component": "load_torque", "what_if": what_if,
            "replacement_ranking": [],
            "performance_band": {"samples": 0, "stride": 1, "points": []},
            "fit": {"method": "mcmc", "fit_start": 0, "observations": 100, "samples": 100,
                "noise_std": {}}
        }))
        .unwrap()
    }

    #[test]
    fn best_replacement_prefers_frozen_and_longest_life() {
        let r = report(
            (Some(100), Some(80), Some(150)),
            &[
                ("torque_constant", "frozen", 527, 510, 540),
                ("load_torque", "frozen", 682, 675, 690),
                ("load_torque", "restart", 900, 800, 990),
            ],
        );
        let (r, q) = best_replacement(&r);
        assert_eq!(r, vec![HealthParameter::LoadTorque]);
        assert_eq!(q.unwrap().median, 682.0);
        let (r, q) = best_replacement(&report((Some(100), Some(80), Some(150)), &[]));
        assert_eq!((r, q), (vec![HealthParameter::LoadTorque], None));
    }

    fn motor(id: i64, rul: (Option<u32>, Option<u32>, Option<u32>), age: u32) -> PlanMotor {
        PlanMotor {
            motor_id: id,
            name: format!("m{id}"),
            report: std::sync::Arc::new(report(
                rul,
                &[("load_torque", "frozen", 5000, 4800, 5200)],
            )),
            age_cycles: age,
            last_cycle: Some(100 + age),
        }
    }

    #[test]
    fn schedule_serves_the_riskiest_first_within_capacity_without_a_database() {
        let req = PlanRequest {
            horizon: 400,
            window: Some(100),
            capacity: 1,
            risk_tolerance: 0.05,
        };
        let plan = schedule(
            "f",
            &req,
            vec![
                // Fails around cycle 150 from now: must be served in window 0.
                motor(1, (Some(150), Some(120), Some(180)), 0),
                // Around 250: deadline window 1.
                motor(2, (Some(250), Some(220), Some(280)), 0),
                // Also around 150, but less certain: competes with motor 1 for window 0.
                motor(3, (Some(160), Some(100), Some(260)), 0),
                // Beyond the horizon: no action.
                motor(4, (None, None, None), 0),
            ],
            vec![5],
        )
        .unwrap();
        assert_eq!((plan.window, plan.windows), (100, 4));
        let served: Vec<(i64, u32)> = plan
            .services
            .iter()
            .map(|s| (s.motor_id, s.window))
            .collect();
        // Capacity 1 per window: the riskiest (motor 1 or 3) takes window 0 or is pushed to
        // the latest free window not after its deadline; nothing shares a window.
        let mut windows: Vec<u32> = served.iter().map(|(_, w)| *w).collect();
        windows.sort_unstable();
        windows.dedup();
        assert_eq!(windows.len(), served.len(), "{served:?}");
        assert!(served.iter().any(|(id, _)| *id == 2), "{served:?}");
        assert_eq!(plan.no_action.len(), 1);
        assert_eq!(plan.no_action[0].0, 4);
        assert_eq!(plan.no_action[0].1, 0.0);
        assert_eq!(plan.without_prognosis, vec![5]);
        for s in &plan.services {
            assert_eq!(s.replace, vec![HealthParameter::LoadTorque]);
            assert!(s.risk_before_service <= s.risk_without_service);
            assert!(s.risk_after_service.is_some_and(|r| r < 1e-6), "{s:?}");
            assert_eq!(s.window_end - s.window_start, 100);
        }
        // Ranking is by risk over the horizon, most at risk first.
        assert!(
            plan.services
                .windows(2)
                .all(|w| w[0].risk_without_service >= w[1].risk_without_service)
        );
        // Every motor that needs service is either served or reported unscheduled.
        assert_eq!(plan.services.len() + plan.unscheduled.len(), 3);
    }

    #[test]
    fn schedule_refuses_a_bad_request_naming_the_field() {
        let bad = |req: PlanRequest| match schedule("f", &req, vec![], vec![]) {
            Err(AppError::InvalidInput { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let ok = PlanRequest {
            horizon: 100,
            window: None,
            capacity: 1,
            risk_tolerance: 0.1,
        };
        assert_eq!(bad(PlanRequest { horizon: 0, ..ok }), "horizon");
        assert_eq!(bad(PlanRequest { capacity: 0, ..ok }), "capacity");
        assert_eq!(
            bad(PlanRequest {
                risk_tolerance: 1.0,
                ..ok
            }),
            "risk_tolerance"
        );
        assert_eq!(
            bad(PlanRequest {
                window: Some(101),
                ..ok
            }),
            "window"
        );
        assert_eq!(schedule("f", &ok, vec![], vec![]).unwrap().window, 25);
    }
}
