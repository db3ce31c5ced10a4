//! The augmented-state motor EKF of eqs 12-13 and its adaptive variant (Sect. 4.3.1).
//!
//! State x = [ω, i, h₁, …, h_m] with h any subset of {k_T, T_L, b} (m = 1..3, so N = 3..5).
//! Measurement z = [ω, i] + v (eq 13), so H = [I₂ 0].
//!
//! Transition (Euler, eq 12 with its typos fixed):
//! ```text
//! ω_t = (1 − b dt/J) ω_{t−1} + dt/J (k_T i_{t−1} − T_L)
//! i_t = −dt/L k_T ω_{t−1} + (1 − R dt/L) i_{t−1} + V_{t−1} dt/L
//! h_t = h_{t−1}
//! ```
//! or the exact ZOH map of [`crate::core::physics::zoh_maps`], differentiated with dual numbers.
//!
//! Math note: F = [[A, B], [0, I]] and H = [I₂ 0], so F P Fᵀ only touches the first two rows
//! and columns, and the Joseph update (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ expands to
//! P⁻ − C Kᵀ + K Tᵀ with C = P⁻ Hᵀ (rows 0 and 1 of P⁻, by symmetry) and T = K S − C, which
//! vanishes for the exact gain (so a gain error enters P at second order only). The step is
//! written as loops over columns that the compiler vectorises, updates P in place (upper
//! triangle, then mirrored: P is exactly symmetric) and allocates nothing; a test checks it
//! against the generic nalgebra filter for every state layout to 1e-12.
//!
//! One cycle's steps form a single chain of dependent operations (each step needs the last
//! one's P), so a cycle alone costs the chain's latency, not its operation count: the products
//! of F P Fᵀ are summed pairwise, Q + R is added to S in one addition, and the gain's
//! numerators C adj(S) are formed while 1/det S is computed. Cycles run side by side
//! ([`run_cycles`]) fill the gaps of that chain with each other's work.

use super::ekf::FilterError;
use super::lanes::Lanes;
use crate::core::physics::{
    Discretization, Dual, HealthParameter, Integrator, MotorParams, Real, zoh_maps,
};

/// Full N×N matrix as nested arrays (row-major).
pub type Mat<const N: usize> = [[f64; N]; N];

/// Mean and covariance of the motor filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterState<const N: usize> {
    /// [ω, i, h…].
    pub x: [f64; N],
    /// Covariance P.
    pub p: Mat<N>,
}

/// Per-sample quantities the adaptive filter needs from an update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo<const N: usize> {
    /// Innovation d = z − H x⁻.
    pub innovation: [f64; 2],
    /// Kalman gain K (N×2).
    pub gain: [[f64; 2]; N],
}

/// The EKF model of one motor: which parameters are states, the rest fixed at `params`.
#[derive(Clone, Debug, PartialEq)]
pub struct MotorFilter<const N: usize> {
    /// Nominal parameters; the non-health ones are used as known constants.
    pub params: MotorParams,
    /// The health parameter in state slot 2 + j.
    pub health: Vec<HealthParameter>,
    /// Sample period (s).
    pub dt: f64,
    /// Transition model.
    pub integrator: Integrator,
    /// State index of each parameter `[k_T, T_L, b]`, or `None` if it is a known constant.
    slot: [Option<usize>; 3],
    /// Precomputed exact maps when neither k_T nor b is estimated (Φ is then constant).
    fixed_zoh: Option<Discretization>,
    /// Which parameter each health slot holds (index into `[k_T, T_L, b]`), for the hot loop.
    kind: [u8; 3],
    /// Euler constants: dt/J, dt/L, 1 − R dt/L.
    dtj: f64,
    dtl: f64,
    a11: f64,
}

impl<const N: usize> MotorFilter<N> {
    /// A filter for `health` (N − 2 distinct parameters, in state order).
    ///
    /// # Panics
    /// If `health.len() != N − 2` (a programmer error: callers dispatch on the length).
    pub fn new(
        params: MotorParams,
        health: &[HealthParameter],
        dt: f64,
        integrator: Integrator,
    ) -> Self {
        assert_eq!(
            health.len() + 2,
            N,
            "state size must be 2 + number of health parameters"
        );
        let mut slot = [None; 3];
        for (j, p) in health.iter().enumerate() {
            slot[p.index()] = Some(2 + j);
        }
        let fixed_zoh = (integrator == Integrator::Exact && slot[0].is_none() && slot[2].is_none())
            .then(|| Discretization::new(&params, dt, Integrator::Exact));
        let mut kind = [0; 3];
        for (j, p) in health.iter().enumerate() {
            kind[j] = p.index() as u8;
        }
        let dtj = dt / params.inertia;
        let dtl = dt / params.inductance;
        Self {
            params,
            health: health.to_vec(),
            dt,
            integrator,
            slot,
            fixed_zoh,
            kind,
            dtj,
            dtl,
            a11: 1.0 - params.resistance * dtl,
        }
    }

    /// Transition x⁻ = f(x, V) and its Jacobian F.
    pub fn transition(&self, x: &[f64; N], v: f64) -> ([f64; N], Mat<N>) {
        let (next, f0, f1) = self.transition_rows(&x.map(|e| Lanes([e])), Lanes([v]));
        let mut f = [[0.0; N]; N];
        f[0] = f0.map(|e| e.0[0]);
        f[1] = f1.map(|e| e.0[0]);
        for (j, row) in f.iter_mut().enumerate().skip(2) {
            row[j] = 1.0;
        }
        (next.map(|e| e.0[0]), f)
    }

