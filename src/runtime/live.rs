//! `muv replay RUN_DIR --live`: a recorded run played back on iceoryx2, paced at a chosen
//! multiple of real time, so that a program written for a live `muv run` watches a past one.
//!
//! The replay takes a prefix of its own ([`RunId`]: a fresh one, or `--prefix`) and publishes
//! what the run's processes published, on the same services with the same settings
//! ([`ipc::open_fleet_state`], [`ipc::open_thrust`], [`ipc::open_control`]): the fleet's states of
//! each sample as the physics sent them ([`state_msg`]), each follower's commands at the samples
//! its trigger fired, as its process sent them, and a stop at the end. The step-ready wake-ups of
//! the lockstep are not replayed: a watcher polls, or waits on its own clock.
//!
//! Nothing of it survives: at the end (or at Ctrl-C) its ports and node go, and its files are
//! removed unless a watcher's node still holds them (that watcher then removes them when it
//! leaves, as examples/live_replay.rs does).

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::error::Error;
use crate::ipc::{self, ControlKind, ControlMsg, IpcNode, Pub, PubSubService, Role, RunId, StateMsg, ThrustMsg};
use crate::output::record::RunRecord;
use crate::output::report::Report;
use crate::output::run_dir::RunDir;
use crate::paper::math::Num;
use crate::runtime::config_hash;
use crate::runtime::physics::state_msg;

/// A validated `muv replay --live` request.
#[derive(Debug, Clone)]
pub struct LiveConfig {
    /// The run directory to play back.
    pub dir: RunDir,
    /// Pace, multiples of real time (> 0; 1 = as the run went in real time).
    pub speed: f64,
    /// The iceoryx2 prefix to publish under; `None`: a fresh one.
    pub prefix: Option<String>,
}

/// What a live replay published.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveSummary {
    /// The prefix it published under.
    pub prefix: String,
    /// Samples played.
    pub steps: u64,
    /// Simulated time of the last sample played, s.
    pub t_s: f64,
    /// State messages published.
    pub states: u64,
    /// Thrust commands published.
    pub commands: u64,
    /// Stopped by a signal before the end.
    pub interrupted: bool,
}

/// The prefix a live replay will publish under (checked, before anything starts).
pub fn prefix_of(cfg: &LiveConfig) -> Result<RunId, Error> {
    match &cfg.prefix {
        Some(p) => RunId::parse(p).map_err(|source| Error::Prefix { source }),
        None => Ok(RunId::generate()),
    }
}

/// Plays `cfg.dir` back on `run`'s services; `started` is told the prefix once every service
/// is open (so a caller can say where to listen); `stop` ends it at the next sample.
pub fn play(
    cfg: &LiveConfig,
    run: &RunId,
    stop: &AtomicBool,
    started: impl FnOnce(&RunId),
) -> Result<LiveSummary, Error> {
    let range = |why: String| Error::OutOfRange { flag: "--speed", value: Num(cfg.speed).to_string(), why };
    if !(cfg.speed.is_finite() && cfg.speed > 0.0) {
        return Err(range("must be a finite number > 0".into()));
    }
    let (report, record) = cfg.dir.read_record()?;
    let hash = config_hash(&cfg.dir)?;
    let dt = report.dt;
    // The whole playback's wall time must be one an instant can reach (no panic, no wrap).
    let last = record.states.last().map_or(0, |s| s.step);
    let wall = last as f64 * dt / cfg.speed;
    let fits = Duration::try_from_secs_f64(wall).ok().and_then(|d| Instant::now().checked_add(d));
    if fits.is_none() || wall > crate::runtime::launch::MAX_REALTIME_WALL_S {
        let most = crate::runtime::launch::MAX_REALTIME_WALL_S;
        return Err(range(format!("the playback would take {} s: at most {} s", Num(wall), Num(most))));
    }
    let ids: Vec<u32> = record.followers.iter().map(|(id, _)| *id).collect();
    // The fleet's size, a follower without a recording counted: the services are the run's.
    let n = report.followers.len();

    let playback = Playback { record: &record, dt, speed: cfg.speed, hash, n, stop };
    let result = (|| {
        let ports = LivePorts::open(run, &report, &ids, n)?;
        started(run);
        playback.publish(run, &ports)
    })();
    // Ports, services and node are gone here; a watcher still attached keeps the files, and
    // removes them when it leaves.
    match ipc::remove_run_files(run.prefix()) {
        Ok(_) | Err(ipc::IpcError::RunStillAlive { .. }) => {}
        Err(e) => return Err(e.into()),
    }
    result
}

/// The replay's ports, on a node of the physics' role: the fleet's state publisher, a thrust
/// publisher per follower with a recording, and the control publisher.
struct LivePorts {
    control: Pub<ControlMsg>,
    _control_service: PubSubService<ControlMsg>,
    // (publisher, service), in the order of the recorded followers.
    thrusts: Vec<(Pub<ThrustMsg>, PubSubService<ThrustMsg>)>,
    fleet: Pub<[StateMsg]>,
    _fleet_service: PubSubService<[StateMsg]>,
    // Last: the ports above go before their node.
    _node: IpcNode,
}

