//! Systems of motors (any kind): a group of members (a vehicle's four rotors, a satellite's
//! reaction wheels, a rig's motors) with its own failure criterion on the members'
//! performance, the paper's systems approach one level up.
//!
//! Each member brings samples of its future performance trajectory (from its own posterior:
//! a motor's S through its physics, a rotor's max thrust) and its failure threshold. The
//! members' posteriors are independent, so drawing sample s of every member (index s modulo
//! the member's sample count) is a draw of the joint. Per joint sample the system EOL is the
//! first cycle ≥ the current one at which the criterion fails:
//!
//! - [`SystemCriterion::Series`]: any member below its threshold (the minimum member EOL);
//! - [`SystemCriterion::SumBelow`]: Σ members' performance below a requirement (the hover
//!   thrust m(g + a) + f_d of eq 22 for a quadcopter);
//! - [`SystemCriterion::KOfN`]: fewer than k members at or above their thresholds (redundant
//!   wheels: 3 of 4 must work).
//!
//! The EOL search assumes the criterion, once failed, stays failed (degradation is monotone):
//! a doubling search then bisection ([`crate::core::truth::first_cycle`]), about 2 log₂(horizon)
//! evaluations per sample. What-if "replace member X" keeps X at its initial (new) performance
//! for the whole horizon. The critical member is the one whose replacement adds the most median
//! life (ties: the earliest median member EOL).

use crate::core::prognosis::CycleInterval;
use crate::core::truth::first_cycle;
use serde::{Deserialize, Serialize};

/// When a system of members has failed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SystemCriterion {
    /// Any member below its own threshold.
    Series,
    /// The sum of the members' performance below `requirement` (same unit as the members').
    SumBelow {
        /// The requirement (> 0).
        #[schema(exclusive_minimum = 0.0)]
        requirement: f64,
    },
    /// Fewer than `k` members at or above their thresholds.
    KOfN {
        /// Members that must work, 1..=members.
        #[schema(minimum = 1, maximum = 64)]
        k: usize,
    },
}

impl SystemCriterion {
    /// Checks the criterion against the number of members.
    ///
    /// # Errors
    /// A description of the problem.
    pub fn validate(&self, members: usize) -> Result<(), String> {
        if members == 0 {
            return Err("a system needs at least one member".into());
        }
        match *self {
            Self::Series => Ok(()),
            Self::SumBelow { requirement } if !requirement.is_finite() => {
                Err(format!("requirement must be finite, got {requirement}"))
            }
            Self::SumBelow { .. } => Ok(()),
            Self::KOfN { k } if k == 0 || k > members => Err(format!(
                "k must be in 1..={members} (the number of members), got {k}"
            )),
            Self::KOfN { .. } => Ok(()),
        }
    }
}

/// One member's forecast: samples of its performance trajectory over future cycles.
pub trait MemberForecast: Sync {
    /// Number of posterior samples.
    fn samples(&self) -> usize;
    /// Performance of sample `s` at cycle `t`.
    fn performance(&self, s: usize, t: u32) -> f64;
    /// Failure threshold on the performance (failed below it).
    fn threshold(&self) -> f64;
    /// Performance of a new (replaced) member.
    fn initial(&self) -> f64;
}

/// A named member.
pub struct Member<'a> {
    /// Name (a motor id, "rotor 4", …).
    pub name: String,
    /// Its forecast.
    pub forecast: &'a dyn MemberForecast,
}

/// One member in a system report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MemberPrognosis {
    /// Name.
    pub name: String,
    /// Threshold.
    pub threshold: f64,
    /// Median performance now.
    pub current: f64,
    /// Its own EOL (below its threshold).
    pub eol: CycleInterval,
    /// Its own RUL.
    pub rul: CycleInterval,
}

/// The system EOL after replacing one member.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SystemWhatIf {
    /// The replaced member.
    pub replace: String,
    /// System EOL with it new.
    pub system_eol: CycleInterval,
    /// Median added life over the samples where both EOLs are within the horizon (or where
    /// the replacement moved the EOL beyond it: counted up to the horizon).
    pub added_life_median: f64,
}

/// A system report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[schema(as = SystemOfMembersPrognosis)]
pub struct SystemPrognosis {
    /// The criterion.
    pub criterion: SystemCriterion,
    /// Current cycle.
    pub current_cycle: u32,
    /// Interval level.
    pub interval: f64,
    /// System EOL.
    pub eol: CycleInterval,
    /// System RUL.
    pub rul: CycleInterval,
    /// Fraction of joint samples that do not fail within the horizon.
    pub beyond_horizon: f64,
    /// Per member.
    pub members: Vec<MemberPrognosis>,
    /// The member whose replacement adds the most life.
    pub critical_member: Option<String>,
    /// Replace-one-member scenarios, one per member.
    pub what_if: Vec<SystemWhatIf>,
}

