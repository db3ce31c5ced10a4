//! The quadcopter of Sect. 5 as a product: a vehicle document, hover-flight records, the
//! per-flight online pipeline, a flight-log simulator and the offline prognosis per rotor and
//! for the vehicle.
//!
//! **Online, per flight** (Sect. 5.3.1-5.3.2, [`estimate_flight`]): stage 1 a linear KF per
//! axis for the generalised forces [u_z, u_φ, u_θ, u_ψ] from the logged pose and rates (eq 19);
//! the mixer inverse (eq 20) for the four rotor speeds; stage 2 a friction EKF per rotor on
//! [ω, i, b] with the logged motor voltage as input; each rotor's max thrust c·ω_ss(b, V_max)²
//! (eq 21), the paper's health indicator.
//!
//! **Thresholds** (eq 22): the hover requirement F_hov = m(g + a) + f_d, f_d = C_d ½ρv²A, and
//! per motor F_hov/4. With the paper's printed inputs that is 0.2133 N per motor; the paper
//! prints 0.2224 N, which its inputs do not give (its f_d = 0.0776 N does reproduce, so the gap
//! is in m(g + a)): `per_motor_threshold` overrides it. The vehicle fails when the sum of the
//! four max thrusts falls below F_hov (the criterion the paper states in words), a
//! [`SystemCriterion::SumBelow`] system of its four rotors.
//!
//! **Offline** ([`vehicle_prognosis`]): per rotor, the naive Bayes first prediction time on its
//! max-thrust series (Sect. 5.3.3); a rotor without one is healthy (its thrust is forecast flat
//! at its recent level). From the FPT the regularized PF with the eq-23 double exponential
//! (time counted from the FPT, the paper's uniform priors as [`paper_thrust_prior`], 3000
//! particles) gives the rotor's thrust trajectories; EOL when a trajectory falls below the
//! per-motor threshold, 90 % intervals. The vehicle EOL comes from the four rotors' samples
//! together through the sum criterion ([`crate::core::system`]).

use crate::core::degradation::fpt::{NaiveBayesOptions, first_prediction_time};
use crate::core::degradation::particle::{
    ComponentPrior, ParticleFilter, ParticleOptions, PfError, PfKind,
};
use crate::core::degradation::{ComponentModel, HealthPosterior, ModelKind, Observation, Prior};
use crate::core::estimate::hover::{HoverLog, HoverSettings, hover_health};
use crate::core::estimate::{FilterError, MeanStd};
use crate::core::physics::quadcopter::{Airframe, GRAVITY, TakeOff, thrust};
use crate::core::physics::simulate::DegradationScenario;
use crate::core::physics::{HealthParameter, MotorParams};
use crate::core::prognosis::CycleInterval;
use crate::core::spec::SpecError;
use crate::core::system::{self, Member, MemberForecast, SystemCriterion};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Take-off conditions of eq 22 (the mass is the airframe's).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TakeOffConditions {
    /// Take-off acceleration a (m/s²).
    pub acceleration: f64,
    /// Drag coefficient C_d.
    pub drag_coefficient: f64,
    /// Air density ρ (kg/m³).
    pub air_density: f64,
    /// Take-off speed v (m/s).
    pub speed: f64,
    /// Horizontal cross-section A (m²).
    pub area: f64,
}

/// Noise settings of the two online filters (defaults: the paper's Sect. 5.4.1 values).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct HoverEstimator {
    /// Process-noise std of the force KF (0.1).
    pub force_process_std: f64,
    /// Measurement-noise std of the force KF on pose and rates (1e-5).
    pub force_measurement_std: f64,
    /// Process-noise std of the friction EKF (1e-13).
    pub motor_process_std: f64,
    /// Measurement-noise std of the friction EKF on the rotor speed (1e-3 rad/s).
    pub motor_measurement_std: f64,
}

impl Default for HoverEstimator {
    fn default() -> Self {
        let d = HoverSettings::default();
        Self {
            force_process_std: d.force_process_std,
            force_measurement_std: d.force_measurement_std,
            motor_process_std: d.motor_process_std,
            motor_measurement_std: d.motor_measurement_std,
        }
    }
}

