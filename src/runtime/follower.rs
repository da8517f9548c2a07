//! The follower side of the protocol (docs/protocol.md): one follower's process reads only its
//! own and its neighbours' states from the fleet's sample (or its link deliveries), runs its [`Controller`]
//! each sample and publishes a thrust command only on an event. `muv-follower` runs muv's own
//! ([`PaperController`]) for the followers of its [`PackConfig`];
//! [`controller::run`](super::controller::run) runs a user's.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::error::{EnvError, Error};
use crate::fleet::engine::StateSample;
use crate::fleet::link::{self, Inbox, Predict};
use crate::ipc::{
    self, ControlKind, ControlMsg, DeliveryMsg, DiagnosisMsg, FollowerLockstep, Pub, RECLAIM_TIMEOUT, Role, StateMsg,
    Sub, ThrustMsg,
};
use crate::output::record::{BinWriter, FOLLOWER_RECORD_MAX};
use crate::output::run_dir::RunDir;
use crate::paper::control::{ControllerKind, Edge, FollowerSample, NeighbourState};
use crate::paper::math::Vector6;
use crate::runtime::controller::{Command, Controller, Input, PaperController};
use crate::runtime::lifecycle::Process;
use crate::runtime::process::{ProcessRole, RoleConfig};
use crate::runtime::{self, Flow};

/// A validated `muv-follower` request.
#[derive(Debug, Clone)]
pub struct FollowerConfig {
    /// The run directory.
    pub dir: RunDir,
    /// Which follower.
    pub id: u32,
    /// The law.
    pub controller: ControllerKind,
    /// A restarted process, started at this sample: it appends to the log of its predecessor
    /// and runs no sample before this one (a state left over from before, the history of the
    /// fleet's states, is not its to answer).
    pub restart_at: Option<u64>,
    /// How the processes of the run wake each other up.
    pub wakeup: ipc::WakeupConfig,
}

/// What one `muv-follower` process runs, its role's configuration (`roles/follower-<id>.json`):
/// one follower, or several (`muv run --pack K`), of one run, all with muv's own law
/// `controller`. The launcher writes it for the processes it starts, the physics for a process
/// it restarts (`--restart`), an agent for the followers it runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PackConfig {
    /// The run directory.
    pub dir: RunDir,
    /// The followers, in scenario order (at least one).
    pub ids: Vec<u32>,
    /// The law of every one.
    pub controller: ControllerKind,
    /// A restarted process (one follower), started at this sample ([`FollowerConfig::restart_at`]).
    pub restart_at: Option<u64>,
    /// How the processes of the run wake each other up.
    pub wakeup: ipc::WakeupConfig,
    /// Started by `muv agent`: should the agent die, the last of its followers to end removes
    /// the run's shared memory on this host, which nobody else would.
    #[serde(default)]
    pub of_agent: bool,
}

impl PackConfig {
    /// Each follower it runs, in its order.
    pub fn followers(&self) -> Vec<FollowerConfig> {
        let one = |&id| FollowerConfig {
            dir: self.dir.clone(),
            id,
            controller: self.controller,
            restart_at: self.restart_at,
            wakeup: self.wakeup,
        };
        self.ids.iter().map(one).collect()
    }
}

impl RoleConfig for PackConfig {
    const ROLE: ProcessRole = ProcessRole::Follower;

    fn file(&self) -> PathBuf {
        self.dir.follower_config(&self.ids, self.restart_at)
    }

    fn check(&self) -> Result<(), String> {
        if self.ids.is_empty() { Err("it names no follower".into()) } else { Ok(()) }
    }
}

