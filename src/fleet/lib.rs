//! The fleet: what a scenario file describes and how the whole formation advances.
//!
//! Above [`muv_paper`] (the numerics of one vehicle and one follower), below the outputs and
//! the processes: nothing here writes a file, opens a shared-memory service or reads a flag.
//!
//! - [`scenario`]: the scenario and vehicle files (validated once; every error names the file,
//!   the field and the reason) and `--set` overrides.
//! - [`engine`]: the plant (the physics' side of a sample) and the one-process engine of
//!   `muv sim`, with the divergence checks of every sample.
//! - [`fault`]: kills, restarts and stalls as data, applied at a sample.
//! - [`generate`]: fleets generated from a graph (`muv gen`).
//! - [`link`]: the acoustic links between vehicles: broadcast policy, loss, delay, bit rate.
//! - [`bounds`]: the constants of the paper's proofs for a scenario's gains.
//! - [`wire`]: the bytes of a state and of a command, which both runtimes count.

#![warn(missing_docs)]

pub mod bounds;
pub mod engine;
pub mod fault;
pub mod generate;
pub mod link;
pub mod sample;
pub mod scenario;
pub mod wire;