/// The vehicle document: airframe, the rotor motor, max voltage, take-off conditions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct VehicleSpec {
    /// Name.
    pub name: String,
    /// Mass, inertias, arm length, thrust and drag coefficients.
    pub airframe: Airframe,
    /// The rotor motor's nominal parameters (the 8520 coreless motor; b is each rotor's
    /// starting friction).
    pub motor: MotorParams,
    /// Max input voltage (V; 2.7 V for the Parrot Mambo).
    pub max_voltage: f64,
    /// Take-off conditions of eq 22.
    pub take_off: TakeOffConditions,
    /// Override of the per-motor threshold (N); default F_hov/4 from eq 22.
    #[serde(default)]
    pub per_motor_threshold: Option<f64>,
    /// Online filter settings.
    #[serde(default)]
    pub estimator: HoverEstimator,
}

impl VehicleSpec {
    /// Parses and validates a vehicle document.
    ///
    /// # Errors
    /// [`SpecError`] naming the field path.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: Self = serde_path_to_error::deserialize(de).map_err(|e| {
            SpecError::new(
                crate::core::spec::field_path(e.path()),
                e.into_inner().to_string(),
            )
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Checks every number.
    ///
    /// # Errors
    /// [`SpecError`] naming the field path.
    pub fn validate(&self) -> Result<(), SpecError> {
        if self.name.trim().is_empty() {
            return Err(SpecError::new("name", "must not be empty"));
        }
        let a = &self.airframe;
        for (f, v) in [
            ("airframe.mass", a.mass),
            ("airframe.inertia_x", a.inertia_x),
            ("airframe.inertia_y", a.inertia_y),
            ("airframe.inertia_z", a.inertia_z),
            ("airframe.arm_length", a.arm_length),
            ("airframe.thrust_coefficient", a.thrust_coefficient),
            ("airframe.drag_coefficient", a.drag_coefficient),
            ("max_voltage", self.max_voltage),
            (
                "estimator.force_process_std",
                self.estimator.force_process_std,
            ),
            (
                "estimator.force_measurement_std",
                self.estimator.force_measurement_std,
            ),
            (
                "estimator.motor_measurement_std",
                self.estimator.motor_measurement_std,
            ),
        ] {
            if !v.is_finite() || v <= 0.0 {
                return Err(SpecError::new(
                    f,
                    format!("must be a finite number > 0, got {v}"),
                ));
            }
        }
        let t = &self.take_off;
        for (f, v) in [
            ("take_off.acceleration", t.acceleration),
            ("take_off.drag_coefficient", t.drag_coefficient),
            ("take_off.air_density", t.air_density),
            ("take_off.speed", t.speed),
            ("take_off.area", t.area),
            (
                "estimator.motor_process_std",
                self.estimator.motor_process_std,
            ),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(SpecError::new(
                    f,
                    format!("must be a finite number ≥ 0, got {v}"),
                ));
            }
        }
        self.motor
            .validate()
            .map_err(|(f, r)| SpecError::new(format!("motor.{f}"), r))?;
        if let Some(v) = self.per_motor_threshold
            && (!v.is_finite() || v <= 0.0)
        {
            return Err(SpecError::new(
                "per_motor_threshold",
                format!("must be a finite number > 0, got {v}"),
            ));
        }
        let w = self.motor.steady_state(self.max_voltage)[0];
        if w.is_nan() || w <= self.airframe.hover_speed() {
            return Err(SpecError::new(
                "max_voltage",
                format!(
                    "the healthy rotor reaches {w:.1} rad/s at {} V, below the hover speed {:.1} rad/s: this vehicle cannot hover",
                    self.max_voltage,
                    self.airframe.hover_speed()
                ),
            ));
        }
        Ok(())
    }

    /// Eq 22's take-off for this airframe.
    pub fn take_off(&self) -> TakeOff {
        TakeOff {
            mass: self.airframe.mass,
            acceleration: self.take_off.acceleration,
            drag_coefficient: self.take_off.drag_coefficient,
            air_density: self.take_off.air_density,
            speed: self.take_off.speed,
            area: self.take_off.area,
        }
    }

    /// F_hov = m(g + a) + f_d (N): the vehicle's requirement on the sum of the max thrusts.
    pub fn hover_requirement(&self) -> f64 {
        self.take_off().hover_thrust()
    }

    /// The per-motor threshold (N): the override, else F_hov/4.
    pub fn per_motor_threshold(&self) -> f64 {
        self.per_motor_threshold
            .unwrap_or_else(|| self.take_off().per_motor_threshold())
    }

    /// Max thrust (N) of a rotor with friction `b` at the max voltage (eq 21).
    pub fn max_thrust(&self, b: f64) -> f64 {
        let w = self
            .motor
            .with(HealthParameter::Friction, b)
            .steady_state(self.max_voltage)[0]
            .max(0.0);
        thrust(self.airframe.thrust_coefficient, w)
    }

    fn hover_settings(&self) -> HoverSettings {
        HoverSettings {
            force_process_std: self.estimator.force_process_std,
            force_measurement_std: self.estimator.force_measurement_std,
            motor_process_std: self.estimator.motor_process_std,
            motor_measurement_std: self.estimator.motor_measurement_std,
            friction_prior_std: None,
            max_voltage: self.max_voltage,
        }
    }
}

