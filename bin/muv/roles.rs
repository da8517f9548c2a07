//! The processes of a `muv run` besides the launcher: hidden subcommands of `muv`, which the
//! launcher starts as the same executable under the role's name (`muv-physics --dir …`; see
//! `muv::runtime::process`). `main` turns such an argv[0] into the subcommand.

use clap::{Args, Subcommand};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use crate::choices::{FaultArgs, WakeupArgs, choice};
use muv::error::Error;
use muv::paper::control::ControllerKind;
use muv::runtime::follower::{self, Ending, FollowerConfig, FollowerProcess, Pack};
use muv::runtime::lifecycle;
use muv::runtime::monitor::{MonitorConfig, MonitorProcess};
use muv::runtime::physics::{self, Pacing, PhysicsConfig, PhysicsProcess};
use muv::runtime::process::{ProcessRole, name_this_process};

/// A role process, started by `muv run` (which sets MUV_RUN).
#[derive(Subcommand, Debug)]
pub enum RoleCommand {
    /// Owns every vehicle state of a run, publishes them each sample, applies the followers'
    /// held thrust commands and integrates.
    #[command(hide = true)]
    Physics(PhysicsArgs),
    /// Runs one follower's observer, controller and event trigger on its neighbours' states,
    /// and publishes a thrust command only when the trigger fires.
    #[command(hide = true)]
    Follower(FollowerArgs),
    /// Subscribes to every thrust service of a run and counts the messages and bytes that
    /// really crossed shared memory, per service and per follower, checking sequence numbers.
    #[command(hide = true)]
    Monitor(MonitorArgs),
}

/// `muv-physics`.
#[derive(Args, Debug)]
pub struct PhysicsArgs {
    /// The run directory (with the resolved scenario.toml).
    #[arg(long)]
    dir: PathBuf,
    /// Pace the samples on the wall clock at this many simulated seconds per second.
    #[arg(long, value_name = "FACTOR")]
    realtime: Option<f64>,
    /// A follower silent this long is checked for liveness, ms [default: 200 in lockstep, 100
    /// in real time].
    #[arg(long, value_name = "MS")]
    deadline_ms: Option<u64>,
    /// Lockstep: a follower alive but silent this long ends the run with an error, ms
    /// [default: 30000].
    #[arg(long, value_name = "MS")]
    hang_limit_ms: Option<u64>,
    /// How long a follower program of the user's may take to join, ms [default: 10000].
    #[arg(long, value_name = "MS")]
    join_timeout_ms: Option<u64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    faults: FaultArgs,
    #[command(flatten)]
    wakeup: WakeupArgs,
    /// The law a restarted follower runs.
    #[arg(long, value_parser = choice(&ControllerKind::ALL, ControllerKind::name), default_value = "afxdo-et")]
    controller: ControllerKind,
}

/// `muv-follower`.
#[derive(Args, Debug)]
pub struct FollowerArgs {
    /// The run directory (with the resolved scenario.toml).
    #[arg(long)]
    dir: PathBuf,
    /// The follower's id in the scenario; repeated, several followers in this one process
    /// (`muv run --pack K`).
    #[arg(long, required = true)]
    id: Vec<u32>,
    /// The law.
    #[arg(long, value_parser = choice(&ControllerKind::ALL, ControllerKind::name), default_value = "afxdo-et")]
    controller: ControllerKind,
    /// A new process for a follower that died, started by the physics at sample STEP: append
    /// to its log, and start the observer and the filter from the state of its first sample
    /// (STEP or later).
    #[arg(long, value_name = "STEP")]
    restart_at: Option<u64>,
    #[command(flatten)]
    wakeup: WakeupArgs,
}

/// `muv-monitor`.
#[derive(Args, Debug)]
pub struct MonitorArgs {
    /// The run directory (with the resolved scenario.toml).
    #[arg(long)]
    dir: PathBuf,
    /// Print a live table of the counts about once a second.
    #[arg(long)]
    live: bool,
}

impl RoleCommand {
    /// The role this command runs.
    pub fn role(&self) -> ProcessRole {
        match self {
            RoleCommand::Physics(_) => ProcessRole::Physics,
            RoleCommand::Follower(_) => ProcessRole::Follower,
            RoleCommand::Monitor(_) => ProcessRole::Monitor,
        }
    }

    /// Runs the role until its run ends. `stop` is raised by SIGINT, SIGTERM or SIGHUP; only the
    /// physics acts on it (it ends the run and tells the others).
    pub fn run(self, stop: &AtomicBool) -> Result<(), Error> {
        name_this_process(self.role());
        // The physics and the followers are what a sample waits for; the monitor only counts.
        let rt = match &self {
            RoleCommand::Physics(a) => a.wakeup.rt_priority,
            RoleCommand::Follower(a) => a.wakeup.rt_priority,
            RoleCommand::Monitor(_) => None,
        };
        if let Some(p) = rt {
            muv::runtime::process::enter_rt_priority(p)?;
        }
        match self {
            RoleCommand::Physics(a) => {
                let pacing = match a.realtime {
                    Some(factor) => Pacing::Realtime {
                        factor,
                        silence: a.deadline_ms.map_or(physics::REALTIME_SILENCE, Duration::from_millis),
                    },
                    None => Pacing::Lockstep {
                        deadline: a.deadline_ms.map_or(physics::LOCKSTEP_DEADLINE, Duration::from_millis),
                        hang_limit: a.hang_limit_ms.map_or(physics::HANG_LIMIT, Duration::from_millis),
                    },
                };
                let cfg = PhysicsConfig {
                    dir: a.dir,
                    pacing,
                    quiet: a.quiet,
                    faults: a.faults.plan(),
                    controller: a.controller,
                    wakeup: a.wakeup.config(),
                    join_timeout: a.join_timeout_ms.map_or(physics::JOIN_TIMEOUT, Duration::from_millis),
                };
                lifecycle::run::<PhysicsProcess>(cfg, stop).map(drop)
            }
            RoleCommand::Follower(a) => {
                let cfgs: Vec<FollowerConfig> =
                    a.id.iter()
                        .map(|&id| FollowerConfig {
                            dir: a.dir.clone(),
                            id,
                            controller: a.controller,
                            restart_at: a.restart_at,
                            wakeup: a.wakeup.config(),
                        })
                        .collect();
                if let [cfg] = &cfgs[..] {
                    let (id, controller) = (cfg.id, follower::paper_controller(cfg)?);
                    return match lifecycle::run::<FollowerProcess>((cfg.clone(), controller), stop)? {
                        (Ending::Stopped, _) => Ok(()),
                        (Ending::PhysicsGone, _) => Err(Error::PhysicsGone { follower: id }),
                    };
                }
                let ended = lifecycle::run::<Pack>(cfgs, stop)?;
                match ended.iter().find(|(_, e, _)| *e == Ending::PhysicsGone) {
                    Some((id, _, _)) => Err(Error::PhysicsGone { follower: *id }),
                    None => Ok(()),
                }
            }
            RoleCommand::Monitor(a) => {
                lifecycle::run::<MonitorProcess>(MonitorConfig { dir: a.dir, live: a.live }, stop).map(drop)
            }
        }
    }
}
