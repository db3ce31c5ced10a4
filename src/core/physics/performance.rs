//! Performance models S = sys(x) (eq 3) over one noise-free cycle, failure thresholds, and
//! component thresholds.
//!
//! A [`Performance`] bundles the model with the cycle and the integrator, so every S in a
//! result comes from one declared discretisation: it is never mixed silently.

use super::{
    CycleConfig, Discretization, HealthParameter, Integrator, MotorParams, zoh_discretization,
};
use serde::{Deserialize, Serialize};

/// Where the maximum of the output torque is taken.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PeakMode {
    /// The largest sampled value (default; what a controller logging at dt sees).
    #[default]
    Sampled,
    /// The continuous-time peak between samples (exact integrator only): refined by a golden
    /// section search on the exact inter-sample response.
    Continuous,
}

/// The scalar system performance S of one cycle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PerformanceModel {
    /// Max output torque max(k_T i − T_L) over the cycle (eq 9), N·m.
    MaxOutputTorque {
        /// Sampled (default) or continuous-time peak.
        #[serde(default)]
        peak: PeakMode,
    },
    /// Output torque J·dω/dt = k_T i − T_L − b ω at speed ω* during the pull-up (eq 14), N·m.
    /// The torque is interpolated linearly in ω between the two samples that bracket ω*; a
    /// motor that never reaches ω* delivers 0 there.
    TorqueAtSpeed {
        /// ω* (rad/s).
        speed: f64,
    },
    /// Max thrust c·ω² (eq 21) at the steady speed under the max input voltage, N. The steady
    /// state is the fixed point of both integrators, so this model is integrator-independent.
    MaxThrust {
        /// Thrust coefficient c (N·s²).
        thrust_coefficient: f64,
        /// Max input voltage (V).
        max_voltage: f64,
    },
}

impl PerformanceModel {
    /// Checks the model's own numbers.
    ///
    /// # Errors
    /// The offending field and the problem.
    pub fn validate(&self, integrator: Integrator) -> Result<(), (&'static str, String)> {
        match self {
            Self::MaxOutputTorque {
                peak: PeakMode::Continuous,
            } if integrator == Integrator::Euler => Err((
                "peak",
                "\"continuous\" needs integrator \"exact\" (Euler has no inter-sample response)"
                    .into(),
            )),
            Self::MaxOutputTorque { .. } => Ok(()),
            Self::TorqueAtSpeed { speed } if !speed.is_finite() || *speed <= 0.0 => {
                Err(("speed", format!("must be a finite number > 0, got {speed}")))
            }
            Self::TorqueAtSpeed { .. } => Ok(()),
            Self::MaxThrust {
                thrust_coefficient, ..
            } if !thrust_coefficient.is_finite() || *thrust_coefficient <= 0.0 => Err((
                "thrust_coefficient",
                format!("must be a finite number > 0, got {thrust_coefficient}"),
            )),
            Self::MaxThrust { max_voltage, .. }
                if !max_voltage.is_finite() || *max_voltage <= 0.0 =>
            {
                Err((
                    "max_voltage",
                    format!("must be a finite number > 0, got {max_voltage}"),
                ))
            }
            Self::MaxThrust { .. } => Ok(()),
        }
    }
}

/// When the system has failed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum FailureCriterion {
    /// S below this fraction of the initial (healthy) S; the paper's Sect. 3 uses 0.7.
    FractionOfInitial(f64),
    /// S below this absolute value (e.g. 5 mN·m for the reaction wheel).
    Below(f64),
}

impl FailureCriterion {
    /// The failure threshold on S given the healthy S.
    pub fn threshold(&self, initial: f64) -> f64 {
        match *self {
            Self::FractionOfInitial(f) => f * initial,
            Self::Below(v) => v,
        }
    }

    /// Checks the number.
    ///
    /// # Errors
    /// The offending field and the problem.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        match *self {
            Self::FractionOfInitial(f) if !(f.is_finite() && f > 0.0 && f < 1.0) => {
                Err(("fraction_of_initial", format!("must be in (0, 1), got {f}")))
            }
            Self::Below(v) if !v.is_finite() => Err(("below", format!("must be finite, got {v}"))),
            _ => Ok(()),
        }
    }
}

