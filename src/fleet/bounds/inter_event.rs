//! The exclusion of Zeno behaviour (eq. 42–43): a positive minimal time between two events.
//!
//! Between events `d‖τ̃‖/dt ≤ ‖dτ̄/dt‖ < ε`, and an event needs `‖τ̃‖ ≥ μ1‖ν̃‖ + μ2 ≥ μ2`, so
//! consecutive events are at least `t* = μ2/ε` apart. The paper does not give ε ("all signals
//! are bounded"); [`tau_bar_rate_bound`](super::tau_bar_rate_bound) measures it on a run.

use serde::{Deserialize, Serialize};

use super::{Noted, ProofConstants};
use crate::scenario::Scenario;

/// The inter-event bound of (43) for one scenario.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[doc(alias = "zeno")]
pub struct InterEventBound {
    /// ε, the bound ‖dτ̄/dt‖ < ε of (42), N/s; None when not given (the note says why it cannot
    /// be estimated a priori).
    pub epsilon: Noted<Option<f64>>,
    /// The minimal inter-event time t* = μ2/ε of (43), s; None without ε.
    pub t_star_s: Option<f64>,
    /// The sample period dt, s: the sampled trigger cannot fire twice within one sample, so a
    /// t* below dt says nothing new.
    pub sample_period_s: f64,
}

impl InterEventBound {
    /// Every number of the bound, None left out.
    pub(super) fn numbers(&self) -> impl Iterator<Item = f64> {
        [self.epsilon.value, self.t_star_s, Some(self.sample_period_s)].into_iter().flatten()
    }
}

/// t* = μ2/ε of (43) for `scenario`'s trigger, with the ε that `constants` supplies.
#[doc(alias = "eq42")]
#[doc(alias = "eq43")]
pub fn inter_event_bound(scenario: &Scenario, constants: &ProofConstants) -> InterEventBound {
    let epsilon = constants.epsilon;
    let t_star = epsilon.filter(|e| *e > 0.0).map(|e| scenario.file.controller.mu2 / e);
    let dt = scenario.dt();
    let note = match (epsilon, t_star) {
        (Some(e), Some(t)) => format!(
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
        ),
        _ => "ε (‖dτ̄/dt‖ < ε, eq. 42): not given, so μ2/ε is not computed; tau_bar_rate_bound measures it on a \
              run's record as max ‖τ̄(k+1) − τ̄(k)‖/dt."
            .into(),
    };
    InterEventBound { epsilon: Noted { value: epsilon, note }, t_star_s: t_star, sample_period_s: dt }
}
