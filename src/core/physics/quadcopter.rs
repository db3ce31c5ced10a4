//! Quadcopter hover model (Sect. 5.3.1): hover dynamics (eq 19), the motor mixer (eq 20) and its
//! inverse, rotor thrust (eq 21) and the hover failure threshold (eq 22).

use serde::{Deserialize, Serialize};

/// Standard gravity (m/s²).
pub const GRAVITY: f64 = 9.81;

/// Airframe parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Airframe {
    /// Mass m (kg).
    pub mass: f64,
    /// Roll inertia J_x (kg·m²).
    pub inertia_x: f64,
    /// Pitch inertia J_y (kg·m²).
    pub inertia_y: f64,
    /// Yaw inertia J_z (kg·m²).
    pub inertia_z: f64,
    /// Arm length l (m).
    pub arm_length: f64,
    /// Rotor thrust coefficient c (N·s²): f = c ω² (eq 21).
    pub thrust_coefficient: f64,
    /// Rotor drag (yaw moment) coefficient d (N·m·s²).
    pub drag_coefficient: f64,
}

impl Airframe {
    /// The Parrot Mambo of Sect. 5: 63 g; c from the paper's 0.232 N at 2217 rad/s. The inertias,
    /// arm and drag coefficient are those of the MathWorks Parrot Minidrone model the paper cites.
    pub fn parrot_mambo() -> Self {
        Self {
            mass: 0.063,
            inertia_x: 5.82857e-5,
            inertia_y: 7.16914e-5,
            inertia_z: 1.0e-4,
            arm_length: 0.0624,
            thrust_coefficient: thrust_coefficient_from(0.232, 2217.0),
            drag_coefficient: 1.0e-10,
        }
    }

    /// Generalised forces [u_z, u_φ, u_θ, u_ψ] from squared rotor speeds (the inverse of eq 20).
    pub fn forces_from_speeds_squared(&self, w2: [f64; 4]) -> [f64; 4] {
        let (c, l, d) = (
            self.thrust_coefficient,
            self.arm_length,
            self.drag_coefficient,
        );
        [
            c * (w2[0] + w2[1] + w2[2] + w2[3]),
            c * l * (-w2[0] - w2[1] + w2[2] + w2[3]),
            c * l * (-w2[0] + w2[1] + w2[2] - w2[3]),
            d * (-w2[0] + w2[1] - w2[2] + w2[3]),
        ]
    }

    /// Squared rotor speeds [ω₁², …, ω₄²] from generalised forces (eq 20, the motor mixer).
    pub fn speeds_squared_from_forces(&self, u: [f64; 4]) -> [f64; 4] {
        let (c, l, d) = (
            self.thrust_coefficient,
            self.arm_length,
            self.drag_coefficient,
        );
        let (a, b, e) = (1.0 / (4.0 * c), 1.0 / (4.0 * c * l), 1.0 / (4.0 * d));
        [
            a * u[0] - b * u[1] - b * u[2] - e * u[3],
            a * u[0] - b * u[1] + b * u[2] + e * u[3],
            a * u[0] + b * u[1] + b * u[2] - e * u[3],
            a * u[0] + b * u[1] - b * u[2] + e * u[3],
        ]
    }

    /// Rotor speeds (rad/s) from generalised forces; a negative ω² (an infeasible command) is
    /// clipped to 0.
    pub fn speeds_from_forces(&self, u: [f64; 4]) -> [f64; 4] {
        self.speeds_squared_from_forces(u)
            .map(|w2| w2.max(0.0).sqrt())
    }

    /// Accelerations [z̈, φ̈, θ̈, ψ̈] under forces `u` (eq 19).
    pub fn hover_accelerations(&self, u: [f64; 4]) -> [f64; 4] {
        [
            u[0] / self.mass - GRAVITY,
            u[1] / self.inertia_x,
            u[2] / self.inertia_y,
            u[3] / self.inertia_z,
        ]
    }

