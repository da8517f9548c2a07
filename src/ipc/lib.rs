//! The shared-memory layer of the multi-process runtime: iceoryx2 payload types, run identity,
//! service names and settings, the lockstep wake-up and the cleanup of what a run leaves behind.
//!
//! Nothing numeric lives here. The physics, follower and monitor processes all call the same
//! functions of this module, so that every process of a run opens every service with identical
//! settings (iceoryx2 treats the settings of an open as minimum requirements, and the first
//! process to create a service fixes them for the whole run).
//!
//! # Lockstep wake-up
//!
//! Data travels on publish-subscribe services; a wake-up only says "look now", in two
//! directions:
//!
//! * physics → followers: "the states of step k are published". A follower never trusts the
//!   wake-up for the step number: it reads the `step` of its own [`StateMsg`], so a lost,
//!   duplicated or spurious wake-up cannot desynchronise it.
//! * followers → physics: `muv/<run>/step-done` ([`StepDoneMsg`] samples), "I am done with step
//!   k". The physics waits with a deadline ([`PhysicsLockstep::wait_step_done`]) and counts the
//!   samples, not the wake-ups.
//!
//! How a process is woken is a [`Wakeup`] mechanism, the same for every process of a run:
//!
//! * [`Wakeup::Futex`] (the default): futex words in a page every process of the run maps
//!   ([`FutexPage`], `futex.rs`): one `FUTEX_WAKE` wakes every follower, a wait is one
//!   `FUTEX_WAIT`, and only the follower whose step-done completes the count the physics waits
//!   for wakes it. About 8 system calls a sample at N = 4 (BENCHMARKS.md §4).
//! * [`Wakeup::Sockets`]: iceoryx2 0.10's Event services `muv/<run>/step-ready` and
//!   `muv/<run>/step-done`, Unix datagram sockets underneath (7 system calls per blocking
//!   wait; ≈ 43 a sample at N = 4). The mechanism before the futex page, kept to measure against.
//!
//! Every wait blocks in the kernel with the time that is *left* until a deadline, spins only
//! if asked (`WakeupConfig::spin`), and returns on the deadline whatever happened (a
//! SIGSTOPped process stays `Alive` forever, so liveness alone must never end a wait).
//!
//! Start-up cannot hang on a lost hello: a follower announces itself with a [`StepDoneMsg`]
//! whose step is [`HELLO_STEP`] and repeats it every [`HELLO_RESEND`] until it sees the first
//! state; the physics waits for the hellos of all followers with [`HELLO_STEP`] as the step.
//! Whichever process comes first, a hello sent before the physics' subscriber existed is simply
//! sent again.
//!
//! # Cleanup
//!
//! Every run gets its own iceoryx2 prefix ([`RunId`]) and its own root directory
//! `/tmp/iceoryx2/<prefix>/`, so that parallel runs (and `cargo test`'s parallel tests) never
//! share a file, and [`remove_run_files`] can delete a whole run, the one 16-byte
//! `…global_mgmt` segment iceoryx2 leaves in `/dev/shm` even after a clean shutdown included.
//!
//! # Files
//!
//! - `payload/`: the payloads, one file each: [`StateMsg`], [`ThrustMsg`], [`StepDoneMsg`]
//!   (with [`HELLO_STEP`]), [`ControlMsg`] (with [`ControlKind`]), [`DeliveryMsg`], [`DiagnosisMsg`].
//! - `run_id.rs`: [`RunId`], the prefix of a run, with the iceoryx2 configuration and root
//!   directory it gives every process of the run; [`ROOT_BASE`], [`SHM_DIR`], [`RUN_ENV`].
//! - `node.rs`: [`Role`] and [`create_node`], one node per process, named by its role.
//! - `service.rs`: the service names (`muv/<run>/…`) and one `open_*` per service with its
//!   settings; the event ids of [`wake`]; [`Services`], what a process holds open.
//! - `port.rs`: ports whose creation takes over a dead predecessor's slot (`create_*`),
//!   [`publish`], [`receive_latest`].
//! - `lockstep.rs`: [`Wakeup`], [`WakeupConfig`], [`Wake`], [`PhysicsLockstep`],
//!   [`FollowerLockstep`], [`SpuriousWaker`], [`HELLO_RESEND`].
//! - `futex.rs`: [`FutexPage`], the run's page of futex words (`/dev/shm/<prefix>lockstep.futex`).
//! - `cleanup.rs`: dead nodes, liveness ([`node_alive`], [`live_nodes`]), the files of a run
//!   ([`run_files`], [`remove_run_files`]).
//! - `error.rs`: [`IpcError`].
//!
//! The files are private and every item is re-exported here: its path is `crate::Item`
//! whichever file holds it.

#![warn(missing_docs)]

mod cleanup;
mod error;
mod futex;
mod lockstep;
mod node;
mod payload;
mod port;
mod run_id;
mod service;

pub use cleanup::{
    DeadNode, cleanup_dead_nodes, live_nodes, node_alive, remove_ended_run_files, remove_run_files, run_files,
};
pub use error::{IpcError, Result};
pub use futex::{Announced, FutexPage, Seen};
pub use lockstep::{FollowerLockstep, HELLO_RESEND, PhysicsLockstep, SpuriousWaker, Wake, Wakeup, WakeupConfig};
pub use node::{IpcNode, IpcService, Role, create_node};
pub use payload::{
    ControlKind, ControlMsg, DeliveryMsg, DiagnosisMsg, HELLO_STEP, PROTOCOL_VERSION, StateMsg, StepDoneMsg, ThrustMsg,
};
pub use port::{
    IpcListener, IpcNotifier, Pub, RECLAIM_TIMEOUT, Sub, create_listener, create_notifier, create_publisher,
    create_slice_publisher, create_subscriber, publish, publish_slice, receive_latest, receive_latest_slice,
};
pub use run_id::{MAX_PREFIX_LEN, ROOT_BASE, RUN_ENV, RunId, SHM_DIR, config_for};
pub use service::{
    DELIVERY_BUFFER_PER_EDGE, DIAGNOSIS_BUFFER, EventService, PubSubService, Services, THRUST_BUFFER, control_service,
    delivery_buffer, delivery_service, diagnosis_service, fleet_len, fleet_state_service, open_control, open_delivery,
    open_diagnosis, open_fleet_state, open_step_done, open_step_done_event, open_step_ready_event, open_thrust,
    step_done_service, step_ready_service, thrust_service, wake,
};
