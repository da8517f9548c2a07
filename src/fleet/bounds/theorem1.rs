//! Theorem 1: the AFxDO's estimate converges in fixed time (eq. 17–24).
//!
//! V0 = ½ eᵀe + γ̃²/(2λ0), with e the observer's error and γ̃ = γ − γ̂.
//! From (17) `ė = f − f̂` and (16), with `eᵀf ≤ γ‖e‖` (Assumption A2),
//! `V̇0 ≤ −Σ_ρ (k10,ρ |e_ρ|^(2α0) + k20,ρ |e_ρ|^(2β0)) + (λ1/λ0) γ̃ γ̂ + (λ2/λ0) γ̃ γ̂^(2β0−1)` (19).
//! Then `γ̃γ̂ ≤ −½γ̃² + ½γ²`, Lemma 3 gives `γ̃ γ̂^(2β0−1) ≤ (2β0−1)/(2β0) (γ^(2β0) − γ̃^(2β0))`
//! (20), Lemma 4 gives `−γ̃²/(2λ0) ≤ −(γ̃²/(2λ0))^α0 + (1−α0) α0^(α0/(1−α0))` (21), and Lemma 6
//! gives `Σ|e_ρ|^(2α0) ≥ (eᵀe)^α0 = 2^α0 (½eᵀe)^α0` and
//! `Σ|e_ρ|^(2β0) ≥ 6^(1−β0) (eᵀe)^β0 = 2·3^(1−β0) (½eᵀe)^β0`; summing the two halves of V0 with
//! Lemma 6 once more (`x^p + y^p ≥ (x+y)^p`, `x^q + y^q ≥ 2^(1−q) (x+y)^q`) gives (22),
//! `V̇0 ≤ −A0 V0^α0 − B0 V0^β0 + Ω0`, so `p = α0`, `q = β0`, and Lemma 2 gives T_max (24).
//!
//! The one constant the paper leaves open here is γ of Assumption A2, searched on the
//! scenario's disturbance ([`ObserverBound::gamma`]).

use serde::{Deserialize, Serialize};

use super::lemma2::{lemma2_residual, lemma2_settling_time};
use super::{GainMinima, Noted};
use crate::scenario::Scenario;

/// Grid step on which sup‖f(t)‖ and sup‖ḟ(t)‖ are searched, s.
pub const DISTURBANCE_GRID_S: f64 = 1e-3;

/// The disturbance is searched over this window, s, whatever the run's duration: f₁ of docs/model.md §2 has the
/// frequencies 0.1, 0.2 and 0.3 rad/s, so it is periodic with 2π/0.1 ≈ 62.8 s and any window
/// longer than that holds its global supremum.
pub const DISTURBANCE_WINDOW_S: f64 = 200.0;

/// The constants of Theorem 1 for one scenario; unit(V0) = (kg·m/s)² (SI magnitudes: V0 adds
/// kg·m/s and N·s terms).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[doc(alias = "theorem1")]
pub struct ObserverBound {
    /// p of Lemma 2: p = α0 (eq. 22), dimensionless.
    pub p: f64,
    /// q of Lemma 2: q = β0 (eq. 22), dimensionless.
    pub q: f64,
    /// γ, the bound ‖f(t)‖ ≤ γ of Assumption A2 used in Ω0, N (mixed with N·m): estimated on
    /// the scenario's disturbance, the note says how.
    pub gamma: Noted<f64>,
    /// sup ‖ḟ(t)‖, N/s: the proof of Theorem 1 does not use it (the AFxDO needs no derivative
    /// bound); reported because the step "e → 0 in fixed time, so ė → 0" implicitly needs it,
    /// and it makes the estimate of γ rigorous.
    pub disturbance_rate_bound: f64,
    /// A0 = min{2^α0 σmin(K10), λ1} (eq. 23), coefficient of V0^α0 in (22),
    /// s⁻¹·unit(V0)^(1−α0).
    pub a0: f64,
    /// B0 = 2^(1−β0) min{2 σmin(K20) 3^(1−β0), (2λ0)^(β0−1) λ2 (2β0−1)/β0} (eq. 23),
    /// coefficient of V0^β0 in (22), s⁻¹·unit(V0)^(1−β0).
    pub b0: f64,
    /// Ω0 = λ1 γ²/(2λ0) + λ2 (2β0−1) γ^(2β0)/(2β0 λ0) + λ1 (1−α0) α0^(α0/(1−α0)) (eq. 23),
    /// unit(V0)/s.
    pub omega0: f64,
    /// T_max of Theorem 1 with ω0 = 1 (eq. 24): 1/(A0(1−α0)) + 1/(B0(β0−1)), s; None when A0
    /// or B0 is not positive (λ1 = 0 or λ2 = 0): the proof then gives no bound.
    pub t_max_s: Option<f64>,
    /// T_max of Theorem 1 with the chosen ω (eq. 24): 1/(ω A0(1−α0)) + 1/(ω B0(β0−1)), s.
    pub t_max_omega_s: Option<f64>,
    /// Residual set of Lemma 2 for the chosen ω < 1:
    /// V0 ≤ min{(Ω0/(A0(1−ω)))^(1/α0), (Ω0/(B0(1−ω)))^(1/β0)}, unit(V0); None for ω = 1.
    pub residual_v0: Option<f64>,
    /// ‖e‖ ≤ √(2 V0) on that set, kg·m/s.
    pub residual_error: Option<f64>,
    /// |γ̃| ≤ √(2 λ0 V0) on that set, N. The paper's argument after (24) (`f̃ = γ̃ e/‖e‖` while
    /// γ̃ ≠ 0) makes this the a-priori δ of Theorem 2.
    pub delta_a_priori: Option<f64>,
    /// Where the paper's proof of Theorem 1 is unclear, and how it was read.
    pub notes: Vec<String>,
}

