//! The motor document (`MOTOR.json`): one motor's model, health parameters, performance model,
//! failure criterion, integrator, cycle and estimator settings. The CLI reads it from a file and
//! the REST API takes the same document to create a motor.
//!
//! Parsing is strict: an unknown field or a bad value is an error that names the field's path
//! (`model.resistance`, `estimator.prior_std.load_torque`, …).

use crate::core::physics::performance::{FailureCriterion, Performance, PerformanceModel};
use crate::core::physics::simulate::{DegradationScenario, NoiseStd};
use crate::core::physics::{CycleConfig, HealthParameter, Integrator, MotorParams};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A motor document that failed to parse or validate.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct SpecError {
    /// Dotted path of the offending field (`.` for the document itself).
    pub field: String,
    /// What is wrong.
    pub reason: String,
}

impl SpecError {
    /// An error on `field`.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Which online estimator runs on each cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// Extended Kalman filter on the augmented state (eqs 12-13) with fixed Q and R.
    #[default]
    Ekf,
    /// Adaptive EKF (Sect. 4.3.1): Q and R re-estimated each step from the innovation and the
    /// residual with a forgetting factor (Akhlaghi et al. 2017).
    AdaptiveEkf,
}

/// Settings of the per-cycle health estimator. Every field is optional.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorSettings {
    /// `ekf` (default) or `adaptive_ekf`.
    pub kind: EstimatorKind,
    /// Time within the cycle (s) whose filter mean and std are the cycle's health estimate.
    /// Default: the end of the voltage-on phase for a step profile (1.5 s in Sect. 3),
    /// otherwise the last sample.
    pub estimate_at: Option<f64>,
    /// Prior standard deviation of each health parameter at the start of a cycle (P0 on h).
    /// Default: the parameter's nominal value (100 %), at least 1e-6. It must be wide: with
    /// P0 = Q the parameters never move.
    pub prior_std: BTreeMap<HealthParameter, f64>,
    /// Process-noise standard deviation per sample on ω (rad/s) and i (A). Default 3.162e-5
    /// (the paper's variance 1e-9).
    pub process_noise_std: Option<f64>,
    /// Process-noise standard deviation per sample on each health parameter, relative to its
    /// nominal value. Default 0: the parameters are constant within a cycle.
    pub health_process_noise: f64,
    /// Forgetting factor α of the adaptive EKF (default 0.8, as the paper).
    pub forgetting_factor: f64,
    /// The filter's (initial) measurement-noise standard deviations, i.e. its R: speed (rad/s)
    /// and current (A). Default: the document's `measurement_noise_std`. Sect. 4.4 starts the
    /// adaptive EKF from R = diag(2, 0.1), whatever the data's noise is.
    pub measurement_noise_std: Option<NoiseStd>,
    /// Where each health parameter's state starts every cycle (x0 on h). Default: its nominal
    /// `model` value. Sect. 4.4 starts b at 1e-5 for a nominal 1.01e-5.
    pub initial_health: BTreeMap<HealthParameter, f64>,
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        Self {
            kind: EstimatorKind::Ekf,
            estimate_at: None,
            prior_std: BTreeMap::new(),
            process_noise_std: None,
            health_process_noise: 0.0,
            forgetting_factor: 0.8,
            measurement_noise_std: None,
            initial_health: BTreeMap::new(),
        }
    }
}

/// A motor: the MOTOR.json document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MotorSpec {
    /// Human-readable name.
    pub name: String,
    /// Nominal (healthy) parameters; the health parameters start here.
    pub model: MotorParams,
    /// The parameters the estimator tracks: a non-empty subset of
    /// `torque_constant`, `load_torque`, `friction`, without repeats.
    pub health_parameters: Vec<HealthParameter>,
    /// What S measures.
    pub performance: PerformanceModel,
    /// When S means failure.
    pub failure: FailureCriterion,
    /// `euler` (default: the paper's discretisation) or `exact`. Used by the estimator's
    /// transition model and by every performance evaluation of this motor.
    #[serde(default)]
    pub integrator: Integrator,
    /// The operating cycle.
    pub cycle: CycleConfig,
    /// Measurement noise standard deviations; default 0.1 rad/s and 0.01 A (Sect. 3).
    #[serde(default)]
    pub measurement_noise_std: NoiseStd,
    /// Estimator settings; every field has a default.
    #[serde(default)]
    pub estimator: EstimatorSettings,
}

