//! Degradation models h(t) = d(t, θ) of one health parameter over cycles t (eq 4).
//!
//! Each model is one small impl of [`DegradationModel`]; [`ModelKind`] names the built-in ones
//! for configuration and serialization. Every model also has a *local* parametrisation anchored
//! at a reference cycle t_ref whose first coordinate is the level h(t_ref): it is the state
//! x_k of the paper's eqs 15-17 (for the exponential model, stepping the anchor from t to t + Δt
//! is exactly eq 17, x_{k} = exp(β Δt) x_{k−1}). Fitters work in local coordinates because level
//! and rate are nearly uncorrelated there.

use serde::{Deserialize, Serialize};

/// A parametric degradation model of one health parameter.
///
/// `theta` is the model's absolute parameter vector (its length is
/// `parameter_names().len()`); t is the cycle index (continuous).
pub trait DegradationModel: Send + Sync {
    /// Short name (`linear`, …).
    fn name(&self) -> &'static str;

    /// Names of the absolute parameters, in the order of `theta`.
    fn parameter_names(&self) -> &'static [&'static str];

    /// Number of parameters.
    fn dim(&self) -> usize {
        self.parameter_names().len()
    }

    /// h(t) = d(t, θ).
    fn value(&self, theta: &[f64], t: f64) -> f64;

    /// A least-squares starting point from observations `y` at cycles `t` (`None` if the data
    /// cannot determine one, e.g. fewer points than parameters).
    fn initial_guess(&self, t: &[f64], y: &[f64]) -> Option<Vec<f64>>;

    /// Local coordinates anchored at `t_ref` (first coordinate: the level h(t_ref)).
    /// Default: the absolute parameters themselves.
    fn to_local(&self, theta: &[f64], t_ref: f64, local: &mut [f64]) {
        let _ = t_ref;
        local.copy_from_slice(theta);
    }

    /// Inverse of [`to_local`](Self::to_local).
    fn to_absolute(&self, local: &[f64], t_ref: f64, theta: &mut [f64]) {
        let _ = t_ref;
        theta.copy_from_slice(local);
    }

    /// The trajectory of a component replaced by a new one (value `h0`) at cycle `at` that then
    /// degrades again as the fitted model does from its own start: by default
    /// h0 + d(t − at, θ) − d(0, θ) (the fitted degradation, shifted to start at `at`).
    fn restarted_value(&self, theta: &[f64], h0: f64, at: f64, t: f64) -> f64 {
        h0 + self.value(theta, t - at) - self.value(theta, 0.0)
    }

    /// A weak default prior in local coordinates at t_ref = 0 for a parameter whose healthy
    /// value is `h0` and which degrades in direction `sign` (+1 up, −1 down). Used by the
    /// particle filters when the caller gives none.
    fn default_prior(&self, h0: f64, sign: f64) -> Vec<Prior>;
}

/// A prior distribution of one scalar.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Prior {
    /// Uniform on `[low, high]`.
    Uniform {
        /// Lower end.
        low: f64,
        /// Upper end.
        high: f64,
    },
    /// Normal with this mean and standard deviation.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation (> 0).
        std: f64,
    },
    /// log-uniform on `[low, high]`, `0 < low < high` (for scales such as σ).
    LogUniform {
        /// Lower end (> 0).
        low: f64,
        /// Upper end.
        high: f64,
    },
}

impl Prior {
    /// One draw.
    pub fn sample(&self, rng: &mut impl rand::Rng) -> f64 {
        use rand::RngExt;
        match *self {
            Self::Uniform { low, high } => low + (high - low) * rng.random::<f64>(),
            Self::Normal { mean, std } => {
                let z: f64 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
                mean + std * z
            }
            Self::LogUniform { low, high } => {
                (low.ln() + (high.ln() - low.ln()) * rng.random::<f64>()).exp()
            }
        }
    }

    /// Checks the numbers.
    ///
    /// # Errors
    /// A description of the problem.
    pub fn validate(&self) -> Result<(), String> {
        match *self {
            Self::Uniform { low, high }
                if !(low.is_finite() && high.is_finite() && low <= high) =>
            {
                Err(format!(
                    "uniform needs finite low ≤ high, got [{low}, {high}]"
                ))
            }
            Self::Normal { mean, std } if !(mean.is_finite() && std.is_finite() && std > 0.0) => {
                Err(format!(
                    "normal needs a finite mean and std > 0, got N({mean}, {std})"
                ))
            }
            Self::LogUniform { low, high } if !(low > 0.0 && high.is_finite() && low <= high) => {
                Err(format!(
                    "log_uniform needs 0 < low ≤ high, got [{low}, {high}]"
                ))
            }
            _ => Ok(()),
        }
    }
}

/// Linear degradation h(t) = α₁ + α₂ t (eq 7). Local coordinates: (h(t_ref), α₂).
#[derive(Clone, Copy, Debug, Default)]
pub struct Linear;

