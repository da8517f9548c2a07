//! `muv-follower --id <i>`: one follower's controller process of a `muv run`.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

use muv::control::ControllerKind;
use muv::runtime::follower::{Ending, FollowerConfig};

/// Runs one follower's observer, controller and event trigger on its neighbours' states, and
/// publishes a thrust command only when the trigger fires. Started by `muv run`, which sets
/// MUV_RUN.
#[derive(Parser, Debug)]
#[command(name = "muv-follower", version, about)]
struct Cli {
    /// The run directory (with the resolved scenario.toml).
    #[arg(long)]
    dir: PathBuf,
    /// The follower's id in the scenario.
    #[arg(long)]
    id: u32,
    /// The law.
    #[arg(long, value_enum, default_value_t = ControllerKind::AfxdoEt)]
    controller: ControllerKind,
    /// A new process for a follower that died, started by the physics at sample STEP: append
    /// to its log, and start the observer and the filter from the state of its first sample
    /// (STEP or later).
    #[arg(long, value_name = "STEP")]
    restart_at: Option<u64>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match muv::runtime::follower::run(&FollowerConfig {
        dir: cli.dir,
        id: cli.id,
        controller: cli.controller,
        restart_at: cli.restart_at,
    }) {
        Ok((Ending::Stopped, _)) => ExitCode::SUCCESS,
        Ok((Ending::PhysicsGone, _)) => {
            eprintln!("muv-follower {}: the physics process is gone; stopping (log kept)", cli.id);
            ExitCode::from(muv::error::EXIT_FAILURE)
        }
        Err(e) => {
            eprintln!("muv-follower {}: {e}", cli.id);
            ExitCode::from(e.exit_code())
        }
    }
}