impl FollowerConfig {
    /// The follower a program of the user's is, from the environment `muv run` gives it
    /// ([`crate::runtime::process::env`]); a missing or malformed variable is an error naming it.
    pub fn from_env() -> Result<Self, Error> {
        use crate::runtime::process::env;
        let var = |var: &'static str| std::env::var(var).map_err(|_| EnvError::FollowerUnset { var });
        let number =
            |var: &'static str, value: String| value.parse::<u64>().map_err(|_| EnvError::NotANumber { var, value });
        let id = u32::try_from(number(env::FOLLOWER, var(env::FOLLOWER)?)?)
            .map_err(|_| EnvError::NotAnId { var: env::FOLLOWER })?;
        // This program speaks this library's version; the run, the version in its environment.
        let protocol = number(env::PROTOCOL, var(env::PROTOCOL)?)?;
        if protocol != u64::from(ipc::PROTOCOL_VERSION) {
            return Err(Error::ProtocolMismatch {
                follower: id,
                theirs: ipc::PROTOCOL_VERSION,
                ours: u32::try_from(protocol).unwrap_or(u32::MAX),
            });
        }
        let restart_at = match std::env::var(env::RESTART_AT) {
            Ok(text) => Some(number(env::RESTART_AT, text)?),
            Err(_) => None,
        };
        let mechanism = match var(env::WAKEUP)?.as_str() {
            "futex" => ipc::Wakeup::Futex,
            "sockets" => ipc::Wakeup::Sockets,
            other => return Err(EnvError::Wakeup { var: env::WAKEUP, value: other.to_owned() }.into()),
        };
        let controller = var(env::CONTROLLER)?;
        let controller = ControllerKind::ALL
            .into_iter()
            .find(|k| k.name() == controller)
            .ok_or(EnvError::Controller { var: env::CONTROLLER, value: controller })?;
        Ok(FollowerConfig {
            dir: RunDir::new(var(env::RUN_DIR)?),
            id,
            controller,
            restart_at,
            wakeup: ipc::WakeupConfig::blocking(mechanism),
        })
    }
}

/// How long a follower's process stays after the run's end, its ports open, so that the
/// monitor (which polls every [`monitor::POLL`](crate::runtime::monitor::POLL), outside the
/// lockstep) drains its last commands: ten polls.
pub const LINGER: std::time::Duration = std::time::Duration::from_millis(50);

/// Why a follower's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The physics said the run is over.
    Stopped,
    /// The physics process is gone.
    PhysicsGone,
}

/// Where vehicle `id` is in a fleet sample ([`ipc::open_fleet_state`]): the leader first, then
/// the followers `ids` (the scenario's order).
pub fn fleet_index(ids: &[u32], id: u32) -> Option<usize> {
    if id == 0 { Some(0) } else { ids.iter().position(|i| *i == id).map(|i| i + 1) }
}

/// What a follower knows of its neighbours when the links are not ideal: only the packets the
/// physics delivered to it (`link/to/<id>`), held in the [`Inbox`] the engine keeps for it in
/// `muv sim`, fed the same packets at the same samples, and read through the same
/// [`link::view`], so both give the same bits.
struct Received {
    sub: Sub<DeliveryMsg>,
    inbox: Inbox,
    predict: Predict,
    dt: f64,
    neighbours: usize,
    // Deliveries of a later sample than the one run (real time only: the physics may be a
    // sample ahead); bounded by the buffer, allocated once.
    pending: Vec<DeliveryMsg>,
    last_seq: Option<u64>,
    buffer: usize,
}

impl Received {
    /// Puts every delivery that has arrived by sample `step` into the inbox.
    fn take(&mut self, step: u64, id: u32) -> Result<(), Error> {
        let Received { sub, inbox, pending, last_seq, buffer, .. } = self;
        pending.retain(|m| {
            let due = m.arrival <= step;
            if due {
                inbox.receive(m.slot as usize, m.packet());
            }
            !due
        });
        while let Some(sample) = sub.receive().map_err(runtime::receive_err("delivery"))? {
            let m = *sample;
            // A gap: the buffer overflowed and a packet that arrived was lost here.
            if last_seq.is_some_and(|last| m.seq != last + 1) {
                let what = format!("delivery {} came after delivery {}", m.seq, last_seq.unwrap_or(0));
                return Err(Error::LinkOverflow { follower: id, step, what, buffer: *buffer });
            }
            *last_seq = Some(m.seq);
            if m.arrival <= step {
                inbox.receive(m.slot as usize, m.packet());
            } else if pending.len() < pending.capacity() {
                pending.push(m);
            } else {
                let what = "more deliveries ahead of its sample than its buffer holds".to_string();
                return Err(Error::LinkOverflow { follower: id, step, what, buffer: *buffer });
            }
        }
        Ok(())
    }

