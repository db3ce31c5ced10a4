//! Seeded simulator of cycles under component degradation (Sect. 3.2).
//!
//! Each health parameter follows a [`DegradationScenario`] over the cycle index t; the motor is
//! simulated noise-free with the chosen integrator and Gaussian noise is added to the measured
//! speed and current (the voltage is the commanded input, noise-free). Cycle t draws its noise
//! from ChaCha8 stream t of the seed, so a cycle's data do not depend on how many cycles are
//! simulated.

use super::{CycleConfig, HealthParameter, Integrator, MotorParams, Trajectory, simulate_cycle};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// How one health parameter evolves over cycles t = 0, 1, … from its initial value h₀.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DegradationScenario {
    /// h(t) = h₀ + slope·(t − onset)⁺ (eq 7 with onset 0).
    Linear {
        /// Change per cycle.
        slope: f64,
        /// Cycle the degradation starts at (default 0).
        #[serde(default)]
        onset: f64,
    },
    /// h(t) = h₀·exp(rate·(t − onset)⁺) (eq 8 with onset 0).
    Exponential {
        /// Rate per cycle.
        rate: f64,
        /// Cycle the degradation starts at (default 0).
        #[serde(default)]
        onset: f64,
    },
    /// h(t) = b1·exp(b2·t) + b3·exp(b4·t) (eq 23), absolute: h₀ is not used.
    DoubleExponential {
        /// β₁.
        b1: f64,
        /// β₂ (per cycle).
        b2: f64,
        /// β₃.
        b3: f64,
        /// β₄ (per cycle).
        b4: f64,
    },
    /// h(t) = h₀ + Σ (hᵢ(t) − h₀): the deviations of several scenarios add up.
    Sum {
        /// The terms.
        terms: Vec<DegradationScenario>,
    },
    /// h(t) = h₀ · Π hᵢ(t)/h₀: the relative changes multiply.
    Product {
        /// The factors.
        factors: Vec<DegradationScenario>,
    },
}

impl DegradationScenario {
    /// The parameter's value at cycle `t` given its initial value `h0`.
    pub fn value(&self, h0: f64, t: f64) -> f64 {
        match self {
            Self::Linear { slope, onset } => h0 + slope * (t - onset).max(0.0),
            Self::Exponential { rate, onset } => h0 * (rate * (t - onset).max(0.0)).exp(),
            Self::DoubleExponential { b1, b2, b3, b4 } => b1 * (b2 * t).exp() + b3 * (b4 * t).exp(),
            Self::Sum { terms } => h0 + terms.iter().map(|s| s.value(h0, t) - h0).sum::<f64>(),
            Self::Product { factors } => {
                if h0 == 0.0 {
                    return 0.0;
                }
                h0 * factors.iter().map(|s| s.value(h0, t) / h0).product::<f64>()
            }
        }
    }

    /// Checks that every number is finite.
    ///
    /// # Errors
    /// A description of the first non-finite number.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} must be finite, got {v}"))
            }
        };
        match self {
            Self::Linear { slope, onset } => finite("slope", *slope).and(finite("onset", *onset)),
            Self::Exponential { rate, onset } => finite("rate", *rate).and(finite("onset", *onset)),
            Self::DoubleExponential { b1, b2, b3, b4 } => finite("b1", *b1)
                .and(finite("b2", *b2))
                .and(finite("b3", *b3))
                .and(finite("b4", *b4)),
            Self::Sum { terms: list } | Self::Product { factors: list } => {
                list.iter().try_for_each(Self::validate)
            }
        }
    }
}

/// Standard deviations of the measurement noise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NoiseStd {
    /// Speed noise σ_ω (rad/s).
    pub speed: f64,
    /// Current noise σ_i (A).
    pub current: f64,
}

impl Default for NoiseStd {
    /// The paper's Sect. 3 values: 0.1 rad/s and 0.01 A (standard deviations).
    fn default() -> Self {
        Self {
            speed: 0.1,
            current: 0.01,
        }
    }
}

/// The true health of cycle `t`: the model's values with each scenario applied.
pub fn health_at(
    model: &MotorParams,
    degradation: &BTreeMap<HealthParameter, DegradationScenario>,
    t: f64,
) -> MotorParams {
    let mut p = *model;
    for (param, scenario) in degradation {
        p.set(*param, scenario.value(model.get(*param), t));
    }
    p
}

/// One simulated cycle: its index, true parameters and measured samples.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulatedCycle {
    /// Cycle index t.
    pub cycle: u32,
    /// The true parameters during the cycle.
    pub truth: MotorParams,
    /// Measured data (noisy speed and current, commanded voltage).
    pub data: Trajectory,
}

