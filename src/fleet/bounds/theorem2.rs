//! Theorem 2: the closed loop (virtual control, filter, event-triggered law) reaches the
//! formation in fixed time (eq. 33–41).
//!
//! V1 = ½ η̃ᵀη̃ + ½ χ̃ᵀχ̃ + ½ ν̃ᵀ M ν̃, χ̃ = χ_d − χ_c.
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
//! A1 and B1 depend on the follower's in-degree h_i, so the bound is per follower
//! ([`FollowerBound`]) and the fleet's is the worst of them ([`ControllerBound`]). The paper
//! leaves J̄, ς and δ open; each carries the note of how it was obtained.

use serde::{Deserialize, Serialize};

use super::lemma2::{lemma2_residual, lemma2_settling_time};
use super::{GainMinima, Noted, ProofConstants};
use crate::scenario::{FollowerSpec, Scenario};
use muv_paper::control::ControllerParams;
use muv_paper::math::Vector6;

/// ι of Lemma 5: `|x| − x tanh(x/ϱ) ≤ ι ϱ`, ι = 0.2785 (the paper's value), dimensionless.
pub const LEMMA5_IOTA: f64 = 0.2785;

/// Points per axis of the (φ, θ) grid on which sup ‖J(η)‖ is searched.
pub const ATTITUDE_GRID: usize = 41;

/// The bounds of Theorem 2 for one follower i: they depend on its in-degree h_i.
/// unit(V1) mixes m², (m/s)², kg·m²/s² and rad terms, so the constants are SI magnitudes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FollowerBound {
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
    /// A1 = 2^α1 Ā1 (eq. 41), coefficient of V1^α1 in (40), s⁻¹·unit(V1)^(1−α1).
    pub a1: f64,
    /// The three candidates of B̄1 (eq. 41): `σmin(K21) − h_i J̄`, `1/κ − ½(1 + h_i J̄)`,
    /// `(σmin(K22) − ½(1 + h_i J̄)) / σmax(M)^β1`.
    pub b1_bar_terms: [f64; 3],
    /// B̄1 = min of [`Self::b1_bar_terms`] (eq. 41).
    pub b1_bar: f64,
    /// B1 = 18^(1−β1) B̄1 (eq. 41, the paper's constant), coefficient of V1^β1 in (40),
    /// s⁻¹·unit(V1)^(1−β1).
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
    /// V1 ≤ min{(Ω1/(A1(1−ω)))^(1/α1), (Ω1/(B1(1−ω)))^(1/β1)}, unit(V1); None when
    /// Ω1 is not computable, ω = 1 or the conditions do not hold.
    pub residual_v1: Option<f64>,
    /// ‖η̃_i‖ ≤ √(2 V1) on that residual set, m (mixed with rad).
    pub residual_formation_error: Option<f64>,
}

/// The constants of Theorem 2 for the whole fleet.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[doc(alias = "theorem2")]
pub struct ControllerBound {
    /// p of Lemma 2: p = α1 (eq. 40), dimensionless.
    pub p: f64,
    /// q of Lemma 2: q = β1 (eq. 40), dimensionless.
    pub q: f64,
    /// J̄, the bound ‖J(η)‖ ≤ J̄ of Assumption A1 used in (35) (spectral norm), dimensionless:
    /// estimated a priori or measured, the note says how.
    pub j_bar: Noted<f64>,
    /// Per follower: A1, B1 and T_max depend on h_i.
    pub followers: Vec<FollowerBound>,
    /// A1 of the fleet: min_i A1_i (eq. 41), s⁻¹·unit(V1)^(1−α1). Not positive when the proof does
    /// not close for some follower.
    pub a1: f64,
    /// B1 of the fleet: min_i B1_i (eq. 41), s⁻¹·unit(V1)^(1−β1).
    pub b1: f64,
    /// ς, the bound ‖χ̇_c‖ < ς of (36), m/s² (mixed with rad/s²); None when not given.
    pub varsigma: Noted<Option<f64>>,
    /// δ, the bound ‖f̃‖ ≤ δ for t > t0 used in (38) and Ω1, N: the measured one when given,
    /// else Theorem 1's [`ObserverBound::delta_a_priori`](super::ObserverBound::delta_a_priori);
    /// None when neither exists.
    pub delta: Noted<Option<f64>>,
    /// The part of Ω1 that the gains fix: 1.671 μ2 ϱ + μ1²/2 (eq. 39 and 41), unit(V1)/s.
    pub omega1_known_part: f64,
    /// Ω1 = 1.671 μ2 ϱ + δ²/2 + μ1²/2 + ς²/2 (eq. 41), unit(V1)/s; None without ς or δ.
    pub omega1: Option<f64>,
    /// T_max of Theorem 2 with ω1 = 1 (eq. 41), the largest over the followers, s; None when the
    /// conditions fail for some follower ([`Self::followers_without_bound`]).
    pub t_max_s: Option<f64>,
    /// The same for the chosen ω, s.
    pub t_max_omega_s: Option<f64>,
    /// Followers for which Ā1 ≤ 0 or B̄1 ≤ 0: Theorem 2 gives them no bound.
    pub followers_without_bound: Vec<u32>,
    /// Where the paper's proof of Theorem 2 is unclear or does not close, and how it was read.
    pub notes: Vec<String>,
}