    /// The first sample a controller runs: it is handed its neighbours' states of that sample
    /// (`states`, in edge order), as [`link::Network::step`] does at sample 0 (edges nothing
    /// arrived on yet) and [`link::Network::restart`] at a restart (every edge).
    fn boot(&mut self, restart: bool, states: &[Option<StateMsg>]) {
        if restart {
            self.inbox = Inbox::new(self.neighbours);
        }
        for (m, s) in states.iter().enumerate() {
            if let Some(s) = s {
                self.inbox.prefill(m, &packet_of(s));
            }
        }
    }
}

/// What a fault-aware follower is told of its thrusters: the physics' diagnoses
/// (`vehicle/<id>/diagnosis`), each from its sample on. At sample k the newest one of a sample
/// not after k is what it knows; one of a later sample (real time only: the physics may be a
/// sample ahead) waits.
struct Told {
    sub: Sub<DiagnosisMsg>,
    // The newest diagnosis due by the sample run, and one that is not due yet.
    due: Option<DiagnosisMsg>,
    ahead: Option<DiagnosisMsg>,
}

impl Told {
    /// Reads what has arrived, keeping the newest diagnosis due by `step` and one not yet due.
    fn drain(&mut self, step: u64) -> Result<(), Error> {
        if let Some(m) = self.ahead.take_if(|m| m.step <= step) {
            self.due = Some(m);
        }
        while let Some(sample) = self.sub.receive().map_err(runtime::receive_err("diagnosis"))? {
            let m = *sample;
            if m.step <= step {
                self.due = Some(m);
            } else {
                self.ahead = Some(m);
            }
        }
        Ok(())
    }

    /// Whether the diagnosis of sample `step` itself has arrived: what a restarted process waits
    /// for before its first sample (the physics sends it one at every sample until then).
    fn has(&mut self, step: u64) -> Result<bool, Error> {
        self.drain(step)?;
        Ok(self.due.is_some_and(|m| m.step == step))
    }

    /// What the follower knows at sample `step`: `Some(weights)` once a diagnosis has arrived
    /// (`weights` `None`: every thruster works), `None` if none ever did.
    fn at(&mut self, step: u64) -> Result<Option<Option<[f64; 8]>>, Error> {
        self.drain(step)?;
        Ok(self.due.as_ref().map(DiagnosisMsg::weights))
    }
}

/// A state message as a link's packet (the disturbance never travels: 0, read by nobody).
fn packet_of(s: &StateMsg) -> StateSample {
    StateSample {
        step: s.step,
        id: s.id,
        alive: s.is_alive(),
        eta: s.eta,
        nu: s.nu,
        eta_dot: s.eta_dot,
        disturbance: [0.0; 6],
    }
}

/// One follower's process, as a [`Process`]: [`Process::start`] opens its services and its log,
/// [`Process::step`] is one wake-up (at most one sample), [`Process::stop`] lingers and
/// finishes the log.
///
/// A signal (Ctrl-C reaches every process of the terminal's group) does not stop this process:
/// the physics decides when the run stops and says so, so that no log is cut short. The binary
/// installs a handler that only records it.
pub struct FollowerProcess<C: Controller = PaperController> {
    id: u32,
    controller: C,
    // The edges of its inputs, and whether η̃ wraps its angles (for a log the controller leaves
    // to the runner).
    edges: Vec<Edge>,
    wrap: bool,
    hash: u64,
    icfg: iceoryx2::config::Config,
    // The fleet's states, the newest sample of them, and where in it the own state and the
    // neighbours' (in edge order) are: nothing else is read.
    fleet: Sub<[StateMsg]>,
    fleet_in: Vec<StateMsg>,
    picks: Vec<usize>,
    thrust: Pub<ThrustMsg>,
    control: Sub<ControlMsg>,
    lockstep: FollowerLockstep,
    latest: Vec<Option<StateMsg>>,
    // Non-ideal links: the deliveries, in place of the neighbours' states of the fleet sample.
    links: Option<Received>,
    // Fault-aware with thruster faults: the physics' diagnoses.
    told: Option<Told>,
    restart: bool,
    // The controller has run its first sample.
    started: bool,
    // The command held since the last event, and the events sent.
    held: Option<Command>,
    events: u64,
    // What the controller was last told of its thrusters.
    known: Option<Option<[f64; 8]>>,
    log: BinWriter<FollowerSample>,
    neighbours: Vec<NeighbourState>,
    // The sample expected next (a restarted process: its restart sample).
    next_step: Option<u64>,
    // ν of the last sample run, for a resume after missed samples.
    last_nu: Option<[f64; 6]>,
    last_heard: Instant,
    // Kept alive for the run: dropping a port factory closes the service.
    _services: ipc::Services,
    // Last: the ports above go before their node.
    _node: ipc::IpcNode,
}