    /// The rotor speed at which four equal rotors hold the weight: √(m g / (4 c)).
    pub fn hover_speed(&self) -> f64 {
        (self.mass * GRAVITY / (4.0 * self.thrust_coefficient)).sqrt()
    }
}

/// Rotor thrust f = c ω² (eq 21), N.
pub fn thrust(thrust_coefficient: f64, speed: f64) -> f64 {
    thrust_coefficient * speed * speed
}

/// c = f / ω² from one measured thrust at one speed.
pub fn thrust_coefficient_from(thrust: f64, speed: f64) -> f64 {
    thrust / (speed * speed)
}

/// Conditions of the take-off that sets the hover threshold (eq 22).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TakeOff {
    /// Mass m (kg).
    pub mass: f64,
    /// Take-off acceleration a (m/s²).
    pub acceleration: f64,
    /// Drag coefficient C_d.
    pub drag_coefficient: f64,
    /// Air density ρ (kg/m³).
    pub air_density: f64,
    /// Take-off speed v (m/s).
    pub speed: f64,
    /// Horizontal cross-section A (m²; the paper prints m³).
    pub area: f64,
}

impl TakeOff {
    /// The paper's Sect. 5.4.2 numbers.
    pub fn paper() -> Self {
        Self {
            mass: 0.063,
            acceleration: 2.5,
            drag_coefficient: 0.0624,
            air_density: 1.225,
            speed: 2.5,
            area: 0.325,
        }
    }

    /// Drag f_d = C_d ½ ρ v² A (N).
    pub fn drag(&self) -> f64 {
        self.drag_coefficient * 0.5 * self.air_density * self.speed * self.speed * self.area
    }

    /// F_hov = m (g + a) + f_d (eq 22), total over the airframe (N).
    pub fn hover_thrust(&self) -> f64 {
        self.mass * (GRAVITY + self.acceleration) + self.drag()
    }

    /// F_hov / 4: the max thrust each of four motors must keep (N), the failure threshold.
    ///
    /// With the paper's printed inputs this is 0.2133 N; the paper prints 0.2224 N, which its
    /// inputs do not give (f_d comes out 0.0776 N as printed, so the gap is in m(g + a)).
    pub fn per_motor_threshold(&self) -> f64 {
        self.hover_thrust() / 4.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_thrust_coefficient_and_hover_balance() {
        let c = thrust_coefficient_from(0.232, 2217.0);
        assert!((c - 4.7202e-8).abs() < 1e-12, "c = {c}");
        let lift = 4.0 * thrust(c, 1809.12);
        assert!(
            (lift - 0.063 * GRAVITY).abs() / (0.063 * GRAVITY) < 1e-3,
            "4 c ω² = {lift}"
        );
    }

    #[test]
    fn paper_hover_threshold() {
        let t = TakeOff::paper();
        assert!((t.drag() - 0.0776).abs() < 1e-4);
        assert!(
            (t.per_motor_threshold() - 0.2133).abs() < 1e-4,
            "{}",
            t.per_motor_threshold()
        );
    }

    #[test]
    fn mixer_and_inverse_round_trip() {
        let a = Airframe::parrot_mambo();
        let w2 = [
            1800.0f64.powi(2),
            1810.0f64.powi(2),
            1805.0f64.powi(2),
            1795.0f64.powi(2),
        ];
        let u = a.forces_from_speeds_squared(w2);
        let back = a.speeds_squared_from_forces(u);
        for i in 0..4 {
            assert!((back[i] - w2[i]).abs() / w2[i] < 1e-9);
        }
        let hover = a.speeds_from_forces([a.mass * GRAVITY, 0.0, 0.0, 0.0]);
        assert!(hover.iter().all(|w| (w - a.hover_speed()).abs() < 1e-6));
        assert!(a.hover_accelerations([a.mass * GRAVITY, 0.0, 0.0, 0.0])[0].abs() < 1e-12);
    }
}
