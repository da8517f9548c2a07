//! The environmental disturbance f(t) of the paper's §4.1, in the body frame.
//!
//! Only the physics side evaluates it; the followers estimate it with their observers.

use crate::math::Vector6;

/// f(t) = scale · f₁(t), with f₁ the paper's sum of sines (docs/model.md §2; the lost signs taken
/// as plus). Scenario 1 uses scale 1, scenario 2 scale 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// Multiplies every component, dimensionless.
    pub scale: f64,
}

impl Disturbance {
    /// f(t) = [f_u f_v f_w f_p f_q f_r] at time `t` (s): N for the forces, N·m for the moments.
    ///
    /// ```
    /// use muv::disturbance::Disturbance;
    /// let f = Disturbance { scale: 1.0 }.at(0.0);
    /// assert_eq!(f[0], 6.0); // 4 + 3 sin 0 + 2 cos 0
    /// ```
    pub fn at(&self, t: f64) -> Vector6 {
        let s = |w: f64| (w * t).sin();
        let c = |w: f64| (w * t).cos();
        let f = Vector6::new(
            4.0 + 3.0 * s(0.3) + 2.0 * c(0.2),
            3.0 + 2.0 * s(0.2) + 1.5 * s(0.1),
            2.0 + 3.0 * s(0.1) + 2.0 * c(0.2),
            1.0 + s(0.2) + c(0.1),
            2.0 + 2.0 * s(0.1) + 3.0 * c(0.3),
            3.0 + 2.0 * c(0.2) + 2.0 * c(0.1),
        );
        f * self.scale
    }
}