/// A performance model tied to the cycle it is evaluated on and the integrator that
/// simulates it.
#[derive(Clone, Debug, PartialEq)]
pub struct Performance {
    /// What S measures.
    pub model: PerformanceModel,
    /// The cycle S is evaluated on (its voltage profile drives the simulation).
    pub cycle: CycleConfig,
    /// The discretisation used.
    pub integrator: Integrator,
}

impl Performance {
    /// Bundles the three.
    pub fn new(model: PerformanceModel, cycle: CycleConfig, integrator: Integrator) -> Self {
        Self {
            model,
            cycle,
            integrator,
        }
    }

    /// S for a motor with parameters `params`, from one noise-free simulated cycle.
    ///
    /// Allocation-free: about one affine 2×2 step per sample.
    pub fn evaluate(&self, params: &MotorParams) -> f64 {
        match &self.model {
            PerformanceModel::MaxOutputTorque { peak } => self.max_output_torque(params, *peak),
            PerformanceModel::TorqueAtSpeed { speed } => self.torque_at_speed(params, *speed),
            PerformanceModel::MaxThrust {
                thrust_coefficient,
                max_voltage,
            } => {
                let w = params.steady_state(*max_voltage)[0].max(0.0);
                thrust_coefficient * w * w
            }
        }
    }

    fn max_output_torque(&self, params: &MotorParams, peak: PeakMode) -> f64 {
        self.max_output_torque_with(params, peak, true).0
    }

    /// Max output torque, stopping the recurrence once [`PeakBound`] certifies that no later
    /// sample can reach the running maximum (`early_stop`), or over the whole cycle. Also
    /// returns the number of samples visited.
    fn max_output_torque_with(
        &self,
        params: &MotorParams,
        peak: PeakMode,
        early_stop: bool,
    ) -> (f64, usize) {
        let dt = self.cycle.dt;
        let d = Discretization::new(params, dt, self.integrator);
        let n = self.cycle.samples();
        let (k, tl) = (params.torque_constant, params.load_torque);
        let mut x = [0.0, 0.0];
        let mut best = f64::NEG_INFINITY;
        let mut best_k = 0;
        let mut best_prev = x;
        let mut prev = x;
        let volts = self.cycle.voltage.sampler(dt);
        let mut bound = if early_stop {
            volts
                .two_pieces()
                .and_then(|pieces| PeakBound::new(&d, k, tl, pieces, n))
        } else {
            None
        };
        // Checks run on a falling torque, at growing gaps while they fail (a check that needs
        // the exact bound costs a logarithm and two exponentials, about ten recurrence steps).
        let mut next_check = 0;
        let mut gap = 1;
        let mut visited = n;
        for s in 0..n {
            let torque = k * x[1] - tl;
            if torque > best {
                best = torque;
                best_k = s;
                best_prev = prev;
                next_check = 0;
                gap = 1;
            } else if s >= next_check
                && let Some(b) = &mut bound
            {
                if b.certifies(s, x, best) {
                    visited = s + 1;
                    break;
                }
                next_check = s + gap;
                gap = (gap * 2).min(64);
            }
            prev = x;
            x = d.step(x, volts.at(s));
        }
        if peak == PeakMode::Continuous && self.integrator == Integrator::Exact && n > 1 {
            // The continuous peak lies within one sample of the sampled one: search
            // [t_{k−1}, t_{k+1}] on the exact response (two ZOH segments, voltage per segment).
            let start_k = best_k.saturating_sub(1);
            let start_x = if best_k == 0 { [0.0, 0.0] } else { best_prev };
            let span = if best_k == 0 { dt } else { 2.0 * dt };
            let at = |tau: f64| -> f64 {
                let first = tau.min(dt);
                let z = zoh_discretization(
                    params.resistance,
                    params.inductance,
                    params.inertia,
                    params.friction,
                    k,
                    first,
                );
                let v0 = self.cycle.voltage.at(start_k, dt);
                let mut y = apply(&z, start_x, v0, tl);
                if tau > dt {
                    let z2 = zoh_discretization(
                        params.resistance,
                        params.inductance,
                        params.inertia,
                        params.friction,
                        k,
                        tau - dt,
                    );
                    y = apply(&z2, y, self.cycle.voltage.at(start_k + 1, dt), tl);
                }
                k * y[1] - tl
            };
            best = best.max(golden_max(at, 0.0, span, 1e-12 * dt.max(1e-300)));
        }
        (best, visited)
    }

