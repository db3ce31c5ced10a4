//! Online health estimation: one cycle of measured data in, the cycle's health estimate out.
//!
//! - [`ekf`]: a generic extended Kalman filter over a model trait (Joseph form).
//! - [`motor`]: the augmented-state motor EKF (eqs 12-13) and the adaptive EKF (Sect. 4.3.1).
//! - [`hover`]: the quadcopter hover pipeline (Sect. 5.3.1-5.3.2): a linear KF for the
//!   generalised forces, the motor mixer, and a per-motor friction EKF.
//!
//! [`estimate_cycle`] is the entry point the CLI and the service share.

pub mod ekf;
pub mod hover;
pub mod lanes;
pub mod motor;

use crate::core::physics::HealthParameter;
use crate::core::spec::{EstimatorKind, MotorSpec};
use motor::{Mat, MotorFilter, RunSettings, run_cycle_trace};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub use ekf::FilterError;

/// The measured samples of one cycle.
///
/// `voltage[k]` is the input applied from t_k = k·dt to t_{k+1}; `speed[k]` and `current[k]`
/// are measured at t_k. The cycle starts at rest. No missing-value marker: every sample must be
/// a finite number.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleData {
    /// Sample period (s).
    pub dt: f64,
    /// Input voltage per sample (V).
    pub voltage: Vec<f64>,
    /// Measured current per sample (A).
    pub current: Vec<f64>,
    /// Measured speed per sample (rad/s).
    pub speed: Vec<f64>,
}

impl CycleData {
    /// Checks lengths, finiteness and dt.
    ///
    /// # Errors
    /// [`EstimateError::InvalidInput`] naming the field: `dt`, a channel (`voltage`,
    /// `current`, `speed`) whose length differs from the voltage's, or the first non-finite
    /// sample (`speed[7]`).
    pub fn validate(&self) -> Result<(), EstimateError> {
        if !self.dt.is_finite() || self.dt <= 0.0 {
            return Err(EstimateError::invalid(
                "dt",
                format!("must be a finite number > 0, got {}", self.dt),
            ));
        }
        let n = self.voltage.len();
        if n == 0 {
            return Err(EstimateError::invalid(
                "voltage",
                "must hold at least one sample",
            ));
        }
        for (name, v) in [("current", &self.current), ("speed", &self.speed)] {
            if v.len() != n {
                return Err(EstimateError::invalid(
                    name,
                    format!(
                        "has {} samples but voltage has {n}: all channels must have the same length",
                        v.len()
                    ),
                ));
            }
        }
        for (name, v) in [
            ("voltage", &self.voltage),
            ("current", &self.current),
            ("speed", &self.speed),
        ] {
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                return Err(EstimateError::InvalidInput {
                    field: format!("{name}[{k}]"),
                    reason: format!("must be a finite number, got {}", v[k]),
                });
            }
        }
        Ok(())
    }

    /// Builds cycle data from a noise-free or simulated trajectory.
    pub fn from_trajectory(t: &crate::core::physics::Trajectory) -> Self {
        Self {
            dt: t.dt,
            voltage: t.voltage.clone(),
            current: t.current.clone(),
            speed: t.speed.clone(),
        }
    }
}

/// A mean and a standard deviation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
}

/// The health estimate of one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct CycleEstimate {
    /// Filter mean and std of each of the motor's health parameters at the estimate time.
    pub health: BTreeMap<HealthParameter, MeanStd>,
    /// S of a noise-free cycle at the estimated health (the other parameters nominal).
    pub performance: f64,
    /// Covariance of the health parameters, in the motor's `health_parameters` order.
    pub covariance: Vec<Vec<f64>>,
}

impl CycleEstimate {
    /// The mean of parameter `p`, if it is estimated.
    pub fn mean(&self, p: HealthParameter) -> Option<f64> {
        self.health.get(&p).map(|m| m.mean)
    }