/// muv's own law `cfg.controller` for follower `cfg.id`, from the run's scenario.
pub fn paper_controller(cfg: &FollowerConfig) -> Result<PaperController, Error> {
    let scenario = runtime::load_run_scenario(&cfg.dir)?;
    let spec = scenario.follower(cfg.id).ok_or(Error::NotInScenario { follower: cfg.id })?;
    Ok(PaperController::new(cfg.id, scenario.control_params(cfg.controller), scenario.edges(spec)))
}

/// A follower runs until the physics says the run is over, or is gone: a stop does not end it.
impl<C: Controller> Process for FollowerProcess<C> {
    /// The follower, and its law.
    type Config = (FollowerConfig, C);
    type Ending = Ending;
    /// How it ended, and its number of events.
    type Summary = (Ending, u64);
    type Error = Error;

    /// Joins the run as follower `cfg.id` with `controller`: its own and its neighbours' state
    /// services, its thrust service, the control service, the lockstep, and its log (appended
    /// to after a restart).
    fn start((cfg, controller): (FollowerConfig, C), _stop: &AtomicBool) -> Result<Self, Error> {
        FollowerProcess::join(&cfg, controller)
    }

    /// One wake-up: the hello until the first sample, a wait for the physics, the control
    /// service read, and the sample run if its states are all in (its number read from the
    /// own state's message, never inferred from the wake-up). [`Flow::Done`]: the run is over.
    fn step(&mut self, _stop: &AtomicBool) -> Result<Flow<Ending>, Error> {
        self.wake()
    }

    /// Lingers ([`LINGER`]) and finishes the log, once the run is over.
    fn stop(self, ended: Result<Ending, Error>) -> Result<(Ending, u64), Error> {
        let ending = ended?;
        // The monitor is not in the lockstep: it drains the thrust queues every
        // `monitor::POLL`. A run shorter than that (a few dozen samples) can end before its first
        // drain, and a publisher that goes takes the samples it still holds with it: linger
        // [`LINGER`] so that every command sent is counted, a monitor descheduled for a while on
        // a busy machine included.
        std::thread::sleep(LINGER);
        Ok((ending, self.close()?))
    }
}

