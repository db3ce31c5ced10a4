//! Stability of forward Euler at a motor's sample period.
//!
//! Forward Euler advances the state by `x_{k+1} = Φ x_k + …` with Φ = I + A·dt (the paper's
//! eq 12 with its typos fixed), where A is the continuous system matrix of eqs 5-6
//!
//! ```text
//! A = [ −b/J   k_T/J ]
//!     [ −k_T/L −R/L  ]
//! ```
//!
//! The recursion is stable iff the spectral radius ρ(Φ) = max |1 + λ·dt| over the eigenvalues λ
//! of A is below 1. For an eigenvalue λ = −α ± iβ (α > 0 for a physical motor),
//! |1 + λ dt|² = (1 − α dt)² + β² dt² < 1 ⇔ dt < 2α / |λ|², so the largest stable period is
//! `dt_max = min over λ of 2·(−Re λ)/|λ|²`: 2/|λ| for real eigenvalues, which for the
//! electrical pole λ ≈ −R/L is the familiar `dt < 2L/R`. The exact (zero-order-hold)
//! integrator e^{A dt} has spectral radius e^{Re λ · dt} < 1 for every dt.

use super::MotorParams;

/// The eigenvalues of A (eqs 5-6) as (real, imaginary) pairs.
pub fn system_eigenvalues(p: &MotorParams) -> [(f64, f64); 2] {
    let a11 = -p.friction / p.inertia;
    let a12 = p.torque_constant / p.inertia;
    let a21 = -p.torque_constant / p.inductance;
    let a22 = -p.resistance / p.inductance;
    let tr = a11 + a22;
    let det = a11 * a22 - a12 * a21;
    let disc = 0.25 * tr * tr - det;
    if disc >= 0.0 {
        let s = disc.sqrt();
        [(0.5 * tr + s, 0.0), (0.5 * tr - s, 0.0)]
    } else {
        let s = (-disc).sqrt();
        [(0.5 * tr, s), (0.5 * tr, -s)]
    }
}

/// Spectral radius of the forward-Euler transition matrix Φ = I + A·dt.
pub fn euler_spectral_radius(p: &MotorParams, dt: f64) -> f64 {
    system_eigenvalues(p)
        .iter()
        .map(|&(re, im)| ((1.0 + re * dt).powi(2) + (im * dt).powi(2)).sqrt())
        .fold(0.0, f64::max)
}

/// The largest sample period at which forward Euler is stable (ρ(I + A dt) < 1): the minimum
/// over the eigenvalues λ of A of 2·(−Re λ)/|λ|². Zero if an eigenvalue has Re λ ≥ 0 (the
/// continuous system itself is not asymptotically stable).
pub fn euler_max_stable_dt(p: &MotorParams) -> f64 {
    system_eigenvalues(p)
        .iter()
        .map(|&(re, im)| {
            let m2 = re * re + im * im;
            if re >= 0.0 || m2 == 0.0 {
                0.0
            } else {
                -2.0 * re / m2
            }
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::physics::{Discretization, Integrator};

    /// ρ from the eigenvalues of the Φ the simulator really uses (not from the formula above).
    fn rho_of_phi(p: &MotorParams, dt: f64, integrator: Integrator) -> f64 {
        let d = Discretization::new(p, dt, integrator);
        let phi = d.phi;
        let m = nalgebra::Matrix2::new(phi[0][0], phi[0][1], phi[1][0], phi[1][1]);
        m.complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    }

    #[test]
    fn spectral_radius_matches_the_simulators_transition_matrix() {
        for (p, dt) in [
            (MotorParams::PAPER_SIMULATION, 0.005),
            (MotorParams::PAPER_REACTION_WHEEL, 0.5),
            (MotorParams::PAPER_REACTION_WHEEL, 0.001),
        ] {
            let a = euler_spectral_radius(&p, dt);
            let b = rho_of_phi(&p, dt, Integrator::Euler);
            assert!((a - b).abs() < 1e-9 * b.max(1.0), "{a} vs {b}");
            assert!(rho_of_phi(&p, dt, Integrator::Exact) < 1.0);
        }
    }

    #[test]
    fn sect3_is_stable_and_the_reaction_wheel_at_2_hz_is_not() {
        let p = MotorParams::PAPER_SIMULATION;
        assert!(euler_spectral_radius(&p, 0.005) < 1.0);
        let rw = MotorParams::PAPER_REACTION_WHEEL;
        // R dt / L = 90.5: the electrical pole alone gives |1 − 90.5| ≈ 89.5.
        let rho = euler_spectral_radius(&rw, 0.5);
        assert!(rho > 80.0, "ρ = {rho}");
        let dt_max = euler_max_stable_dt(&rw);
        assert!((dt_max - 2.0 * rw.inductance / rw.resistance).abs() < 0.05 * dt_max);
        // Just inside and just outside the bound.
        assert!(euler_spectral_radius(&rw, 0.99 * dt_max) < 1.0);
        assert!(euler_spectral_radius(&rw, 1.01 * dt_max) > 1.0);
        let dt_max3 = euler_max_stable_dt(&p);
        assert!(euler_spectral_radius(&p, 0.999 * dt_max3) < 1.0);
        assert!(euler_spectral_radius(&p, 1.001 * dt_max3) > 1.0);
    }
}
