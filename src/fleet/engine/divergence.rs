//! Divergence: the checks every sample of a run passes (docs/model.md §5, "Divergence").
//!
//! A run whose numbers stop being numbers, or whose vehicles leave the physical envelope, has
//! not failed: it has a result, which is that it diverged, where and when. These are the only
//! checks, and both runtimes make them at the same points of a sample:
//!
//! - [`Plant::states`](super::Plant::states) checks every vehicle's state before it is
//!   published ([`check_pose`], [`check_state`]): η, ν, η̇ and f finite, the pitch neither
//!   through ±π/2 since the previous sample nor at the singularity, the position within
//!   [`Envelope::max_distance_m`] of the origin and the speed below [`Envelope::max_speed_mps`];
//! - every follower's sample, once computed, is checked by [`check_sample`] (in `muv sim` by
//!   [`Engine::step`](super::Engine::step), in `muv run` by the follower process, which says
//!   so in its step-done);
//! - [`Plant::advance`](super::Plant::advance) checks the thrust command it applies.
//!
//! The first failing check ends the run at that sample with a [`Divergence`].

use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, PI};

use muv_paper::control::FollowerSample;
use muv_paper::model::ModelError;

use crate::sample::StateSample;

/// The physical envelope every follower must stay in; leaving it ends the run as diverged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest distance from the origin of the NED frame, m (`scenario.max_distance_m`).
    pub max_distance_m: f64,
    /// Largest linear speed ‖ν₁‖ = ‖[u v w]‖, m/s (`scenario.max_speed_mps`).
    pub max_speed_mps: f64,
}

/// A number a run records, by the symbol of the CSV files, the report and the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// A vehicle's pose η.
    Eta,
    /// A vehicle's velocity ν.
    Nu,
    /// A vehicle's pose rate η̇ = J(η)ν.
    EtaDot,
    /// The disturbance f(t) the physics applies.
    Disturbance,
    /// The thrust command T the physics holds and applies.
    Command,
    /// A follower's formation error η̃.
    EtaTilde,
    /// A follower's velocity error ν̃.
    NuTilde,
    /// A follower's disturbance estimate f̂.
    FHat,
    /// A follower's adaptive gain γ̂.
    GammaHat,
    /// A follower's virtual control χ_c.
    ChiC,
    /// A follower's control law τ̄.
    TauBar,
    /// A follower's held command τ.
    Tau,
    /// A follower's thruster commands T = E⁺τ.
    Thrust,
}

impl Quantity {
    /// Every quantity, in the order of the codes.
    const ALL: [Quantity; 13] = [
        Quantity::Eta,
        Quantity::Nu,
        Quantity::EtaDot,
        Quantity::Disturbance,
        Quantity::Command,
        Quantity::EtaTilde,
        Quantity::NuTilde,
        Quantity::FHat,
        Quantity::GammaHat,
        Quantity::ChiC,
        Quantity::TauBar,
        Quantity::Tau,
        Quantity::Thrust,
    ];

    /// Its symbol, as in docs/model.md.
    pub fn symbol(self) -> &'static str {
        match self {
            Quantity::Eta => "η",
            Quantity::Nu => "ν",
            Quantity::EtaDot => "η̇",
            Quantity::Disturbance => "f",
            Quantity::Command => "the applied thrust command T",
            Quantity::EtaTilde => "η̃",
            Quantity::NuTilde => "ν̃",
            Quantity::FHat => "f̂",
            Quantity::GammaHat => "γ̂",
            Quantity::ChiC => "χ_c",
            Quantity::TauBar => "τ̄",
            Quantity::Tau => "τ",
            Quantity::Thrust => "T",
        }
    }

    /// A code ≥ 1 for a message between processes (0 means "nothing").
    pub fn code(self) -> u32 {
        Self::ALL.iter().position(|q| *q == self).map_or(0, |i| i as u32 + 1)
    }

    /// The quantity of a [`Quantity::code`].
    pub fn from_code(code: u32) -> Option<Self> {
        code.checked_sub(1).and_then(|i| Self::ALL.get(i as usize).copied())
    }
}

