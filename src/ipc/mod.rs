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
//! Data travels on publish-subscribe services, wake-ups on two Event services:
//!
//! * `muv/<run>/step-ready` (event): physics → followers and monitor, "the states of step k are
//!   published". A follower never trusts the wake-up for the step number: it reads the `step`
//!   of its own [`StateMsg`], so a lost, duplicated or spurious wake-up cannot desynchronise it.
//! * `muv/<run>/step-done` (publish-subscribe [`StepDoneMsg`] + event of the same name):
//!   follower → physics, "I am done with step k". The physics waits with a deadline
//!   ([`PhysicsLockstep::wait_step_done`]) and counts the samples, not the wake-ups.
//!
//! Every wait blocks in the kernel ([`Listener::timed_wait`]) with the time that is *left*
//! until a deadline, never spins, and returns on the deadline whatever happened (a SIGSTOPped
//! process stays `Alive` forever, so liveness alone must never end a wait).
//!
//! The wake-up study (`cargo bench --bench transport -- --transport all`, BENCHMARKS.md
//! §3.1.1) measured the alternatives on the 2-core machine (4 followers): a WaitSet on either
//! side, one wake-up service per follower, waits without timeout, and only the last follower waking the physics all land within ±5 µs of this design (p50 ≈ 50–60 µs
//! on a quiet machine, 60–70 µs beside a compiler), well inside the run-to-run noise: the cost
//! is the n+1 process wake-ups per step (Unix-socket event, context switch, and on an idle vCPU
//! a VM exit), not the waiting API. So the simplest one is kept.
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

use std::fmt;
use std::path::{Path as StdPath, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::config::Config;
use iceoryx2::node::{NodeView, node_name::NodeName};
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::{
    CallbackProgression, EventId, FileName, Node, NodeBuilder, NodeState, PortFactory, SemanticString, ServiceName,
    SignalHandlingMode, ZeroCopySend,
};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe};

/// The iceoryx2 service flavour of every process of a run: inter-process, single-threaded ports.
pub type IpcService = iceoryx2::service::ipc::Service;
/// A node of a run.
pub type IpcNode = Node<IpcService>;
/// A publish-subscribe service of a run, carrying payload `T`.
pub type PubSubService<T> = publish_subscribe::PortFactory<IpcService, T, ()>;
/// An Event service of a run.
pub type EventService = event_factory::PortFactory<IpcService>;
/// A publisher of payload `T`.
pub type Pub<T> = Publisher<IpcService, T, ()>;
/// A subscriber of payload `T`.
pub type Sub<T> = Subscriber<IpcService, T, ()>;
/// A listener of an Event service.
pub type IpcListener = Listener<IpcService>;
/// A notifier of an Event service.
pub type IpcNotifier = Notifier<IpcService>;