impl<C: Controller> FollowerProcess<C> {
    /// [`Process::start`].
    fn join(cfg: &FollowerConfig, controller: C) -> Result<Self, Error> {
        runtime::quiet_iceoryx2_logs();
        let scenario = runtime::load_run_scenario(&cfg.dir)?;
        let spec = scenario.follower(cfg.id).ok_or(Error::NotInScenario { follower: cfg.id })?.clone();
        let n = scenario.file.followers.len();
        let run = runtime::run_from_env()?;
        let icfg = run.config()?;
        let node = ipc::create_node(&icfg, Role::Follower(cfg.id))?;
        let hash = runtime::config_hash(&cfg.dir)?;

        let mut services = ipc::Services::default();
        let ids = scenario.follower_ids();
        let picks = std::iter::once(cfg.id)
            .chain(spec.neighbours.iter().map(|nb| nb.id))
            .map(|id| fleet_index(&ids, id).ok_or(Error::NotInScenario { follower: id }))
            .collect::<Result<Vec<usize>, Error>>()?;
        let fleet_service = ipc::open_fleet_state(&node, n)?;
        let fleet = ipc::create_subscriber(&node, &fleet_service, RECLAIM_TIMEOUT)?;
        services.fleet = Some(fleet_service);
        let thrust_service = ipc::open_thrust(&node, cfg.id, n)?;
        let thrust = ipc::create_publisher(&node, &thrust_service, RECLAIM_TIMEOUT)?;
        services.thrust.push(thrust_service);
        let control_service = ipc::open_control(&node, n)?;
        let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT)?;
        services.control = Some(control_service);
        let lockstep = FollowerLockstep::new(&node, cfg.id, n, cfg.wakeup)?;
        // With ideal links a neighbour's packet of k is its state of k: the fleet's states
        // carry it. Otherwise the physics delivers what arrived.
        let links = if scenario.network().is_ideal() {
            None
        } else {
            let neighbours = spec.neighbours.len();
            let service = ipc::open_delivery(&node, cfg.id, n, neighbours)?;
            let sub = ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?;
            services.deliveries.push(service);
            let buffer = ipc::delivery_buffer(neighbours);
            Some(Received {
                sub,
                inbox: Inbox::new(neighbours),
                predict: scenario.file.receiver.predict,
                dt: scenario.dt(),
                neighbours,
                pending: Vec::with_capacity(buffer),
                last_seq: None,
                buffer,
            })
        };

        // Told of its thrusters only when it would act on it, as the engine's followers are.
        let told = if scenario.file.controller.fault_aware && !scenario.file.thruster_faults.is_empty() {
            let service = ipc::open_diagnosis(&node, cfg.id, n)?;
            let sub = ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?;
            services.diagnoses.push(service);
            Some(Told { sub, due: None, ahead: None })
        } else {
            None
        };

