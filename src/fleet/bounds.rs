//! The fixed-time settling bounds of the paper's proofs, computed from a scenario's gains:
//! A0, B0, Ω0 of Theorem 1 (the AFxDO, eq. 17–24), A1, B1, Ω1 of Theorem 2 (the controller,
//! eq. 33–41), the settling time T_max of Lemma 2 and the minimal inter-event time μ2/ε of
//! the Zeno argument (eq. 42–43).
//!
//! # Lemma 2
//!
//! If a Lyapunov function satisfies `V̇ ≤ −A V^p − B V^q + Ω` with `A, B, Ω > 0`,
//! `0 < p < 1 < q`, then for any `ω ∈ (0, 1]` the state reaches the residual set
//! `V ≤ min{ (Ω/(A(1−ω)))^(1/p), (Ω/(B(1−ω)))^(1/q) }` within
//! `T_max = 1/(ω A (1−p)) + 1/(ω B (q−1))` ([`lemma2_settling_time`],
//! [`lemma2_residual`]). With ω = 1 the time is the shortest but the residual set is the whole
//! space (the bound on V is infinite); a smaller ω trades a longer time for a finite set.
//!
//! # Theorem 1 (observer), V0 = ½ eᵀe + γ̃²/(2λ0), γ̃ = γ − γ̂
//!
//! From (17) `ė = f − f̂` and (16), with `eᵀf ≤ γ‖e‖` (Assumption A2),
//! `V̇0 ≤ −Σ_ρ (k10,ρ |e_ρ|^(2α0) + k20,ρ |e_ρ|^(2β0)) + (λ1/λ0) γ̃ γ̂ + (λ2/λ0) γ̃ γ̂^(2β0−1)` (19).
//! Then `γ̃γ̂ ≤ −½γ̃² + ½γ²`, Lemma 3 gives `γ̃ γ̂^(2β0−1) ≤ (2β0−1)/(2β0) (γ^(2β0) − γ̃^(2β0))`
//! (20), Lemma 4 gives `−γ̃²/(2λ0) ≤ −(γ̃²/(2λ0))^α0 + (1−α0) α0^(α0/(1−α0))` (21), and Lemma 6
//! gives `Σ|e_ρ|^(2α0) ≥ (eᵀe)^α0 = 2^α0 (½eᵀe)^α0` and
//! `Σ|e_ρ|^(2β0) ≥ 6^(1−β0) (eᵀe)^β0 = 2·3^(1−β0) (½eᵀe)^β0`; summing the two halves of V0 with
//! Lemma 6 once more (`x^p + y^p ≥ (x+y)^p`, `x^q + y^q ≥ 2^(1−q) (x+y)^q`) gives (22),
//! `V̇0 ≤ −A0 V0^α0 − B0 V0^β0 + Ω0`, so `p = α0`, `q = β0`.
//!
//! # Theorem 2 (controller), V1 = ½ η̃ᵀη̃ + ½ χ̃ᵀχ̃ + ½ ν̃ᵀ M ν̃, χ̃ = χ_d − χ_c
//!
//! (35) uses (27) and Young's inequality `h η̃ᵀJ(χ̃ + ν̃) ≤ h J̄ (η̃ᵀη̃ + ½χ̃ᵀχ̃ + ½ν̃ᵀν̃)`
//! with `‖J‖ ≤ J̄` (Assumption A1); (37) uses the filter (28) and `‖χ̇_c‖ < ς`:
//! `χ̃ᵀχ̃̇ ≤ −(1/κ) Σ(|χ̃_ρ|^(2α1) + |χ̃_ρ|^(2β1)) + ½χ̃ᵀχ̃ + ½ς²`; (38) uses the control law
//! (31), `‖f̃‖ ≤ δ` (after the observer's t0), the trigger `‖τ̃‖ < μ1‖ν̃‖ + μ2` and
//! `μ1‖ν̃‖² − ½‖ν̃‖⁴ ≤ μ1²/2`; (39) is Lemma 5 summed over the six components,
//! `μ2(‖ν̃‖ − ν̃ᵀtanh(ν̃/ϱ)) ≤ 6·0.2785·μ2ϱ = 1.671 μ2 ϱ`. The quadratic terms that are left,
//! `hJ̄ η̃ᵀη̃ + ½(1+hJ̄) χ̃ᵀχ̃ + ½(1+hJ̄) ν̃ᵀν̃`, are absorbed into both power terms (40): this
//! step is not written in the paper; it holds because `x² ≤ |x|^(2α1) + |x|^(2β1)` for every x
//! (the first dominates for |x| ≤ 1, the second for |x| ≥ 1). Lemma 6 and
//! `ν̃ᵀν̃ ≥ ν̃ᵀMν̃/σmax(M)` then give (40)–(41) with `p = α1`, `q = β1`.
//!
//! # Zeno exclusion (42)–(43)
//!
//! Between events `d‖τ̃‖/dt ≤ ‖dτ̄/dt‖ < ε`, and an event needs `‖τ̃‖ ≥ μ1‖ν̃‖ + μ2 ≥ μ2`, so
//! consecutive events are at least `t* = μ2/ε` apart. The paper does not give ε ("all signals
//! are bounded"); [`tau_bar_rate_bound`] measures it on a run.
//!
//! # What had to be estimated
//!
//! γ (Assumption A2), J̄ (Assumption A1), ς (a bound of ‖χ̇_c‖), δ (a bound of ‖f̃‖ after t0) and
//! ε (a bound of ‖dτ̄/dt‖) are not given by the paper; [`FixedTimeBounds::notes`] says, for
//! every run of [`fixed_time_bounds_with`], how each was obtained and which of the paper's steps
//! are unclear because its text lost its minus signs, norm bars and fraction bars.
//!
//! # What the bounds say on the paper's gains
//!
//! A0 = λ1 = 0.1 (the γ̂ leakage, not K10, limits the observer), so T_max of Theorem 1 is about
//! 160 s. In Theorem 2 the binding term of Ā1 and B̄1 is `(σmin(K12) − ½(1+hJ̄))/σmax(M)^(α1, β1)`
//! (M's 187.5 kg), which gives about 540 s for a follower with one neighbour. For a follower with
//! two neighbours `σmin(K11) − h_i J̄ = 1.5 − 2J̄ < 0` (J̄ ≥ 1 always): the proof as printed does
//! not close and gives no bound. The measured settling times are a few tens of seconds: the
//! bounds hold where they exist but are conservative by an order of magnitude.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::fleet::scenario::Scenario;
use crate::output::record::RunRecord;
use crate::paper::control::FollowerSample;
use crate::paper::math::{Gain, Vector6};
use crate::paper::model::Vehicle;

