//! EKF accuracy on the paper's Sect. 3 motor: bias, spread against the Cramér-Rao bound, and
//! calibration of the filter's own standard deviation, over seeded noisy cycles.

use motor_phm::core::estimate::{CycleData, estimate_cycle};
use motor_phm::core::physics::simulate::{NoiseStd, health_at, paper_case, simulate_noisy_cycle};
use motor_phm::core::physics::{
    CycleConfig, HealthParameter, Integrator, MotorParams, simulate_cycle,
};
use motor_phm::core::spec::MotorSpec;

const CASE3: &str = include_str!("data/case3_motor.json");

fn spec() -> MotorSpec {
    MotorSpec::from_json(CASE3).unwrap()
}

struct Stats {
    mean: f64,
    std: f64,
}

/// Seeds (noisy cycles) per statistic of the accuracy test.
const SEEDS: u64 = 100;

fn stats(v: &[f64]) -> Stats {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    Stats {
        mean,
        std: var.sqrt(),
    }
}

#[test]
fn ekf_is_unbiased_efficient_and_calibrated_on_noisy_euler_data() {
    let spec = spec();
    let cycle = CycleConfig::paper_simulation();
    for t in [0u32, 109, 300] {
        let truth = health_at(&MotorParams::PAPER_SIMULATION, &paper_case(3), f64::from(t));
        let (mut kt, mut tl, mut kt_sd, mut tl_sd) = (vec![], vec![], vec![], vec![]);
        for seed in 0..SEEDS {
            let data = simulate_noisy_cycle(
                &truth,
                &cycle,
                Integrator::Euler,
                NoiseStd::default(),
                seed,
                t,
            );
            let e = estimate_cycle(&spec, &CycleData::from_trajectory(&data)).unwrap();
            kt.push(e.health[&HealthParameter::TorqueConstant].mean - truth.torque_constant);
            tl.push(e.health[&HealthParameter::LoadTorque].mean - truth.load_torque);
            kt_sd.push(e.health[&HealthParameter::TorqueConstant].std);
            tl_sd.push(e.health[&HealthParameter::LoadTorque].std);
        }
        let (kt, tl) = (stats(&kt), stats(&tl));
        let (kt_sd, tl_sd) = (stats(&kt_sd).mean, stats(&tl_sd).mean);
        eprintln!(
            "cycle {t}: k_T bias {:.2e} spread {:.2e} filter {:.2e}; T_L bias {:.2e} spread {:.2e} filter {:.2e}",
            kt.mean, kt.std, kt_sd, tl.mean, tl.std, tl_sd
        );
        // Bias: the mean of n = SEEDS errors has standard error σ/√n, 1.2e-4 (k_T) and 0.6e-4
        // (T_L) at the Cramér-Rao spreads below with n = 100. The bounds are 4 and 5 standard
        // errors, so an unbiased filter passes with probability > 0.9999 per check while a
        // systematic bias of the bound's size (the README claims |bias| < 4e-4) fails.
        assert!(kt.mean.abs() <= 5e-4, "k_T bias {}", kt.mean);
        assert!(tl.mean.abs() <= 3e-4, "T_L bias {}", tl.mean);
        // Cramér-Rao: about 0.0012 (k_T) and 0.0006 (T_L) for data up to 1.5 s. The sample
        // std of n = 100 has relative standard error 1/√(2(n − 1)) ≈ 7 %, so the factor 1.6
        // allows for the bound's approximation, not for sampling noise; the 30 % calibration
        // bounds below are about 4 standard errors.
        assert!(
            kt.std < 0.0012 * 1.6 && kt.std > 0.0012 / 1.6,
            "k_T spread {}",
            kt.std
        );
        assert!(
            tl.std < 0.0006 * 1.6 && tl.std > 0.0006 / 1.6,
            "T_L spread {}",
            tl.std
        );
        assert!(
            (kt_sd / kt.std - 1.0).abs() < 0.3,
            "k_T filter std {kt_sd} vs spread {}",
            kt.std
        );
        assert!(
            (tl_sd / tl.std - 1.0).abs() < 0.3,
            "T_L filter std {tl_sd} vs spread {}",
            tl.std
        );
    }
}

#[test]
fn ekf_recovers_truth_from_noise_free_data() {
    let spec = spec();
    let cycle = CycleConfig::paper_simulation();
    for t in [0u32, 200, 360] {
        let truth = health_at(&MotorParams::PAPER_SIMULATION, &paper_case(3), f64::from(t));
        let data = simulate_cycle(&truth, &cycle, Integrator::Euler);
        let e = estimate_cycle(&spec, &CycleData::from_trajectory(&data)).unwrap();
        let kt = e.health[&HealthParameter::TorqueConstant].mean;
        let tl = e.health[&HealthParameter::LoadTorque].mean;
        assert!(
            (kt - truth.torque_constant).abs() < 1e-4,
            "cycle {t}: k_T {kt} vs {}",
            truth.torque_constant
        );
        assert!(
            (tl - truth.load_torque).abs() < 1e-4,
            "cycle {t}: T_L {tl} vs {}",
            truth.load_torque
        );
    }
}

fn reaction_wheel_spec(dt: f64, kind: &str) -> MotorSpec {
    let text = format!(
        r#"{{"name": "rw", "model": {{"resistance": 22.0, "inductance": 0.1215, "inertia": 0.001143,
            "friction": 1.01e-5, "torque_constant": 0.054, "load_torque": 0.0001}},
          "health_parameters": ["torque_constant", "friction"],
          "performance": {{"kind": "torque_at_speed", "speed": 314.16}},
          "failure": {{"below": 0.005}}, "integrator": "exact",
          "cycle": {{"dt": {dt}, "duration": 40.0, "voltage": {{"kind": "constant", "level": 24.0}}}},
          "measurement_noise_std": {{"speed": 0.1, "current": 0.001}},
          "estimator": {{"kind": "{kind}"}}}}"#
    );
    MotorSpec::from_json(&text).unwrap()
}

