//! The fixed-time bounds of the paper's proofs, computed from a scenario's gains, one file per
//! step of the paper:
//!
//! | file | the paper | what |
//! | --- | --- | --- |
//! | [`lemma2`] | Lemma 2 | T_max and the residual set of `V̇ ≤ −A V^p − B V^q + Ω` |
//! | [`theorem1`] | Theorem 1, eq. 17–24 | the AFxDO: A0, B0, Ω0, T_max ([`ObserverBound`]) |
//! | [`theorem2`] | Theorem 2, eq. 33–41 | the closed loop: A1, B1, Ω1 per follower ([`ControllerBound`]) |
//! | [`inter_event`] | eq. 42–43 | the minimal inter-event time μ2/ε, no Zeno ([`InterEventBound`]) |
//! | [`measured`] | — | J̄, ς, δ, ε measured on a run ([`proof_constants_from_record`]) |
//!
//! [`fixed_time_bounds_with`] evaluates the three and gathers them in [`FixedTimeBounds`], the
//! `bounds` section of `report.json` (docs/report.md).
//!
//! # What had to be estimated
//!
//! γ (Assumption A2), J̄ (Assumption A1), ς (a bound of ‖χ̇_c‖), δ (a bound of ‖f̃‖ after t0) and
//! ε (a bound of ‖dτ̄/dt‖) are not given by the paper; each is a [`Noted`] number whose note says
//! how it was obtained, and each theorem's `notes` say which of the paper's steps are unclear
//! because its text lost its minus signs, norm bars and fraction bars
//! ([`FixedTimeBounds::notes`] lists them all).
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

use crate::scenario::Scenario;
use muv_paper::math::Gain;
use muv_paper::model::Vehicle;

pub mod inter_event;
pub mod lemma2;
pub mod measured;
pub mod theorem1;
pub mod theorem2;

pub use inter_event::{InterEventBound, inter_event_bound};
pub use lemma2::{lemma2_residual, lemma2_settling_time};
pub use measured::{chi_c_rate_bound, proof_constants_from_record, tau_bar_rate_bound};
pub use theorem1::{DISTURBANCE_GRID_S, DISTURBANCE_WINDOW_S, ObserverBound, observer_bound};
pub use theorem2::{
    ATTITUDE_GRID, ControllerBound, FollowerBound, LEMMA5_IOTA, controller_bound, jacobian_norm, jacobian_norm_bound,
};

/// A number of the proofs with the sentence that says how it was obtained: the constants the
/// paper assumes but does not give (γ, J̄, ς, δ, ε). In JSON, `{ "value": …, "note": "…" }`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Noted<T> {
    /// The number, in the unit its field names.
    pub value: T,
    /// How it was obtained (estimated a priori, measured, given) and what it assumes.
    pub note: String,
}

/// The matrix norms both proofs take of the gains and of M. The gains are diagonal
/// ([`Gain`]), so σmin is the smallest diagonal entry:
/// `Σ_ρ k_ρ|x_ρ|^a ≥ σmin(K) Σ_ρ |x_ρ|^a` is the step the proofs take.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GainMinima {
    /// σmin(K10) of the observer (Theorem 1, A0), its unit.
    pub k10: f64,
    /// σmin(K20) of the observer (Theorem 1, B0), its unit.
    pub k20: f64,
    /// σmin(K11) of the virtual control (Theorem 2, Ā1), 1/s.
    pub k11: f64,
    /// σmin(K21) of the virtual control (Theorem 2, B̄1), 1/s.
    pub k21: f64,
    /// σmin(K12) of the law (Theorem 2, Ā1), its unit.
    pub k12: f64,
    /// σmin(K22) of the law (Theorem 2, B̄1), its unit.
    pub k22: f64,
    /// σmax(M), the largest eigenvalue of the inertia matrix (Theorem 2, eq. 40–41), kg (mixed
    /// with kg·m²).
    pub mass_max_eigenvalue: f64,
    /// How σmin and σmax(M) are taken.
    pub note: String,
}

impl GainMinima {
    /// The minima of `scenario`'s gains and σmax of its vehicle's M.
    pub fn of(scenario: &Scenario) -> GainMinima {
        let (obs, ctl) = (&scenario.file.observer, &scenario.file.controller);
        let m_max = Vehicle::new(&scenario.vehicle).mass_matrix.symmetric_eigen().eigenvalues.max();
        GainMinima {
            k10: gain_min(&obs.k10),
            k20: gain_min(&obs.k20),
            k11: gain_min(&ctl.k11),
            k21: gain_min(&ctl.k21),
            k12: gain_min(&ctl.k12),
            k22: gain_min(&ctl.k22),
            mass_max_eigenvalue: m_max,
            note: format!(
                "σmin/λ_min of a gain: the gains are diagonal (Gain), so σmin is the smallest diagonal entry; \
                 Σ_ρ k_ρ|x_ρ|^a ≥ σmin(K) Σ_ρ |x_ρ|^a is the step the proofs take. σmax(M) = {m_max} is the \
                 largest eigenvalue of Vehicle::new(..).mass_matrix."
            ),
        }
    }
}