/// ι of Lemma 5: `|x| − x tanh(x/ϱ) ≤ ι ϱ`, ι = 0.2785 (the paper's value), dimensionless.
pub const LEMMA5_IOTA: f64 = 0.2785;

/// Grid step on which sup‖f(t)‖ and sup‖ḟ(t)‖ are searched, s.
pub const DISTURBANCE_GRID_S: f64 = 1e-3;

/// The disturbance is searched over this window, s, whatever the run's duration: f₁ of docs/model.md §2 has the
/// frequencies 0.1, 0.2 and 0.3 rad/s, so it is periodic with 2π/0.1 ≈ 62.8 s and any window
/// longer than that holds its global supremum.
pub const DISTURBANCE_WINDOW_S: f64 = 200.0;

/// Points per axis of the (φ, θ) grid on which sup ‖J(η)‖ is searched.
pub const ATTITUDE_GRID: usize = 41;

/// The bounds of Theorem 2 for one follower i: they depend on its in-degree h_i.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ControllerBound {
    /// Vehicle id i.
    pub follower: u32,
    /// h_i = Σ_j a_ij, the in-degree (number of neighbours), dimensionless.
    pub in_degree: f64,
    /// The three candidates of Ā1 (eq. 41): `σmin(K11) − h_i J̄` (1/s),
    /// `1/κ − ½(1 + h_i J̄)` (1/s), `(σmin(K12) − ½(1 + h_i J̄)) / σmax(M)^α1`
    /// (N·s/m per (kg)^α1, SI magnitudes).
    pub a1_bar_terms: [f64; 3],
    /// Ā1 = min of [`Self::a1_bar_terms`] (eq. 41). Not positive means the proof does not
    /// close for this follower.
    pub a1_bar: f64,
    /// A1 = 2^α1 Ā1 (eq. 41), coefficient of V1^α1 in (40), s⁻¹·unit(V1)^(1−α1) (SI magnitudes).
    pub a1: f64,
    /// The three candidates of B̄1 (eq. 41): `σmin(K21) − h_i J̄`, `1/κ − ½(1 + h_i J̄)`,
    /// `(σmin(K22) − ½(1 + h_i J̄)) / σmax(M)^β1`.
    pub b1_bar_terms: [f64; 3],
    /// B̄1 = min of [`Self::b1_bar_terms`] (eq. 41).
    pub b1_bar: f64,
    /// B1 = 18^(1−β1) B̄1 (eq. 41, the paper's constant), coefficient of V1^β1 in (40),
    /// s⁻¹·unit(V1)^(1−β1) (SI magnitudes).
    pub b1: f64,
    /// 2^β1 · 18^(1−β1) B̄1: what the paper's own steps give when `(η̃ᵀη̃)^β1` is rewritten as
    /// `2^β1 (½η̃ᵀη̃)^β1` (the paper keeps the 2^α1 of A1 but drops this 2^β1; its B1 is valid,
    /// only smaller). Not used for T_max.
    pub b1_tight: f64,
    /// Whether Ā1 > 0 and B̄1 > 0, i.e. whether (40) is a Lemma 2 inequality for this follower.
    pub conditions_hold: bool,
    /// T_max of Lemma 2 (eq. 41 with ω1 = 1) = 1/(A1(1−α1)) + 1/(B1(β1−1)), s; None when the
    /// conditions do not hold.
    pub t_max_s: Option<f64>,
    /// The same for the chosen ω: 1/(ω A1(1−α1)) + 1/(ω B1(β1−1)), s.
    pub t_max_omega_s: Option<f64>,
    /// Residual set of Lemma 2 for the chosen ω < 1:
    /// V1 ≤ min{(Ω1/(A1(1−ω)))^(1/α1), (Ω1/(B1(1−ω)))^(1/β1)}, unit(V1) (SI magnitudes); None when
    /// Ω1 is not computable, ω = 1 or the conditions do not hold.
    pub residual_v1: Option<f64>,
    /// ‖η̃_i‖ ≤ √(2 V1) on that residual set, m (mixed with rad).
    pub residual_formation_error: Option<f64>,
}

