//! A generic extended Kalman filter over a model trait (adskalman-style): the model provides the
//! transition, its Jacobian and the measurement; the filter state is a value passed in and out
//! ([`GaussianState`]) so it can be stored and resumed. The covariance update is Joseph form.
//!
//! This is the reference implementation; the motor filter in [`super::motor`] is a
//! structure-exploiting specialisation of exactly these equations (a test checks they agree).

use nalgebra::{SMatrix, SVector};

/// Mean and covariance of a Gaussian state estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaussianState<const N: usize> {
    /// State mean x.
    pub mean: SVector<f64, N>,
    /// State covariance P (symmetric positive definite).
    pub covariance: SMatrix<f64, N, N>,
}

/// A discrete-time non-linear model `x_{k+1} = f(x_k, u_k) + w`, `z_k = g(x_k) + v`.
#[allow(non_snake_case)]
pub trait Model<const N: usize, const M: usize> {
    /// Control input type (e.g. the voltage of the sample).
    type Input: Copy;
    /// f(x, u).
    fn transition(&self, x: &SVector<f64, N>, u: Self::Input) -> SVector<f64, N>;
    /// ∂f/∂x at (x, u).
    fn transition_jacobian(&self, x: &SVector<f64, N>, u: Self::Input) -> SMatrix<f64, N, N>;
    /// g(x).
    fn measurement(&self, x: &SVector<f64, N>) -> SVector<f64, M>;
    /// ∂g/∂x at x.
    fn measurement_jacobian(&self, x: &SVector<f64, N>) -> SMatrix<f64, M, N>;
}

/// A filter step failed numerically.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FilterError {
    /// The innovation covariance H P Hᵀ + R lost positive definiteness.
    #[error("innovation covariance is not positive definite at sample {step}")]
    CovarianceNotPositiveDefinite {
        /// Sample index.
        step: usize,
    },
    /// The state or covariance became NaN or infinite.
    #[error("filter state became non-finite at sample {step}")]
    NonFinite {
        /// Sample index.
        step: usize,
    },
}

/// Prediction: x⁻ = f(x, u), P⁻ = F P Fᵀ + Q.
pub fn predict<const N: usize, const M: usize, Mo: Model<N, M>>(
    model: &Mo,
    state: &GaussianState<N>,
    input: Mo::Input,
    process_noise: &SMatrix<f64, N, N>,
) -> GaussianState<N> {
    let f = model.transition_jacobian(&state.mean, input);
    GaussianState {
        mean: model.transition(&state.mean, input),
        covariance: f * state.covariance * f.transpose() + process_noise,
    }
}

/// What an update saw: the innovation d = z − g(x⁻), its covariance S and the gain K.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateInfo<const N: usize, const M: usize> {
    /// Innovation d.
    pub innovation: SVector<f64, M>,
    /// Innovation covariance S = H P⁻ Hᵀ + R.
    pub innovation_covariance: SMatrix<f64, M, M>,
    /// Kalman gain K.
    pub gain: SMatrix<f64, N, M>,
}

/// Measurement update with the Joseph-form covariance
/// P = (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ, which stays symmetric positive semi-definite
/// under rounding.
///
/// # Errors
/// [`FilterError`] if S is not positive definite or the result is non-finite.
pub fn update<const N: usize, const M: usize, Mo: Model<N, M>>(
    model: &Mo,
    prior: &GaussianState<N>,
    z: &SVector<f64, M>,
    measurement_noise: &SMatrix<f64, M, M>,
    step: usize,
) -> Result<(GaussianState<N>, UpdateInfo<N, M>), FilterError> {
    let h = model.measurement_jacobian(&prior.mean);
    let innovation = z - model.measurement(&prior.mean);
    let s = h * prior.covariance * h.transpose() + measurement_noise;
    let chol = s
        .cholesky()
        .ok_or(FilterError::CovarianceNotPositiveDefinite { step })?;
    // K = P Hᵀ S⁻¹, solved through the Cholesky factor rather than an explicit inverse.
    let gain = chol.solve(&(h * prior.covariance)).transpose();
    let mean = prior.mean + gain * innovation;
    let i_kh = SMatrix::<f64, N, N>::identity() - gain * h;
    let covariance =
        i_kh * prior.covariance * i_kh.transpose() + gain * measurement_noise * gain.transpose();
    if !mean.iter().chain(covariance.iter()).all(|v| v.is_finite()) {
        return Err(FilterError::NonFinite { step });
    }
    Ok((
        GaussianState { mean, covariance },
        UpdateInfo {
            innovation,
            innovation_covariance: s,
            gain,
        },
    ))
}
