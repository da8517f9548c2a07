//! `muv-physics`: owns every vehicle state, publishes it each sample, applies the followers'
//! held commands (clamped by the thrusters) and integrates: the [`Plant`] of `muv sim`, with
//! shared memory in place of function calls.

use std::cell::Cell;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use iceoryx2::prelude::PortFactory;
use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::fleet::engine::{Departure, Divergence, FleetParams, Plant, Quantity, StateSample, known_weights};
use crate::fleet::fault::{DeathPolicy, FaultPlan, ThrusterFault};
use crate::fleet::link::medium::Transmission;
use crate::fleet::link::{LinkSample, Network};
use crate::fleet::scenario::{Scenario, neighbour_slots};
use crate::ipc::{
    self, ControlKind, ControlMsg, DeliveryMsg, DiagnosisMsg, HELLO_STEP, PhysicsLockstep, Pub, RECLAIM_TIMEOUT, Role,
    StateMsg, StepDoneMsg, Sub, ThrustMsg,
};
use crate::output::atomic;
use crate::output::record::{
    BinWriter, LINK_RECORD_MAX, STATE_RECORD_MAX, THRUST_RECORD_MAX, TRANSMISSION_RECORD_MAX, ThrustRow,
};
use crate::output::report::{Fault, FaultKind, NoSpace};
use crate::output::run_dir::RunDir;
use crate::paper::control::ControllerKind;
use crate::runtime::follower::PackConfig;
use crate::runtime::lifecycle::{Process, stopping};
use crate::runtime::process::{self, ProcessRole, RoleConfig};
use crate::runtime::{self, Flow, PhysicsSummary};

/// How the physics paces the samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Pacing {
    /// Wait for every live follower's step-done (deterministic).
    Lockstep {
        /// A follower silent this long is checked for liveness.
        deadline: Duration,
        /// A follower alive but silent this long ends the run with [`Error::Hung`] (default
        /// [`HANG_LIMIT`]).
        hang_limit: Duration,
    },
    /// One sample per dt/factor of wall time; never wait past a sample's deadline.
    Realtime {
        /// Simulated seconds per wall second.
        factor: f64,
        /// A follower silent this long (missing samples) is checked for liveness; a late
        /// sample before that is only a deadline miss.
        silence: Duration,
    },
}

impl Pacing {
    /// The pacing `muv run`'s flags ask for: real time at `realtime` simulated seconds per
    /// second, or lockstep; a silence of `deadline_ms` (`--deadline-ms`; default
    /// [`REALTIME_SILENCE`] in real time, [`LOCKSTEP_DEADLINE`] in lockstep) and, in lockstep,
    /// a hang limit of `hang_limit_ms` (`--hang-limit-ms`; default [`HANG_LIMIT`]).
    pub fn from_flags(realtime: Option<f64>, deadline_ms: Option<u64>, hang_limit_ms: Option<u64>) -> Pacing {
        match realtime {
            Some(factor) => {
                Pacing::Realtime { factor, silence: deadline_ms.map_or(REALTIME_SILENCE, Duration::from_millis) }
            }
            None => Pacing::Lockstep {
                deadline: deadline_ms.map_or(LOCKSTEP_DEADLINE, Duration::from_millis),
                hang_limit: hang_limit_ms.map_or(HANG_LIMIT, Duration::from_millis),
            },
        }
    }
}

/// A validated `muv-physics` request: its role's configuration (`roles/physics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    /// The run directory (holds scenario.toml; receives states.bin and physics.json).
    pub dir: RunDir,
    /// Pacing.
    pub pacing: Pacing,
    /// No progress bar.
    pub quiet: bool,
    /// Faults to inject.
    pub faults: FaultPlan,
    /// The law a restarted follower runs.
    pub controller: ControllerKind,
    /// How the processes of the run wake each other up (a restarted follower gets the same).
    pub wakeup: ipc::WakeupConfig,
    /// How long a follower program of the user's may take to join (its first hello).
    pub join_timeout: Duration,
}

impl RoleConfig for PhysicsConfig {
    const ROLE: ProcessRole = ProcessRole::Physics;

    fn file(&self) -> PathBuf {
        self.dir.physics_config()
    }
}

/// How long a follower program of the user's gets to join a run by default: an interpreter and
/// its packages start in well under a second here; a program still silent after this is
/// taken as one that will never join.
pub const JOIN_TIMEOUT: Duration = Duration::from_secs(10);

/// The join timeout `--join-timeout-ms` asks for, [`JOIN_TIMEOUT`] when not given.
pub fn join_timeout(ms: Option<u64>) -> Duration {
    ms.map_or(JOIN_TIMEOUT, Duration::from_millis)
}

/// A follower that stays silent but alive this long (hung, e.g. SIGSTOPped) ends a lockstep
/// run with an error instead of a hang.
pub const HANG_LIMIT: Duration = Duration::from_secs(30);
/// In real time, by default, a follower silent this long (missing samples) is checked for
/// liveness: listing the run's nodes costs up to tens of ms with many followers, too much to do
/// on every late sample.
pub const REALTIME_SILENCE: Duration = Duration::from_millis(100);
/// In lockstep, by default, a follower silent this long is checked for liveness.
pub const LOCKSTEP_DEADLINE: Duration = Duration::from_millis(200);
/// The longest the physics waits (for a sample's time, for step-dones) without looking at the
/// stop flag and at its launcher: a stop or the launcher's death ends a wait of any length
/// within this, even at a pace of hours a sample.
pub const WAKE_SLICE: Duration = Duration::from_millis(50);

/// `t` + `d`, or as far after `t` as an instant goes: a validated run's times all fit (the
/// launcher checks them), and one that does not (a role started by hand) waits, never panics.
fn after(t: Instant, d: Duration) -> Instant {
    t.checked_add(d).or_else(|| t.checked_add(Duration::from_secs(u64::from(u32::MAX)))).unwrap_or(t)
}

/// When sample `k` is due in real time at `factor` simulated seconds per second: k·dt/factor
/// (dt in s) after `started`.
fn due_at(started: Instant, k: u64, dt: f64, factor: f64) -> Instant {
    let d = Duration::try_from_secs_f64(k as f64 * dt / factor).unwrap_or(Duration::MAX);
    after(started, d)
}

/// The pid of follower `id` from the launcher's `processes.json`.
fn follower_pid(dir: &RunDir, id: u32) -> Option<i32> {
    let v: serde_json::Value = runtime::read_json(&dir.processes()).ok()?;
    v["followers"][id.to_string()].as_i64().and_then(|p| i32::try_from(p).ok())
}

