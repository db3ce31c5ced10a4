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
        for seed in 0..20 {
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
        assert!(kt.mean.abs() <= 0.0015, "k_T bias {}", kt.mean);
        assert!(tl.mean.abs() <= 0.001, "T_L bias {}", tl.mean);
        // Cramér-Rao: about 0.0012 (k_T) and 0.0006 (T_L) for data up to 1.5 s.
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
    // The document claims noise 10x smaller than the data have; the adaptive filter re-learns R.
    let mut adaptive = spec();
    adaptive.measurement_noise_std = NoiseStd {
        speed: 0.01,
        current: 0.001,
    };
    adaptive.estimator.kind = motor_phm::core::spec::EstimatorKind::AdaptiveEkf;
    adaptive.estimator.estimate_at = Some(3.0);
    let truth = health_at(&MotorParams::PAPER_SIMULATION, &paper_case(3), 200.0);
    let cycle = CycleConfig::paper_simulation();
    let mut err = vec![];
    for seed in 0..10 {
        let data = simulate_noisy_cycle(
            &truth,
            &cycle,
            Integrator::Euler,
            NoiseStd::default(),
            seed,
            200,
        );
        let e = estimate_cycle(&adaptive, &CycleData::from_trajectory(&data)).unwrap();
        err.push(e.health[&HealthParameter::TorqueConstant].mean - truth.torque_constant);
    }
    let s = stats(&err);
    eprintln!("adaptive k_T bias {:.2e} spread {:.2e}", s.mean, s.std);
    assert!(
        s.mean.abs() < 0.002 && s.std < 0.005,
        "adaptive k_T bias {} spread {}",
        s.mean,
        s.std
    );
}