impl DegradationModel for Linear {
    fn name(&self) -> &'static str {
        "linear"
    }
    fn parameter_names(&self) -> &'static [&'static str] {
        &["alpha1", "alpha2"]
    }
    fn value(&self, theta: &[f64], t: f64) -> f64 {
        theta[0] + theta[1] * t
    }
    fn initial_guess(&self, t: &[f64], y: &[f64]) -> Option<Vec<f64>> {
        let (a, b) = least_squares_line(t, y)?;
        Some(vec![a, b])
    }
    fn to_local(&self, theta: &[f64], t_ref: f64, local: &mut [f64]) {
        local[0] = theta[0] + theta[1] * t_ref;
        local[1] = theta[1];
    }
    fn to_absolute(&self, local: &[f64], t_ref: f64, theta: &mut [f64]) {
        theta[0] = local[0] - local[1] * t_ref;
        theta[1] = local[1];
    }
    fn default_prior(&self, h0: f64, sign: f64) -> Vec<Prior> {
        let s = h0.abs().max(1e-12);
        // Rates up to 0.5 % of h0 per cycle in the degrading direction, a tenth of that the
        // other way (a filter must be able to see "no degradation").
        let (lo, hi) = if sign < 0.0 {
            (-5e-3 * s, 5e-4 * s)
        } else {
            (-5e-4 * s, 5e-3 * s)
        };
        vec![
            Prior::Normal {
                mean: h0,
                std: 0.05 * s,
            },
            Prior::Uniform { low: lo, high: hi },
        ]
    }
}

/// Exponential degradation h(t) = β₁ e^{β₂ t} (eq 8). Local coordinates: (h(t_ref), β₂);
/// advancing the anchor is eq 17.
#[derive(Clone, Copy, Debug, Default)]
pub struct Exponential;

impl DegradationModel for Exponential {
    fn name(&self) -> &'static str {
        "exponential"
    }
    fn parameter_names(&self) -> &'static [&'static str] {
        &["beta1", "beta2"]
    }
    fn value(&self, theta: &[f64], t: f64) -> f64 {
        theta[0] * (theta[1] * t).exp()
    }
    fn initial_guess(&self, t: &[f64], y: &[f64]) -> Option<Vec<f64>> {
        if y.iter().all(|v| *v > 0.0) {
            let logs: Vec<f64> = y.iter().map(|v| v.ln()).collect();
            let (a, b) = least_squares_line(t, &logs)?;
            return Some(vec![a.exp(), b]);
        }
        let (a, b) = least_squares_line(t, y)?;
        (a != 0.0).then(|| vec![a, b / a])
    }
    fn to_local(&self, theta: &[f64], t_ref: f64, local: &mut [f64]) {
        local[0] = theta[0] * (theta[1] * t_ref).exp();
        local[1] = theta[1];
    }
    fn to_absolute(&self, local: &[f64], t_ref: f64, theta: &mut [f64]) {
        theta[0] = local[0] * (-local[1] * t_ref).exp();
        theta[1] = local[1];
    }
    fn restarted_value(&self, theta: &[f64], h0: f64, at: f64, t: f64) -> f64 {
        // The same relative rate β₂ from the new value.
        h0 * (theta[1] * (t - at)).exp()
    }
    fn default_prior(&self, h0: f64, sign: f64) -> Vec<Prior> {
        let s = h0.abs().max(1e-12);
        let (lo, hi) = if sign < 0.0 {
            (-2e-2, 2e-3)
        } else {
            (-2e-3, 2e-2)
        };
        vec![
            Prior::Normal {
                mean: h0,
                std: 0.05 * s,
            },
            Prior::Uniform { low: lo, high: hi },
        ]
    }
}

/// Double exponential h(t) = β₁ e^{β₂ t} + β₃ e^{β₄ t} (eq 23, the quadcopter thrust of
/// Sect. 5.4.2). No anchoring: local coordinates are the absolute ones.
#[derive(Clone, Copy, Debug, Default)]
pub struct DoubleExponential;

impl DegradationModel for DoubleExponential {
    fn name(&self) -> &'static str {
        "double_exponential"
    }
    fn parameter_names(&self) -> &'static [&'static str] {
        &["beta1", "beta2", "beta3", "beta4"]
    }
    fn value(&self, theta: &[f64], t: f64) -> f64 {
        theta[0] * (theta[1] * t).exp() + theta[2] * (theta[3] * t).exp()
    }
    fn initial_guess(&self, t: &[f64], y: &[f64]) -> Option<Vec<f64>> {
        // Baseline: an exponential through the first 60 % of the data; accelerating term: an
        // exponential through the residuals of the last 40 % (with their sign).
        let n = t.len();
        if n < 6 {
            return None;
        }
        let split = (n * 3) / 5;
        let base = Exponential.initial_guess(&t[..split], &y[..split])?;
        let resid: Vec<f64> = t
            .iter()
            .zip(y)
            .map(|(ti, yi)| yi - Exponential.value(&base, *ti))
            .collect();
        let tail = &resid[split..];
        let sign = if tail.iter().sum::<f64>() < 0.0 {
            -1.0
        } else {
            1.0
        };
        let mag: Vec<f64> = tail
            .iter()
            .map(|r| (sign * r).max(1e-12 * base[0].abs().max(1e-300)))
            .collect();
        let acc = Exponential
            .initial_guess(&t[split..], &mag)
            .unwrap_or(vec![1e-6, 0.1]);
        Some(vec![sign * acc[0], acc[1], base[0], base[1]])
    }
    fn default_prior(&self, h0: f64, sign: f64) -> Vec<Prior> {
        let s = h0.abs().max(1e-12);
        let b1 = if sign < 0.0 {
            Prior::Uniform {
                low: -1e-3 * s,
                high: 0.0,
            }
        } else {
            Prior::Uniform {
                low: 0.0,
                high: 1e-3 * s,
            }
        };
        vec![
            b1,
            Prior::Uniform {
                low: 0.0,
                high: 0.2,
            },
            Prior::Normal {
                mean: h0,
                std: 0.05 * s,
            },
            Prior::Uniform {
                low: -0.01,
                high: 0.01,
            },
        ]
    }
}