    fn torque_at_speed(&self, params: &MotorParams, target: f64) -> f64 {
        let dt = self.cycle.dt;
        let d = Discretization::new(params, dt, self.integrator);
        let torque = |x: [f64; 2]| {
            params.torque_constant * x[1] - params.load_torque - params.friction * x[0]
        };
        let mut x = [0.0, 0.0];
        let volts = self.cycle.voltage.sampler(dt);
        for s in 0..self.cycle.samples() {
            let next = d.step(x, volts.at(s));
            if x[0] <= target && next[0] >= target && next[0] > x[0] {
                let f = (target - x[0]) / (next[0] - x[0]);
                return torque(x) + f * (torque(next) - torque(x));
            }
            x = next;
        }
        0.0
    }

    /// S of the healthy motor and the failure threshold on S.
    pub fn initial_and_threshold(
        &self,
        params: &MotorParams,
        failure: &FailureCriterion,
    ) -> (f64, f64) {
        let s0 = self.evaluate(params);
        (s0, failure.threshold(s0))
    }

    /// The value of health parameter `p` at which S falls to `threshold` while the other
    /// parameters keep their values in `params` (a component threshold, Sect. 3.3).
    ///
    /// The bracket is grown from the current value in the degradation direction of `p`
    /// (k_T down, T_L and b up), then bisected to a relative width of 1e-12.
    ///
    /// # Errors
    /// [`ThresholdNotReached`] if no admissible value of `p` brings S to the threshold.
    pub fn component_threshold(
        &self,
        params: &MotorParams,
        p: HealthParameter,
        threshold: f64,
    ) -> Result<f64, ThresholdNotReached> {
        let h0 = params.get(p);
        let s = |v: f64| self.evaluate(&params.with(p, v));
        if s(h0) < threshold {
            return Ok(h0);
        }
        let dir = p.degradation_sign();
        let scale = if h0.abs() > 0.0 { h0.abs() } else { 1e-6 };
        let mut good = h0;
        let mut step = 0.05 * scale;
        let mut bad = None;
        for _ in 0..200 {
            let mut candidate = good + dir * step;
            if dir < 0.0 && candidate <= 0.0 {
                candidate = 0.0;
            }
            if s(candidate) < threshold {
                bad = Some(candidate);
                break;
            }
            if candidate == 0.0 {
                break;
            }
            good = candidate;
            step *= 2.0;
        }
        let Some(mut bad) = bad else {
            return Err(ThresholdNotReached {
                parameter: p,
                threshold,
            });
        };
        for _ in 0..200 {
            let mid = 0.5 * (good + bad);
            if (bad - good).abs() <= 1e-12 * scale.max(mid.abs()) {
                break;
            }
            if s(mid) < threshold {
                bad = mid;
            } else {
                good = mid;
            }
        }
        Ok(0.5 * (good + bad))
    }
}

/// No admissible value of a health parameter alone brings S down to the threshold.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error("degrading {parameter} alone never brings S below the threshold {threshold}")]
pub struct ThresholdNotReached {
    /// The parameter.
    pub parameter: HealthParameter,
    /// The threshold on S.
    pub threshold: f64,
}

