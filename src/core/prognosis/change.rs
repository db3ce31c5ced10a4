//! Trend-change check of a fit: a prognosis must not be confidently wrong in silence when the
//! degradation changed its trend (the reaction wheel of Sect. 4: friction slow, then
//! accelerating).
//!
//! **Posterior predictive check of the recent residuals.** Extrapolation starts from the end of
//! the history, so what matters is whether the fitted trajectories explain the most recent
//! cycles. For each component j and each trailing window of W ∈ {n/20, n/10, n/5} observations
//! (at least 8) the standardised mean residual
//!
//! ```text
//! z_j(W) = Σ_{last W} (y_k − ŷ_k) / (σ̂_j √W)
//! ```
//!
//! is about N(0, 1) when the model is right (ŷ_k the posterior-median trajectory at cycle k;
//! its own uncertainty makes |z| a little larger, by √(1 + W·var(ŷ)/σ²) ≈ 1.2 for W = n/5). σ̂_j
//! is the model-free noise scale of the series, the median absolute first difference over
//! 0.6745·√2: differencing removes any trend that moves slower than the noise per cycle, so
//! σ̂ does not absorb the misfit it is meant to measure (a fit's own σ does). A trend change
//! that the model cannot follow leaves a run of same-sign residuals at the end and |z| grows
//! like √W × bias/σ.
//!
//! **Where the change is.** The cycle τ minimising the two-segment least-squares cost: a line
//! before τ (the slow regime), the component's own model after it (exponential through a
//! log-linear fit when the data are positive). The prognosis is then refitted from τ (the data
//! after the change describe the trend that will continue) and checked again.

use crate::core::degradation::model::least_squares_line;
use crate::core::degradation::{HealthPosterior, ModelKind, Observation};
use crate::core::physics::HealthParameter;
use serde::{Deserialize, Serialize};

/// |z| above which the recent residuals are called a misfit.
pub const MISFIT_Z: f64 = 5.0;

/// The result of the residual check of one fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ResidualCheck {
    /// The component with the largest |z|.
    pub parameter: HealthParameter,
    /// Its standardised mean residual over the trailing window (signed: > 0 the data are
    /// above the fit).
    pub z: f64,
    /// The window (observations).
    pub window: usize,
    /// True if |z| > [`MISFIT_Z`].
    pub misfit: bool,
}

/// What the trend-change check did (the report's `fit.trend_change`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct TrendChange {
    /// The residual check of the fit on the whole history.
    pub initial_check: ResidualCheck,
    /// The located change cycle (the fit then starts there), if the check failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub change_cycle: Option<u32>,
    /// The residual check of the refit from the change cycle.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refit_check: Option<ResidualCheck>,
    /// True when the prognosis uses the refit: only a refit that explains the recent cycles
    /// better than the first fit (smaller |z|) replaces it. A fit whose misfit comes from the
    /// fitting method itself (e.g. a small particle cloud lagging a smooth trend) is not made
    /// worse by cutting its history.
    #[serde(default)]
    pub refit_used: bool,
}

/// Model-free noise scale of a series: MAD of the first differences / (0.6745 √2).
pub fn difference_noise_scale(y: &[f64]) -> f64 {
    if y.len() < 3 {
        return f64::NAN;
    }
    let mut d: Vec<f64> = y.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    d.sort_by(f64::total_cmp);
    let mad = d[d.len() / 2];
    mad / (0.6745 * std::f64::consts::SQRT_2)
}

