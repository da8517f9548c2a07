//! `muv-follower --id <i>`: one follower's controller in its own process. It reads only its own
//! and its neighbours' state services, runs [`Follower::step`] (observer, controller, trigger)
//! and publishes a thrust command only on an event.

use std::path::PathBuf;
use std::time::Instant;

use crate::error::Error;
use crate::fleet::engine::StateSample;
use crate::fleet::link::{self, Inbox, Predict};
use crate::ipc::{
    self, ControlKind, ControlMsg, DeliveryMsg, DiagnosisMsg, FollowerLockstep, Pub, RECLAIM_TIMEOUT, Role, StateMsg,
    Sub, ThrustMsg,
};
use crate::output::record::{BinWriter, FOLLOWER_RECORD_MAX};
use crate::output::run_dir::RunDir;
use crate::paper::control::{ControlParams, ControllerKind, Edge, Follower, FollowerSample, NeighbourState};
use crate::paper::math::Vector6;
use crate::runtime::{self, Flow};

/// A validated `muv-follower` request.
#[derive(Debug, Clone)]
pub struct FollowerConfig {
    /// The run directory.
    pub dir: PathBuf,
    /// Which follower.
    pub id: u32,
    /// The law.
    pub controller: ControllerKind,
    /// A restarted process, started at this sample: it appends to the log of its predecessor
    /// and runs no sample before this one (a state left over from before, the history of the
    /// state services, is not its to answer).
    pub restart_at: Option<u64>,
    /// How the processes of the run wake each other up.
    pub wakeup: ipc::WakeupConfig,
}

/// Why a follower's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The physics said the run is over.
    Stopped,
    /// The physics process is gone.
    PhysicsGone,
}