/// The Parrot Mambo of Sect. 5 as a vehicle document. The 8520 motor's R, L, J, k_T are not
/// printed in the paper: k_T = 5e-4 N·m/A, L = 20 µH, J = 2e-8 kg·m² and R chosen so that
/// b = 3.31e-6 gives the paper's 2217 rad/s at 2.7 V.
pub const PARROT_MAMBO: &str = r#"{"name": "parrot-mambo",
 "airframe": {"mass": 0.063, "inertia_x": 5.82857e-5, "inertia_y": 7.16914e-5, "inertia_z": 1.0e-4,
              "arm_length": 0.0624, "thrust_coefficient": 4.720172e-8, "drag_coefficient": 1.0e-10},
 "motor": {"resistance": 0.10837, "inductance": 2e-5, "inertia": 2e-8, "friction": 3.31e-6,
           "torque_constant": 5e-4, "load_torque": 0.0},
 "max_voltage": 2.7,
 "take_off": {"acceleration": 2.5, "drag_coefficient": 0.0624, "air_density": 1.225, "speed": 2.5, "area": 0.325}}"#;

/// One hover flight: the flight log (pose and rates) and the motor control data (voltage per
/// motor), all at period `dt`. One flight is one cycle of the vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HoverFlight {
    /// Flight index (the vehicle's cycle).
    pub flight: u32,
    /// Sample period (s).
    pub dt: f64,
    /// Altitude z (m).
    pub altitude: Vec<f64>,
    /// Roll φ (rad).
    pub roll: Vec<f64>,
    /// Pitch θ (rad).
    pub pitch: Vec<f64>,
    /// Yaw ψ (rad).
    pub yaw: Vec<f64>,
    /// ż (m/s).
    pub altitude_rate: Vec<f64>,
    /// φ̇ (rad/s).
    pub roll_rate: Vec<f64>,
    /// θ̇ (rad/s).
    pub pitch_rate: Vec<f64>,
    /// ψ̇ (rad/s).
    pub yaw_rate: Vec<f64>,
    /// Voltage of motors 1-4 per sample (V).
    pub voltage: Vec<[f64; 4]>,
}