/// Errors of the shared-memory layer. The iceoryx2 error is kept as the source and the message
/// names the service or node concerned, so that a failing process says what it was doing.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The run prefix would make iceoryx2 file names invalid or ambiguous.
    #[error("invalid run prefix {prefix:?}: {reason}")]
    InvalidPrefix {
        /// The rejected prefix.
        prefix: String,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// A service, node or path name was refused by iceoryx2.
    #[error("invalid iceoryx2 name {name:?}: {reason}")]
    InvalidName {
        /// The rejected name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// An iceoryx2 call failed.
    #[error("{what}: {source}")]
    Iceoryx {
        /// What was being done, with the service or node name.
        what: String,
        /// The iceoryx2 error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// A file-system operation of the cleanup failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// The operation.
        op: &'static str,
        /// The path concerned.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A blocking wait was interrupted by a signal (SIGINT/SIGTERM caught by the process):
    /// the caller should look at its stop flag.
    #[error("wait interrupted by a signal")]
    Interrupted,
    /// Files of a run were about to be removed while some of its nodes are still alive.
    #[error("run {prefix:?} still has live nodes {names:?}; not removing its files")]
    RunStillAlive {
        /// The run prefix.
        prefix: String,
        /// The names of the live nodes.
        names: Vec<String>,
    },
}

/// Result of this module.
pub type Result<T, E = IpcError> = std::result::Result<T, E>;

fn ice<E>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError
where
    E: std::error::Error + Send + Sync + 'static,
{
    let what = what.into();
    move |source| IpcError::Iceoryx { what, source: Box::new(source) }
}

// ---------------------------------------------------------------------------------------------
// Payloads
// ---------------------------------------------------------------------------------------------

/// The state of one vehicle at one step, published by the physics for every vehicle (the
/// leader included) once per step. Units SI; angles in radians.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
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

/// A thrust command of one follower, published only when its trigger fires (event), so that
/// the number of samples on a thrust service is the real communication load.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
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

/// "Follower `id` is done with step `step`", sent every step (and as hello at start-up with
/// [`HELLO_STEP`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("muv::StepDone/v2")]
pub struct StepDoneMsg {
    /// Step k the follower has finished, or [`HELLO_STEP`] before its first step.
    pub step: u64,
    /// Follower id (1..=n).
    pub id: u32,
    /// Thrust events (the last `seq`) the follower has sent so far, for cross-checking.
    pub events: u32,
    /// 0, or the [`Quantity::code`](crate::fleet::engine::Quantity::code) of the first number of the
    /// follower's sample of `step` that is not finite: the physics ends the run there as
    /// diverged, as `muv sim` does (docs/model.md §5).
    pub diverged: u32,
    /// Explicit padding so the layout has no hidden bytes; always 0.
    pub _pad: u32,
}

/// Run control from the launcher or the physics to all processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("muv::Control/v1")]
pub struct ControlMsg {
    /// [`ControlKind`] as u32: 1 = start, 2 = stop, 3 = physics gone.
    pub kind: u32,
    /// Explicit padding so the layout has no hidden bytes; always 0.
    pub _pad: u32,
    /// Step the message refers to (first step for start, last step for stop).
    pub step: u64,
    /// Hash of the resolved scenario, so that a process started with another configuration
    /// refuses to join.
    pub config_hash: u64,
}

/// The kinds of [`ControlMsg`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ControlKind {
    /// The run starts (or started) at `step`.
    Start = 1,
    /// The run ends after `step`; processes shut down cleanly.
    Stop = 2,
    /// The physics is gone (sent by whoever detects it); followers shut down.
    PhysicsGone = 3,
}

impl ControlKind {
    /// Decodes the `kind` field; `None` for a value no version of this program sends.
    pub fn from_u32(kind: u32) -> Option<Self> {
        match kind {
            1 => Some(Self::Start),
            2 => Some(Self::Stop),
            3 => Some(Self::PhysicsGone),
            _ => None,
        }
    }
}

impl StateMsg {
    /// Size on the wire, bytes, for the communication-load report.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// Whether the vehicle's controller is alive.
    pub fn is_alive(&self) -> bool {
        self.alive != 0
    }
}

impl ThrustMsg {
    /// Size on the wire, bytes, for the communication-load report.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// A command with the padding zeroed.
    pub fn new(step: u64, t: f64, id: u32, seq: u64, tau: [f64; 6], thrust: [f64; 8]) -> Self {
        Self { step, t, id, _pad: 0, seq, tau, thrust }
    }
}

impl StepDoneMsg {
    /// Size on the wire, bytes.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// A step-done of a follower whose sample is finite, the padding zeroed.
    pub fn new(step: u64, id: u32, events: u32) -> Self {
        Self { step, id, events, diverged: 0, _pad: 0 }
    }

    /// Whether this is a start-up hello rather than the end of a step.
    pub fn is_hello(&self) -> bool {
        self.step == HELLO_STEP
    }
}

impl ControlMsg {
    /// Size on the wire, bytes.
    pub const SIZE: usize = std::mem::size_of::<Self>();

    /// A control message with the padding zeroed.
    pub fn new(kind: ControlKind, step: u64, config_hash: u64) -> Self {
        Self { kind: kind as u32, _pad: 0, step, config_hash }
    }

    /// The decoded kind, `None` if unknown.
    pub fn kind(&self) -> Option<ControlKind> {
        ControlKind::from_u32(self.kind)
    }
}

// The layouts are part of the `/v1` type names: changing one must change the name.
const _: () = assert!(StateMsg::SIZE == 168);
const _: () = assert!(ThrustMsg::SIZE == 144);
const _: () = assert!(StepDoneMsg::SIZE == 24);
const _: () = assert!(ControlMsg::SIZE == 24);

/// The `step` of a start-up hello: larger than any real step, so it is never mistaken for one.
pub const HELLO_STEP: u64 = u64::MAX;

/// How often a follower repeats its hello until it sees the first state. Short against a
/// human but long against a step, so the repeats cost nothing measurable.
pub const HELLO_RESEND: Duration = Duration::from_millis(20);

// ---------------------------------------------------------------------------------------------
// Run identity and configuration
// ---------------------------------------------------------------------------------------------

/// Where every run gets its own root directory. Kept short on purpose: iceoryx2 puts its
/// Unix-domain event sockets under the root path, and `sun_path` holds only 107 bytes.
pub const ROOT_BASE: &str = "/tmp/iceoryx2";

/// Where POSIX shared memory appears on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The environment variable a launcher uses to hand the run prefix to its children.
pub const RUN_ENV: &str = "MUV_RUN";

/// Longest accepted prefix: an event socket is `/tmp/iceoryx2/<prefix>/<prefix><port id>.event`
/// with a port id of up to 39 digits, i.e. 2·len + 60 bytes, and `sun_path` holds 107.
pub const MAX_PREFIX_LEN: usize = 22;

/// The identity of one run: its iceoryx2 prefix. Every file of the run starts with it and lives
/// under [`RunId::root_dir`], and service names embed it.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// A fresh prefix `muv<pid>_<µs>_` (both base 36), unique on this machine: the pid
    /// separates concurrent processes, a per-process strictly increasing microsecond clock
    /// separates the runs of one process (parallel tests) and later reuses of the pid.
    pub fn generate() -> Self {
        static LAST: AtomicU64 = AtomicU64::new(0);
        let now = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0);
        let mut prev = LAST.load(Ordering::Relaxed);
        let stamp = loop {
            let next = now.max(prev + 1);
            match LAST.compare_exchange_weak(prev, next, Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => break next,
                Err(p) => prev = p,
            }
        };
        let pid = u64::from(std::process::id());
        Self(format!("muv{}_{}_", base36(pid), base36(stamp)))
    }

    /// Accepts a prefix handed over by a launcher (see [`RUN_ENV`]). Only `[A-Za-z0-9_-]`,
    /// 4..=[`MAX_PREFIX_LEN`] characters: the prefix becomes part of file names and of a
    /// directory name, and [`remove_run_files`] deletes everything that starts with it, so an
    /// empty or short prefix could match other programs' files.
    pub fn parse(prefix: &str) -> Result<Self> {
        let bad = |reason| IpcError::InvalidPrefix { prefix: prefix.to_owned(), reason };
        if prefix.len() < 4 {
            return Err(bad("shorter than 4 characters"));
        }
        if prefix.len() > MAX_PREFIX_LEN {
            return Err(bad("longer than 22 characters (socket paths are limited)"));
        }
        if !prefix.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-') {
            return Err(bad("only ASCII letters, digits, '_' and '-' are allowed"));
        }
        if prefix == "iox2_" {
            return Err(bad("is iceoryx2's default prefix"));
        }
        Ok(Self(prefix.to_owned()))
    }

    /// The run of a process started by a launcher: [`RUN_ENV`] if set, `None` otherwise.
    pub fn from_env() -> Result<Option<Self>> {
        match std::env::var(RUN_ENV) {
            Ok(v) => Self::parse(&v).map(Some),
            Err(_) => Ok(None),
        }
    }

    /// The iceoryx2 prefix, e.g. `muv1a2_lx0q3k1_`.
    pub fn prefix(&self) -> &str {
        &self.0
    }

    /// The run as it appears in service names: the prefix without its trailing `_`.
    pub fn name(&self) -> &str {
        self.0.trim_end_matches('_')
    }

    /// The run's own iceoryx2 root directory, `/tmp/iceoryx2/<prefix>`.
    pub fn root_dir(&self) -> PathBuf {
        StdPath::new(ROOT_BASE).join(&self.0)
    }

    /// The iceoryx2 configuration every process of this run must use.
    pub fn config(&self) -> Result<Config> {
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(self.0.as_bytes())
            .map_err(|e| IpcError::InvalidName { name: self.0.clone(), reason: format!("{e:?}") })?;
        let root = format!("{}/{}/", ROOT_BASE, self.0);
        let root_path = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| IpcError::InvalidName { name: root.clone(), reason: format!("{e:?}") })?;
        cfg.global.set_root_path(&root_path);
        // A new node (a restarted follower) frees the slots of its dead predecessor, and a node
        // going away cleans up after the dead ones, so a run does not rely on one process alone.
        cfg.global.node.cleanup_dead_nodes_on_creation = true;
        cfg.global.node.cleanup_dead_nodes_on_destruction = true;
        Ok(cfg)
    }

    /// The run a configuration belongs to, read back from its prefix.
    pub fn of_config(cfg: &Config) -> Result<Self> {
        let prefix = String::from_utf8_lossy(cfg.global.prefix.as_bytes()).into_owned();
        Self::parse(&prefix)
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).unwrap_or_default()
}