    /// Transition x⁻ = f(x, V) and rows 0 and 1 of its Jacobian F (the rows of the health
    /// parameters are identity rows), for `L` lanes at once (each lane its own state and input).
    #[inline(always)]
    fn transition_rows<const L: usize>(
        &self,
        x: &[Lanes<L>; N],
        v: Lanes<L>,
    ) -> ([Lanes<L>; N], [Lanes<L>; N], [Lanes<L>; N]) {
        if self.integrator == Integrator::Exact && self.fixed_zoh.is_none() {
            // The matrix exponential in dual numbers has no lane form: lane by lane.
            let mut next = *x;
            let mut f0 = [Lanes::splat(0.0); N];
            let mut f1 = [Lanes::splat(0.0); N];
            for l in 0..L {
                let xl: [f64; N] = std::array::from_fn(|c| x[c].0[l]);
                let (nl, al, bl) = self.exact_rows(&xl, v.0[l]);
                for c in 0..N {
                    next[c].0[l] = nl[c];
                    f0[c].0[l] = al[c];
                    f1[c].0[l] = bl[c];
                }
            }
            return (next, f0, f1);
        }
        let mp = &self.params;
        let (mut k, mut tl, mut b) = (
            Lanes::splat(mp.torque_constant),
            Lanes::splat(mp.load_torque),
            Lanes::splat(mp.friction),
        );
        for j in 0..N - 2 {
            match self.kind[j] {
                0 => k = x[2 + j],
                1 => tl = x[2 + j],
                _ => b = x[2 + j],
            }
        }
        let (w, i) = (x[0], x[1]);
        let mut f0 = [Lanes::splat(0.0); N];
        let mut f1 = [Lanes::splat(0.0); N];
        let mut next = *x;
        // `fixed_zoh` is set for the exact integrator only (`new`).
        if let Some(d) = &self.fixed_zoh {
            // Φ and γ do not depend on the state: only T_L (linear) can be estimated.
            let c = |x: f64| Lanes::<L>::splat(x);
            next[0] = c(d.phi[0][0]) * w
                + c(d.phi[0][1]) * i
                + c(d.gamma_voltage[0]) * v
                + c(d.gamma_load[0]) * tl;
            next[1] = c(d.phi[1][0]) * w
                + c(d.phi[1][1]) * i
                + c(d.gamma_voltage[1]) * v
                + c(d.gamma_load[1]) * tl;
            f0[0] = c(d.phi[0][0]);
            f0[1] = c(d.phi[0][1]);
            f1[0] = c(d.phi[1][0]);
            f1[1] = c(d.phi[1][1]);
            if let Some(s) = self.slot[1] {
                f0[s] = c(d.gamma_load[0]);
                f1[s] = c(d.gamma_load[1]);
            }
        } else {
            let (dtj, dtl) = (Lanes::splat(self.dtj), Lanes::splat(self.dtl));
            let (one, a11) = (Lanes::splat(1.0), Lanes::splat(self.a11));
            next[0] = (one - b * dtj) * w + dtj * (k * i - tl);
            next[1] = -dtl * k * w + a11 * i + v * dtl;
            f0[0] = one - b * dtj;
            f0[1] = dtj * k;
            f1[0] = -dtl * k;
            f1[1] = a11;
            for j in 0..N - 2 {
                match self.kind[j] {
                    0 => {
                        f0[2 + j] = dtj * i;
                        f1[2 + j] = -dtl * w;
                    }
                    1 => f0[2 + j] = -dtj,
                    _ => f0[2 + j] = -dtj * w,
                }
            }
        }
        (next, f0, f1)
    }

    /// The exact transition with k_T or b estimated: derivatives with respect to (k_T, b)
    /// through the matrix exponential, in dual numbers.
    fn exact_rows(&self, x: &[f64; N], v: f64) -> ([f64; N], [f64; N], [f64; N]) {
        let mp = &self.params;
        let (mut k, mut tl, mut b) = (mp.torque_constant, mp.load_torque, mp.friction);
        for j in 0..N - 2 {
            match self.kind[j] {
                0 => k = x[2 + j],
                1 => tl = x[2 + j],
                _ => b = x[2 + j],
            }
        }
        let (w, i) = (x[0], x[1]);
        let mut f0 = [0.0; N];
        let mut f1 = [0.0; N];
        let mut next = *x;
        let z = zoh_maps(
            Dual::<2>::constant(mp.resistance),
            Dual::constant(mp.inductance),
            Dual::constant(mp.inertia),
            Dual::variable(b, 1),
            Dual::variable(k, 0),
            self.dt,
        );
        let tl_d = Dual::<2>::constant(tl);
        let wd = Dual::<2>::constant(w);
        let id = Dual::<2>::constant(i);
        let vd = Dual::<2>::constant(v);
        let out = [
            z.phi[0][0] * wd + z.phi[0][1] * id + z.gamma_voltage[0] * vd + z.gamma_load[0] * tl_d,
            z.phi[1][0] * wd + z.phi[1][1] * id + z.gamma_voltage[1] * vd + z.gamma_load[1] * tl_d,
        ];
        for (r, f) in [&mut f0, &mut f1].into_iter().enumerate() {
            next[r] = out[r].v;
            f[0] = z.phi[r][0].v;
            f[1] = z.phi[r][1].v;
            if let Some(s) = self.slot[0] {
                f[s] = out[r].d[0];
            }
            if let Some(s) = self.slot[1] {
                f[s] = z.gamma_load[r].v;
            }
            if let Some(s) = self.slot[2] {
                f[s] = out[r].d[1];
            }
        }
        (next, f0, f1)
    }

    /// One filter step: predict with the voltage of the previous sample (unless `first`), then
    /// update with z = [ω, i]. Q is N×N and symmetric, R is 2×2; P stays exactly symmetric.
    ///
    /// # Errors
    /// [`FilterError`] if S is not positive definite or the state becomes non-finite.
    #[inline(always)]
    pub fn step(
        &self,
        s: &mut FilterState<N>,
        v_prev: Option<f64>,
        z: [f64; 2],
        q: &Mat<N>,
        r: &[[f64; 2]; 2],
        step: usize,
    ) -> Result<StepInfo<N>, FilterError> {
        let mut packed = Packed::from_states([s]);
        let info = self.step_packed(
            &mut packed,
            v_prev.map(|v| Lanes([v])),
            [Lanes([z[0]]), Lanes([z[1]])],
            &pack(q),
            r,
            step,
        )?;
        *s = packed.state(0);
        Ok(info.lane(0))
    }