impl HoverFlight {
    /// Checks lengths and finiteness.
    ///
    /// # Errors
    /// [`SpecError`] naming the channel and sample.
    pub fn validate(&self) -> Result<(), SpecError> {
        if !self.dt.is_finite() || self.dt <= 0.0 {
            return Err(SpecError::new(
                "dt",
                format!("must be a finite number > 0, got {}", self.dt),
            ));
        }
        let n = self.altitude.len();
        if n < 10 {
            return Err(SpecError::new(
                "altitude",
                format!("needs at least 10 samples, got {n}"),
            ));
        }
        let chans: [(&str, &Vec<f64>); 8] = [
            ("altitude", &self.altitude),
            ("roll", &self.roll),
            ("pitch", &self.pitch),
            ("yaw", &self.yaw),
            ("altitude_rate", &self.altitude_rate),
            ("roll_rate", &self.roll_rate),
            ("pitch_rate", &self.pitch_rate),
            ("yaw_rate", &self.yaw_rate),
        ];
        for (name, v) in chans {
            if v.len() != n {
                return Err(SpecError::new(
                    name,
                    format!("has {} samples but altitude has {n}", v.len()),
                ));
            }
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(SpecError::new(
                    format!("{name}[{k}]"),
                    format!("must be finite, got {}", v[k]),
                ));
            }
        }
        if self.voltage.len() != n {
            return Err(SpecError::new(
                "voltage",
                format!("has {} samples but altitude has {n}", self.voltage.len()),
            ));
        }
        if let Some(k) = self
            .voltage
            .iter()
            .position(|v| v.iter().any(|x| !x.is_finite()))
        {
            return Err(SpecError::new(format!("voltage[{k}]"), "must be finite"));
        }
        Ok(())
    }

    /// The log in the hover pipeline's layout.
    pub fn log(&self) -> HoverLog {
        let n = self.altitude.len();
        HoverLog {
            dt: self.dt,
            pose: (0..n)
                .map(|k| [self.altitude[k], self.roll[k], self.pitch[k], self.yaw[k]])
                .collect(),
            rates: (0..n)
                .map(|k| {
                    [
                        self.altitude_rate[k],
                        self.roll_rate[k],
                        self.pitch_rate[k],
                        self.yaw_rate[k],
                    ]
                })
                .collect(),
            motor_voltage: self.voltage.clone(),
        }
    }
}

/// The online result of one flight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct FlightEstimate {
    /// Flight index.
    pub flight: u32,
    /// Mean generalised forces [u_z, u_φ, u_θ, u_ψ] (stage 1).
    pub mean_forces: [f64; 4],
    /// Mean rotor speeds from the mixer (rad/s).
    pub rotor_speed: [f64; 4],
    /// Friction of each rotor (stage 2).
    pub friction: [MeanStd; 4],
    /// Max thrust of each rotor at the max voltage (N, eq 21).
    pub max_thrust: [f64; 4],
    /// Σ max thrust (N).
    pub total_max_thrust: f64,
    /// The vehicle's hover requirement F_hov (N).
    pub hover_requirement: f64,
    /// The per-motor threshold (N).
    pub per_motor_threshold: f64,
}

/// Runs the online pipeline on one flight.
///
/// # Errors
/// [`FlightError`] for a bad record or a diverging filter.
pub fn estimate_flight(
    spec: &VehicleSpec,
    flight: &HoverFlight,
) -> Result<FlightEstimate, FlightError> {
    flight.validate().map_err(FlightError::Invalid)?;
    let h = hover_health(
        &spec.airframe,
        &spec.motor,
        &flight.log(),
        &spec.hover_settings(),
    )?;
    // Max thrust from the estimated friction through the vehicle's own motor model.
    let max_thrust = h.friction.map(|b| spec.max_thrust(b.mean));
    Ok(FlightEstimate {
        flight: flight.flight,
        mean_forces: h.mean_forces,
        rotor_speed: h.rotor_speed,
        friction: h.friction,
        max_thrust,
        total_max_thrust: max_thrust.iter().sum(),
        hover_requirement: spec.hover_requirement(),
        per_motor_threshold: spec.per_motor_threshold(),
    })
}

/// Why a flight could not be estimated.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FlightError {
    /// Bad record.
    #[error("{0}")]
    Invalid(SpecError),
    /// A filter diverged.
    #[error(transparent)]
    Filter(#[from] FilterError),
}

/// A simulated campaign of hover flights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleScenario {
    /// The vehicle.
    pub vehicle: VehicleSpec,
    /// Number of flights (0 … flights − 1).
    pub flights: u32,
    /// Seed of the sensor noise.
    pub seed: u64,
    /// Sample period of the logs (s).
    pub dt: f64,
    /// Hover duration (s).
    pub duration: f64,
    /// Target altitude (m).
    pub altitude: f64,
    /// Sensor noise std on the pose (m, rad) and on the rates (m/s, rad/s).
    pub pose_noise_std: f64,
    /// See `pose_noise_std`.
    pub rate_noise_std: f64,
    /// Flight-to-flight relative variation of each rotor's friction (std, e.g. 0.01 for the
    /// temperature of the day); 0 for none.
    #[serde(default)]
    pub friction_variation: f64,
    /// Friction of each rotor over the flights (absolute b, or relative to `vehicle.motor`'s
    /// b for `linear`/`exponential`); `null` keeps it at the nominal value.
    pub friction: [Option<DegradationScenario>; 4],
}