/// A JSON path from `serde_path_to_error` as an error's field name: `.` for the document
/// itself, `cycle.dt`, `[3].speed`; an empty key (`{"": 1}`) is an empty segment, spelled `""`
/// as JSON spells it, so that every error still names a field (libFuzzer found `field: ""`).
pub fn field_path(path: &serde_path_to_error::Path) -> String {
    let mut p = path.to_string();
    if p.is_empty() || (p.ends_with('.') && p != ".") {
        p.push_str("\"\"");
    }
    p
}

impl MotorSpec {
    /// Parses and validates a JSON document.
    ///
    /// # Errors
    /// [`SpecError`] naming the field path and the problem.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let spec: Self = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = field_path(e.path());
            SpecError::new(path, e.into_inner().to_string())
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Parses and validates an already-decoded JSON value.
    ///
    /// # Errors
    /// [`SpecError`] naming the field path and the problem.
    pub fn from_value(value: serde_json::Value) -> Result<Self, SpecError> {
        let spec = Self::decode_value(value)?;
        spec.validate()?;
        Ok(spec)
    }

    fn decode_value(value: serde_json::Value) -> Result<Self, SpecError> {
        serde_path_to_error::deserialize(value).map_err(|e| {
            let path = field_path(e.path());
            SpecError::new(path, e.into_inner().to_string())
        })
    }

    /// Checks every value: the document ([`Self::validate_document`]) and the estimator
    /// ([`Self::validate_estimator`]).
    ///
    /// # Errors
    /// [`SpecError`] naming the field path and the problem.
    pub fn validate(&self) -> Result<(), SpecError> {
        self.validate_document()?;
        self.validate_estimator()
    }

    /// Checks the motor, performance, failure, integrator, cycle and noise, but not the
    /// estimator: what a simulation needs (a noise-free scenario is valid).
    ///
    /// # Errors
    /// [`SpecError`] naming the field path and the problem.
    pub fn validate_document(&self) -> Result<(), SpecError> {
        if self.name.trim().is_empty() {
            return Err(SpecError::new("name", "must not be empty"));
        }
        self.model
            .validate()
            .map_err(|(f, r)| SpecError::new(format!("model.{f}"), r))?;
        if self.health_parameters.is_empty() {
            return Err(SpecError::new(
                "health_parameters",
                "must name at least one of torque_constant, load_torque, friction",
            ));
        }
        for (i, p) in self.health_parameters.iter().enumerate() {
            if self.health_parameters[..i].contains(p) {
                return Err(SpecError::new(
                    format!("health_parameters[{i}]"),
                    format!("{p} is listed twice"),
                ));
            }
        }
        self.performance
            .validate(self.integrator)
            .map_err(|(f, r)| SpecError::new(format!("performance.{f}"), r))?;
        self.failure
            .validate()
            .map_err(|(f, r)| SpecError::new(format!("failure.{f}"), r))?;
        self.cycle
            .validate()
            .map_err(|(f, r)| SpecError::new(format!("cycle.{f}"), r))?;
        self.validate_integrator_stability()?;
        for (name, v) in [
            ("speed", self.measurement_noise_std.speed),
            ("current", self.measurement_noise_std.current),
        ] {
            // 0 is a noise-free simulation (the ground truth); the EKF's R must be > 0, which
            // `validate_estimator` checks where the filter runs.
            if !v.is_finite() || v < 0.0 {
                return Err(SpecError::new(
                    format!("measurement_noise_std.{name}"),
                    format!("must be a finite number ≥ 0, got {v}"),
                ));
            }
        }
        Ok(())
    }

