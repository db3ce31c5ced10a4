//! Samples of an uncertain scalar and their summaries: median, quantiles, central intervals.
//!
//! Quantiles use linear interpolation between order statistics (Hyndman & Fan type 7, the
//! default of R and NumPy). No I/O, no randomness.

use serde::{Deserialize, Serialize};

/// A median with a central predictive interval `[lower, upper]` at some level.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The median (50 % quantile).
    pub median: f64,
    /// The (1 − level)/2 quantile.
    pub lower: f64,
    /// The (1 + level)/2 quantile.
    pub upper: f64,
}

impl Interval {
    /// True if `x` lies in `[lower, upper]`.
    pub fn contains(&self, x: f64) -> bool {
        self.lower <= x && x <= self.upper
    }

    /// `upper − lower`.
    pub fn width(&self) -> f64 {
        self.upper - self.lower
    }

    /// The interval with `f` applied to the three numbers (monotone increasing `f` only).
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Self {
            median: f(self.median),
            lower: f(self.lower),
            upper: f(self.upper),
        }
    }
}

/// Samples of one uncertain scalar, kept sorted (non-finite values are rejected on input).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Samples {
    sorted: Vec<f64>,
}

impl Samples {
    /// Sorts the values; NaN values are dropped (±∞ are kept: "never fails" is a valid sample).
    pub fn new(mut values: Vec<f64>) -> Self {
        values.retain(|v| !v.is_nan());
        values.sort_by(f64::total_cmp);
        Self { sorted: values }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.sorted.len()
    }

    /// True if there is no sample.
    pub fn is_empty(&self) -> bool {
        self.sorted.is_empty()
    }

    /// The sorted values.
    pub fn as_slice(&self) -> &[f64] {
        &self.sorted
    }

    /// The `q` quantile, `q ∈ [0, 1]` (type 7). `None` if there is no sample.
    pub fn quantile(&self, q: f64) -> Option<f64> {
        quantile_sorted(&self.sorted, q)
    }

    /// The median.
    pub fn median(&self) -> Option<f64> {
        self.quantile(0.5)
    }

    /// The arithmetic mean (may be ±∞).
    pub fn mean(&self) -> Option<f64> {
        (!self.is_empty()).then(|| self.sorted.iter().sum::<f64>() / self.len() as f64)
    }

    /// Median and central interval at `level` (e.g. 0.95 → 2.5 % and 97.5 % quantiles).
    pub fn interval(&self, level: f64) -> Option<Interval> {
        let a = (1.0 - level.clamp(0.0, 1.0)) / 2.0;
        Some(Interval {
            median: self.quantile(0.5)?,
            lower: self.quantile(a)?,
            upper: self.quantile(1.0 - a)?,
        })
    }

    /// Fraction of samples strictly greater than `x` (e.g. P(EOL > c + N): survival).
    pub fn fraction_above(&self, x: f64) -> f64 {
        if self.is_empty() {
            return f64::NAN;
        }
        let below_or_equal = self.sorted.partition_point(|v| *v <= x);
        (self.len() - below_or_equal) as f64 / self.len() as f64
    }
}

/// The `q` quantile of sorted, NaN-free values (type 7: linear between order statistics).
pub fn quantile_sorted(sorted: &[f64], q: f64) -> Option<f64> {
    let n = sorted.len();
    if n == 0 {
        return None;
    }
    let h = (n - 1) as f64 * q.clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    let (a, b) = (sorted[lo], sorted[hi]);
    let frac = h - lo as f64;
    if a == b || frac == 0.0 {
        return Some(a);
    }
    Some(a + frac * (b - a))
}

/// Quantile of unsorted values (copies and sorts).
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    Samples::new(values.to_vec()).quantile(q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type7_quantiles_on_a_hand_worked_example() {
        let s = Samples::new(vec![5.0, 1.0, 3.0, 2.0, 4.0]);
        assert_eq!(s.median(), Some(3.0));
        // h = 4 · 0.1 = 0.4 → 1 + 0.4 · (2 − 1)
        assert!((s.quantile(0.1).unwrap() - 1.4).abs() < 1e-12);
        let i = s.interval(0.5).unwrap();
        assert_eq!((i.lower, i.median, i.upper), (2.0, 3.0, 4.0));
        assert_eq!(s.fraction_above(3.0), 0.4);
        assert_eq!(s.fraction_above(0.0), 1.0);
        assert!(Samples::new(vec![]).median().is_none());
    }

    #[test]
    fn nan_dropped_infinity_kept() {
        let s = Samples::new(vec![f64::NAN, f64::INFINITY, 1.0]);
        assert_eq!(s.len(), 2);
        assert_eq!(s.quantile(1.0), Some(f64::INFINITY));
        assert_eq!(s.quantile(0.0), Some(1.0));
    }
}
