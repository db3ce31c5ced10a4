//! Exact zero-order-hold discretisation of the 2-state motor, generic over the scalar type so
//! the extended Kalman filter can differentiate it with dual numbers.
//!
//! Φ = e^{A dt} and Γ = ∫₀^dt e^{Aτ} dτ are computed together by scaling and squaring:
//! a degree-12 Taylor series at h = dt / 2^p with ‖A‖h ≤ 1/4 (truncation below 1e-17), then
//! p doublings `Γ(2h) = (Φ(h) + I) Γ(h)`, `Φ(2h) = Φ(h)²`. Unlike the eigenvalue formula this
//! needs no case split on real/complex/repeated eigenvalues and no A⁻¹ (A is singular when
//! k_T = b = 0), and it uses only +, −, × so it is exact for dual numbers too.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The scalar operations the discretisation needs: `f64`, or [`Dual`] for derivatives.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Mul<f64, Output = Self>
{
    /// Lifts a constant.
    fn constant(v: f64) -> Self;
    /// The value part.
    fn value(self) -> f64;
}

impl Real for f64 {
    #[inline(always)]
    fn constant(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self
    }
}

/// A forward-mode dual number with `N` partial derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    /// Value.
    pub v: f64,
    /// Partial derivatives.
    pub d: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// The `i`-th independent variable with value `v`.
    pub fn variable(v: f64, i: usize) -> Self {
        let mut d = [0.0; N];
        d[i] = 1.0;
        Self { v, d }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Self {
            v: self.v + o.v,
            d: std::array::from_fn(|i| self.d[i] + o.d[i]),
        }
    }
}
impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Self {
            v: self.v - o.v,
            d: std::array::from_fn(|i| self.d[i] - o.d[i]),
        }
    }
}
// The product rule is a `+` inside `Mul`.
#[allow(clippy::suspicious_arithmetic_impl)]
impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Self {
            v: self.v * o.v,
            d: std::array::from_fn(|i| self.d[i] * o.v + self.v * o.d[i]),
        }
    }
}
impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let v = self.v * inv;
        Self {
            v,
            d: std::array::from_fn(|i| (self.d[i] - v * o.d[i]) * inv),
        }
    }
}
impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self {
            v: -self.v,
            d: self.d.map(|x| -x),
        }
    }
}
impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, s: f64) -> Self {
        Self {
            v: self.v * s,
            d: self.d.map(|x| x * s),
        }
    }
}
impl<const N: usize> Real for Dual<N> {
    #[inline(always)]
    fn constant(v: f64) -> Self {
        Self { v, d: [0.0; N] }
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self.v
    }
}

/// Φ and the input responses of the exact discretisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ZohMaps<T> {
    /// e^{A dt}.
    pub phi: [[T; 2]; 2],
    /// Γ·[0, 1/L]ᵀ: response to one volt held for dt.
    pub gamma_voltage: [T; 2],
    /// Γ·[−1/J, 0]ᵀ: response to one N·m of load torque held for dt.
    pub gamma_load: [T; 2],
}

type M2<T> = [[T; 2]; 2];

#[inline(always)]
fn mat_mul<T: Real>(a: &M2<T>, b: &M2<T>) -> M2<T> {
    [
        [
            a[0][0] * b[0][0] + a[0][1] * b[1][0],
            a[0][0] * b[0][1] + a[0][1] * b[1][1],
        ],
        [
            a[1][0] * b[0][0] + a[1][1] * b[1][0],
            a[1][0] * b[0][1] + a[1][1] * b[1][1],
        ],
    ]
}

