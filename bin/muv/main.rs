//! `muv`: the user's entry point. Parses flags into a typed config, calls the library, and maps
//! an error to an exit code (2 for input the user can fix, 1 for a failed run, 3 for a run that
//! diverged: `muv::error`).

mod choices;
mod roles;

use clap::{Args, Parser, Subcommand};
use std::ffi::OsString;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::choices::{FaultArgs, WakeupArgs, choice};
use muv::error::Error;
use muv::fleet::generate::{GenRequest, GraphKind};
use muv::fleet::scenario::{Override, Scenario};
use muv::output::digest::CsvViews;
use muv::output::run_dir::RunDir;
use muv::paper::control::ControllerKind;
use muv::runtime::launch::RunConfig;
use muv::sim::SimConfig;

/// Event-triggered fixed-time formation control of underwater vehicles (An et al., JMSE 2023),
/// one process per vehicle on iceoryx2 shared memory.
///
/// With no command, runs the helix scenario (topology/helix.toml) as separate processes:
/// `muv run topology/helix.toml`.
#[derive(Parser, Debug)]
#[command(name = "muv", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a scenario as separate processes on shared memory: physics, monitor, one per follower.
    ///
    /// SIGINT (Ctrl-C), SIGTERM and SIGHUP stop it cleanly at the next sample: the report is
    /// written (`"interrupted": true`) and it exits 130. Its processes die with it, whatever
    /// kills it; after a `kill -9`, `muv report DIR` writes the report and `muv clean` (or the
    /// next `muv run`) removes what it left in shared memory. Exit codes: 0 finished, 1 failed,
    /// 2 bad input, 3 diverged (its report and figures say where), 130 interrupted.
    Run(Box<MultiArgs>),
    /// Run a scenario in one process (the reference; fast, deterministic).
    ///
    /// SIGINT (Ctrl-C), SIGTERM and SIGHUP stop it at the next sample: the report of the
    /// samples run is written (`"interrupted": true`) and it exits 130. After a `kill -9`,
    /// `muv report DIR` writes the report from the recordings. Exit codes: 0 finished, 1
    /// failed, 2 bad input, 3 diverged, 130 interrupted.
    Sim(SimArgs),
    /// Draw the figures of a run directory (PNG and SVG in <dir>/figures/), as in the paper.
    ///
    /// Exit codes: 0 drawn, 1 failed, 2 not a run directory (or one whose files do not decode).
    Plot(PlotArgs),
    /// Export a run directory to other tools: `--mcap FILE` writes one MCAP file (poses in
    /// `ned` under an ENU `world` frame, each follower's errors, disturbance, γ̂, τ̄ and τ,
    /// thrusters and events, the faults) that Foxglove opens. FILE is replaced only once whole.
    /// `--csv [all|vehicles]` writes the CSV views from the recordings (`muv export DIR --csv`);
    /// `--parquet [DIR]` writes them as Parquet files (into the run directory, or DIR: a new or
    /// empty directory).
    ///
    /// Exit codes: 0 written, 1 failed, 2 bad input (not a run directory, a DIR that is a file
    /// or holds other files).
    Export(ExportArgs),
    /// Run one follower's controller again on the inputs it had in a recorded run and compare
    /// its outputs sample by sample with follower-I.bin (identical when nothing is changed); or,
    /// with `--live`, play the run back on iceoryx2 for a program that watches live runs.
    ///
    /// Exit codes: 0 replayed (identical, or different without `--check`), 1 different with
    /// `--check`, or failed, 2 bad input (not a run directory, no such follower, an empty
    /// `--from`/`--to` window), 130 a `--live` playback interrupted.
    Replay(ReplayArgs),
    /// Run a grid of single-process runs in parallel: a CSV of (parameters, events, savings, RMS
    /// error, settling time) and a trade-off figure (savings vs RMS error); a grid over a loss
    /// parameter (links.loss_p, links.ge_*) adds error-vs-loss.png (RMS error vs packets lost).
    ///
    /// SIGINT (Ctrl-C), SIGTERM and SIGHUP start no further point: the points running finish,
    /// the CSV and the figures hold the points done, and it exits 130.
    ///
    /// Exit codes: 0 every point ran (a point that diverged is a result, in the CSV), 1 a point
    /// failed, 2 bad input (a grid, a scenario, an --out that is a file or holds other files),
    /// 130 interrupted.
    Sweep(SweepArgs),
    /// Print the communication load of runs (savings against time-triggered, per follower and
    /// per service, from the monitor's counts) as a Markdown table; or, with --runtime, what
    /// each run cost and the median of repetitions.
    ///
    /// A `muv run` directory without report.json (its launcher was killed), or a `muv sim` one
    /// (its process was killed), gets its report rebuilt first, from its recordings:
    /// report.json and the CSV files.
    ///
    /// Exit codes: 0 printed, 1 failed, 2 not a run directory (or its report does not decode),
    /// or a --baseline label no run has.
    Report(ReportArgs),
    /// Remove what runs killed outright (`kill -9` of `muv run`) left in /dev/shm and
    /// /tmp/iceoryx2, and only that.
    ///
    /// A run's files are removed only when its launcher is gone (the lock it holds while it
    /// lives is free; for a run without one, no process with the pid in its prefix started
    /// before it) and none of its iceoryx2 nodes is alive; live runs are listed and left
    /// alone. `muv run` does the same before it starts. Prints one line per run.
    ///
    /// Exit codes: 0 when every dead run's files were removed (or there were none), 1 when
    /// some could not be.
    Clean(CleanArgs),
    /// Write a generated fleet scenario (N followers on a graph) to standard output.
    ///
    /// Exit codes: 0 written, 1 failed, 2 bad input (a fleet muv would refuse).
    Gen(GenArgs),
    /// Print the fixed-time bounds of a scenario's gains (Theorems 1–2, Lemma 2) as JSON.
    ///
    /// Exit codes: 0 printed, 1 failed, 2 bad input (the scenario, --omega).
    Bounds(BoundsArgs),
    /// Serve the followers that runs on other hosts place here (`muv run … --connect
    /// ENDPOINT --place 3,4@NAME`), over Zenoh, each run in an iceoryx2 domain of its own.
    ///
    /// Long-lived: Ctrl-C (or SIGTERM) ends it and every follower it started, and removes what
    /// they had in shared memory. Needs a muv built with `--features hosts`. Exit codes: 0
    /// ended by a signal, 1 failed, 2 bad input (a bad name, an endpoint it cannot listen on).
    Agent(AgentArgs),
    /// Make the certificates for mutual TLS between hosts: the fleet's authority (DIR/ca.pem,
    /// DIR/ca.key) and, for each --name, the credentials DIR/NAME/ that `--tls DIR/NAME` of
    /// `muv agent` and `muv run` takes.
    ///
    /// A DIR that has an authority already keeps it, so a host can join later. Copy each
    /// DIR/NAME/ to its host (its key.pem is its own: readable by its owner only); keep
    /// DIR/ca.key on the operator's machine. Needs a muv built with `--features hosts`. Exit
    /// codes: 0 made, 1 failed, 2 bad input (a name, an identity that exists).
    Certs(CertsArgs),
    /// The processes `muv run` starts (hidden: physics, follower, monitor).
    #[command(flatten)]
    Role(roles::RoleCommand),
}

