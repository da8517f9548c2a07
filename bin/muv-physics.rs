//! `muv-physics`: the physics server of a `muv run` (started by it; see `muv run --help`).

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use muv::control::ControllerKind;
use muv::fault::FaultArgs;
use muv::runtime::physics::{self, Pacing, PhysicsConfig};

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
    /// A follower silent this long is checked for liveness, ms [default: 200 in lockstep, 100
    /// in real time].
    #[arg(long, value_name = "MS")]
    deadline_ms: Option<u64>,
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
        Some(factor) => Pacing::Realtime {
            factor,
            silence: cli.deadline_ms.map_or(physics::REALTIME_SILENCE, Duration::from_millis),
        },
        None => {
            Pacing::Lockstep { deadline: cli.deadline_ms.map_or(physics::LOCKSTEP_DEADLINE, Duration::from_millis) }
        }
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