/// What left the model's domain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Departure {
    /// A number that is not finite (NaN or ±∞).
    NotFinite(Quantity),
    /// The pitch went through ±π/2 between two samples: the Euler angles passed their
    /// singularity, and what the model integrated there is not a motion.
    PitchCrossed {
        /// θ at the previous sample, rad.
        from_rad: f64,
        /// θ now, rad.
        to_rad: f64,
    },
    /// The pitch is at ±π/2 (|cos θ| below
    /// [`PITCH_SINGULARITY_COS`](muv_paper::model::PITCH_SINGULARITY_COS)), where T(η) is singular.
    PitchSingular {
        /// θ, rad.
        theta_rad: f64,
    },
    /// Farther from the origin than [`Envelope::max_distance_m`].
    TooFar {
        /// ‖[x y z]‖, m.
        distance_m: f64,
        /// The bound, m.
        limit_m: f64,
    },
    /// Faster than [`Envelope::max_speed_mps`].
    TooFast {
        /// ‖[u v w]‖, m/s.
        speed_mps: f64,
        /// The bound, m/s.
        limit_mps: f64,
    },
}

/// A number for a message: short, and never in a form a reader could take for more digits
/// than the check had.
fn num(x: f64) -> String {
    if x != 0.0 && !(1e-3..1e6).contains(&x.abs()) {
        format!("{x:.3e}")
    } else {
        let s = format!("{x:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

impl std::fmt::Display for Departure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Departure::NotFinite(q) => write!(f, "{} not finite", q.symbol()),
            Departure::PitchCrossed { from_rad, to_rad } => {
                write!(f, "pitch θ crossed ±π/2 (from {} to {} rad)", num(from_rad), num(to_rad))
            }
            Departure::PitchSingular { theta_rad } => {
                write!(f, "pitch θ = {} rad at the Euler-angle singularity ±π/2", num(theta_rad))
            }
            Departure::TooFar { distance_m, limit_m } => write!(
                f,
                "position {} m from the origin, beyond scenario.max_distance_m = {} m",
                num(distance_m),
                num(limit_m)
            ),
            Departure::TooFast { speed_mps, limit_mps } => {
                write!(f, "speed {} m/s, beyond scenario.max_speed_mps = {} m/s", num(speed_mps), num(limit_mps))
            }
        }
    }
}

/// Where and when a run diverged: the sample, the vehicle and what left the domain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Divergence {
    /// The sample k where the check failed.
    pub step: u64,
    /// t_k, s.
    pub at_s: f64,
    /// The vehicle (0 = the leader).
    pub follower: u32,
    /// What failed.
    pub what: Departure,
}

/// `follower 2: ν not finite at t = 4.81 s`.
impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {} at t = {} s", vehicle_name(self.follower), self.what, short_time(self.at_s))
    }
}

impl std::error::Error for Divergence {}

impl Divergence {
    /// The model's own refusal (the pitch singularity inside an RK4 stage) as a divergence.
    pub fn of_model(step: u64, at_s: f64, follower: u32, e: ModelError) -> Self {
        let ModelError::PitchSingular { theta } = e;
        Divergence { step, at_s, follower, what: Departure::PitchSingular { theta_rad: theta } }
    }
}

/// `follower 2`, or `leader` for vehicle 0.
pub fn vehicle_name(id: u32) -> String {
    if id == 0 { "leader".into() } else { format!("follower {id}") }
}

/// t_k for a message: k·dt to nine decimals (`4.81`, not `4.8100000000000005`).
pub fn short_time(t: f64) -> f64 {
    (t * 1e9).round() / 1e9
}

fn finite(x: &[f64]) -> bool {
    x.iter().all(|v| v.is_finite())
}

/// Which half-turn of pitch θ lies in: 0 for (−π/2, π/2), 1 for (π/2, 3π/2), … (angles are not
/// wrapped). NaN for NaN, which equals nothing.
fn pitch_branch(theta: f64) -> f64 {
    ((theta + FRAC_PI_2) / PI).floor()
}

/// Whether the pitch went from `from` to `to` without passing ±π/2 (or an odd multiple): false
/// for a crossing and for any NaN.
pub fn pitch_kept(from: f64, to: f64) -> bool {
    pitch_branch(from) == pitch_branch(to)
}