/// `muv run`.
#[derive(Args, Debug, Clone)]
struct MultiArgs {
    #[command(flatten)]
    common: RunArgs,
    /// Real time: pace the samples at dt/FACTOR of wall time (FACTOR 1 = real time) instead
    /// of lockstep; late commands and deadline misses are counted.
    #[arg(long, value_name = "FACTOR", num_args = 0..=1, default_missing_value = "1")]
    realtime: Option<f64>,
    /// A follower silent this long is checked for liveness (is its process dead?), ms
    /// [default: 200 in lockstep, 100 in real time].
    #[arg(long, value_name = "MS")]
    deadline_ms: Option<u64>,
    /// Lockstep: a follower whose process is alive but silent this long (hung, SIGSTOPped)
    /// ends the run with an error instead of a hang, ms [default: 30000].
    #[arg(long, value_name = "MS")]
    hang_limit_ms: Option<u64>,
    #[command(flatten)]
    faults: FaultArgs,
    #[command(flatten)]
    wakeup: WakeupArgs,
    /// A Zenoh endpoint where agents listen (`tcp/10.0.0.2:7447`); repeat for several. Needed
    /// with --place.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Run these followers on agent NAME of another host (`muv agent --name NAME`), e.g.
    /// `--place 3,4@b`; repeat for several agents. The rest run here.
    #[arg(long, value_name = "IDS@NAME")]
    place: Vec<muv::runtime::place::Place>,
    /// Authenticate and encrypt the links to the agents with the credentials in DIR (ca.pem,
    /// cert.pem, key.pem, as `muv certs` makes them); the endpoints are then tls/…. Without it,
    /// plain TCP, which only loopback accepts unless --insecure.
    #[arg(long, value_name = "DIR")]
    tls: Option<PathBuf>,
    /// Reach agents over plain TCP on a network: nobody authenticated, nothing encrypted (the
    /// report says so).
    #[arg(long)]
    insecure: bool,
    /// Run K followers per process (in scenario order) instead of one: a sample then wakes
    /// each process once, which is what large fleets on few cores need (BENCHMARKS.md §4.6).
    /// Each follower keeps its own node, ports and log; `--kill`/`--restart` need K = 1.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pack: usize,
    /// Run the physics, the monitor and every follower process on these CPUs only, e.g. `0`,
    /// `0,1` or `0-1`, or `all` for wherever the kernel puts them (followers restarted by
    /// `--restart` too; the launcher, which mostly sleeps, stays where it was started). Refused
    /// if a CPU is not one muv may run on. [default: a lockstep run of at most 4 follower
    /// processes on one CPU, the highest-numbered one muv may run on, so that a hand-off never
    /// wakes a halted vCPU; larger fleets and real time unpinned (BENCHMARKS.md §4.7)]
    #[arg(long, value_name = "LIST")]
    cpus: Option<muv::runtime::cpus::CpuList>,
    /// Run follower ID's controller as your own program, e.g. --follower-cmd 2='python3
    /// examples/python/pd_consensus.py' (repeatable; the same as `command = [...]` in the
    /// follower's table). It is started as that follower's process, with the run in its
    /// environment, and speaks the follower protocol (docs/protocol.md); its output goes to
    /// follower-ID.log of the run directory.
    #[arg(long, value_name = "ID=COMMAND")]
    follower_cmd: Vec<crate::choices::FollowerCmd>,
    /// How long a follower program of yours may take to join the run before the run is
    /// refused (naming it), ms [default: 10000].
    #[arg(long, value_name = "MS")]
    join_timeout_ms: Option<u64>,
    /// Serve the run live to Foxglove (open `ws://HOST:PORT` in the app; layout
    /// docs/foxglove-layout.json) [default: 127.0.0.1:8765; port 0: any free one, printed on
    /// stderr]. A viewer only watches: it cannot slow the run. Needs `--features foxglove`.
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = muv::runtime::foxglove::DEFAULT_ADDRESS)]
    foxglove: Option<String>,
}

