//! Tests that start real processes on iceoryx2: the multi-process runtime (`muv run`), faults of
//! real processes (kills, restarts, stalls, a killed launcher) and the shared-memory layer.
//! They take `common::serial()` where they start a fleet: a 2-core machine runs one at a time.

#[path = "../common/mod.rs"]
mod common;
mod cpus;
mod external;
#[cfg(feature = "foxglove")]
mod foxglove;
#[cfg(feature = "hosts")]
mod hosts;
#[cfg(feature = "hosts")]
mod hosts_trust;
mod ipc;
mod links;
mod pack;
mod process_faults;
mod replay;
mod runtime;
mod thrusters;
mod wakeups;
