//! DC motor physics: the model of eqs 5-6, its two discretisations, one-cycle simulation.
//!
//! ```text
//! J dω/dt + b ω = k_T i − T_L        (5)  mechanical
//! L di/dt + R i = V − k_T ω          (6)  electrical
//! ```
//!
//! The state is x = [ω, i]. For a cycle the health parameters are constant, so the model is
//! linear-affine in x: ẋ = A x + c(V, T_L) with
//!
//! ```text
//! A = [ −b/J   k_T/J ]      c = [ −T_L/J ]
//!     [ −k_T/L −R/L  ]          [  V/L   ]
//! ```
//!
//! (the paper's eq 10 prints +k_T/L and +T_L/J: both signs are typos; the physics above is right).
//!
//! Two integrators are offered, chosen explicitly and recorded with every result
//! ([`Integrator`]): forward Euler at the sample period (the paper's eq 12 with its typos
//! fixed; this is what produced the paper's Sect. 3 numbers) and the exact zero-order-hold
//! discretisation (closed-form 2×2 matrix exponential, voltage held constant over a sample).
//! Both reduce to one affine map `x_{k+1} = Φ x_k + γ_V V_k + γ_L T_L` ([`Discretization`]),
//! so simulation cost does not depend on the integrator.
//!
//! No I/O and no randomness here; see [`simulate`] for the seeded degradation simulator.

pub mod performance;
pub mod quadcopter;
pub mod simulate;
pub mod stability;
mod zoh;

use serde::{Deserialize, Serialize};

pub use zoh::{Dual, Real, ZohMaps, zoh_discretization, zoh_maps};

/// A health parameter: a motor parameter that degrades with a component.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum HealthParameter {
    /// k_T, the electromechanical coupling (magnet flux). Degrades by decreasing.
    TorqueConstant,
    /// T_L, the load torque (bearing lubrication). Degrades by increasing.
    LoadTorque,
    /// b, the viscous friction coefficient (bearing/brush wear). Degrades by increasing.
    Friction,
}

impl HealthParameter {
    /// All parameters, in their canonical order (the order of [`HealthVector`]).
    pub const ALL: [HealthParameter; 3] = [Self::TorqueConstant, Self::LoadTorque, Self::Friction];

    /// The JSON / API name (`torque_constant`, `load_torque`, `friction`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::TorqueConstant => "torque_constant",
            Self::LoadTorque => "load_torque",
            Self::Friction => "friction",
        }
    }

    /// Parses the API name.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.as_str() == name)
    }

    /// Index into a [`HealthVector`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// +1 if the parameter degrades by increasing (load torque, friction), −1 if by
    /// decreasing (torque constant).
    pub fn degradation_sign(self) -> f64 {
        match self {
            Self::TorqueConstant => -1.0,
            Self::LoadTorque | Self::Friction => 1.0,
        }
    }
}

impl std::fmt::Display for HealthParameter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Values of all three health parameters, indexed by [`HealthParameter::index`]:
/// `[k_T, T_L, b]`.
pub type HealthVector = [f64; 3];

/// Parameters of the DC motor model (eqs 5-6), SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Armature resistance R (Ω).
    pub resistance: f64,
    /// Armature inductance L (H).
    pub inductance: f64,
    /// Rotor moment of inertia J (kg·m²).
    pub inertia: f64,
    /// Viscous friction coefficient b (N·m·s/rad).
    pub friction: f64,
    /// Electromechanical coupling k_T (N·m/A, equal to the back-EMF constant in V·s/rad).
    pub torque_constant: f64,
    /// Load torque T_L (N·m).
    pub load_torque: f64,
}

impl MotorParams {
    /// The motor of the paper's Sect. 3 (Table 1).
    pub const PAPER_SIMULATION: MotorParams = MotorParams {
        resistance: 11.2,
        inductance: 0.1215,
        inertia: 0.022145,
        friction: 0.002953,
        torque_constant: 1.28,
        load_torque: 0.05,
    };

    /// The STSAT-3 reaction-wheel motor of the paper's Sect. 4 (Table 3).
    pub const PAPER_REACTION_WHEEL: MotorParams = MotorParams {
        resistance: 22.0,
        inductance: 0.1215,
        inertia: 0.001143,
        friction: 1.01e-5,
        torque_constant: 0.054,
        load_torque: 0.0001,
    };