    /// Forward Euler must be stable at the cycle's dt: the spectral radius of its transition
    /// matrix I + A·dt below 1 ([`crate::core::physics::stability`]).
    fn validate_integrator_stability(&self) -> Result<(), SpecError> {
        use crate::core::physics::stability::{euler_max_stable_dt, euler_spectral_radius};
        if self.integrator != Integrator::Euler {
            return Ok(());
        }
        let dt = self.cycle.dt;
        let rho = euler_spectral_radius(&self.model, dt);
        if rho < 1.0 {
            return Ok(());
        }
        Err(SpecError::new(
            "integrator",
            format!(
                "forward Euler is unstable at cycle.dt = {dt} s for this motor: the spectral radius \
                 of its transition matrix I + A·dt is {rho:.3} ≥ 1 (R·dt/L = {:.1}); use \
                 `\"integrator\": \"exact\"` (zero-order hold, stable at any dt) or a dt below {:.3e} s",
                self.model.resistance * dt / self.model.inductance,
                euler_max_stable_dt(&self.model)
            ),
        ))
    }

    /// The estimator's settings, and that its measurement noise R is positive (what the EKF
    /// needs; a simulation may be noise-free).
    ///
    /// # Errors
    /// [`SpecError`] naming the field path and the problem.
    pub fn validate_estimator(&self) -> Result<(), SpecError> {
        let r = self.filter_noise_std();
        let field = if self.estimator.measurement_noise_std.is_some() {
            "estimator.measurement_noise_std"
        } else {
            "measurement_noise_std"
        };
        for (name, v) in [("speed", r.speed), ("current", r.current)] {
            if !v.is_finite() || v <= 0.0 {
                return Err(SpecError::new(
                    format!("{field}.{name}"),
                    format!(
                        "must be a finite number > 0 for the EKF, got {v} (a noise-free scenario \
                         can be simulated, but the estimator needs its noise: set \
                         estimator.measurement_noise_std)"
                    ),
                ));
            }
        }
        let e = &self.estimator;
        for (p, v) in &e.initial_health {
            if !self.health_parameters.contains(p) {
                return Err(SpecError::new(
                    format!("estimator.initial_health.{p}"),
                    "is not one of this motor's health_parameters",
                ));
            }
            if !v.is_finite() {
                return Err(SpecError::new(
                    format!("estimator.initial_health.{p}"),
                    format!("must be a finite number, got {v}"),
                ));
            }
        }
        if let Some(t) = e.estimate_at
            && (!t.is_finite() || t < 0.0 || t > self.cycle.duration)
        {
            return Err(SpecError::new(
                "estimator.estimate_at",
                format!(
                    "must be within the cycle [0, {}] s, got {t}",
                    self.cycle.duration
                ),
            ));
        }
        for (p, v) in &e.prior_std {
            if !self.health_parameters.contains(p) {
                return Err(SpecError::new(
                    format!("estimator.prior_std.{p}"),
                    "is not one of this motor's health_parameters",
                ));
            }
            if !v.is_finite() || *v <= 0.0 {
                return Err(SpecError::new(
                    format!("estimator.prior_std.{p}"),
                    format!("must be a finite number > 0, got {v}"),
                ));
            }
        }
        if let Some(q) = e.process_noise_std
            && (!q.is_finite() || q < 0.0)
        {
            return Err(SpecError::new(
                "estimator.process_noise_std",
                format!("must be a finite number ≥ 0, got {q}"),
            ));
        }
        if !e.health_process_noise.is_finite() || e.health_process_noise < 0.0 {
            return Err(SpecError::new(
                "estimator.health_process_noise",
                format!(
                    "must be a finite number ≥ 0, got {}",
                    e.health_process_noise
                ),
            ));
        }
        if !(e.forgetting_factor > 0.0 && e.forgetting_factor < 1.0) {
            return Err(SpecError::new(
                "estimator.forgetting_factor",
                format!("must be in (0, 1), got {}", e.forgetting_factor),
            ));
        }
        Ok(())
    }