    /// [`step`](Self::step) on the packed upper triangle of P (and of Q), for `L` lanes: the
    /// hot loop of [`run_cycle`] (`L = 1`) and [`run_cycles`]. Bit-for-bit the same arithmetic
    /// as a full-matrix step that computes the upper triangle and mirrors it, in every lane.
    /// Q and R are shared by the lanes. An error in any lane is the step's error.
    #[inline(always)]
    #[allow(clippy::eq_op)] // v − v below is the finiteness test, not a mistake
    fn step_packed<const L: usize>(
        &self,
        s: &mut Packed<N, L>,
        v_prev: Option<Lanes<L>>,
        z: [Lanes<L>; 2],
        q: &[f64; PACKED],
        r: &[[f64; 2]; 2],
        step: usize,
    ) -> Result<LaneInfo<N, L>, FilterError> {
        let zero = Lanes::<L>::splat(0.0);
        let c = |x: f64| Lanes::<L>::splat(x);
        // Rows 0 and 1 of P⁻; the rows r ≥ 2 (from the diagonal on) stay in s.p, and their
        // entries in columns 0 and 1 are p0[r] and p1[r] by symmetry.
        // S = H P⁻ Hᵀ + R, K = P⁻ Hᵀ S⁻¹; the columns P⁻ Hᵀ are the rows p0, p1 of P⁻.
        let r01 = 0.5 * (r[0][1] + r[1][0]);
        let (p0, p1, [s00, s01, s11]) = if let Some(v) = v_prev {
            let (x, f0, f1) = self.transition_rows(&s.x, v);
            s.x = x;
            // M = F P: rows ≥ 2 of F are identity rows, so only rows 0 and 1 of M differ from P.
            let p = &s.p;
            let pc = |c: usize| move |j: usize| p[up::<N>(j.min(c), j.max(c))];
            let mut m0 = [zero; N];
            let mut m1 = [zero; N];
            for c in 0..N {
                m0[c] = dot(&f0, pc(c));
                m1[c] = dot(&f1, pc(c));
            }
            // P⁻ = M Fᵀ + Q. By symmetry (F P)[a][r] = (P Fᵀ)[r][a], so for r ≥ 2 the entries
            // P⁻[a][r], a ∈ {0, 1}, are M[a][r]; the h-h block is unchanged; only the 2×2
            // state block needs a product.
            let (b00, b01, b11) = (
                dot(&m0, |j| f0[j]),
                dot(&m0, |j| f1[j]),
                dot(&m1, |j| f1[j]),
            );
            // S from the products, with Q + R added at once (one addition less on the chain
            // that every step waits for).
            let s_block = [
                b00 + c(q[up::<N>(0, 0)] + r[0][0]),
                b01 + c(q[up::<N>(0, 1)] + r01),
                b11 + c(q[up::<N>(1, 1)] + r[1][1]),
            ];
            m0[0] = b00;
            m0[1] = b01;
            m1[0] = b01;
            m1[1] = b11;
            for col in 0..N {
                m0[col] += c(q[up::<N>(0, col)]);
                m1[col] += c(q[up::<N>(col.min(1), col.max(1))]);
            }
            for row in 2..N {
                for col in row..N {
                    s.p[up::<N>(row, col)] += c(q[up::<N>(row, col)]);
                }
            }
            (m0, m1, s_block)
        } else {
            let row0: [Lanes<L>; N] = std::array::from_fn(|col| s.p[up::<N>(0, col)]);
            let row1: [Lanes<L>; N] =
                std::array::from_fn(|col| s.p[up::<N>(col.min(1), col.max(1))]);
            let s_block = [row0[0] + c(r[0][0]), row0[1] + c(r01), row1[1] + c(r[1][1])];
            (row0, row1, s_block)
        };
        let det = s00 * s11 - s01 * s01;
        let mut not_pd = false;
        for l in 0..L {
            not_pd |= !(s00.0[l] > 0.0 && det.0[l] > 0.0);
        }
        if not_pd {
            return Err(FilterError::CovarianceNotPositiveDefinite { step });
        }
        // K = C adj(S) / det(S): the numerators C adj(S) are formed while the division runs.
        let inv_det = c(1.0) / det;
        let mut k0 = [zero; N];
        let mut k1 = [zero; N];
        for col in 0..N {
            k0[col] = (p0[col] * s11 - p1[col] * s01) * inv_det;
            k1[col] = (p1[col] * s00 - p0[col] * s01) * inv_det;
        }
        let d = [z[0] - s.x[0], z[1] - s.x[1]];
        for col in 0..N {
            s.x[col] += k0[col] * d[0] + k1[col] * d[1];
        }
        // Joseph form (I − K H) P⁻ (I − K H)ᵀ + K R Kᵀ, expanded with C = P⁻ Hᵀ (rows p0, p1):
        // P = P⁻ − C Kᵀ − K Cᵀ + K S Kᵀ = P⁻ − C Kᵀ + K Tᵀ with T = K S − C, row by row
        // P[r][c] = P⁻[r][c] − (C[r]·K[c]) + K[r]·T[c]. T vanishes for the exact gain, so a
        // rounding error in K enters P only at second order, the Joseph form's guarantee.
        let mut t0 = [zero; N];
        let mut t1 = [zero; N];
        for col in 0..N {
            t0[col] = s00 * k0[col] + s01 * k1[col] - p0[col];
            t1[col] = s01 * k0[col] + s11 * k1[col] - p1[col];
        }
        // The upper triangle only, in place: row r needs p0, p1 and its own old row from the
        // diagonal on (P is stored once per pair, so it is exactly symmetric).
        for row in 0..N {
            let (c0, c1, g0, g1) = (p0[row], p1[row], k0[row], k1[row]);
            for col in row..N {
                let prev = match row {
                    0 => p0[col],
                    1 => p1[col],
                    _ => s.p[up::<N>(row, col)],
                };
                s.p[up::<N>(row, col)] =
                    prev - (c0 * k0[col] + c1 * k1[col]) + (g0 * t0[col] + g1 * t1[col]);
            }
        }
        // v − v is 0 for a finite v and NaN otherwise: one comparison per lane for the lot.
        // Two partial sums instead of one chain: NaN reaches the total in any order.
        let (mut acc0, mut acc1) = (zero, zero);
        for col in 0..N {
            acc0 += s.x[col] - s.x[col];
        }
        for (e, pe) in s.p[..N * (N + 1) / 2].iter().enumerate() {
            if e % 2 == 0 {
                acc1 += *pe - *pe;
            } else {
                acc0 += *pe - *pe;
            }
        }
        if (acc0 + acc1).any(|a| a != 0.0) {
            return Err(FilterError::NonFinite { step });
        }
        let mut gain = [[zero; 2]; N];
        for col in 0..N {
            gain[col] = [k0[col], k1[col]];
        }
        Ok(LaneInfo {
            innovation: d,
            gain,
        })
    }
}

/// Σⱼ a[j]·b(j), the products summed pairwise: a tree of depth ⌈log₂ N⌉ instead of a chain of
/// N − 1 additions (one step is a chain of dependent operations, so its length is the cost).
#[inline(always)]
fn dot<const N: usize, const L: usize>(
    a: &[Lanes<L>; N],
    b: impl Fn(usize) -> Lanes<L>,
) -> Lanes<L> {
    let t = |j: usize| a[j] * b(j);
    match N {
        3 => (t(0) + t(1)) + t(2),
        4 => (t(0) + t(1)) + (t(2) + t(3)),
        5 => ((t(0) + t(1)) + (t(2) + t(3))) + t(4),
        _ => (1..N).fold(t(0), |acc, j| acc + t(j)),
    }
}

/// What [`MotorFilter::step_packed`] saw, per lane.
struct LaneInfo<const N: usize, const L: usize> {
    innovation: [Lanes<L>; 2],
    gain: [[Lanes<L>; 2]; N],
}

impl<const N: usize, const L: usize> LaneInfo<N, L> {
    fn lane(&self, l: usize) -> StepInfo<N> {
        StepInfo {
            innovation: [self.innovation[0].0[l], self.innovation[1].0[l]],
            gain: std::array::from_fn(|row| [self.gain[row][0].0[l], self.gain[row][1].0[l]]),
        }
    }
}

/// Entries of the packed upper triangle of the largest state (N = 5).
const PACKED: usize = 15;

/// Index of entry (r, c), r ≤ c, of the row-major packed upper triangle of an N×N matrix.
#[inline(always)]
const fn up<const N: usize>(r: usize, c: usize) -> usize {
    r * (2 * N + 1 - r) / 2 + c - r
}

/// The upper triangle of a symmetric N×N matrix, packed (entries beyond N(N+1)/2 unused).
fn pack<const N: usize>(m: &Mat<N>) -> [f64; PACKED] {
    let mut out = [0.0; PACKED];
    for r in 0..N {
        for c in r..N {
            out[up::<N>(r, c)] = m[r][c];
        }
    }
    out
}

/// `L` filter states (one per lane) with P as its packed upper triangle (what the hot loop
/// carries).
#[derive(Clone, Copy)]
struct Packed<const N: usize, const L: usize> {
    x: [Lanes<L>; N],
    p: [Lanes<L>; PACKED],
}

impl<const N: usize, const L: usize> Packed<N, L> {
    fn from_states(s: [&FilterState<N>; L]) -> Self {
        let packed = s.map(|s| pack(&s.p));
        Self {
            x: std::array::from_fn(|c| Lanes(std::array::from_fn(|l| s[l].x[c]))),
            p: std::array::from_fn(|e| Lanes(std::array::from_fn(|l| packed[l][e]))),
        }
    }