    /// The value of one health parameter.
    pub fn get(&self, p: HealthParameter) -> f64 {
        match p {
            HealthParameter::TorqueConstant => self.torque_constant,
            HealthParameter::LoadTorque => self.load_torque,
            HealthParameter::Friction => self.friction,
        }
    }

    /// Sets one health parameter.
    pub fn set(&mut self, p: HealthParameter, value: f64) {
        match p {
            HealthParameter::TorqueConstant => self.torque_constant = value,
            HealthParameter::LoadTorque => self.load_torque = value,
            HealthParameter::Friction => self.friction = value,
        }
    }

    /// A copy with one health parameter replaced.
    pub fn with(mut self, p: HealthParameter, value: f64) -> Self {
        self.set(p, value);
        self
    }

    /// The three health parameters as a vector `[k_T, T_L, b]`.
    pub fn health(&self) -> HealthVector {
        [self.torque_constant, self.load_torque, self.friction]
    }

    /// A copy with all three health parameters replaced.
    pub fn with_health(mut self, h: &HealthVector) -> Self {
        self.torque_constant = h[0];
        self.load_torque = h[1];
        self.friction = h[2];
        self
    }

    /// Continuous-time steady state [ω, i] under constant voltage `v` (rad/s, A).
    ///
    /// From ẋ = 0: ω = (k_T V/R − T_L)/(b + k_T²/R), i = (V − k_T ω)/R. Both
    /// discretisations share this fixed point, so it is integrator-independent.
    pub fn steady_state(&self, v: f64) -> [f64; 2] {
        let r = self.resistance;
        let k = self.torque_constant;
        let w = (k * v / r - self.load_torque) / (self.friction + k * k / r);
        [w, (v - k * w) / r]
    }

    /// Physically meaningful range of each parameter, `(name, min, max, unit)`: generous
    /// enough for a 1 g drone motor (R ≈ 0.1 Ω, L ≈ 10 µH, J ≈ 1e-7 kg·m², k_T ≈ 1e-3 N·m/A)
    /// and a 100 kW traction motor, tight enough that subnormal or astronomical values
    /// (inductance 4.9e-324, inertia 1e300), which make every cycle non-finite, are refused
    /// when the motor is created. The lower bounds of resistance, inductance and inertia are
    /// > 0 (they divide), the others may be 0.
    pub const RANGES: [(&'static str, f64, f64, &'static str); 6] = [
        ("resistance", 1e-6, 1e6, "Ω"),
        ("inductance", 1e-9, 1e3, "H"),
        ("inertia", 1e-12, 1e6, "kg·m²"),
        ("friction", 0.0, 1e3, "N·m·s/rad"),
        ("torque_constant", 0.0, 1e3, "N·m/A"),
        ("load_torque", 0.0, 1e6, "N·m"),
    ];

    /// Checks that every parameter is finite and within [`Self::RANGES`].
    ///
    /// # Errors
    /// The name of the first offending field and what is wrong with it.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let values = [
            self.resistance,
            self.inductance,
            self.inertia,
            self.friction,
            self.torque_constant,
            self.load_torque,
        ];
        for ((name, lo, hi, unit), v) in Self::RANGES.into_iter().zip(values) {
            if !(lo..=hi).contains(&v) {
                return Err((
                    name,
                    format!("must be a finite number in [{lo:e}, {hi:e}] {unit}, got {v}"),
                ));
            }
        }
        if self.torque_constant == 0.0 && self.friction == 0.0 {
            return Err((
                "torque_constant",
                "k_T and b cannot both be 0 (no equilibrium)".into(),
            ));
        }
        Ok(())
    }
}

/// How the continuous model is turned into a sampled one.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Forward Euler at the sample period: `x_{k+1} = (I + A dt) x_k + c_k dt` (eq 12, fixed).
    /// Conditionally stable: needs `dt < 2 L / R` roughly. The paper's Sect. 3 numbers use it.
    #[default]
    Euler,
    /// Exact zero-order-hold discretisation: `x_{k+1} = e^{A dt} x_k + A⁻¹(e^{A dt} − I) c_k`,
    /// the voltage held constant over each sample period. Stable for any dt.
    Exact,
}

impl Integrator {
    /// The JSON name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Euler => "euler",
            Self::Exact => "exact",
        }
    }
}