/// What the physics tracks of the faults of a run.
struct Faults {
    plan: FaultPlan,
    // The followers that are programs of the user's: their commands (a restart runs it again),
    // and whether they read link deliveries.
    commands: std::collections::BTreeMap<u32, Vec<String>>,
    delivered: bool,
    log: Vec<Fault>,
    killed_at: std::collections::BTreeMap<u32, Instant>,
    restarted: Vec<(u32, std::process::Child)>,
    awaiting_return: Vec<u32>,
    detection_ms: Vec<f64>,
}

impl Faults {
    /// Nothing injected yet of `plan`; `commands`: the external followers' commands;
    /// `delivered`: whether they read link deliveries.
    fn new(plan: FaultPlan, commands: std::collections::BTreeMap<u32, Vec<String>>, delivered: bool) -> Self {
        Faults {
            plan,
            commands,
            delivered,
            log: Vec::new(),
            killed_at: Default::default(),
            restarted: Vec::new(),
            awaiting_return: Vec::new(),
            detection_ms: Vec::new(),
        }
    }

    fn policy(&self) -> Option<DeathPolicy> {
        Some(self.plan.on_death)
    }
}

/// Converts a published state to its message.
pub fn state_msg(s: &StateSample, dt: f64) -> StateMsg {
    StateMsg {
        step: s.step,
        t: s.step as f64 * dt,
        id: s.id,
        alive: u32::from(s.alive),
        eta: s.eta,
        nu: s.nu,
        eta_dot: s.eta_dot,
    }
}

/// The physics' view of the followers: their ids in scenario order, each one's position there
/// (the index of [`Plant`]), and when each was last heard of. Built once, so that a follower's
/// position is looked up, never searched for.
struct Roster {
    ids: Vec<u32>,
    position: std::collections::HashMap<u32, usize>,
    // Cells: the step-done callback notes an arrival while the wait reads who is silent.
    last_heard: Vec<Cell<Instant>>,
}

impl Roster {
    fn new(ids: Vec<u32>) -> Self {
        let position = ids.iter().enumerate().map(|(i, id)| (*id, i)).collect();
        let last_heard = ids.iter().map(|_| Cell::new(Instant::now())).collect();
        Roster { ids, position, last_heard }
    }

    /// The position of a follower of the run. Every id the physics waits for comes from the
    /// roster itself (the live followers and the restarted ones), so a miss is a bug, not input.
    fn index(&self, id: u32) -> usize {
        self.position[&id]
    }

    /// Whether follower `id` has been silent for `silence`.
    fn silent(&self, id: u32, silence: Duration) -> bool {
        self.last_heard[self.index(id)].get().elapsed() >= silence
    }
}

/// What the step-dones of one sample said besides "done".
#[derive(Default)]
struct Answers {
    /// Restarted followers that answered their first sample: taken back.
    returned: Vec<u32>,
    /// (step, position in scenario order, code) of every follower whose sample diverged.
    diverged: Vec<(u64, usize, u32)>,
    /// Not every step-done was in by the first deadline.
    missed_deadline: bool,
}

/// The wait for one sample's step-dones, and the death detection behind it: a follower silent
/// past its deadline is asked about through node liveness (one listing of the run's nodes
/// answers for all suspects); a dead one is dropped from the sample, a live one waited for (in
/// lockstep, up to its hang limit, [`HANG_LIMIT`] by default).
struct DoneWait {
    lockstep: PhysicsLockstep,
    icfg: iceoryx2::config::Config,
    pacing: Pacing,
    roster: Roster,
    // Reused every sample: the per-sample loop allocates nothing.
    waiting: Vec<u32>,
    answers: Answers,
}

impl DoneWait {
    /// Who must answer the next sample: every live follower (`alive`, by position) and, in
    /// lockstep, the followers just `restarted`.
    fn expect(&mut self, alive: &[bool], restarted: &[u32]) {
        self.waiting.clear();
        self.waiting.extend(self.roster.ids.iter().zip(alive).filter(|(_, a)| **a).map(|(id, _)| *id));
        if matches!(self.pacing, Pacing::Lockstep { .. }) {
            self.waiting.extend(restarted);
        }
    }

    /// Waits until `deadline` for the step-dones of sample `k` from those [`DoneWait::expect`]
    /// named, then detects the dead among the silent. `on_dead(i, id)` is called at once for
    /// each follower found dead (position `i`), so that its detection time is measured when it
    /// is known; `awaiting` are the restarted followers not yet taken back.
    ///
    /// A stop (`stop`, or the launcher's death) ends the wait within [`WAKE_SLICE`]: the
    /// sample goes on with the answers in, and the next one ends the run.
    fn collect(
        &mut self,
        k: u64,
        sample_start: Instant,
        deadline: Instant,
        awaiting: &[u32],
        on_dead: &mut dyn FnMut(usize, u32),
        stop: &AtomicBool,
    ) -> Result<&Answers, Error> {
        let DoneWait { lockstep, icfg, pacing, roster, waiting, answers } = self;
        let roster = &*roster;
        answers.returned.clear();
        answers.diverged.clear();
        let mut note = |m: &StepDoneMsg| {
            // An id that is not a follower of the run is no step-done of ours: ignored.
            if let Some(&i) = roster.position.get(&m.id) {
                roster.last_heard[i].set(Instant::now());
                if m.diverged != 0 && !m.is_hello() {
                    answers.diverged.push((m.step, i, m.diverged));
                }
            }
            if !m.is_hello() && awaiting.contains(&m.id) {
                answers.returned.push(m.id);
            }
        };
        answers.missed_deadline = false;
        let Some(mut all_in) = wait_done_or_stop(lockstep, k, waiting, deadline, &mut note, stop)? else {
            return Ok(answers);
        };
        answers.missed_deadline = !all_in;
        while !all_in {
            // Only a follower silent for `silence` is a suspect: a late sample in real time is
            // just a miss.
            let silence = match *pacing {
                Pacing::Lockstep { deadline, .. } => deadline,
                Pacing::Realtime { silence, .. } => silence,
            };
            let suspects: Vec<u32> = waiting.iter().copied().filter(|id| roster.silent(*id, silence)).collect();
            let dead: Vec<u32> = if suspects.is_empty() {
                Vec::new()
            } else {
                let alive = ipc::live_nodes(icfg)?;
                suspects.into_iter().filter(|id| !alive.contains(&Role::Follower(*id).node_name())).collect()
            };
            for id in &dead {
                on_dead(roster.index(*id), *id);
            }
            if !dead.is_empty() {
                let _ = ipc::cleanup_dead_nodes(icfg);
            }
            waiting.retain(|id| !dead.contains(id));
            match *pacing {
                Pacing::Realtime { .. } => break,
                Pacing::Lockstep { deadline, hang_limit } => {
                    if waiting.is_empty() {
                        break;
                    }
                    if sample_start.elapsed() > hang_limit {
                        return Err(Error::Hung { followers: waiting.clone(), step: k, after: hang_limit });
                    }
                    let until = after(Instant::now(), deadline);
                    match wait_done_or_stop(lockstep, k, waiting, until, &mut note, stop)? {
                        Some(all) => all_in = all,
                        None => break,
                    }
                }
            }
        }
        Ok(answers)
    }
}