    /// The first value that is not a finite number (`performance = NaN`,
    /// `health.torque_constant.std = inf`, `covariance[0][1] = NaN`), if any. Nothing
    /// non-finite is stored or served: such an estimate is rejected, and a stored row that
    /// holds one is skipped by the readers.
    pub fn non_finite(&self) -> Option<String> {
        if !self.performance.is_finite() {
            return Some(format!("performance = {}", self.performance));
        }
        for (p, m) in &self.health {
            for (what, v) in [("mean", m.mean), ("std", m.std)] {
                if !v.is_finite() {
                    return Some(format!("health.{p}.{what} = {v}"));
                }
            }
        }
        for (a, row) in self.covariance.iter().enumerate() {
            for (b, v) in row.iter().enumerate() {
                if !v.is_finite() {
                    return Some(format!("covariance[{a}][{b}] = {v}"));
                }
            }
        }
        None
    }
}

/// Why a cycle could not be estimated.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// The data are malformed.
    #[error("{field}: {reason}")]
    InvalidInput {
        /// The offending field.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The filter diverged numerically.
    #[error(transparent)]
    Filter(#[from] FilterError),
    /// The filter finished but its estimate (or the S computed from it) is not finite: the
    /// data are valid numbers the motor model cannot explain (10 V with zero current and
    /// speed, say).
    #[error("the estimate is not finite ({0}): the motor model cannot explain these samples")]
    NonFinite(String),
}

impl EstimateError {
    fn invalid(field: &str, reason: impl Into<String>) -> Self {
        Self::InvalidInput {
            field: field.to_string(),
            reason: reason.into(),
        }
    }
}

/// Checks a (validated) cycle against its motor: the sample period is within
/// [[`CycleConfig::MIN_DT`], [`CycleConfig::MAX_DT`]], equals the motor's `cycle.dt` (relative
/// [`CycleConfig::DT_RTOL`]) unless the motor sets `cycle.accept_other_rates`, and the cycle is
/// long enough to reach the estimate time ([`MotorSpec::estimate_index`] would otherwise
/// silently take an earlier sample, down to the prior at sample 0).
///
/// # Errors
/// [`EstimateError::InvalidInput`] on `dt` (naming both periods) or `voltage` (naming the
/// cycle's end and the estimate time).
///
/// [`CycleConfig::MIN_DT`]: crate::core::physics::CycleConfig::MIN_DT
/// [`CycleConfig::MAX_DT`]: crate::core::physics::CycleConfig::MAX_DT
/// [`CycleConfig::DT_RTOL`]: crate::core::physics::CycleConfig::DT_RTOL
pub fn check_cycle_fits(spec: &MotorSpec, data: &CycleData) -> Result<(), EstimateError> {
    use crate::core::physics::CycleConfig;
    let dt = data.dt;
    if !(CycleConfig::MIN_DT..=CycleConfig::MAX_DT).contains(&dt) {
        return Err(EstimateError::invalid(
            "dt",
            format!(
                "must be a sample period in [{:e}, {}] s, got {dt}",
                CycleConfig::MIN_DT,
                CycleConfig::MAX_DT
            ),
        ));
    }
    if !spec.cycle.accept_other_rates && !spec.cycle.same_rate(dt) {
        return Err(EstimateError::invalid(
            "dt",
            format!(
                "the cycle's sample period {dt} s differs from the motor's {} s (cycle.dt); \
                 a motor that takes other rates declares \"cycle.accept_other_rates\": true",
                spec.cycle.dt
            ),
        ));
    }
    let n = data.voltage.len();
    if let Some(t) = spec.estimate_time() {
        // n samples span [0, n·dt): voltage[k] is held from t_k to t_{k+1}. A motor whose
        // estimate_at is its duration takes the last sample, so the bound is k ≤ n.
        let k = (t / dt).round();
        if k > n as f64 {
            return Err(EstimateError::invalid(
                "voltage",
                format!(
                    "a cycle too short to reach the estimate time: {n} samples at dt {dt} s span \
                     {} s, the estimate is taken at t = {t} s (needs at least {k} samples)",
                    n as f64 * dt,
                ),
            ));
        }
    }
    Ok(())
}

/// Runs the motor's estimator on one cycle and returns its health estimate.
///
/// The filter starts each cycle from the motor's nominal health with the wide prior of
/// [`MotorSpec::prior_std`] (cycles are independent measurements for the offline fit) and
/// stops at the estimate time ([`MotorSpec::estimate_index`]): later samples cannot change
/// the returned posterior.
///
/// # Errors
/// [`EstimateError::InvalidInput`] for malformed data or a cycle that does not fit the motor
/// ([`check_cycle_fits`]), [`EstimateError::Filter`] if the filter diverges,
/// [`EstimateError::NonFinite`] if the estimate or its S is not finite.
pub fn estimate_cycle(spec: &MotorSpec, data: &CycleData) -> Result<CycleEstimate, EstimateError> {
    estimate_cycles(spec, &[data])
        .pop()
        .expect("one answer per cycle")
}

/// [`estimate_cycle`] of each cycle of one motor: answer j is exactly (bit for bit, errors
/// included) `estimate_cycle(spec, cycles[j])`. Consecutive cycles of the same dt and length
/// run side by side in the filter ([`motor::run_cycles`]), which is what makes a batch (a CSV
/// file, a gRPC stream) cheaper per cycle than one cycle at a time.
pub fn estimate_cycles(
    spec: &MotorSpec,
    cycles: &[&CycleData],
) -> Vec<Result<CycleEstimate, EstimateError>> {
    match spec.health_parameters.len() {
        1 => estimate_many::<3>(spec, cycles),
        2 => estimate_many::<4>(spec, cycles),
        // 3, or a count that `check_estimable` refuses for every cycle before any filter.
        _ => estimate_many::<5>(spec, cycles),
    }
}

fn estimate_many<const N: usize>(
    spec: &MotorSpec,
    cycles: &[&CycleData],
) -> Vec<Result<CycleEstimate, EstimateError>> {
    let mut out: Vec<Option<Result<CycleEstimate, EstimateError>>> = cycles
        .iter()
        .map(|d| check_estimable(spec, d).err().map(Err))
        .collect();
    // Runs of consecutive estimable cycles that share the filter (dt) and the stop sample.
    let key = |d: &CycleData| (d.dt.to_bits(), spec.estimate_index(d.speed.len(), d.dt));
    let mut j = 0;
    while j < cycles.len() {
        if out[j].is_some() {
            j += 1;
            continue;
        }
        let end = (j..cycles.len())
            .find(|&e| out[e].is_some() || key(cycles[e]) != key(cycles[j]))
            .unwrap_or(cycles.len());
        let (filter, settings) = filter_for::<N>(spec, cycles[j]);
        let samples: Vec<motor::CycleSamples<'_>> = cycles[j..end]
            .iter()
            .map(|d| motor::CycleSamples {
                voltage: &d.voltage,
                speed: &d.speed,
                current: &d.current,
            })
            .collect();
        for (slot, state) in out[j..end]
            .iter_mut()
            .zip(motor::run_cycles(&filter, &settings, &samples))
        {
            *slot = Some(
                state
                    .map_err(EstimateError::from)
                    .and_then(|s| finish(spec, &s)),
            );
        }
        j = end;
    }
    out.into_iter()
        .map(|r| r.expect("every cycle answered"))
        .collect()
}

/// What [`estimate_cycle`] checks before it runs the filter.
fn check_estimable(spec: &MotorSpec, data: &CycleData) -> Result<(), EstimateError> {
    data.validate()?;
    check_cycle_fits(spec, data)?;
    // The EKF needs a positive R and valid estimator settings (a scenario document may be
    // noise-free; it is checked here, where the filter runs).
    spec.validate_estimator()
        .map_err(|e| EstimateError::invalid(&e.field, e.reason))?;
    match spec.health_parameters.len() {
        1..=3 => Ok(()),
        n => Err(EstimateError::invalid(
            "health_parameters",
            format!("expected 1 to 3 parameters, got {n}"),
        )),
    }
}

/// The cycle's estimate from the health block of the filter's posterior.
fn finish<const N: usize>(
    spec: &MotorSpec,
    s: &motor::FilterState<N>,
) -> Result<CycleEstimate, EstimateError> {
    let mut health = BTreeMap::new();
    let mut params = spec.model;
    for (j, p) in spec.health_parameters.iter().enumerate() {
        let mean = s.x[2 + j];
        health.insert(
            *p,
            MeanStd {
                mean,
                std: s.p[2 + j][2 + j].max(0.0).sqrt(),
            },
        );
        params.set(*p, mean);
    }
    let m = N - 2;
    let cov = (0..m)
        .map(|a| (0..m).map(|b| s.p[2 + a][2 + b]).collect())
        .collect();
    let performance = spec.performance_model().evaluate(&params);
    let estimate = CycleEstimate {
        health,
        performance,
        covariance: cov,
    };
    match estimate.non_finite() {
        Some(what) => Err(EstimateError::NonFinite(what)),
        None => Ok(estimate),
    }
}

/// Builds the filter settings for state size N from the motor document.
pub fn run_settings<const N: usize>(spec: &MotorSpec, samples: usize, dt: f64) -> RunSettings<N> {
    let noise = spec.filter_noise_std();
    let e = &spec.estimator;
    let q_state = e.process_noise_std.unwrap_or(1e-9f64.sqrt()).powi(2);
    let mut x0 = [0.0; N];
    let mut p0: Mat<N> = [[0.0; N]; N];
    let mut q: Mat<N> = [[0.0; N]; N];
    // The motor starts at rest: the initial state is known to the measurement accuracy.
    p0[0][0] = noise.speed * noise.speed;
    p0[1][1] = noise.current * noise.current;
    q[0][0] = q_state;
    q[1][1] = q_state;
    for (j, p) in spec.health_parameters.iter().enumerate() {
        let h0 = spec.model.get(*p);
        x0[2 + j] = spec.initial_health(*p);
        p0[2 + j][2 + j] = spec.prior_std(*p).powi(2);
        q[2 + j][2 + j] = (e.health_process_noise * h0.abs()).powi(2);
    }
    RunSettings {
        x0,
        p0,
        q,
        r: [
            [noise.speed * noise.speed, 0.0],
            [0.0, noise.current * noise.current],
        ],
        adaptive: (e.kind == EstimatorKind::AdaptiveEkf).then_some(e.forgetting_factor),
        stop_at: spec.estimate_index(samples, dt),
    }
}

/// The motor's filter and its settings for a cycle of `data`'s dt and length.
fn filter_for<const N: usize>(
    spec: &MotorSpec,
    data: &CycleData,
) -> (MotorFilter<N>, RunSettings<N>) {
    let filter = MotorFilter::<N>::new(
        spec.model,
        &spec.health_parameters,
        data.dt,
        spec.integrator,
    );
    (filter, run_settings::<N>(spec, data.speed.len(), data.dt))
}

/// The EKF's posterior after every sample of one cycle (Fig. 6): what the filter believed at
/// each time, not only at the estimate time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CycleTrace {
    /// Sample period (s).
    pub dt: f64,
    /// The health parameters, in state order (`health_mean[j]` is `parameters[j]`).
    pub parameters: Vec<HealthParameter>,
    /// Index of the sample whose posterior is the cycle's estimate ([`estimate_cycle`]).
    pub estimate_index: usize,
    /// Measured speed (rad/s) and current (A) per sample.
    pub measured_speed: Vec<f64>,
    /// See `measured_speed`.
    pub measured_current: Vec<f64>,
    /// Filter mean and std of the speed (rad/s) after each sample.
    pub speed: Vec<MeanStd>,
    /// Filter mean and std of the current (A) after each sample.
    pub current: Vec<MeanStd>,
    /// Filter mean and std of each health parameter after each sample (`[j][k]`).
    pub health: Vec<Vec<MeanStd>>,
}