/// The iceoryx2 configuration of run `run` (its prefix): the one function every process of a
/// run goes through, so that all of them see the same files.
pub fn config_for(run: &str) -> Result<Config> {
    RunId::parse(run)?.config()
}

/// The roles a process of a run can have; the node name says which, so that liveness checks
/// and cleanup reports speak of "follower-2" rather than of a 128-bit node id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// `muv run`, which spawns and supervises the others.
    Launcher,
    /// The physics server, owner of the vehicle states.
    Physics,
    /// The controller of follower `id`.
    Follower(u32),
    /// The communication monitor.
    Monitor,
}

impl Role {
    /// The node name of this role: `launcher`, `physics`, `follower-<id>`, `monitor`.
    pub fn node_name(&self) -> String {
        match self {
            Role::Launcher => "launcher".to_owned(),
            Role::Physics => "physics".to_owned(),
            Role::Follower(id) => format!("follower-{id}"),
            Role::Monitor => "monitor".to_owned(),
        }
    }
}

/// Creates the node of a process of the run `cfg` belongs to. Signal handling is left to the
/// process (ctrlc): iceoryx2's own handler is installed only lazily (pitfall 6), and a caught
/// signal makes a blocking wait return [`IpcError::Interrupted`] instead of killing the
/// process with its files.
pub fn create_node(cfg: &Config, role: Role) -> Result<IpcNode> {
    let name = role.node_name();
    let node_name =
        NodeName::new(&name).map_err(|e| IpcError::InvalidName { name: name.clone(), reason: format!("{e:?}") })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<IpcService>()
        .map_err(ice(format!("create node {name}")))
}