impl VehicleScenario {
    /// Parses and validates.
    ///
    /// # Errors
    /// [`SpecError`] naming the field.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let s: Self = serde_path_to_error::deserialize(de).map_err(|e| {
            SpecError::new(
                crate::core::spec::field_path(e.path()),
                e.into_inner().to_string(),
            )
        })?;
        s.vehicle
            .validate()
            .map_err(|e| SpecError::new(format!("vehicle.{}", e.field), e.reason))?;
        for (f, v) in [("dt", s.dt), ("duration", s.duration)] {
            if !v.is_finite() || v <= 0.0 {
                return Err(SpecError::new(
                    f,
                    format!("must be a finite number > 0, got {v}"),
                ));
            }
        }
        for (f, v) in [
            ("pose_noise_std", s.pose_noise_std),
            ("rate_noise_std", s.rate_noise_std),
            ("friction_variation", s.friction_variation),
            ("altitude", s.altitude),
        ] {
            if !v.is_finite() || v < 0.0 {
                return Err(SpecError::new(
                    f,
                    format!("must be a finite number ≥ 0, got {v}"),
                ));
            }
        }
        for (j, d) in s.friction.iter().enumerate() {
            if let Some(d) = d {
                d.validate()
                    .map_err(|r| SpecError::new(format!("friction[{j}]"), r))?;
            }
        }
        Ok(s)
    }

    /// True friction of rotor `j` at flight `t` (without the flight-to-flight variation).
    pub fn true_friction(&self, j: usize, t: u32) -> f64 {
        let b0 = self.vehicle.motor.friction;
        self.friction[j]
            .as_ref()
            .map_or(b0, |d| d.value(b0, f64::from(t)))
    }

    /// True max thrust of rotor `j` at flight `t` (N).
    pub fn true_max_thrust(&self, j: usize, t: u32) -> f64 {
        self.vehicle.max_thrust(self.true_friction(j, t))
    }
}

/// Simulates flight `t`: the controller holds the pose, so every rotor spins at the hover speed
/// and its voltage is the steady-state voltage of its own friction at that speed (from eqs 5-6
/// with ω̇ = i̇ = 0: V = ω_h (b R + k_T²)/k_T + T_L R/k_T); the log records the pose and rates
/// with sensor noise and the voltages. Noise from ChaCha8 stream t of the seed.
pub fn simulate_flight(s: &VehicleScenario, t: u32) -> HoverFlight {
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    rng.set_stream(u64::from(t));
    let m = &s.vehicle.motor;
    let w_h = s.vehicle.airframe.hover_speed();
    let volts: [f64; 4] = std::array::from_fn(|j| {
        let e: f64 = StandardNormal.sample(&mut rng);
        let b = s.true_friction(j, t) * (1.0 + s.friction_variation * e);
        w_h * (b * m.resistance + m.torque_constant.powi(2)) / m.torque_constant
            + m.load_torque * m.resistance / m.torque_constant
    });
    let n = (s.duration / s.dt).round().max(10.0) as usize;
    let mut noise = |sd: f64| -> Vec<f64> {
        (0..n)
            .map(|_| {
                let e: f64 = StandardNormal.sample(&mut rng);
                sd * e
            })
            .collect()
    };
    let altitude: Vec<f64> = noise(s.pose_noise_std)
        .iter()
        .map(|e| s.altitude + e)
        .collect();
    HoverFlight {
        flight: t,
        dt: s.dt,
        altitude,
        roll: noise(s.pose_noise_std),
        pitch: noise(s.pose_noise_std),
        yaw: noise(s.pose_noise_std),
        altitude_rate: noise(s.rate_noise_std),
        roll_rate: noise(s.rate_noise_std),
        pitch_rate: noise(s.rate_noise_std),
        yaw_rate: noise(s.rate_noise_std),
        voltage: vec![volts; n],
    }
}

/// The truth of a vehicle scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleTruth {
    /// Per rotor: first flight with max thrust below the per-motor threshold.
    pub rotor_eol: [Option<u32>; 4],
    /// First flight with Σ max thrust below F_hov.
    pub vehicle_eol: Option<u32>,
    /// The per-motor threshold (N).
    pub per_motor_threshold: f64,
    /// F_hov (N).
    pub hover_requirement: f64,
    /// Flights searched.
    pub horizon: u32,
}