        let log_path = cfg.dir.follower_bin(cfg.id);
        // Room for the whole run up front (sparse: allocated a sample at a time, see `sample`); a
        // killed follower loses nothing.
        let log_bytes = scenario.steps() as usize * FOLLOWER_RECORD_MAX;
        let log = if cfg.restart_at.is_some() {
            BinWriter::append(&log_path, log_bytes)?
        } else {
            BinWriter::create(&log_path, log_bytes)?
        };
        Ok(FollowerProcess {
            id: cfg.id,
            controller,
            edges: scenario.edges(&spec),
            wrap: scenario.file.controller.wrap_angles,
            hash,
            icfg,
            latest: vec![None; picks.len()],
            fleet,
            fleet_in: vec![StateMsg::default(); ipc::fleet_len(n)],
            picks,
            links,
            told,
            restart: cfg.restart_at.is_some(),
            started: false,
            held: None,
            events: 0,
            known: None,
            thrust,
            control,
            lockstep,
            log,
            neighbours: Vec::with_capacity(spec.neighbours.len()),
            next_step: cfg.restart_at,
            last_nu: None,
            last_heard: Instant::now(),
            _services: services,
            _node: node,
        })
    }

    /// [`Process::step`].
    fn wake(&mut self) -> Result<Flow<Ending>, Error> {
        // Until the first state arrives, keep saying hello: a hello sent before the physics
        // subscribed is lost, the next one is not.
        if !self.started {
            self.lockstep.hello(0)?;
        }
        let wait = if !self.started { ipc::HELLO_RESEND } else { runtime::PHYSICS_SILENCE };
        let wake = match self.lockstep.wait_ready(wait) {
            // Ctrl-C reaches every process of a terminal's group: the physics decides.
            Err(ipc::IpcError::Interrupted) => return Ok(Flow::Continue),
            other => other?,
        };
        // The stop comes with the physics' notifier going away: read it before concluding.
        if let Some(msg) = ipc::receive_latest::<ControlMsg>(&self.control)? {
            if msg.config_hash != self.hash {
                return Err(Error::ForeignScenario { follower: self.id });
            }
            if msg.kind() == Some(ControlKind::Stop) {
                return Ok(Flow::Done(Ending::Stopped));
            }
        }
        if wake.physics_gone {
            return Ok(Flow::Done(Ending::PhysicsGone));
        }
        if ipc::receive_latest_slice(&self.fleet, &mut self.fleet_in)? {
            for (l, i) in self.latest.iter_mut().zip(&self.picks) {
                *l = Some(self.fleet_in[*i]);
            }
        }
        let Some(own) = self.latest[0] else {
            if self.last_heard.elapsed() > runtime::STARTUP_TIMEOUT && physics_gone(&self.icfg)? {
                return Ok(Flow::Done(Ending::PhysicsGone));
            }
            return Ok(Flow::Continue);
        };
        let step = own.step;
        if self.next_step.is_some_and(|k| step < k) || self.latest.iter().any(|l| l.is_none_or(|s| s.step != step)) {
            // Nothing new, or the neighbours' states of this sample are not all out yet.
            if self.last_heard.elapsed() > runtime::PHYSICS_SILENCE && physics_gone(&self.icfg)? {
                return Ok(Flow::Done(Ending::PhysicsGone));
            }
            return Ok(Flow::Continue);
        }
        // A restarted fault-aware process starts only once it knows its thrusters: in lockstep
        // the diagnosis of its restart sample is always in; in real time a sample whose
        // diagnosis it subscribed too late for is one more sample of its start-up gap.
        if self.restart
            && !self.started
            && let Some(told) = self.told.as_mut()
            && !told.has(step)?
        {
            return Ok(Flow::Continue);
        }
        self.last_heard = Instant::now();
        self.sample(&own)?;
        Ok(Flow::Continue)
    }

    /// Runs the sample of `own` (whose neighbours' states are all in): the controller, the
    /// thrust command on an event, the log, the step-done.
    fn sample(&mut self, own: &StateMsg) -> Result<(), Error> {
        // The sample's record has room before anything of the sample is done: a log the disk
        // has no room for ends this process here, and the physics sees its death.
        self.log.reserve(FOLLOWER_RECORD_MAX)?;
        let step = own.step;
        if let Some(r) = self.links.as_mut() {
            r.take(step, self.id)?;
            if !self.started {
                r.boot(self.restart, &self.latest[1..]);
            }
        }
        self.neighbours.clear();
        let as_neighbour =
            |s: &StateMsg| NeighbourState { eta: s.eta.into(), eta_dot: s.eta_dot.into(), alive: s.alive != 0 };
        match &self.links {
            None => self.neighbours.extend(self.latest[1..].iter().flatten().map(as_neighbour)),
            // What the links delivered, seen as `muv sim`'s engine sees it (`Network::neighbour`).
            Some(r) => {
                self.neighbours.extend(self.latest[1..].iter().enumerate().filter_map(|(m, s)| match r.inbox.held(m) {
                    Some(p) => Some(link::view(p, step.saturating_sub(p.step) as f64 * r.dt, r.predict)),
                    None => s.as_ref().map(as_neighbour),
                }))
            }
        }
        let input = Input {
            step,
            t: own.t,
            eta: own.eta.into(),
            nu: own.nu.into(),
            eta_dot: own.eta_dot.into(),
            neighbours: &self.neighbours,
            edges: &self.edges,
        };
        if !self.started {
            self.controller.start(&input);
            self.started = true;
        } else if let (Some(expected), Some(nu_before)) = (self.next_step, self.last_nu)
            && step > expected
        {
            // Samples missed (the process was stopped or starved in a real-time run; lockstep
            // waits for it, so there it never happens): the step numbers say so, and the
            // controller goes on from the current state instead of winding up.
            self.controller.resume(&Vector6::from(nu_before), &input);
        }
        self.last_nu = Some(own.nu);
        // The diagnosis, where `muv sim`'s engine gives it: before the sample's law.
        if let Some(told) = self.told.as_mut()
            && let Some(known) = told.at(step)?
            && self.known != Some(known)
        {
            self.controller.diagnose(known);
            self.known = Some(known);
        }
        let decision = self.controller.step(&input)?;
        if let Some(command) = decision.command {
            self.events += 1;
            self.held = Some(command);
            let t = own.t;
            ipc::publish(&self.thrust, ThrustMsg::new(step, t, self.id, self.events, command.tau, command.thrust))?;
        }
        let held = self.held.unwrap_or(Command { tau: [0.0; 6], thrust: [0.0; 8] });
        let mut sample = decision.log.unwrap_or_else(|| {
            let eta_tilde = crate::paper::control::consensus(&input.eta, &self.edges, &self.neighbours, self.wrap)
                .map_or([0.0; 6], |c| c.eta_tilde.into());
            FollowerSample {
                step,
                eta_tilde,
                nu_tilde: [0.0; 6],
                f_hat: [0.0; 6],
                gamma_hat: 0.0,
                chi_c: [0.0; 6],
                tau_bar: held.tau,
                tau: held.tau,
                thrust: held.thrust,
                event: false,
                seq: 0,
            }
        });
        sample.step = step;
        sample.event = decision.command.is_some();
        sample.seq = self.events;
        // In the mapped file before the step-done: a SIGKILL, at a later sample, loses nothing.
        self.log.push(&sample)?;
        // The check `muv sim` makes of this sample; the physics ends the run on it.
        let diverged = crate::fleet::engine::check_sample(&sample).map_or(0, crate::fleet::engine::Quantity::code);
        self.lockstep.done_diverged(step, self.events as u32, diverged)?;
        self.next_step = Some(step + 1);
        Ok(())
    }

    /// Finishes the log, at once; returns the follower's number of events.
    fn close(self) -> Result<u64, Error> {
        self.log.finish()?;
        Ok(self.events)
    }
}