/// `muv agent`.
#[derive(Args, Debug, Clone)]
struct AgentArgs {
    /// The agent's name, which `muv run --place IDS@NAME` names (letters, digits, '_', '-').
    #[arg(long)]
    name: String,
    /// A Zenoh endpoint to listen on, e.g. `tls/0.0.0.0:7447` (port 0: any free port; the
    /// agent prints where it listens); repeat for several [default: 127.0.0.1:7447, this
    /// host's loopback]. Off loopback it needs --tls (or --insecure).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// A Zenoh endpoint to connect to (a router, or the run's host); repeat for several.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Where the runs' scenario files and recordings go while they run [default:
    /// $TMPDIR/muv-agent-NAME].
    #[arg(long, value_name = "DIR")]
    work: Option<PathBuf>,
    /// Print nothing but errors and the line saying where it listens.
    #[arg(long)]
    quiet: bool,
    /// Accept only peers holding a certificate of the authority in DIR/ca.pem, and encrypt
    /// every link (DIR: ca.pem, cert.pem, key.pem, as `muv certs` makes them).
    #[arg(long, value_name = "DIR")]
    tls: Option<PathBuf>,
    /// Serve over plain TCP off loopback: whoever reaches the port can start runs here and
    /// forge their messages. The agent says so at start and in every run's report.
    #[arg(long)]
    insecure: bool,
    /// A program a run may ask for by name (`program = "NAME"` in a follower's table) to run
    /// that follower's controller, e.g. --allow-follower ctrl='python3 /opt/ctrl.py' (split as
    /// a shell splits words, without expansion); repeatable. The agent runs nothing else: a
    /// command sent over the network never.
    #[arg(long, value_name = "NAME=COMMAND")]
    allow_follower: Vec<crate::choices::AllowedProgram>,
    /// Followers of one run at most.
    #[arg(long, value_name = "N", default_value_t = muv::runtime::AgentLimits::default().followers_per_run)]
    max_followers_per_run: u64,
    /// Runs served at once at most.
    #[arg(long, value_name = "N", default_value_t = muv::runtime::AgentLimits::default().runs)]
    max_runs: u64,
    /// Followers of all runs together at most.
    #[arg(long, value_name = "N", default_value_t = muv::runtime::AgentLimits::default().followers)]
    max_followers: u64,
    /// The followers' recordings of all runs together on this host's disk at most, bytes (as
    /// each run's length bounds them).
    #[arg(long, value_name = "BYTES", default_value_t = muv::runtime::AgentLimits::default().recording_bytes)]
    max_recording_bytes: u64,
}

/// `muv certs`.
#[derive(Args, Debug, Clone)]
struct CertsArgs {
    /// Where the authority and the credentials go (created, 0700).
    dir: PathBuf,
    /// An identity to issue (an agent's name, `launcher`, …): DIR/NAME/; repeat for several.
    #[arg(long, value_name = "NAME", required = true)]
    name: Vec<String>,
    /// How long the certificates are valid, days.
    #[arg(long, value_name = "DAYS", default_value_t = 365)]
    days: u32,
}

