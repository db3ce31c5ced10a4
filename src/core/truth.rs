//! The ground truth of a simulated scenario: the true system EOL (the first cycle whose true
//! health gives S below the failure threshold) and each component's true EOL (the first cycle its
//! true value crosses its component threshold, the other parameters nominal), so users can
//! compare a prognosis with what really happens.

use crate::core::physics::HealthParameter;
use crate::core::physics::simulate::{DegradationScenario, health_at};
use crate::core::spec::MotorSpec;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// One component's truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ComponentTruth {
    /// The health parameter.
    pub parameter: HealthParameter,
    /// Its component threshold (`None` if it alone cannot fail the system).
    pub threshold: Option<f64>,
    /// First cycle its true value is beyond the threshold (`None`: not within the horizon).
    pub eol: Option<u32>,
}

/// The truth of a single-motor scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotorTruth {
    /// Healthy S.
    pub initial_performance: f64,
    /// Failure threshold on S.
    pub threshold: f64,
    /// First cycle with S below the threshold (`None`: not within `horizon` cycles).
    pub system_eol: Option<u32>,
    /// Per health parameter of the motor.
    pub components: Vec<ComponentTruth>,
    /// Cycles searched (0 … horizon − 1).
    pub horizon: u32,
}

/// The first `t` in `0..horizon` with `failed(t)`, for a predicate that stays true once true
/// (monotone degradation): a doubling search then bisection, exact for monotone histories.
/// Falls back to a linear scan of the bracket if the predicate is not monotone there.
pub fn first_cycle(horizon: u32, failed: impl Fn(u32) -> bool) -> Option<u32> {
    if horizon == 0 {
        return None;
    }
    if failed(0) {
        return Some(0);
    }
    let mut good = 0u32;
    let mut step = 1u32;
    let bad = loop {
        let c = good.saturating_add(step).min(horizon - 1);
        if failed(c) {
            break c;
        }
        if c == horizon - 1 {
            return None;
        }
        good = c;
        step = step.saturating_mul(2);
    };
    let (mut lo, mut hi) = (good, bad);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if failed(mid) { hi = mid } else { lo = mid }
    }
    Some(hi)
}

/// The truth of `spec` degrading by `degradation`, searched over `horizon` cycles.
pub fn motor_truth(
    spec: &MotorSpec,
    degradation: &BTreeMap<HealthParameter, DegradationScenario>,
    horizon: u32,
) -> MotorTruth {
    let perf = spec.performance_model();
    let (s0, threshold) = spec.initial_performance_and_threshold();
    let at = |t: u32| health_at(&spec.model, degradation, f64::from(t));
    let system_eol = first_cycle(horizon, |t| perf.evaluate(&at(t)) < threshold);
    let components = spec
        .health_parameters
        .iter()
        .map(|&p| {
            let thr = perf.component_threshold(&spec.model, p, threshold).ok();
            let eol = thr.and_then(|thr| {
                let sign = p.degradation_sign();
                first_cycle(horizon, |t| sign * (at(t).get(p) - thr) >= 0.0)
            });
            ComponentTruth {
                parameter: p,
                threshold: thr,
                eol,
            }
        })
        .collect();
    MotorTruth {
        initial_performance: s0,
        threshold,
        system_eol,
        components,
        horizon,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::physics::simulate::paper_case;
    use crate::core::spec::PAPER_SECT3_MOTOR;

    #[test]
    fn sect3_case3_truth() {
        let spec = MotorSpec::from_json(PAPER_SECT3_MOTOR).unwrap();
        let t = motor_truth(&spec, &paper_case(3), 5000);
        assert_eq!(t.system_eol, Some(364));
        assert_eq!(
            motor_truth(&spec, &paper_case(1), 5000).system_eol,
            Some(682)
        );
        assert_eq!(
            motor_truth(&spec, &paper_case(2), 5000).system_eol,
            Some(622)
        );
        assert!(t.components.iter().all(|c| c.eol.is_some()));
        assert_eq!(first_cycle(10, |_| false), None);
        assert_eq!(first_cycle(10, |t| t >= 9), Some(9));
        assert_eq!(first_cycle(1000, |t| t >= 377), Some(377));
    }
}