/// The water between the vehicles: the [`Network`] of `muv sim`, stepped on the states of every
/// sample, and (unless every link is ideal, when a follower reads its neighbours' state
/// services as before) one delivery publisher per follower, on which each sample's arrivals go
/// out before the sample is announced.
struct Links {
    network: Network,
    // Per follower: its neighbours' places in the state list (for a restart's inbox).
    slots: Vec<Vec<usize>>,
    // Per follower, in scenario order; empty with ideal links.
    publishers: Vec<Pub<DeliveryMsg>>,
    // Per follower: deliveries published so far (the `seq` of the last one).
    seq: Vec<u64>,
    // Per follower: its subscribers' buffer, and the deliveries of this sample (reused).
    buffer: Vec<usize>,
    count: Vec<usize>,
    // Links that are not ideal: `links.bin`, what every edge did at every sample (as
    // `muv sim`'s engine records it), and its sample's records (reused).
    log: Option<BinWriter<LinkSample>>,
    samples: Vec<LinkSample>,
    // A shared channel: `medium.bin`, its transmissions (as `muv sim` records them), and the
    // vehicles' count (at most one transmission each per sample).
    air: Option<BinWriter<Transmission>>,
    vehicles: usize,
}

impl Links {
    /// The links of `scenario`; when they are not ideal, links.bin (room for the whole run up
    /// front, sparse: allocated a sample at a time) in `dir` and a delivery publisher per
    /// follower, their services into `services`.
    fn open(
        node: &ipc::IpcNode,
        scenario: &Scenario,
        dir: &RunDir,
        services: &mut ipc::Services,
    ) -> Result<Self, Error> {
        let n = scenario.file.followers.len();
        let network = scenario.network();
        let mut links = Links {
            slots: neighbour_slots(scenario),
            publishers: Vec::new(),
            seq: vec![0; n],
            buffer: Vec::with_capacity(n),
            count: vec![0; n],
            log: None,
            samples: Vec::with_capacity(network.edges()),
            air: None,
            vehicles: n + 1,
            network,
        };
        if links.network.is_shared() {
            let bytes = scenario.steps() as usize * links.vehicles * TRANSMISSION_RECORD_MAX;
            links.air = Some(BinWriter::create(&dir.medium_bin(), bytes)?);
        }
        if !links.network.is_ideal() {
            let bytes = scenario.steps() as usize * links.network.edges() * LINK_RECORD_MAX;
            links.log = Some(BinWriter::create(&dir.links_bin(), bytes)?);
            for f in &scenario.file.followers {
                let service = ipc::open_delivery(node, f.id, n, f.neighbours.len())?;
                links.publishers.push(ipc::create_publisher(node, &service, RECLAIM_TIMEOUT)?);
                links.buffer.push(ipc::delivery_buffer(f.neighbours.len()));
                services.deliveries.push(service);
            }
        }
        Ok(links)
    }

    /// Sample `k` on the links, from its `states`: who sent, what was lost, what arrives; the
    /// followers `restarted` at `k` boot with their neighbours' states of `k` (as in
    /// [`crate::fleet::engine::Engine::step`]). Every arrival is published to its receiver.
    fn step(&mut self, k: u64, states: &[StateSample], restarted: &[usize], ids: &[u32]) -> Result<(), Error> {
        self.network.step(k, states);
        for &i in restarted {
            self.network.restart(i, &self.slots[i], states);
        }
        if let Some(log) = self.log.as_mut() {
            // Before the sample goes out: a follower that ran it finds its ages recorded.
            self.network.samples(k, &mut self.samples);
            self.samples.iter().try_for_each(|s| log.push(s))?;
        }
        if let Some(air) = self.air.as_mut() {
            self.network.transmissions().iter().try_for_each(|t| air.push(t))?;
        }
        if self.publishers.is_empty() {
            return Ok(());
        }
        // Counted before anything is sent: a burst larger than a receiver's buffer would
        // push out packets it has not read yet.
        self.count.iter_mut().for_each(|c| *c = 0);
        for d in self.network.deliveries() {
            self.count[d.receiver] += 1;
            if self.count[d.receiver] > self.buffer[d.receiver] {
                return Err(Error::LinkOverflow {
                    follower: ids[d.receiver],
                    step: k,
                    what: "more packets arrive in one sample than its buffer holds".into(),
                    buffer: self.buffer[d.receiver],
                });
            }
        }
        for d in self.network.deliveries() {
            self.seq[d.receiver] += 1;
            ipc::publish(&self.publishers[d.receiver], DeliveryMsg::new(d, k, self.seq[d.receiver]))?;
        }
        Ok(())
    }
}

/// What a fault-aware fleet is told of its thrusters (`controller.fault_aware` with thruster
/// faults; otherwise nothing is published): the engine's [`known_weights`], sent on the
/// follower's diagnosis service at the sample it changes, and to a restarted follower at every
/// sample from its restart until its first step-done, before the sample is announced. The follower hands it to
/// [`Follower::diagnose`](crate::paper::control::Follower::diagnose) where `muv sim`'s engine
/// calls it: the same weights at the same samples.
struct Diagnoses {
    faults: Vec<ThrusterFault>,
    // `controller.diagnosis_delay_s` in samples, rounded as the engine rounds it.
    delay: u64,
    dt: f64,
    // Per follower, in scenario order; empty unless the fleet is told.
    publishers: Vec<Pub<DiagnosisMsg>>,
    // What each follower was last told.
    told: Vec<Option<[f64; 8]>>,
}

