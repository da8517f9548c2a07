//! `muv-physics`: owns every vehicle state, publishes it each sample, applies the followers'
//! held commands (clamped by the thrusters) and integrates: the [`Plant`] of `muv sim`, with
//! shared memory in place of function calls.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::PortFactory;

use crate::error::Error;
use crate::fleet::engine::{Departure, Divergence, FleetParams, Plant, Quantity, StateSample};
use crate::fleet::fault::FaultPlan;
use crate::ipc::{
    self, ControlKind, ControlMsg, HELLO_STEP, PhysicsLockstep, Pub, RECLAIM_TIMEOUT, Role, StateMsg, StepDoneMsg, Sub,
    ThrustMsg,
};
use crate::output::record::BinWriter;
use crate::output::report::Fault;
use crate::output::run_dir::RunDir;
use crate::paper::control::ControllerKind;
use crate::runtime::process::ProcessRole;
use crate::runtime::{self, PhysicsSummary, ipc_err};

/// How the physics paces the samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Wait for every live follower's step-done (deterministic).
    Lockstep {
        /// A follower silent this long is checked for liveness.
        deadline: Duration,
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

/// A validated `muv-physics` request.
#[derive(Debug, Clone)]
pub struct PhysicsConfig {
    /// The run directory (holds scenario.toml; receives states.bin and physics.json).
    pub dir: PathBuf,
    /// Pacing.
    pub pacing: Pacing,
    /// No progress bar.
    pub quiet: bool,
    /// Faults to inject.
    pub faults: FaultPlan,
    /// The law a restarted follower runs.
    pub controller: ControllerKind,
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

/// The pid of follower `id` from the launcher's `processes.json`.
fn follower_pid(dir: &std::path::Path, id: u32) -> Option<i32> {
    let v: serde_json::Value = runtime::read_json(&RunDir::new(dir).processes()).ok()?;
    v["followers"][id.to_string()].as_i64().and_then(|p| i32::try_from(p).ok())
}

/// What the physics tracks of the faults of a run.
struct Faults {
    plan: FaultPlan,
    log: Vec<Fault>,
    killed_at: std::collections::BTreeMap<u32, Instant>,
    restarted: Vec<(u32, std::process::Child)>,
    awaiting_return: Vec<u32>,
    detection_ms: Vec<f64>,
}

impl Faults {
    fn policy(&self) -> Option<String> {
        Some(self.plan.policy_name().into())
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

struct Ports {
    states: Vec<Pub<StateMsg>>,
    thrust: Vec<Sub<ThrustMsg>>,
    control: Pub<ControlMsg>,
    lockstep: PhysicsLockstep,
    // Kept alive for the run: dropping a port factory closes the service.
    _services: Vec<Box<dyn std::any::Any>>,
}

/// Runs the physics of a run to its end (or to a stop signal).
///
/// `stop` is raised by the binary's signal handler (SIGINT, SIGTERM, SIGHUP): the run ends
/// cleanly at the next sample and every process is told.
pub fn run(cfg: &PhysicsConfig, stop: &AtomicBool) -> Result<PhysicsSummary, Error> {
    runtime::quiet_iceoryx2_logs();
    let scenario = runtime::load_run_scenario(&cfg.dir)?;
    let run = runtime::run_from_env()?;
    let icfg = run.config().map_err(ipc_err)?;
    let node = ipc::create_node(&icfg, Role::Physics).map_err(ipc_err)?;
    let n = scenario.file.followers.len();
    let ids = scenario.follower_ids();
    // The physics needs the vehicle, the thrusters, the leader and f(t); the law is irrelevant.
    let params = FleetParams::new(&scenario, ControllerKind::AfxdoEt);
    let dt = params.control.dt;
    let hash = runtime::config_hash(&cfg.dir)?;

    let mut services: Vec<Box<dyn std::any::Any>> = Vec::new();
    let mut states = Vec::with_capacity(n + 1);
    for id in std::iter::once(0).chain(ids.iter().copied()) {
        let service = ipc::open_state(&node, id, n).map_err(ipc_err)?;
        states.push(ipc::create_publisher(&node, &service, RECLAIM_TIMEOUT).map_err(ipc_err)?);
        services.push(Box::new(service));
    }
    let mut thrust = Vec::with_capacity(n);
    let mut thrust_services = Vec::with_capacity(n);
    for id in &ids {
        let service = ipc::open_thrust(&node, *id, n).map_err(ipc_err)?;
        thrust.push(ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT).map_err(ipc_err)?);
        thrust_services.push(service);
    }
    let control_service = ipc::open_control(&node, n).map_err(ipc_err)?;
    let control = ipc::create_publisher(&node, &control_service, RECLAIM_TIMEOUT).map_err(ipc_err)?;
    services.push(Box::new(control_service));
    let lockstep = PhysicsLockstep::new(&node, n).map_err(ipc_err)?;
    let ports = Ports { states, thrust, control, lockstep, _services: services };

    // Start-up: every follower says hello (repeatedly, so none is lost), and the monitor has
    // subscribed to every thrust service, before the first state goes out.
    let monitor_ready = || thrust_services.iter().all(|s| s.dynamic_config().number_of_subscribers() >= 2);
    match await_hellos(&ports.lockstep, ids.clone(), monitor_ready, stop)? {
        Hellos::All => {}
        Hellos::Stopped => return Err(Error::Runtime("interrupted during start-up".into())),
        Hellos::TimedOut(pending) => {
            return Err(Error::Runtime(format!(
                "start-up timed out after {:?}: no hello from followers {pending:?} or no monitor",
                runtime::STARTUP_TIMEOUT
            )));
        }
    }
    ipc::publish(&ports.control, ControlMsg::new(ControlKind::Start, 0, hash)).map_err(ipc_err)?;

    let mut plant = Plant::new(&scenario);
    let last_heard: Vec<std::cell::Cell<Instant>> = ids.iter().map(|_| std::cell::Cell::new(Instant::now())).collect();
    let mut faults = Faults {
        plan: cfg.faults.clone(),
        log: Vec::new(),
        killed_at: Default::default(),
        restarted: Vec::new(),
        awaiting_return: Vec::new(),
        detection_ms: Vec::new(),
    };
    // Room for the whole run up front (≈ 170 B per state); a killed physics loses nothing.
    let log_bytes = params.steps as usize * (n + 1) * 180;
    let mut log = BinWriter::<StateSample>::create(&RunDir::new(&cfg.dir).states_bin(), log_bytes)?;
    let mut summary = PhysicsSummary::default();
    let mut round_trips = Vec::with_capacity(params.steps as usize);
    let mut jitter = Vec::new();
    let mut snapshot = Vec::with_capacity(n + 1);
    // Reused every sample: the per-sample loop allocates nothing.
    let mut waiting: Vec<u32> = Vec::with_capacity(n);
    if matches!(cfg.pacing, Pacing::Realtime { .. }) {
        // The default 50 µs timer slack of a normal thread is added to every paced sleep.
        // SAFETY: prctl(PR_SET_TIMERSLACK) only changes this thread's timer slack.
        unsafe {
            libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong);
        }
    }
    let bar = crate::progress::bar(params.steps, cfg.quiet);
    let started = Instant::now();
    let result = (|| -> Result<(), Error> {
        for k in 0..params.steps {
            if stopping(stop) {
                summary.interrupted = true;
                break;
            }
            let sample_start = match cfg.pacing {
                Pacing::Realtime { factor, .. } => {
                    let due = started + Duration::from_secs_f64(k as f64 * dt / factor);
                    let now = Instant::now();
                    if due > now {
                        std::thread::sleep(due - now);
                    }
                    jitter.push(Instant::now().saturating_duration_since(due).as_secs_f64() * 1e6);
                    Instant::now()
                }
                Pacing::Lockstep { .. } => Instant::now(),
            };
            let restarted = inject(&cfg.dir, &run, k, dt, &ids, cfg.controller, &mut faults)?;
            if matches!(cfg.pacing, Pacing::Lockstep { .. }) && !restarted.is_empty() {
                // Lockstep does not let simulated time run while a new process starts: it joins
                // at exactly its restart sample, as in `muv sim` (real time cannot wait).
                match await_hellos(&ports.lockstep, restarted.clone(), || true, stop)? {
                    Hellos::All => {}
                    Hellos::Stopped => {
                        summary.interrupted = true;
                        return Ok(());
                    }
                    Hellos::TimedOut(pending) => {
                        return Err(Error::Runtime(format!(
                            "restarted followers {pending:?} sent no hello in {:?}",
                            runtime::STARTUP_TIMEOUT
                        )));
                    }
                }
            }
            plant.states(&params, k, &mut snapshot)?;
            for (publisher, s) in ports.states.iter().zip(&snapshot) {
                ipc::publish(publisher, state_msg(s, dt)).map_err(ipc_err)?;
            }
            ports.lockstep.announce().map_err(ipc_err)?;
            snapshot.iter().try_for_each(|s| log.push(s))?;

            waiting.clear();
            waiting.extend(ids.iter().zip(&plant.alive).filter(|(_, a)| **a).map(|(id, _)| *id));
            if matches!(cfg.pacing, Pacing::Lockstep { .. }) {
                waiting.extend(&restarted);
            }
            let deadline = match cfg.pacing {
                Pacing::Lockstep { deadline } => sample_start + deadline,
                Pacing::Realtime { factor, .. } => started + Duration::from_secs_f64((k + 1) as f64 * dt / factor),
            };
            let mut returned = Vec::new();
            // (step, position in scenario order, code) of every follower whose sample diverged.
            let mut diverged: Vec<(u64, usize, u32)> = Vec::new();
            let awaiting = faults.awaiting_return.clone();
            let mut note = |m: &StepDoneMsg| {
                if let Some(i) = ids.iter().position(|x| *x == m.id) {
                    last_heard[i].set(Instant::now());
                    if m.diverged != 0 && !m.is_hello() {
                        diverged.push((m.step, i, m.diverged));
                    }
                }
                if !m.is_hello() && awaiting.contains(&m.id) {
                    returned.push(m.id);
                }
            };
            let mut all_in = wait_done(&ports.lockstep, k, &mut waiting, deadline, &mut note)?;
            if !all_in && matches!(cfg.pacing, Pacing::Realtime { .. }) {
                summary.deadline_misses += 1;
            }
            // A follower that missed its deadline is asked about through node liveness; a dead
            // one is dropped from the run, a live one waited for (up to HANG_LIMIT in lockstep).
            while !all_in {
                // Only a follower silent for `silence` is a suspect, and one listing of the run's
                // nodes answers for all of them: a late sample in real time is just a miss.
                let silence = match cfg.pacing {
                    Pacing::Lockstep { deadline } => deadline,
                    Pacing::Realtime { silence, .. } => silence,
                };
                let suspects: Vec<u32> = waiting
                    .iter()
                    .copied()
                    .filter(|id| {
                        ids.iter().position(|x| x == id).is_some_and(|i| last_heard[i].get().elapsed() >= silence)
                    })
                    .collect();
                let dead: Vec<u32> = if suspects.is_empty() {
                    Vec::new()
                } else {
                    let alive = ipc::live_nodes(&icfg).map_err(ipc_err)?;
                    suspects.into_iter().filter(|id| !alive.contains(&Role::Follower(*id).node_name())).collect()
                };
                for id in &dead {
                    let i = ids.iter().position(|x| x == id).unwrap_or(0);
                    plant.set_alive(i, false, faults.plan.on_death);
                    record_death(&mut faults, *id, params.time(k));
                }
                if !dead.is_empty() {
                    let _ = ipc::cleanup_dead_nodes(&icfg);
                }
                waiting.retain(|id| !dead.contains(id));
                match cfg.pacing {
                    Pacing::Realtime { .. } => break,
                    Pacing::Lockstep { deadline } => {
                        if waiting.is_empty() {
                            break;
                        }
                        if sample_start.elapsed() > HANG_LIMIT {
                            return Err(Error::Runtime(format!(
                                "followers {waiting:?} are alive but sent no step-done for sample {k} in {HANG_LIMIT:?} (hung?)"
                            )));
                        }
                        let until = Instant::now() + deadline;
                        all_in = wait_done(&ports.lockstep, k, &mut waiting, until, &mut note)?;
                    }
                }
            }
            round_trips.push(sample_start.elapsed().as_secs_f64() * 1e6);
            // A restarted follower is taken back on its first step-done.
            for id in returned {
                if let Some(i) = ids.iter().position(|x| *x == id) {
                    plant.set_alive(i, true, faults.plan.on_death);
                    faults.awaiting_return.retain(|x| *x != id);
                    if let Some(f) = faults.log.iter_mut().rev().find(|f| f.follower == id && f.kind == "restart") {
                        f.detected_at_s = Some(params.time(k));
                    }
                }
            }
            for (i, sub) in ports.thrust.iter().enumerate() {
                while let Some(sample) = sub.receive().map_err(|e| Error::Runtime(format!("receive thrust: {e:?}")))? {
                    if sample.step < k {
                        summary.late_commands += 1;
                    }
                    plant.command(i, &sample.thrust);
                }
            }
            // A follower's sample that is not finite (it ran `muv sim`'s check and said so): the
            // earliest, then the first in scenario order, is the run's divergence, as in `muv sim`.
            diverged.sort_unstable();
            let first = diverged.iter().find_map(|&(step, i, code)| {
                let what = Departure::NotFinite(Quantity::from_code(code)?);
                Some(Divergence { step, at_s: params.time(step), follower: ids[i], what })
            });
            if let Some(d) = first {
                return Err(d.into());
            }
            plant.advance(&params, k)?;
            summary.steps = k + 1;
            if k % 256 == 0 {
                bar.set_position(k);
            }
        }
        Ok(())
    })();
    // A divergence is the run's result, not the physics' failure: the run ends cleanly (everyone
    // is told below) and the launcher states it.
    let result = match result {
        Err(Error::Diverged(d)) => {
            summary.diverged = Some(d);
            Ok(())
        }
        other => other,
    };
    summary.wall_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    summary.round_trip_us = runtime::percentiles(&mut round_trips);
    summary.jitter_us = runtime::percentiles(&mut jitter);
    if let Err(e) = &result {
        summary.error = Some(e.to_string());
    }
    summary.launcher_gone = crate::runtime::process::parent_gone();
    summary.faults = faults.log.clone();
    summary.detection_ms = faults.detection_ms.clone();
    // Whatever happened, tell everyone the run is over and keep what was recorded.
    let _ = ipc::publish(&ports.control, ControlMsg::new(ControlKind::Stop, summary.steps, hash));
    let _ = ports.lockstep.announce_control();
    for (_, child) in &mut faults.restarted {
        let until = Instant::now() + Duration::from_secs(2);
        while matches!(child.try_wait(), Ok(None)) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
    log.finish()?;
    runtime::write_json(&runtime::physics_summary_path(&cfg.dir), &summary)?;
    result.map(|()| summary)
}

/// Whether the run must stop now: a signal raised `stop`, or the launcher is dead. Its death
/// also arrives as SIGTERM (`PR_SET_PDEATHSIG`), but asking the kernel at every sample means
/// that not even a lost signal can leave the fleet flying with nobody to gather it.
fn stopping(stop: &AtomicBool) -> bool {
    stop.load(Ordering::SeqCst) || crate::runtime::process::parent_gone()
}

/// Kills and restarts planned for sample `k`; returns the followers restarted.
fn inject(
    dir: &std::path::Path,
    run: &ipc::RunId,
    k: u64,
    dt: f64,
    ids: &[u32],
    controller: ControllerKind,
    faults: &mut Faults,
) -> Result<Vec<u32>, Error> {
    let kills: Vec<u32> = ids.iter().copied().filter(|id| faults.plan.kills_at(*id, k, dt)).collect();
    for id in kills {
        // A restarted process is the physics' own child; the first one is the launcher's.
        let pid = match faults.restarted.iter().rev().find(|(i, _)| *i == id) {
            Some((_, child)) => i32::try_from(child.id()).ok(),
            None => follower_pid(dir, id),
        };
        let Some(pid) = pid else {
            return Err(Error::Runtime(format!("--kill {id}: no process known for follower {id}")));
        };
        // SAFETY: kill(2) with a pid of this run's follower; no memory is touched.
        unsafe {
            libc::kill(pid, libc::SIGKILL);
        }
        faults.killed_at.insert(id, Instant::now());
        let policy = faults.policy();
        faults.log.push(Fault {
            kind: "kill".into(),
            follower: id,
            at_s: k as f64 * dt,
            detected_at_s: None,
            policy,
            duration_s: None,
        });
    }
    let restarts: Vec<u32> = ids.iter().copied().filter(|id| faults.plan.restarts_at(*id, k, dt)).collect();
    for &id in &restarts {
        let child = ProcessRole::Follower
            .command(run)?
            .args(["--dir", &dir.display().to_string(), "--id", &id.to_string()])
            .args(["--controller", controller.name(), "--restart-at", &k.to_string()])
            .spawn()
            .map_err(|e| Error::Runtime(format!("cannot restart follower {id}: {e}")))?;
        faults.restarted.push((id, child));
        faults.awaiting_return.push(id);
        faults.log.push(Fault {
            kind: "restart".into(),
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
        if let Some(f) = faults.log.iter_mut().rev().find(|f| f.follower == id && f.kind == "kill") {
            f.detected_at_s = Some(t);
            return;
        }
    }
    let policy = faults.policy();
    faults.log.push(Fault {
        kind: "death".into(),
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
    /// [`runtime::STARTUP_TIMEOUT`] passed; these followers were still silent.
    TimedOut(Vec<u32>),
}

/// Waits up to [`runtime::STARTUP_TIMEOUT`] for a hello from each of `pending` and for `ready()`
/// (followers repeat their hellos until their first sample, so a lost one is sent again).
fn await_hellos(
    lockstep: &PhysicsLockstep,
    mut pending: Vec<u32>,
    ready: impl Fn() -> bool,
    stop: &AtomicBool,
) -> Result<Hellos, Error> {
    let until = Instant::now() + runtime::STARTUP_TIMEOUT;
    while !pending.is_empty() || !ready() {
        if stopping(stop) {
            return Ok(Hellos::Stopped);
        }
        if Instant::now() >= until {
            return Ok(Hellos::TimedOut(pending));
        }
        let wait = (Instant::now() + Duration::from_millis(20)).min(until);
        wait_done(lockstep, HELLO_STEP, &mut pending, wait, &mut |_| {})?;
    }
    Ok(Hellos::All)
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
            other => return other.map_err(ipc_err),
        }
    }
}
