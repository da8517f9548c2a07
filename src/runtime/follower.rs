//! `muv-follower --id <i>`: one follower's controller in its own process. It reads only its own
//! and its neighbours' state services, runs [`Follower::step`] (observer, controller, trigger)
//! and publishes a thrust command only on an event.

use std::path::PathBuf;
use std::time::Instant;

use crate::error::Error;
use crate::ipc::{self, ControlKind, ControlMsg, FollowerLockstep, RECLAIM_TIMEOUT, Role, StateMsg, Sub, ThrustMsg};
use crate::output::record::BinWriter;
use crate::output::run_dir::RunDir;
use crate::paper::control::{ControllerKind, Follower, NeighbourState};
use crate::paper::math::Vector6;
use crate::runtime::{self, ipc_err};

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
    while let Some(sample) = sub.receive().map_err(|e| Error::Runtime(format!("receive state: {e:?}")))? {
        *latest = Some(*sample);
    }
    Ok(())
}

/// Runs follower `cfg.id` until the run ends; returns how it ended and its number of events.
pub fn run(cfg: &FollowerConfig) -> Result<(Ending, u64), Error> {
    // A signal (Ctrl-C reaches every process of the terminal's group) does not stop this
    // process: the physics decides when the run stops and says so, so that no log is cut short.
    // The binary installs a handler that only records it.
    runtime::quiet_iceoryx2_logs();
    let scenario = runtime::load_run_scenario(&cfg.dir)?;
    let spec = scenario
        .follower(cfg.id)
        .ok_or_else(|| Error::Usage(format!("the scenario has no follower with id {}", cfg.id)))?
        .clone();
    let params = scenario.control_params(cfg.controller);
    let n = scenario.file.followers.len();
    let run = runtime::run_from_env()?;
    let icfg = run.config().map_err(ipc_err)?;
    let node = ipc::create_node(&icfg, Role::Follower(cfg.id)).map_err(ipc_err)?;
    let hash = runtime::config_hash(&cfg.dir)?;

    // Own state first, then the neighbours in edge order: nothing else is read.
    let mut services = Vec::new();
    let mut subs = Vec::new();
    for id in std::iter::once(cfg.id).chain(spec.neighbours.iter().map(|nb| nb.id)) {
        let service = ipc::open_state(&node, id, n).map_err(ipc_err)?;
        subs.push(ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT).map_err(ipc_err)?);
        services.push(service);
    }
    let thrust_service = ipc::open_thrust(&node, cfg.id, n).map_err(ipc_err)?;
    let thrust = ipc::create_publisher(&node, &thrust_service, RECLAIM_TIMEOUT).map_err(ipc_err)?;
    let control_service = ipc::open_control(&node, n).map_err(ipc_err)?;
    let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT).map_err(ipc_err)?;
    let lockstep = FollowerLockstep::new(&node, cfg.id, n).map_err(ipc_err)?;

    let mut latest: Vec<Option<StateMsg>> = vec![None; subs.len()];
    let mut follower: Option<Follower> = None;
    let log_path = RunDir::new(&cfg.dir).follower_bin(cfg.id);
    // Room for the whole run up front (≈ 380 B per sample); a killed follower loses nothing.
    let log_bytes = scenario.steps() as usize * 400;
    let mut log = if cfg.restart_at.is_some() {
        BinWriter::append(&log_path, log_bytes)?
    } else {
        BinWriter::create(&log_path, log_bytes)?
    };
    let mut neighbours: Vec<NeighbourState> = Vec::with_capacity(spec.neighbours.len());
    let mut next_step: Option<u64> = cfg.restart_at;
    // ν of the last sample run, for a resume after missed samples.
    let mut last_nu: Option<[f64; 6]> = None;
    let mut last_heard = Instant::now();
    let ending = loop {
        // Until the first state arrives, keep saying hello: a hello sent before the physics
        // subscribed is lost, the next one is not.
        if follower.is_none() {
            lockstep.hello(0).map_err(ipc_err)?;
        }
        let wait = if follower.is_none() { ipc::HELLO_RESEND } else { runtime::PHYSICS_SILENCE };
        let wake = match lockstep.wait_ready(wait) {
            // Ctrl-C reaches every process of a terminal's group: the physics decides.
            Err(ipc::IpcError::Interrupted) => continue,
            other => other.map_err(ipc_err)?,
        };
        // The stop comes with the physics' notifier going away: read it before concluding.
        if let Some(msg) = ipc::receive_latest::<ControlMsg>(&control).map_err(ipc_err)? {
            if msg.config_hash != hash {
                return Err(Error::Runtime(format!("follower {}: the physics runs another scenario", cfg.id)));
            }
            if msg.kind() == Some(ControlKind::Stop) {
                break Ending::Stopped;
            }
        }
        if wake.physics_gone {
            break Ending::PhysicsGone;
        }
        for (sub, l) in subs.iter().zip(latest.iter_mut()) {
            drain(sub, l)?;
        }
        let Some(own) = latest[0] else {
            if last_heard.elapsed() > runtime::STARTUP_TIMEOUT && physics_gone(&icfg)? {
                break Ending::PhysicsGone;
            }
            continue;
        };
        let step = own.step;
        if next_step.is_some_and(|k| step < k) || latest.iter().any(|l| l.is_none_or(|s| s.step != step)) {
            // Nothing new, or the neighbours' states of this sample are not all out yet.
            if last_heard.elapsed() > runtime::PHYSICS_SILENCE && physics_gone(&icfg)? {
                break Ending::PhysicsGone;
            }
            continue;
        }
        last_heard = Instant::now();
        // Samples missed (the process was stopped or starved in a real-time run; lockstep waits
        // for it, so there it never happens): the step numbers say so, and the controller goes
        // on from the current state instead of winding up (`Follower::resume`).
        if let (Some(f), Some(expected), Some(nu_before)) = (follower.as_mut(), next_step, last_nu)
            && step > expected
        {
            f.resume(&params, &Vector6::from(nu_before), &Vector6::from(own.nu));
        }
        last_nu = Some(own.nu);
        let f = follower
            .get_or_insert_with(|| Follower::new(cfg.id, scenario.edges(&spec), &params, &Vector6::from(own.nu)));
        neighbours.clear();
        neighbours.extend(latest[1..].iter().flatten().map(|s| NeighbourState {
            eta: s.eta.into(),
            eta_dot: s.eta_dot.into(),
            alive: s.alive != 0,
        }));
        let sample = f
            .step(&params, step, &own.eta.into(), &own.nu.into(), &neighbours)
            .map_err(|source| Error::Model { t_s: own.t, source })?;
        if sample.event {
            ipc::publish(&thrust, ThrustMsg::new(step, own.t, cfg.id, sample.seq, sample.tau, sample.thrust))
                .map_err(ipc_err)?;
        }
        // In the mapped file before the step-done: a SIGKILL, at a later sample, loses nothing.
        log.push(&sample)?;
        // The check `muv sim` makes of this sample; the physics ends the run on it.
        let diverged = crate::fleet::engine::check_sample(&sample).map_or(0, crate::fleet::engine::Quantity::code);
        lockstep.done_diverged(step, sample.seq as u32, diverged).map_err(ipc_err)?;
        next_step = Some(step + 1);
    };
    log.finish()?;
    let events = follower.as_ref().map_or(0, Follower::events);
    drop((subs, services, thrust, thrust_service, control, control_service, lockstep));
    Ok((ending, events))
}

/// Whether the physics node of the run is dead or gone.
fn physics_gone(icfg: &iceoryx2::config::Config) -> Result<bool, Error> {
    Ok(!matches!(ipc::node_alive(icfg, &Role::Physics.node_name()).map_err(ipc_err)?, Some(true)))
}