impl Diagnoses {
    /// The diagnoses of `scenario`'s followers `ids`: a publisher per follower (services into
    /// `services`) when the fleet is fault-aware and has thruster faults, else none.
    fn open(
        node: &ipc::IpcNode,
        scenario: &Scenario,
        params: &FleetParams,
        ids: &[u32],
        services: &mut ipc::Services,
    ) -> Result<Self, Error> {
        let n = ids.len();
        let aware = scenario.file.controller.fault_aware && !scenario.file.thruster_faults.is_empty();
        let mut diagnoses = Diagnoses {
            faults: scenario.file.thruster_faults.clone(),
            delay: (scenario.file.controller.diagnosis_delay_s / params.control.dt).round() as u64,
            dt: params.control.dt,
            publishers: Vec::new(),
            told: vec![None; n],
        };
        if aware {
            for id in ids {
                let service = ipc::open_diagnosis(node, *id, n)?;
                diagnoses.publishers.push(ipc::create_publisher(node, &service, RECLAIM_TIMEOUT)?);
                services.diagnoses.push(service);
            }
        }
        Ok(diagnoses)
    }

    /// Sample `k`'s diagnoses: a follower whose known weights changed at `k`, and the
    /// `restarted` followers not yet taken back (a new process knows nothing yet), get a message.
    fn step(&mut self, k: u64, ids: &[u32], restarted: &[usize]) -> Result<(), Error> {
        for (i, publisher) in self.publishers.iter().enumerate() {
            let known = known_weights(&self.faults, ids[i], k, self.delay, self.dt);
            if known != self.told[i] || restarted.contains(&i) {
                self.told[i] = known;
                ipc::publish(publisher, DiagnosisMsg::new(k, ids[i], known))?;
            }
        }
        Ok(())
    }
}

/// The physics process of a run: its ports, the plant, the faults it injects, its recording
/// and its summary. As a [`Process`]: [`Process::start`] joins the run and waits for everyone,
/// [`Process::step`] runs one sample, [`Process::stop`] ends the run for everyone and writes
/// what the launcher gathers.
pub struct PhysicsProcess {
    cfg: PhysicsConfig,
    run: ipc::RunId,
    hash: u64,
    params: FleetParams,
    // The fleet's states of a sample, and the room they are put together in.
    fleet: Pub<[StateMsg]>,
    fleet_out: Vec<StateMsg>,
    thrust: Vec<Sub<ThrustMsg>>,
    control: Pub<ControlMsg>,
    done: DoneWait,
    plant: Plant,
    links: Links,
    diagnoses: Diagnoses,
    faults: Faults,
    log: BinWriter<StateSample>,
    // The applied thrust per follower and sample (runs with thruster faults only).
    thrusters: Option<BinWriter<ThrustRow>>,
    summary: PhysicsSummary,
    // The blocks physics.json is written into at the end.
    summary_room: atomic::Reservation,
    round_trips: Vec<f64>,
    jitter: Vec<f64>,
    // Reused every sample.
    snapshot: Vec<StateSample>,
    restarted_at: Vec<usize>,
    bar: indicatif::ProgressBar,
    started: Instant,
    // Kept alive for the run: dropping a port factory closes the service.
    _services: ipc::Services,
    // Last: the ports above go before their node.
    _node: ipc::IpcNode,
}

impl Process for PhysicsProcess {
    type Config = PhysicsConfig;
    type Ending = ();
    type Summary = PhysicsSummary;
    type Error = Error;

    // A stop ends the run cleanly at the next sample, and every process is told.
    const ON_STOP: Option<fn(&mut Self)> = Some(|physics| physics.summary.interrupted = true);

    /// Opens the run's services, waits for every follower's hello and for the monitor, and
    /// tells everyone to start. A failure here leaves no recording, and a summary that says why
    /// (so that the launcher says so too, rather than that the physics died); `stop` raised
    /// meanwhile is [`Error::InterruptedStarting`].
    fn start(cfg: PhysicsConfig, stop: &AtomicBool) -> Result<Self, Error> {
        let path = cfg.dir.physics_summary();
        PhysicsProcess::join(cfg, stop).inspect_err(|e| {
            let summary = match e {
                Error::Interrupted { .. } | Error::InterruptedStarting { .. } => {
                    PhysicsSummary { interrupted: true, ..Default::default() }
                }
                _ => PhysicsSummary { error: Some(e.to_string()), ..Default::default() },
            };
            let _ = runtime::write_json(&path, &summary);
        })
    }

    /// Runs the next sample (docs/model.md §5): faults, states out, step-dones in (deaths
    /// detected), commands applied, the plant advanced. [`Flow::Done`]: the last sample, or
    /// stopped by a signal or the launcher's death on the way; an [`Error::Diverged`] is the
    /// run's end, not a failure (see [`Process::stop`]).
    fn step(&mut self, stop: &AtomicBool) -> Result<Flow, Error> {
        // The samples run so far: the next one's number.
        let k = self.summary.steps;
        if k >= self.params.steps {
            return Ok(Flow::Done(()));
        }
        self.sample(k, stop)
    }

    /// Ends the run, whatever the samples `ended` with: tells everyone it is over, reaps the
    /// followers it restarted, finishes the recording and writes physics.json (the error, if
    /// any, in it). A divergence is the run's result, not the physics' failure: the run ends
    /// cleanly and the launcher states it.
    fn stop(self, ended: Result<(), Error>) -> Result<PhysicsSummary, Error> {
        self.finish(ended)
    }
}