/// Smallest diagonal entry: σmin of a diagonal gain.
fn gain_min(g: &Gain) -> f64 {
    g.0.min()
}

/// The constants of the fixed-time proofs of An et al. (JMSE 2023) for one scenario: the
/// `bounds` section of `report.json` (schema `muv-report/2`, docs/report.md).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FixedTimeBounds {
    /// Scenario name.
    pub scenario: String,
    /// The chosen ω ∈ (0, 1] of Lemma 2 (the paper's ω0 and ω1, taken equal), dimensionless.
    pub omega: f64,
    /// σmin of the gains and σmax(M), as both theorems use them.
    pub gains: GainMinima,
    /// Theorem 1: the observer.
    pub theorem1: ObserverBound,
    /// Theorem 2: the closed loop, per follower and for the fleet.
    pub theorem2: ControllerBound,
    /// Theorem 1's T_max + Theorem 2's: Theorem 2 starts at the observer's t0, so this is the
    /// bound counted from t = 0 (ω = 1), s; None when either is.
    pub t_max_total_s: Option<f64>,
    /// The same for the chosen ω, s.
    pub t_max_total_omega_s: Option<f64>,
    /// The minimal inter-event time (eq. 42–43).
    pub inter_event: InterEventBound,
}

impl FixedTimeBounds {
    /// Whether every number is finite: gains at the edge of f64 (a K of 1e308, a λ0 of 0) can
    /// make a constant of the proofs ∞ or NaN, which JSON cannot hold.
    pub fn is_finite(&self) -> bool {
        let g = &self.gains;
        let gains = [g.k10, g.k20, g.k11, g.k21, g.k12, g.k22, g.mass_max_eigenvalue];
        let totals = [self.t_max_total_s, self.t_max_total_omega_s].into_iter().flatten();
        std::iter::once(self.omega)
            .chain(gains)
            .chain(self.theorem1.numbers())
            .chain(self.theorem2.numbers())
            .chain(totals)
            .chain(self.inter_event.numbers())
            .all(f64::is_finite)
    }

    /// Every note, in the order of the proofs: how σmin is taken, γ, Theorem 1's unclear steps,
    /// J̄, Theorem 2's, ς, δ, ε. (Schema `muv-report/1` had this list as `bounds.notes`.)
    pub fn notes(&self) -> Vec<&str> {
        let (t1, t2) = (&self.theorem1, &self.theorem2);
        let mut notes = vec![self.gains.note.as_str(), t1.gamma.note.as_str()];
        notes.extend(t1.notes.iter().map(String::as_str));
        notes.push(&t2.j_bar.note);
        notes.extend(t2.notes.iter().map(String::as_str));
        notes.extend([t2.varsigma.note.as_str(), t2.delta.note.as_str(), self.inter_event.epsilon.note.as_str()]);
        notes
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

/// The bounds of `scenario` for the chosen ω ∈ (0, 1] with the proof constants that
/// `constants` supplies (J̄, ς, δ, ε); the notes say what is estimated.
///
/// # Panics
/// If ω is not in (0, 1].
pub fn fixed_time_bounds_with(scenario: &Scenario, omega: f64, constants: &ProofConstants) -> FixedTimeBounds {
    assert!(omega > 0.0 && omega <= 1.0, "ω of Lemma 2 must lie in (0, 1], got {omega}");
    let gains = GainMinima::of(scenario);
    let theorem1 = observer_bound(scenario, &gains, omega);
    // Theorem 2 holds after the observer's t0, with δ from Theorem 1 unless measured.
    let theorem2 = controller_bound(scenario, &gains, omega, constants, theorem1.delta_a_priori);
    FixedTimeBounds {
        scenario: scenario.file.scenario.name.clone(),
        omega,
        t_max_total_s: theorem2.t_max_s.zip(theorem1.t_max_s).map(|(c, o)| c + o),
        t_max_total_omega_s: theorem2.t_max_omega_s.zip(theorem1.t_max_omega_s).map(|(c, o)| c + o),
        inter_event: inter_event_bound(scenario, constants),
        gains,
        theorem1,
        theorem2,
    }
}
