//! [`StateMsg`]: the state of one vehicle at one step, physics → everyone.

use iceoryx2::prelude::ZeroCopySend;

use muv_fleet::wire;

/// The state of one vehicle at one step, published by the physics for every vehicle (the
/// leader included) once per step. Units SI; angles in radians.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[repr(C)]
#[type_name("muv::State/v1")]
pub struct StateMsg {
    /// Step index k (t = k·dt); the follower takes the step from here, not from the wake-up.
    pub step: u64,
    /// Simulated time t_k, s.
    pub t: f64,
    /// Vehicle id: 0 = leader, 1..=n followers.
    pub id: u32,
    /// 1 while the vehicle's controller is alive, 0 once the physics marked it dead (its state
    /// keeps being published so neighbours can drop it from their error sum).
    pub alive: u32,
    /// Pose η = [x, y, z, φ, θ, ψ] in the NED earth frame: position in m, Euler angles in rad.
    pub eta: [f64; 6],
    /// Velocity ν = [u, v, w, p, q, r] in the body frame: linear [m/s], angular [rad/s].
    pub nu: [f64; 6],
    /// η̇ = J(η)·ν, the pose rate in the NED frame: [m/s] and [rad/s].
    pub eta_dot: [f64; 6],
}

impl StateMsg {
    /// Size on the wire, bytes, for the communication-load report.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// Whether the vehicle's controller is alive.
    pub fn is_alive(&self) -> bool {
        self.alive != 0
    }
}

// The layout is part of the `/v1` type name: changing it must change the name, and the size is
// the one `muv sim` counts in its communication tables.
const _: () = assert!(StateMsg::SIZE == wire::STATE_BYTES);