impl PhysicsProcess {
    /// [`Process::start`] but for the summary of a failure.
    fn join(cfg: PhysicsConfig, stop: &AtomicBool) -> Result<Self, Error> {
        runtime::quiet_iceoryx2_logs();
        let scenario = runtime::load_run_scenario(&cfg.dir)?;
        let run = runtime::run_from_env()?;
        let icfg = run.config()?;
        let node = ipc::create_node(&icfg, Role::Physics)?;
        let n = scenario.file.followers.len();
        let ids = scenario.follower_ids();
        // The physics needs the vehicle, the thrusters, the leader and f(t); the law is irrelevant.
        let params = FleetParams::new(&scenario, ControllerKind::AfxdoEt);
        let hash = runtime::config_hash(&cfg.dir)?;

        let mut services = ipc::Services::default();
        let Ports { fleet, thrust, control } = Ports::open(&node, &ids, &mut services)?;
        let lockstep = PhysicsLockstep::new(&node, n, cfg.wakeup)?;
        let links = Links::open(&node, &scenario, &cfg.dir, &mut services)?;
        let diagnoses = Diagnoses::open(&node, &scenario, &params, &ids, &mut services)?;

        let commands: std::collections::BTreeMap<u32, Vec<String>> =
            scenario.external_followers().into_iter().map(|(id, c)| (id, c.to_vec())).collect();
        await_start(&lockstep, &ids, &services, &commands, &cfg, stop)?;
        ipc::publish(&control, ControlMsg::new(ControlKind::Start, 0, hash))?;

        let faults = Faults::new(cfg.faults.clone(), commands, !links.network.is_ideal());
        let plant = Plant::new(&scenario);
        let Recordings { log, summary_room, thrusters } = Recordings::create(&cfg.dir, &scenario, &params, &plant)?;
        if matches!(cfg.pacing, Pacing::Realtime { .. }) {
            // The default 50 µs timer slack of a normal thread is added to every paced sleep.
            // SAFETY: prctl(PR_SET_TIMERSLACK) only changes this thread's timer slack.
            unsafe {
                libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
            }
        }
        let done = DoneWait {
            lockstep,
            icfg,
            pacing: cfg.pacing,
            roster: Roster::new(ids),
            waiting: Vec::with_capacity(n),
            answers: Answers::default(),
        };
        Ok(PhysicsProcess {
            bar: crate::progress::bar(params.steps, cfg.quiet),
            cfg,
            run,
            hash,
            plant,
            links,
            diagnoses,
            thrusters,
            fleet,
            fleet_out: Vec::with_capacity(ipc::fleet_len(n)),
            thrust,
            control,
            done,
            faults,
            log,
            summary: PhysicsSummary::default(),
            summary_room,
            round_trips: Vec::with_capacity(params.steps as usize),
            jitter: Vec::new(),
            snapshot: Vec::with_capacity(n + 1),
            restarted_at: Vec::with_capacity(n),
            started: Instant::now(),
            params,
            _services: services,
            _node: node,
        })
    }

    /// Sample `k` of [`Process::step`].
    fn sample(&mut self, k: u64, stop: &AtomicBool) -> Result<Flow, Error> {
        let dt = self.params.control.dt;
        // Before anything of the sample happens: a disk that filled stops the run here, with
        // every file holding the samples before whole.
        self.reserve_sample()?;
        let Some(sample_start) = self.pace(k, stop) else {
            self.summary.interrupted = true;
            return Ok(Flow::Done(()));
        };
        let ids = &self.done.roster.ids;
        let restarted = inject(&self.cfg, &self.run, k, dt, ids, &mut self.faults)?;
        if matches!(self.cfg.pacing, Pacing::Lockstep { .. }) && !restarted.is_empty() {
            // Lockstep does not let simulated time run while a new process starts: it joins
            // at exactly its restart sample, as in `muv sim` (real time cannot wait).
            let joining = Joining {
                startup: runtime::STARTUP_TIMEOUT,
                dir: &self.cfg.dir,
                commands: &self.faults.commands,
                timeout: self.cfg.join_timeout,
                restarted: &self.faults.restarted,
            };
            match await_hellos(&self.done.lockstep, restarted.clone(), || true, stop, &joining)? {
                Hellos::All => {}
                Hellos::Stopped => {
                    self.summary.interrupted = true;
                    return Ok(Flow::Done(()));
                }
                Hellos::TimedOut(pending) => {
                    return Err(Error::RestartTimeout { pending, after: runtime::STARTUP_TIMEOUT });
                }
            }
        }
        self.plant.states(&self.params, k, &mut self.snapshot)?;
        // The links first: a follower woken for k finds k's deliveries in its buffer.
        self.restarted_at.clear();
        self.restarted_at.extend(restarted.iter().map(|id| self.done.roster.index(*id)));
        self.links.step(k, &self.snapshot, &self.restarted_at, &self.done.roster.ids)?;
        // So are the diagnoses: a fault-aware follower woken for k knows what `muv sim`'s does.
        // A restarted process is told at every sample until it is taken back: in real time it
        // joins at a sample nobody can know in advance (in lockstep, its restart sample).
        if !self.diagnoses.publishers.is_empty() {
            self.restarted_at.clear();
            let roster = &self.done.roster;
            self.restarted_at.extend(self.faults.awaiting_return.iter().map(|id| roster.index(*id)));
            self.diagnoses.step(k, &roster.ids, &self.restarted_at)?;
        }
        // One sample for the whole fleet, read in place by every follower.
        self.fleet_out.clear();
        self.fleet_out.extend(self.snapshot.iter().map(|s| state_msg(s, dt)));
        ipc::publish_slice(&self.fleet, &self.fleet_out)?;
        self.done.lockstep.announce()?;
        self.snapshot.iter().try_for_each(|s| self.log.push(s))?;

        let deadline = match self.cfg.pacing {
            Pacing::Lockstep { deadline, .. } => after(sample_start, deadline),
            Pacing::Realtime { factor, .. } => due_at(self.started, k + 1, dt, factor),
        };
        self.done.expect(&self.plant.alive, &restarted);
        let (plant, faults, params) = (&mut self.plant, &mut self.faults, &self.params);
        // (Empty but for a restart: no allocation.)
        let awaiting = faults.awaiting_return.clone();
        let mut on_dead = |i: usize, id: u32| {
            plant.set_alive(i, false, faults.plan.on_death);
            record_death(faults, id, params.time(k));
        };
        let answers = self.done.collect(k, sample_start, deadline, &awaiting, &mut on_dead, stop)?;
        if answers.missed_deadline && matches!(self.cfg.pacing, Pacing::Realtime { .. }) {
            self.summary.deadline_misses += 1;
        }
        self.round_trips.push(sample_start.elapsed().as_secs_f64() * 1e6);
        self.take_back(k);
        self.apply_commands(k)?;
        self.check_divergence()?;
        self.plant.advance(&self.params, k)?;
        if let Some(log) = self.thrusters.as_mut() {
            for (id, applied) in self.done.roster.ids.iter().zip(&self.plant.applied) {
                log.push(&ThrustRow { step: k, follower: *id, applied: (*applied).into() })?;
            }
        }
        self.summary.steps = k + 1;
        if k.is_multiple_of(256) {
            self.bar.set_position(k);
        }
        Ok(if k + 1 == self.params.steps { Flow::Done(()) } else { Flow::Continue })
    }

    /// Allocates the room of one sample in every recording of the physics: its states, its
    /// link samples, its applied thrust ([`BinWriter::reserve`]).
    fn reserve_sample(&mut self) -> Result<(), Error> {
        let n = self.done.roster.ids.len();
        self.log.reserve((n + 1) * STATE_RECORD_MAX)?;
        if let Some(log) = self.links.log.as_mut() {
            log.reserve(self.links.network.edges() * LINK_RECORD_MAX)?;
        }
        if let Some(air) = self.links.air.as_mut() {
            air.reserve(self.links.vehicles * TRANSMISSION_RECORD_MAX)?;
        }
        if let Some(log) = self.thrusters.as_mut() {
            log.reserve(n * THRUST_RECORD_MAX)?;
        }
        Ok(())
    }