impl MultiArgs {
    fn config(&self) -> Result<(RunConfig, Option<tempfile::TempDir>), Failure> {
        let (sim, guard) = self.common.sim_config()?;
        Ok((
            RunConfig {
                scenario: sim.scenario,
                overrides: sim.overrides.into_iter().chain(self.follower_cmd.iter().map(|c| c.as_override())).collect(),
                controller: sim.controller,
                out: sim.out,
                quiet: sim.quiet,
                force: sim.force,
                realtime: self.realtime,
                deadline_ms: self.deadline_ms,
                hang_limit_ms: self.hang_limit_ms,
                faults: self.faults.plan(),
                wakeup: self.wakeup.config(),
                csv: sim.csv,
                placement: muv::runtime::place::Placement {
                    connect: self.connect.clone(),
                    places: self.place.clone(),
                    tls: self.tls.clone(),
                    insecure: self.insecure,
                },
                pack: self.pack,
                join_timeout_ms: self.join_timeout_ms,
                foxglove: self.foxglove.clone(),
                cpus: self.cpus.clone(),
            },
            guard,
        ))
    }
}

/// `muv sim`.
#[derive(Args, Debug, Clone)]
struct SimArgs {
    #[command(flatten)]
    common: RunArgs,
    #[command(flatten)]
    faults: FaultArgs,
}

/// `muv gen`.
#[derive(Args, Debug, Clone)]
struct GenArgs {
    /// Number of followers.
    #[arg(long)]
    followers: usize,
    /// Shape of the graph: each follower reads its predecessor (chain), its parent in a binary
    /// tree (tree), or 1–3 random earlier vehicles (random-dag).
    #[arg(long, value_parser = choice(&GraphKind::ALL, GraphKind::name), default_value = "chain")]
    graph: GraphKind,
    /// Seed of the initial perturbations and of the random graph.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Distance between neighbouring formation slots, m.
    #[arg(long, default_value_t = muv::fleet::generate::DEFAULT_SPACING)]
    spacing: f64,
    /// The scenario whose leader, gains, dt and duration the fleet takes [default: the helix].
    #[arg(long)]
    base: Option<PathBuf>,
    /// The vehicle file to name in the output [default: the base's, as an absolute path].
    #[arg(long)]
    vehicle: Option<PathBuf>,
}

/// `muv plot`.
#[derive(Args, Debug, Clone)]
struct PlotArgs {
    /// The run directory.
    dir: PathBuf,
    /// A second run (another controller on the same scenario) for the comparison figure.
    #[arg(long)]
    compare: Option<PathBuf>,
}

/// `muv export`.
#[derive(Args, Debug, Clone)]
struct ExportArgs {
    /// The run directory.
    dir: PathBuf,
    /// The MCAP file to write.
    #[arg(long, value_name = "FILE", required_unless_present_any = ["csv", "parquet"])]
    mcap: Option<PathBuf>,
    /// Write the run's CSV views into RUN_DIR from its recordings (what `--csv none`, or
    /// `--csv auto` on a large fleet, left out): all (the default) or vehicles.
    #[arg(long, value_name = "VIEWS", num_args = 0..=1, default_missing_value = "all",
          value_parser = choice(&CsvViews::ALL, CsvViews::name))]
    csv: Option<CsvViews>,
    /// Write the run's views as Parquet files from its recordings (states.parquet,
    /// events.parquet, follower-<id>.parquet; thrusters.parquet with thruster faults), into
    /// RUN_DIR or into DIR: the columns of the CSV views, typed, in row groups.
    #[arg(long, value_name = "DIR", num_args = 0..=1)]
    parquet: Option<Option<PathBuf>>,
}

/// `muv replay`.
#[derive(Args, Debug, Clone)]
struct ReplayArgs {
    /// The run directory.
    dir: PathBuf,
    /// The follower whose controller is replayed.
    #[arg(long, value_name = "I", required_unless_present = "live", conflicts_with = "live")]
    follower: Option<u32>,
    /// Publish the recorded states and commands on iceoryx2 instead, paced at `--speed` × real
    /// time, under a prefix of its own (printed on stderr), for a program that watches live
    /// runs (examples/live_replay.rs).
    #[arg(long)]
    live: bool,
    /// With `--live`: the pace, multiples of real time.
    #[arg(long, value_name = "X", default_value_t = 1.0, requires = "live")]
    speed: f64,
    /// With `--live`: the iceoryx2 prefix to publish under (4–22 characters of [A-Za-z0-9_-]);
    /// default a fresh one.
    #[arg(long, value_name = "PREFIX", requires = "live")]
    prefix: Option<String>,
    /// With `--live`: serve the playback to Foxglove too, as `muv run --foxglove` does
    /// [default: 127.0.0.1:8765]. Needs `--features foxglove`.
    #[arg(long, value_name = "HOST:PORT", requires = "live", num_args = 0..=1, default_missing_value = muv::runtime::foxglove::DEFAULT_ADDRESS)]
    foxglove: Option<String>,
    /// Change the run's scenario for the replay, e.g. `controller.mu1=40` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", conflicts_with = "live")]
    overrides: Vec<Override>,
    /// Exit 1 when anything differs, 0 when nothing does.
    #[arg(long, conflicts_with = "live")]
    check: bool,
    /// Compare from this simulated time, s (the controller still runs from t = 0: its
    /// internal state is not recorded).
    #[arg(long, value_name = "S", conflicts_with = "live")]
    from: Option<f64>,
    /// Compare up to this simulated time, s.
    #[arg(long, value_name = "S", conflicts_with = "live")]
    to: Option<f64>,
    /// Where the figure of recorded against replayed outputs goes when they differ (PNG;
    /// default `RUN_DIR/figures/replay-f<I>.png`).
    #[arg(long, value_name = "FILE", conflicts_with = "live")]
    figure: Option<PathBuf>,
}

