//! Quadcopter hover pipeline (Sect. 5.3.1-5.3.2).
//!
//! 1. A linear KF per axis estimates the generalised force u ∈ {u_z, u_φ, u_θ, u_ψ} from the
//!    logged pose and its rate, with u as a random-walk state in the hover dynamics (eq 19):
//!    `p' = p + v dt + ½ (u/m − g) dt²`, `v' = v + (u/m − g) dt`, `u' = u` (m → J_x, J_y, J_z
//!    and g → 0 for the three rotations).
//! 2. The motor mixer (eq 20) turns the forces into four rotor speeds.
//! 3. A per-motor EKF on [ω, i, b] with the rotor speed as measurement and the logged motor
//!    voltage as input estimates the friction b; the max thrust is c·ω_ss(b, V_max)² (eq 21).

use super::MeanStd;
use super::ekf::{self, FilterError, GaussianState, Model};
use super::motor::MotorFilter;
use crate::core::physics::quadcopter::{Airframe, GRAVITY, thrust};
use crate::core::physics::{HealthParameter, Integrator, MotorParams};
use nalgebra::{SMatrix, SVector};

/// Flight data logged during a hover.
#[derive(Clone, Debug, PartialEq)]
pub struct HoverLog {
    /// Sample period (s).
    pub dt: f64,
    /// [z (m), φ, θ, ψ (rad)] per sample.
    pub pose: Vec<[f64; 4]>,
    /// [ż (m/s), φ̇, θ̇, ψ̇ (rad/s)] per sample.
    pub rates: Vec<[f64; 4]>,
    /// Voltage applied to each of the four motors per sample (V).
    pub motor_voltage: Vec<[f64; 4]>,
}

/// Noise settings of the two filters (defaults: the paper's Sect. 5.4.1 values).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HoverSettings {
    /// Process-noise std of the force KF (0.1).
    pub force_process_std: f64,
    /// Measurement-noise std of the force KF on pose and rate (1e-5).
    pub force_measurement_std: f64,
    /// Process-noise std of the friction EKF (1e-13 on b; ω and i get the same).
    pub motor_process_std: f64,
    /// Measurement-noise std of the friction EKF on the rotor speed (1e-3 rad/s).
    pub motor_measurement_std: f64,
    /// Prior std of b at the start of the hover (default: 100 % of nominal).
    pub friction_prior_std: Option<f64>,
    /// Max input voltage for the max-thrust performance (V; 2.7 V in the paper).
    pub max_voltage: f64,
}

impl Default for HoverSettings {
    fn default() -> Self {
        Self {
            force_process_std: 0.1,
            force_measurement_std: 1e-5,
            motor_process_std: 1e-13,
            motor_measurement_std: 1e-3,
            friction_prior_std: None,
            max_voltage: 2.7,
        }
    }
}

/// Hover dynamics of one axis: state [p, v, u], measurement [p, v].
struct Axis {
    inertia: f64,
    gravity: f64,
    dt: f64,
}

impl Model<3, 2> for Axis {
    type Input = ();
    fn transition(&self, x: &SVector<f64, 3>, _: ()) -> SVector<f64, 3> {
        let a = x[2] / self.inertia - self.gravity;
        SVector::from([
            x[0] + x[1] * self.dt + 0.5 * a * self.dt * self.dt,
            x[1] + a * self.dt,
            x[2],
        ])
    }
    fn transition_jacobian(&self, _: &SVector<f64, 3>, _: ()) -> SMatrix<f64, 3, 3> {
        let (dt, m) = (self.dt, self.inertia);
        SMatrix::from_row_slice(&[1.0, dt, 0.5 * dt * dt / m, 0.0, 1.0, dt / m, 0.0, 0.0, 1.0])
    }
    fn measurement(&self, x: &SVector<f64, 3>) -> SVector<f64, 2> {
        SVector::from([x[0], x[1]])
    }
    fn measurement_jacobian(&self, _: &SVector<f64, 3>) -> SMatrix<f64, 2, 3> {
        SMatrix::from_row_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    }
}