/// The true EOLs of a scenario, searched over `horizon` flights.
pub fn vehicle_truth(s: &VehicleScenario, horizon: u32) -> VehicleTruth {
    let thr = s.vehicle.per_motor_threshold();
    let req = s.vehicle.hover_requirement();
    let rotor_eol = std::array::from_fn(|j| (0..horizon).find(|&t| s.true_max_thrust(j, t) < thr));
    let vehicle_eol =
        (0..horizon).find(|&t| (0..4).map(|j| s.true_max_thrust(j, t)).sum::<f64>() < req);
    VehicleTruth {
        rotor_eol,
        vehicle_eol,
        per_motor_threshold: thr,
        hover_requirement: req,
        horizon,
    }
}

/// The paper's Sect. 5.4.2 uniform priors for the eq-23 RPF on a rotor's max thrust, with the
/// time counted from the FPT: x0 ~ U(0.23, 0.25) is the thrust there, β₂ ~ U(0.10, 0.15),
/// β₃ ~ U(0.2, 0.3), β₄ ~ U(−0.1, 0), σ ~ U(0, 0.01). The particle holds β₁ = x0 − β₃ (eq 23
/// at t = 0), whose range is (−0.07, 0.05); the part above 0 is cut: with β₂ > 0 a positive β₁
/// is a max thrust that grows without bound, which a motor whose friction only wears up cannot
/// do (with it, ten noisy flights after the FPT leave half the cloud rising and the median EOL
/// beyond any horizon). σ's lower end is 1e-5 (a zero std has no likelihood).
pub fn paper_thrust_prior() -> ComponentPrior {
    ComponentPrior {
        nominal: 0.24,
        local: vec![
            Prior::Uniform {
                low: 0.23 - 0.3,
                high: 0.0,
            },
            Prior::Uniform {
                low: 0.10,
                high: 0.15,
            },
            Prior::Uniform {
                low: 0.2,
                high: 0.3,
            },
            Prior::Uniform {
                low: -0.1,
                high: 0.0,
            },
        ],
        fixed_level: true,
        noise_std: Prior::Uniform {
            low: 1e-5,
            high: 0.01,
        },
    }
}

/// Offline settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehiclePrognosisOptions {
    /// The flight the prognosis is made at (default: the last one).
    pub current_flight: Option<u32>,
    /// Particles per rotor (3000, as the paper).
    pub particles: usize,
    /// Interval level (0.9, as Fig. 14).
    pub interval: f64,
    /// Seed.
    pub seed: u64,
    /// Flights searched beyond the current one (default 500).
    pub horizon: u32,
    /// The eq-23 prior (default: [`paper_thrust_prior`]).
    pub prior: Option<ComponentPrior>,
    /// FPT classifier settings.
    pub fpt: NaiveBayesOptions,
}

impl Default for VehiclePrognosisOptions {
    fn default() -> Self {
        Self {
            current_flight: None,
            particles: 3000,
            interval: 0.9,
            seed: 1,
            horizon: 500,
            prior: None,
            fpt: NaiveBayesOptions::default(),
        }
    }
}

/// One rotor's prognosis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct RotorPrognosis {
    /// Rotor 1-4.
    pub rotor: usize,
    /// First prediction time (naive Bayes); `None`: no degradation detected.
    pub first_prediction_time: Option<u32>,
    /// True if no degradation was detected.
    pub healthy: bool,
    /// Median max thrust now (N).
    pub current: f64,
    /// Per-motor threshold (N).
    pub threshold: f64,
    /// Health index (T₀ − T_now)/(T₀ − threshold), T₀ the healthy max thrust.
    pub health_index: f64,
    /// Rotor EOL (flight), `None` bounds beyond the horizon.
    pub eol: CycleInterval,
    /// Rotor RUL.
    pub rul: CycleInterval,
    /// Effective sample size of the final cloud (degrading rotors).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub effective_sample_size: Option<f64>,
}