    /// The performance model bound to this motor's cycle and integrator.
    pub fn performance_model(&self) -> Performance {
        Performance::new(
            self.performance.clone(),
            self.cycle.clone(),
            self.integrator,
        )
    }

    /// Healthy S and the failure threshold on S.
    pub fn initial_performance_and_threshold(&self) -> (f64, f64) {
        self.performance_model()
            .initial_and_threshold(&self.model, &self.failure)
    }

    /// The sample index whose filter state is the cycle's estimate (see
    /// [`EstimatorSettings::estimate_at`]), for a cycle of `samples` samples at `dt`.
    pub fn estimate_index(&self, samples: usize, dt: f64) -> usize {
        match self.estimate_time() {
            Some(t) => ((t / dt).round() as usize).min(samples.saturating_sub(1)),
            None => samples.saturating_sub(1),
        }
    }

    /// The time within a cycle (s) of the estimate: `estimator.estimate_at`, else the end of
    /// the voltage-on phase; `None` means the last sample.
    pub fn estimate_time(&self) -> Option<f64> {
        self.estimator
            .estimate_at
            .or_else(|| self.cycle.voltage.on_phase_end())
    }

    /// The estimator's measurement-noise stds (its R): `estimator.measurement_noise_std`, else
    /// the document's `measurement_noise_std`.
    pub fn filter_noise_std(&self) -> NoiseStd {
        self.estimator
            .measurement_noise_std
            .unwrap_or(self.measurement_noise_std)
    }

    /// Where health parameter `p`'s state starts each cycle (see
    /// [`EstimatorSettings::initial_health`]).
    pub fn initial_health(&self, p: HealthParameter) -> f64 {
        self.estimator
            .initial_health
            .get(&p)
            .copied()
            .unwrap_or_else(|| self.model.get(p))
    }

    /// Prior std of health parameter `p` (see [`EstimatorSettings::prior_std`]).
    pub fn prior_std(&self, p: HealthParameter) -> f64 {
        self.estimator
            .prior_std
            .get(&p)
            .copied()
            .unwrap_or_else(|| self.model.get(p).abs().max(1e-6))
    }
}

/// A scenario document: a motor plus the simulation of its degradation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    /// The motor (all MOTOR.json fields, flattened into the scenario).
    #[serde(flatten)]
    pub motor: MotorSpec,
    /// Number of cycles to simulate (0 … cycles−1).
    pub cycles: u32,
    /// Seed of the measurement noise.
    pub seed: u64,
    /// Degradation per health parameter; parameters not listed stay at their `model` value.
    #[serde(default)]
    pub degradation: BTreeMap<HealthParameter, DegradationScenario>,
}

impl ScenarioSpec {
    /// Parses and validates a scenario document.
    ///
    /// # Errors
    /// [`SpecError`] naming the field path and the problem.
    pub fn from_json(text: &str) -> Result<Self, SpecError> {
        // `deny_unknown_fields` does not work through `flatten`: split the document instead.
        let mut value: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| SpecError::new(".", format!("not valid JSON: {e}")))?;
        let obj = value
            .as_object_mut()
            .ok_or_else(|| SpecError::new(".", "must be a JSON object"))?;
        let take = |obj: &mut serde_json::Map<String, serde_json::Value>, k: &str| {
            obj.remove(k)
                .ok_or_else(|| SpecError::new(k, "missing field"))
        };
        let cycles_v = take(obj, "cycles")?;
        let seed_v = take(obj, "seed")?;
        let degradation_v = obj
            .remove("degradation")
            .unwrap_or(serde_json::Value::Object(Default::default()));
        let cycles = cycles_v
            .as_u64()
            .and_then(|c| u32::try_from(c).ok())
            .ok_or_else(|| SpecError::new("cycles", "must be a non-negative integer"))?;
        let seed = seed_v
            .as_u64()
            .ok_or_else(|| SpecError::new("seed", "must be a non-negative integer"))?;
        let degradation: BTreeMap<HealthParameter, DegradationScenario> =
            serde_path_to_error::deserialize(degradation_v).map_err(|e| {
                SpecError::new(
                    format!("degradation.{}", e.path()),
                    e.into_inner().to_string(),
                )
            })?;
        for (p, s) in &degradation {
            s.validate()
                .map_err(|r| SpecError::new(format!("degradation.{p}"), r))?;
        }
        // A scenario is simulated, not estimated: its noise may be 0 (the ground truth), so the
        // estimator's checks (R > 0) are left to where the EKF runs.
        let motor = MotorSpec::decode_value(value)?;
        motor.validate_document()?;
        Ok(Self {
            motor,
            cycles,
            seed,
            degradation,
        })
    }
}

