//! The leader's reference trajectories (paper §4): a helix and a 3-D Dubins path.
//!
//! The leader is kinematic: η₀(t) and η̇₀(t) come from closed-form expressions, never from
//! integration, so every process evaluates exactly the same numbers at t_k = k·dt.
//! Both paths are written relative to their start: η₀(t) = η₀(0) + p(t) with p(0) = 0, so that
//! `eta0` of the scenario file places the path and the remaining fields shape it.

use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

use crate::math::Vector6;

/// The leader's path, as the `[leader]` table of a scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "trajectory", rename_all = "lowercase", deny_unknown_fields)]
pub enum Trajectory {
    /// Scenario 1: x = r sin(ωt), y = r cos(ωt), z = c t (about the start point), ψ = −ωt,
    /// φ = θ = 0. ψ is the heading of the path's velocity, so the leader moves nose first.
    Helix {
        /// η₀(0), the start pose [x y z φ θ ψ], m and rad (NED).
        eta0: [f64; 6],
        /// Helix radius r, m.
        radius: f64,
        /// Angular rate ω, rad/s (paper: 0.02π).
        angular_rate: f64,
        /// Climb rate c along +z (down in NED), m/s (paper: 0.3).
        climb_rate: f64,
    },
    /// Scenario 2: six segments of `segment_s` each: a straight descent, a straight level leg,
    /// a half-circle turn left, a straight leg back, a half-circle turn right and a last
    /// straight leg, at the paper's constant speeds. η̇₀ jumps at the segment boundaries (the
    /// paper's thrust pulses at 25, 50, 75, 100, 125 s); η₀ is continuous.
    Dubins {
        /// η₀(0), the start pose [x y z φ θ ψ], m and rad (NED).
        eta0: [f64; 6],
        /// Duration of each of the six segments, s (paper: 25).
        segment_s: f64,
        /// Speed along the straight legs, m/s (paper: 0.6).
        speed: f64,
        /// Radius of the two half-circle turns, m (paper: 7); each turn takes one segment,
        /// at yaw rate π/segment_s (paper: 0.04π).
        turn_radius: f64,
        /// Rate of descent during the first segment, m/s (paper: 0.6).
        climb_rate: f64,
    },
}

impl Trajectory {
    /// The leader's pose η₀(t) and its time derivative η̇₀(t) at time `t` (s).
    pub fn at(&self, t: f64) -> (Vector6, Vector6) {
        match *self {
            Trajectory::Helix { eta0, radius, angular_rate: w, climb_rate } => {
                let (s, c) = (w * t).sin_cos();
                let p = Vector6::new(radius * s, radius * c - radius, climb_rate * t, 0.0, 0.0, -w * t);
                let v = Vector6::new(radius * w * c, -radius * w * s, climb_rate, 0.0, 0.0, -w);
                (Vector6::from(eta0) + p, v)
            }
            Trajectory::Dubins { eta0, segment_s: seg, speed: v, turn_radius: r, climb_rate } => {
                let (p, dp) = dubins(t, seg, v, r, climb_rate);
                (Vector6::from(eta0) + p, dp)
            }
        }
    }

    /// The start pose η₀(0) of the scenario file.
    pub fn eta0(&self) -> [f64; 6] {
        match self {
            Trajectory::Helix { eta0, .. } | Trajectory::Dubins { eta0, .. } => *eta0,
        }
    }

    /// Times where η̇₀ jumps (segment boundaries), s; none for the helix.
    pub fn switch_times(&self) -> Vec<f64> {
        match *self {
            Trajectory::Helix { .. } => Vec::new(),
            Trajectory::Dubins { segment_s, .. } => (1..6).map(|i| i as f64 * segment_s).collect(),
        }
    }

    /// The name used in reports.
    pub fn kind(&self) -> &'static str {
        match self {
            Trajectory::Helix { .. } => "helix",
            Trajectory::Dubins { .. } => "dubins",
        }
    }
}

/// p(t), ṗ(t) of the Dubins path about its start. Segment i covers [i·seg, (i+1)·seg); before
/// 0 the first and after 6·seg the last formula goes on.
fn dubins(t: f64, seg: f64, v: f64, r: f64, climb: f64) -> (Vector6, Vector6) {
    let w = PI / seg;
    let leg = v * seg;
    let index = if t < seg { 0 } else { ((t / seg).floor() as i64).min(5) };
    let tau = t - index as f64 * seg;
    let depth = if index == 0 { climb * t } else { climb * seg };
    let dz = if index == 0 { climb } else { 0.0 };
    let (s, c) = (w * tau).sin_cos();
    // (x, y, ψ) and their rates, per segment (docs/model.md §7 with the start moved to 0).
    let (x, y, psi, dx, dy, dpsi) = match index {
        0 => (v * t, 0.0, 0.0, v, 0.0, 0.0),
        1 => (v * tau + leg, 0.0, 0.0, v, 0.0, 0.0),
        2 => (r * s + 2.0 * leg, r - r * c, w * tau, r * w * c, r * w * s, w),
        3 => (-v * tau + 2.0 * leg, 2.0 * r, PI, -v, 0.0, 0.0),
        4 => (-r * s + leg, 3.0 * r - r * c, PI - w * tau, -r * w * c, r * w * s, -w),
        _ => (v * tau + leg, 4.0 * r, 0.0, v, 0.0, 0.0),
    };
    (Vector6::new(x, y, depth, 0.0, 0.0, psi), Vector6::new(dx, dy, dz, 0.0, 0.0, dpsi))
}
