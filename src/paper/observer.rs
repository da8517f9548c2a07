//! Disturbance observers: the paper's adaptive fixed-time observer AFxDO (eq. 13–16) and the
//! nonlinear disturbance observer of the NDO-DSC baseline (docs/model.md §8).
//!
//! Both estimate f(t) of eq. (1) from ν and the force the follower believes its thrusters
//! produce; neither reads f. Each has an `estimate` (docs/model.md §5 step 2) and an `advance`
//! (step 6, forward Euler with the values of the same sample).

use serde::{Deserialize, Serialize};

use crate::math::{Gain, Vector6, sig_pair6};
use crate::model::Vehicle;

/// Below this ‖e‖ the unit vector e/‖e‖ of the sliding term is taken as 0.
pub const UNIT_VECTOR_EPS: f64 = 1e-9;

/// Gains of the AFxDO, the `[observer]` table of a scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AfxdoParams {
    /// α0 ∈ (0.5, 1): exponent 2α0 − 1 of the finite-time term, dimensionless.
    pub alpha0: f64,
    /// β0 > 1: exponent 2β0 − 1 of the fast far-field term, dimensionless.
    pub beta0: f64,
    /// K10 (diagonal), gain of sig^(2α0−1)(e), N/(kg·m/s)^(2α0−1).
    pub k10: Gain,
    /// K20 (diagonal), gain of sig^(2β0−1)(e), N/(kg·m/s)^(2β0−1).
    pub k20: Gain,
    /// λ0: adaptation rate of γ̂ from ‖e‖, 1/(kg·m/s²)… (γ̂̇ = λ0‖e‖ − …), 1/s².
    pub lambda0: f64,
    /// λ1: linear leakage of γ̂, 1/s.
    pub lambda1: f64,
    /// λ2: fixed-time leakage of γ̂ (on γ̂^(2β0−1)), N^(2−2β0)/s.
    pub lambda2: f64,
    /// ε ≥ 0, boundary layer of the sliding term γ̂ e/(‖e‖ + ε), kg·m/s. 0 is the paper's
    /// discontinuous law (docs/model.md §3).
    pub boundary_layer: f64,
}

/// What an observer tells the controller at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The disturbance estimate f̂, body frame, N and N·m.
    pub f_hat: Vector6,
    /// The observer's error e = Mν − ξ (AFxDO) or 0 (NDO), kg·m/s.
    pub e: Vector6,
}

/// State of the AFxDO of one follower: ξ and the adaptive gain γ̂.
#[derive(Debug, Clone, PartialEq)]
pub struct Afxdo {
    /// ξ, the observer's momentum estimate, kg·m/s (and kg·m²/s).
    pub xi: Vector6,
    /// γ̂ ≥ 0, the adaptive bound of the sliding term, N.
    pub gamma_hat: f64,
}

impl Afxdo {
    /// Starts with e(0) = 0: ξ(0) = M ν(0), γ̂(0) = 0 (docs/model.md §3).
    pub fn new(vehicle: &Vehicle, nu0: &Vector6) -> Self {
        Afxdo { xi: vehicle.mass_matrix * nu0, gamma_hat: 0.0 }
    }

    /// f̂ = K10 sig^(2α0−1)(e) + K20 sig^(2β0−1)(e) + γ̂ e/(‖e‖ + ε), e = Mν − ξ (eq. 15).
    #[doc(alias = "eq13", alias = "eq15")]
    pub fn estimate(&self, p: &AfxdoParams, vehicle: &Vehicle, nu: &Vector6) -> Estimate {
        let e = vehicle.mass_matrix * nu - self.xi;
        let norm = e.norm();
        let unit = if norm < UNIT_VECTOR_EPS { Vector6::zeros() } else { e / (norm + p.boundary_layer) };
        let (sa, sb) = sig_pair6(&e, 2.0 * p.alpha0 - 1.0, 2.0 * p.beta0 - 1.0);
        let f_hat = p.k10.apply(&sa) + p.k20.apply(&sb) + unit * self.gamma_hat;
        Estimate { f_hat, e }
    }

    /// ξ̇ = −C(ν)ν − D(ν)ν − g(η) + τ_applied + f̂ and γ̂̇ = λ0‖e‖ − λ1γ̂ − λ2γ̂^(2β0−1),
    /// one Euler step of `dt` (s), γ̂ kept ≥ 0.
    #[doc(alias = "eq14", alias = "eq16")]
    pub fn advance(&mut self, p: &AfxdoParams, n: &Vector6, tau_applied: &Vector6, estimate: &Estimate, dt: f64) {
        self.xi += (tau_applied + estimate.f_hat - n) * dt;
        let g = self.gamma_hat;
        let rate = p.lambda0 * estimate.e.norm() - p.lambda1 * g - p.lambda2 * g.powf(2.0 * p.beta0 - 1.0);
        self.gamma_hat = (g + dt * rate).max(0.0);
    }
}

/// State of the NDO of the baseline (Chen's form): f̂ = z + K0 M ν.
#[derive(Debug, Clone, PartialEq)]
pub struct Ndo {
    /// z, the observer's internal state, N.
    pub z: Vector6,
}

impl Ndo {
    /// z(0) = −K0 M ν(0), so that f̂(0) = 0.
    pub fn new(k0: &Gain, vehicle: &Vehicle, nu0: &Vector6) -> Self {
        Ndo { z: -k0.apply(&(vehicle.mass_matrix * nu0)) }
    }

    /// f̂ = z + K0 M ν.
    pub fn estimate(&self, k0: &Gain, vehicle: &Vehicle, nu: &Vector6) -> Estimate {
        Estimate { f_hat: self.z + k0.apply(&(vehicle.mass_matrix * nu)), e: Vector6::zeros() }
    }

    /// ż = −K0 z − K0 (τ_applied − C(ν)ν − D(ν)ν − g(η) + K0 M ν), one Euler step of `dt`.
    pub fn advance(&mut self, k0: &Gain, vehicle: &Vehicle, nu: &Vector6, n: &Vector6, tau_applied: &Vector6, dt: f64) {
        let inner = tau_applied - n + k0.apply(&(vehicle.mass_matrix * nu));
        let z_dot = -k0.apply(&self.z) - k0.apply(&inner);
        self.z += z_dot * dt;
    }
}