/// The offline result of a vehicle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct VehiclePrognosis {
    /// Current flight.
    pub current_flight: u32,
    /// Interval level.
    pub interval: f64,
    /// F_hov (N).
    pub hover_requirement: f64,
    /// Per rotor.
    pub rotors: Vec<RotorPrognosis>,
    /// The vehicle as a system of its four rotors under the sum criterion.
    pub vehicle: system::SystemPrognosis,
}

/// A rotor's thrust forecast: eq-23 samples from the FPT, or flat samples for a healthy rotor.
enum RotorForecast {
    Degrading {
        posterior: HealthPosterior,
        offset: u32,
        threshold: f64,
        initial: f64,
    },
    Flat {
        levels: Vec<f64>,
        threshold: f64,
        initial: f64,
    },
}

impl MemberForecast for RotorForecast {
    fn samples(&self) -> usize {
        match self {
            Self::Degrading { posterior, .. } => posterior.len(),
            Self::Flat { levels, .. } => levels.len(),
        }
    }
    fn performance(&self, s: usize, t: u32) -> f64 {
        match self {
            Self::Degrading {
                posterior, offset, ..
            } => ModelKind::DoubleExponential
                .model()
                .value(posterior.theta(s, 0), f64::from(t) - f64::from(*offset)),
            Self::Flat { levels, .. } => levels[s],
        }
    }
    fn threshold(&self) -> f64 {
        match self {
            Self::Degrading { threshold, .. } | Self::Flat { threshold, .. } => *threshold,
        }
    }
    fn initial(&self) -> f64 {
        match self {
            Self::Degrading { initial, .. } | Self::Flat { initial, .. } => *initial,
        }
    }
}

/// Offline prognosis of a vehicle from its per-flight estimates (increasing flights).
///
/// # Errors
/// [`PfError`] if a rotor's particle filter fails or the options are bad.
pub fn vehicle_prognosis(
    spec: &VehicleSpec,
    estimates: &[FlightEstimate],
    opts: &VehiclePrognosisOptions,
) -> Result<VehiclePrognosis, PfError> {
    let bad = |reason: String| PfError::InvalidInput {
        field: "estimates",
        reason,
    };
    if !(opts.interval > 0.0 && opts.interval < 1.0) {
        return Err(PfError::InvalidInput {
            field: "interval",
            reason: format!("must be in (0, 1), got {}", opts.interval),
        });
    }
    let last = estimates
        .last()
        .ok_or_else(|| bad("no flight".into()))?
        .flight;
    let current = opts.current_flight.unwrap_or(last);
    let data: Vec<&FlightEstimate> = estimates.iter().filter(|e| e.flight <= current).collect();
    if data.len() < 12 {
        return Err(bad(format!(
            "{} flights up to {current}, at least 12 needed",
            data.len()
        )));
    }
    let thr = spec.per_motor_threshold();
    let t0 = spec.max_thrust(spec.motor.friction);
    let prior = opts.prior.clone().unwrap_or_else(paper_thrust_prior);
    let mut forecasts = Vec::with_capacity(4);
    let mut fpts = Vec::with_capacity(4);
    let mut ess = Vec::with_capacity(4);
    for j in 0..4 {
        let series: Vec<(u32, f64)> = data.iter().map(|e| (e.flight, e.max_thrust[j])).collect();
        let fpt = first_prediction_time(&series, -1.0, &opts.fpt)
            // The RPF needs a few flights after the onset.
            .filter(|&f| series.iter().filter(|(c, _)| *c >= f).count() >= 4);
        fpts.push(fpt);
        match fpt {
            Some(f) => {
                let po = ParticleOptions {
                    particles: opts.particles,
                    seed: opts.seed.wrapping_add(j as u64),
                    ..ParticleOptions::default()
                };
                let mut pf = ParticleFilter::new(
                    PfKind::Regularized,
                    vec![ComponentModel {
                        // The rotor's degrading health parameter is its friction; the series
                        // the filter tracks is its consequence, the max thrust (eq 21).
                        parameter: HealthParameter::Friction,
                        model: ModelKind::DoubleExponential,
                    }],
                    vec![prior.clone()],
                    po,
                )?;
                for (c, y) in series.iter().filter(|(c, _)| *c >= f) {
                    pf.step(&Observation {
                        cycle: c - f,
                        values: vec![*y],
                        covariance: None,
                    })?;
                }
                ess.push(Some(pf.effective_sample_size()));
                forecasts.push(RotorForecast::Degrading {
                    posterior: pf.posterior(opts.particles)?,
                    offset: f,
                    threshold: thr,
                    initial: t0,
                });
            }
            None => {
                // Healthy: flat at the recent level, with the uncertainty of that level
                // (mean of the last ≤ 10 flights ± its standard error).
                let tail: Vec<f64> = series.iter().rev().take(10).map(|x| x.1).collect();
                let k = tail.len() as f64;
                let mean = tail.iter().sum::<f64>() / k;
                let sd = (tail.iter().map(|y| (y - mean).powi(2)).sum::<f64>()
                    / (k - 1.0).max(1.0))
                .sqrt();
                let se = sd / k.sqrt();
                let mut rng = ChaCha8Rng::seed_from_u64(opts.seed.wrapping_add(100 + j as u64));
                let levels = (0..opts.particles)
                    .map(|_| {
                        let e: f64 = StandardNormal.sample(&mut rng);
                        mean + se * e
                    })
                    .collect();
                ess.push(None);
                forecasts.push(RotorForecast::Flat {
                    levels,
                    threshold: thr,
                    initial: t0,
                });
            }
        }
    }
    let members: Vec<Member<'_>> = forecasts
        .iter()
        .enumerate()
        .map(|(j, f)| Member {
            name: format!("rotor {}", j + 1),
            forecast: f,
        })
        .collect();
    let vehicle = system::system_prognosis(
        &SystemCriterion::SumBelow {
            requirement: spec.hover_requirement(),
        },
        &members,
        current,
        opts.horizon,
        opts.interval,
        Some(opts.particles),
    )
    .map_err(|reason| PfError::InvalidInput {
        field: "options",
        reason,
    })?;
    let rotors = (0..4)
        .map(|j| {
            let m = &vehicle.members[j];
            RotorPrognosis {
                rotor: j + 1,
                first_prediction_time: fpts[j],
                healthy: fpts[j].is_none(),
                current: m.current,
                threshold: thr,
                health_index: (t0 - m.current) / (t0 - thr),
                eol: m.eol,
                rul: m.rul,
                effective_sample_size: ess[j],
            }
        })
        .collect();
    Ok(VehiclePrognosis {
        current_flight: current,
        interval: opts.interval,
        hover_requirement: spec.hover_requirement(),
        rotors,
        vehicle,
    })
}