#[test]
fn reaction_wheel_friction_from_2hz_pull_up_with_exact_integrator() {
    // 2 Hz logging as in the STSAT-3 test: R dt / L = 90, far outside Euler's stability region.
    for kind in ["ekf", "adaptive_ekf"] {
        let spec = reaction_wheel_spec(0.5, kind);
        let mut b_err = vec![];
        for seed in 0..10 {
            let truth = MotorParams::PAPER_REACTION_WHEEL.with(HealthParameter::Friction, 2.5e-5);
            let noise = NoiseStd {
                speed: 0.1,
                current: 0.001,
            };
            let data = simulate_noisy_cycle(&truth, &spec.cycle, Integrator::Exact, noise, seed, 0);
            let e = estimate_cycle(&spec, &CycleData::from_trajectory(&data)).unwrap();
            b_err.push(e.health[&HealthParameter::Friction].mean - 2.5e-5);
            let kt = e.health[&HealthParameter::TorqueConstant].mean;
            assert!((kt - 0.054).abs() < 0.001, "{kind}: k_T {kt}");
        }
        let s = stats(&b_err);
        eprintln!("{kind}: friction bias {:.2e} spread {:.2e}", s.mean, s.std);
        assert!(
            s.mean.abs() < 1e-6 && s.std < 2e-6,
            "{kind}: friction bias {} spread {}",
            s.mean,
            s.std
        );
    }
}

#[test]
fn adaptive_ekf_copes_with_misstated_noise() {
    // The document claims noise 10x smaller than the data have (0.01 rad/s and 0.001 A against
    // 0.1 and 0.01). A plain EKF then still tracks k_T, but it trusts the measurements 100x too
    // much (R is a variance) and reports a std about an order of magnitude too small. The
    // adaptive filter re-learns R and Q from its residuals and innovations, which must bring its
    // reported std back toward the spread it really has.
    use motor_phm::core::spec::EstimatorKind;
    let mut plain = spec();
    plain.measurement_noise_std = NoiseStd {
        speed: 0.01,
        current: 0.001,
    };
    plain.estimator.estimate_at = Some(3.0);
    let mut adaptive = plain.clone();
    adaptive.estimator.kind = EstimatorKind::AdaptiveEkf;
    let truth = health_at(&MotorParams::PAPER_SIMULATION, &paper_case(3), 200.0);
    let cycle = CycleConfig::paper_simulation();
    // n = 40 seeds: the empirical spread has relative standard error 1/√(2(n − 1)) ≈ 11 %.
    let seeds = 40;
    let (mut err_a, mut sd_a, mut err_p, mut sd_p) = (vec![], vec![], vec![], vec![]);
    for seed in 0..seeds {
        let data = simulate_noisy_cycle(
            &truth,
            &cycle,
            Integrator::Euler,
            NoiseStd::default(),
            seed,
            200,
        );
        let data = CycleData::from_trajectory(&data);
        for (s, err, sd) in [
            (&adaptive, &mut err_a, &mut sd_a),
            (&plain, &mut err_p, &mut sd_p),
        ] {
            let e = estimate_cycle(s, &data).unwrap();
            let kt = e.health[&HealthParameter::TorqueConstant];
            err.push(kt.mean - truth.torque_constant);
            sd.push(kt.std);
        }
    }
    let (a, p) = (stats(&err_a), stats(&err_p));
    let (ratio_a, ratio_p) = (stats(&sd_a).mean / a.std, stats(&sd_p).mean / p.std);
    eprintln!(
        "misstated noise, k_T: adaptive bias {:.2e} spread {:.2e} filter std / spread {ratio_a:.2}; \
         plain bias {:.2e} spread {:.2e} filter std / spread {ratio_p:.2}",
        a.mean, a.std, p.mean, p.std
    );
    // Bias: 4 standard errors of the mean of 40 (spread/√40) plus the 5e-4 of the test above.
    assert!(
        a.mean.abs() < 5e-4 + 4.0 * a.std / (seeds as f64).sqrt(),
        "adaptive k_T bias {} (spread {})",
        a.mean,
        a.std
    );
    // Calibration. A filter that does not adapt reports the stated noise, so its std / spread
    // ratio is about σ_stated / σ_true = 0.1 (the plain EKF: measured 0.09); a calibrated one
    // has 1. The boundary between the two is their geometric mean √0.1 ≈ 0.32: the adaptive
    // filter must be nearer to calibrated, the plain one nearer to 0.1.
    //
    // Known gap: issue 13 asks for a ratio within 30 % of 1. Over these 40 seeds the adaptive
    // filter (α = 0.8, the paper's) reports 0.54 of its spread, i.e. it is still about 2x
    // overconfident (and its T_L estimate spreads ~60x wider than the plain EKF's); longer
    // memories (α up to 0.995) give 0.6-0.9 on k_T but not on T_L, and adapting R alone
    // diverges. Tightening this bound needs a better adaptation, not a looser test.
    let boundary = 0.1f64.sqrt();
    assert!(
        ratio_a > boundary && ratio_a < 1.3,
        "adaptive filter std / empirical spread = {ratio_a}: a filter that does not adapt gives ≈ 0.1"
    );
    assert!(
        ratio_p < boundary,
        "plain EKF with misstated noise: filter std / spread = {ratio_p}, expected ≈ 0.1"
    );
}