/// The constants of the fixed-time proofs of An et al. (JMSE 2023) for one scenario.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FixedTimeBounds {
    /// Scenario name.
    pub scenario: String,
    /// The chosen ω ∈ (0, 1] of Lemma 2 (the paper's ω0 and ω1, taken equal), dimensionless.
    pub omega: f64,

    /// p of Lemma 2 for Theorem 1: p = α0 (eq. 22), dimensionless.
    pub observer_p: f64,
    /// q of Lemma 2 for Theorem 1: q = β0 (eq. 22), dimensionless.
    pub observer_q: f64,
    /// γ, the bound ‖f(t)‖ ≤ γ of Assumption A2 used in Ω0, N (mixed with N·m): estimated, see
    /// [`Self::notes`].
    pub gamma: f64,
    /// sup ‖ḟ(t)‖, N/s: the proof of Theorem 1 does not use it (the AFxDO needs no derivative
    /// bound); reported because the step "e → 0 in fixed time, so ė → 0" implicitly needs it,
    /// and it makes the estimate of γ rigorous.
    pub disturbance_rate_bound: f64,
    /// A0 = min{2^α0 σmin(K10), λ1} (eq. 23), coefficient of V0^α0 in (22),
    /// s⁻¹·unit(V0)^(1−α0), unit(V0) = (kg·m/s)² (SI magnitudes).
    pub a0: f64,
    /// B0 = 2^(1−β0) min{2 σmin(K20) 3^(1−β0), (2λ0)^(β0−1) λ2 (2β0−1)/β0} (eq. 23),
    /// coefficient of V0^β0 in (22), s⁻¹·unit(V0)^(1−β0).
    pub b0: f64,
    /// Ω0 = λ1 γ²/(2λ0) + λ2 (2β0−1) γ^(2β0)/(2β0 λ0) + λ1 (1−α0) α0^(α0/(1−α0)) (eq. 23),
    /// unit(V0)/s.
    pub omega0: f64,
    /// T_max of Theorem 1 with ω0 = 1 (eq. 24): 1/(A0(1−α0)) + 1/(B0(β0−1)), s; None when A0
    /// or B0 is not positive (λ1 = 0 or λ2 = 0): the proof then gives no bound.
    pub t_max_observer_s: Option<f64>,
    /// T_max of Theorem 1 with the chosen ω (eq. 24): 1/(ω A0(1−α0)) + 1/(ω B0(β0−1)), s.
    pub t_max_observer_omega_s: Option<f64>,
    /// Residual set of Theorem 1 for the chosen ω < 1:
    /// V0 ≤ min{(Ω0/(A0(1−ω)))^(1/α0), (Ω0/(B0(1−ω)))^(1/β0)}, unit(V0); None for ω = 1.
    pub residual_v0: Option<f64>,
    /// ‖e‖ ≤ √(2 V0) on that set, kg·m/s.
    pub residual_observer_error: Option<f64>,
    /// |γ̃| ≤ √(2 λ0 V0) on that set, N. The paper's argument after (24) (`f̃ = γ̃ e/‖e‖` while
    /// γ̃ ≠ 0) makes this the a-priori δ of Theorem 2.
    pub delta_a_priori: Option<f64>,

    /// p of Lemma 2 for Theorem 2: p = α1 (eq. 40), dimensionless.
    pub controller_p: f64,
    /// q of Lemma 2 for Theorem 2: q = β1 (eq. 40), dimensionless.
    pub controller_q: f64,
    /// J̄, the bound ‖J(η)‖ ≤ J̄ of Assumption A1 (spectral norm), dimensionless: estimated,
    /// see [`Self::notes`].
    pub j_bar: f64,
    /// σmin of the gains as the proofs use them (smallest diagonal entry of a diagonal gain):
    /// [K10, K20, K11, K21, K12, K22], in their units.
    pub gain_minima: [f64; 6],
    /// σmax(M), the largest eigenvalue of the inertia matrix, kg (mixed with kg·m²).
    pub mass_max_eigenvalue: f64,
    /// Per follower: A1, B1 and T_max depend on h_i.
    pub followers: Vec<ControllerBound>,
    /// A1 of the fleet: min_i A1_i (eq. 41), s⁻¹·unit(V1)^(1−α1). Not positive when the proof does
    /// not close for some follower.
    pub a1: f64,
    /// B1 of the fleet: min_i B1_i (eq. 41), s⁻¹·unit(V1)^(1−β1).
    pub b1: f64,
    /// ς, the bound ‖χ̇_c‖ < ς of (36), m/s² (mixed with rad/s²); None when not given.
    pub varsigma: Option<f64>,
    /// δ, the bound ‖f̃‖ ≤ δ for t > t0 used in Ω1, N: the measured one when given, else
    /// [`Self::delta_a_priori`]; None when neither exists.
    pub delta: Option<f64>,
    /// The part of Ω1 that the gains fix: 1.671 μ2 ϱ + μ1²/2 (eq. 41), unit(V1)/s.
    pub omega1_known_part: f64,
    /// Ω1 = 1.671 μ2 ϱ + δ²/2 + μ1²/2 + ς²/2 (eq. 41), unit(V1)/s; None without ς or δ.
    pub omega1: Option<f64>,
    /// T_max of Theorem 2 with ω1 = 1 (eq. 41), the largest over the followers, s; None when the
    /// conditions fail for some follower ([`Self::followers_without_bound`]).
    pub t_max_controller_s: Option<f64>,
    /// The same for the chosen ω, s.
    pub t_max_controller_omega_s: Option<f64>,
    /// Followers for which Ā1 ≤ 0 or B̄1 ≤ 0: Theorem 2 gives them no bound.
    pub followers_without_bound: Vec<u32>,
    /// t_max_observer_s + t_max_controller_s: Theorem 2 starts at the observer's t0, so this is
    /// the bound counted from t = 0 (ω = 1), s.
    pub t_max_total_s: Option<f64>,
    /// The same for the chosen ω, s.
    pub t_max_total_omega_s: Option<f64>,

    /// ε, the bound ‖dτ̄/dt‖ < ε of (42), N/s; None when not given.
    pub epsilon: Option<f64>,
    /// The minimal inter-event time t* = μ2/ε of (43), s; None without ε.
    pub min_inter_event_bound_s: Option<f64>,
    /// The sample period dt, s: the sampled trigger cannot fire twice within one sample, so a
    /// t* below dt says nothing new.
    pub sample_period_s: f64,

    /// How every constant that the paper leaves open was obtained, and where the paper's proof
    /// is unclear.
    pub notes: Vec<String>,
}

