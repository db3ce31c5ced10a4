//! First-prediction-time (FPT) detection with a Gaussian naive Bayes classifier (Sect. 5.3.3):
//! the cycle at which a health series leaves its normal condition and starts to degrade.
//!
//! Features of cycle k (both oriented so that degradation is positive, `sign` = +1 for a
//! parameter that degrades upward): the deviation from the baseline (the median of the
//! normal training window) and the least-squares slope over the trailing `slope_window`
//! cycles. The normal class is trained on the first `normal_fraction` of the series, the
//! degrading class on the last `degraded_fraction`; each class is a product of independent
//! Gaussians (the naive Bayes assumption) with equal priors. The FPT is the first cycle that
//! starts a run of `consecutive` cycles classified as degrading.

use super::model::least_squares_line;
use serde::{Deserialize, Serialize};

/// Classifier settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NaiveBayesOptions {
    /// Fraction of the series, from the start, that trains the normal class (default 0.3).
    pub normal_fraction: f64,
    /// Fraction, from the end, that trains the degrading class (default 0.15).
    pub degraded_fraction: f64,
    /// Trailing window of the slope feature, cycles (default 5).
    pub slope_window: usize,
    /// Consecutive degrading cycles that confirm the onset (default 3).
    pub consecutive: usize,
}

impl Default for NaiveBayesOptions {
    fn default() -> Self {
        Self {
            normal_fraction: 0.3,
            degraded_fraction: 0.15,
            slope_window: 5,
            consecutive: 3,
        }
    }
}

/// Gaussian naive Bayes over feature vectors, two classes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NaiveBayes {
    /// Per class (0 normal, 1 degrading): per-feature mean.
    pub mean: [Vec<f64>; 2],
    /// Per class: per-feature variance (floored).
    pub variance: [Vec<f64>; 2],
}

impl NaiveBayes {
    /// Trains on feature rows of the two classes. `None` if a class is empty.
    pub fn train(normal: &[Vec<f64>], degrading: &[Vec<f64>]) -> Option<Self> {
        if normal.is_empty() || degrading.is_empty() {
            return None;
        }
        let f = normal[0].len();
        let stats = |rows: &[Vec<f64>]| -> (Vec<f64>, Vec<f64>) {
            let n = rows.len() as f64;
            let mean: Vec<f64> = (0..f)
                .map(|k| rows.iter().map(|r| r[k]).sum::<f64>() / n)
                .collect();
            let var: Vec<f64> = (0..f)
                .map(|k| rows.iter().map(|r| (r[k] - mean[k]).powi(2)).sum::<f64>() / n)
                .collect();
            (mean, var)
        };
        let (m0, mut v0) = stats(normal);
        let (m1, mut v1) = stats(degrading);
        // Variance floor: a class with (near) constant features must not get a zero variance.
        for k in 0..f {
            let floor = 1e-6 * (v0[k] + v1[k]).max((m0[k] - m1[k]).powi(2)).max(1e-300);
            v0[k] = v0[k].max(floor);
            v1[k] = v1[k].max(floor);
        }
        Some(Self {
            mean: [m0, m1],
            variance: [v0, v1],
        })
    }

    /// log p(x | class) up to the common constant.
    pub fn log_likelihood(&self, class: usize, x: &[f64]) -> f64 {
        x.iter()
            .enumerate()
            .map(|(k, xk)| {
                let v = self.variance[class][k];
                -0.5 * (xk - self.mean[class][k]).powi(2) / v - 0.5 * v.ln()
            })
            .sum()
    }

    /// True if `x` is more likely degrading than normal (equal priors).
    pub fn is_degrading(&self, x: &[f64]) -> bool {
        self.log_likelihood(1, x) > self.log_likelihood(0, x)
    }
}

/// The two features of every cycle of `series` (see the module docs).
pub fn features(
    series: &[(u32, f64)],
    sign: f64,
    baseline: f64,
    slope_window: usize,
) -> Vec<Vec<f64>> {
    let w = slope_window.max(2);
    (0..series.len())
        .map(|k| {
            let lo = (k + 1).saturating_sub(w);
            let (t, y): (Vec<f64>, Vec<f64>) = series[lo..=k]
                .iter()
                .map(|(c, v)| (f64::from(*c), *v))
                .unzip();
            let slope = least_squares_line(&t, &y).map_or(0.0, |(_, b)| b);
            vec![sign * (series[k].1 - baseline), sign * slope]
        })
        .collect()
}

/// The first prediction time of `series` ((cycle, value), increasing cycles) for a parameter
/// degrading in direction `sign`. `None` if the series is too short (< 12 cycles), the trained
/// degrading class does not deviate in the degrading direction, or no run of degrading cycles
/// is found.
pub fn first_prediction_time(
    series: &[(u32, f64)],
    sign: f64,
    opts: &NaiveBayesOptions,
) -> Option<u32> {
    let n = series.len();
    if n < 12 {
        return None;
    }
    let n_normal = ((opts.normal_fraction * n as f64) as usize)
        .max(5)
        .min(n - 3);
    let n_deg = ((opts.degraded_fraction * n as f64) as usize)
        .max(3)
        .min(n - n_normal);
    let mut base: Vec<f64> = series[..n_normal].iter().map(|x| x.1).collect();
    base.sort_by(f64::total_cmp);
    let baseline = base[base.len() / 2];
    let x = features(series, sign, baseline, opts.slope_window);
    let nb = NaiveBayes::train(&x[..n_normal], &x[n - n_deg..])?;
    // The degrading class must actually be degraded: beyond the normal spread.
    if nb.mean[1][0] <= nb.mean[0][0] + 2.0 * nb.variance[0][0].sqrt() {
        return None;
    }
    let c = opts.consecutive.max(1);
    let labels: Vec<bool> = x.iter().map(|xi| nb.is_degrading(xi)).collect();
    (0..=n - c)
        .find(|&k| labels[k..k + c].iter().all(|l| *l))
        .map(|k| series[k].0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn detects_the_onset_of_a_thrust_decay() {
        // Flat maximum thrust until cycle 30, then an accelerating decay (Sect. 5.4.2 shape).
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let noise = Normal::new(0.0, 0.0008).unwrap();
        let series: Vec<(u32, f64)> = (0..48u32)
            .map(|k| {
                let t = f64::from(k);
                let decay = if t > 30.0 {
                    2e-3 * ((0.15 * (t - 30.0)).exp() - 1.0)
                } else {
                    0.0
                };
                (k, 0.24 - decay + noise.sample(&mut rng))
            })
            .collect();
        let fpt = first_prediction_time(&series, -1.0, &NaiveBayesOptions::default()).unwrap();
        assert!((30..=40).contains(&fpt), "FPT {fpt}");
    }

    #[test]
    fn no_onset_in_a_flat_series() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.001).unwrap();
        let series: Vec<(u32, f64)> = (0..100u32)
            .map(|k| (k, 1.0 + noise.sample(&mut rng)))
            .collect();
        assert_eq!(
            first_prediction_time(&series, 1.0, &NaiveBayesOptions::default()),
            None
        );
    }
}
