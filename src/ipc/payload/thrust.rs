//! [`ThrustMsg`]: one follower's event-triggered command, follower → physics and monitor.

use iceoryx2::prelude::ZeroCopySend;

use muv_fleet::wire;

/// A thrust command of one follower, published only when its trigger fires (event), so that
/// the number of samples on a thrust service is the real communication load.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[repr(C)]
#[type_name("muv::Thrust/v1")]
pub struct ThrustMsg {
    /// Step k at which the event fired; the command is applied from this step on and held.
    pub step: u64,
    /// Simulated time t_k, s of the event.
    pub t: f64,
    /// Follower id (1..=n).
    pub id: u32,
    /// Explicit padding so the layout has no hidden bytes; always 0.
    pub _pad: u32,
    /// Event number of this follower, 1 for the first, contiguous: a gap proves a lost message.
    pub seq: u64,
    /// Generalised force τ = [X, Y, Z, K, M, N] in the body frame: forces in N, moments in N·m.
    pub tau: [f64; 6],
    /// Per-thruster forces T = E⁺·τ after clamping, N, thruster order of the vehicle file.
    pub thrust: [f64; 8],
}

impl ThrustMsg {
    /// Size on the wire, bytes, for the communication-load report.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// A command with the padding zeroed.
    pub fn new(step: u64, t: f64, id: u32, seq: u64, tau: [f64; 6], thrust: [f64; 8]) -> Self {
        Self { step, t, id, _pad: 0, seq, tau, thrust }
    }
}

// The layout is part of the `/v1` type name: changing it must change the name, and the size is
// the one `muv sim` counts in its communication tables.
const _: () = assert!(ThrustMsg::SIZE == wire::THRUST_BYTES);