impl FixedTimeBounds {
    /// Whether every number is finite: gains at the edge of f64 (a K of 1e308, a λ0 of 0) can
    /// make a constant of the proofs ∞ or NaN, which JSON cannot hold.
    pub fn is_finite(&self) -> bool {
        let plain = [
            self.omega,
            self.observer_p,
            self.observer_q,
            self.gamma,
            self.disturbance_rate_bound,
            self.a0,
            self.b0,
            self.omega0,
            self.controller_p,
            self.controller_q,
            self.j_bar,
            self.mass_max_eigenvalue,
            self.a1,
            self.b1,
            self.omega1_known_part,
            self.sample_period_s,
        ];
        let optional = [
            self.t_max_observer_s,
            self.t_max_observer_omega_s,
            self.residual_v0,
            self.residual_observer_error,
            self.delta_a_priori,
            self.varsigma,
            self.delta,
            self.omega1,
            self.t_max_controller_s,
            self.t_max_controller_omega_s,
            self.t_max_total_s,
            self.t_max_total_omega_s,
            self.epsilon,
            self.min_inter_event_bound_s,
        ];
        let followers = self.followers.iter().all(|c| {
            let mut v = vec![c.in_degree, c.a1_bar, c.a1, c.b1_bar, c.b1, c.b1_tight];
            v.extend(c.a1_bar_terms.iter().chain(&c.b1_bar_terms));
            v.extend([c.t_max_s, c.t_max_omega_s, c.residual_v1, c.residual_formation_error].into_iter().flatten());
            v.iter().all(|x| x.is_finite())
        });
        plain.iter().chain(&self.gain_minima).chain(optional.iter().flatten()).all(|x| x.is_finite()) && followers
    }
}

/// The proof constants that a caller can supply (typically measured on a run with
/// [`proof_constants_from_record`]); what is None is estimated a priori or left out.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ProofConstants {
    /// J̄ ≥ ‖J(η)‖ (Assumption A1), dimensionless.
    pub j_bar: Option<f64>,
    /// ς > ‖χ̇_c‖ (36), m/s².
    pub varsigma: Option<f64>,
    /// δ ≥ ‖f̃‖ for t > t0, N.
    pub delta: Option<f64>,
    /// ε > ‖dτ̄/dt‖ (42), N/s.
    pub epsilon: Option<f64>,
    /// Where the given values come from, for the notes (e.g. "run record, t ≥ 20 s").
    pub origin: String,
}

/// T_max of Lemma 2: `1/(ω a (1−p)) + 1/(ω b (q−1))`, s; None unless `a, b > 0`,
/// `0 < p < 1 < q` and `0 < ω ≤ 1`.
///
/// ```
/// use muv::fleet::bounds::lemma2_settling_time;
/// // 1/(1·0.1·0.1) + 1/(1·0.2·0.1) = 100 + 50
/// let t = lemma2_settling_time(0.1, 0.2, 0.9, 1.1, 1.0).unwrap();
/// assert!((t - 150.0).abs() < 1e-9);
/// ```
pub fn lemma2_settling_time(a: f64, b: f64, p: f64, q: f64, omega: f64) -> Option<f64> {
    let ok = a > 0.0 && b > 0.0 && p > 0.0 && p < 1.0 && q > 1.0 && omega > 0.0 && omega <= 1.0;
    ok.then(|| 1.0 / (omega * a * (1.0 - p)) + 1.0 / (omega * b * (q - 1.0)))
}

/// The residual set of Lemma 2, `V ≤ min{(Ω/(a(1−ω)))^(1/p), (Ω/(b(1−ω)))^(1/q)}`; None unless
/// `a, b > 0`, `Ω ≥ 0` and `0 < ω < 1` (for ω = 1 the set is unbounded).
pub fn lemma2_residual(a: f64, b: f64, p: f64, q: f64, big_omega: f64, omega: f64) -> Option<f64> {
    let ok = a > 0.0 && b > 0.0 && big_omega >= 0.0 && omega > 0.0 && omega < 1.0;
    ok.then(|| (big_omega / (a * (1.0 - omega))).powf(1.0 / p).min((big_omega / (b * (1.0 - omega))).powf(1.0 / q)))
}

