//! The proof constants that the paper assumes but does not give, measured on a run: J̄
//! (Assumption A1), ς (36), δ (‖f̃‖ after t0) and ε (42).
//!
//! Every one is a sampled quantity: a rate is a difference quotient over one sample, so where a
//! signal jumps (the Dubins path's segment ends, the sliding term's sign) it is jump/dt and says
//! that no continuous-time bound exists there.

use std::collections::BTreeMap;

use super::ProofConstants;
use super::theorem2::jacobian_norm;
use crate::fleet::engine::StateSample;
use crate::fleet::scenario::Scenario;
use crate::paper::control::FollowerSample;
use crate::paper::math::Vector6;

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

/// The proof constants measured on a run's record: `states`, every vehicle's state at every
/// sample (the leader's, id 0, is skipped), and `followers`, per follower its id and what it
/// computed at every sample it ran. J̄ = max over the followers' recorded attitudes of
/// ‖J(η)‖; ς and δ = max ‖f(t_k) − f̂_k‖ over the samples with t ≥ `from_s` (Theorem 2 holds
/// after the observer's t0; pick `from_s` as that time, s); ε over the whole run. Every one is
/// the largest over the followers (the fleet's constant).
pub fn proof_constants_from_record(
    scenario: &Scenario,
    states: &[StateSample],
    followers: &[(u32, Vec<FollowerSample>)],
    from_s: f64,
) -> ProofConstants {
    let dt = scenario.dt();
    let mut j_bar: f64 = 1.0;
    let mut truth: BTreeMap<(u64, u32), [f64; 6]> = BTreeMap::new();
    for s in states.iter().filter(|s| s.id != 0) {
        j_bar = j_bar.max(jacobian_norm(s.eta[3], s.eta[4]));
        truth.insert((s.step, s.id), s.disturbance);
    }
    let mut varsigma: f64 = 0.0;
    let mut delta: f64 = 0.0;
    let mut epsilon: f64 = 0.0;
    for (id, samples) in followers {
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
            followers.iter().map(|(_, f)| f.len()).max().unwrap_or(0)
        ),
    }
}