/// `muv sweep`.
#[derive(Args, Debug, Clone)]
struct SweepArgs {
    /// The scenario file.
    scenario: PathBuf,
    /// A grid axis, e.g. --grid controller.mu1=5,10,20,40 (repeatable; the grid is their product).
    #[arg(long = "grid", value_name = "KEY=V1,V2,…", required = true)]
    grid: Vec<muv::sweep::GridAxis>,
    /// A fixed override for every point (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<Override>,
    /// The law.
    #[arg(long, value_parser = choice(&ControllerKind::ALL, ControllerKind::name), default_value = "afxdo-et")]
    controller: ControllerKind,
    /// The sweep directory, new or empty [default: runs/sweep-<scenario>-<UTC time>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Replace the sweep directory --out names if it holds a previous sweep (one with
    /// sweep.csv; a directory of other files, or of a sweep still running, is never replaced).
    #[arg(long)]
    force: bool,
    /// Points run at once (0 = all cores).
    #[arg(long, default_value_t = 0)]
    jobs: usize,
    /// No progress bar and no summary table.
    #[arg(long)]
    quiet: bool,
    /// Print the points' fleet means as a Markdown table on standard output (the ablation
    /// tables of docs/results.md).
    #[arg(long)]
    markdown: bool,
    #[command(flatten)]
    faults: FaultArgs,
}

/// `muv report`.
#[derive(Args, Debug, Clone)]
struct ReportArgs {
    /// Run directories.
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Print the runs' per-follower results as one Markdown table (the table of the paper's
    /// scenarios in docs/results.md) instead of the communication tables; with --runtime, the
    /// runtime table as Markdown instead of aligned text.
    #[arg(long)]
    markdown: bool,
    /// Print what each run cost instead: a line per directory (scenario, controller, mode,
    /// followers, steps, the loop's wall s and µs per sample, × real time; for `muv run` the
    /// whole command's s, the round trip p50/p99/max µs, sequence gaps, kill detection ms; in
    /// real time the jitter p50/p99/max µs, deadline misses and late commands), then a line per
    /// agent of runs with followers on other hosts (round trip, messages/s, kB/s).
    ///
    /// A run's label is its directory's name without a trailing -<digits>, the repetition
    /// (sim-1, sim-2 → sim): the runs of a label are listed together, followed by a median line
    /// (the label in the run column, the number of runs under "median of"; the mean of the
    /// middle two of an even count) when there are several. Without --markdown, a cell holds no
    /// space and `-` stands for no value, so that `read` splits a line.
    #[arg(long)]
    runtime: bool,
    /// With --runtime: add a column of each line's µs per sample over the median of LABEL's
    /// runs (e.g. `sim` for runs against the one-process loop).
    #[arg(long, value_name = "LABEL", requires = "runtime")]
    baseline: Option<String>,
}

/// `muv clean`.
#[derive(Args, Debug, Clone)]
struct CleanArgs {
    /// Only say what would be removed.
    #[arg(long)]
    dry_run: bool,
}

/// `muv bounds`.
#[derive(Args, Debug, Clone)]
struct BoundsArgs {
    /// The scenario file.
    scenario: PathBuf,
    /// ω ∈ (0, 1] of Lemma 2 (ω = 1 gives the settling time without a residual set).
    #[arg(long, default_value_t = 0.5)]
    omega: f64,
    /// Override a scenario field (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<Override>,
}

/// What every run takes.
#[derive(Args, Debug, Clone)]
struct RunArgs {
    /// The scenario file (TOML), e.g. topology/helix.toml; with --followers, the base whose
    /// leader and gains the generated fleet takes.
    scenario: Option<PathBuf>,
    /// Fly a generated fleet of N followers (a chain, see `muv gen`) instead of the file's.
    #[arg(long, value_name = "N")]
    followers: Option<usize>,
    /// The law every follower runs.
    #[arg(long, value_parser = choice(&ControllerKind::ALL, ControllerKind::name), default_value = "afxdo-et")]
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
    /// Replace the run directory --out names if it holds a run already (without it, a
    /// directory that holds anything is refused; a run still running is never replaced).
    #[arg(long)]
    force: bool,
    /// Do not draw the figures after the run.
    #[arg(long)]
    no_plot: bool,
    /// The CSV views to write: all, vehicles (states.csv, events.csv, thrusters.csv), none, or
    /// auto (all unless they would take more than 1 GiB; then none, said on stderr). The
    /// recordings (.bin) hold everything: `muv export RUN_DIR --csv` writes the views later.
    #[arg(long, value_parser = choice(&CsvViews::ALL, CsvViews::name), default_value = "auto")]
    csv: CsvViews,
}