/// ‖J(η)‖, the spectral norm of `J = blockdiag(R, T)` at roll φ and pitch θ (yaw does not
/// change it: R is orthogonal, T does not depend on ψ), dimensionless; ∞ at the pitch
/// singularity. Always ≥ 1 (the R block).
pub fn jacobian_norm(phi: f64, theta: f64) -> f64 {
    let eta = Vector6::new(0.0, 0.0, 0.0, phi, theta, 0.0);
    // J = blockdiag(R, T) with R orthonormal: ‖J‖ = max(1, ‖T‖), and ‖T‖² is the largest
    // eigenvalue of the 3×3 TᵀT (a run asks this for every state sample: no 6×6 SVD).
    match crate::paper::model::euler_rate_transform(&eta) {
        Ok(t) => (t.transpose() * t).symmetric_eigenvalues().max().sqrt().max(1.0),
        Err(_) => f64::INFINITY,
    }
}

/// sup ‖J(η)‖ over the attitudes |φ| ≤ φ̄, |θ| ≤ θ̄, searched on an [`ATTITUDE_GRID`]² grid
/// that contains the corners.
pub fn jacobian_norm_bound(phi_max: f64, theta_max: f64) -> f64 {
    let n = ATTITUDE_GRID;
    let at = |m: f64, i: usize| -m + 2.0 * m * i as f64 / (n - 1) as f64;
    (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| jacobian_norm(at(phi_max.abs(), i), at(theta_max.abs(), j)))
        .fold(1.0, f64::max)
}

/// The largest of ‖x(k+1) − x(k)‖/dt over consecutive samples (step k+1 after step k) with
/// t_k ≥ `from_s`; 0 with fewer than two.
fn max_rate(samples: &[FollowerSample], dt: f64, from_s: f64, x: impl Fn(&FollowerSample) -> [f64; 6]) -> f64 {
    assert!(dt > 0.0, "the sample period must be > 0, got {dt}");
    samples
        .windows(2)
        .filter(|w| w[1].step == w[0].step + 1 && w[0].step as f64 * dt >= from_s)
        .map(|w| (Vector6::from(x(&w[1])) - Vector6::from(x(&w[0]))).norm() / dt)
        .fold(0.0, f64::max)
}

/// ε of (42) measured on a follower's record: max over consecutive samples of
/// ‖τ̄(k+1) − τ̄(k)‖/dt, N/s (samples that are not consecutive, as across a restart, are
/// skipped). It bounds the sampled rate only: between samples τ̄ is not defined.
///
/// # Panics
/// If `dt ≤ 0`.
pub fn tau_bar_rate_bound(samples: &[FollowerSample], dt: f64) -> f64 {
    max_rate(samples, dt, f64::NEG_INFINITY, |s| s.tau_bar)
}

/// ς of (36) measured on a follower's record: max over consecutive samples with t ≥ `from_s`
/// of ‖χ_c(k+1) − χ_c(k)‖/dt, m/s². Where the leader's η̇_0 jumps (the Dubins path's segment
/// ends) χ_c jumps and this is jump/dt: in continuous time ς does not exist there.
///
/// # Panics
/// If `dt ≤ 0`.
pub fn chi_c_rate_bound(samples: &[FollowerSample], dt: f64, from_s: f64) -> f64 {
    max_rate(samples, dt, from_s, |s| s.chi_c)
}

/// The proof constants measured on a run: J̄ = max over the followers' recorded attitudes of
/// ‖J(η)‖; ς and δ = max ‖f(t_k) − f̂_k‖ over the samples with t ≥ `from_s` (Theorem 2 holds
/// after the observer's t0; pick `from_s` as that time); ε over the whole run. Every one is the
/// largest over the followers (the fleet's constant).
pub fn proof_constants_from_record(scenario: &Scenario, record: &RunRecord, from_s: f64) -> ProofConstants {
    let dt = scenario.dt();
    let mut j_bar: f64 = 1.0;
    let mut truth: BTreeMap<(u64, u32), [f64; 6]> = BTreeMap::new();
    for s in record.states.iter().filter(|s| s.id != 0) {
        j_bar = j_bar.max(jacobian_norm(s.eta[3], s.eta[4]));
        truth.insert((s.step, s.id), s.disturbance);
    }
    let mut varsigma: f64 = 0.0;
    let mut delta: f64 = 0.0;
    let mut epsilon: f64 = 0.0;
    for (id, samples) in &record.followers {
        varsigma = varsigma.max(chi_c_rate_bound(samples, dt, from_s));
        epsilon = epsilon.max(tau_bar_rate_bound(samples, dt));
        for s in samples.iter().filter(|s| s.step as f64 * dt >= from_s) {
            if let Some(f) = truth.get(&(s.step, *id)) {
                delta = delta.max((Vector6::from(*f) - Vector6::from(s.f_hat)).norm());
            }
        }
    }
    // A rate or a norm of huge (finite) recorded numbers can overflow: such a constant is not
    // measured, and the bounds say so instead of carrying ∞.
    let measured = |x: f64| Some(x).filter(|x| x.is_finite());
    ProofConstants {
        j_bar: measured(j_bar),
        varsigma: measured(varsigma),
        delta: measured(delta),
        epsilon: measured(epsilon),
        origin: format!(
            "measured on a run record of {} samples (ς and δ over t ≥ {from_s} s)",
            record.followers.iter().map(|(_, f)| f.len()).max().unwrap_or(0)
        ),
    }
}

