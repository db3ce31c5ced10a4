//! Samples of an uncertain scalar and their summaries: median, quantiles, central intervals.
//!
//! Quantiles use linear interpolation between order statistics (Hyndman & Fan type 7, the
//! default of R and NumPy). No I/O, no randomness.

use serde::{Deserialize, Serialize};

/// A median with a central predictive interval `[lower, upper]` at some level.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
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

    mod cycle_interval {
        use crate::core::prognosis::CycleInterval;

        fn ci(values: &[Option<u32>], level: f64) -> (Option<u32>, Option<u32>, Option<u32>) {
            let c = CycleInterval::from_samples(values, level);
            (c.lower, c.median, c.upper)
        }

        #[test]
        fn type1_quantiles_on_a_hand_worked_example() {
            // Type 1: the p quantile of n sorted values is the k-th, k = ⌈p n⌉ clamped to
            // [1, n]. Ten values, unsorted on input:
            let v: Vec<Option<u32>> = [9, 3, 7, 1, 5, 10, 2, 8, 4, 6].map(Some).to_vec();
            // level 0.8: p = 0.1 → k = 1 → 1; p = 0.5 → k = 5 → 5; p = 0.9 → k = 9 → 9.
            assert_eq!(ci(&v, 0.8), (Some(1), Some(5), Some(9)));
            // level 0.5: p = 0.25 → k = ⌈2.5⌉ = 3 → 3; p = 0.75 → k = ⌈7.5⌉ = 8 → 8.
            assert_eq!(ci(&v, 0.5), (Some(3), Some(5), Some(8)));
            // level 0.95: p = 0.025 → k = ⌈0.25⌉ = 1; p = 0.975 → k = ⌈9.75⌉ = 10.
            assert_eq!(ci(&v, 0.95), (Some(1), Some(5), Some(10)));
            // Boundaries: level 0 → all three are the median; level 1 → p = 0 clamps to
            // k = 1 (the minimum), p = 1 → k = n (the maximum).
            assert_eq!(ci(&v, 0.0), (Some(5), Some(5), Some(5)));
            assert_eq!(ci(&v, 1.0), (Some(1), Some(5), Some(10)));
            // p n an exact integer: ⌈0.2 · 10⌉ = 2 → the 2nd value, no interpolation.
            assert_eq!(ci(&v, 0.6), (Some(2), Some(5), Some(8)));
        }

        #[test]
        fn ties_single_samples_beyond_the_horizon_and_containment() {
            // Ties: sorted [4, 4, 4, 6, 6]; median k = ⌈2.5⌉ = 3 → 4, upper (level 0.5,
            // p = 0.75) k = ⌈3.75⌉ = 4 → 6, lower p = 0.25 → k = ⌈1.25⌉ = 2 → 4.
            let v = [Some(6), Some(4), Some(4), Some(6), Some(4)];
            assert_eq!(ci(&v, 0.5), (Some(4), Some(4), Some(6)));
            // One sample: every quantile is it. No sample: nothing.
            assert_eq!(ci(&[Some(42)], 0.95), (Some(42), Some(42), Some(42)));
            assert_eq!(ci(&[], 0.95), (None, None, None));
            // `None` (beyond the horizon) sorts after every cycle: with 2 of 4 samples never
            // failing, the median (k = 2) is still finite, the 95 % upper bound (k = 4) is open.
            let v = [None, Some(300), None, Some(200)];
            assert_eq!(ci(&v, 0.95), (Some(200), Some(300), None));
            // ... and with 3 of 4 the median is open too.
            assert_eq!(ci(&[None, None, Some(1), None], 0.5), (Some(1), None, None));
            // u32::MAX itself is a cycle, not "beyond the horizon".
            assert_eq!(ci(&[Some(u32::MAX)], 0.5).1, Some(u32::MAX));
            // contains: inclusive on both ends, an open upper bound is +∞, an open lower
            // bound contains nothing.
            let c = CycleInterval::from_samples(&[Some(10), Some(20), Some(30)], 0.9);
            assert_eq!((c.lower, c.upper), (Some(10), Some(30)));
            assert!(c.contains(10) && c.contains(30) && c.contains(20));
            assert!(!c.contains(9) && !c.contains(31));
            let open = CycleInterval::from_samples(&[Some(10), None], 0.9);
            assert_eq!(open.upper, None);
            assert!(open.contains(10) && open.contains(u32::MAX) && !open.contains(9));
            assert!(!CycleInterval::from_samples(&[None], 0.9).contains(0));
        }
    }
}
