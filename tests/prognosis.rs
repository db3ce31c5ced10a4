//! System prognosis on the paper's Sect. 3 cases ("Must show" list of issue 3).
//!
//! Two data paths: synthetic per-cycle estimates (the true health of `simulate::health_at` plus
//! Gaussian noise with the EKF's spread at 1.5 s: 0.0012 on k_T, 0.0006 on T_L), which is fast
//! enough for the 50-seed coverage check, and the real EKF on simulated noisy cycles.

use motor_phm::core::degradation::Observation;
use motor_phm::core::physics::simulate::{health_at, paper_case};
use motor_phm::core::physics::{HealthParameter, MotorParams};
use motor_phm::core::prognosis::{Method, PrognosisOptions, PrognosisReport, ReplacementMode, prognose_observations};
use motor_phm::core::spec::MotorSpec;
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

const MOTOR: &str = r#"{"name": "sim",
 "model": {"resistance": 11.2, "inductance": 0.1215, "inertia": 0.022145,
           "friction": 0.002953, "torque_constant": 1.28, "load_torque": 0.05},
 "health_parameters": HP,
 "performance": {"kind": "max_output_torque"},
 "failure": {"fraction_of_initial": 0.7},
 "integrator": "euler",
 "cycle": {"dt": 0.005, "duration": 3.0, "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}},
 "measurement_noise_std": {"speed": 0.1, "current": 0.01}}"#;

fn spec(case: u8) -> MotorSpec {
    let hp = match case {
        1 => r#"["torque_constant"]"#,
        2 => r#"["load_torque"]"#,
        _ => r#"["torque_constant", "load_torque"]"#,
    };
    MotorSpec::from_json(&MOTOR.replace("HP", hp)).unwrap()
}

/// Synthetic EKF estimates of cycles 0..=last: truth plus N(0, σ) with correlation `rho`.
fn synthetic(case: u8, last: u32, seed: u64, rho: f64) -> Vec<Observation> {
    let s = spec(case);
    let deg = paper_case(case);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..=last)
        .map(|k| {
            let truth = health_at(&MotorParams::PAPER_SIMULATION, &deg, f64::from(k));
            let a: f64 = StandardNormal.sample(&mut rng);
            let b: f64 = StandardNormal.sample(&mut rng);
            let noise = [a, rho * a + (1.0 - rho * rho).sqrt() * b];
            let values = s
                .health_parameters
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    let sd = if *p == HealthParameter::TorqueConstant { 0.0012 } else { 0.0006 };
                    truth.get(*p) + sd * noise[j]
                })
                .collect();
            Observation { cycle: k, values, covariance: None }
        })
        .collect()
}

fn run(case: u8, data: &[Observation], opts: &PrognosisOptions) -> PrognosisReport {
    prognose_observations(&spec(case), data, opts, &|_| true).unwrap().report
}

#[test]
fn case3_synthetic_estimates_print() {
    let data = synthetic(3, 109, 1, 0.0);
    let r = run(3, &data, &PrognosisOptions::default());
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
}