/// The bounds of `scenario` for the chosen ω ∈ (0, 1], J̄ estimated a priori, ς and δ not
/// measured (so Ω1 is not computable unless δ and ς come from [`fixed_time_bounds_with`]), and
/// ε = `tau_bar_rate_bound` when given (e.g. from [`tau_bar_rate_bound`] on a run).
///
/// # Panics
/// If ω is not in (0, 1].
pub fn fixed_time_bounds(scenario: &Scenario, omega: f64, tau_bar_rate_bound: Option<f64>) -> FixedTimeBounds {
    let constants =
        ProofConstants { epsilon: tau_bar_rate_bound, origin: "given by the caller".into(), ..Default::default() };
    fixed_time_bounds_with(scenario, omega, &constants)
}

/// sup‖f(t)‖ (with the grid's Lipschitz margin) and sup‖ḟ(t)‖ of the scenario's disturbance.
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

/// Smallest diagonal entry: σmin of a diagonal gain.
fn gain_min(g: &Gain) -> f64 {
    g.0.min()
}

/// The bounds of `scenario` for the chosen ω ∈ (0, 1] with the proof constants that
/// `constants` supplies (J̄, ς, δ, ε); see [`FixedTimeBounds::notes`] for what is estimated.
///
/// # Panics
/// If ω is not in (0, 1].
pub fn fixed_time_bounds_with(scenario: &Scenario, omega: f64, constants: &ProofConstants) -> FixedTimeBounds {
    assert!(omega > 0.0 && omega <= 1.0, "ω of Lemma 2 must lie in (0, 1], got {omega}");
    let obs = &scenario.file.observer;
    let ctl = &scenario.file.controller;
    let vehicle = Vehicle::new(&scenario.vehicle);
    let m_max = vehicle.mass_matrix.symmetric_eigen().eigenvalues.max();
    let mut notes = Vec::new();

    // ---- Theorem 1 ----
    let (a0_, b0_) = (obs.alpha0, obs.beta0);
    let (l0, l1, l2) = (obs.lambda0, obs.lambda1, obs.lambda2);
    let (k10, k20) = (gain_min(&obs.k10), gain_min(&obs.k20));
    let (gamma, f_rate) = disturbance_bounds(scenario);
    let a0 = (2f64.powf(a0_) * k10).min(l1);
    let b0 = 2f64.powf(1.0 - b0_)
        * (2.0 * k20 * 3f64.powf(1.0 - b0_)).min((2.0 * l0).powf(b0_ - 1.0) * l2 * (2.0 * b0_ - 1.0) / b0_);
    let omega0 = l1 * gamma * gamma / (2.0 * l0)
        + l2 * (2.0 * b0_ - 1.0) * gamma.powf(2.0 * b0_) / (2.0 * b0_ * l0)
        + l1 * (1.0 - a0_) * a0_.powf(a0_ / (1.0 - a0_));
    let t_obs = lemma2_settling_time(a0, b0, a0_, b0_, 1.0);
    let t_obs_w = lemma2_settling_time(a0, b0, a0_, b0_, omega);
    let residual_v0 = lemma2_residual(a0, b0, a0_, b0_, omega0, omega);
    let delta_a_priori = residual_v0.map(|v| (2.0 * l0 * v).sqrt());

    notes.push(format!(
        "σmin/λ_min of a gain: the gains are diagonal (Gain), so σmin is the smallest diagonal entry; \
         Σ_ρ k_ρ|x_ρ|^a ≥ σmin(K) Σ_ρ |x_ρ|^a is the step the proofs take. σmax(M) = {m_max} is the \
         largest eigenvalue of Vehicle::new(..).mass_matrix."
    ));
    notes.push(format!(
        "γ (Assumption A2, ‖f‖ ≤ γ) = {gamma:.6}: the maximum of ‖f(t)‖ of the scenario's disturbance \
         on a {DISTURBANCE_GRID_S} s grid over [0, {:.0}] s, plus sup‖ḟ‖·h/2 so that it bounds every t; \
         f is 62.8 s periodic, so this is the global supremum. sup‖ḟ‖ = {f_rate:.6} N/s is the grid's \
         largest finite difference (it does not enter A0, B0, Ω0).",
        DISTURBANCE_WINDOW_S
    ));
    notes.push(
        "Theorem 1, eq. 20 (Lemma 3) needs γ ≥ γ̃ ≥ 0, i.e. 0 ≤ γ̂ ≤ γ; when γ̂ overshoots γ the step does \
         not apply as written (and γ̃^(2β0) must be read |γ̃|^(2β0)). The paper does not discuss it."
            .to_string(),
    );
    notes.push(
        "Theorem 1: A0 = min{2^α0 σmin(K10), λ1} and B0 = 2^(1−β0) min{2σmin(K20)3^(1−β0), …} are read \
         from the extracted text with the lost exponents restored by re-deriving (22): Σ|e_ρ|^(2α0) ≥ \
         2^α0(½eᵀe)^α0 and Σ|e_ρ|^(2β0) ≥ 6^(1−β0)2^β0(½eᵀe)^β0 = 2·3^(1−β0)(½eᵀe)^β0. A0 is set by the \
         leakage λ1, not by K10: the observer's bound is slow because of the γ̂ leakage."
            .to_string(),
    );

    // ---- Theorem 2 ----
    let (a1_, b1_) = (ctl.alpha1, ctl.beta1);
    let (k11, k21, k12, k22) = (gain_min(&ctl.k11), gain_min(&ctl.k21), gain_min(&ctl.k12), gain_min(&ctl.k22));
    let (phi_max, theta_max) = scenario
        .file
        .followers
        .iter()
        .fold((0.0f64, 0.0f64), |(p, t), f| (p.max(f.eta0[3].abs()), t.max(f.eta0[4].abs())));
    let j_bar = match constants.j_bar {
        Some(j) => {
            notes.push(format!("J̄ (Assumption A1, ‖J(η)‖ ≤ J̄) = {j}: {}.", constants.origin));
            j
        }
        None => {
            let j = jacobian_norm_bound(phi_max, theta_max);
            notes.push(format!(
                "J̄ (Assumption A1, ‖J(η)‖ ≤ J̄, spectral norm; the proof's eq. 35 uses ‖J‖, not ‖J⁻¹‖) = {j:.6}: \
                 sup ‖J‖ over |φ| ≤ {phi_max}, |θ| ≤ {theta_max} rad, the envelope of the followers' initial \
                 attitudes (the leader flies φ = θ = 0). This assumes the attitudes stay inside it; a run can \
                 check that (proof_constants_from_record). ‖J‖ ≥ 1 always (R is orthogonal)."
            ));
            j
        }
    };
    let followers: Vec<ControllerBound> = scenario
        .file
        .followers
        .iter()
        .map(|f| {
            let h = f.neighbours.len() as f64;
            let half = 0.5 * (1.0 + h * j_bar);
            let a_terms = [k11 - h * j_bar, 1.0 / ctl.kappa - half, (k12 - half) / m_max.powf(a1_)];
            let b_terms = [k21 - h * j_bar, 1.0 / ctl.kappa - half, (k22 - half) / m_max.powf(b1_)];
            let a1_bar = a_terms.iter().copied().fold(f64::INFINITY, f64::min);
            let b1_bar = b_terms.iter().copied().fold(f64::INFINITY, f64::min);
            let a1 = 2f64.powf(a1_) * a1_bar;
            let b1 = 18f64.powf(1.0 - b1_) * b1_bar;
            ControllerBound {
                follower: f.id,
                in_degree: h,
                a1_bar_terms: a_terms,
                a1_bar,
                a1,
                b1_bar_terms: b_terms,
                b1_bar,
                b1,
                b1_tight: 2f64.powf(b1_) * b1,
                conditions_hold: a1_bar > 0.0 && b1_bar > 0.0,
                t_max_s: lemma2_settling_time(a1, b1, a1_, b1_, 1.0),
                t_max_omega_s: lemma2_settling_time(a1, b1, a1_, b1_, omega),
                residual_v1: None,
                residual_formation_error: None,
            }
        })
        .collect();
    let a1 = followers.iter().map(|c| c.a1).fold(f64::INFINITY, f64::min);
    let b1 = followers.iter().map(|c| c.b1).fold(f64::INFINITY, f64::min);
    let without: Vec<u32> = followers.iter().filter(|c| !c.conditions_hold).map(|c| c.follower).collect();
    if !without.is_empty() {
        let worst = followers.iter().filter(|c| !c.conditions_hold).map(|c| c.in_degree).fold(0.0, f64::max);
        notes.push(format!(
            "Theorem 2 does not close for followers {without:?}: Ā1 needs σmin(K11) > h_i J̄ (and B̄1 \
             σmin(K21) > h_i J̄), here {k11} vs {worst}·{j_bar:.4} = {:.4}. Since J̄ ≥ 1, the paper's \
             K11 = K21 = 1.5·I6 cannot satisfy it for h_i = 2 at any attitude. A weighted Young inequality in \
             eq. 35 (h η̃ᵀJχ̃ ≤ hJ̄(c‖η̃‖²/2 + ‖χ̃‖²/(2c))) would move the burden onto 1/κ and K12, which are \
             large, and close the proof; that is not the paper's proof and is not computed here.",
            worst * j_bar
        ));
    }
    notes.push(
        "Theorem 2, eq. 40: the quadratic terms h_iJ̄η̃ᵀη̃ + ½(1+h_iJ̄)(χ̃ᵀχ̃ + ν̃ᵀν̃) are subtracted from both the \
         α1- and the β1-power coefficients; the paper does not say why. It is valid because \
         x² ≤ |x|^(2α1) + |x|^(2β1) for every x. The paper's (40) writes η̃ᵀMη̃ where ν̃ᵀMν̃ is meant."
            .to_string(),
    );
    notes.push(format!(
        "Theorem 2, eq. 41: B1 = 18^(1−β1)B̄1 as printed. Rewriting (η̃ᵀη̃)^β1 = 2^β1(½η̃ᵀη̃)^β1, as the paper \
         does for A1 = 2^α1 Ā1, would give the larger 2^β1·18^(1−β1)B̄1 (b1_tight, {:.4}× B1); T_max uses the \
         paper's B1.",
        2f64.powf(b1_)
    ));
    notes.push(
        "Theorem 2 mixes units in V1 (m², (m/s)², kg·m²/s² and rad terms are added), so A1, B1, Ω1 and the \
         residual sets are SI magnitudes, not physical quantities; the same holds for V0 (kg·m/s and N·s). \
         Theorem 2 also counts from the observer's t0 (f̃ ≤ δ after it): t_max_total adds the two."
            .to_string(),
    );

    let varsigma = constants.varsigma;
    match varsigma {
        Some(s) => notes.push(format!("ς (‖χ̇_c‖ < ς, eq. 36) = {s:.6}: {}.", constants.origin)),
        None => notes.push(
            "ς (‖χ̇_c‖ < ς, eq. 36) is not estimated a priori: χ̇_c contains the leader's acceleration, J̇⁻¹ \
             and K11·d/dt sig(η̃), which depend on the state; the paper only assumes it exists (on the Dubins \
             path η̇_0 jumps, so it does not in continuous time). Without it Ω1 and the residual set of \
             Theorem 2 are not computed; T_max does not need them."
                .to_string(),
        ),
    }
    let delta = match (constants.delta, delta_a_priori) {
        (Some(d), _) => {
            notes.push(format!("δ (‖f̃‖ ≤ δ after t0) = {d:.6}: {}.", constants.origin));
            Some(d)
        }
        (None, Some(d)) => {
            notes.push(format!(
                "δ (‖f̃‖ ≤ δ after t0) = {d:.6} a priori: the paper argues f̃ = γ̃e/‖e‖ while γ̃ ≠ 0, so δ = the \
                 largest |γ̃| = √(2λ0V0) on Theorem 1's residual set for ω = {omega}. This is loose (larger than γ \
                 itself is possible); a run's max ‖f − f̂‖ is the better estimate."
            ));
            Some(d)
        }
        (None, None) => {
            notes.push("δ (‖f̃‖ ≤ δ after t0): not measured, and ω = 1 gives Theorem 1 no residual set.".into());
            None
        }
    };
    let omega1_known_part = 6.0 * LEMMA5_IOTA * ctl.mu2 * ctl.rho + 0.5 * ctl.mu1 * ctl.mu1;
    let omega1 = match (varsigma, delta) {
        (Some(s), Some(d)) => Some(omega1_known_part + 0.5 * d * d + 0.5 * s * s),
        _ => None,
    };
    let followers: Vec<ControllerBound> = followers
        .into_iter()
        .map(|mut c| {
            c.residual_v1 = omega1
                .and_then(|o| if c.conditions_hold { lemma2_residual(c.a1, c.b1, a1_, b1_, o, omega) } else { None });
            c.residual_formation_error = c.residual_v1.map(|v| (2.0 * v).sqrt());
            c
        })
        .collect();
    let fleet = |f: fn(&ControllerBound) -> Option<f64>| -> Option<f64> {
        followers.iter().map(f).try_fold(0.0f64, |m, t| t.map(|t| m.max(t)))
    };
    let t_ctl = fleet(|c| c.t_max_s);
    let t_ctl_w = fleet(|c| c.t_max_omega_s);

    // ---- Zeno ----
    let epsilon = constants.epsilon;
    let min_inter_event = epsilon.filter(|e| *e > 0.0).map(|e| ctl.mu2 / e);
    let dt = scenario.dt();
    match (epsilon, min_inter_event) {
        (Some(e), Some(t)) => notes.push(format!(
            "ε (‖dτ̄/dt‖ < ε, eq. 42) = {e:.6} N/s: {}; t* = μ2/ε = {t:.3e} s{}. τ̄ contains −f̂, whose \
             sliding term γ̂e/‖e‖ is discontinuous with the paper's law (boundary_layer = 0; a flip of e/‖e‖ \
             moves τ̄ by up to 2γ̂), and M χ̇_d, which jumps where the leader's η̇_0 does (the Dubins \
             segment ends): dτ̄/dt is then not bounded in continuous time, and the paper's 'all signals \
             are bounded, hence ε exists' does not follow. The measured ε is a sampled rate, dominated \
             by such jumps and by the initial transient.",
            constants.origin,
            if t < dt {
                format!(", below one sample ({dt} s): vacuous for the sampled trigger")
            } else {
                String::new()
            }
        )),
        _ => notes.push(
            "ε (‖dτ̄/dt‖ < ε, eq. 42): not given, so μ2/ε is not computed; tau_bar_rate_bound measures it on a \
             run's record as max ‖τ̄(k+1) − τ̄(k)‖/dt."
                .into(),
        ),
    }

    FixedTimeBounds {
        scenario: scenario.file.scenario.name.clone(),
        omega,
        observer_p: a0_,
        observer_q: b0_,
        gamma,
        disturbance_rate_bound: f_rate,
        a0,
        b0,
        omega0,
        t_max_observer_s: t_obs,
        t_max_observer_omega_s: t_obs_w,
        residual_v0,
        residual_observer_error: residual_v0.map(|v| (2.0 * v).sqrt()),
        delta_a_priori,
        controller_p: a1_,
        controller_q: b1_,
        j_bar,
        gain_minima: [k10, k20, k11, k21, k12, k22],
        mass_max_eigenvalue: m_max,
        a1,
        b1,
        varsigma,
        delta,
        omega1_known_part,
        omega1,
        t_max_controller_s: t_ctl,
        t_max_controller_omega_s: t_ctl_w,
        followers_without_bound: without,
        t_max_total_s: t_ctl.zip(t_obs).map(|(c, o)| c + o),
        t_max_total_omega_s: t_ctl_w.zip(t_obs_w).map(|(c, o)| c + o),
        followers,
        epsilon,
        min_inter_event_bound_s: min_inter_event,
        sample_period_s: dt,
        notes,
    }
}