/// Whether the system has failed at cycle `t` for joint sample `s`; `replaced` is kept new.
fn failed(
    criterion: &SystemCriterion,
    members: &[Member<'_>],
    s: usize,
    t: u32,
    replaced: Option<usize>,
) -> bool {
    let perf = |j: usize| {
        let f = members[j].forecast;
        if replaced == Some(j) {
            f.initial()
        } else {
            f.performance(s % f.samples().max(1), t)
        }
    };
    match *criterion {
        SystemCriterion::Series => {
            (0..members.len()).any(|j| perf(j) < members[j].forecast.threshold())
        }
        SystemCriterion::SumBelow { requirement } => {
            (0..members.len()).map(perf).sum::<f64>() < requirement
        }
        SystemCriterion::KOfN { k } => {
            (0..members.len())
                .filter(|&j| perf(j) >= members[j].forecast.threshold())
                .count()
                < k
        }
    }
}

/// Per joint sample, the system EOL (absolute cycle; `None` beyond `current + horizon`).
pub fn system_eol_samples(
    criterion: &SystemCriterion,
    members: &[Member<'_>],
    current: u32,
    horizon: u32,
    samples: usize,
    replaced: Option<usize>,
) -> Vec<Option<u32>> {
    (0..samples)
        .map(|s| {
            first_cycle(horizon.saturating_add(1), |dt| {
                failed(criterion, members, s, current.saturating_add(dt), replaced)
            })
            .map(|dt| current + dt)
        })
        .collect()
}

/// The system report at `current`: EOL/RUL with a central `interval`, per member, the
/// critical member and replace-one what-ifs. `samples` joint samples (default: the largest
/// member sample count).
///
/// # Errors
/// A description of an invalid criterion or interval.
pub fn system_prognosis(
    criterion: &SystemCriterion,
    members: &[Member<'_>],
    current: u32,
    horizon: u32,
    interval: f64,
    samples: Option<usize>,
) -> Result<SystemPrognosis, String> {
    criterion.validate(members.len())?;
    if !(interval > 0.0 && interval < 1.0) {
        return Err(format!("interval must be in (0, 1), got {interval}"));
    }
    let n = samples
        .unwrap_or_else(|| {
            members
                .iter()
                .map(|m| m.forecast.samples())
                .max()
                .unwrap_or(0)
        })
        .max(1);
    let eol = system_eol_samples(criterion, members, current, horizon, n, None);
    let eol_iv = CycleInterval::from_samples(&eol, interval);
    let member_reports = members
        .iter()
        .map(|m| {
            let f = m.forecast;
            let k = f.samples().max(1);
            let e: Vec<Option<u32>> = (0..k)
                .map(|s| {
                    first_cycle(horizon.saturating_add(1), |dt| {
                        f.performance(s, current.saturating_add(dt)) < f.threshold()
                    })
                    .map(|dt| current + dt)
                })
                .collect();
            let mut now: Vec<f64> = (0..k).map(|s| f.performance(s, current)).collect();
            now.sort_by(f64::total_cmp);
            let iv = CycleInterval::from_samples(&e, interval);
            MemberPrognosis {
                name: m.name.clone(),
                threshold: f.threshold(),
                current: now[now.len() / 2],
                eol: iv,
                rul: minus(iv, current),
            }
        })
        .collect::<Vec<_>>();
    let end = current.saturating_add(horizon).saturating_add(1);
    let what_if: Vec<SystemWhatIf> = (0..members.len())
        .map(|j| {
            let e2 = system_eol_samples(criterion, members, current, horizon, n, Some(j));
            let mut added: Vec<f64> = eol
                .iter()
                .zip(&e2)
                .map(|(a, b)| f64::from(b.unwrap_or(end)) - f64::from(a.unwrap_or(end)))
                .collect();
            added.sort_by(f64::total_cmp);
            SystemWhatIf {
                replace: members[j].name.clone(),
                system_eol: CycleInterval::from_samples(&e2, interval),
                added_life_median: added[added.len() / 2],
            }
        })
        .collect();
    let critical_member = what_if
        .iter()
        .zip(&member_reports)
        .filter(|(w, _)| w.added_life_median > 0.0)
        .max_by(|(a, ma), (b, mb)| {
            a.added_life_median
                .total_cmp(&b.added_life_median)
                .then_with(|| {
                    let key = |m: &MemberPrognosis| m.eol.median.map_or(u64::MAX, u64::from);
                    key(mb).cmp(&key(ma))
                })
        })
        .map(|(w, _)| w.replace.clone());
    Ok(SystemPrognosis {
        criterion: criterion.clone(),
        current_cycle: current,
        interval,
        eol: eol_iv,
        rul: minus(eol_iv, current),
        beyond_horizon: eol.iter().filter(|e| e.is_none()).count() as f64 / n as f64,
        members: member_reports,
        critical_member,
        what_if,
    })
}

fn minus(iv: CycleInterval, c: u32) -> CycleInterval {
    let f = |x: Option<u32>| x.map(|v| v.saturating_sub(c));
    CycleInterval {
        median: f(iv.median),
        lower: f(iv.lower),
        upper: f(iv.upper),
    }
}

/// A member forecast from explicit linear trajectories `p(t) = level − rate·t` per sample
/// (tests, simple what-ifs, and members whose posterior is a set of linear trends).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinearForecast {
    /// (level at cycle 0, decline per cycle) per sample.
    pub samples: Vec<(f64, f64)>,
    /// Threshold.
    pub threshold: f64,
    /// New performance.
    pub initial: f64,
}

impl MemberForecast for LinearForecast {
    fn samples(&self) -> usize {
        self.samples.len()
    }
    fn performance(&self, s: usize, t: u32) -> f64 {
        let (a, r) = self.samples[s];
        a - r * f64::from(t)
    }
    fn threshold(&self) -> f64 {
        self.threshold
    }
    fn initial(&self) -> f64 {
        self.initial
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic member: performance 1 − t/life, threshold 0.5, so its EOL is ⌈life/2⌉.
    fn member(life: f64) -> LinearForecast {
        LinearForecast {
            samples: vec![(1.0, 1.0 / life)],
            threshold: 0.5,
            initial: 1.0,
        }
    }

    fn members(f: &[LinearForecast]) -> Vec<Member<'_>> {
        f.iter()
            .enumerate()
            .map(|(i, f)| Member {
                name: format!("m{}", i + 1),
                forecast: f,
            })
            .collect()
    }

    #[test]
    fn three_of_four_fails_at_the_second_member_failure() {
        // Member EOLs 100, 200, 300, 400 (performance below 0.5 after t > life/2).
        let f: Vec<LinearForecast> = [200.0, 400.0, 600.0, 800.0].map(member).into();
        let m = members(&f);
        let r = system_prognosis(&SystemCriterion::KOfN { k: 3 }, &m, 0, 5000, 0.9, None).unwrap();
        // Fewer than 3 working once two have failed: the second EOL.
        assert_eq!(r.eol.median, Some(201));
        let series = system_prognosis(&SystemCriterion::Series, &m, 0, 5000, 0.9, None).unwrap();
        assert_eq!(series.eol.median, Some(101));
        let one =
            system_prognosis(&SystemCriterion::KOfN { k: 1 }, &m, 0, 5000, 0.9, None).unwrap();
        assert_eq!(one.eol.median, Some(401));
        assert_eq!(r.members[0].eol.median, Some(101));
        // Replacing m1 or m2 moves the 3-of-4 EOL to the next failure; m3, m4 add nothing.
        let added: Vec<f64> = r.what_if.iter().map(|w| w.added_life_median).collect();
        assert_eq!(added, vec![100.0, 100.0, 0.0, 0.0]);
        assert_eq!(r.what_if[1].system_eol.median, Some(301));
        assert!(
            r.critical_member.as_deref() == Some("m2")
                || r.critical_member.as_deref() == Some("m1")
        );
        assert!(SystemCriterion::KOfN { k: 5 }.validate(4).is_err());
    }

    #[test]
    fn sum_criterion_is_the_hover_thrust() {
        // Four rotors of 0.232 N, one declining by 2 mN per flight: the sum falls below
        // 4 × 0.2133 N when 0.928 − 0.002 t < 0.8532, i.e. after t > 37.4 → flight 38.
        let healthy = LinearForecast {
            samples: vec![(0.232, 0.0)],
            threshold: 0.2133,
            initial: 0.232,
        };
        let worn = LinearForecast {
            samples: vec![(0.232, 0.002)],
            ..healthy
        };
        let f = vec![healthy.clone(), healthy.clone(), healthy, worn];
        let m = members(&f);
        let req = 4.0 * 0.2133;
        let r = system_prognosis(
            &SystemCriterion::SumBelow { requirement: req },
            &m,
            10,
            500,
            0.9,
            None,
        )
        .unwrap();
        assert_eq!(r.eol.median, Some(38));
        assert_eq!(r.rul.median, Some(28));
        // The worn rotor alone crosses its own threshold at 0.232 − 0.002 t < 0.2133: t = 10.
        assert_eq!(r.members[3].eol.median, Some(10));
        assert_eq!(r.critical_member.as_deref(), Some("m4"));
        assert_eq!(r.what_if[3].system_eol.median, None);
        // A sample distribution: rates spread → an interval around the deterministic EOL.
        let spread = LinearForecast {
            samples: (0..1000)
                .map(|i| (0.232, 0.0015 + 1e-6 * f64::from(i)))
                .collect(),
            threshold: 0.2133,
            initial: 0.232,
        };
        let h = LinearForecast {
            samples: vec![(0.232, 0.0)],
            threshold: 0.2133,
            initial: 0.232,
        };
        let f = vec![h.clone(), h.clone(), h, spread];
        let m = members(&f);
        let r = system_prognosis(
            &SystemCriterion::SumBelow { requirement: req },
            &m,
            0,
            500,
            0.9,
            None,
        )
        .unwrap();
        let (lo, hi) = (r.eol.lower.unwrap(), r.eol.upper.unwrap());
        // t = 0.0748 / rate for rates in [0.0015, 0.0025].
        assert!(lo >= 29 && hi <= 50 && lo < hi, "{:?}", r.eol);
    }
}