/// Several followers in one process (`muv run --pack K`), each with its own node, ports and log
/// exactly as in a process of its own, woken in turn: the first of them blocks on the
/// physics' announcement and the others find it already made, so a sample wakes this process
/// once instead of once per follower.
pub struct Pack {
    live: Vec<FollowerProcess>,
    // In the order they ended.
    ended: Vec<(Ending, FollowerProcess)>,
}

/// A pack runs until each of its followers' runs is over: a stop does not end it.
impl Process for Pack {
    type Config = PackConfig;
    type Ending = ();
    /// How each ended and its events, in the order they ended.
    type Summary = Vec<(u32, Ending, u64)>;
    type Error = Error;

    /// Joins the run as each follower in turn, running muv's own law.
    fn start(pack: PackConfig, stop: &AtomicBool) -> Result<Self, Error> {
        // Each says hello as soon as it is up: the physics sees a large pack joining, not silence.
        let mut live = Vec::with_capacity(pack.ids.len());
        for cfg in pack.followers() {
            let controller = paper_controller(&cfg)?;
            let process = FollowerProcess::start((cfg, controller), stop)?;
            process.lockstep.hello(0)?;
            live.push(process);
        }
        Ok(Pack { ended: Vec::with_capacity(live.len()), live })
    }

    /// One wake-up of every follower still running; [`Flow::Done`] once none is.
    fn step(&mut self, stop: &AtomicBool) -> Result<Flow, Error> {
        let mut i = 0;
        while i < self.live.len() {
            match self.live[i].step(stop)? {
                Flow::Continue => i += 1,
                Flow::Done(ending) => self.ended.push((ending, self.live.remove(i))),
            }
        }
        Ok(if self.live.is_empty() { Flow::Done(()) } else { Flow::Continue })
    }

    /// One linger for the pack, every follower's ports still open, rather than one each; then
    /// every log finished.
    fn stop(self, ended: Result<(), Error>) -> Result<Vec<(u32, Ending, u64)>, Error> {
        ended?;
        std::thread::sleep(LINGER);
        self.ended.into_iter().map(|(ending, process)| Ok((process.id, ending, process.close()?))).collect()
    }
}

/// Whether the physics node of the run is dead or gone.
fn physics_gone(icfg: &iceoryx2::config::Config) -> Result<bool, Error> {
    Ok(!matches!(ipc::node_alive(icfg, &Role::Physics.node_name())?, Some(true)))
}
