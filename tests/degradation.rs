//! Particle filters and change detection on synthetic health series (issue 3 "Must show":
//! SKPF flags an acceleration within 20 cycles; RPF on the Sect. 5.4.2 thrust decay).

use motor_phm::core::degradation::particle::{
    ComponentPrior, ParticleFilter, ParticleOptions, PfKind,
};
use motor_phm::core::degradation::{ComponentModel, ModelKind, Observation, Prior};
use motor_phm::core::physics::HealthParameter;
use motor_phm::core::prognosis::{CycleInterval, component_crossings};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn obs(cycle: u32, v: f64) -> Observation {
    Observation {
        cycle,
        values: vec![v],
        covariance: None,
    }
}

/// A friction-like parameter, flat at 1.0 until cycle 100, then accelerating upward.
fn flat_then_accelerating(t: f64) -> f64 {
    if t <= 100.0 {
        1.0
    } else {
        1.0 + 0.002 * ((0.08 * (t - 100.0)).exp() - 1.0)
    }
}

fn run_filter(kind: PfKind, seed: u64) -> ParticleFilter {
    let comp = ComponentModel {
        parameter: HealthParameter::Friction,
        model: ModelKind::Linear,
    };
    let prior = ComponentPrior::default_for(&comp, 1.0);
    let opts = ParticleOptions {
        particles: 2000,
        seed,
        ..Default::default()
    };
    let mut pf = ParticleFilter::new(kind, vec![comp], vec![prior], opts).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.002).unwrap();
    for k in 0..=160u32 {
        pf.step(&obs(
            k,
            flat_then_accelerating(f64::from(k)) + noise.sample(&mut rng),
        ))
        .unwrap();
    }
    pf
}

#[test]
fn skpf_flags_the_change_within_20_cycles_and_adapts() {
    for seed in [1, 2, 3] {
        let pf = run_filter(PfKind::ShiftingKernel, seed);
        let first_after = pf.anomalies.iter().copied().find(|&c| c > 100);
        let before = pf.anomalies.iter().filter(|&&c| c <= 100).count();
        println!("seed {seed}: anomalies {:?}", pf.anomalies);
        let flagged = first_after.expect("no anomaly after the change");
        assert!(
            flagged <= 120,
            "seed {seed}: first flag at {flagged}, change at 100"
        );
        assert!(
            before <= 3,
            "seed {seed}: {before} false alarms on the flat part: {:?}",
            pf.anomalies
        );
        // The decision function is eq 18 and larger after the change than before it.
        let d = |range: std::ops::Range<u32>| {
            let v: Vec<f64> = pf
                .decision
                .iter()
                .filter(|p| range.contains(&p.cycle))
                .map(|p| p.value)
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        assert!(
            d(125..160) > d(50..100),
            "d_k does not rise after the change"
        );
        // Adapted: the state at cycle 160 tracks the truth far better than the plain RPF's.
        let rpf = run_filter(PfKind::Regularized, seed);
        let truth = flat_then_accelerating(160.0);
        let err_sk = (pf.current_state_mean().unwrap()[0] - truth).abs();
        let err_rpf = (rpf.current_state_mean().unwrap()[0] - truth).abs();
        println!("seed {seed}: |error| SKPF {err_sk:.5}, RPF {err_rpf:.5}");
        assert!(
            err_sk < 0.01,
            "seed {seed}: SKPF state error {err_sk} (noise σ 0.002)"
        );
        assert!(
            err_sk < err_rpf,
            "seed {seed}: SKPF {err_sk} vs RPF {err_rpf}"
        );
    }
}

/// Maximum thrust of the degrading quadcopter motor (Sect. 5.4.2 shape, eq 23): about 0.24 N,
/// flat, then decaying from about cycle 30; failure below the hover threshold 0.2224 N.
fn thrust(t: f64) -> f64 {
    -5e-5 * (0.12 * t).exp() + 0.24 * (-5e-4 * t).exp()
}

#[test]
fn rpf_double_exponential_thrust_brackets_the_true_crossing() {
    let threshold = 0.2224;
    let truth = (0..200u32)
        .find(|&t| thrust(f64::from(t)) < threshold)
        .unwrap();
    let comp = ComponentModel {
        parameter: HealthParameter::Friction,
        model: ModelKind::DoubleExponential,
    };
    let prior = ComponentPrior {
        nominal: 0.24,
        local: vec![
            Prior::Uniform {
                low: -2e-4,
                high: 0.0,
            },
            Prior::Uniform {
                low: 0.05,
                high: 0.2,
            },
            Prior::Uniform {
                low: 0.23,
                high: 0.25,
            },
            Prior::Uniform {
                low: -2e-3,
                high: 0.0,
            },
        ],
        fixed_level: true,
        noise_std: Prior::LogUniform {
            low: 1e-4,
            high: 1e-2,
        },
    };
    let mut covered = 0;
    for seed in 1..=5u64 {
        let opts = ParticleOptions {
            particles: 3000,
            seed,
            ..Default::default()
        };
        let mut pf =
            ParticleFilter::new(PfKind::Regularized, vec![comp], vec![prior.clone()], opts)
                .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.001).unwrap();
        for k in 0..=39u32 {
            pf.step(&obs(k, thrust(f64::from(k)) + noise.sample(&mut rng)))
                .unwrap();
        }
        let post = pf.posterior(3000).unwrap();
        // Thrust fails downward: sign −1.
        let eol = component_crossings(&post, 0, threshold, -1.0, 39, 500);
        let iv = CycleInterval::from_samples(&eol, 0.90);
        println!("seed {seed}: true crossing {truth}, predicted {iv:?}");
        covered += usize::from(iv.contains(truth));
        assert!(
            iv.median.unwrap().abs_diff(truth) <= 6,
            "seed {seed}: median {iv:?} vs {truth}"
        );
    }
    assert!(
        covered >= 4,
        "truth inside the 90 % interval in {covered}/5 runs"
    );
}