/// A certified upper bound on the output torque k_T i − T_L at every sample after the current
/// one, for an input that is constant on two pieces (a step or a constant voltage).
///
/// Math note. On a piece with constant input V the recurrence x⁺ = Φ x + γ_V V + γ_L T_L has
/// the fixed point x_ss = (I − Φ)⁻¹(γ_V V + γ_L T_L) and x_{s+m} = x_ss + Φᵐ e with
/// e = x_s − x_ss. The current deviation f(t) = [Φᵗ e]₁ is bounded over all t ≥ 0 in closed
/// form, which bounds every integer m ≥ 0:
/// - real eigenvalues 1 > λ₁ > λ₂ > 0 (overdamped): by Sylvester's formula
///   Φᵗ = (λ₁ᵗ (Φ − λ₂ I) − λ₂ᵗ (Φ − λ₁ I)) / (λ₁ − λ₂), f(t) = α λ₁ᵗ + β λ₂ᵗ has at most one
///   critical point, so sup f = max(f(0), 0, f(t*));
/// - real eigenvalues with λ₂ ≤ 0 (Euler at a large step): f ≤ max(α, 0) + |β|;
/// - complex eigenvalues μ ± iν of modulus ρ < 1 (underdamped): (Φ − μ I)² = −ν² I gives
///   Φᵗ = ρᵗ (cos θt I + sin θt (Φ − μ I)/ν), so |f| ≤ √(e₁² + ([(Φ − μ I) e]₁/ν)²).
///
/// After the switch to the second piece the state is x_ss,2 + Φᵐ(Δ + Φʲ e) with
/// Δ = x_ss,1 − x_ss,2, so its current is at most i_ss,2 + sup f_Δ + sup f_e. The bound adds a
/// margin of 1e-7 of the magnitudes involved, far above the rounding of these formulas and of
/// the floating-point recurrence itself (≲ 1e-11 relative under the conditions below), so the
/// maximum found with the early stop is the one of the full cycle, bit for bit (tested over
/// random motors against the full recurrence). Outside these conditions (spectral radius
/// within 1e-6 of 1, real eigenvalues closer than 1e-3, a sampled input) the full cycle runs.
#[derive(Clone, Copy, Debug)]
struct PeakBound {
    phi10: f64,
    phi11: f64,
    modes: Modes,
    /// Fixed points of the two pieces.
    ss: [[f64; 2]; 2],
    /// First sample driven by the second piece.
    switch: usize,
    /// Bound on the current beyond the deviation from each piece's fixed point: for the first
    /// piece i_ss,2 + sup f_Δ (or i_ss,1 if the cycle ends first), for the second i_ss,2.
    tail: [f64; 2],
    /// Magnitude of the tail terms (for the margin).
    tail_scale: [f64; 2],
    k: f64,
    tl: f64,
}

#[derive(Clone, Copy, Debug)]
enum Modes {
    /// Real eigenvalues l1 > l2 (l1 in (0, 1), |l2| < 1) and their logarithms (l2 > 0 only),
    /// computed when a bound first needs them (`None` until then).
    Real {
        l1: f64,
        l2: f64,
        logs: Option<(f64, f64)>,
    },
    /// Complex eigenvalues mu ± i nu.
    Complex { mu: f64, nu: f64 },
}

impl PeakBound {
    fn new(
        d: &Discretization,
        k: f64,
        tl: f64,
        pieces: (f64, usize, f64),
        n: usize,
    ) -> Option<Self> {
        let p = &d.phi;
        let tr = p[0][0] + p[1][1];
        let det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
        let disc = 0.25 * tr * tr - det;
        if !(disc.is_finite() && k.is_finite() && tl.is_finite()) {
            return None;
        }
        let modes = if disc > 0.0 {
            let h = disc.sqrt();
            // The larger-modulus root first, the other from the product (no cancellation).
            let big = if tr >= 0.0 {
                0.5 * tr + h
            } else {
                0.5 * tr - h
            };
            let small = det / big;
            let (l1, l2) = if big >= small {
                (big, small)
            } else {
                (small, big)
            };
            if !(l1 > 0.0 && l1 < 1.0 - 1e-6 && l2 > -(1.0 - 1e-6) && l1 - l2 >= 1e-3) {
                return None;
            }
            Modes::Real { l1, l2, logs: None }
        } else {
            let (mu, nu) = (0.5 * tr, (-disc).sqrt());
            if !(det < (1.0 - 1e-6) * (1.0 - 1e-6) && nu > 1e-6 * mu.abs().max(1e-300)) {
                return None;
            }
            Modes::Complex { mu, nu }
        };
        let m = [[1.0 - p[0][0], -p[0][1]], [-p[1][0], 1.0 - p[1][1]]];
        let mdet = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let fixed = |v: f64| {
            let g0 = d.gamma_voltage[0] * v + d.gamma_load[0] * d.load_torque;
            let g1 = d.gamma_voltage[1] * v + d.gamma_load[1] * d.load_torque;
            [
                (m[1][1] * g0 - m[0][1] * g1) / mdet,
                (m[0][0] * g1 - m[1][0] * g0) / mdet,
            ]
        };
        let (v1, switch, v2) = pieces;
        let mut b = Self {
            phi10: p[1][0],
            phi11: p[1][1],
            modes,
            ss: [fixed(v1), fixed(v2)],
            switch,
            tail: [0.0; 2],
            tail_scale: [0.0; 2],
            k,
            tl,
        };
        let i2 = b.ss[1][1];
        b.tail[1] = i2;
        b.tail_scale[1] = i2.abs();
        if switch < n {
            let delta = [b.ss[0][0] - b.ss[1][0], b.ss[0][1] - b.ss[1][1]];
            let (sup, amp, _) = b.sup_current(delta, true);
            b.tail[0] = i2 + sup;
            b.tail_scale[0] = i2.abs() + amp;
        } else {
            b.tail[0] = b.ss[0][1];
            b.tail_scale[0] = b.ss[0][1].abs();
        }
        let finite = b.ss.iter().flatten().chain(&b.tail).chain(&b.tail_scale);
        finite.into_iter().all(|v| v.is_finite()).then_some(b)
    }