/// The posterior-median trajectory of component `j` at `cycles` (≤ 200 samples evenly spaced).
fn median_trajectory(posterior: &HealthPosterior, j: usize, cycles: &[f64]) -> Vec<f64> {
    let n = posterior.len();
    let k = n.clamp(1, 200);
    let model = posterior.components[j].model.model();
    let picks: Vec<usize> = (0..k).map(|i| i * n / k).collect();
    cycles
        .iter()
        .map(|&t| {
            let mut v: Vec<f64> = picks
                .iter()
                .map(|&s| model.value(posterior.theta(s, j), t))
                .collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect()
}

/// The residual check of `posterior` against the observations it was fitted to (`data`, the
/// fit's window). `None` if there are too few observations (< 16) or no usable noise scale.
pub fn residual_check(posterior: &HealthPosterior, data: &[Observation]) -> Option<ResidualCheck> {
    let n = data.len();
    if n < 16 || posterior.is_empty() {
        return None;
    }
    let mut best: Option<ResidualCheck> = None;
    for (j, c) in posterior.components.iter().enumerate() {
        let y: Vec<f64> = data.iter().map(|o| o.values[j]).collect();
        let sigma = difference_noise_scale(&y);
        if !(sigma.is_finite() && sigma > 0.0) {
            continue;
        }
        let mut windows = vec![(n / 20).max(8), (n / 10).max(8), (n / 5).max(8)];
        windows.dedup();
        for w in windows.into_iter().filter(|w| *w <= n / 2) {
            let tail = &data[n - w..];
            let t: Vec<f64> = tail.iter().map(|o| f64::from(o.cycle)).collect();
            let pred = median_trajectory(posterior, j, &t);
            let sum: f64 = tail.iter().zip(&pred).map(|(o, p)| o.values[j] - p).sum();
            let z = sum / (sigma * (w as f64).sqrt());
            if best.as_ref().is_none_or(|b| z.abs() > b.z.abs()) {
                best = Some(ResidualCheck {
                    parameter: c.parameter,
                    z,
                    window: w,
                    misfit: z.abs() > MISFIT_Z,
                });
            }
        }
    }
    best
}

fn sse_line(t: &[f64], y: &[f64]) -> f64 {
    match least_squares_line(t, y) {
        Some((a, b)) => t
            .iter()
            .zip(y)
            .map(|(ti, yi)| (yi - a - b * ti).powi(2))
            .sum(),
        None => f64::INFINITY,
    }
}

fn sse_model(model: ModelKind, t: &[f64], y: &[f64]) -> f64 {
    match model {
        ModelKind::Exponential if y.iter().all(|v| *v > 0.0) => {
            let logs: Vec<f64> = y.iter().map(|v| v.ln()).collect();
            match least_squares_line(t, &logs) {
                Some((a, b)) => t
                    .iter()
                    .zip(y)
                    .map(|(ti, yi)| (yi - (a + b * ti).exp()).powi(2))
                    .sum(),
                None => f64::INFINITY,
            }
        }
        _ => sse_line(t, y),
    }
}

/// The change cycle of component `j`'s series: the τ minimising the two-segment cost (a line
/// before, the model after), each segment at least max(8, n/20) observations. `None` if the
/// series is too short.
pub fn locate_change(data: &[Observation], j: usize, model: ModelKind) -> Option<u32> {
    let n = data.len();
    let min_seg = (n / 20).max(8);
    if n < 2 * min_seg {
        return None;
    }
    let t: Vec<f64> = data.iter().map(|o| f64::from(o.cycle)).collect();
    let y: Vec<f64> = data.iter().map(|o| o.values[j]).collect();
    (min_seg..=n - min_seg)
        .map(|k| {
            (
                k,
                sse_line(&t[..k], &y[..k]) + sse_model(model, &t[k..], &y[k..]),
            )
        })
        .filter(|(_, c)| c.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| data[k].cycle)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::degradation::ComponentModel;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn series(f: impl Fn(f64) -> f64, n: u32, sigma: f64, seed: u64) -> Vec<Observation> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let e = Normal::new(0.0, sigma).unwrap();
        (0..n)
            .map(|k| Observation {
                cycle: k,
                values: vec![f(f64::from(k)) + e.sample(&mut rng)],
                covariance: None,
            })
            .collect()
    }

    fn posterior_of(theta: Vec<f64>, model: ModelKind) -> HealthPosterior {
        HealthPosterior {
            components: vec![ComponentModel {
                parameter: HealthParameter::Friction,
                model,
            }],
            fit_start: 0,
            current_cycle: 0,
            samples: vec![theta],
        }
    }

    #[test]
    fn difference_scale_recovers_the_noise_under_a_trend() {
        let d = series(|t| 1.0 + 0.01 * t, 2000, 0.5, 1);
        let y: Vec<f64> = d.iter().map(|o| o.values[0]).collect();
        let s = difference_noise_scale(&y);
        assert!((s - 0.5).abs() < 0.05, "σ̂ = {s}");
    }

    #[test]
    fn right_model_passes_and_a_missed_acceleration_fails() {
        // The true exponential: |z| stays small.
        let truth = |t: f64| 1e-5 * (2e-3 * t).exp();
        let d = series(truth, 600, 2e-7, 2);
        let c =
            residual_check(&posterior_of(vec![1e-5, 2e-3], ModelKind::Exponential), &d).unwrap();
        assert!(!c.misfit && c.z.abs() < 4.0, "{c:?}");
        // Slow, then accelerating after 430, fitted as if it were slow throughout.
        let changed = |t: f64| 1e-5 + 1e-9 * t + 1e-5 * ((4e-3 * (t - 430.0).max(0.0)).exp() - 1.0);
        let d = series(changed, 600, 2e-7, 3);
        let c = residual_check(&posterior_of(vec![1e-5, 1e-9], ModelKind::Linear), &d).unwrap();
        assert!(c.misfit && c.z > 0.0, "{c:?}");
        let tau = locate_change(&d, 0, ModelKind::Exponential).unwrap();
        assert!((400..=480).contains(&tau), "τ = {tau}");
    }
}