impl LivePorts {
    /// Opens the services of a fleet of `n` followers under `run`: the states of the leader
    /// and of `report`'s followers, the thrust of the recorded followers `ids`, the control.
    fn open(run: &RunId, report: &Report, ids: &[u32], n: usize) -> Result<Self, Error> {
        let node = ipc::create_node(&run.config()?, Role::Physics)?;
        // Every vehicle's states are in states.bin, those of a follower without a recording too.
        debug_assert_eq!(report.followers.len(), n);
        let fleet_service = ipc::open_fleet_state(&node, n)?;
        let fleet = ipc::create_slice_publisher(&node, &fleet_service, ipc::fleet_len(n), ipc::RECLAIM_TIMEOUT)?;
        let mut thrusts = Vec::with_capacity(n);
        for id in ids {
            let service = ipc::open_thrust(&node, *id, n)?;
            thrusts.push((ipc::create_publisher(&node, &service, ipc::RECLAIM_TIMEOUT)?, service));
        }
        let control_service = ipc::open_control(&node, n)?;
        let control = ipc::create_publisher(&node, &control_service, ipc::RECLAIM_TIMEOUT)?;
        Ok(LivePorts {
            control,
            _control_service: control_service,
            thrusts,
            fleet,
            _fleet_service: fleet_service,
            _node: node,
        })
    }
}

/// A recorded run played back: what was recorded, its sample period `dt` (s), the pace
/// (`speed` × real time), its configuration's hash, its fleet's size and the stop flag.
struct Playback<'a> {
    record: &'a RunRecord,
    dt: f64,
    speed: f64,
    hash: u64,
    n: usize,
    stop: &'a AtomicBool,
}

impl Playback<'_> {
    /// Publishes the start, every sample at its time (until a stop), then the stop.
    fn publish(&self, run: &RunId, ports: &LivePorts) -> Result<LiveSummary, Error> {
        let (record, dt) = (self.record, self.dt);
        ipc::publish(&ports.control, ControlMsg::new(ControlKind::Start, 0, self.hash))?;
        let mut out = LiveSummary {
            prefix: run.prefix().to_owned(),
            steps: 0,
            t_s: 0.0,
            states: 0,
            commands: 0,
            interrupted: false,
        };
        // Each follower's samples in step order, walked with a cursor.
        let mut cursors = vec![0usize; self.n];
        let begin = Instant::now();
        let mut k = 0;
        while k < record.states.len() {
            if self.stop.load(Ordering::SeqCst) {
                out.interrupted = true;
                break;
            }
            let step = record.states[k].step;
            if !self.wait_until_due(begin, step) {
                out.interrupted = true;
                break;
            }
            k = self.publish_states(ports, k, &mut out)?;
            self.publish_commands(ports, step, &mut cursors, &mut out)?;
            out.steps += 1;
            out.t_s = step as f64 * dt;
        }
        ipc::publish(&ports.control, ControlMsg::new(ControlKind::Stop, out.steps, self.hash))?;
        Ok(out)
    }

    /// Sleeps until sample `step` is due, step·dt/speed after `begin` (never early); false when
    /// a stop came. The sleep is cut in slices so that a stop ends even a slow playback at once.
    fn wait_until_due(&self, begin: Instant, step: u64) -> bool {
        let due = begin + Duration::try_from_secs_f64(step as f64 * self.dt / self.speed).unwrap_or_default();
        while let Some(wait) = due.checked_duration_since(Instant::now()).filter(|w| !w.is_zero()) {
            if self.stop.load(Ordering::SeqCst) {
                break;
            }
            std::thread::sleep(wait.min(crate::runtime::physics::WAKE_SLICE));
        }
        !self.stop.load(Ordering::SeqCst)
    }

    /// Publishes the states of the sample that starts at `record.states[k]`; returns the index
    /// of the next sample's first.
    fn publish_states(&self, ports: &LivePorts, mut k: usize, out: &mut LiveSummary) -> Result<usize, Error> {
        let states = &self.record.states;
        let step = states[k].step;
        let start = k;
        while k < states.len() && states[k].step == step {
            k += 1;
        }
        // The sample as the physics published it: every vehicle, the leader first.
        let sample: Vec<StateMsg> = states[start..k].iter().map(|s| state_msg(s, self.dt)).collect();
        ipc::publish_slice(&ports.fleet, &sample)?;
        out.states += sample.len() as u64;
        Ok(k)
    }

    /// Publishes the command of every follower whose trigger fired at `step`, moving each
    /// follower's cursor up to it.
    fn publish_commands(
        &self,
        ports: &LivePorts,
        step: u64,
        cursors: &mut [usize],
        out: &mut LiveSummary,
    ) -> Result<(), Error> {
        let dt = self.dt;
        for (f, (id, samples)) in self.record.followers.iter().enumerate() {
            while cursors[f] < samples.len() && samples[cursors[f]].step < step {
                cursors[f] += 1;
            }
            if let Some(x) = samples.get(cursors[f]).filter(|x| x.step == step && x.event) {
                let msg = ThrustMsg::new(step, step as f64 * dt, *id, x.seq, x.tau, x.thrust);
                ipc::publish(&ports.thrusts[f].0, msg)?;
                out.commands += 1;
            }
        }
        Ok(())
    }
}