    /// An upper bound on the current component of Φᵗ e over t ≥ 0, and the magnitude of the
    /// modal amplitudes (for the margin). With `exact` false, the bound may be looser where
    /// the exact one needs logarithms and exponentials; the third value says whether it is.
    ///
    /// For real eigenvalues f(t) = α λ₁ᵗ + β λ₂ᵗ = λ₁ᵗ (α + β ρᵗ) with ρ = λ₂/λ₁ in (0, 1).
    /// Only α > 0 > β can put a maximum inside t > 0: with α and β of one sign f is monotone,
    /// and with α < 0 < β both factors fall while f is positive, so the one critical point is
    /// a minimum. In every other case sup f = max(f(0), 0), and for α > 0 > β, f ≤ α (λ₁ᵗ ≤ 1,
    /// β ρᵗ < 0) bounds it without the critical point.
    #[inline]
    fn sup_current(&mut self, e: [f64; 2], exact: bool) -> (f64, f64, bool) {
        match &mut self.modes {
            Modes::Real { l1, l2, logs } => {
                let (l1, l2) = (*l1, *l2);
                let g = l1 - l2;
                let alpha = (self.phi10 * e[0] + (self.phi11 - l2) * e[1]) / g;
                let beta = -(self.phi10 * e[0] + (self.phi11 - l1) * e[1]) / g;
                let amp = alpha.abs() + beta.abs();
                if l2 <= 0.0 {
                    return (alpha.max(0.0) + beta.abs(), amp, false);
                }
                let sup = e[1].max(alpha + beta).max(0.0);
                if !(alpha > 0.0 && beta < 0.0) {
                    return (sup, amp, false);
                }
                if !exact {
                    return (sup.max(alpha), amp, true);
                }
                let (ln1, ln2) = *logs.get_or_insert_with(|| (l1.ln(), l2.ln()));
                // f'(t) = 0 ⇔ (λ₁/λ₂)ᵗ = r.
                let r = -(beta * ln2) / (alpha * ln1);
                let mut sup = sup;
                if r > 1.0 && r.is_finite() {
                    let t = r.ln() / (ln1 - ln2);
                    sup = sup.max(alpha * (ln1 * t).exp() + beta * (ln2 * t).exp());
                }
                (sup, amp, false)
            }
            Modes::Complex { mu, nu } => {
                let b = (self.phi10 * e[0] + (self.phi11 - *mu) * e[1]) / *nu;
                let amp = e[1].hypot(b);
                (amp, amp, false)
            }
        }
    }

    /// Whether the torque at every sample after s, given x_s, stays below `best` (the bound,
    /// margin included). The cheap bound is tried first; the exact one only if it fails.
    #[inline]
    fn certifies(&mut self, s: usize, x: [f64; 2], best: f64) -> bool {
        let piece = usize::from(s >= self.switch);
        let ss = self.ss[piece];
        let e = [x[0] - ss[0], x[1] - ss[1]];
        let (sup, amp, loose) = self.sup_current(e, false);
        let scale =
            self.k * (amp + self.tail_scale[piece] + ss[1].abs() + x[1].abs()) + self.tl.abs();
        let (k, tl, tail) = (self.k, self.tl, self.tail[piece]);
        let bound = |sup: f64| k * (sup + tail) - tl + 1e-7 * scale;
        if bound(sup) < best {
            return true;
        }
        loose && bound(self.sup_current(e, true).0) < best
    }
}