/// Simulates cycle `t` with noise from stream `t` of `seed`.
pub fn simulate_noisy_cycle(
    truth: &MotorParams,
    cycle: &CycleConfig,
    integrator: Integrator,
    noise: NoiseStd,
    seed: u64,
    t: u32,
) -> Trajectory {
    let mut data = simulate_cycle(truth, cycle, integrator);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(u64::from(t));
    for (w, i) in data.speed.iter_mut().zip(data.current.iter_mut()) {
        let e_w: f64 = StandardNormal.sample(&mut rng);
        let e_i: f64 = StandardNormal.sample(&mut rng);
        *w += noise.speed * e_w;
        *i += noise.current * e_i;
    }
    data
}

/// Simulates cycles `0..cycles` under `degradation`.
pub fn simulate_cycles(
    model: &MotorParams,
    degradation: &BTreeMap<HealthParameter, DegradationScenario>,
    cycle: &CycleConfig,
    integrator: Integrator,
    noise: NoiseStd,
    seed: u64,
    cycles: u32,
) -> Vec<SimulatedCycle> {
    (0..cycles)
        .map(|t| {
            let truth = health_at(model, degradation, f64::from(t));
            SimulatedCycle {
                cycle: t,
                truth,
                data: simulate_noisy_cycle(&truth, cycle, integrator, noise, seed, t),
            }
        })
        .collect()
}

/// The paper's three Sect. 3 cases: 1 magnet (k_T linear), 2 bearing (T_L exponential,
/// β₂ = 3.3e-3), 3 both (β₂ = 3.9e-3).
///
/// # Panics
/// If `case` is not 1, 2 or 3.
pub fn paper_case(case: u8) -> BTreeMap<HealthParameter, DegradationScenario> {
    let kt = (
        HealthParameter::TorqueConstant,
        DegradationScenario::Linear {
            slope: -5.7974e-4,
            onset: 0.0,
        },
    );
    let tl = |rate| {
        (
            HealthParameter::LoadTorque,
            DegradationScenario::Exponential { rate, onset: 0.0 },
        )
    };
    match case {
        1 => BTreeMap::from([kt]),
        2 => BTreeMap::from([tl(3.3e-3)]),
        3 => BTreeMap::from([kt, tl(3.9e-3)]),
        _ => panic!("the paper has cases 1, 2 and 3"),
    }
}

#[cfg(test)]
mod tests {
    use super::super::performance::{FailureCriterion, PeakMode, Performance, PerformanceModel};
    use super::*;

    fn true_eol(case: u8, integrator: Integrator, peak: PeakMode) -> u32 {
        let model = MotorParams::PAPER_SIMULATION;
        let perf = Performance::new(
            PerformanceModel::MaxOutputTorque { peak },
            CycleConfig::paper_simulation(),
            integrator,
        );
        let (_, thr) =
            perf.initial_and_threshold(&model, &FailureCriterion::FractionOfInitial(0.7));
        let deg = paper_case(case);
        (0..5000)
            .find(|&t| perf.evaluate(&health_at(&model, &deg, f64::from(t))) < thr)
            .unwrap()
    }

    // The true EOLs: the first cycle whose noise-free S falls below 0.7 S0. `tests/data/golden.py`
    // recomputes all of them with no code shared with the crate (its "exact" is RK4 under a
    // zero-order hold). The paper reads 683 and 617 for cases 1 and 2 off its figures.
    #[test]
    fn paper_sect3_true_eols_euler() {
        assert_eq!(true_eol(1, Integrator::Euler, PeakMode::Sampled), 682);
        assert_eq!(true_eol(2, Integrator::Euler, PeakMode::Sampled), 622);
        assert_eq!(true_eol(3, Integrator::Euler, PeakMode::Sampled), 364);
    }

    #[test]
    fn paper_sect3_true_eols_exact() {
        assert_eq!(true_eol(1, Integrator::Exact, PeakMode::Sampled), 722);
        assert_eq!(true_eol(2, Integrator::Exact, PeakMode::Sampled), 618);
        assert_eq!(true_eol(3, Integrator::Exact, PeakMode::Sampled), 370);
        assert_eq!(true_eol(1, Integrator::Exact, PeakMode::Continuous), 719);
        assert_eq!(true_eol(2, Integrator::Exact, PeakMode::Continuous), 617);
        assert_eq!(true_eol(3, Integrator::Exact, PeakMode::Continuous), 370);
    }