/// Exact ZOH maps of the motor with resistance `r`, inductance `l`, inertia `j`, friction `b`
/// and coupling `k`, at sample period `dt`. Generic so that derivatives with respect to any of
/// the parameters come out exactly with [`Dual`].
pub fn zoh_maps<T: Real>(r: T, l: T, j: T, b: T, k: T, dt: f64) -> ZohMaps<T> {
    let a: M2<T> = [[-(b / j), k / j], [-(k / l), -(r / l)]];
    let norm = (a[0][0].value().abs() + a[0][1].value().abs())
        .max(a[1][0].value().abs() + a[1][1].value().abs())
        * dt;
    let mut p = 0u32;
    while norm / f64::from(1u32 << p.min(31)) > 0.25 && p < 60 {
        p += 1;
    }
    let h = dt / 2f64.powi(p as i32);
    // Taylor at h: Φ = Σ (Ah)^n/n!, Γ = h Σ (Ah)^n/(n+1)!.
    let one = T::constant(1.0);
    let zero = T::constant(0.0);
    let ah: M2<T> = [[a[0][0] * h, a[0][1] * h], [a[1][0] * h, a[1][1] * h]];
    let mut term: M2<T> = [[one, zero], [zero, one]];
    let mut phi = term;
    let mut gamma = [[one * h, zero], [zero, one * h]];
    for n in 1..=12u32 {
        let t = mat_mul(&term, &ah);
        term = [
            [
                t[0][0] * (1.0 / f64::from(n)),
                t[0][1] * (1.0 / f64::from(n)),
            ],
            [
                t[1][0] * (1.0 / f64::from(n)),
                t[1][1] * (1.0 / f64::from(n)),
            ],
        ];
        let g = h / f64::from(n + 1);
        for r_ in 0..2 {
            for c in 0..2 {
                phi[r_][c] = phi[r_][c] + term[r_][c];
                gamma[r_][c] = gamma[r_][c] + term[r_][c] * g;
            }
        }
    }
    for _ in 0..p {
        let phi_plus_i = [[phi[0][0] + one, phi[0][1]], [phi[1][0], phi[1][1] + one]];
        gamma = mat_mul(&phi_plus_i, &gamma);
        phi = mat_mul(&phi, &phi);
    }
    let inv_l = one / l;
    let inv_j = one / j;
    ZohMaps {
        phi,
        gamma_voltage: [gamma[0][1] * inv_l, gamma[1][1] * inv_l],
        gamma_load: [-(gamma[0][0] * inv_j), -(gamma[1][0] * inv_j)],
    }
}

/// [`zoh_maps`] for plain `f64` parameters.
pub fn zoh_discretization(r: f64, l: f64, j: f64, b: f64, k: f64, dt: f64) -> ZohMaps<f64> {
    zoh_maps(r, l, j, b, k, dt)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reference by brute force: RK4 on a very fine grid.
    #[allow(clippy::too_many_arguments)]
    fn rk4_reference(
        r: f64,
        l: f64,
        j: f64,
        b: f64,
        k: f64,
        dt: f64,
        x0: [f64; 2],
        v: f64,
        tl: f64,
    ) -> [f64; 2] {
        let f = |x: [f64; 2]| {
            [
                (-b * x[0] + k * x[1] - tl) / j,
                (-k * x[0] - r * x[1] + v) / l,
            ]
        };
        let n = 20_000;
        let h = dt / n as f64;
        let mut x = x0;
        for _ in 0..n {
            let k1 = f(x);
            let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
            let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
            let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]]);
            for i in 0..2 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        x
    }

    #[test]
    fn zoh_matches_fine_rk4_on_paper_motors() {
        for (r, l, j, b, k, dt) in [
            (11.2, 0.1215, 0.022145, 0.002953, 1.28, 0.005),
            (22.0, 0.1215, 0.001143, 1.01e-5, 0.054, 0.5),
            (11.2, 0.1215, 0.022145, 0.0, 0.0 + 1e-9, 0.01),
        ] {
            let z = zoh_discretization(r, l, j, b, k, dt);
            let x0 = [3.0, 0.2];
            let (v, tl) = (10.0, 0.05);
            let x = [
                z.phi[0][0] * x0[0]
                    + z.phi[0][1] * x0[1]
                    + z.gamma_voltage[0] * v
                    + z.gamma_load[0] * tl,
                z.phi[1][0] * x0[0]
                    + z.phi[1][1] * x0[1]
                    + z.gamma_voltage[1] * v
                    + z.gamma_load[1] * tl,
            ];
            let reference = rk4_reference(r, l, j, b, k, dt, x0, v, tl);
            for i in 0..2 {
                assert!(
                    (x[i] - reference[i]).abs() < 1e-8 * (1.0 + reference[i].abs()),
                    "{x:?} vs {reference:?}"
                );
            }
        }
    }

    #[test]
    fn dual_derivative_matches_finite_difference() {
        let (r, l, j, b, dt) = (11.2, 0.1215, 0.022145, 0.002953, 0.005);
        let k = 1.28;
        let d = zoh_maps(
            Dual::<1>::constant(r),
            Dual::constant(l),
            Dual::constant(j),
            Dual::constant(b),
            Dual::variable(k, 0),
            dt,
        );
        let eps = 1e-6;
        let plus = zoh_discretization(r, l, j, b, k + eps, dt);
        let minus = zoh_discretization(r, l, j, b, k - eps, dt);
        let fd = (plus.phi[0][1] - minus.phi[0][1]) / (2.0 * eps);
        assert!((d.phi[0][1].d[0] - fd).abs() < 1e-7 * (1.0 + fd.abs()));
        let fd = (plus.gamma_voltage[0] - minus.gamma_voltage[0]) / (2.0 * eps);
        assert!((d.gamma_voltage[0].d[0] - fd).abs() < 1e-7 * (1.0 + fd.abs()));
    }
}