// ---------------------------------------------------------------------------------------------
// Service names
// ---------------------------------------------------------------------------------------------

/// `muv/<run>/vehicle/<id>/state`: the state of vehicle `id` (0 = leader).
pub fn state_service(run: &RunId, id: u32) -> String {
    format!("muv/{}/vehicle/{id}/state", run.name())
}

/// `muv/<run>/vehicle/<id>/thrust`: the event-triggered commands of follower `id`.
pub fn thrust_service(run: &RunId, id: u32) -> String {
    format!("muv/{}/vehicle/{id}/thrust", run.name())
}

/// `muv/<run>/step-done`: the step-done samples of all followers (publish-subscribe), and the
/// Event service of the same name that wakes the physics up.
pub fn step_done_service(run: &RunId) -> String {
    format!("muv/{}/step-done", run.name())
}

/// `muv/<run>/step-ready`: the Event service by which the physics wakes the followers up.
pub fn step_ready_service(run: &RunId) -> String {
    format!("muv/{}/step-ready", run.name())
}

/// `muv/<run>/control`: start, stop, physics gone.
pub fn control_service(run: &RunId) -> String {
    format!("muv/{}/control", run.name())
}

fn service_name(name: &str) -> Result<ServiceName> {
    ServiceName::new(name).map_err(|e| IpcError::InvalidName { name: name.to_owned(), reason: format!("{e:?}") })
}

// ---------------------------------------------------------------------------------------------
// Services: one function each, identical settings from every process
// ---------------------------------------------------------------------------------------------

/// Event ids on `step-ready`.
pub mod wake {
    use iceoryx2::prelude::EventId;
    /// The states of a new step are published.
    pub const STEP: EventId = EventId::new(0);
    /// A [`super::ControlMsg`] was published.
    pub const CONTROL: EventId = EventId::new(1);
    /// The physics' notifier was dropped or found dead: the physics is gone.
    pub const PHYSICS_GONE: EventId = EventId::new(2);
    /// On `step-done`: a follower's step is done.
    pub const DONE: EventId = EventId::new(0);
    /// On `step-done`: a follower's notifier was dropped or found dead.
    pub const FOLLOWER_GONE: EventId = EventId::new(1);
    /// Largest id in use; the services are created with it as maximum.
    pub const MAX: usize = 3;
}

/// Nodes that may hold a service open at once: physics, launcher, monitor, n followers, and one
/// restarted follower whose dead predecessor has not been cleaned up yet.
fn max_nodes(n: usize) -> usize {
    n + 4
}

/// Buffer of a subscriber of a thrust service. The physics drains it every step, but the
/// monitor is not in the lockstep and may lag: 1024 events (10 s of a sample-every-step
/// controller at dt = 0.01 s) before its `seq` check reports a loss. Costs ~0.4 MB per follower.
pub const THRUST_BUFFER: usize = 1024;

