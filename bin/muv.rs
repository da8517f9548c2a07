//! `muv`: the user's entry point. Parses flags into a typed config, calls the library, and maps
//! an error to an exit code (2 for input the user can fix, 1 for a failed run).

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

use muv::control::ControllerKind;
use muv::error::Error;
use muv::sim::SimConfig;
use muv::topology::Override;

/// Event-triggered fixed-time formation control of underwater vehicles (An et al., JMSE 2023),
/// one process per vehicle on iceoryx2 shared memory.
///
/// With no command, runs the helix scenario (topology/helix.toml).
#[derive(Parser, Debug)]
#[command(name = "muv", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scenario in one process (the reference; fast, deterministic).
    Sim(RunArgs),
}

/// What every run takes.
#[derive(Args, Debug, Clone)]
struct RunArgs {
    /// The scenario file (TOML), e.g. topology/helix.toml.
    scenario: PathBuf,
    /// The law every follower runs.
    #[arg(long, value_enum, default_value_t = ControllerKind::AfxdoEt)]
    controller: ControllerKind,
    /// The run directory [default: runs/<scenario>-<controller>-<UTC time>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override a scenario field, e.g. --set observer.boundary_layer=0.2 or
    /// --set follower.2.eta0=[2,7,3,0,0,0] (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<Override>,
    /// No progress bar and no summary table.
    #[arg(long)]
    quiet: bool,
}

impl RunArgs {
    fn sim_config(&self) -> SimConfig {
        SimConfig {
            scenario: self.scenario.clone(),
            overrides: self.overrides.clone(),
            controller: self.controller,
            out: self.out.clone(),
            quiet: self.quiet,
        }
    }
}

/// The default scenario: `topology/helix.toml` of the working directory, else of the source tree.
fn default_scenario() -> PathBuf {
    let local = PathBuf::from("topology/helix.toml");
    if local.exists() { local } else { PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/topology/helix.toml")) }
}

fn run(cli: Cli) -> Result<(), Error> {
    match cli.command {
        Some(Command::Sim(args)) => muv::sim::run(&args.sim_config()).map(drop),
        None => {
            let args = RunArgs {
                scenario: default_scenario(),
                controller: ControllerKind::AfxdoEt,
                out: None,
                overrides: Vec::new(),
                quiet: false,
            };
            muv::sim::run(&args.sim_config()).map(drop)
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("muv: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
