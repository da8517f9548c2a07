//! The proof constants that the paper assumes but does not give, measured on a run: J̄
//! (Assumption A1), ς (36), δ (‖f̃‖ after t0) and ε (42).
//!
//! Every one is a sampled quantity: a rate is a difference quotient over one sample, so where a
//! signal jumps (the Dubins path's segment ends, the sliding term's sign) it is jump/dt and says
//! that no continuous-time bound exists there.

use super::ProofConstants;
use super::theorem2::jacobian_norm;
use crate::sample::StateSample;
use crate::scenario::Scenario;
use muv_paper::control::FollowerSample;
use muv_paper::math::Vector6;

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
/// the largest over the followers (the fleet's constant). The record is fed, sample by sample,
/// to a [`ConstantsMeter`], as a run's recordings on disk are.
pub fn proof_constants_from_record(
    scenario: &Scenario,
    states: &[StateSample],
    followers: &[(u32, Vec<FollowerSample>)],
    from_s: f64,
) -> ProofConstants {
    let mut meter = ConstantsMeter::new(scenario, from_s);
    let mut cursors = vec![0usize; followers.len()];
    let mut feed = |meter: &mut ConstantsMeter, until: u64| {
        for (f, (id, samples)) in followers.iter().enumerate() {
            while let Some(s) = samples.get(cursors[f]).filter(|s| s.step <= until) {
                meter.follower(f, *id, s);
                cursors[f] += 1;
            }
        }
    };
    for s in states {
        if s.step > meter.step {
            // Every state of the previous sample is in: its followers' samples go next.
            feed(&mut meter, s.step - 1);
        }
        meter.state(s);
    }
    feed(&mut meter, u64::MAX);
    meter.finish()
}

/// The proof constants measured one sample at a time: a sample's states ([`ConstantsMeter::state`])
/// before its followers' samples ([`ConstantsMeter::follower`]), each follower's in step order.
/// Memory: one state and one sample per follower, however long the run.
#[derive(Debug, Clone)]
pub struct ConstantsMeter {
    dt: f64,
    from_s: f64,
    /// The step of the states seen last.
    step: u64,
    j_bar: f64,
    varsigma: f64,
    delta: f64,
    epsilon: f64,
    /// The true disturbance of each vehicle at the latest step its state was seen: id → (step, f).
    truth: std::collections::HashMap<u32, (u64, [f64; 6])>,
    /// Per follower (scenario order): its previous sample.
    previous: Vec<Option<Previous>>,
    /// Per follower: samples seen.
    samples: Vec<u64>,
}

/// What a rate needs of a follower's previous sample: its step, χ_c and τ̄.
#[derive(Debug, Clone, Copy)]
struct Previous {
    step: u64,
    chi_c: [f64; 6],
    tau_bar: [f64; 6],
}

impl ConstantsMeter {
    /// Nothing measured yet, for a run of `scenario`; ς and δ from `from_s` on, s.
    ///
    /// # Panics
    /// If the scenario's dt is not > 0 (a validated scenario's is).
    pub fn new(scenario: &Scenario, from_s: f64) -> Self {
        let dt = scenario.dt();
        assert!(dt > 0.0, "the sample period must be > 0, got {dt}");
        let n = scenario.file.followers.len();
        ConstantsMeter {
            dt,
            from_s,
            step: 0,
            j_bar: 1.0,
            varsigma: 0.0,
            delta: 0.0,
            epsilon: 0.0,
            truth: std::collections::HashMap::with_capacity(n + 1),
            previous: vec![None; n],
            samples: vec![0; n],
        }
    }

    /// A vehicle's state (the leader's, id 0, counts for nothing).
    pub fn state(&mut self, s: &StateSample) {
        self.step = s.step;
        if s.id != 0 {
            self.j_bar = self.j_bar.max(jacobian_norm(s.eta[3], s.eta[4]));
            self.truth.insert(s.id, (s.step, s.disturbance));
        }
    }

    /// What follower `index` (scenario order), id `id`, computed at one sample.
    pub fn follower(&mut self, index: usize, id: u32, s: &FollowerSample) {
        let dt = self.dt;
        let rate = |a: &[f64; 6], b: &[f64; 6]| (Vector6::from(*b) - Vector6::from(*a)).norm() / dt;
        if let Some(p) = self.previous[index]
            && s.step == p.step + 1
        {
            if p.step as f64 * dt >= self.from_s {
                self.varsigma = self.varsigma.max(rate(&p.chi_c, &s.chi_c));
            }
            self.epsilon = self.epsilon.max(rate(&p.tau_bar, &s.tau_bar));
        }
        self.previous[index] = Some(Previous { step: s.step, chi_c: s.chi_c, tau_bar: s.tau_bar });
        self.samples[index] += 1;
        if s.step as f64 * dt >= self.from_s
            && let Some((_, f)) = self.truth.get(&id).filter(|(step, _)| *step == s.step)
        {
            self.delta = self.delta.max((Vector6::from(*f) - Vector6::from(s.f_hat)).norm());
        }
    }

    /// The constants measured.
    pub fn finish(self) -> ProofConstants {
        // A rate or a norm of huge (finite) recorded numbers can overflow: such a constant is not
        // measured, and the bounds say so instead of carrying ∞.
        let measured = |x: f64| Some(x).filter(|x| x.is_finite());
        let from_s = self.from_s;
        ProofConstants {
            j_bar: measured(self.j_bar),
            varsigma: measured(self.varsigma),
            delta: measured(self.delta),
            epsilon: measured(self.epsilon),
            origin: format!(
                "measured on a run record of {} samples (ς and δ over t ≥ {from_s} s)",
                self.samples.iter().copied().max().unwrap_or(0)
            ),
        }
    }
}
