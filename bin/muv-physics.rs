//! `muv-physics`: the physics server of a `muv run` (started by it; see `muv run --help`).

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use muv::control::ControllerKind;
use muv::fault::FaultArgs;
use muv::runtime::physics::{Pacing, PhysicsConfig};

/// Owns every vehicle state of a run, publishes them each sample, applies the followers' held
/// thrust commands and integrates. Started by `muv run`, which sets MUV_RUN.
#[derive(Parser, Debug)]
#[command(name = "muv-physics", version, about)]
struct Cli {
    /// The run directory (with the resolved scenario.toml).
    #[arg(long)]
    dir: PathBuf,
    /// Pace the samples on the wall clock at this many simulated seconds per second.
    #[arg(long, value_name = "FACTOR")]
    realtime: Option<f64>,
    /// Lockstep: a follower silent this long is checked for liveness, ms.
    #[arg(long, default_value_t = 200)]
    deadline_ms: u64,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    faults: FaultArgs,
    /// The law a restarted follower runs.
    #[arg(long, value_enum, default_value_t = ControllerKind::AfxdoEt)]
    controller: ControllerKind,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let pacing = match cli.realtime {
        Some(factor) => Pacing::Realtime { factor },
        None => Pacing::Lockstep { deadline: Duration::from_millis(cli.deadline_ms) },
    };
    let faults = cli.faults.plan();
    match muv::runtime::physics::run(&PhysicsConfig {
        dir: cli.dir,
        pacing,
        quiet: cli.quiet,
        faults,
        controller: cli.controller,
    }) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("muv-physics: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