    /// Residuals (measured − noise-free) of speed and current of one simulated cycle.
    fn residuals(c: &SimulatedCycle, cycle: &CycleConfig) -> (Vec<f64>, Vec<f64>) {
        let clean = simulate_cycle(&c.truth, cycle, Integrator::Euler);
        let d = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(a, b)| a - b).collect::<Vec<_>>();
        (
            d(&c.data.speed, &clean.speed),
            d(&c.data.current, &clean.current),
        )
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    }

    fn correlation(a: &[f64], b: &[f64]) -> f64 {
        let dot = |x: &[f64], y: &[f64]| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>();
        dot(a, b) / (dot(a, a) * dot(b, b)).sqrt()
    }

    #[test]
    fn noise_is_seeded_per_cycle_and_has_the_stated_std() {
        let model = MotorParams::PAPER_SIMULATION;
        let cycle = CycleConfig::paper_simulation();
        let sim = |noise, cycles| {
            simulate_cycles(
                &model,
                &paper_case(3),
                &cycle,
                Integrator::Euler,
                noise,
                7,
                cycles,
            )
        };
        // Stream t of the seed: cycle 2 is the same whether 3 or 5 cycles are simulated.
        let a = sim(NoiseStd::default(), 3);
        let b = sim(NoiseStd::default(), 5);
        assert_eq!(a[2], b[2]);
        // Without noise the data are the noise-free simulation exactly.
        for c in &sim(
            NoiseStd {
                speed: 0.0,
                current: 0.0,
            },
            2,
        ) {
            let (w, i) = residuals(c, &cycle);
            assert!(w.iter().chain(&i).all(|e| *e == 0.0), "cycle {}", c.cycle);
        }
        // Bounds from the statistics of n i.i.d. N(0, σ²) residuals: the RMS has relative
        // standard error 1/√(2n), a sample correlation of independent series has standard error
        // 1/√n. Every bound is 4 standard errors (a false failure has probability < 1e-4 each).
        // A std that is not the paper's default (0.1, 0.01) checks the scaling, not a constant.
        for noise in [
            NoiseStd::default(),
            NoiseStd {
                speed: 0.3,
                current: 0.002,
            },
        ] {
            let cycles = b.len();
            let data = sim(noise, cycles as u32);
            let res: Vec<_> = data.iter().map(|c| residuals(c, &cycle)).collect();
            let n = res[0].0.len() as f64;
            let per_cycle = 4.0 / (2.0 * n).sqrt();
            let pooled = 4.0 / (2.0 * n * cycles as f64).sqrt();
            let (mut all_w, mut all_i) = (vec![], vec![]);
            for (t, (w, i)) in res.iter().enumerate() {
                let (sw, si) = (rms(w), rms(i));
                assert!(
                    (sw / noise.speed - 1.0).abs() < per_cycle,
                    "cycle {t}: speed noise std {sw} vs {}",
                    noise.speed
                );
                assert!(
                    (si / noise.current - 1.0).abs() < per_cycle,
                    "cycle {t}: current noise std {si} vs {}",
                    noise.current
                );
                // Speed and current noise are independent of each other...
                let r = correlation(w, i);
                assert!(r.abs() < 4.0 / n.sqrt(), "cycle {t}: corr(ω, i) = {r}");
                all_w.extend_from_slice(w);
                all_i.extend_from_slice(i);
            }
            // ... and of the next cycle's (each cycle has its own stream).
            for t in 1..cycles {
                let r = correlation(&res[t - 1].0, &res[t].0);
                assert!(r.abs() < 4.0 / n.sqrt(), "corr(ω_{}, ω_{t}) = {r}", t - 1);
            }
            assert!((rms(&all_w) / noise.speed - 1.0).abs() < pooled);
            assert!((rms(&all_i) / noise.current - 1.0).abs() < pooled);
        }
    }

    #[test]
    fn scenario_shapes() {
        let s = DegradationScenario::Linear {
            slope: -1.0,
            onset: 10.0,
        };
        assert_eq!(s.value(5.0, 3.0), 5.0);
        assert_eq!(s.value(5.0, 12.0), 3.0);
        let sum = DegradationScenario::Sum {
            terms: vec![
                s,
                DegradationScenario::Linear {
                    slope: 2.0,
                    onset: 0.0,
                },
            ],
        };
        assert_eq!(sum.value(5.0, 12.0), 5.0 - 2.0 + 24.0);
        let json = r#"{"kind": "exponential", "rate": 3.9e-3}"#;
        let e: DegradationScenario = serde_json::from_str(json).unwrap();
        assert!((e.value(0.05, 100.0) - 0.05 * 0.39f64.exp()).abs() < 1e-12);
    }
}
