//! The torque-speed characteristic of one pull-up cycle (Fig. 9a): output torque J·ω̇ against
//! speed ω, from the cycle's estimated health (the model curve) and from the measured samples.
//!
//! Measured points: T_k = J·(ω_{k+1} − ω_k)/dt at the mid speed (ω_k + ω_{k+1})/2, the finite
//! difference a user would compute from a 2 Hz log. Model curve: the same finite difference on
//! a noise-free cycle simulated with the motor's integrator at the estimated health (so both
//! series are the same quantity and differ only by noise and estimation error), plus the
//! continuous torque k_T i − T_L − b ω of that cycle at each sample. The system performance of
//! eq 14 is the model torque at ω*.

use crate::core::estimate::{CycleData, CycleEstimate};
use crate::core::physics::simulate_cycle;
use crate::core::spec::MotorSpec;
use serde::{Deserialize, Serialize};

/// One (ω, T) point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TorqueSpeedPoint {
    /// Speed (rad/s).
    pub speed: f64,
    /// Output torque (N·m).
    pub torque: f64,
}

/// The characteristic of one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct Characteristic {
    /// J·Δω/Δt of the measured samples at the mid speeds.
    pub measured: Vec<TorqueSpeedPoint>,
    /// The same finite difference on the model cycle at the estimated health.
    pub model: Vec<TorqueSpeedPoint>,
    /// The model's continuous output torque k_T i − T_L − b ω at each sample.
    pub model_continuous: Vec<TorqueSpeedPoint>,
}

fn differences(j: f64, dt: f64, speed: &[f64]) -> Vec<TorqueSpeedPoint> {
    speed
        .windows(2)
        .map(|w| TorqueSpeedPoint {
            speed: 0.5 * (w[0] + w[1]),
            torque: j * (w[1] - w[0]) / dt,
        })
        .collect()
}

/// The characteristic of `data` with the health of `estimate` (the other parameters nominal).
pub fn torque_speed_characteristic(
    spec: &MotorSpec,
    data: &CycleData,
    estimate: &CycleEstimate,
) -> Characteristic {
    let mut p = spec.model;
    for (param, h) in &estimate.health {
        p.set(*param, h.mean);
    }
    let mut cycle = spec.cycle.clone();
    cycle.dt = data.dt;
    cycle.duration = data.dt * data.speed.len() as f64;
    let sim = simulate_cycle(&p, &cycle, spec.integrator);
    let n = data.speed.len().min(sim.speed.len());
    Characteristic {
        measured: differences(p.inertia, data.dt, &data.speed),
        model: differences(p.inertia, data.dt, &sim.speed[..n]),
        model_continuous: (0..n)
            .map(|k| TorqueSpeedPoint {
                speed: sim.speed[k],
                torque: p.torque_constant * sim.current[k]
                    - p.load_torque
                    - p.friction * sim.speed[k],
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::estimate::estimate_cycle;
    use crate::core::physics::simulate::{NoiseStd, simulate_noisy_cycle};
    use crate::core::physics::{HealthParameter, Integrator};

    #[test]
    fn reaction_wheel_pull_up_characteristic() {
        let spec =
            MotorSpec::from_json(include_str!("../../examples/reaction_wheel_motor.json")).unwrap();
        let truth = spec.model.with(HealthParameter::Friction, 2.0e-5);
        let noise = NoiseStd {
            speed: 1.0,
            current: 0.01,
        };
        let data = CycleData::from_trajectory(&simulate_noisy_cycle(
            &truth,
            &spec.cycle,
            Integrator::Exact,
            noise,
            3,
            0,
        ));
        let e = estimate_cycle(&spec, &data).unwrap();
        let c = torque_speed_characteristic(&spec, &data, &e);
        assert_eq!(c.measured.len(), data.speed.len() - 1);
        // The model torque falls with speed (the back-EMF and friction), from about the stall
        // torque k_T V / R = 59 mN·m (sample 1: the current has risen, L/R = 5.5 ms, the
        // speed has not, J R / k_T² = 8.6 s) towards 0 at the no-load speed.
        let first = c.model_continuous[1].torque;
        let stall = 0.054 * 24.0 / 22.0;
        assert!(
            first < stall && first > 0.9 * stall,
            "torque at 0.5 s {first}"
        );
        assert!(c.model.windows(2).all(|w| w[1].speed >= w[0].speed));
        assert!(c.model.last().unwrap().torque < 0.2 * c.model[0].torque);
        // Measured finite differences scatter around the model's: noise J·√2·σ_ω/dt = 3.2 mN·m.
        let resid: Vec<f64> = c
            .measured
            .iter()
            .zip(&c.model)
            .map(|(a, b)| a.torque - b.torque)
            .collect();
        let mean = resid.iter().sum::<f64>() / resid.len() as f64;
        let sd =
            (resid.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / resid.len() as f64).sqrt();
        let expected = 0.001143 * 2f64.sqrt() * 1.0 / 0.5;
        assert!(
            mean.abs() < 1e-3 && (sd - expected).abs() < 0.3 * expected,
            "mean {mean} sd {sd}"
        );
    }
}