    /// Lane `l`'s full state; P mirrored from the upper triangle.
    fn state(&self, l: usize) -> FilterState<N> {
        FilterState {
            x: std::array::from_fn(|c| self.x[c].0[l]),
            p: std::array::from_fn(|r| {
                std::array::from_fn(|c| self.p[up::<N>(r.min(c), r.max(c))].0[l])
            }),
        }
    }
}

impl<const N: usize> Packed<N, 1> {
    /// P[a][b], a, b ∈ {0, 1}.
    fn p_state_block(&self, a: usize, b: usize) -> f64 {
        self.p[up::<N>(a.min(b), a.max(b))].0[0]
    }
}

/// Settings of one run of the motor filter over a cycle.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSettings<const N: usize> {
    /// Initial mean [0, 0, h₀…] (the motor starts at rest).
    pub x0: [f64; N],
    /// Initial covariance P0.
    pub p0: Mat<N>,
    /// Process noise Q (initial Q for the adaptive filter).
    pub q: Mat<N>,
    /// Measurement noise R (initial R for the adaptive filter).
    pub r: [[f64; 2]; 2],
    /// Forgetting factor α of the adaptive filter; `None` runs the plain EKF.
    pub adaptive: Option<f64>,
    /// Sample whose posterior is returned; the run stops there.
    pub stop_at: usize,
}

/// Runs the filter over one cycle and returns the posterior at `settings.stop_at`.
///
/// `voltage[k]` is applied from sample k to k+1; `speed[k]`, `current[k]` are measured at t_k.
///
/// # Errors
/// [`FilterError`] from any step.
#[inline(never)] // one copy for every caller; inlined into `run_cycles`, `estimate_cycle` ran 7 % slower
pub fn run_cycle<const N: usize>(
    filter: &MotorFilter<N>,
    settings: &RunSettings<N>,
    voltage: &[f64],
    speed: &[f64],
    current: &[f64],
) -> Result<FilterState<N>, FilterError> {
    let mut s = Packed::from_states([&FilterState {
        x: settings.x0,
        p: settings.p0,
    }]);
    let mut q = pack(&settings.q);
    let mut r = settings.r;
    let last = settings.stop_at.min(speed.len().saturating_sub(1));
    let z = |k: usize| [speed[k], current[k]];
    let lanes = |z: [f64; 2]| [Lanes([z[0]]), Lanes([z[1]])];
    // The first sample is an update alone; the loops after it predict on every step. Each loop
    // has one shape (the step inlined once, with or without the adaptation), which leaves the
    // compiler fewer values to keep alive across branches.
    let info = filter.step_packed(&mut s, None, lanes(z(0)), &q, &r, 0)?;
    match settings.adaptive {
        None => {
            for k in 1..=last {
                let v = Some(Lanes([voltage[k - 1]]));
                filter.step_packed(&mut s, v, lanes(z(k)), &q, &r, k)?;
            }
        }
        Some(alpha) => {
            adapt(&mut q, &mut r, &s, &info.lane(0), alpha, z(0));
            for k in 1..=last {
                let v = Some(Lanes([voltage[k - 1]]));
                let info = filter.step_packed(&mut s, v, lanes(z(k)), &q, &r, k)?;
                adapt(&mut q, &mut r, &s, &info.lane(0), alpha, z(k));
            }
        }
    }
    Ok(s.state(0))
}

/// The samples of one cycle, as [`run_cycle`] takes them.
#[derive(Clone, Copy, Debug)]
pub struct CycleSamples<'a> {
    /// Input voltage per sample (V).
    pub voltage: &'a [f64],
    /// Measured speed per sample (rad/s).
    pub speed: &'a [f64],
    /// Measured current per sample (A).
    pub current: &'a [f64],
}

impl CycleSamples<'_> {
    /// The last sample [`run_cycle`] steps on.
    fn last(&self, stop_at: usize) -> usize {
        stop_at.min(self.speed.len().saturating_sub(1))
    }
}

/// Cycles that [`run_cycles`] runs side by side (one per lane): four chains of dependent
/// operations keep the core busier than two (`cargo bench --bench ekf`, README).
pub const RUN_LANES: usize = 4;