/// Estimates the generalised forces [u_z, u_φ, u_θ, u_ψ] at every sample with the linear KF.
///
/// # Errors
/// [`FilterError`] if a filter step fails.
pub fn estimate_forces(
    airframe: &Airframe,
    log: &HoverLog,
    settings: &HoverSettings,
) -> Result<Vec<[f64; 4]>, FilterError> {
    let inertias = [
        airframe.mass,
        airframe.inertia_x,
        airframe.inertia_y,
        airframe.inertia_z,
    ];
    let mut out = vec![[0.0; 4]; log.pose.len()];
    for axis in 0..4 {
        let model = Axis {
            inertia: inertias[axis],
            gravity: if axis == 0 { GRAVITY } else { 0.0 },
            dt: log.dt,
        };
        let q = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::from([
            1e-12,
            1e-12,
            settings.force_process_std.powi(2) * log.dt,
        ]));
        let r = SMatrix::<f64, 2, 2>::identity() * settings.force_measurement_std.powi(2);
        // Prior on u: the hover force (weight) for z, zero moments; wide.
        let u0 = if axis == 0 {
            airframe.mass * GRAVITY
        } else {
            0.0
        };
        let mut state = GaussianState {
            mean: SVector::from([log.pose.first().map_or(0.0, |p| p[axis]), 0.0, u0]),
            covariance: SMatrix::from_diagonal(&SVector::from([
                1e-6,
                1e-6,
                (0.5 * airframe.mass * GRAVITY).powi(2),
            ])),
        };
        for (k, (pose, rate)) in log.pose.iter().zip(&log.rates).enumerate() {
            if k > 0 {
                state = ekf::predict(&model, &state, (), &q);
            }
            state = ekf::update(
                &model,
                &state,
                &SVector::from([pose[axis], rate[axis]]),
                &r,
                k,
            )?
            .0;
            out[k][axis] = state.mean[2];
        }
    }
    Ok(out)
}

/// The friction EKF of one rotor: [ω, i, b] with ω measured (exact integrator).
struct Rotor(MotorFilter<3>);

impl Model<3, 1> for Rotor {
    type Input = f64;
    fn transition(&self, x: &SVector<f64, 3>, v: f64) -> SVector<f64, 3> {
        SVector::from(self.0.transition(&(*x).into(), v).0)
    }
    fn transition_jacobian(&self, x: &SVector<f64, 3>, v: f64) -> SMatrix<f64, 3, 3> {
        let f = self.0.transition(&(*x).into(), v).1;
        SMatrix::from_fn(|r, c| f[r][c])
    }
    fn measurement(&self, x: &SVector<f64, 3>) -> SVector<f64, 1> {
        SVector::from([x[0]])
    }
    fn measurement_jacobian(&self, _: &SVector<f64, 3>) -> SMatrix<f64, 1, 3> {
        SMatrix::from_row_slice(&[1.0, 0.0, 0.0])
    }
}

/// The health of the four motors after one hover.
#[derive(Clone, Debug, PartialEq)]
pub struct HoverHealth {
    /// Mean generalised forces over the hover [u_z, u_φ, u_θ, u_ψ].
    pub mean_forces: [f64; 4],
    /// Mean rotor speeds from the mixer (rad/s).
    pub rotor_speed: [f64; 4],
    /// Friction estimate of each motor at the end of the hover.
    pub friction: [MeanStd; 4],
    /// Max thrust of each motor at the max voltage (N).
    pub max_thrust: [f64; 4],
}

