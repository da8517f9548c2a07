//! The processes of a `muv run` besides the launcher: hidden subcommands of `muv`, which the
//! launcher starts as the same executable under the role's name (`muv-physics --config …`; see
//! `muv::runtime::process`). `main` turns such an argv[0] into the subcommand.

use clap::{Args, Subcommand};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use muv::error::Error;
use muv::runtime::process::ProcessRole;

/// A role process, started by `muv run` (which sets MUV_RUN).
#[derive(Subcommand, Debug)]
pub enum RoleCommand {
    /// Owns every vehicle state of a run, publishes them each sample, applies the followers'
    /// held thrust commands and integrates.
    #[command(hide = true)]
    Physics(RoleArgs),
    /// Runs one follower's observer, controller and event trigger on its neighbours' states,
    /// and publishes a thrust command only when the trigger fires.
    #[command(hide = true)]
    Follower(RoleArgs),
    /// Subscribes to every thrust service of a run and counts the messages and bytes that
    /// really crossed shared memory, per service and per follower, checking sequence numbers.
    #[command(hide = true)]
    Monitor(RoleArgs),
}

/// What every role is started with.
#[derive(Args, Debug)]
pub struct RoleArgs {
    /// The role's configuration, a JSON file of the run directory (`roles/…`) written by
    /// whoever starts the process.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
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
        let role = self.role();
        let (RoleCommand::Physics(a) | RoleCommand::Follower(a) | RoleCommand::Monitor(a)) = self;
        role.run(&a.config, stop)
    }
}