    /// Sleeps until sample `k` is due (real time) and returns when the sample started; `None`
    /// when a stop or the launcher's death came meanwhile (the sleep is cut in slices of
    /// [`WAKE_SLICE`], so that even hours a sample stop at once).
    fn pace(&mut self, k: u64, stop: &AtomicBool) -> Option<Instant> {
        match self.cfg.pacing {
            Pacing::Realtime { factor, .. } => {
                let due = due_at(self.started, k, self.params.control.dt, factor);
                loop {
                    let now = Instant::now();
                    if now >= due {
                        break;
                    }
                    if stopping(stop) {
                        return None;
                    }
                    std::thread::sleep((due - now).min(WAKE_SLICE));
                }
                self.jitter.push(Instant::now().saturating_duration_since(due).as_secs_f64() * 1e6);
                Some(Instant::now())
            }
            Pacing::Lockstep { .. } => Some(Instant::now()),
        }
    }

    /// A restarted follower is taken back on its first step-done.
    fn take_back(&mut self, k: u64) {
        for &id in &self.done.answers.returned {
            if let Some(&i) = self.done.roster.position.get(&id) {
                self.plant.set_alive(i, true, self.faults.plan.on_death);
                self.faults.awaiting_return.retain(|x| *x != id);
                if let Some(f) =
                    self.faults.log.iter_mut().rev().find(|f| f.follower == id && f.kind == FaultKind::Restart)
                {
                    f.detected_at_s = Some(self.params.time(k));
                }
            }
        }
    }

    /// Applies every command that came in (held until the next), counting the late ones.
    fn apply_commands(&mut self, k: u64) -> Result<(), Error> {
        for (i, sub) in self.thrust.iter().enumerate() {
            while let Some(sample) = sub.receive().map_err(runtime::receive_err("thrust"))? {
                if sample.step < k {
                    self.summary.late_commands += 1;
                }
                self.plant.command(i, &sample.thrust);
            }
        }
        Ok(())
    }

    /// A follower's sample that is not finite (it ran `muv sim`'s check and said so): the
    /// earliest, then the first in scenario order, is the run's divergence, as in `muv sim`.
    fn check_divergence(&mut self) -> Result<(), Error> {
        let diverged = &mut self.done.answers.diverged;
        diverged.sort_unstable();
        let ids = &self.done.roster.ids;
        let first = diverged.iter().find_map(|&(step, i, code)| {
            let what = Departure::NotFinite(Quantity::from_code(code)?);
            Some(Divergence { step, at_s: self.params.time(step), follower: ids[i], what })
        });
        match first {
            Some(d) => Err(d.into()),
            None => Ok(()),
        }
    }

    /// [`Process::stop`].
    fn finish(mut self, result: Result<(), Error>) -> Result<PhysicsSummary, Error> {
        let result = match result {
            Err(Error::Diverged(d)) => {
                self.summary.diverged = Some(d);
                Ok(())
            }
            // So is a disk that filled: the run stopped at the sample it could not record, and
            // the launcher says so.
            Err(Error::Record(e)) if e.no_space_path().is_some() => {
                let path = std::path::Path::new(e.no_space_path().unwrap_or_default());
                self.summary.no_space = Some(NoSpace::at(path, self.summary.steps, self.params.control.dt));
                self.summary.error = Some(e.to_string());
                Ok(())
            }
            other => other,
        };
        // A hung follower ended the run: a fault of its own, at the sample it did not answer.
        if let Err(Error::Hung { followers, step, .. }) = &result {
            let at_s = *step as f64 * self.params.control.dt;
            self.faults.log.extend(followers.iter().map(|id| Fault {
                kind: FaultKind::Hang,
                follower: *id,
                at_s,
                detected_at_s: Some(at_s),
                policy: None,
                duration_s: None,
            }));
        }
        let summary = &mut self.summary;
        summary.wall_s = self.started.elapsed().as_secs_f64();
        self.bar.finish_and_clear();
        summary.round_trip_us = runtime::percentiles(&mut self.round_trips);
        summary.jitter_us = runtime::percentiles(&mut self.jitter);
        if let Err(e) = &result {
            summary.error = Some(e.to_string());
        }
        summary.launcher_gone = crate::runtime::process::parent_gone();
        summary.faults = self.faults.log.clone();
        summary.detection_ms = self.faults.detection_ms.clone();
        summary.links = self.links.network.stats();
        summary.medium = self.links.network.medium_stats();
        // Whatever happened, tell everyone the run is over and keep what was recorded.
        let _ = ipc::publish(&self.control, ControlMsg::new(ControlKind::Stop, summary.steps, self.hash));
        let _ = self.done.lockstep.announce_control();
        for (_, child) in &mut self.faults.restarted {
            let until = Instant::now() + Duration::from_secs(2);
            while matches!(child.try_wait(), Ok(None)) && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(5));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        let PhysicsProcess { log, thrusters, summary, cfg, links, summary_room, .. } = self;
        log.finish()?;
        if let Some(log) = links.log {
            log.finish()?;
        }
        if let Some(air) = links.air {
            air.finish()?;
        }
        if let Some(t) = thrusters {
            t.finish()?;
        }
        runtime::write_json(&cfg.dir.physics_summary(), &summary)?;
        drop(summary_room);
        result.map(|()| summary)
    }
}

/// The physics' own ports: the fleet's state publisher (the leader first, then the followers
/// `ids`), a thrust subscriber per follower and the control publisher; their services go into
/// `services`.
struct Ports {
    fleet: Pub<[StateMsg]>,
    thrust: Vec<Sub<ThrustMsg>>,
    control: Pub<ControlMsg>,
}

impl Ports {
    fn open(node: &ipc::IpcNode, ids: &[u32], services: &mut ipc::Services) -> Result<Self, Error> {
        let n = ids.len();
        let service = ipc::open_fleet_state(node, n)?;
        let fleet = ipc::create_slice_publisher(node, &service, ipc::fleet_len(n), RECLAIM_TIMEOUT)?;
        services.fleet = Some(service);
        let mut thrust = Vec::with_capacity(n);
        for id in ids {
            let service = ipc::open_thrust(node, *id, n)?;
            thrust.push(ipc::create_subscriber(node, &service, RECLAIM_TIMEOUT)?);
            services.thrust.push(service);
        }
        let control_service = ipc::open_control(node, n)?;
        let control = ipc::create_publisher(node, &control_service, RECLAIM_TIMEOUT)?;
        services.control = Some(control_service);
        Ok(Ports { fleet, thrust, control })
    }
}

