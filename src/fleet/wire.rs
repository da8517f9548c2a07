//! The size of what a run sends, in bytes: one vehicle's state per sample and one follower's
//! command per event. `muv run` moves exactly these (the payloads of the shared-memory layer
//! assert their sizes against these constants at compile time); `muv sim` moves nothing but
//! counts the same bytes, so that the communication tables of both runtimes agree.

/// One vehicle's state of one sample (`muv::State/v1`: step, t, id, alive, η, ν, η̇), bytes.
pub const STATE_BYTES: usize = 168;

/// One follower's thrust command (`muv::Thrust/v1`: step, t, id, seq, τ, the eight thruster
/// forces), bytes.
pub const THRUST_BYTES: usize = 144;
