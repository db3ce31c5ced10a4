//! `L` independent f64 values that every operation applies to lane by lane: the motor filter's
//! step is written once over [`Lanes`], and runs one cycle (`L = 1`) or several cycles of one
//! motor side by side (`L = 2`, `4`).
//!
//! Math note: each lane sees exactly the operations, in exactly the order, of the scalar code
//! (no reassociation, no fused multiply-add), so a lane's result is bit for bit the result of
//! the same cycle run alone. What lanes buy is independence: one cycle's step is a chain of
//! dependent operations (P⁻ → S → S⁻¹ → K → P), so the core waits on latencies; with two or
//! four chains interleaved it fills those waits, and the compiler packs two lanes into one
//! SSE2 instruction.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

/// `L` lanes of f64.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const L: usize>(pub [f64; L]);

impl<const L: usize> Lanes<L> {
    /// Every lane `x`.
    #[inline(always)]
    pub const fn splat(x: f64) -> Self {
        Self([x; L])
    }

    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut out = self.0;
        for (a, b) in out.iter_mut().zip(o.0) {
            *a = f(*a, b);
        }
        Self(out)
    }

    /// Whether `f` holds for some lane.
    #[inline(always)]
    pub fn any(self, f: impl Fn(f64) -> bool) -> bool {
        let mut hit = false;
        for v in self.0 {
            hit |= f(v);
        }
        hit
    }
}

impl<const L: usize> Add for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
}

impl<const L: usize> Sub for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
}

impl<const L: usize> Mul for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self.zip(o, |a, b| a * b)
    }
}

impl<const L: usize> Div for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        self.zip(o, |a, b| a / b)
    }
}

impl<const L: usize> Neg for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        let mut out = self.0;
        for a in &mut out {
            *a = -*a;
        }
        Self(out)
    }
}

impl<const L: usize> AddAssign for Lanes<L> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_operation_acts_lane_by_lane_as_on_a_scalar() {
        let a = Lanes([1.5, -2.0, f64::NAN, 3.0e-300]);
        let b = Lanes([0.25, 7.0, 1.0, 1.0e10]);
        for l in 0..4 {
            let same = |x: f64, y: f64| x.to_bits() == y.to_bits();
            assert!(same((a + b).0[l], a.0[l] + b.0[l]));
            assert!(same((a - b).0[l], a.0[l] - b.0[l]));
            assert!(same((a * b).0[l], a.0[l] * b.0[l]));
            assert!(same((a / b).0[l], a.0[l] / b.0[l]));
            assert!(same((-a).0[l], -a.0[l]));
        }
        assert!(a.any(f64::is_nan));
        assert!(!b.any(f64::is_nan));
        assert_eq!(Lanes::<3>::splat(2.0), Lanes([2.0; 3]));
    }
}