/// [`run_cycle`] over several cycles of one motor with the same settings: element j of the
/// answer is exactly (bit for bit, errors included) `run_cycle` of cycle j.
///
/// The plain filter runs [`RUN_LANES`] cycles that stop at the same sample side by side, then
/// pairs, then one at a time; a group in which any cycle fails is run again one cycle at a
/// time, which gives each its own answer or error. The adaptive filter adapts Q and R per
/// cycle, so it runs one cycle at a time.
pub fn run_cycles<const N: usize>(
    filter: &MotorFilter<N>,
    settings: &RunSettings<N>,
    cycles: &[CycleSamples<'_>],
) -> Vec<Result<FilterState<N>, FilterError>> {
    let one = |c: &CycleSamples<'_>| run_cycle(filter, settings, c.voltage, c.speed, c.current);
    let mut out = Vec::with_capacity(cycles.len());
    let mut rest = cycles;
    while !rest.is_empty() {
        let same = rest
            .iter()
            .take_while(|c| c.last(settings.stop_at) == rest[0].last(settings.stop_at))
            .count();
        let lanes = if settings.adaptive.is_some() {
            1
        } else if same >= RUN_LANES {
            RUN_LANES
        } else if same >= 2 {
            2
        } else {
            1
        };
        let (group, tail) = rest.split_at(lanes);
        let together = match lanes {
            RUN_LANES => {
                run_lanes::<N, RUN_LANES>(filter, settings, group.try_into().expect("a group"))
                    .map(|s| s.to_vec())
            }
            2 => run_lanes::<N, 2>(filter, settings, group.try_into().expect("2 cycles"))
                .map(|s| s.to_vec()),
            _ => None,
        };
        match together {
            Some(states) => out.extend(states.into_iter().map(Ok)),
            None => out.extend(group.iter().map(one)),
        }
        rest = tail;
    }
    out
}

/// The plain filter over `L` cycles that stop at the same sample, one per lane; `None` if any
/// lane's step fails (the caller then runs each cycle alone for its own error).
#[inline(never)] // its own frame: inlined into `run_cycles` beside the others it spilled more
fn run_lanes<const N: usize, const L: usize>(
    filter: &MotorFilter<N>,
    settings: &RunSettings<N>,
    cycles: [CycleSamples<'_>; L],
) -> Option<[FilterState<N>; L]> {
    let start = FilterState {
        x: settings.x0,
        p: settings.p0,
    };
    let mut s = Packed::from_states([&start; L]);
    let q = pack(&settings.q);
    let last = cycles[0].last(settings.stop_at);
    debug_assert!(cycles.iter().all(|c| c.last(settings.stop_at) == last));
    for k in 0..=last {
        let z = [
            Lanes(cycles.map(|c| c.speed[k])),
            Lanes(cycles.map(|c| c.current[k])),
        ];
        let v_prev = (k > 0).then(|| Lanes(cycles.map(|c| c.voltage[k - 1])));
        filter
            .step_packed(&mut s, v_prev, z, &q, &settings.r, k)
            .ok()?;
    }
    Some(std::array::from_fn(|l| s.state(l)))
}

/// Runs the filter over samples `0..=last` (clamped to the data) and returns the posterior after
/// every sample: the per-sample trace of Fig. 6 (state and health with their covariances).
/// The same steps as [`run_cycle`], which keeps only the final state.
///
/// # Errors
/// [`FilterError`] from any step.
pub fn run_cycle_trace<const N: usize>(
    filter: &MotorFilter<N>,
    settings: &RunSettings<N>,
    voltage: &[f64],
    speed: &[f64],
    current: &[f64],
    last: usize,
) -> Result<Vec<FilterState<N>>, FilterError> {
    let mut s = Packed::from_states([&FilterState {
        x: settings.x0,
        p: settings.p0,
    }]);
    let mut q = pack(&settings.q);
    let mut r = settings.r;
    let last = last.min(speed.len().saturating_sub(1));
    let mut trace = Vec::with_capacity(last + 1);
    for k in 0..=last {
        let z = [speed[k], current[k]];
        let v_prev = if k == 0 {
            None
        } else {
            Some(Lanes([voltage[k - 1]]))
        };
        let info = filter.step_packed(&mut s, v_prev, [Lanes([z[0]]), Lanes([z[1]])], &q, &r, k)?;
        if let Some(alpha) = settings.adaptive {
            adapt(&mut q, &mut r, &s, &info.lane(0), alpha, z);
        }
        trace.push(s.state(0));
    }
    Ok(trace)
}

/// Akhlaghi et al. (2017) innovation/residual adaptation with forgetting factor α:
/// R ← α R + (1 − α)(ε εᵀ + H P⁺ Hᵀ) with the post-update residual ε = z − H x⁺, and
/// Q ← α Q + (1 − α) K d dᵀ Kᵀ with the innovation d.
///
/// Math note: E[ε εᵀ] = R − H P⁺ Hᵀ for a consistent filter, so adding H P⁺ Hᵀ (not P⁻, as
/// some write-ups print) makes the R update unbiased.
///
/// Q is adapted on the dynamic states [ω, i] only; the health parameters keep their configured
/// process noise. Adapting Q on them too turns constant parameters into fast random walks
/// (α = 0.8 remembers ~5 samples): on the Sect. 3 motor with R misstated 100× that gave a k_T
/// spread of 0.08 over 10 seeds, against 0.0023 with the state-only adaptation
/// (`tests/ekf.rs::adaptive_ekf_copes_with_misstated_noise`).
fn adapt<const N: usize>(
    q: &mut [f64; PACKED],
    r: &mut [[f64; 2]; 2],
    s: &Packed<N, 1>,
    info: &StepInfo<N>,
    alpha: f64,
    z: [f64; 2],
) {
    let e = [z[0] - s.x[0].0[0], z[1] - s.x[1].0[0]];
    for a in 0..2 {
        for b in 0..2 {
            r[a][b] = alpha * r[a][b] + (1.0 - alpha) * (e[a] * e[b] + s.p_state_block(a, b));
        }
    }
    let kd: [f64; N] = std::array::from_fn(|row| {
        info.gain[row][0] * info.innovation[0] + info.gain[row][1] * info.innovation[1]
    });
    // The upper triangle of the 2×2 state block of Q (Q is stored packed, so symmetric).
    for (a, b) in [(0, 0), (0, 1), (1, 1)] {
        let i = up::<N>(a, b);
        q[i] = alpha * q[i] + (1.0 - alpha) * kd[a] * kd[b];
    }
}

#[cfg(test)]
mod tests {
    use super::super::ekf::{self, GaussianState, Model};
    use super::*;
    use nalgebra::{SMatrix, SVector};

    /// The motor written as the generic EKF's model with its own code, sharing nothing with
    /// [`MotorFilter::transition`]: Euler steps the ODE of eq 10 (ẋ = f(x)) with a Jacobian
    /// differentiated by hand from f; `exact` takes nalgebra's matrix exponential of the
    /// augmented matrix [[A, b_V, b_L], [0, 0, 0], [0, 0, 0]] · dt (instead of the crate's
    /// Taylor scaling and squaring), with central differences for the k_T and b columns.
    struct Generic<const N: usize> {
        p: MotorParams,
        health: Vec<HealthParameter>,
        dt: f64,
        integrator: Integrator,
    }

    impl<const N: usize> Generic<N> {
        fn of(f: &MotorFilter<N>) -> Self {
            Self {
                p: f.params,
                health: f.health.clone(),
                dt: f.dt,
                integrator: f.integrator,
            }
        }

        /// (k_T, T_L, b) with the estimated ones taken from the state.
        fn parameters(&self, x: &SVector<f64, N>) -> (f64, f64, f64) {
            let mut q = self.p;
            for (j, h) in self.health.iter().enumerate() {
                q.set(*h, x[2 + j]);
            }
            (q.torque_constant, q.load_torque, q.friction)
        }

        /// Φ, γ_V, γ_L of the exact ZOH step for (k_T, b).
        fn zoh(&self, k: f64, b: f64) -> (SMatrix<f64, 2, 2>, [f64; 2], [f64; 2]) {
            let (r, l, j) = (self.p.resistance, self.p.inductance, self.p.inertia);
            #[rustfmt::skip]
            let m = SMatrix::<f64, 4, 4>::new(
                -b / j, k / j,  0.0,     -1.0 / j,
                -k / l, -r / l, 1.0 / l, 0.0,
                0.0,    0.0,    0.0,     0.0,
                0.0,    0.0,    0.0,     0.0,
            ) * self.dt;
            let e = m.exp();
            (
                SMatrix::from_fn(|a, c| e[(a, c)]),
                [e[(0, 2)], e[(1, 2)]],
                [e[(0, 3)], e[(1, 3)]],
            )
        }

        fn step(&self, x: &SVector<f64, N>, v: f64, k: f64, tl: f64, b: f64) -> [f64; 2] {
            let (w, i) = (x[0], x[1]);
            let (r, l, j) = (self.p.resistance, self.p.inductance, self.p.inertia);
            match self.integrator {
                Integrator::Euler => {
                    let dw = (k * i - tl - b * w) / j;
                    let di = (v - r * i - k * w) / l;
                    [w + self.dt * dw, i + self.dt * di]
                }
                Integrator::Exact => {
                    let (phi, gv, gl) = self.zoh(k, b);
                    let y = phi * nalgebra::Vector2::new(w, i);
                    [y[0] + gv[0] * v + gl[0] * tl, y[1] + gv[1] * v + gl[1] * tl]
                }
            }
        }
    }

    impl<const N: usize> Model<N, 2> for Generic<N> {
        type Input = f64;
        fn transition(&self, x: &SVector<f64, N>, u: f64) -> SVector<f64, N> {
            let (k, tl, b) = self.parameters(x);
            let mut out = *x;
            let y = self.step(x, u, k, tl, b);
            out[0] = y[0];
            out[1] = y[1];
            out
        }
        fn transition_jacobian(&self, x: &SVector<f64, N>, u: f64) -> SMatrix<f64, N, N> {
            let (k, tl, b) = self.parameters(x);
            let (r, l, j) = (self.p.resistance, self.p.inductance, self.p.inertia);
            let (w, i) = (x[0], x[1]);
            let mut f = SMatrix::<f64, N, N>::identity();
            match self.integrator {
                Integrator::Euler => {
                    let dt = self.dt;
                    // ∂/∂(ω, i) of x + dt f(x), then ∂/∂(k_T, T_L, b).
                    f[(0, 0)] = 1.0 - dt * b / j;
                    f[(0, 1)] = dt * k / j;
                    f[(1, 0)] = -dt * k / l;
                    f[(1, 1)] = 1.0 - dt * r / l;
                    for (s, h) in self.health.iter().enumerate() {
                        let (d0, d1) = match h {
                            HealthParameter::TorqueConstant => (dt * i / j, -dt * w / l),
                            HealthParameter::LoadTorque => (-dt / j, 0.0),
                            HealthParameter::Friction => (-dt * w / j, 0.0),
                        };
                        f[(0, 2 + s)] = d0;
                        f[(1, 2 + s)] = d1;
                    }
                }
                Integrator::Exact => {
                    let (phi, _, gl) = self.zoh(k, b);
                    for a in 0..2 {
                        for c in 0..2 {
                            f[(a, c)] = phi[(a, c)];
                        }
                    }
                    for (s, h) in self.health.iter().enumerate() {
                        let col = match h {
                            HealthParameter::LoadTorque => gl,
                            HealthParameter::TorqueConstant | HealthParameter::Friction => {
                                let central = |dk: f64, db: f64| {
                                    let p = self.step(x, u, k + dk, tl, b + db);
                                    let m = self.step(x, u, k - dk, tl, b - db);
                                    let h = 2.0 * (dk + db);
                                    [(p[0] - m[0]) / h, (p[1] - m[1]) / h]
                                };
                                if *h == HealthParameter::TorqueConstant {
                                    central(1e-6 * k.abs().max(1e-3), 0.0)
                                } else {
                                    central(0.0, 1e-6 * b.abs().max(1e-6))
                                }
                            }
                        };
                        f[(0, 2 + s)] = col[0];
                        f[(1, 2 + s)] = col[1];
                    }
                }
            }
            f
        }
        fn measurement(&self, x: &SVector<f64, N>) -> SVector<f64, 2> {
            SVector::from([x[0], x[1]])
        }
        fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, 2, N> {
            SMatrix::from_fn(|r, c| if r == c { 1.0 } else { 0.0 })
        }
    }

    /// Central differences of `transition` against its returned Jacobian, every column.
    fn check_jacobian<const N: usize>(f: &MotorFilter<N>, x: [f64; N], v: f64) {
        let (_, jac) = f.transition(&x, v);
        for c in 0..N {
            let h = 1e-6 * (1.0 + x[c].abs());
            let mut xp = x;
            xp[c] += h;
            let mut xm = x;
            xm[c] -= h;
            let (fp, _) = f.transition(&xp, v);
            let (fm, _) = f.transition(&xm, v);
            for r in 0..N {
                let fd = (fp[r] - fm[r]) / (2.0 * h);
                assert!(
                    (jac[r][c] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                    "{:?} {:?}: F[{r}][{c}] = {} vs {fd}",
                    f.integrator,
                    f.health,
                    jac[r][c]
                );
            }
        }
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        use HealthParameter::{Friction, LoadTorque, TorqueConstant};
        let p = MotorParams::PAPER_SIMULATION;
        for integrator in [Integrator::Euler, Integrator::Exact] {
            let three = MotorFilter::<5>::new(
                p,
                &[TorqueConstant, LoadTorque, Friction],
                0.005,
                integrator,
            );
            check_jacobian(&three, [5.0, 0.3, 1.2, 0.07, 0.004], 10.0);
            // T_L alone: with `exact` Φ does not depend on the state and the precomputed maps
            // (`fixed_zoh`) are used; every other configuration goes through the dual numbers.
            let tl = MotorFilter::<3>::new(p, &[LoadTorque], 0.005, integrator);
            assert_eq!(tl.fixed_zoh.is_some(), integrator == Integrator::Exact);
            check_jacobian(&tl, [5.0, 0.3, 0.07], 10.0);
            let b = MotorFilter::<3>::new(p, &[Friction], 0.005, integrator);
            assert!(b.fixed_zoh.is_none());
            check_jacobian(&b, [5.0, 0.3, 0.004], 10.0);
        }
    }

    /// Runs the specialised and the generic filter side by side on 50 samples and returns the
    /// largest relative difference of the means and of the covariances.
    fn specialised_vs_generic<const N: usize>(f: &MotorFilter<N>, x0: [f64; N]) -> (f64, f64) {
        // A 100 % prior on each health parameter (as `prior_std` defaults to), small
        // correlations everywhere so no block of the specialised update is trivially zero.
        let p0 = SMatrix::<f64, N, N>::from_fn(|r, c| match (r == c, r) {
            (true, 0) => 0.01,
            (true, 1) => 1e-4,
            (true, _) => x0[r] * x0[r],
            _ => 1e-9,
        });
        let mut s = FilterState {
            x: x0,
            p: std::array::from_fn(|r| std::array::from_fn(|c| p0[(r, c)])),
        };
        let q: Mat<N> = std::array::from_fn(|r| {
            std::array::from_fn(|c| match (r == c, r < 2) {
                (true, true) => 1e-9,
                (true, false) => 1e-12,
                _ => 0.0,
            })
        });
        let r = [[0.01, 0.0], [0.0, 1e-4]];
        let mut g = GaussianState {
            mean: SVector::from(s.x),
            covariance: p0,
        };
        let gm = Generic::of(f);
        for k in 0..50 {
            let z = [2.0 + 0.1 * f64::from(k), 0.3 - 0.001 * f64::from(k)];
            f.step(&mut s, Some(10.0), z, &q, &r, k as usize).unwrap();
            let prior = ekf::predict(&gm, &g, 10.0, &SMatrix::from_fn(|a, b| q[a][b]));
            g = ekf::update(
                &gm,
                &prior,
                &SVector::from(z),
                &SMatrix::from_fn(|a, b| r[a][b]),
                k as usize,
            )
            .unwrap()
            .0;
        }
        let (mut dx, mut dp) = (0.0f64, 0.0f64);
        for a in 0..N {
            dx = dx.max((s.x[a] - g.mean[a]).abs() / (1e-12 + g.mean[a].abs()));
            for b in 0..N {
                let scale = (g.covariance[(a, a)] * g.covariance[(b, b)]).sqrt();
                dp = dp.max((s.p[a][b] - g.covariance[(a, b)]).abs() / scale);
            }
        }
        (dx, dp)
    }

    /// The filter's own transition and Jacobian as a generic model: with it the generic EKF
    /// checks only the specialised *update* (the Joseph algebra), to rounding, for every layout.
    /// [`Generic`] above checks the transition independently.
    struct SameTransition<'a, const N: usize>(&'a MotorFilter<N>);

    impl<const N: usize> Model<N, 2> for SameTransition<'_, N> {
        type Input = f64;
        fn transition(&self, x: &SVector<f64, N>, u: f64) -> SVector<f64, N> {
            SVector::from(self.0.transition(&(*x).into(), u).0)
        }
        fn transition_jacobian(&self, x: &SVector<f64, N>, u: f64) -> SMatrix<f64, N, N> {
            let f = self.0.transition(&(*x).into(), u).1;
            SMatrix::from_fn(|r, c| f[r][c])
        }
        fn measurement(&self, x: &SVector<f64, N>) -> SVector<f64, 2> {
            SVector::from([x[0], x[1]])
        }
        fn measurement_jacobian(&self, _x: &SVector<f64, N>) -> SMatrix<f64, 2, N> {
            SMatrix::from_fn(|r, c| if r == c { 1.0 } else { 0.0 })
        }
    }

    /// Runs the specialised step and the generic nalgebra Joseph EKF (over the filter's own
    /// transition) side by side over 50 samples; returns the largest relative difference of x
    /// and P.
    fn compare<const N: usize>(health: &[HealthParameter], integrator: Integrator) -> f64 {
        let f = MotorFilter::<N>::new(MotorParams::PAPER_SIMULATION, health, 0.005, integrator);
        let mut x0 = [0.0; N];
        x0[0] = 1.0;
        x0[1] = 0.2;
        for (j, p) in health.iter().enumerate() {
            x0[2 + j] = MotorParams::PAPER_SIMULATION.get(*p) * 0.97;
        }
        let diag = [0.01, 1e-4, 1.6, 0.0025, 1e-6];
        let p0 = SMatrix::<f64, N, N>::from_fn(|r, c| {
            if r == c {
                diag[r]
            } else {
                1e-5 * 1e-3f64.powi((r + c) as i32 / 3)
            }
        });
        let mut s = FilterState {
            x: x0,
            p: std::array::from_fn(|r| std::array::from_fn(|c| p0[(r, c)])),
        };
        let mut q = [[0.0; N]; N];
        for (j, row) in q.iter_mut().enumerate() {
            row[j] = if j < 2 { 1e-9 } else { 1e-12 };
        }
        let r = [[0.01, 0.0], [0.0, 1e-4]];
        let mut g = GaussianState {
            mean: SVector::from(s.x),
            covariance: p0,
        };
        let gm = SameTransition(&f);
        for k in 0..50 {
            let z = [2.0 + 0.1 * f64::from(k), 0.3 - 0.001 * f64::from(k)];
            let v_prev = (k > 0).then_some(10.0);
            f.step(&mut s, v_prev, z, &q, &r, k as usize).unwrap();
            let prior = if k > 0 {
                ekf::predict(&gm, &g, 10.0, &SMatrix::from_fn(|a, b| q[a][b]))
            } else {
                g
            };
            g = ekf::update(
                &gm,
                &prior,
                &SVector::from(z),
                &SMatrix::from_fn(|a, b| r[a][b]),
                k as usize,
            )
            .unwrap()
            .0;
            for a in 0..N {
                for b in 0..N {
                    assert_eq!(s.p[a][b].to_bits(), s.p[b][a].to_bits(), "P symmetric");
                }
            }
        }
        let mut worst: f64 = 0.0;
        for a in 0..N {
            worst = worst.max((s.x[a] - g.mean[a]).abs() / g.mean[a].abs().max(1e-300));
            for b in 0..N {
                // Relative to the entry's natural scale √(P_aa P_bb).
                let scale = (g.covariance[(a, a)] * g.covariance[(b, b)]).sqrt();
                worst = worst.max((s.p[a][b] - g.covariance[(a, b)]).abs() / scale);
            }
        }
        // P stays positive definite.
        let chol = SMatrix::<f64, N, N>::from_fn(|a, b| s.p[a][b]).cholesky();
        assert!(chol.is_some(), "P not positive definite");
        worst
    }

    #[test]
    fn specialised_step_equals_generic_joseph_ekf() {
        use HealthParameter::{Friction, LoadTorque, TorqueConstant};
        let p = MotorParams::PAPER_SIMULATION;
        // Euler: the generic model's Jacobian is exact, so the two agree to rounding. Exact:
        // central differences in the generic model leave ~1e-9 relative error in its k_T and b
        // columns, hence the looser bound.
        for (integrator, tol) in [(Integrator::Euler, 1e-9), (Integrator::Exact, 1e-6)] {
            let f = MotorFilter::<4>::new(p, &[TorqueConstant, LoadTorque], 0.005, integrator);
            let (dx, dp) = specialised_vs_generic(&f, [1.0, 0.2, 1.25, 0.06]);
            assert!(
                dx < tol && dp < tol,
                "{integrator:?} k_T, T_L: {dx:e} {dp:e}"
            );
            let f = MotorFilter::<5>::new(
                p,
                &[Friction, TorqueConstant, LoadTorque],
                0.005,
                integrator,
            );
            let (dx, dp) = specialised_vs_generic(&f, [1.0, 0.2, 0.003, 1.25, 0.06]);
            assert!(
                dx < tol && dp < tol,
                "{integrator:?} b, k_T, T_L: {dx:e} {dp:e}"
            );
            let f = MotorFilter::<3>::new(p, &[LoadTorque], 0.005, integrator);
            let (dx, dp) = specialised_vs_generic(&f, [1.0, 0.2, 0.06]);
            assert!(dx < tol && dp < tol, "{integrator:?} T_L: {dx:e} {dp:e}");
        }
        // The update algebra for every layout, to rounding, and the specialised filter's own
        // guarantees (P bit-for-bit symmetric, positive definite) along the way.
        for (integrator, tol) in [(Integrator::Euler, 1e-12), (Integrator::Exact, 1e-12)] {
            let worst = [
                compare::<3>(&[TorqueConstant], integrator),
                compare::<3>(&[Friction], integrator),
                compare::<4>(&[TorqueConstant, LoadTorque], integrator),
                compare::<4>(&[LoadTorque, Friction], integrator),
                compare::<5>(&[TorqueConstant, LoadTorque, Friction], integrator),
                compare::<5>(&[Friction, TorqueConstant, LoadTorque], integrator),
            ];
            for w in worst {
                assert!(w < tol, "{integrator:?}: relative difference {w:e}");
            }
        }
    }

    /// A linear model for the generic filter: constant velocity, x = [position, velocity],
    /// F = [[1, 1], [0, 1]], H = [1, 0].
    struct ConstantVelocity;

    impl Model<2, 1> for ConstantVelocity {
        type Input = ();
        fn transition(&self, x: &SVector<f64, 2>, _: ()) -> SVector<f64, 2> {
            SVector::from([x[0] + x[1], x[1]])
        }
        fn transition_jacobian(&self, _: &SVector<f64, 2>, _: ()) -> SMatrix<f64, 2, 2> {
            SMatrix::<f64, 2, 2>::new(1.0, 1.0, 0.0, 1.0)
        }
        fn measurement(&self, x: &SVector<f64, 2>) -> SVector<f64, 1> {
            SVector::from([x[0]])
        }
        fn measurement_jacobian(&self, _: &SVector<f64, 2>) -> SMatrix<f64, 1, 2> {
            SMatrix::<f64, 1, 2>::new(1.0, 0.0)
        }
    }

    #[test]
    fn generic_kalman_filter_on_a_hand_computed_linear_example() {
        // x0 = [0, 1], P0 = I, Q = 0, R = 1, z = 4. By hand:
        //   x⁻ = F x0 = [1, 1],  P⁻ = F Fᵀ = [[2, 1], [1, 1]],
        //   S = 2 + 1 = 3,  K = P⁻ Hᵀ / S = [2/3, 1/3],  d = 4 − 1 = 3,
        //   x = x⁻ + K d = [3, 2],  P = P⁻ − K S Kᵀ = [[2/3, 1/3], [1/3, 2/3]]
        // (Joseph form gives the same P for the optimal gain).
        let m = ConstantVelocity;
        let x0 = GaussianState {
            mean: SVector::from([0.0, 1.0]),
            covariance: SMatrix::identity(),
        };
        let prior = ekf::predict(&m, &x0, (), &SMatrix::zeros());
        assert_eq!(prior.mean, SVector::from([1.0, 1.0]));
        assert_eq!(
            prior.covariance,
            SMatrix::<f64, 2, 2>::new(2.0, 1.0, 1.0, 1.0)
        );
        let r = SMatrix::<f64, 1, 1>::new(1.0);
        let (post, info) = ekf::update(&m, &prior, &SVector::from([4.0]), &r, 0).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() < 1e-14;
        assert!(close(info.innovation[0], 3.0) && close(info.innovation_covariance[(0, 0)], 3.0));
        assert!(close(info.gain[0], 2.0 / 3.0) && close(info.gain[1], 1.0 / 3.0));
        assert!(
            close(post.mean[0], 3.0) && close(post.mean[1], 2.0),
            "{}",
            post.mean
        );
        for (a, b, want) in [
            (0, 0, 2.0 / 3.0),
            (0, 1, 1.0 / 3.0),
            (1, 0, 1.0 / 3.0),
            (1, 1, 2.0 / 3.0),
        ] {
            assert!(
                close(post.covariance[(a, b)], want),
                "P = {}",
                post.covariance
            );
        }
        // Second step with Q = diag(0, 1/3), z = 5, by hand:
        //   x⁻ = [5, 2],  P⁻ = F P Fᵀ + Q = [[2, 1], [1, 1]],  S = 3,  K = [2/3, 1/3],
        //   d = 0, so x = [5, 2] and P is again [[2/3, 1/3], [1/3, 2/3]].
        let q = SMatrix::<f64, 2, 2>::new(0.0, 0.0, 0.0, 1.0 / 3.0);
        let prior = ekf::predict(&m, &post, (), &q);
        assert!(close(prior.covariance[(0, 0)], 2.0) && close(prior.covariance[(1, 1)], 1.0));
        let (post, _) = ekf::update(&m, &prior, &SVector::from([5.0]), &r, 1).unwrap();
        assert!(
            close(post.mean[0], 5.0) && close(post.mean[1], 2.0),
            "{}",
            post.mean
        );
        assert!(
            close(post.covariance[(0, 0)], 2.0 / 3.0) && close(post.covariance[(1, 1)], 2.0 / 3.0)
        );
        // A negative R that makes S = P⁻₀₀ + R ≤ 0 is refused, not divided through.
        assert_eq!(
            ekf::update(
                &m,
                &prior,
                &SVector::from([5.0]),
                &SMatrix::<f64, 1, 1>::new(-2.0),
                7
            )
            .unwrap_err(),
            FilterError::CovarianceNotPositiveDefinite { step: 7 }
        );
    }

    /// Simulated cycles of the paper's motor at several ages, of two lengths, and three that
    /// make the filter fail mid-cycle (an infinite speed, a huge current, a NaN voltage).
    fn batch_data() -> Vec<crate::core::estimate::CycleData> {
        use crate::core::estimate::CycleData;
        use crate::core::physics::CycleConfig;
        use crate::core::physics::simulate::{
            NoiseStd, health_at, paper_case, simulate_noisy_cycle,
        };
        let mut out = Vec::new();
        for t in 0..13u32 {
            let truth = health_at(
                &MotorParams::PAPER_SIMULATION,
                &paper_case(3),
                f64::from(t) * 30.0,
            );
            let mut cycle = CycleConfig::paper_simulation();
            if t % 5 == 3 {
                cycle.duration = 2.0;
            }
            out.push(CycleData::from_trajectory(&simulate_noisy_cycle(
                &truth,
                &cycle,
                Integrator::Euler,
                NoiseStd::default(),
                7,
                t,
            )));
        }
        out[2].speed[150] = f64::INFINITY;
        out[6].current[40] = 1e300;
        out[9].voltage[77] = f64::NAN;
        out
    }

    fn same_bits<const N: usize>(a: &FilterState<N>, b: &FilterState<N>) -> bool {
        a.x.iter()
            .zip(&b.x)
            .all(|(u, v)| u.to_bits() == v.to_bits())
            && a.p
                .iter()
                .flatten()
                .zip(b.p.iter().flatten())
                .all(|(u, v)| u.to_bits() == v.to_bits())
    }

    fn batch_equals_alone<const N: usize>(health: &[HealthParameter], integrator: Integrator) {
        let p = MotorParams::PAPER_SIMULATION;
        let f = MotorFilter::<N>::new(p, health, 0.005, integrator);
        let data = batch_data();
        let samples: Vec<CycleSamples<'_>> = data
            .iter()
            .map(|d| CycleSamples {
                voltage: &d.voltage,
                speed: &d.speed,
                current: &d.current,
            })
            .collect();
        let mut x0 = [0.0; N];
        let mut p0 = [[0.0; N]; N];
        let mut q = [[0.0; N]; N];
        (p0[0][0], p0[1][1], q[0][0], q[1][1]) = (0.01, 1e-4, 1e-9, 1e-9);
        for (j, h) in health.iter().enumerate() {
            x0[2 + j] = p.get(*h);
            p0[2 + j][2 + j] = (0.1 * p.get(*h)).powi(2);
            q[2 + j][2 + j] = (1e-4 * p.get(*h)).powi(2);
        }
        for adaptive in [None, Some(0.9)] {
            for stop_at in [299, 399, usize::MAX] {
                let settings = RunSettings {
                    x0,
                    p0,
                    q,
                    r: [[0.01, 0.0], [0.0, 1e-4]],
                    adaptive,
                    stop_at,
                };
                let batch = run_cycles(&f, &settings, &samples);
                assert_eq!(batch.len(), samples.len());
                let mut failed = 0;
                for (j, (got, c)) in batch.iter().zip(&samples).enumerate() {
                    let alone = run_cycle(&f, &settings, c.voltage, c.speed, c.current);
                    let what =
                        format!("{health:?} {integrator:?} {adaptive:?} stop {stop_at} cycle {j}");
                    match (got, &alone) {
                        (Ok(a), Ok(b)) => assert!(same_bits(a, b), "{what}: {a:?} vs {b:?}"),
                        (Err(a), Err(b)) => {
                            assert_eq!(a, b, "{what}");
                            failed += 1;
                        }
                        _ => panic!("{what}: {got:?} vs {alone:?}"),
                    }
                }
                // The poisoned cycles fail (when the run reaches their bad sample), the rest not.
                assert!(
                    (2..=3).contains(&failed),
                    "{health:?} {integrator:?}: {failed} failed"
                );
            }
        }
    }

    #[test]
    fn cycles_run_side_by_side_are_bit_for_bit_each_cycle_run_alone() {
        use HealthParameter::{Friction, LoadTorque, TorqueConstant};
        for integrator in [Integrator::Euler, Integrator::Exact] {
            batch_equals_alone::<3>(&[TorqueConstant], integrator);
            // T_L alone: the exact map is the precomputed one.
            batch_equals_alone::<3>(&[LoadTorque], integrator);
            batch_equals_alone::<4>(&[TorqueConstant, LoadTorque], integrator);
            batch_equals_alone::<4>(&[LoadTorque, Friction], integrator);
            batch_equals_alone::<5>(&[Friction, TorqueConstant, LoadTorque], integrator);
        }
    }
}
