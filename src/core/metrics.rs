//! Prognostic performance metrics, after Saxena, Celaya, Saha, Saha & Goebel (2010), "Metrics for
//! offline evaluation of prognostic performance", IJPHM 1(1), plus the PHM08 challenge score,
//! prediction-interval coverage and the CRPS.
//!
//! Notation: a run is a sequence of predictions made at times t_i (cycles), each with a
//! predicted RUL r(i) (a point: the median, or samples) and the true RUL r*(i) = EOL* − t_i.
//! t_P is the time of the first prediction. All accuracy metrics are on RUL, not on the time of
//! event. No I/O, no randomness.

use serde::{Deserialize, Serialize};

/// One RUL prediction of a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RulPrediction {
    /// Time the prediction is made, t_i (cycles).
    pub time: f64,
    /// Predicted RUL r(i) (cycles; the median if the prediction is a distribution).
    pub predicted: f64,
    /// True RUL r*(i) = EOL* − t_i.
    pub truth: f64,
}

/// The α-bound test of the prognostic horizon: r* − α·EOL* ≤ r ≤ r* + α·EOL* (bounds of constant
/// width, a fraction α of the true EOL).
pub fn within_horizon_bounds(p: &RulPrediction, alpha: f64, true_eol: f64) -> bool {
    let half = alpha * true_eol;
    p.truth - half <= p.predicted && p.predicted <= p.truth + half
}

/// Prognostic horizon PH = EOL* − t_{i_α}, where i_α is the first prediction from which every
/// prediction of the run (in time order) stays within the α-bounds r* ± α·EOL*. `None` if the
/// last prediction is outside (the run never settles).
pub fn prognostic_horizon(run: &[RulPrediction], alpha: f64, true_eol: f64) -> Option<f64> {
    let mut first = None;
    for (i, p) in run.iter().enumerate() {
        if within_horizon_bounds(p, alpha, true_eol) {
            first.get_or_insert(i);
        } else {
            first = None;
        }
    }
    first.map(|i| true_eol - run[i].time)
}

/// The α-λ test at one prediction: (1 − α)·r* ≤ r ≤ (1 + α)·r* (a cone shrinking to the EOL).
pub fn alpha_lambda_point(p: &RulPrediction, alpha: f64) -> bool {
    (1.0 - alpha) * p.truth <= p.predicted && p.predicted <= (1.0 + alpha) * p.truth
}

/// The α-λ test with a distribution: the fraction of RUL `samples` inside the α-cone around
/// `truth` is at least β (Saxena et al.'s β-criterion).
pub fn alpha_lambda_samples(samples: &[f64], truth: f64, alpha: f64, beta: f64) -> bool {
    if samples.is_empty() {
        return false;
    }
    let inside = samples
        .iter()
        .filter(|r| (1.0 - alpha) * truth <= **r && **r <= (1.0 + alpha) * truth)
        .count();
    inside as f64 / samples.len() as f64 >= beta
}

/// The time t_λ = t_P + λ (EOL* − t_P) at which the α-λ accuracy and the relative accuracy are
/// evaluated.
pub fn lambda_time(first_prediction: f64, true_eol: f64, lambda: f64) -> f64 {
    first_prediction + lambda * (true_eol - first_prediction)
}

/// Relative accuracy RA = 1 − |r* − r| / r*. NaN if r* = 0.
pub fn relative_accuracy(p: &RulPrediction) -> f64 {
    if p.truth == 0.0 {
        return f64::NAN;
    }
    1.0 - (p.truth - p.predicted).abs() / p.truth
}

/// Cumulative relative accuracy CRA = Σ w_i RA_i / Σ w_i over the predictions of the run (uniform
/// weights if `weights` is `None`). Predictions with r* = 0 are skipped.
pub fn cumulative_relative_accuracy(run: &[RulPrediction], weights: Option<&[f64]>) -> f64 {
    let mut num = 0.0;
    let mut den = 0.0;
    for (i, p) in run.iter().enumerate() {
        let ra = relative_accuracy(p);
        if ra.is_nan() {
            continue;
        }
        let w = weights.map_or(1.0, |w| w[i]);
        num += w * ra;
        den += w;
    }
    num / den
}