/// `muv/<run>/vehicle/<id>/state`. One publisher (the physics); up to n+2 subscribers (the
/// follower itself, followers that have it as neighbour, the monitor, one restarted follower);
/// history 1 so a restarted follower reads the current state as soon as it subscribes; safe
/// overflow so a stalled reader never blocks the physics, and only the latest state matters.
pub fn open_state(node: &IpcNode, id: u32, n: usize) -> Result<PubSubService<StateMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = state_service(&run, id);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<StateMsg>()
        .max_publishers(1)
        .max_subscribers(n + 2)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(4)
        .subscriber_max_borrowed_samples(2)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/vehicle/<id>/thrust`. Exactly one publisher (one controller per vehicle: a
/// zombie that wakes up again must not fight its replacement; a restarted follower takes over
/// the slot once the dead one is cleaned up, see [`create_publisher`]); subscribers physics and
/// monitor; history 1 so a late subscriber still gets the command in force; buffer
/// [`THRUST_BUFFER`] with safe overflow, so a lagging monitor costs it messages (which `seq`
/// reveals) rather than blocking a controller.
pub fn open_thrust(node: &IpcNode, id: u32, n: usize) -> Result<PubSubService<ThrustMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = thrust_service(&run, id);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<ThrustMsg>()
        .max_publishers(1)
        .max_subscribers(2)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(THRUST_BUFFER)
        .subscriber_max_borrowed_samples(2)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/step-done` (publish-subscribe). n publishers (one per follower; a restart takes
/// over its predecessor's slot), one subscriber (the physics) with a buffer of 2n, i.e. two
/// full steps of acknowledgements, so a physics that is late by a step loses none; no history:
/// hellos are repeated instead.
pub fn open_step_done(node: &IpcNode, n: usize) -> Result<PubSubService<StepDoneMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = step_done_service(&run);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<StepDoneMsg>()
        .max_publishers(n.max(1))
        .max_subscribers(1)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size((2 * n).max(2))
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/control`. Publishers launcher and physics; subscribers everyone (physics,
/// launcher, monitor, n followers, one restart); history 1 so that a process that subscribes
/// after the start message still gets it.
pub fn open_control(node: &IpcNode, n: usize) -> Result<PubSubService<ControlMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = control_service(&run);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<ControlMsg>()
        .max_publishers(2)
        .max_subscribers(n + 4)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(4)
        .subscriber_max_borrowed_samples(2)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/step-ready` (event). Notifiers physics and launcher (the launcher wakes everyone
/// up for a control message); listeners n followers, the monitor and one restart. When the
/// physics' notifier is dropped or found dead every listener gets [`wake::PHYSICS_GONE`], so
/// followers stop waiting at once after a clean physics exit.
///
/// Every listener costs one more process wake-up per step (~9 µs of round trip on the 2-core
/// machine, `cargo bench --bench transport -- --monitor listen` vs `poll`): a process that does
/// not take part in the step, like the monitor, should rather look every few milliseconds.
pub fn open_step_ready_event(node: &IpcNode, n: usize) -> Result<EventService> {
    let run = RunId::of_config(node.config())?;
    let name = step_ready_service(&run);
    node.service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(2)
        .max_listeners(n + 2)
        .max_nodes(max_nodes(n))
        .event_id_max_value(wake::MAX)
        .notifier_dropped_event(wake::PHYSICS_GONE)
        .notifier_dead_event(wake::PHYSICS_GONE)
        .disable_notifier_created_event()
        .disable_deadline()
        .open_or_create()
        .map_err(ice(format!("open event service {name}")))
}

/// `muv/<run>/step-done` (event). Notifiers the n followers, one listener (the physics). A
/// follower's notifier going away wakes the physics up with [`wake::FOLLOWER_GONE`], so a clean
/// follower exit does not cost a step deadline.
pub fn open_step_done_event(node: &IpcNode, n: usize) -> Result<EventService> {
    let run = RunId::of_config(node.config())?;
    let name = step_done_service(&run);
    node.service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(n.max(1))
        .max_listeners(1)
        .max_nodes(max_nodes(n))
        .event_id_max_value(wake::MAX)
        .notifier_dropped_event(wake::FOLLOWER_GONE)
        .notifier_dead_event(wake::FOLLOWER_GONE)
        .disable_notifier_created_event()
        .disable_deadline()
        .open_or_create()
        .map_err(ice(format!("open event service {name}")))
}

// ---------------------------------------------------------------------------------------------
// Port creation that survives a dead predecessor
// ---------------------------------------------------------------------------------------------

/// How long a port creation keeps reclaiming slots of dead nodes before it gives up.
pub const RECLAIM_TIMEOUT: Duration = Duration::from_secs(2);

/// Runs `create` until it succeeds; when it fails because the service is full (`is_full`), the
/// slot may still belong to a dead process (a killed follower whose restart is coming up), so
/// the dead nodes of the run are cleaned up and the creation retried, for at most `timeout`.
fn create_reclaiming<P, E>(
    node: &IpcNode,
    what: &str,
    timeout: Duration,
    is_full: impl Fn(&E) -> bool,
    mut create: impl FnMut() -> std::result::Result<P, E>,
) -> Result<P>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let deadline = Instant::now() + timeout;
    loop {
        match create() {
            Ok(p) => return Ok(p),
            Err(e) if is_full(&e) && Instant::now() < deadline => {
                // Wait for another process that is cleaning the same dead node, then retry;
                // the 1 ms sleep bounds the retry rate when the slot is held by a live (hung)
                // process, which only the timeout ends.
                let _ = node.blocking_cleanup_dead_nodes(Duration::from_millis(50));
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(ice(what.to_owned())(e)),
        }
    }
}

/// Creates a publisher, taking over the slot of a dead predecessor if need be (a restarted
/// follower on a service with one publisher).
pub fn create_publisher<T: fmt::Debug + ZeroCopySend>(
    node: &IpcNode,
    service: &PubSubService<T>,
    timeout: Duration,
) -> Result<Pub<T>> {
    create_reclaiming(
        node,
        &format!("create publisher of {}", service.name()),
        timeout,
        |e| *e == PublisherCreateError::ExceedsMaxSupportedPublishers,
        || service.publisher_builder().create(),
    )
}

/// Creates a subscriber, taking over the slot of a dead predecessor if need be.
pub fn create_subscriber<T: fmt::Debug + ZeroCopySend>(
    node: &IpcNode,
    service: &PubSubService<T>,
    timeout: Duration,
) -> Result<Sub<T>> {
    create_reclaiming(
        node,
        &format!("create subscriber of {}", service.name()),
        timeout,
        |e| *e == SubscriberCreateError::ExceedsMaxSupportedSubscribers,
        || service.subscriber_builder().create(),
    )
}

/// Creates a notifier, taking over the slot of a dead predecessor if need be.
pub fn create_notifier(
    node: &IpcNode,
    service: &EventService,
    default_id: EventId,
    timeout: Duration,
) -> Result<IpcNotifier> {
    create_reclaiming(
        node,
        &format!("create notifier of {}", service.name()),
        timeout,
        |e| *e == NotifierCreateError::ExceedsMaxSupportedNotifiers,
        || service.notifier_builder().default_event_id(default_id).create(),
    )
}

/// Creates a listener, taking over the slot of a dead predecessor if need be.
pub fn create_listener(node: &IpcNode, service: &EventService, timeout: Duration) -> Result<IpcListener> {
    create_reclaiming(
        node,
        &format!("create listener of {}", service.name()),
        timeout,
        |e| *e == ListenerCreateError::ExceedsMaxSupportedListeners,
        || service.listener_builder().create(),
    )
}

/// Publishes `value`, written in place in shared memory (loan, write, send: no copy through a
/// socket). Returns the number of subscribers it reached.
pub fn publish<T: fmt::Debug + ZeroCopySend>(publisher: &Pub<T>, value: T) -> Result<usize> {
    let sample = publisher.loan_uninit().map_err(ice("loan a sample"))?;
    sample.write_payload(value).send().map_err(ice("send a sample"))
}

/// The newest sample in `subscriber`'s buffer, older ones discarded: a reader of states only
/// ever wants the latest one.
pub fn receive_latest<T: fmt::Debug + ZeroCopySend + Copy>(subscriber: &Sub<T>) -> Result<Option<T>> {
    let mut last = None;
    while let Some(sample) = subscriber.receive().map_err(ice("receive a sample"))? {
        last = Some(*sample);
    }
    Ok(last)
}

fn map_wait(e: ListenerWaitError) -> IpcError {
    match e {
        ListenerWaitError::InterruptSignal => IpcError::Interrupted,
        other => ice("wait on a listener")(other),
    }
}

// ---------------------------------------------------------------------------------------------
// Lockstep
// ---------------------------------------------------------------------------------------------

/// What woke a follower up.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Wake {
    /// New states were announced.
    pub step: bool,
    /// A control message was announced.
    pub control: bool,
    /// The physics' notifier went away.
    pub physics_gone: bool,
}

impl Wake {
    /// Notes one activation seen on `step-ready`; ids of no meaning here are ignored.
    pub fn record(&mut self, id: EventId) {
        self.step |= id == wake::STEP;
        self.control |= id == wake::CONTROL;
        self.physics_gone |= id == wake::PHYSICS_GONE;
    }

    /// Nothing arrived before the timeout.
    pub fn timed_out(&self) -> bool {
        !(self.step || self.control || self.physics_gone)
    }
}

/// The physics' end of the lockstep: it announces every step and collects the step-done of
/// every live follower.
#[derive(Debug)]
pub struct PhysicsLockstep {
    ready: IpcNotifier,
    done_listener: IpcListener,
    done: Sub<StepDoneMsg>,
    _ready_service: EventService,
    _done_event: EventService,
    _done_service: PubSubService<StepDoneMsg>,
}

impl PhysicsLockstep {
    /// Opens the services and creates the ports for a fleet of `n` followers.
    pub fn new(node: &IpcNode, n: usize) -> Result<Self> {
        let ready_service = open_step_ready_event(node, n)?;
        let done_event = open_step_done_event(node, n)?;
        let done_service = open_step_done(node, n)?;
        let done = create_subscriber(node, &done_service, RECLAIM_TIMEOUT)?;
        let done_listener = create_listener(node, &done_event, RECLAIM_TIMEOUT)?;
        let ready = create_notifier(node, &ready_service, wake::STEP, RECLAIM_TIMEOUT)?;
        Ok(Self {
            ready,
            done_listener,
            done,
            _ready_service: ready_service,
            _done_event: done_event,
            _done_service: done_service,
        })
    }

    /// Wakes the followers up: the states of a step are published. Call it after the last
    /// state was sent. Returns the number of listeners reached.
    pub fn announce(&self) -> Result<usize> {
        self.ready.notify().map_err(ice("notify step-ready"))
    }

    /// Wakes everyone up for a control message just published.
    pub fn announce_control(&self) -> Result<usize> {
        self.ready.notify_with_custom_event_id(wake::CONTROL).map_err(ice("notify step-ready (control)"))
    }

    /// Waits until every follower in `pending` has reported `step` done, or until `deadline`.
    /// Reported followers are removed from `pending`; `on_msg` sees every sample received,
    /// whatever its step (hellos and late or rejoining followers included), so the caller can
    /// take a restarted follower back. Returns `true` when `pending` became empty, `false` on
    /// the deadline. Use [`HELLO_STEP`] as `step` to wait for the start-up hellos.
    ///
    /// Wake-ups are only a hint: the samples decide, so a wake-up for another reason (a
    /// follower leaving, a duplicate) just leads to waiting again for the time that is left.
    pub fn wait_step_done(
        &self,
        step: u64,
        pending: &mut Vec<u32>,
        deadline: Instant,
        mut on_msg: impl FnMut(&StepDoneMsg),
    ) -> Result<bool> {
        loop {
            while let Some(sample) = self.done.receive().map_err(ice("receive step-done"))? {
                let msg = *sample;
                on_msg(&msg);
                if msg.step == step
                    && let Some(pos) = pending.iter().position(|&id| id == msg.id)
                {
                    pending.swap_remove(pos);
                }
            }
            if pending.is_empty() {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            self.done_listener.timed_wait(|_| {}, deadline - now).map_err(map_wait)?;
        }
    }
}

/// A follower's end of the lockstep: it waits for the physics' announcement and reports every
/// step done.
#[derive(Debug)]
pub struct FollowerLockstep {
    id: u32,
    ready: IpcListener,
    done: Pub<StepDoneMsg>,
    done_notifier: IpcNotifier,
    _ready_service: EventService,
    _done_event: EventService,
    _done_service: PubSubService<StepDoneMsg>,
}

impl FollowerLockstep {
    /// Opens the services and creates the ports of follower `id` in a fleet of `n`.
    pub fn new(node: &IpcNode, id: u32, n: usize) -> Result<Self> {
        let ready_service = open_step_ready_event(node, n)?;
        let done_event = open_step_done_event(node, n)?;
        let done_service = open_step_done(node, n)?;
        let ready = create_listener(node, &ready_service, RECLAIM_TIMEOUT)?;
        let done = create_publisher(node, &done_service, RECLAIM_TIMEOUT)?;
        let done_notifier = create_notifier(node, &done_event, wake::DONE, RECLAIM_TIMEOUT)?;
        Ok(Self {
            id,
            ready,
            done,
            done_notifier,
            _ready_service: ready_service,
            _done_event: done_event,
            _done_service: done_service,
        })
    }

    /// The follower id.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Blocks until the physics announces something or `timeout` passes. After a timeout at
    /// start-up the caller repeats its [`hello`](Self::hello); in the run, it checks whether
    /// the physics is still alive.
    pub fn wait_ready(&self, timeout: Duration) -> Result<Wake> {
        let mut got = Wake::default();
        self.ready.timed_wait(|a| got.record(a.id), timeout).map_err(map_wait)?;
        Ok(got)
    }

    /// Like [`wait_ready`](Self::wait_ready) but without blocking: collects what is pending.
    pub fn poll_ready(&self) -> Result<Wake> {
        let mut got = Wake::default();
        self.ready.try_wait(|a| got.record(a.id)).map_err(map_wait)?;
        Ok(got)
    }

    /// Reports `step` done, with the number of thrust events sent so far. Publish the step's
    /// thrust command *before* calling this: the physics reads the thrust services once it has
    /// every step-done, and the publish-then-publish order of one process is what guarantees
    /// that it then sees the command.
    pub fn done(&self, step: u64, events: u32) -> Result<()> {
        self.done_diverged(step, events, 0)
    }

    /// [`done`](Self::done), saying that the sample of `step` diverged: `diverged` is the
    /// [`Quantity::code`](crate::fleet::engine::Quantity::code) of its first number that is not finite
    /// (0 for none).
    pub fn done_diverged(&self, step: u64, events: u32, diverged: u32) -> Result<()> {
        publish(&self.done, StepDoneMsg { diverged, ..StepDoneMsg::new(step, self.id, events) })?;
        self.done_notifier.notify().map_err(ice("notify step-done"))?;
        Ok(())
    }

    /// Announces the follower before its first step; repeat every [`HELLO_RESEND`] until the
    /// first state arrives, since a hello sent before the physics subscribed is lost.
    pub fn hello(&self, events: u32) -> Result<()> {
        self.done(HELLO_STEP, events)
    }
}

// ---------------------------------------------------------------------------------------------
// Liveness and cleanup
// ---------------------------------------------------------------------------------------------

/// A node found dead by [`cleanup_dead_nodes`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadNode {
    /// Its node name (`follower-2`, …); empty when iceoryx2 could not read its details.
    pub name: String,
    /// Its iceoryx2 node id.
    pub node_id: u128,
    /// The process it belonged to, when known.
    pub pid: Option<i32>,
    /// Whether this call removed its resources (false when another process was already doing
    /// it or had done it).
    pub cleaned: bool,
}

fn node_name_of<V: NodeView>(view: &V) -> String {
    view.details().as_ref().map(|d| d.name().as_str().to_owned()).unwrap_or_default()
}

/// Finds the dead nodes of the run `cfg` belongs to and removes their stale resources (ports,
/// connections, shared memory), which frees their slots for a restart. Liveness is only ever
/// known by asking: the physics calls this when a follower misses a step deadline.
pub fn cleanup_dead_nodes(cfg: &Config) -> Result<Vec<DeadNode>> {
    let mut dead = Vec::new();
    IpcNode::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(ice("list nodes"))?;

    let mut found = Vec::with_capacity(dead.len());
    for view in dead {
        let name = node_name_of(&view);
        let node_id = view.id().value();
        let pid = view.details().as_ref().map(|d| d.process_id().value());
        let cleaned = view.try_remove_stale_resources().is_ok();
        found.push(DeadNode { name, node_id, pid, cleaned });
    }
    Ok(found)
}

/// Whether a node called `name` (see [`Role::node_name`]) of the run `cfg` belongs to is alive:
/// `Some(true)` if at least one is alive, `Some(false)` if there are only dead ones (not yet
/// cleaned up), `None` if there is none. A hung process counts as alive: pair this with a
/// deadline.
pub fn node_alive(cfg: &Config, name: &str) -> Result<Option<bool>> {
    let mut result = None;
    IpcNode::list(cfg, |state| {
        match &state {
            NodeState::Alive(view) if node_name_of(view) == name => {
                result = Some(true);
                return CallbackProgression::Stop;
            }
            NodeState::Dead(view) if node_name_of(view) == name => result = Some(false),
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(ice("list nodes"))?;
    Ok(result)
}

/// The names of the live nodes of the run `cfg` belongs to.
pub fn live_nodes(cfg: &Config) -> Result<Vec<String>> {
    let mut names = Vec::new();
    IpcNode::list(cfg, |state| {
        if let NodeState::Alive(view) = &state {
            names.push(node_name_of(view));
        }
        CallbackProgression::Continue
    })
    .map_err(ice("list nodes"))?;
    Ok(names)
}

/// Every file of run `prefix` that exists now: in `/dev/shm` and anywhere under
/// `/tmp/iceoryx2` (its own root directory and, should a process have used the default root,
/// prefixed files there).
pub fn run_files(prefix: &str) -> Result<Vec<PathBuf>> {
    let run = RunId::parse(prefix)?;
    let mut out = Vec::new();
    collect_prefixed(StdPath::new(SHM_DIR), run.prefix(), false, &mut out)?;
    collect_prefixed(StdPath::new(ROOT_BASE), run.prefix(), true, &mut out)?;
    Ok(out)
}

fn collect_prefixed(dir: &StdPath, prefix: &str, recurse: bool, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(IpcError::Io { op: "read directory", path: dir.to_owned(), source });
        }
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let matches = entry.file_name().to_string_lossy().starts_with(prefix);
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if matches {
            out.push(path);
        } else if recurse && is_dir {
            collect_prefixed(&path, prefix, true, out)?;
        }
    }
    Ok(())
}

/// Removes every file of run `prefix` (see [`run_files`]), the `…global_mgmt` segment that
/// iceoryx2 leaves in `/dev/shm` even after a clean shutdown and everything a killed process
/// left behind included. Refuses ([`IpcError::RunStillAlive`]) while a node of the run is
/// alive, since it would pull shared memory from under it; dead nodes are fine. Returns what
/// was removed.
pub fn remove_run_files(prefix: &str) -> Result<Vec<PathBuf>> {
    let run = RunId::parse(prefix)?;
    if run.root_dir().exists() {
        let cfg = run.config()?;
        let alive = live_nodes(&cfg)?;
        if !alive.is_empty() {
            return Err(IpcError::RunStillAlive { prefix: prefix.to_owned(), names: alive });
        }
    }
    let files = run_files(prefix)?;
    for path in &files {
        let result = if path.is_dir() { std::fs::remove_dir_all(path) } else { std::fs::remove_file(path) };
        match result {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(IpcError::Io { op: "remove", path: path.clone(), source });
            }
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_prefixes_are_valid_and_unique() {
        let a = RunId::generate();
        let b = RunId::generate();
        assert_ne!(a, b);
        assert!(RunId::parse(a.prefix()).is_ok(), "{a}");
        assert!(a.prefix().len() <= MAX_PREFIX_LEN);
        assert!(a.prefix().ends_with('_'));
        assert_eq!(a.name(), a.prefix().trim_end_matches('_'));
    }

    #[test]
    fn bad_prefixes_are_refused() {
        for p in ["", "ab", "iox2_", "a/b/c", "muv run", "x".repeat(40).as_str()] {
            assert!(RunId::parse(p).is_err(), "{p:?}");
        }
    }

    #[test]
    fn service_names() {
        let run = RunId::parse("muvtest_1_").expect("valid prefix");
        assert_eq!(state_service(&run, 0), "muv/muvtest_1/vehicle/0/state");
        assert_eq!(thrust_service(&run, 3), "muv/muvtest_1/vehicle/3/thrust");
        assert_eq!(step_done_service(&run), "muv/muvtest_1/step-done");
        assert_eq!(control_service(&run), "muv/muvtest_1/control");
        assert_eq!(step_ready_service(&run), "muv/muvtest_1/step-ready");
    }

    #[test]
    fn control_kinds_round_trip() {
        for k in [ControlKind::Start, ControlKind::Stop, ControlKind::PhysicsGone] {
            assert_eq!(ControlMsg::new(k, 1, 2).kind(), Some(k));
        }
        assert_eq!(ControlKind::from_u32(0), None);
    }
}