fn drain(sub: &Sub<StateMsg>, latest: &mut Option<StateMsg>) -> Result<(), Error> {
    while let Some(sample) = sub.receive().map_err(runtime::receive_err("state"))? {
        *latest = Some(*sample);
    }
    Ok(())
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

/// One follower's process: [`FollowerProcess::start`] opens its services and its log,
/// [`FollowerProcess::step`] is one wake-up (at most one sample), [`FollowerProcess::stop`]
/// finishes the log.
///
/// A signal (Ctrl-C reaches every process of the terminal's group) does not stop this process:
/// the physics decides when the run stops and says so, so that no log is cut short. The binary
/// installs a handler that only records it.
pub struct FollowerProcess {
    id: u32,
    params: ControlParams,
    // Handed to the controller when it is created.
    edges: Vec<Edge>,
    hash: u64,
    icfg: iceoryx2::config::Config,
    // Own state first, then the neighbours in edge order: nothing else is read.
    subs: Vec<Sub<StateMsg>>,
    thrust: Pub<ThrustMsg>,
    control: Sub<ControlMsg>,
    lockstep: FollowerLockstep,
    latest: Vec<Option<StateMsg>>,
    // Non-ideal links: the deliveries, in place of the neighbours' state services.
    links: Option<Received>,
    // Fault-aware with thruster faults: the physics' diagnoses.
    told: Option<Told>,
    restart: bool,
    // Created at the first sample, from its state.
    follower: Option<Follower>,
    log: BinWriter<FollowerSample>,
    neighbours: Vec<NeighbourState>,
    // The sample expected next (a restarted process: its restart sample).
    next_step: Option<u64>,
    // ν of the last sample run, for a resume after missed samples.
    last_nu: Option<[f64; 6]>,
    last_heard: Instant,
    // Kept alive for the run: dropping a port factory closes the service.
    _services: Vec<Box<dyn std::any::Any>>,
    // Last: the ports above go before their node.
    _node: ipc::IpcNode,
}

impl FollowerProcess {
    /// Joins the run as follower `cfg.id`: its own and its neighbours' state services, its
    /// thrust service, the control service, the lockstep, and its log (appended to after a
    /// restart).
    pub fn start(cfg: &FollowerConfig) -> Result<Self, Error> {
        runtime::quiet_iceoryx2_logs();
        let scenario = runtime::load_run_scenario(&cfg.dir)?;
        let spec = scenario
            .follower(cfg.id)
            .ok_or_else(|| Error::Usage(format!("the scenario has no follower with id {}", cfg.id)))?
            .clone();
        let params = scenario.control_params(cfg.controller);
        let n = scenario.file.followers.len();
        let run = runtime::run_from_env()?;
        let icfg = run.config()?;
        let node = ipc::create_node(&icfg, Role::Follower(cfg.id))?;
        let hash = runtime::config_hash(&cfg.dir)?;

        let mut services: Vec<Box<dyn std::any::Any>> = Vec::new();
        let mut subs = Vec::new();
        for id in std::iter::once(cfg.id).chain(spec.neighbours.iter().map(|nb| nb.id)) {
            let service = ipc::open_state(&node, id, n)?;
            subs.push(ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?);
            services.push(Box::new(service));
        }
        let thrust_service = ipc::open_thrust(&node, cfg.id, n)?;
        let thrust = ipc::create_publisher(&node, &thrust_service, RECLAIM_TIMEOUT)?;
        services.push(Box::new(thrust_service));
        let control_service = ipc::open_control(&node, n)?;
        let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT)?;
        services.push(Box::new(control_service));
        let lockstep = FollowerLockstep::new(&node, cfg.id, n, cfg.wakeup)?;
        // With ideal links a neighbour's packet of k is its state of k: the state services
        // carry it, as they always did. Otherwise the physics delivers what arrived.
        let links = if scenario.network().is_ideal() {
            None
        } else {
            let neighbours = spec.neighbours.len();
            let service = ipc::open_delivery(&node, cfg.id, n, neighbours)?;
            let sub = ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?;
            services.push(Box::new(service));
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
            services.push(Box::new(service));
            Some(Told { sub, due: None, ahead: None })
        } else {
            None
        };

        let log_path = RunDir::new(&cfg.dir).follower_bin(cfg.id);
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
            params,
            edges: scenario.edges(&spec),
            hash,
            icfg,
            latest: vec![None; subs.len()],
            subs,
            links,
            told,
            restart: cfg.restart_at.is_some(),
            thrust,
            control,
            lockstep,
            follower: None,
            log,
            neighbours: Vec::with_capacity(spec.neighbours.len()),
            next_step: cfg.restart_at,
            last_nu: None,
            last_heard: Instant::now(),
            _services: services,
            _node: node,
        })
    }

    /// One wake-up: the hello until the first sample, a wait for the physics, the control
    /// service read, and the sample run if its states are all in (its number read from the
    /// own state's message, never inferred from the wake-up). [`Flow::Done`]: the run is over.
    pub fn step(&mut self) -> Result<Flow<Ending>, Error> {
        // Until the first state arrives, keep saying hello: a hello sent before the physics
        // subscribed is lost, the next one is not.
        if self.follower.is_none() {
            self.lockstep.hello(0)?;
        }
        let wait = if self.follower.is_none() { ipc::HELLO_RESEND } else { runtime::PHYSICS_SILENCE };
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
        for (sub, l) in self.subs.iter().zip(self.latest.iter_mut()) {
            drain(sub, l)?;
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
            && self.follower.is_none()
            && let Some(told) = self.told.as_mut()
            && !told.has(step)?
        {
            return Ok(Flow::Continue);
        }
        self.last_heard = Instant::now();
        self.sample(&own)?;
        Ok(Flow::Continue)
    }

    /// Runs the sample of `own` (whose neighbours' states are all in): the law, the thrust
    /// command on an event, the log, the step-done.
    fn sample(&mut self, own: &StateMsg) -> Result<(), Error> {
        // The sample's record has room before anything of the sample is done: a log the disk
        // has no room for ends this process here, and the physics sees its death.
        self.log.reserve(FOLLOWER_RECORD_MAX)?;
        let step = own.step;
        let params = &self.params;
        // Samples missed (the process was stopped or starved in a real-time run; lockstep waits
        // for it, so there it never happens): the step numbers say so, and the controller goes
        // on from the current state instead of winding up (`Follower::resume`).
        if let (Some(f), Some(expected), Some(nu_before)) = (self.follower.as_mut(), self.next_step, self.last_nu)
            && step > expected
        {
            f.resume(params, &Vector6::from(nu_before), &Vector6::from(own.nu));
        }
        self.last_nu = Some(own.nu);
        if let Some(r) = self.links.as_mut() {
            r.take(step, self.id)?;
            if self.follower.is_none() {
                r.boot(self.restart, &self.latest[1..]);
            }
        }
        let (id, edges) = (self.id, &mut self.edges);
        // The edges go to the controller once, at its first sample.
        let f = self
            .follower
            .get_or_insert_with(|| Follower::new(id, std::mem::take(edges), params, &Vector6::from(own.nu)));
        // The diagnosis, where `muv sim`'s engine gives it: before the sample's law.
        if let Some(told) = self.told.as_mut()
            && let Some(known) = told.at(step)?
            && known != f.reallocation().map(|r| r.weights)
        {
            f.diagnose(params, known);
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
        let sample = f
            .step(params, step, &own.eta.into(), &own.nu.into(), &self.neighbours)
            .map_err(|source| Error::Model { t_s: own.t, source })?;
        if sample.event {
            ipc::publish(&self.thrust, ThrustMsg::new(step, own.t, id, sample.seq, sample.tau, sample.thrust))?;
        }
        // In the mapped file before the step-done: a SIGKILL, at a later sample, loses nothing.
        self.log.push(&sample)?;
        // The check `muv sim` makes of this sample; the physics ends the run on it.
        let diverged = crate::fleet::engine::check_sample(&sample).map_or(0, crate::fleet::engine::Quantity::code);
        self.lockstep.done_diverged(step, sample.seq as u32, diverged)?;
        self.next_step = Some(step + 1);
        Ok(())
    }

    /// Finishes the log; returns the follower's number of events.
    pub fn stop(self) -> Result<u64, Error> {
        self.log.finish()?;
        // The monitor is not in the lockstep: it drains the thrust queues every
        // `monitor::POLL`. A run shorter than that (a few dozen samples) can end before its first
        // drain, and a publisher that goes takes the samples it still holds with it: linger
        // for two polls so that every command sent is counted.
        std::thread::sleep(2 * crate::runtime::monitor::POLL);
        Ok(self.follower.as_ref().map_or(0, Follower::events))
    }
}

/// Runs follower `cfg.id` until the run ends; returns how it ended and its number of events:
/// [`FollowerProcess::start`], [`FollowerProcess::step`] until done, [`FollowerProcess::stop`].
pub fn run(cfg: &FollowerConfig) -> Result<(Ending, u64), Error> {
    let mut process = FollowerProcess::start(cfg)?;
    let ending = loop {
        if let Flow::Done(ending) = process.step()? {
            break ending;
        }
    };
    Ok((ending, process.stop()?))
}

/// Runs several followers in one process (`muv run --pack K`), each with its own node, ports
/// and log exactly as in a process of its own, stepped in turn: the first of them blocks on
/// the physics' announcement and the others find it already made, so a sample wakes this
/// process once instead of once per follower. Returns how each ended and its events, in the
/// order they ended.
pub fn run_pack(cfgs: &[FollowerConfig]) -> Result<Vec<(u32, Ending, u64)>, Error> {
    let mut live = cfgs.iter().map(FollowerProcess::start).collect::<Result<Vec<_>, _>>()?;
    let mut ended = Vec::with_capacity(live.len());
    while !live.is_empty() {
        let mut i = 0;
        while i < live.len() {
            match live[i].step()? {
                Flow::Continue => i += 1,
                Flow::Done(ending) => {
                    let process = live.remove(i);
                    let id = process.id;
                    ended.push((id, ending, process.stop()?));
                }
            }
        }
    }
    Ok(ended)
}

/// Whether the physics node of the run is dead or gone.
fn physics_gone(icfg: &iceoryx2::config::Config) -> Result<bool, Error> {
    Ok(!matches!(ipc::node_alive(icfg, &Role::Physics.node_name())?, Some(true)))
}
