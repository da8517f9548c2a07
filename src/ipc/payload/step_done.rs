//! [`StepDoneMsg`]: "follower i is done with step k", follower → physics; also the start-up
//! hello ([`HELLO_STEP`]).

use iceoryx2::prelude::ZeroCopySend;

/// "Follower `id` is done with step `step`", sent every step (and as hello at start-up with
/// [`HELLO_STEP`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, serde::Serialize, serde::Deserialize)]
#[repr(C)]
#[type_name("muv::StepDone/v2")]
pub struct StepDoneMsg {
    /// Step k the follower has finished, or [`HELLO_STEP`] before its first step.
    pub step: u64,
    /// Follower id (1..=n).
    pub id: u32,
    /// Thrust events (the last `seq`) the follower has sent so far, for cross-checking.
    pub events: u32,
    /// 0, or the [`Quantity::code`](muv_fleet::engine::Quantity::code) of the first number of the
    /// follower's sample of `step` that is not finite: the physics ends the run there as
    /// diverged, as `muv sim` does (docs/model.md §5).
    pub diverged: u32,
    /// The follower protocol the sender speaks ([`PROTOCOL_VERSION`]): the physics refuses a
    /// follower of another version at its hello, naming both (docs/protocol.md).
    pub protocol: u32,
}

impl StepDoneMsg {
    /// Size on the wire, bytes.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// A step-done of a follower whose sample is finite, of this muv's protocol.
    pub fn new(step: u64, id: u32, events: u32) -> Self {
        Self { step, id, events, diverged: 0, protocol: PROTOCOL_VERSION }
    }

    /// Whether this is a start-up hello rather than the end of a step.
    pub fn is_hello(&self) -> bool {
        self.step == HELLO_STEP
    }
}

// The layout is part of the `/v2` type name: changing it must change the name.
const _: () = assert!(StepDoneMsg::SIZE == 24);

/// The version of the follower protocol (docs/protocol.md): the services, their payloads and
/// the lockstep handshake a follower process must keep. Every follower sends it in every
/// step-done; a change a follower of the previous version could not keep raises it.
pub const PROTOCOL_VERSION: u32 = 2;

/// The `step` of a start-up hello: larger than any real step, so it is never mistaken for one.
pub const HELLO_STEP: u64 = u64::MAX;