impl ObserverBound {
    /// Every number of the bound, None left out.
    pub(super) fn numbers(&self) -> impl Iterator<Item = f64> {
        let plain = [self.p, self.q, self.gamma.value, self.disturbance_rate_bound, self.a0, self.b0, self.omega0];
        let optional = [self.t_max_s, self.t_max_omega_s, self.residual_v0, self.residual_error, self.delta_a_priori];
        plain.into_iter().chain(optional.into_iter().flatten())
    }
}

/// Theorem 1 for `scenario`'s observer gains, with Lemma 2's ω ∈ (0, 1].
#[doc(alias = "eq22")]
#[doc(alias = "eq23")]
#[doc(alias = "eq24")]
pub fn observer_bound(scenario: &Scenario, gains: &GainMinima, omega: f64) -> ObserverBound {
    let obs = &scenario.file.observer;
    let (a0_, b0_) = (obs.alpha0, obs.beta0);
    let (l0, l1, l2) = (obs.lambda0, obs.lambda1, obs.lambda2);
    let (k10, k20) = (gains.k10, gains.k20);
    let (gamma, f_rate) = disturbance_bounds(scenario);
    let a0 = (2f64.powf(a0_) * k10).min(l1);
    let b0 = 2f64.powf(1.0 - b0_)
        * (2.0 * k20 * 3f64.powf(1.0 - b0_)).min((2.0 * l0).powf(b0_ - 1.0) * l2 * (2.0 * b0_ - 1.0) / b0_);
    let omega0 = l1 * gamma * gamma / (2.0 * l0)
        + l2 * (2.0 * b0_ - 1.0) * gamma.powf(2.0 * b0_) / (2.0 * b0_ * l0)
        + l1 * (1.0 - a0_) * a0_.powf(a0_ / (1.0 - a0_));
    let residual_v0 = lemma2_residual(a0, b0, a0_, b0_, omega0, omega);
    let gamma = Noted {
        value: gamma,
        note: format!(
            "γ (Assumption A2, ‖f‖ ≤ γ) = {gamma:.6}: the maximum of ‖f(t)‖ of the scenario's disturbance \
             on a {DISTURBANCE_GRID_S} s grid over [0, {:.0}] s, plus sup‖ḟ‖·h/2 so that it bounds every t; \
             f is 62.8 s periodic, so this is the global supremum. sup‖ḟ‖ = {f_rate:.6} N/s is the grid's \
             largest finite difference (it does not enter A0, B0, Ω0).",
            DISTURBANCE_WINDOW_S
        ),
    };
    let notes = vec![
        "Theorem 1, eq. 20 (Lemma 3) needs γ ≥ γ̃ ≥ 0, i.e. 0 ≤ γ̂ ≤ γ; when γ̂ overshoots γ the step does \
         not apply as written (and γ̃^(2β0) must be read |γ̃|^(2β0)). The paper does not discuss it."
            .to_string(),
        "Theorem 1: A0 = min{2^α0 σmin(K10), λ1} and B0 = 2^(1−β0) min{2σmin(K20)3^(1−β0), …} are read \
         from the extracted text with the lost exponents restored by re-deriving (22): Σ|e_ρ|^(2α0) ≥ \
         2^α0(½eᵀe)^α0 and Σ|e_ρ|^(2β0) ≥ 6^(1−β0)2^β0(½eᵀe)^β0 = 2·3^(1−β0)(½eᵀe)^β0. A0 is set by the \
         leakage λ1, not by K10: the observer's bound is slow because of the γ̂ leakage."
            .to_string(),
    ];
    ObserverBound {
        p: a0_,
        q: b0_,
        gamma,
        disturbance_rate_bound: f_rate,
        a0,
        b0,
        omega0,
        t_max_s: lemma2_settling_time(a0, b0, a0_, b0_, 1.0),
        t_max_omega_s: lemma2_settling_time(a0, b0, a0_, b0_, omega),
        residual_v0,
        residual_error: residual_v0.map(|v| (2.0 * v).sqrt()),
        delta_a_priori: residual_v0.map(|v| (2.0 * l0 * v).sqrt()),
        notes,
    }
}

/// sup‖f(t)‖ (with the grid's Lipschitz margin), N, and sup‖ḟ(t)‖, N/s, of the scenario's
/// disturbance.
fn disturbance_bounds(scenario: &Scenario) -> (f64, f64) {
    let d = scenario.disturbance();
    let h = DISTURBANCE_GRID_S;
    // A window longer than f's period finds nothing new: past DISTURBANCE_WINDOW_S the search
    // would only cost time (a duration of 1e12 s is a loop of 1e15 points).
    let window = DISTURBANCE_WINDOW_S;
    let n = (window / h).ceil() as u64;
    let mut f_max: f64 = 0.0;
    let mut rate_max: f64 = 0.0;
    let mut prev = d.at(0.0);
    for k in 0..=n {
        let f = d.at(k as f64 * h);
        f_max = f_max.max(f.norm());
        if k > 0 {
            rate_max = rate_max.max((f - prev).norm() / h);
        }
        prev = f;
    }
    // Every t lies within h/2 of a grid point, and ‖f(t)‖ ≤ ‖f(t_k)‖ + sup‖ḟ‖·|t − t_k|.
    (f_max + rate_max * h / 2.0, rate_max)
}