/// The check of one follower's pose and velocity, before anything is computed from them, with
/// θ of the previous sample (None at the first): finite, the pitch through no ±π/2, within the
/// envelope, in this order. A pitch *at* ±π/2 is the model's own refusal, which J(η) reports
/// from the sines and cosines it computes anyway ([`Divergence::of_model`]): not computed twice
/// in the per-sample loop.
pub fn check_pose(
    envelope: &Envelope,
    previous_theta: Option<f64>,
    eta: &[f64; 6],
    nu: &[f64; 6],
) -> Option<Departure> {
    if !finite(eta) {
        return Some(Departure::NotFinite(Quantity::Eta));
    }
    if !finite(nu) {
        return Some(Departure::NotFinite(Quantity::Nu));
    }
    let theta = eta[4];
    if let Some(from) = previous_theta
        && !pitch_kept(from, theta)
    {
        return Some(Departure::PitchCrossed { from_rad: from, to_rad: theta });
    }
    let distance = (eta[0] * eta[0] + eta[1] * eta[1] + eta[2] * eta[2]).sqrt();
    // η and ν are finite here, but a square can overflow: ∞ fails, and so would a NaN.
    if distance.is_nan() || distance > envelope.max_distance_m {
        return Some(Departure::TooFar { distance_m: distance, limit_m: envelope.max_distance_m });
    }
    let speed = (nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2]).sqrt();
    if speed.is_nan() || speed > envelope.max_speed_mps {
        return Some(Departure::TooFast { speed_mps: speed, limit_mps: envelope.max_speed_mps });
    }
    None
}

/// The check of a published state once complete: what [`check_pose`] does not cover, η̇ and f
/// (the leader's state, which the physics computes from a closed form, gets only this and the
/// finiteness of η and ν).
pub fn check_state(s: &StateSample) -> Option<Departure> {
    [
        (&s.eta, Quantity::Eta),
        (&s.nu, Quantity::Nu),
        (&s.eta_dot, Quantity::EtaDot),
        (&s.disturbance, Quantity::Disturbance),
    ]
    .into_iter()
    .find(|(x, _)| !finite(x.as_slice()))
    .map(|(_, q)| Departure::NotFinite(q))
}

/// The first quantity of a follower's sample that is not a finite number, in the order of the
/// columns of `follower-<i>.csv`; None when every number is finite.
pub fn check_sample(s: &FollowerSample) -> Option<Quantity> {
    let vectors: [(&[f64], Quantity); 8] = [
        (&s.eta_tilde, Quantity::EtaTilde),
        (&s.nu_tilde, Quantity::NuTilde),
        (&s.f_hat, Quantity::FHat),
        (std::slice::from_ref(&s.gamma_hat), Quantity::GammaHat),
        (&s.chi_c, Quantity::ChiC),
        (&s.tau_bar, Quantity::TauBar),
        (&s.tau, Quantity::Tau),
        (&s.thrust, Quantity::Thrust),
    ];
    vectors.into_iter().find(|(x, _)| !finite(x)).map(|(_, q)| q)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        for q in Quantity::ALL {
            assert_eq!(Quantity::from_code(q.code()), Some(q));
        }
        assert_eq!(Quantity::from_code(0), None);
        assert_eq!(Quantity::from_code(99), None);
    }

    #[test]
    fn pitch_crossings() {
        assert!(pitch_kept(0.1, 1.5));
        assert!(!pitch_kept(1.5, 1.67));
        assert!(!pitch_kept(-1.5, -1.7));
        assert!(pitch_kept(1.7, 3.0), "upside down, and staying so");
        assert!(!pitch_kept(0.1, f64::NAN), "NaN fails the check");
        assert!(!pitch_kept(f64::NAN, f64::NAN));
    }

    #[test]
    fn envelope() {
        let e = Envelope { max_distance_m: 10.0, max_speed_mps: 1.0 };
        let eta = [1.0, 2.0, 3.0, 0.1, 0.1, 0.1];
        assert_eq!(check_pose(&e, Some(0.1), &eta, &[0.5, 0.0, 0.0, 9.0, 9.0, 9.0]), None);
        assert!(matches!(
            check_pose(&e, None, &[11.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.0; 6]),
            Some(Departure::TooFar { .. })
        ));
        assert!(matches!(check_pose(&e, None, &eta, &[1.0, 1.0, 0.0, 0.0, 0.0, 0.0]), Some(Departure::TooFast { .. })));
        let nan = [f64::NAN; 6];
        assert_eq!(check_pose(&e, None, &eta, &nan), Some(Departure::NotFinite(Quantity::Nu)));
    }

    #[test]
    fn messages() {
        let d = Divergence { step: 481, at_s: 481.0 * 0.01, follower: 2, what: Departure::NotFinite(Quantity::Nu) };
        assert_eq!(d.to_string(), "follower 2: ν not finite at t = 4.81 s");
        let d = Divergence { what: Departure::TooFast { speed_mps: 738.0, limit_mps: 100.0 }, ..d };
        assert_eq!(d.to_string(), "follower 2: speed 738 m/s, beyond scenario.max_speed_mps = 100 m/s at t = 4.81 s");
    }
}