impl ControllerBound {
    /// Every number of the bound, the followers' included, None left out.
    pub(super) fn numbers(&self) -> impl Iterator<Item = f64> + '_ {
        let plain = [self.p, self.q, self.j_bar.value, self.a1, self.b1, self.omega1_known_part];
        let optional = [self.varsigma.value, self.delta.value, self.omega1, self.t_max_s, self.t_max_omega_s];
        let followers = self.followers.iter().flat_map(|c| {
            let plain = [c.in_degree, c.a1_bar, c.a1, c.b1_bar, c.b1, c.b1_tight];
            let optional = [c.t_max_s, c.t_max_omega_s, c.residual_v1, c.residual_formation_error];
            plain.into_iter().chain(c.a1_bar_terms).chain(c.b1_bar_terms).chain(optional.into_iter().flatten())
        });
        plain.into_iter().chain(optional.into_iter().flatten()).chain(followers)
    }
}

/// Theorem 2 for `scenario`'s controller gains, with Lemma 2's ω ∈ (0, 1], the proof constants
/// `constants` supplies (J̄, ς, δ) and Theorem 1's a-priori δ for when `constants` has none.
#[doc(alias = "eq40")]
#[doc(alias = "eq41")]
pub fn controller_bound(
    scenario: &Scenario,
    gains: &GainMinima,
    omega: f64,
    constants: &ProofConstants,
    delta_a_priori: Option<f64>,
) -> ControllerBound {
    let ctl = &scenario.file.controller;
    let (a1_, b1_) = (ctl.alpha1, ctl.beta1);
    let j_bar = j_bar(scenario, constants);
    let followers: Vec<FollowerBound> =
        scenario.file.followers.iter().map(|f| follower_bound(f, ctl, gains, j_bar.value, omega)).collect();
    let a1 = followers.iter().map(|c| c.a1).fold(f64::INFINITY, f64::min);
    let b1 = followers.iter().map(|c| c.b1).fold(f64::INFINITY, f64::min);
    let without: Vec<u32> = followers.iter().filter(|c| !c.conditions_hold).map(|c| c.follower).collect();
    let notes = notes(&followers, &without, gains.k11, j_bar.value, b1_);

    let varsigma = varsigma(constants);
    let delta = delta(constants, delta_a_priori, omega);
    let (omega1_known_part, omega1) = omega1(ctl, varsigma.value, delta.value);
    // The residual sets need Ω1, which needs δ and ς: the followers' bounds are completed last.
    let followers: Vec<FollowerBound> =
        followers.into_iter().map(|c| with_residual(c, omega1, a1_, b1_, omega)).collect();
    // The fleet's T_max is the largest follower's, and none if any follower has none.
    let fleet = |f: fn(&FollowerBound) -> Option<f64>| -> Option<f64> {
        followers.iter().map(f).try_fold(0.0f64, |m, t| t.map(|t| m.max(t)))
    };
    ControllerBound {
        p: a1_,
        q: b1_,
        j_bar,
        a1,
        b1,
        varsigma,
        delta,
        omega1_known_part,
        omega1,
        t_max_s: fleet(|c| c.t_max_s),
        t_max_omega_s: fleet(|c| c.t_max_omega_s),
        followers_without_bound: without,
        followers,
        notes,
    }
}