/// The input voltage over one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum VoltageProfile {
    /// `level` volts while `t < on_until` seconds, then 0 (the paper's Sect. 3 cycle:
    /// 10 V for 1.5 s of a 3 s cycle).
    Step {
        /// Voltage while on (V).
        level: f64,
        /// Time the voltage switches off (s).
        on_until: f64,
    },
    /// `level` volts for the whole cycle (a pull-up, as in the reaction-wheel test).
    Constant {
        /// Voltage (V).
        level: f64,
    },
    /// One value per sample (V); shorter than the cycle means 0 V after the end.
    Sampled {
        /// Voltage at each sample time k·dt (V).
        values: Vec<f64>,
    },
}

impl VoltageProfile {
    /// Voltage applied from sample `k` to `k+1` (zero-order hold).
    pub fn at(&self, k: usize, dt: f64) -> f64 {
        match self {
            // Compare in sample units with a tolerance so that 1.5 / 0.005 switches at k = 300
            // whatever the rounding of k·dt.
            Self::Step { level, on_until } => {
                if (k as f64) < on_until / dt - 1e-9 {
                    *level
                } else {
                    0.0
                }
            }
            Self::Constant { level } => *level,
            Self::Sampled { values } => values.get(k).copied().unwrap_or(0.0),
        }
    }

    /// A sampler at period `dt` with the step's switching sample precomputed, for hot loops
    /// (no division or enum dispatch on the profile per sample).
    pub fn sampler(&self, dt: f64) -> VoltageSampler<'_> {
        match self {
            Self::Step { level, on_until } => VoltageSampler::Step {
                level: *level,
                switch: on_until / dt - 1e-9,
            },
            Self::Constant { level } => VoltageSampler::Constant(*level),
            Self::Sampled { values } => VoltageSampler::Sampled(values),
        }
    }

    /// The largest voltage of the profile (V).
    pub fn max_level(&self) -> f64 {
        match self {
            Self::Step { level, .. } | Self::Constant { level } => *level,
            Self::Sampled { values } => values.iter().copied().fold(0.0, f64::max),
        }
    }

    /// The time the voltage-on phase ends (s): `on_until` for a step, otherwise `None`.
    pub fn on_phase_end(&self) -> Option<f64> {
        match self {
            Self::Step { on_until, .. } => Some(*on_until),
            _ => None,
        }
    }
}

/// [`VoltageProfile::at`] with the per-profile work done once; see [`VoltageProfile::sampler`].
#[derive(Clone, Copy, Debug)]
pub enum VoltageSampler<'a> {
    /// `level` while k < `switch`.
    Step {
        /// Voltage while on (V).
        level: f64,
        /// Switching point in sample units.
        switch: f64,
    },
    /// Constant voltage (V).
    Constant(f64),
    /// Per-sample values (V), 0 after the end.
    Sampled(&'a [f64]),
}

impl VoltageSampler<'_> {
    /// Voltage applied from sample `k` to `k+1`; equal to [`VoltageProfile::at`].
    #[inline(always)]
    pub fn at(&self, k: usize) -> f64 {
        match *self {
            Self::Step { level, switch } => {
                if (k as f64) < switch {
                    level
                } else {
                    0.0
                }
            }
            Self::Constant(level) => level,
            Self::Sampled(values) => values.get(k).copied().unwrap_or(0.0),
        }
    }

    /// The input as two constant pieces `(first, switch, second)`: [`Self::at`] is `first`
    /// for k < `switch` and `second` from `switch` on (`switch` is `usize::MAX` for a constant
    /// input). `None` for a sampled profile.
    pub fn two_pieces(&self) -> Option<(f64, usize, f64)> {
        match *self {
            // k < switch ⇔ k < ⌈switch⌉ for an integer k.
            Self::Step { level, switch } => {
                let sw = if switch > 0.0 {
                    switch.ceil() as usize
                } else {
                    0
                };
                Some((level, sw, 0.0))
            }
            Self::Constant(level) => Some((level, usize::MAX, level)),
            Self::Sampled(_) => None,
        }
    }
}

/// One operating cycle: sample period, length and voltage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CycleConfig {
    /// Sample period (s).
    pub dt: f64,
    /// Cycle length (s). The cycle has `round(duration / dt)` samples at t = 0, dt, ….
    pub duration: f64,
    /// Input voltage.
    pub voltage: VoltageProfile,
    /// Whether uploaded cycles may use a sample period other than `dt` (default false). When
    /// false, a cycle's dt must equal `dt` to a relative 1e-9; when true, the estimator runs at
    /// the cycle's own dt (the performance model always uses `dt`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub accept_other_rates: bool,
}