/// Convergence of a metric M(i) over a run (Saxena et al. 2010): the Euclidean distance from
/// (t_P, 0) to the centroid (x_c, y_c) of the area under M, with
/// x_c = ½ Σ (t_{i+1}² − t_i²) M(i) / Σ (t_{i+1} − t_i) M(i),
/// y_c = ½ Σ (t_{i+1} − t_i) M(i)² / Σ (t_{i+1} − t_i) M(i), sums over consecutive prediction
/// times. Smaller is faster convergence. `metric` is an error-like quantity (e.g. |r − r*|);
/// NaN with fewer than two times or zero area.
pub fn convergence(times: &[f64], metric: &[f64]) -> f64 {
    let n = times.len().min(metric.len());
    if n < 2 {
        return f64::NAN;
    }
    let (mut area, mut xs, mut ys) = (0.0, 0.0, 0.0);
    for i in 0..n - 1 {
        let dt = times[i + 1] - times[i];
        area += dt * metric[i];
        xs += 0.5 * (times[i + 1] * times[i + 1] - times[i] * times[i]) * metric[i];
        ys += 0.5 * dt * metric[i] * metric[i];
    }
    if area == 0.0 {
        return f64::NAN;
    }
    let (xc, yc) = (xs / area, ys / area);
    ((xc - times[0]).powi(2) + yc * yc).sqrt()
}

/// PHM08 challenge score of one prediction, d = r − r* (predicted minus true RUL): early
/// (d < 0) e^{−d/13} − 1, late (d ≥ 0) e^{d/10} − 1. Late predictions cost more.
pub fn phm08_score(predicted: f64, truth: f64) -> f64 {
    let d = predicted - truth;
    if d < 0.0 {
        (-d / 13.0).exp() - 1.0
    } else {
        (d / 10.0).exp() - 1.0
    }
}

/// Sum of [`phm08_score`] over a run.
pub fn phm08_total(run: &[RulPrediction]) -> f64 {
    run.iter().map(|p| phm08_score(p.predicted, p.truth)).sum()
}

/// Prediction-interval coverage probability and mean width: the fraction of intervals
/// `(lower, upper)` containing their truth, and the mean of `upper − lower`.
pub fn picp(intervals: &[(f64, f64)], truths: &[f64]) -> (f64, f64) {
    let n = intervals.len().min(truths.len());
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let inside = intervals
        .iter()
        .zip(truths)
        .filter(|((l, u), y)| *l <= **y && **y <= *u)
        .count();
    let width = intervals[..n].iter().map(|(l, u)| u - l).sum::<f64>() / n as f64;
    (inside as f64 / n as f64, width)
}