fn apply(z: &super::zoh::ZohMaps<f64>, x: [f64; 2], v: f64, tl: f64) -> [f64; 2] {
    [
        z.phi[0][0] * x[0] + z.phi[0][1] * x[1] + z.gamma_voltage[0] * v + z.gamma_load[0] * tl,
        z.phi[1][0] * x[0] + z.phi[1][1] * x[1] + z.gamma_voltage[1] * v + z.gamma_load[1] * tl,
    ]
}

/// Max of a unimodal function on [a, b] by golden-section search.
fn golden_max(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, tol: f64) -> f64 {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    for _ in 0..200 {
        if (b - a).abs() <= tol {
            break;
        }
        if fc > fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    fc.max(fd)
}

#[cfg(test)]
mod tests {
    use super::super::{CycleConfig, VoltageProfile};
    use super::*;

    fn sect3(integrator: Integrator, peak: PeakMode) -> Performance {
        Performance::new(
            PerformanceModel::MaxOutputTorque { peak },
            CycleConfig::paper_simulation(),
            integrator,
        )
    }

    // Provenance of the golden numbers below: `tests/data/golden.py` recomputes them in pure
    // Python with no code shared with the crate (forward Euler; RK4 with 40 sub-steps per sample
    // for the zero-order-hold response instead of the matrix exponential). The paper prints no
    // S0 and rounds the thresholds to 0.884 and 0.3897 (read off its figures).

    #[test]
    fn paper_sect3_initial_performance() {
        // golden.py: Euler 0.997410, exact (RK4 ZOH) 0.942315. The continuous peak 0.94392 lies
        // between samples and is checked against the sampled one: it must be larger.
        let p = MotorParams::PAPER_SIMULATION;
        let s0 = sect3(Integrator::Euler, PeakMode::Sampled).evaluate(&p);
        assert!((s0 - 0.99741).abs() < 1e-5, "S0 = {s0}");
        let s0 = sect3(Integrator::Exact, PeakMode::Sampled).evaluate(&p);
        assert!((s0 - 0.94231).abs() < 1e-5, "S0 exact sampled = {s0}");
        let s0 = sect3(Integrator::Exact, PeakMode::Continuous).evaluate(&p);
        assert!((s0 - 0.94392).abs() < 1e-5, "S0 exact continuous = {s0}");
        assert!(
            s0 > 0.94231,
            "the continuous peak is at least the sampled one"
        );
    }

    /// The sample of the (first) sampled maximum over the full cycle.
    fn peak_sample(perf: &Performance, params: &MotorParams) -> usize {
        let d = Discretization::new(params, perf.cycle.dt, perf.integrator);
        let volts = perf.cycle.voltage.sampler(perf.cycle.dt);
        let (mut x, mut best, mut at) = ([0.0, 0.0], f64::NEG_INFINITY, 0);
        for s in 0..perf.cycle.samples() {
            let t = params.torque_constant * x[1] - params.load_torque;
            if t > best {
                best = t;
                at = s;
            }
            x = d.step(x, volts.at(s));
        }
        at
    }

    #[test]
    fn early_stop_gives_the_full_cycle_maximum_bit_for_bit_over_random_motors() {
        use rand::rngs::ChaCha8Rng;
        use rand::{RngExt, SeedableRng};
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let log_uniform = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| {
            (lo.ln() + (hi.ln() - lo.ln()) * rng.random::<f64>()).exp()
        };
        let (mut cases, mut stable, mut stopped, mut visited_stopped) = (0, 0, 0usize, 0usize);
        // Cases whose peak lies in the first half of the cycle: there the stop should trigger.
        let (mut early_peak, mut early_peak_stopped) = (0usize, 0usize);
        for _ in 0..3000 {
            let params = MotorParams {
                resistance: log_uniform(&mut rng, 0.3, 60.0),
                inductance: log_uniform(&mut rng, 1e-3, 1.0),
                inertia: log_uniform(&mut rng, 1e-4, 0.1),
                friction: log_uniform(&mut rng, 1e-7, 1e-2),
                torque_constant: log_uniform(&mut rng, 0.01, 3.0),
                load_torque: if rng.random::<f64>() < 0.1 {
                    0.0
                } else {
                    log_uniform(&mut rng, 1e-5, 0.5)
                },
            };
            let dt = [0.0005, 0.001, 0.005, 0.01, 0.05][rng.random_range(0..5)];
            let voltage = if rng.random::<f64>() < 0.7 {
                VoltageProfile::Step {
                    level: log_uniform(&mut rng, 0.5, 50.0),
                    on_until: log_uniform(&mut rng, 0.01, 3.0),
                }
            } else {
                VoltageProfile::Constant {
                    level: log_uniform(&mut rng, 0.5, 50.0),
                }
            };
            let cycle = CycleConfig {
                dt,
                duration: log_uniform(&mut rng, 0.1, 4.0).max(dt),
                voltage,
                accept_other_rates: false,
            };
            // The two pieces agree with the sampler.
            let sampler = cycle.voltage.sampler(dt);
            let (v1, sw, v2) = sampler.two_pieces().unwrap();
            for s in 0..cycle.samples() {
                assert_eq!(sampler.at(s), if s < sw { v1 } else { v2 });
            }
            for integrator in [Integrator::Euler, Integrator::Exact] {
                let perf = Performance::new(
                    PerformanceModel::MaxOutputTorque {
                        peak: PeakMode::Sampled,
                    },
                    cycle.clone(),
                    integrator,
                );
                let (full, n) = perf.max_output_torque_with(&params, PeakMode::Sampled, false);
                let (fast, visited) = perf.max_output_torque_with(&params, PeakMode::Sampled, true);
                cases += 1;
                assert!(
                    full.to_bits() == fast.to_bits() || (full.is_nan() && fast.is_nan()),
                    "{params:?} {cycle:?} {integrator:?}: full {full} early stop {fast}"
                );
                if full.is_finite() {
                    stable += 1;
                }
                if visited < n {
                    stopped += 1;
                    visited_stopped += visited;
                }
                let d = Discretization::new(&params, dt, integrator);
                if full.is_finite()
                    && PeakBound::new(
                        &d,
                        params.torque_constant,
                        params.load_torque,
                        (v1, sw, v2),
                        n,
                    )
                    .is_some()
                    && peak_sample(&perf, &params) < n / 2
                {
                    early_peak += 1;
                    early_peak_stopped += usize::from(visited < n);
                }
                if integrator == Integrator::Exact && rng.random::<f64>() < 0.05 {
                    let a = perf.max_output_torque_with(&params, PeakMode::Continuous, false);
                    let b = perf.max_output_torque_with(&params, PeakMode::Continuous, true);
                    assert_eq!(a.0.to_bits(), b.0.to_bits());
                }
            }
        }
        eprintln!(
            "{cases} cases, {stable} finite, {stopped} stopped early after {} samples on average; \
             {early_peak_stopped} of {early_peak} with a bound and the peak in the first half",
            visited_stopped / stopped.max(1)
        );
        // The test is not vacuous: most cases that can stop early do.
        assert!(stopped * 3 > stable, "{stopped} of {stable} stopped early");
        assert!(
            early_peak_stopped * 10 > early_peak * 9,
            "{early_peak_stopped} of {early_peak}"
        );
        // The paper's motor stops right after its current peak.
        let perf = sect3(Integrator::Euler, PeakMode::Sampled);
        let (s0, visited) =
            perf.max_output_torque_with(&MotorParams::PAPER_SIMULATION, PeakMode::Sampled, true);
        assert!((s0 - 0.99741).abs() < 1e-5);
        assert!(visited < 60, "visited {visited} of 600 samples");
    }

    #[test]
    fn paper_sect3_component_thresholds() {
        let perf = sect3(Integrator::Euler, PeakMode::Sampled);
        let p = MotorParams::PAPER_SIMULATION;
        // golden.py bisects S(k_T) = 0.7 S0 and S(T_L) = 0.7 S0 on its own Euler loop:
        // k_T 0.884645, T_L 0.389167.
        let (_, thr) = perf.initial_and_threshold(&p, &FailureCriterion::FractionOfInitial(0.7));
        let kt = perf
            .component_threshold(&p, HealthParameter::TorqueConstant, thr)
            .unwrap();
        let tl = perf
            .component_threshold(&p, HealthParameter::LoadTorque, thr)
            .unwrap();
        assert!((kt - 0.8846).abs() < 5e-4, "k_T threshold {kt}");
        assert!((tl - 0.3892).abs() < 5e-4, "T_L threshold {tl}");
        // At the threshold S equals the failure threshold.
        assert!((perf.evaluate(&p.with(HealthParameter::TorqueConstant, kt)) - thr).abs() < 1e-9);
    }

    #[test]
    fn reaction_wheel_torque_at_speed_and_friction_threshold() {
        // golden.py (`reaction_wheel`, its own Euler loop at 1 ms): 14.0046 mN·m at ω*, and
        // bisection of torque(b) = 5 mN·m gives b = 3.87440e-5. The paper prints neither.
        let p = MotorParams::PAPER_REACTION_WHEEL;
        let cycle = CycleConfig {
            dt: 0.001,
            duration: 30.0,
            voltage: VoltageProfile::Constant { level: 24.0 },
            accept_other_rates: false,
        };
        for integrator in [Integrator::Euler, Integrator::Exact] {
            let perf = Performance::new(
                PerformanceModel::TorqueAtSpeed { speed: 314.16 },
                cycle.clone(),
                integrator,
            );
            let s0 = perf.evaluate(&p);
            assert!(
                (s0 - 0.0140).abs() < 5e-5,
                "healthy torque at ω* = {s0} ({integrator:?})"
            );
            let b = perf
                .component_threshold(&p, HealthParameter::Friction, 0.005)
                .unwrap();
            assert!((b - 3.874e-5).abs() < 2e-8, "friction threshold {b}");
        }
        // 2 Hz logging as in the test campaign: Euler is unstable there (R dt / L = 90), the exact
        // integrator is not.
        let slow = CycleConfig {
            dt: 0.5,
            duration: 60.0,
            voltage: VoltageProfile::Constant { level: 24.0 },
            accept_other_rates: false,
        };
        let perf = Performance::new(
            PerformanceModel::TorqueAtSpeed { speed: 314.16 },
            slow,
            Integrator::Exact,
        );
        assert!((perf.evaluate(&p) - 0.0140).abs() < 2e-4);
    }

    #[test]
    fn max_thrust_is_c_omega_squared_at_steady_speed() {
        let p = MotorParams {
            resistance: 1.0,
            inductance: 1e-4,
            inertia: 1e-7,
            friction: 3.31e-6,
            torque_constant: 1e-3,
            load_torque: 0.0,
        };
        let (c, v) = (4.7202e-8, 2.7);
        let perf = Performance::new(
            PerformanceModel::MaxThrust {
                thrust_coefficient: c,
                max_voltage: v,
            },
            CycleConfig::paper_simulation(),
            Integrator::Euler,
        );
        // Steady state of eq 10 with T_L = 0: ω = k V / (R b + k²).
        let omega = |b: f64| p.torque_constant * v / (p.resistance * b + p.torque_constant.powi(2));
        let w = p.steady_state(v)[0];
        assert!((w - omega(p.friction)).abs() < 1e-9 * w, "ω = {w}");
        let s0 = perf.evaluate(&p);
        assert!((s0 - c * w * w).abs() < 1e-15, "S0 = {s0}");
        // A threshold below the healthy thrust (0.0185 N), so the search has to run: 70 % of S0.
        // Analytic friction threshold: c ω*² = thr ⇒ ω* = √(thr / c), b* = (k V / ω* − k²) / R.
        let thr = 0.7 * s0;
        let w_star = (thr / c).sqrt();
        let b_star = (p.torque_constant * v / w_star - p.torque_constant.powi(2)) / p.resistance;
        let b = perf
            .component_threshold(&p, HealthParameter::Friction, thr)
            .unwrap();
        assert!(b > p.friction, "the friction threshold {b} must exceed b0");
        assert!(
            (b - b_star).abs() < 1e-9 * b_star,
            "friction threshold {b} vs analytic {b_star}"
        );
        let s_b = perf.evaluate(&p.with(HealthParameter::Friction, b));
        assert!((s_b - thr).abs() < 1e-9, "S(b) = {s_b} vs threshold {thr}");
    }

    #[test]
    fn failure_criterion_json_shapes() {
        let f: FailureCriterion = serde_json::from_str(r#"{"fraction_of_initial": 0.7}"#).unwrap();
        assert_eq!(f, FailureCriterion::FractionOfInitial(0.7));
        let f: FailureCriterion = serde_json::from_str(r#"{"below": 0.005}"#).unwrap();
        assert_eq!(f.threshold(1.0), 0.005);
    }
}