/// The built-in degradation models, by name (serde `linear`, `exponential`,
/// `double_exponential`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// [`Linear`], eq 7.
    Linear,
    /// [`Exponential`], eq 8.
    Exponential,
    /// [`DoubleExponential`], eq 23.
    DoubleExponential,
}

impl ModelKind {
    /// [`DegradationModel::value`] of the model, dispatched statically (the hot loops of the
    /// MCMC likelihood and the EOL search call it).
    #[inline]
    pub fn value(self, theta: &[f64], t: f64) -> f64 {
        match self {
            Self::Linear => Linear.value(theta, t),
            Self::Exponential => Exponential.value(theta, t),
            Self::DoubleExponential => DoubleExponential.value(theta, t),
        }
    }

    /// The model implementation.
    pub fn model(self) -> &'static dyn DegradationModel {
        match self {
            Self::Linear => &Linear,
            Self::Exponential => &Exponential,
            Self::DoubleExponential => &DoubleExponential,
        }
    }

    /// The paper's choice for a health parameter (Sect. 3.2): k_T linear, T_L and b
    /// exponential.
    pub fn default_for(p: crate::core::physics::HealthParameter) -> Self {
        match p {
            crate::core::physics::HealthParameter::TorqueConstant => Self::Linear,
            _ => Self::Exponential,
        }
    }
}

/// Ordinary least squares y ≈ a + b t. `None` with fewer than 2 points or constant t.
pub fn least_squares_line(t: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let n = t.len().min(y.len());
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let tm = t[..n].iter().sum::<f64>() / nf;
    let ym = y[..n].iter().sum::<f64>() / nf;
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (ti, yi) in t[..n].iter().zip(&y[..n]) {
        sxx += (ti - tm) * (ti - tm);
        sxy += (ti - tm) * (yi - ym);
    }
    if sxx <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    Some((ym - b * tm, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_coordinates_round_trip_and_eq17() {
        let theta = [0.05, 3.9e-3];
        let mut local = [0.0; 2];
        Exponential.to_local(&theta, 109.0, &mut local);
        assert!((local[0] - 0.05 * (3.9e-3f64 * 109.0).exp()).abs() < 1e-15);
        // eq 17: advancing the anchor by Δt multiplies the level by exp(β Δt).
        let mut next = [0.0; 2];
        Exponential.to_local(&theta, 110.0, &mut next);
        assert!((next[0] - (3.9e-3f64).exp() * local[0]).abs() < 1e-15);
        let mut back = [0.0; 2];
        Exponential.to_absolute(&local, 109.0, &mut back);
        assert!((back[0] - theta[0]).abs() < 1e-15 && back[1] == theta[1]);
        Linear.to_local(&[1.28, -5.8e-4], 100.0, &mut local);
        assert!((local[0] - (1.28 - 0.058)).abs() < 1e-12);
    }

    #[test]
    fn initial_guesses_recover_noise_free_parameters() {
        let t: Vec<f64> = (0..50).map(f64::from).collect();
        let y: Vec<f64> = t.iter().map(|t| 0.05 * (3.9e-3 * t).exp()).collect();
        let g = Exponential.initial_guess(&t, &y).unwrap();
        assert!((g[0] - 0.05).abs() < 1e-12 && (g[1] - 3.9e-3).abs() < 1e-12);
        let y: Vec<f64> = t.iter().map(|t| 1.28 - 5.8e-4 * t).collect();
        let g = Linear.initial_guess(&t, &y).unwrap();
        assert!((g[0] - 1.28).abs() < 1e-12 && (g[1] + 5.8e-4).abs() < 1e-12);
        assert!(Linear.initial_guess(&[1.0], &[2.0]).is_none());
    }

    #[test]
    fn restart_keeps_the_fitted_rate() {
        let v = Exponential.restarted_value(&[0.06, 0.004], 0.05, 100.0, 110.0);
        assert!((v - 0.05 * 0.04f64.exp()).abs() < 1e-15);
        let v = Linear.restarted_value(&[1.2, -1e-3], 1.28, 100.0, 110.0);
        assert!((v - (1.28 - 0.01)).abs() < 1e-12);
    }
}