/// Continuous ranked probability score of the empirical distribution of `samples` at the
/// observation `y`: CRPS = E|X − y| − ½ E|X − X′| (Gneiting & Raftery 2007), exact for the
/// empirical CDF (the pair expectation uses all n² pairs). Lower is better; it reduces to the
/// absolute error for a single sample. NaN for no samples.
pub fn crps(samples: &[f64], y: f64) -> f64 {
    let n = samples.len();
    if n == 0 {
        return f64::NAN;
    }
    let mut s = samples.to_vec();
    s.sort_by(f64::total_cmp);
    let nf = n as f64;
    let abs_err = s.iter().map(|x| (x - y).abs()).sum::<f64>() / nf;
    // Σ_{i,j} |x_i − x_j| = 2 Σ_i (2i − n − 1) x_(i), i = 1..n on sorted values.
    let pairs: f64 = s
        .iter()
        .enumerate()
        .map(|(i, x)| (2.0 * (i as f64 + 1.0) - nf - 1.0) * x)
        .sum::<f64>()
        * 2.0;
    abs_err - 0.5 * pairs / (nf * nf)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(time: f64, predicted: f64, truth: f64) -> RulPrediction {
        RulPrediction {
            time,
            predicted,
            truth,
        }
    }

    #[test]
    fn phm08_score_is_asymmetric() {
        assert!((phm08_score(87.0, 100.0) - (1f64.exp() - 1.0)).abs() < 1e-12); // 13 early
        assert!((phm08_score(110.0, 100.0) - (1f64.exp() - 1.0)).abs() < 1e-12); // 10 late
        assert_eq!(phm08_score(5.0, 5.0), 0.0);
        assert!(phm08_score(90.0, 100.0) < phm08_score(110.0, 100.0));
        assert!(
            (phm08_total(&[p(0.0, 87.0, 100.0), p(1.0, 110.0, 100.0)]) - 2.0 * (1f64.exp() - 1.0))
                .abs()
                < 1e-12
        );
    }

    #[test]
    fn relative_and_cumulative_accuracy() {
        assert!((relative_accuracy(&p(0.0, 90.0, 100.0)) - 0.9).abs() < 1e-12);
        assert!((relative_accuracy(&p(0.0, 120.0, 100.0)) - 0.8).abs() < 1e-12);
        let run = [p(0.0, 90.0, 100.0), p(50.0, 40.0, 50.0)]; // RA 0.9 and 0.8
        assert!((cumulative_relative_accuracy(&run, None) - 0.85).abs() < 1e-12);
        assert!(
            (cumulative_relative_accuracy(&run, Some(&[1.0, 3.0])) - (0.9 + 2.4) / 4.0).abs()
                < 1e-12
        );
    }

    #[test]
    fn alpha_lambda_cone() {
        assert!(alpha_lambda_point(&p(50.0, 45.0, 50.0), 0.2)); // [40, 60]
        assert!(!alpha_lambda_point(&p(50.0, 65.0, 50.0), 0.2));
        assert!(alpha_lambda_samples(
            &[41.0, 45.0, 59.0, 70.0],
            50.0,
            0.2,
            0.75
        ));
        assert!(!alpha_lambda_samples(
            &[41.0, 45.0, 61.0, 70.0],
            50.0,
            0.2,
            0.75
        ));
        assert_eq!(lambda_time(20.0, 100.0, 0.5), 60.0);
    }

    #[test]
    fn prognostic_horizon_needs_the_run_to_stay_inside() {
        // EOL 100, α = 0.1 → bounds ±10 around r*.
        let run = [
            p(10.0, 60.0, 90.0),
            p(20.0, 95.0, 80.0),
            p(30.0, 75.0, 70.0),
            p(40.0, 62.0, 60.0),
        ];
        assert_eq!(prognostic_horizon(&run, 0.1, 100.0), Some(70.0));
        let leaves = [p(10.0, 90.0, 90.0), p(20.0, 95.0, 80.0)];
        assert_eq!(prognostic_horizon(&leaves, 0.1, 100.0), None);
    }

    #[test]
    fn convergence_centroid_by_hand() {
        // One segment [0, 10] with M = 2: x_c = ½·100·2 / 20 = 5, y_c = ½·10·4 / 20 = 1.
        assert!((convergence(&[0.0, 10.0], &[2.0, 0.0]) - 26f64.sqrt()).abs() < 1e-12);
        // A metric that falls faster has its centroid nearer to t_P.
        let t = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert!(
            convergence(&t, &[4.0, 1.0, 0.5, 0.2, 0.0])
                < convergence(&t, &[4.0, 3.0, 2.0, 1.0, 0.0])
        );
    }

    #[test]
    fn coverage_and_width() {
        let (c, w) = picp(&[(0.0, 10.0), (5.0, 6.0)], &[5.0, 7.0]);
        assert_eq!((c, w), (0.5, 5.5));
    }

    #[test]
    fn crps_by_hand() {
        // Samples {0, 1}, y = 0: ∫ (F − 1{x ≥ 0})² = ∫₀¹ 0.25 = 0.25.
        assert!((crps(&[0.0, 1.0], 0.0) - 0.25).abs() < 1e-12);
        assert!((crps(&[3.0], 5.0) - 2.0).abs() < 1e-12);
        // Symmetric samples around y: {−1, 1} at 0 → E|X| = 1, ½E|X−X′| = ½·1 → 0.5.
        assert!((crps(&[1.0, -1.0], 0.0) - 0.5).abs() < 1e-12);
    }
}