impl RunArgs {
    /// The scenario file to run: the given one, or a generated fleet in a temporary directory
    /// (removed when the returned guard drops; the run directory keeps the resolved copy).
    fn scenario_path(&self) -> Result<(PathBuf, Option<tempfile::TempDir>), Failure> {
        match (self.followers, &self.scenario) {
            (Some(n), base) => {
                let mut req = GenRequest::new(n, GraphKind::Chain);
                req.base = base.clone();
                let dir = tempfile::Builder::new()
                    .prefix("muv-fleet-")
                    .tempdir()
                    .map_err(|e| Error::Io { path: std::env::temp_dir().display().to_string(), source: e })?;
                let path = dir.path().join(format!("fleet-{n}.toml"));
                muv::fleet::generate::write_fleet(&req, &path)?;
                Ok((path, Some(dir)))
            }
            (None, Some(path)) => Ok((path.clone(), None)),
            (None, None) => Err(FlagError::NoScenario.into()),
        }
    }

    fn sim_config(&self) -> Result<(SimConfig, Option<tempfile::TempDir>), Failure> {
        let (scenario, guard) = self.scenario_path()?;
        Ok((
            SimConfig {
                scenario,
                overrides: self.overrides.clone(),
                controller: self.controller,
                out: self.out.clone(),
                quiet: self.quiet,
                force: self.force,
                faults: muv::fleet::fault::FaultPlan::default(),
                csv: self.csv,
            },
            guard,
        ))
    }
}

/// The default scenario: `topology/helix.toml` of the working directory, else of the source tree.
fn default_scenario() -> PathBuf {
    let local = PathBuf::from("topology/helix.toml");
    if local.exists() { local } else { PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/topology/helix.toml")) }
}

/// The figures of a finished run, unless `--no-plot`.
fn figures(args: &RunArgs, dir: &RunDir) -> Result<(), Error> {
    if args.no_plot {
        return Ok(());
    }
    let files = muv::output::plot::plot_run(dir.path(), None)?;
    if !args.quiet {
        eprintln!("figures: {} files in {}", files.len(), dir.figures().display());
    }
    Ok(())
}

/// Says which followers of the run in `dir` have no recording, and `then` what that means for
/// the command.
fn note_missing(dir: &RunDir, then: &str) {
    if let Some(note) = muv::output::run_dir::missing_note(dir, then) {
        eprintln!("{note}");
    }
}

/// Writes to standard output; a closed pipe (`muv gen … | head`) is not an error.
fn emit(text: &str) -> Result<(), Error> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(Error::Io { path: "stdout".into(), source: e }),
        _ => Ok(()),
    }
}

/// A flag raised by SIGINT, SIGTERM and SIGHUP, for the commands that stop cleanly on one
/// (`muv sim`, `muv run` and the processes it starts, `muv sweep`, `muv agent`); the others
/// keep the default, which ends them.
fn stop_on_signals() -> Result<Arc<AtomicBool>, Error> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    ctrlc::set_handler(move || f.store(true, Ordering::SeqCst)).map_err(|e| Error::SignalHandler(e.to_string()))?;
    Ok(flag)
}

/// The end of a `muv sim` or `muv run`: the figures, unless it was interrupted, or a signal came once it had
/// ended (who stopped it wants it to stop; `muv plot DIR` draws them later); then it exits 130.
fn after_run(args: &RunArgs, outcome: &muv::sim::RunOutcome, stop: &AtomicBool) -> Result<(), Error> {
    if !outcome.report.interrupted && !stop.load(Ordering::SeqCst) {
        figures(args, &outcome.dir)?;
        return outcome.verdict();
    }
    let dir = outcome.dir.path().display().to_string();
    if outcome.report.steps == 0 {
        return Err(Error::InterruptedStarting { dir });
    }
    Err(Error::Interrupted { t_s: outcome.report.duration_s, dir })
}

