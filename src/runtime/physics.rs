//! `muv-physics`: owns every vehicle state, publishes it each sample, applies the followers'
//! held commands (clamped by the thrusters) and integrates: the [`Plant`] of `muv sim`, with
//! shared memory in place of function calls.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use iceoryx2::prelude::PortFactory;

use crate::control::ControllerKind;
use crate::engine::{FleetParams, Plant, StateSample};
use crate::error::Error;
use crate::ipc::{
    self, ControlKind, ControlMsg, HELLO_STEP, PhysicsLockstep, Pub, RECLAIM_TIMEOUT, Role, StateMsg, Sub, ThrustMsg,
};
use crate::record::BinWriter;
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
pub fn run(cfg: &PhysicsConfig) -> Result<PhysicsSummary, Error> {
    let stop = runtime::stop_flag()?;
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
    let start_deadline = Instant::now() + runtime::STARTUP_TIMEOUT;
    let mut pending = ids.clone();
    while !pending.is_empty() || !thrust_services.iter().all(|s| s.dynamic_config().number_of_subscribers() >= 2) {
        if stop.load(Ordering::SeqCst) {
            return Err(Error::Runtime("interrupted during start-up".into()));
        }
        if Instant::now() >= start_deadline {
            return Err(Error::Runtime(format!(
                "start-up timed out after {:?}: no hello from followers {pending:?} or no monitor",
                runtime::STARTUP_TIMEOUT
            )));
        }
        let wait = (Instant::now() + Duration::from_millis(20)).min(start_deadline);
        ports.lockstep.wait_step_done(HELLO_STEP, &mut pending, wait, |_| {}).map_err(ipc_err)?;
    }
    ipc::publish(&ports.control, ControlMsg::new(ControlKind::Start, 0, hash)).map_err(ipc_err)?;

    let mut plant = Plant::new(&scenario);
    let mut log = BinWriter::<StateSample>::create(&cfg.dir.join("states.bin"))?;
    let mut summary = PhysicsSummary::default();
    let mut round_trips = Vec::with_capacity(params.steps as usize);
    let mut jitter = Vec::new();
    let mut snapshot = Vec::with_capacity(n + 1);
    let bar = crate::progress::bar(params.steps, cfg.quiet);
    let started = Instant::now();
    let result = (|| -> Result<(), Error> {
        for k in 0..params.steps {
            if stop.load(Ordering::SeqCst) {
                summary.interrupted = true;
                break;
            }
            let sample_start = match cfg.pacing {
                Pacing::Realtime { factor } => {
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
            plant.states(&params, k, &mut snapshot).map_err(|source| Error::Model { t_s: params.time(k), source })?;
            for (publisher, s) in ports.states.iter().zip(&snapshot) {
                ipc::publish(publisher, state_msg(s, dt)).map_err(ipc_err)?;
            }
            ports.lockstep.announce().map_err(ipc_err)?;
            snapshot.iter().try_for_each(|s| log.push(s))?;

            let mut waiting: Vec<u32> = ids.iter().zip(&plant.alive).filter(|(_, a)| **a).map(|(id, _)| *id).collect();
            let deadline = match cfg.pacing {
                Pacing::Lockstep { deadline } => sample_start + deadline,
                Pacing::Realtime { factor } => started + Duration::from_secs_f64((k + 1) as f64 * dt / factor),
            };
            let all_in = ports.lockstep.wait_step_done(k, &mut waiting, deadline, |_| {}).map_err(ipc_err)?;
            round_trips.push(sample_start.elapsed().as_secs_f64() * 1e6);
            if !all_in {
                match cfg.pacing {
                    Pacing::Realtime { .. } => summary.deadline_misses += 1,
                    Pacing::Lockstep { deadline } => {
                        return Err(Error::Runtime(format!(
                            "followers {waiting:?} sent no step-done for sample {k} within {deadline:?}"
                        )));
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
            plant.advance(&params, k).map_err(|source| Error::Model { t_s: params.time(k), source })?;
            summary.steps = k + 1;
            if k % 256 == 0 {
                bar.set_position(k);
            }
        }
        Ok(())
    })();
    summary.wall_s = started.elapsed().as_secs_f64();
    bar.finish_and_clear();
    summary.round_trip_us = runtime::percentiles(&mut round_trips);
    summary.jitter_us = runtime::percentiles(&mut jitter);
    if let Err(e) = &result {
        summary.error = Some(e.to_string());
    }
    // Whatever happened, tell everyone the run is over and keep what was recorded.
    let _ = ipc::publish(&ports.control, ControlMsg::new(ControlKind::Stop, summary.steps, hash));
    let _ = ports.lockstep.announce_control();
    log.flush()?;
    runtime::write_json(&runtime::physics_summary_path(&cfg.dir), &summary)?;
    result.map(|()| summary)
}