/// What the physics records besides its ports: states.bin, the room of physics.json and, with
/// thruster faults, thrusters.bin.
struct Recordings {
    log: BinWriter<StateSample>,
    summary_room: atomic::Reservation,
    thrusters: Option<BinWriter<ThrustRow>>,
}

impl Recordings {
    /// Creates the recordings of `scenario`'s run in `dir`, with room for the whole run up
    /// front (sparse: allocated a sample at a time, see `reserve_sample`); a killed
    /// physics loses nothing.
    fn create(dir: &RunDir, scenario: &Scenario, params: &FleetParams, plant: &Plant) -> Result<Self, Error> {
        let n = scenario.file.followers.len();
        let log_bytes = params.steps as usize * (n + 1) * STATE_RECORD_MAX;
        let log = BinWriter::<StateSample>::create(&dir.states_bin(), log_bytes)?;
        // The summary's room, taken now: a disk that fills during the run still takes it.
        let summary_room =
            atomic::reserve(&dir.physics_summary(), crate::output::room::physics_summary_size(scenario))?;
        let thrusters = if plant.has_thruster_faults() {
            let bytes = params.steps as usize * n * THRUST_RECORD_MAX;
            Some(BinWriter::<ThrustRow>::create(&dir.thrusters_bin(), bytes)?)
        } else {
            None
        };
        Ok(Recordings { log, summary_room, thrusters })
    }
}

/// Start-up: every follower `ids` says hello (repeatedly, so none is lost), and the monitor has
/// subscribed to every thrust service, before the first state goes out; an external follower
/// (`commands`) that does not join in time is named. `stop` meanwhile is
/// [`Error::InterruptedStarting`].
fn await_start(
    lockstep: &PhysicsLockstep,
    ids: &[u32],
    services: &ipc::Services,
    commands: &std::collections::BTreeMap<u32, Vec<String>>,
    cfg: &PhysicsConfig,
    stop: &AtomicBool,
) -> Result<(), Error> {
    // (and to every delivery service: it counts the packets that really arrived)
    let monitor_ready = || {
        services.thrust.iter().all(|s| s.dynamic_config().number_of_subscribers() >= 2)
            && services.deliveries.iter().all(|s| s.dynamic_config().number_of_subscribers() >= 2)
    };
    let joining = Joining {
        startup: runtime::STARTUP_TIMEOUT,
        dir: &cfg.dir,
        commands,
        timeout: cfg.join_timeout,
        restarted: &[],
    };
    match await_hellos(lockstep, ids.to_vec(), monitor_ready, stop, &joining)? {
        Hellos::All => Ok(()),
        Hellos::Stopped => Err(Error::InterruptedStarting { dir: cfg.dir.path().display().to_string() }),
        Hellos::TimedOut(pending) => Err(Error::StartupTimeout { pending, after: runtime::STARTUP_TIMEOUT }),
    }
}

/// Kills and restarts planned for sample `k`; returns the followers restarted.
fn inject(
    cfg: &PhysicsConfig,
    run: &ipc::RunId,
    k: u64,
    dt: f64,
    ids: &[u32],
    faults: &mut Faults,
) -> Result<Vec<u32>, Error> {
    let (dir, controller) = (&cfg.dir, cfg.controller);
    let kills: Vec<u32> = ids.iter().copied().filter(|id| faults.plan.kills_at(*id, k, dt)).collect();
    for id in kills {
        // A restarted process is the physics' own child; the first one is the launcher's.
        let pid = match faults.restarted.iter().rev().find(|(i, _)| *i == id) {
            Some((_, child)) => i32::try_from(child.id()).ok(),
            None => follower_pid(dir, id),
        };
        let Some(pid) = pid else {
            return Err(Error::NoProcess { follower: id });
        };
        // SAFETY: kill(2) with a pid of this run's follower; no memory is touched.
        unsafe {
            libc::kill(pid, libc::SIGKILL);
        }
        faults.killed_at.insert(id, Instant::now());
        let policy = faults.policy();
        faults.log.push(Fault {
            kind: FaultKind::Kill,
            follower: id,
            at_s: k as f64 * dt,
            detected_at_s: None,
            policy,
            duration_s: None,
        });
    }
    let restarts: Vec<u32> = ids.iter().copied().filter(|id| faults.plan.restarts_at(*id, k, dt)).collect();
    for &id in &restarts {
        // The same program again: muv's follower, or the user's with the sample it joins at.
        let mut command = match faults.commands.get(&id) {
            Some(c) => {
                let program = process::FollowerProgram {
                    id,
                    command: c,
                    controller,
                    wakeup: cfg.wakeup,
                    delivered: faults.delivered,
                };
                program.command(run, dir, Some(k))?
            }
            None => PackConfig {
                dir: dir.clone(),
                ids: vec![id],
                controller,
                restart_at: Some(k),
                wakeup: cfg.wakeup,
                of_agent: false,
            }
            .command(run)?,
        };
        let child = command
            .spawn()
            .map_err(|source| Error::Spawn { role: format!("the new process of follower {id} (--restart)"), source })?;
        faults.restarted.push((id, child));
        faults.awaiting_return.push(id);
        faults.log.push(Fault {
            kind: FaultKind::Restart,
            follower: id,
            at_s: k as f64 * dt,
            detected_at_s: None,
            policy: None,
            duration_s: None,
        });
    }
    Ok(restarts)
}

/// A follower found dead at `t`: the detection of a planned kill, or a death from outside.
fn record_death(faults: &mut Faults, id: u32, t: f64) {
    if let Some(at) = faults.killed_at.remove(&id) {
        faults.detection_ms.push(at.elapsed().as_secs_f64() * 1e3);
        if let Some(f) = faults.log.iter_mut().rev().find(|f| f.follower == id && f.kind == FaultKind::Kill) {
            f.detected_at_s = Some(t);
            return;
        }
    }
    let policy = faults.policy();
    faults.log.push(Fault {
        kind: FaultKind::Death,
        follower: id,
        at_s: t,
        detected_at_s: Some(t),
        policy,
        duration_s: None,
    });
}