/// The paper's Sect. 3 motor (Table 1) as a MOTOR.json document: the embedded default of
/// `motor-phm demo` and the document of the issue's CLI contract.
pub const PAPER_SECT3_MOTOR: &str = r#"{"name": "sim-case3",
 "model": {"resistance": 11.2, "inductance": 0.1215, "inertia": 0.022145,
           "friction": 0.002953, "torque_constant": 1.28, "load_torque": 0.05},
 "health_parameters": ["torque_constant", "load_torque"],
 "performance": {"kind": "max_output_torque"},
 "failure": {"fraction_of_initial": 0.7},
 "integrator": "euler",
 "cycle": {"dt": 0.005, "duration": 3.0, "voltage": {"kind": "step", "level": 10.0, "on_until": 1.5}},
 "measurement_noise_std": {"speed": 0.1, "current": 0.01}}"#;

#[cfg(test)]
mod tests {
    use super::*;

    const CASE3: &str = PAPER_SECT3_MOTOR;

    #[test]
    fn parses_the_issue_document() {
        let s = MotorSpec::from_json(CASE3).unwrap();
        assert_eq!(
            s.health_parameters,
            vec![HealthParameter::TorqueConstant, HealthParameter::LoadTorque]
        );
        assert_eq!(s.estimate_index(600, 0.005), 300);
        let (s0, thr) = s.initial_performance_and_threshold();
        assert!((s0 - 0.99741).abs() < 1e-5 && (thr - 0.7 * s0).abs() < 1e-12);
    }

    #[test]
    fn errors_name_the_field() {
        let bad = CASE3.replace("\"resistance\": 11.2", "\"resistance\": -1");
        assert_eq!(
            MotorSpec::from_json(&bad).unwrap_err().field,
            "model.resistance"
        );
        let bad = CASE3.replace(
            "\"friction\": 0.002953,",
            "\"friction\": 0.002953, \"colour\": 1,",
        );
        let e = MotorSpec::from_json(&bad).unwrap_err();
        assert!(e.reason.contains("colour"), "{e}");
        let bad = CASE3.replace("\"load_torque\"]", "\"magnet\"]");
        assert!(
            MotorSpec::from_json(&bad)
                .unwrap_err()
                .field
                .starts_with("health_parameters")
        );
        let bad = CASE3.replace("\"dt\": 0.005", "\"dt\": 0");
        assert_eq!(MotorSpec::from_json(&bad).unwrap_err().field, "cycle.dt");
    }

    #[test]
    fn scenario_document() {
        let text = CASE3.strip_suffix('}').unwrap().to_string()
            + r#", "cycles": 3, "seed": 1, "degradation": {"torque_constant": {"kind": "linear", "slope": -5.7974e-4},
               "load_torque": {"kind": "exponential", "rate": 3.9e-3}}}"#;
        let s = ScenarioSpec::from_json(&text).unwrap();
        assert_eq!(s.cycles, 3);
        assert_eq!(s.degradation.len(), 2);
        let bad = text.replace("\"rate\"", "\"rat\"");
        assert!(
            ScenarioSpec::from_json(&bad)
                .unwrap_err()
                .field
                .starts_with("degradation")
        );
    }
}
