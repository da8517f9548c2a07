//! `muv-monitor`: the communication monitor of a `muv run`.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

use muv::runtime::monitor::MonitorConfig;

/// Subscribes to every thrust service of a run and counts the messages and bytes that really
/// crossed shared memory, per service and per follower, checking sequence numbers for gaps.
/// Started by `muv run`, which sets MUV_RUN.
#[derive(Parser, Debug)]
#[command(name = "muv-monitor", version, about)]
struct Cli {
    /// The run directory (with the resolved scenario.toml).
    #[arg(long)]
    dir: PathBuf,
    /// Print a live table of the counts about once a second.
    #[arg(long)]
    live: bool,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match muv::runtime::monitor::run(&MonitorConfig { dir: cli.dir, live: cli.live }) {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("muv-monitor: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
