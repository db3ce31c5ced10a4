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

use super::numerics::{Quantiles, ReportSummary};
use super::{App, AppError, Principal};
use crate::store::MotorFilter;
use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The request of `POST /v1/fleets/{id}/maintenance-plan` and gRPC `PlanMaintenance`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanRequest {
    /// Planning horizon (cycles from each motor's last uploaded cycle).
    pub horizon: u32,
    /// Window length (cycles); default: horizon / 4, at least 1.
    #[serde(default)]
    pub window: Option<u32>,
    /// Replacements per window.
    pub capacity: u32,
    /// Largest acceptable probability of failure before service, in (0, 1).
    pub risk_tolerance: f64,
}

/// One planned replacement.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlannedService {
    /// Motor.
    pub motor_id: i64,
    /// Motor name.
    pub name: String,
    /// Components (health parameters) to replace.
    pub replace: Vec<String>,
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
#[derive(Clone, Debug, PartialEq, Serialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize)]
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
    /// Motors within tolerance over the whole horizon, with their risk.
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

struct Candidate {
    motor_id: i64,
    name: String,
    replace: Vec<String>,
    risk_at: Vec<f64>,
    risk_horizon: f64,
    risk_after: Option<f64>,
    deadline: u32,
    exceeds: bool,
}

/// The replacement a prognosis ranks best and its system EOL distribution.
fn best_replacement(report: &Value) -> (Vec<String>, Option<Quantiles>) {
    let mut best: Option<(bool, f64, Vec<String>, Quantiles)> = None;
    if let Some(list) = report.get("what_if").and_then(Value::as_array) {
        for w in list {
            let replace: Vec<String> = w
                .get("replace")
                .and_then(Value::as_array)
                .map(|a| {
                    a.iter()
                        .filter_map(|x| x.as_str().map(str::to_owned))
                        .collect()
                })
                .unwrap_or_default();
            let frozen = w.get("mode").and_then(Value::as_str) == Some("frozen");
            let Some(eol) = w
                .get("system_eol")
                .and_then(|e| serde_json::from_value::<Quantiles>(e.clone()).ok())
            else {
                continue;
            };
            if replace.len() != 1 {
                continue;
            }
            let better = match &best {
                None => true,
                Some((bf, bm, _, _)) => (frozen && !bf) || (frozen == *bf && eol.median > *bm),
            };
            if better {
                best = Some((frozen, eol.median, replace, eol));
            }
        }
    }
    match best {
        Some((_, _, r, q)) => (r, Some(q)),
        None => {
            let critical = report
                .get("critical_component")
                .and_then(Value::as_str)
                .map(str::to_owned);
            (critical.into_iter().collect(), None)
        }
    }
}

impl App {
    /// Plans component replacements for a fleet (see the module docs for the algorithm).
    ///
    /// # Errors
    /// [`AppError::NotFound`] for an unknown fleet; [`AppError::InvalidInput`] naming the
    /// field for a zero horizon, capacity or window, or a tolerance outside (0, 1).
    pub async fn plan_maintenance(
        &self,
        caller: &Principal,
        fleet_id: &str,
        req: PlanRequest,
    ) -> Result<MaintenancePlan, AppError> {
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
        self.get_fleet(caller, fleet_id).await?;
        let windows = req.horizon.div_ceil(window);
        let filter = MotorFilter {
            tenant: caller.tenant.clone(),
            fleet_id: Some(fleet_id.to_owned()),
            ..MotorFilter::default()
        };
        let motors = self
            .store()
            .list_motors(&filter, 0, super::motors::MAX_PAGE)
            .await?;
        let ruls = self
            .store()
            .list_rul(&filter, super::motors::MAX_PAGE)
            .await?;
        let without_prognosis = motors
            .iter()
            .map(|m| m.motor_id)
            .filter(|id| !ruls.iter().any(|r| r.motor_id == *id))
            .collect();

        let mut candidates = Vec::new();
        let mut no_action = Vec::new();
        for r in ruls {
            let summary = ReportSummary::of(&r.result)?;
            let level = summary.interval.unwrap_or(0.95);
            let dist = SplitNormal::fit(summary.system.rul, level);
            let age = f64::from(
                r.last_cycle
                    .map_or(0, |l| l.saturating_sub(r.current_cycle)),
            );
            let survived = (1.0 - dist.cdf(age)).max(1e-12);
            // P(fail within t cycles from now | alive now).
            let risk = |t: f64| ((dist.cdf(age + t) - dist.cdf(age)) / survived).clamp(0.0, 1.0);
            let risk_horizon = risk(f64::from(req.horizon));
            if risk_horizon <= req.risk_tolerance {
                no_action.push((r.motor_id, risk_horizon));
                continue;
            }
            let risk_at: Vec<f64> = (0..windows)
                .map(|w| risk(f64::from(((w + 1) * window).min(req.horizon))))
                .collect();
            let safe = risk_at.iter().rposition(|p| *p <= req.risk_tolerance);
            let (replace, after) = best_replacement(&r.result);
            let now = f64::from(r.last_cycle.unwrap_or(r.current_cycle));
            let risk_after = after.map(|q| {
                let d = SplitNormal::fit(q, level);
                d.cdf(now + f64::from(req.horizon))
            });
            candidates.push(Candidate {
                motor_id: r.motor_id,
                name: r.name,
                replace,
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
            fleet: fleet_id.to_owned(),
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

    #[test]
    fn best_replacement_prefers_frozen_and_longest_life() {
        let report = serde_json::json!({"critical_component": "load_torque", "what_if": [
            {"replace": ["torque_constant"], "mode": "frozen", "system_eol": {"median": 527, "lower": 510, "upper": 540}},
            {"replace": ["load_torque"], "mode": "frozen", "system_eol": {"median": 682, "lower": 675, "upper": 690}},
            {"replace": ["load_torque"], "mode": "restart", "system_eol": {"median": 900, "lower": 800, "upper": 990}}]});
        let (r, q) = best_replacement(&report);
        assert_eq!(r, vec!["load_torque".to_owned()]);
        assert_eq!(q.unwrap().median, 682.0);
        let (r, q) = best_replacement(&serde_json::json!({"critical_component": "friction"}));
        assert_eq!((r, q), (vec!["friction".to_owned()], None));
    }
}
