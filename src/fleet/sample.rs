//! One vehicle's state of one sample: what the physics publishes, the links carry and the
//! followers read. Below the links and the engine, which both speak of it.

use serde::{Deserialize, Serialize};

use muv_paper::control::NeighbourState;

/// A vehicle's state at t_k as the physics publishes it (and logs it, with the true
/// disturbance that only the physics knows).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StateSample {
    /// Sample index k (t = k·dt).
    pub step: u64,
    /// Vehicle id (0 = leader).
    pub id: u32,
    /// False once the follower's process is known dead.
    pub alive: bool,
    /// η, NED, [m m m rad rad rad].
    pub eta: [f64; 6],
    /// ν, body, [m/s m/s m/s rad/s rad/s rad/s].
    pub nu: [f64; 6],
    /// η̇ = J(η)ν (the leader's: the path's derivative), NED.
    pub eta_dot: [f64; 6],
    /// The true disturbance f(t_k), body frame, [N … N·m] (0 for the leader).
    pub disturbance: [f64; 6],
}

impl StateSample {
    /// What a follower reads of this vehicle.
    pub fn as_neighbour(&self) -> NeighbourState {
        NeighbourState { eta: self.eta.into(), eta_dot: self.eta_dot.into(), alive: self.alive }
    }
}