/// Runs the whole pipeline on one hover log. `motor` holds the nominal parameters shared by
/// the four motors (b is the starting point of each friction EKF).
///
/// # Errors
/// [`FilterError`] if a filter step fails.
pub fn hover_health(
    airframe: &Airframe,
    motor: &MotorParams,
    log: &HoverLog,
    settings: &HoverSettings,
) -> Result<HoverHealth, FilterError> {
    let forces = estimate_forces(airframe, log, settings)?;
    let n = forces.len().max(1) as f64;
    let mut mean_forces = [0.0; 4];
    for f in &forces {
        for a in 0..4 {
            mean_forces[a] += f[a] / n;
        }
    }
    let speeds: Vec<[f64; 4]> = forces
        .iter()
        .map(|u| airframe.speeds_from_forces(*u))
        .collect();
    let mut rotor_speed = [0.0; 4];
    let mut friction = [MeanStd {
        mean: 0.0,
        std: 0.0,
    }; 4];
    let mut max_thrust = [0.0; 4];
    for j in 0..4 {
        rotor_speed[j] = speeds.iter().map(|s| s[j]).sum::<f64>() / n;
        let rotor = Rotor(MotorFilter::new(
            *motor,
            &[HealthParameter::Friction],
            log.dt,
            Integrator::Exact,
        ));
        let w0 = speeds.first().map_or(0.0, |s| s[j]);
        let v0 = log.motor_voltage.first().map_or(0.0, |v| v[j]);
        let i0 = (v0 - motor.torque_constant * w0) / motor.resistance;
        let b_std = settings
            .friction_prior_std
            .unwrap_or(motor.friction.abs().max(1e-12));
        let mut state = GaussianState {
            mean: SVector::from([w0, i0, motor.friction]),
            covariance: SMatrix::from_diagonal(&SVector::from([
                settings.motor_measurement_std.powi(2),
                1e-6,
                b_std * b_std,
            ])),
        };
        let q = SMatrix::<f64, 3, 3>::from_diagonal(&SVector::from([
            1e-6,
            1e-6,
            settings.motor_process_std.powi(2),
        ]));
        let r = SMatrix::<f64, 1, 1>::from_element(settings.motor_measurement_std.powi(2));
        for (k, s) in speeds.iter().enumerate() {
            if k > 0 {
                state = ekf::predict(&rotor, &state, log.motor_voltage[k - 1][j], &q);
            }
            state = ekf::update(&rotor, &state, &SVector::from([s[j]]), &r, k)?.0;
        }
        let b = state.mean[2];
        friction[j] = MeanStd {
            mean: b,
            std: state.covariance[(2, 2)].max(0.0).sqrt(),
        };
        let w_max = motor
            .with(HealthParameter::Friction, b)
            .steady_state(settings.max_voltage)[0]
            .max(0.0);
        max_thrust[j] = thrust(airframe.thrust_coefficient, w_max);
    }
    Ok(HoverHealth {
        mean_forces,
        rotor_speed,
        friction,
        max_thrust,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// An 8520-class coreless motor, chosen so that b = 3.31e-6 gives the paper's 2217 rad/s at
    /// 2.7 V (the paper does not print the motor's R, L, J, k_T).
    fn motor() -> MotorParams {
        let k = 5e-4;
        let b = 3.31e-6;
        let r = (k * 2.7 / 2217.0 - k * k) / b;
        MotorParams {
            resistance: r,
            inductance: 2e-5,
            inertia: 2e-8,
            friction: b,
            torque_constant: k,
            load_torque: 0.0,
        }
    }

    #[test]
    fn hover_pipeline_recovers_speeds_friction_and_max_thrust() {
        let airframe = Airframe::parrot_mambo();
        let nominal = motor();
        let w_ss = nominal.steady_state(2.7)[0];
        assert!((w_ss - 2217.0).abs() < 1e-6);
        assert!((thrust(airframe.thrust_coefficient, w_ss) - 0.232).abs() < 1e-9);
        // Four motors with different wear, all spinning at the hover speed: the controller
        // sets each voltage to the steady-state voltage of its own friction.
        let truth_b = [3.31e-6, 3.43e-6, 3.27e-6, 3.25e-6];
        let w_h = airframe.hover_speed();
        let volts: [f64; 4] = truth_b.map(|b| {
            w_h * (b * nominal.resistance + nominal.torque_constant.powi(2))
                / nominal.torque_constant
        });
        let dt = 0.005;
        let n = 2000;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let noise = Normal::new(0.0, 1e-5).unwrap();
        let log = HoverLog {
            dt,
            pose: (0..n)
                .map(|_| {
                    [
                        1.1 + noise.sample(&mut rng),
                        noise.sample(&mut rng),
                        noise.sample(&mut rng),
                        noise.sample(&mut rng),
                    ]
                })
                .collect(),
            rates: (0..n)
                .map(|_| std::array::from_fn(|_| noise.sample(&mut rng)))
                .collect(),
            motor_voltage: vec![volts; n],
        };
        let h = hover_health(&airframe, &nominal, &log, &HoverSettings::default()).unwrap();
        assert!(
            (h.mean_forces[0] - airframe.mass * GRAVITY).abs() < 1e-3 * airframe.mass * GRAVITY,
            "{:?}",
            h.mean_forces
        );
        for j in 0..4 {
            assert!(
                (h.rotor_speed[j] - w_h).abs() < 2.0,
                "rotor {j} speed {}",
                h.rotor_speed[j]
            );
            assert!(
                (h.friction[j].mean - truth_b[j]).abs() < 0.02 * truth_b[j],
                "rotor {j} b {:?} vs {}",
                h.friction[j],
                truth_b[j]
            );
            let w_max = nominal
                .with(HealthParameter::Friction, truth_b[j])
                .steady_state(2.7)[0];
            assert!(
                (h.max_thrust[j] - thrust(airframe.thrust_coefficient, w_max)).abs()
                    < 0.01 * h.max_thrust[j]
            );
        }
    }
}