/// Standard gravity, re-exported for documents that compute F_hov by hand.
pub const G: f64 = GRAVITY;

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> VehicleScenario {
        VehicleScenario::from_json(include_str!("../../examples/quadcopter_scenario.json")).unwrap()
    }

    #[test]
    fn eq22_threshold_and_its_override() {
        let mut v = VehicleSpec::from_json(PARROT_MAMBO).unwrap();
        assert!((v.per_motor_threshold() - 0.2133).abs() < 1e-4);
        assert!((v.hover_requirement() - 4.0 * 0.21329).abs() < 1e-3);
        assert!(
            (v.max_thrust(3.31e-6) - 0.232).abs() < 5e-4,
            "{}",
            v.max_thrust(3.31e-6)
        );
        v.per_motor_threshold = Some(0.2224);
        assert_eq!(v.per_motor_threshold(), 0.2224);
        let bad = PARROT_MAMBO.replace("\"max_voltage\": 2.7", "\"max_voltage\": 1.0");
        assert_eq!(
            VehicleSpec::from_json(&bad).unwrap_err().field,
            "max_voltage"
        );
    }

    #[test]
    fn flight_pipeline_tracks_the_worn_rotor() {
        let s = scenario();
        for t in [0u32, 45] {
            let e = estimate_flight(&s.vehicle, &simulate_flight(&s, t)).unwrap();
            for j in 0..4 {
                let truth = s.true_max_thrust(j, t);
                // The flight-to-flight friction variation (1 %) moves the max thrust by ≈ 0.6 %.
                assert!(
                    (e.max_thrust[j] - truth).abs() < 0.03 * truth,
                    "flight {t} rotor {j}: {} vs {truth}",
                    e.max_thrust[j]
                );
            }
        }
    }
}