/// How a wait for hellos ended.
enum Hellos {
    /// Every follower said hello (and the condition held).
    All,
    /// The stop flag came first.
    Stopped,
    /// The start-up timeout passed; these followers were still silent.
    TimedOut(Vec<u32>),
}

/// What a wait for hellos knows of the followers that are programs of the user's: their
/// commands, how long they may take, and the processes the physics restarted (its children).
struct Joining<'j> {
    // How long the hellos may go without one more follower joining.
    startup: Duration,
    dir: &'j RunDir,
    commands: &'j std::collections::BTreeMap<u32, Vec<String>>,
    timeout: Duration,
    restarted: &'j [(u32, std::process::Child)],
}

impl Joining<'_> {
    /// Follower `id`'s program, if it is one of the user's, as a shell shows it.
    fn command(&self, id: u32) -> Option<String> {
        self.commands.get(&id).map(|c| process::shown(c))
    }

    /// Whether a pending follower program ended before joining, and how (`None`: still runs, or
    /// not known).
    fn ended(&self, id: u32) -> Option<String> {
        if let Some((_, child)) = self.restarted.iter().rev().find(|(i, _)| *i == id) {
            // A child that ended stays a zombie until its parent reaps it: `/proc` would still
            // show it, so ask the kernel without reaping (`waitid` with `WNOWAIT`).
            return exited_child(child.id());
        }
        let pid = follower_pid(self.dir, id)?;
        // The launcher's child: a zombie (state Z) or gone once it ended.
        match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
            Err(_) => Some("its process is gone".into()),
            Ok(stat) => match stat.rsplit_once(')').and_then(|(_, rest)| rest.trim_start().chars().next()) {
                Some('Z' | 'X') => Some("its process exited".into()),
                _ => None,
            },
        }
    }

    /// The error for a pending follower program that ended or is past the join timeout.
    fn check(&self, pending: &[u32], since: Instant) -> Result<(), Error> {
        for &id in pending {
            let Some(command) = self.command(id) else { continue };
            let log = self.dir.follower_log(id);
            if let Some(status) = self.ended(id) {
                let tail = log_tail(&log, 5);
                return Err(Error::FollowerExited {
                    follower: id,
                    command,
                    status,
                    log: log.display().to_string(),
                    tail,
                });
            }
            if since.elapsed() >= self.timeout {
                return Err(Error::JoinTimeout {
                    follower: id,
                    command,
                    after: self.timeout,
                    log: log.display().to_string(),
                });
            }
        }
        Ok(())
    }
}

/// How the physics' own child `pid` ended, if it did, without reaping it.
fn exited_child(pid: u32) -> Option<String> {
    let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
    // SAFETY: waitid(2) writes only into `info`, which lives across the call; WNOWAIT leaves
    // the child to be reaped by `Faults::restarted`'s owner.
    let r = unsafe { libc::waitid(libc::P_PID, pid, &mut info, libc::WEXITED | libc::WNOHANG | libc::WNOWAIT) };
    // SAFETY: `si_pid` and `si_status` are valid for a `waitid` that returned a child's state.
    let (found, status, code) = unsafe { (info.si_pid(), info.si_status(), info.si_code) };
    if r != 0 || found == 0 {
        return None;
    }
    Some(match code {
        libc::CLD_EXITED => format!("exit code {status}"),
        _ => format!("killed by signal {status}"),
    })
}

/// The last `n` lines of a log file, each indented on a line of its own (empty if none).
fn log_tail(path: &std::path::Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].iter().map(|l| format!("\n    {l}")).collect()
}

/// Waits for a hello from each of `pending` and for `ready()`, until `joining.startup` passes
/// without one more follower joining
/// (followers repeat their hellos until their first sample, so a lost one is sent again). A
/// hello of another protocol version is refused; a follower program of the user's that ends
/// before it joins, or is silent past its join timeout, ends the wait with that error.
fn await_hellos(
    lockstep: &PhysicsLockstep,
    mut pending: Vec<u32>,
    ready: impl Fn() -> bool,
    stop: &AtomicBool,
    joining: &Joining<'_>,
) -> Result<Hellos, Error> {
    let started = Instant::now();
    let mut until = started + joining.startup;
    let mut foreign = None;
    let mut left = pending.len();
    while !pending.is_empty() || !ready() {
        // Followers still joining: the timeout counts from the last one that did.
        if pending.len() < left {
            left = pending.len();
            until = Instant::now() + joining.startup;
        }
        if stopping(stop) {
            return Ok(Hellos::Stopped);
        }
        joining.check(&pending, started)?;
        if Instant::now() >= until {
            return Ok(Hellos::TimedOut(pending));
        }
        let wait = (Instant::now() + Duration::from_millis(20)).min(until);
        wait_done(lockstep, HELLO_STEP, &mut pending, wait, &mut |m| {
            if m.protocol != ipc::PROTOCOL_VERSION && foreign.is_none() {
                foreign = Some((m.id, m.protocol));
            }
        })?;
        if let Some((follower, theirs)) = foreign {
            return Err(Error::ProtocolMismatch { follower, theirs, ours: ipc::PROTOCOL_VERSION });
        }
    }
    Ok(Hellos::All)
}

/// [`wait_done`] in slices of [`WAKE_SLICE`]: `Some(all in)` at `deadline` or once all are in,
/// `None` as soon as the run must stop (a signal, the launcher's death), however far `deadline`.
fn wait_done_or_stop(
    lockstep: &PhysicsLockstep,
    step: u64,
    waiting: &mut Vec<u32>,
    deadline: Instant,
    note: &mut dyn FnMut(&StepDoneMsg),
    stop: &AtomicBool,
) -> Result<Option<bool>, Error> {
    loop {
        let slice = after(Instant::now(), WAKE_SLICE).min(deadline);
        if wait_done(lockstep, step, waiting, slice, &mut *note)? {
            return Ok(Some(true));
        }
        if Instant::now() >= deadline {
            return Ok(Some(false));
        }
        if stopping(stop) {
            return Ok(None);
        }
    }
}

/// Waits for the step-dones of `step`; a signal interrupting the wait is not an error (the stop
/// flag ends the run at the next sample), so the wait goes on to its deadline.
fn wait_done(
    lockstep: &PhysicsLockstep,
    step: u64,
    waiting: &mut Vec<u32>,
    deadline: Instant,
    note: &mut dyn FnMut(&StepDoneMsg),
) -> Result<bool, Error> {
    loop {
        match lockstep.wait_step_done(step, waiting, deadline, &mut *note) {
            Err(ipc::IpcError::Interrupted) => continue,
            other => return Ok(other?),
        }
    }
}