impl CycleConfig {
    /// Shortest sample period a motor or an uploaded cycle may use (s): 0.1 µs, far below any
    /// motor logger, far above the underflow of `t / dt` arithmetic.
    pub const MIN_DT: f64 = 1e-7;
    /// Longest sample period (s). A DC motor's electrical and mechanical time constants are
    /// milliseconds to seconds: a sample every 100 s observes nothing of them.
    pub const MAX_DT: f64 = 100.0;
    /// Largest |voltage| of a cycle's profile (V).
    pub const MAX_VOLTAGE: f64 = 1e5;
    /// Relative tolerance of "the same sample period" (a cycle's dt against the motor's).
    pub const DT_RTOL: f64 = 1e-9;

    /// Whether `dt` is the motor's sample period within [`Self::DT_RTOL`].
    pub fn same_rate(&self, dt: f64) -> bool {
        (dt - self.dt).abs() <= Self::DT_RTOL * self.dt.abs()
    }

    /// The paper's Sect. 3 cycle: dt = 5 ms, 3 s, 10 V for the first 1.5 s.
    pub fn paper_simulation() -> Self {
        Self {
            dt: 0.005,
            duration: 3.0,
            voltage: VoltageProfile::Step {
                level: 10.0,
                on_until: 1.5,
            },
            accept_other_rates: false,
        }
    }

    /// Number of samples in the cycle.
    pub fn samples(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    /// Sampled voltage for every sample of the cycle.
    pub fn voltages(&self) -> Vec<f64> {
        (0..self.samples())
            .map(|k| self.voltage.at(k, self.dt))
            .collect()
    }

    /// Checks dt, duration and the voltage profile.
    ///
    /// # Errors
    /// The name of the offending field and the problem.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        if !(Self::MIN_DT..=Self::MAX_DT).contains(&self.dt) {
            return Err((
                "dt",
                format!(
                    "must be a sample period in [{:e}, {}] s, got {}",
                    Self::MIN_DT,
                    Self::MAX_DT,
                    self.dt
                ),
            ));
        }
        if !self.duration.is_finite() || self.duration < self.dt {
            return Err((
                "duration",
                format!("must be finite and ≥ dt, got {}", self.duration),
            ));
        }
        if self.samples() > 10_000_000 {
            return Err(("duration", "more than 10^7 samples per cycle".into()));
        }
        let volts = |v: &f64| v.is_finite() && v.abs() <= Self::MAX_VOLTAGE;
        let ok = match &self.voltage {
            VoltageProfile::Step { level, on_until } => volts(level) && on_until.is_finite(),
            VoltageProfile::Constant { level } => volts(level),
            VoltageProfile::Sampled { values } => values.iter().all(volts),
        };
        if !ok {
            return Err((
                "voltage",
                format!(
                    "every voltage value must be a finite number within ±{:e} V",
                    Self::MAX_VOLTAGE
                ),
            ));
        }
        Ok(())
    }
}

/// The affine one-sample map `x_{k+1} = Φ x_k + γ_V V_k + γ_L T_L` of a discretised motor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Discretization {
    /// State transition Φ (row-major).
    pub phi: [[f64; 2]; 2],
    /// Response to the voltage held over one sample.
    pub gamma_voltage: [f64; 2],
    /// Response to the load torque held over one sample.
    pub gamma_load: [f64; 2],
    /// Load torque T_L the map was built for (N·m).
    pub load_torque: f64,
}

impl Discretization {
    /// Discretises `params` at sample period `dt` with `integrator`.
    pub fn new(params: &MotorParams, dt: f64, integrator: Integrator) -> Self {
        let MotorParams {
            resistance: r,
            inductance: l,
            inertia: j,
            friction: b,
            torque_constant: k,
            load_torque,
        } = *params;
        match integrator {
            // eq 12, with the typos fixed: ω uses ω_{t−1}; i uses (1 − R dt/L) and −k_T dt/L.
            Integrator::Euler => Self {
                phi: [
                    [1.0 - b * dt / j, k * dt / j],
                    [-k * dt / l, 1.0 - r * dt / l],
                ],
                gamma_voltage: [0.0, dt / l],
                gamma_load: [-dt / j, 0.0],
                load_torque,
            },
            Integrator::Exact => {
                let z = zoh_discretization(r, l, j, b, k, dt);
                Self {
                    phi: z.phi,
                    gamma_voltage: z.gamma_voltage,
                    gamma_load: z.gamma_load,
                    load_torque,
                }
            }
        }
    }