/// Follower `f`'s Ā1, B̄1, A1, B1 and T_max (eq. 41) for its in-degree, J̄ = `j_bar`; the
/// residual set is left to [`with_residual`], once Ω1 is known.
fn follower_bound(
    f: &FollowerSpec,
    ctl: &ControllerParams,
    gains: &GainMinima,
    j_bar: f64,
    omega: f64,
) -> FollowerBound {
    let m_max = gains.mass_max_eigenvalue;
    let (a1_, b1_) = (ctl.alpha1, ctl.beta1);
    let (k11, k21, k12, k22) = (gains.k11, gains.k21, gains.k12, gains.k22);
    let h = f.neighbours.len() as f64;
    let half = 0.5 * (1.0 + h * j_bar);
    let a_terms = [k11 - h * j_bar, 1.0 / ctl.kappa - half, (k12 - half) / m_max.powf(a1_)];
    let b_terms = [k21 - h * j_bar, 1.0 / ctl.kappa - half, (k22 - half) / m_max.powf(b1_)];
    let a1_bar = a_terms.iter().copied().fold(f64::INFINITY, f64::min);
    let b1_bar = b_terms.iter().copied().fold(f64::INFINITY, f64::min);
    let a1 = 2f64.powf(a1_) * a1_bar;
    let b1 = 18f64.powf(1.0 - b1_) * b1_bar;
    FollowerBound {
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
}

/// The notes of the bound: the followers it does not close for (`without`, with σmin(K11) =
/// `k11` against the worst h_i J̄), then how eq. 40–41 were read (β1 = `b1_`).
fn notes(followers: &[FollowerBound], without: &[u32], k11: f64, j_bar: f64, b1_: f64) -> Vec<String> {
    let mut notes = Vec::new();
    if !without.is_empty() {
        let worst = followers.iter().filter(|c| !c.conditions_hold).map(|c| c.in_degree).fold(0.0, f64::max);
        notes.push(format!(
            "Theorem 2 does not close for followers {without:?}: Ā1 needs σmin(K11) > h_i J̄ (and B̄1 \
             σmin(K21) > h_i J̄), here {k11} vs {worst}·{:.4} = {:.4}. Since J̄ ≥ 1, the paper's \
             K11 = K21 = 1.5·I6 cannot satisfy it for h_i = 2 at any attitude. A weighted Young inequality in \
             eq. 35 (h η̃ᵀJχ̃ ≤ hJ̄(c‖η̃‖²/2 + ‖χ̃‖²/(2c))) would move the burden onto 1/κ and K12, which are \
             large, and close the proof; that is not the paper's proof and is not computed here.",
            j_bar,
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
    notes
}

/// Ω1's part the gains fix, 1.671 μ2 ϱ + μ1²/2, and Ω1 itself (eq. 41) when ς and δ are known.
fn omega1(ctl: &ControllerParams, varsigma: Option<f64>, delta: Option<f64>) -> (f64, Option<f64>) {
    let omega1_known_part = 6.0 * LEMMA5_IOTA * ctl.mu2 * ctl.rho + 0.5 * ctl.mu1 * ctl.mu1;
    let omega1 = match (varsigma, delta) {
        (Some(s), Some(d)) => Some(omega1_known_part + 0.5 * d * d + 0.5 * s * s),
        _ => None,
    };
    (omega1_known_part, omega1)
}

/// `c` with Lemma 2's residual set for Ω1 = `omega1` and the chosen ω (none when the
/// conditions do not hold).
fn with_residual(mut c: FollowerBound, omega1: Option<f64>, a1_: f64, b1_: f64, omega: f64) -> FollowerBound {
    c.residual_v1 =
        omega1.and_then(|o| if c.conditions_hold { lemma2_residual(c.a1, c.b1, a1_, b1_, o, omega) } else { None });
    c.residual_formation_error = c.residual_v1.map(|v| (2.0 * v).sqrt());
    c
}

/// J̄ of Assumption A1: the given one, else sup ‖J‖ over the envelope of the followers'
/// initial attitudes.
fn j_bar(scenario: &Scenario, constants: &ProofConstants) -> Noted<f64> {
    if let Some(j) = constants.j_bar {
        return Noted {
            value: j, note: format!("J̄ (Assumption A1, ‖J(η)‖ ≤ J̄) = {j}: {}.", constants.origin)
        };
    }
    let (phi_max, theta_max) = scenario
        .file
        .followers
        .iter()
        .fold((0.0f64, 0.0f64), |(p, t), f| (p.max(f.eta0[3].abs()), t.max(f.eta0[4].abs())));
    let j = jacobian_norm_bound(phi_max, theta_max);
    Noted {
        value: j,
        note: format!(
            "J̄ (Assumption A1, ‖J(η)‖ ≤ J̄, spectral norm; the proof's eq. 35 uses ‖J‖, not ‖J⁻¹‖) = {j:.6}: \
             sup ‖J‖ over |φ| ≤ {phi_max}, |θ| ≤ {theta_max} rad, the envelope of the followers' initial \
             attitudes (the leader flies φ = θ = 0). This assumes the attitudes stay inside it; a run can \
             check that (proof_constants_from_record). ‖J‖ ≥ 1 always (R is orthogonal)."
        ),
    }
}

/// ς of (36): only the given one; there is no a-priori estimate.
fn varsigma(constants: &ProofConstants) -> Noted<Option<f64>> {
    let note = match constants.varsigma {
        Some(s) => format!("ς (‖χ̇_c‖ < ς, eq. 36) = {s:.6}: {}.", constants.origin),
        None => "ς (‖χ̇_c‖ < ς, eq. 36) is not estimated a priori: χ̇_c contains the leader's acceleration, J̇⁻¹ \
                 and K11·d/dt sig(η̃), which depend on the state; the paper only assumes it exists (on the Dubins \
                 path η̇_0 jumps, so it does not in continuous time). Without it Ω1 and the residual set of \
                 Theorem 2 are not computed; T_max does not need them."
            .to_string(),
    };
    Noted { value: constants.varsigma, note }
}

/// δ of (38): the given one, else Theorem 1's a-priori one.
fn delta(constants: &ProofConstants, delta_a_priori: Option<f64>, omega: f64) -> Noted<Option<f64>> {
    match (constants.delta, delta_a_priori) {
        (Some(d), _) => {
            Noted { value: Some(d), note: format!("δ (‖f̃‖ ≤ δ after t0) = {d:.6}: {}.", constants.origin) }
        }
        (None, Some(d)) => Noted {
            value: Some(d),
            note: format!(
                "δ (‖f̃‖ ≤ δ after t0) = {d:.6} a priori: the paper argues f̃ = γ̃e/‖e‖ while γ̃ ≠ 0, so δ = the \
                 largest |γ̃| = √(2λ0V0) on Theorem 1's residual set for ω = {omega}. This is loose (larger than γ \
                 itself is possible); a run's max ‖f − f̂‖ is the better estimate."
            ),
        },
        (None, None) => Noted {
            value: None,
            note: "δ (‖f̃‖ ≤ δ after t0): not measured, and ω = 1 gives Theorem 1 no residual set.".into(),
        },
    }
}

/// ‖J(η)‖, the spectral norm of `J = blockdiag(R, T)` at roll φ and pitch θ (yaw does not
/// change it: R is orthogonal, T does not depend on ψ), dimensionless; ∞ at the pitch
/// singularity. Always ≥ 1 (the R block).
pub fn jacobian_norm(phi: f64, theta: f64) -> f64 {
    let eta = Vector6::new(0.0, 0.0, 0.0, phi, theta, 0.0);
    // J = blockdiag(R, T) with R orthonormal: ‖J‖ = max(1, ‖T‖), and ‖T‖² is the largest
    // eigenvalue of the 3×3 TᵀT (a run asks this for every state sample: no 6×6 SVD).
    match muv_paper::model::euler_rate_transform(&eta) {
        Ok(t) => (t.transpose() * t).symmetric_eigenvalues().max().sqrt().max(1.0),
        Err(_) => f64::INFINITY,
    }
}

/// sup ‖J(η)‖ over the attitudes |φ| ≤ φ̄, |θ| ≤ θ̄ (rad), searched on an [`ATTITUDE_GRID`]²
/// grid that contains the corners, dimensionless.
pub fn jacobian_norm_bound(phi_max: f64, theta_max: f64) -> f64 {
    let n = ATTITUDE_GRID;
    let at = |m: f64, i: usize| -m + 2.0 * m * i as f64 / (n - 1) as f64;
    (0..n)
        .flat_map(|i| (0..n).map(move |j| (i, j)))
        .map(|(i, j)| jacobian_norm(at(phi_max.abs(), i), at(theta_max.abs(), j)))
        .fold(1.0, f64::max)
}