fn run(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Some(Command::Role(role)) => Ok(role.run(&*stop_on_signals()?)?),
        Some(Command::Sim(args)) => {
            let (mut cfg, _fleet) = args.common.sim_config()?;
            cfg.faults = args.faults.plan();
            let stop = stop_on_signals()?;
            let outcome = muv::sim::run(&cfg, &stop)?;
            Ok(after_run(&args.common, &outcome, &stop)?)
        }
        Some(Command::Agent(args)) => {
            let limits = muv::runtime::AgentLimits {
                followers_per_run: args.max_followers_per_run,
                runs: args.max_runs,
                followers: args.max_followers,
                recording_bytes: args.max_recording_bytes,
            };
            let cfg = muv::runtime::AgentConfig {
                name: args.name,
                listen: args.listen,
                connect: args.connect,
                work: args.work,
                quiet: args.quiet,
                tls: args.tls,
                insecure: args.insecure,
                allow: args.allow_follower.into_iter().map(|p| (p.name, p.argv)).collect(),
                limits,
            };
            let stop = stop_on_signals()?;
            Ok(muv::runtime::serve_agent(&cfg, &stop)?)
        }
        Some(Command::Certs(args)) => {
            for dir in muv::runtime::make_certs(&args.dir, &args.name, args.days)? {
                println!("{}", dir.display());
            }
            Ok(())
        }
        Some(Command::Run(args)) => {
            let (cfg, _fleet) = args.config()?;
            let stop = stop_on_signals()?;
            let outcome = muv::runtime::launch::run(&cfg, &stop)?;
            Ok(after_run(&args.common, &outcome, &stop)?)
        }
        Some(Command::Sweep(args)) => Ok(sweep(args)?),
        Some(Command::Report(args)) if args.runtime => {
            Ok(emit(&muv::reports::runtime_table(&args.dirs, args.markdown, args.baseline.as_deref())?)?)
        }
        Some(Command::Report(args)) => Ok(emit(&muv::reports::tables(&args.dirs, args.markdown)?)?),
        Some(Command::Plot(args)) => {
            let files = muv::output::plot::plot_run(&args.dir, args.compare.as_deref())?;
            eprintln!("{} files in {}", files.len(), RunDir::new(&args.dir).figures().display());
            Ok(())
        }
        Some(Command::Export(args)) => Ok(export(args)?),
        Some(Command::Replay(args)) if args.live => Ok(replay_live(&args)?),
        Some(Command::Replay(args)) => {
            let Some(follower) = args.follower else {
                return Err(FlagError::NoReplayedFollower.into());
            };
            let cfg = muv::replay::ReplayConfig {
                dir: RunDir::new(&args.dir),
                follower,
                overrides: args.overrides.clone(),
                from_s: args.from,
                to_s: args.to,
            };
            Ok(muv::replay::run(&cfg, args.figure.as_deref(), args.check, &mut std::io::stdout().lock())?)
        }
        Some(Command::Gen(args)) => {
            let req = GenRequest {
                followers: args.followers,
                graph: args.graph,
                seed: args.seed,
                spacing: args.spacing,
                base: args.base,
                vehicle: args.vehicle,
            };
            let file = muv::fleet::generate::generate(&req)?;
            Ok(emit(&muv::fleet::generate::to_toml(&file, &req)?)?)
        }
        Some(Command::Bounds(args)) => {
            if !(args.omega > 0.0 && args.omega <= 1.0) {
                let value = muv::paper::math::Num(args.omega).to_string();
                return Err(Error::OutOfRange { flag: "--omega", value, why: "must lie in (0, 1]".into() }.into());
            }
            let scenario = Scenario::load(&args.scenario, &args.overrides)?;
            let bounds = muv::fleet::bounds::fixed_time_bounds(&scenario, args.omega, None);
            let json = serde_json::to_string_pretty(&bounds)
                .map_err(|source| Error::Json { what: "the bounds".into(), source })?;
            Ok(emit(&(json + "\n"))?)
        }
        // No command: `muv run` of the default scenario, every flag at its default.
        None => run(Cli::parse_from([OsString::from("muv"), "run".into(), default_scenario().into()])),
        Some(Command::Clean(args)) => Ok(clean(&args)?),
    }
}

/// `muv sweep`: the grid run, its table on standard output with `--markdown`; an interrupted
/// sweep, or a point that failed, is an error.
fn sweep(args: SweepArgs) -> Result<(), Error> {
    let cfg = muv::sweep::SweepConfig {
        out: args.out.unwrap_or_else(|| muv::sweep::default_out(&args.scenario)),
        scenario: args.scenario,
        grid: args.grid,
        overrides: args.overrides,
        controller: args.controller,
        jobs: args.jobs,
        quiet: args.quiet,
        faults: args.faults.plan(),
    };
    let stop = stop_on_signals()?;
    let outcome = muv::sweep::run_with(&cfg, args.force, &stop)?;
    if args.markdown {
        emit(&muv::sweep::markdown_table(&outcome))?;
    }
    if outcome.interrupted {
        let (done, total) = (outcome.points.len(), outcome.total);
        return Err(Error::SweepInterrupted { done, total, dir: outcome.dir.display().to_string() });
    }
    if !cfg.quiet {
        eprintln!("sweep: {} points in {}", outcome.points.len(), outcome.dir.display());
    }
    match outcome.points.iter().find_map(|p| p.error.as_ref()) {
        Some(e) => Err(Error::SweepPoint(e.clone())),
        None => Ok(()),
    }
}