    /// One sample step under voltage `v`.
    #[inline(always)]
    pub fn step(&self, x: [f64; 2], v: f64) -> [f64; 2] {
        let p = &self.phi;
        [
            p[0][0] * x[0]
                + p[0][1] * x[1]
                + self.gamma_voltage[0] * v
                + self.gamma_load[0] * self.load_torque,
            p[1][0] * x[0]
                + p[1][1] * x[1]
                + self.gamma_voltage[1] * v
                + self.gamma_load[1] * self.load_torque,
        ]
    }
}

/// Sampled response of one cycle: speed, current and voltage at t = k·dt.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    /// Sample period (s).
    pub dt: f64,
    /// Applied voltage V_k (V), held from sample k to k+1.
    pub voltage: Vec<f64>,
    /// Speed ω_k (rad/s).
    pub speed: Vec<f64>,
    /// Current i_k (A).
    pub current: Vec<f64>,
}

impl Trajectory {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.speed.len()
    }

    /// True if the trajectory has no sample.
    pub fn is_empty(&self) -> bool {
        self.speed.is_empty()
    }
}

/// Simulates one noise-free cycle from rest (ω = i = 0 at t = 0).
pub fn simulate_cycle(
    params: &MotorParams,
    cycle: &CycleConfig,
    integrator: Integrator,
) -> Trajectory {
    let d = Discretization::new(params, cycle.dt, integrator);
    let n = cycle.samples();
    let mut t = Trajectory {
        dt: cycle.dt,
        voltage: Vec::with_capacity(n),
        speed: Vec::with_capacity(n),
        current: Vec::with_capacity(n),
    };
    let mut x = [0.0, 0.0];
    for k in 0..n {
        let v = cycle.voltage.at(k, cycle.dt);
        t.voltage.push(v);
        t.speed.push(x[0]);
        t.current.push(x[1]);
        x = d.step(x, v);
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn healthy_state_at_end_of_on_phase_matches_paper_motor() {
        let t = simulate_cycle(
            &MotorParams::PAPER_SIMULATION,
            &CycleConfig::paper_simulation(),
            Integrator::Euler,
        );
        assert_eq!(t.len(), 600);
        // Sample 300 is t = 1.5 s, the last state driven by the 10 V phase.
        assert!((t.speed[300] - 7.3227).abs() < 5e-4, "ω = {}", t.speed[300]);
        assert!(
            (t.current[300] - 0.05597).abs() < 5e-5,
            "i = {}",
            t.current[300]
        );
        let ss = MotorParams::PAPER_SIMULATION.steady_state(10.0);
        assert!((ss[0] - t.speed[300]).abs() < 1e-3);
    }

    #[test]
    fn euler_and_exact_agree_for_small_dt_and_share_the_fixed_point() {
        let p = MotorParams::PAPER_SIMULATION;
        let cycle = CycleConfig {
            dt: 1e-5,
            duration: 0.5,
            voltage: VoltageProfile::Constant { level: 10.0 },
            accept_other_rates: false,
        };
        let a = simulate_cycle(&p, &cycle, Integrator::Euler);
        let b = simulate_cycle(&p, &cycle, Integrator::Exact);
        let n = a.len() - 1;
        assert!((a.speed[n] - b.speed[n]).abs() < 1e-3);
        assert!((a.current[n] - b.current[n]).abs() < 1e-4);
        // The exact map's fixed point is the continuous steady state.
        let d = Discretization::new(&p, 0.5, Integrator::Exact);
        let ss = p.steady_state(10.0);
        let x = d.step(ss, 10.0);
        assert!((x[0] - ss[0]).abs() < 1e-9 && (x[1] - ss[1]).abs() < 1e-9);
    }

    #[test]
    fn step_profile_switches_at_on_until() {
        let v = VoltageProfile::Step {
            level: 10.0,
            on_until: 1.5,
        };
        assert_eq!(v.at(299, 0.005), 10.0);
        assert_eq!(v.at(300, 0.005), 0.0);
    }

    #[test]
    fn health_parameter_names_round_trip() {
        for p in HealthParameter::ALL {
            assert_eq!(HealthParameter::parse(p.as_str()), Some(p));
            let json = serde_json::to_string(&p).unwrap();
            assert_eq!(json, format!("\"{}\"", p.as_str()));
        }
    }
}