impl CycleTrace {
    /// Time of sample k (s).
    pub fn time(&self, k: usize) -> f64 {
        k as f64 * self.dt
    }
}

/// Runs the motor's estimator over the whole cycle (past the estimate time) and returns its
/// posterior after every sample. At [`CycleTrace::estimate_index`] the trace equals the
/// [`estimate_cycle`] result (same filter, same steps).
///
/// # Errors
/// As [`estimate_cycle`].
pub fn estimate_cycle_trace(
    spec: &MotorSpec,
    data: &CycleData,
) -> Result<CycleTrace, EstimateError> {
    data.validate()?;
    match spec.health_parameters.len() {
        1 => trace::<3>(spec, data),
        2 => trace::<4>(spec, data),
        3 => trace::<5>(spec, data),
        n => Err(EstimateError::invalid(
            "health_parameters",
            format!("expected 1 to 3 parameters, got {n}"),
        )),
    }
}

fn trace<const N: usize>(spec: &MotorSpec, data: &CycleData) -> Result<CycleTrace, EstimateError> {
    let (filter, settings) = filter_for::<N>(spec, data);
    let states = run_cycle_trace(
        &filter,
        &settings,
        &data.voltage,
        &data.speed,
        &data.current,
        usize::MAX,
    )?;
    let ms = |s: &motor::FilterState<N>, i: usize| MeanStd {
        mean: s.x[i],
        std: s.p[i][i].max(0.0).sqrt(),
    };
    Ok(CycleTrace {
        dt: data.dt,
        parameters: spec.health_parameters.clone(),
        estimate_index: settings.stop_at,
        measured_speed: data.speed.clone(),
        measured_current: data.current.clone(),
        speed: states.iter().map(|s| ms(s, 0)).collect(),
        current: states.iter().map(|s| ms(s, 1)).collect(),
        health: (0..N - 2)
            .map(|j| states.iter().map(|s| ms(s, 2 + j)).collect())
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::physics::simulate::{NoiseStd, health_at, paper_case, simulate_noisy_cycle};
    use crate::core::physics::{CycleConfig, Integrator, MotorParams};

    #[test]
    fn cycles_estimated_together_answer_each_exactly_as_alone() {
        let plain =
            MotorSpec::from_json(include_str!("../../../tests/data/case3_motor.json")).unwrap();
        let mut adaptive = plain.clone();
        adaptive.estimator.kind = EstimatorKind::AdaptiveEkf;
        let mut cycles: Vec<CycleData> = (0..11u32)
            .map(|t| {
                let truth = health_at(
                    &MotorParams::PAPER_SIMULATION,
                    &paper_case(3),
                    f64::from(t) * 40.0,
                );
                let mut config = CycleConfig::paper_simulation();
                if t == 4 {
                    config.duration = 2.0; // same estimate sample, fewer samples
                }
                CycleData::from_trajectory(&simulate_noisy_cycle(
                    &truth,
                    &config,
                    Integrator::Euler,
                    NoiseStd::default(),
                    3,
                    t,
                ))
            })
            .collect();
        cycles[2].dt = 0.01; // refused: not the motor's rate
        cycles[7].speed[20] = f64::NAN; // refused: not a finite sample
        cycles[9].current.pop(); // refused: channels of different lengths
        let refs: Vec<&CycleData> = cycles.iter().collect();
        for spec in [&plain, &adaptive] {
            let together = estimate_cycles(spec, &refs);
            assert_eq!(together.len(), refs.len());
            let mut refused = 0;
            for (j, (got, d)) in together.iter().zip(&refs).enumerate() {
                let alone = estimate_cycle(spec, d);
                // Debug prints each f64 in its shortest round-trip form: equal text, equal bits.
                assert_eq!(format!("{got:?}"), format!("{alone:?}"), "cycle {j}");
                refused += usize::from(got.is_err());
            }
            assert_eq!(refused, 3);
        }
    }
}