/// `muv export`: the CSV views, the Parquet files and the MCAP file asked for, in that order.
fn export(args: ExportArgs) -> Result<(), Error> {
    let run = RunDir::new(&args.dir);
    if let Some(views) = args.csv {
        muv::output::digest::write_views(&run, views)?;
        eprintln!("{}: CSV views written ({})", args.dir.display(), views.name());
    }
    if let Some(out) = &args.parquet {
        // `--parquet` alone: into the run directory.
        let out = out.as_deref();
        let summary = muv::output::parquet::export(&run, out)?;
        let rows: u64 = summary.files.iter().map(|f| f.1).sum();
        let into = out.unwrap_or(&args.dir);
        eprintln!("{}: {} Parquet files, {rows} rows", into.display(), summary.files.len());
    }
    if let Some(mcap) = &args.mcap {
        let summary = muv::output::mcap::export(&run, mcap)?;
        eprintln!("{}: {} channels, {} messages", mcap.display(), summary.channels, summary.messages);
    }
    note_missing(&run, "the rest of the fleet is exported");
    Ok(())
}

/// `muv replay --live`: the run played back on iceoryx2 under its own prefix, until a stop.
fn replay_live(args: &ReplayArgs) -> Result<(), Error> {
    let cfg =
        muv::runtime::live::LiveConfig { dir: RunDir::new(&args.dir), speed: args.speed, prefix: args.prefix.clone() };
    let run = muv::runtime::live::prefix_of(&cfg)?;
    note_missing(&cfg.dir, "the rest of the fleet is published");
    let stop = stop_on_signals()?;
    let started = |run: &muv::ipc::RunId| {
        eprintln!(
            "live: {} at {}× real time under prefix {run} (services muv/{}/…); Ctrl-C stops",
            args.dir.display(),
            args.speed,
            run.name()
        );
    };
    let summary = match &args.foxglove {
        Some(address) => muv::runtime::foxglove::play_served(&cfg, address, &run, &stop, started)?,
        None => muv::runtime::live::play(&cfg, &run, &stop, started)?,
    };
    eprintln!("live: {} samples, {} states, {} commands published", summary.steps, summary.states, summary.commands);
    if summary.interrupted {
        return Err(Error::Interrupted { t_s: summary.t_s, dir: args.dir.display().to_string() });
    }
    Ok(())
}

/// `muv clean`: removes the files of the runs whose processes are all gone, one line per run
/// on standard output; a run whose files could not be removed is an error.
fn clean(args: &CleanArgs) -> Result<(), Error> {
    let mut failed = 0;
    for c in muv::runtime::stale::clean(args.dry_run) {
        use muv::runtime::stale::Cleaned;
        let line = match c {
            Cleaned::Removed { prefix, files } if args.dry_run => {
                format!("would remove {prefix}: {files} files (its processes are all gone)\n")
            }
            Cleaned::Removed { prefix, files } => {
                format!("removed {prefix}: {files} files (its processes are all gone)\n")
            }
            Cleaned::Kept { prefix, why } => format!("kept {prefix}: alive ({why})\n"),
            Cleaned::Failed { prefix, error } => {
                failed += 1;
                eprintln!("muv: cannot remove the files of dead run {prefix}: {error}");
                continue;
            }
        };
        emit(&line)?;
    }
    match failed {
        0 => Ok(()),
        runs => Err(Error::Clean { runs }),
    }
}

/// Flags clap takes one by one that make no command together: the binary's own, as no library
/// function parses them. Input the user can fix (exit 2).
#[derive(Debug, thiserror::Error)]
enum FlagError {
    /// `muv run`/`muv sim` with neither a scenario file nor `--followers`.
    #[error("give a scenario file or --followers N")]
    NoScenario,
    /// `muv replay` without `--follower` or `--live`: clap refuses it first
    /// (`required_unless_present`), this is what an `Option` left empty would say.
    #[error("muv replay: --follower I (or --live) is required")]
    NoReplayedFollower,
}

/// How a command ended short: the library's error, or the binary's flags.
#[derive(Debug, thiserror::Error)]
enum Failure {
    #[error(transparent)]
    Muv(Error),
    #[error(transparent)]
    Flags(#[from] FlagError),
}

/// Whatever becomes the library's error (a layer's, through [`Error`]'s `From`s) becomes a
/// failure, so that `?` takes a layer's error in one step.
impl<E> From<E> for Failure
where
    Error: From<E>,
{
    fn from(e: E) -> Self {
        Failure::Muv(e.into())
    }
}

impl Failure {
    /// The process exit code (`muv::error` decides the library's).
    fn exit_code(&self) -> u8 {
        match self {
            Failure::Muv(e) => e.exit_code(),
            Failure::Flags(_) => muv::error::EXIT_USAGE,
        }
    }
}

fn main() -> ExitCode {
    // Started under a role's name (`muv-physics --config …`, as `muv run` starts its processes):
    // that role's hidden subcommand.
    let mut args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let role = args.first().and_then(|a0| muv::runtime::process::ProcessRole::from_argv0(a0));
    if let Some(role) = role {
        args.insert(1, role.subcommand().into());
    }
    let name = role.map_or("muv", |r| r.process_name());
    let cli = Cli::parse_from(args);
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{name}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
