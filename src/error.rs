//! The errors a command can end with, and the exit code of each (decided here, once).
//!
//! Exit codes of `muv`: 0 the command finished, 1 a failure ([`EXIT_FAILURE`]), 2 input the
//! user can fix ([`EXIT_USAGE`]), 3 the run diverged ([`EXIT_DIVERGED`]: its report and figures
//! are written), 130 interrupted (SIGINT, SIGTERM, SIGHUP).

use crate::fleet::scenario::ScenarioError;
use crate::output::record::RecordError;
use crate::output::run_dir::RunDirError;
use crate::paper::model::ModelError;

/// Exit code for input the user can fix (a bad scenario, flag or directory).
pub const EXIT_USAGE: u8 = 2;
/// Exit code for a run that started and failed.
pub const EXIT_FAILURE: u8 = 1;
/// Exit code for a run that diverged (docs/model.md §5): its report and figures are written and
/// say where; this is a result, not a failure of muv.
pub const EXIT_DIVERGED: u8 = 3;
/// Exit code for a run stopped by SIGINT, SIGTERM or SIGHUP (or its launcher's death): 128 + 2,
/// what a shell reports for a program that SIGINT ended, so scripts see it was not a success.
pub const EXIT_INTERRUPTED: u8 = 130;

/// Why a command failed.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The scenario (or an override) is invalid; nothing was run or written.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The environment `muv run` gives its processes is missing or malformed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A follower process started for an id the run's scenario does not have.
    #[error("the scenario has no follower with id {follower}")]
    NotInScenario {
        /// The id it was started for.
        follower: u32,
    },
    /// A follower program given as an empty command.
    #[error("follower {follower}: an empty command")]
    EmptyCommand {
        /// The follower.
        follower: u32,
    },
    /// Followers per process (`--pack`) that the run cannot have.
    #[error(transparent)]
    Pack(#[from] PackError),
    /// CPUs (`--cpus`) the run's processes cannot be confined to.
    #[error(transparent)]
    Cpus(#[from] CpusError),
    /// Wake-ups (`--wakeup`, `--spin-us`, `--rt-priority`) that the run cannot have.
    #[error(transparent)]
    Wakeup(#[from] WakeupError),
    /// A sweep's grid (`--grid`) that is no grid.
    #[error(transparent)]
    Grid(#[from] GridError),
    /// A run directory whose report cannot be rebuilt (`muv report DIR`).
    #[error(transparent)]
    Rebuild(#[from] RebuildError),
    /// `muv agent` cannot serve as asked.
    #[error(transparent)]
    Agent(#[from] AgentError),
    /// A live replay's prefix (`muv replay --live --prefix`) that iceoryx2 cannot take.
    #[error("--prefix: {source}")]
    Prefix {
        /// Why (`RunId::parse`).
        source: crate::ipc::IpcError,
    },
    /// `muv replay --follower I` of a follower the run did not have.
    #[error("{dir}: --follower {follower}: the run has followers {ids:?}")]
    NotInRun {
        /// The run directory.
        dir: String,
        /// The follower asked for.
        follower: u32,
        /// The run's followers.
        ids: Vec<u32>,
    },
    /// The followers' placement on agents cannot run.
    #[error(transparent)]
    Place(#[from] PlaceError),
    /// A directory given as a run's holds no report muv can read (none, or of another schema).
    #[error("{path}: {why}")]
    NotAReport {
        /// The run directory, or its report.json.
        path: String,
        /// What is wrong with it.
        why: String,
    },
    /// A label of `muv report --runtime` (`--baseline`) that none of the runs given has (or
    /// whose runs ran no sample).
    #[error("{flag} {label}: no run of that label ran a sample (the labels: {labels})")]
    NoSuchLabel {
        /// The flag.
        flag: &'static str,
        /// The label given.
        label: String,
        /// The runs' labels, comma-separated.
        labels: String,
    },
    /// A number of a flag outside what it can mean: a duration no wait can hold, or past the
    /// flag's bounds.
    #[error("{flag} {value}: {why}")]
    OutOfRange {
        /// The flag, e.g. `--realtime`.
        flag: &'static str,
        /// Its value as given (in the flag's unit), in its shortest form.
        value: String,
        /// The bounds it is outside.
        why: String,
    },
    /// The model left its domain during the run (e.g. the pitch singularity).
    #[error("the simulation stopped at t = {t_s} s: {source}")]
    Model {
        /// Simulated time, s.
        t_s: f64,
        /// What happened.
        source: ModelError,
    },
    /// The run diverged (a number not finite, the physical envelope left, the pitch through
    /// ±π/2) and stopped there; its report covers the samples before.
    #[error("{0}")]
    Diverged(crate::output::report::Diverged),
    /// Writing or reading a run's files failed.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// Shared memory (iceoryx2) failed: a service, a port, a wait, the cleanup.
    #[error(transparent)]
    Ipc(#[from] crate::ipc::IpcError),
    /// A process of the run could not be started.
    #[error("cannot start {role}: {source}")]
    Spawn {
        /// Which process (`muv-physics`, or the restart of a follower).
        role: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The physics waited its start-up timeout for every follower's hello and the monitor.
    #[error(
        "start-up timed out ({after:?} without one more follower joining): {}",
        if pending.is_empty() { "the monitor never subscribed".to_string() } else { format!("no hello from followers {}", id_ranges(pending)) }
    )]
    StartupTimeout {
        /// The followers that never said hello (empty: only the monitor was missing).
        pending: Vec<u32>,
        /// How long the physics waited.
        after: std::time::Duration,
    },
    /// Followers the physics restarted (`--restart`) never said hello.
    #[error("restarted followers {} sent no hello in {after:?}", id_ranges(pending))]
    RestartTimeout {
        /// The silent followers.
        pending: Vec<u32>,
        /// How long the physics waited.
        after: std::time::Duration,
    },
    /// Followers alive (their nodes are) but silent past the hang limit in lockstep.
    #[error("followers {followers:?} are alive but sent no step-done for sample {step} in {after:?} (hung?)")]
    Hung {
        /// The silent followers.
        followers: Vec<u32>,
        /// The sample they did not answer.
        step: u64,
        /// How long the physics waited.
        after: std::time::Duration,
    },
    /// More packets for one follower than its delivery buffer holds (the physics counts them
    /// before it publishes a sample), or a follower saw a gap in its deliveries: a packet the
    /// links delivered would be lost in shared memory, which must never pass silently.
    #[error("follower {follower}: {what} at sample {step} (delivery buffer of {buffer} packets)")]
    LinkOverflow {
        /// The receiving follower.
        follower: u32,
        /// The sample.
        step: u64,
        /// What was found.
        what: String,
        /// Its delivery buffer, packets.
        buffer: usize,
    },
    /// A fault plan names a follower whose process the physics does not know.
    #[error("--kill {follower}: no process known for follower {follower}")]
    NoProcess {
        /// The follower.
        follower: u32,
    },
    /// A follower's scenario is not the physics' (another `scenario.toml` than the run's).
    #[error("follower {follower}: the physics runs another scenario")]
    ForeignScenario {
        /// The follower.
        follower: u32,
    },
    /// A follower saw the physics process go before it said the run was over.
    #[error("follower {follower}: the physics process is gone; stopping (log kept)")]
    PhysicsGone {
        /// The follower.
        follower: u32,
    },
    /// The physics of a `muv run` failed or died; the launcher still gathered the run.
    #[error("{why} (what was recorded is in {dir})")]
    PhysicsFailed {
        /// Its error as it wrote it in physics.json, or how its process ended.
        why: String,
        /// The run directory.
        dir: String,
    },
    /// The lock file of a new run is held by another process.
    #[error("{path}: locked by another process")]
    Locked {
        /// The lock file.
        path: String,
    },
    /// A JSON file (a summary, the report) could not be written or read.
    #[error("{what}: {source}")]
    Json {
        /// The file, or what was being encoded.
        what: String,
        /// What serde_json said.
        source: serde_json::Error,
    },
    /// A role's process was started on a configuration file it cannot run (missing, unreadable,
    /// or not its role's): whoever starts a role writes it (`runtime::process::RoleConfig`).
    #[error("{path}: {why}")]
    RoleConfig {
        /// The file given to `--config`.
        path: String,
        /// What is wrong with it.
        why: String,
    },
    /// The signal handler (SIGINT, SIGTERM, SIGHUP) could not be installed.
    #[error("cannot install the signal handler: {0}")]
    SignalHandler(String),
    /// A point of a sweep failed (its error is in the sweep's table).
    #[error("a point of the sweep failed: {0}")]
    SweepPoint(String),
    /// `muv clean` could not remove what some dead runs left.
    #[error("the files of {runs} dead runs could not be removed")]
    Clean {
        /// How many runs.
        runs: usize,
    },
    /// A fault plan that does not fit the scenario (`--kill`, `--restart`).
    #[error(transparent)]
    Fault(#[from] crate::fleet::fault::FaultError),

    /// Between hosts (`muv agent`, `muv run --place`).
    #[cfg(feature = "hosts")]
    #[error(transparent)]
    Hosts(#[from] crate::net::HostError),
    /// The live view (`--foxglove`) cannot serve as asked.
    #[error(transparent)]
    Foxglove(#[from] FoxgloveError),
    /// A run directory could not be prepared, written or read.
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    /// A fleet could not be generated.
    #[error(transparent)]
    Gen(#[from] crate::fleet::generate::GenError),
    /// A run could not be exported (`muv export`).
    #[error(transparent)]
    Export(#[from] crate::output::mcap::ExportError),
    /// Figures could not be drawn (or the directory is not a run).
    #[error(transparent)]
    Plot(#[from] crate::output::plot::PlotError),
    /// The disk filled during the run: it stopped at the first sample it could not record, and
    /// its report (`no_space`) covers the samples before.
    #[error("{file}: no space left on device at t = {} s; the report covers the {samples} samples recorded", crate::fleet::engine::divergence::short_time(*.at_s))]
    NoSpace {
        /// The file that had no room.
        file: String,
        /// The time of the sample that could not be recorded, s.
        at_s: f64,
        /// The samples recorded (and reported).
        samples: u64,
    },
    /// The run was stopped by a signal before its end; its report (`interrupted: true`) covers
    /// the samples run.
    #[error("interrupted at t = {t_s:.2} s; what ran is in {dir} (report.json says interrupted)")]
    Interrupted {
        /// Simulated time reached, s.
        t_s: f64,
        /// The run directory.
        dir: String,
    },
    /// The run was stopped by a signal during its start-up, before its first sample; its report
    /// says so (`interrupted: true`, `steps` 0).
    #[error(
        "interrupted during start-up, before its first sample; its report is in {dir} (report.json says interrupted)"
    )]
    InterruptedStarting {
        /// The run directory.
        dir: String,
    },
    /// `muv replay --follower I` of a follower whose recording the run directory does not have
    /// (report.json's `recording_missing` says why).
    #[error("{dir}: follower {follower} has no recording to replay: {why}")]
    NoRecording {
        /// The follower.
        follower: u32,
        /// The run directory.
        dir: String,
        /// Why, as report.json says it.
        why: String,
    },
    /// A sweep was stopped by a signal before every point ran; its CSV and figures hold the
    /// points that did.
    #[error("interrupted after {done} of {total} points; their results are in {dir}")]
    SweepInterrupted {
        /// Points run.
        done: usize,
        /// Points of the grid.
        total: usize,
        /// The sweep directory.
        dir: String,
    },
    /// `muv replay --check`: the replayed controller did not give the recorded outputs.
    #[error("replay of follower {follower}: {differing} of {samples} samples differ (first at sample {first})")]
    ReplayDiffers {
        /// The follower.
        follower: u32,
        /// Samples that differ.
        differing: u64,
        /// Samples compared.
        samples: u64,
        /// The first that differs.
        first: u64,
    },
    /// A command that cannot run a follower whose controller is a program of the user's
    /// (`command` in the scenario, `--follower-cmd`): only `muv run` has a process per follower.
    #[error(
        "follower {follower} runs a program of its own (`{command}`): {what} cannot run it (its followers \
         are not processes); run the scenario with `muv run`"
    )]
    ExternalFollower {
        /// The follower.
        follower: u32,
        /// Its command, as a shell would show it.
        command: String,
        /// The command that refused (`muv sim`, …).
        what: &'static str,
    },
    /// A follower program of the user's did not join the run (no hello) within the join timeout.
    #[error(
        "follower {follower} (`{command}`) did not join the run within {after:?} (--join-timeout-ms); \
         its output is in {log}"
    )]
    JoinTimeout {
        /// The follower.
        follower: u32,
        /// Its command.
        command: String,
        /// How long the physics waited.
        after: std::time::Duration,
        /// Its log file (standard output and error).
        log: String,
    },
    /// A follower's process ended before it joined the run.
    #[error("follower {follower} (`{command}`) ended before joining the run ({status}); its output is in {log}{tail}")]
    FollowerExited {
        /// The follower.
        follower: u32,
        /// Its command.
        command: String,
        /// How it ended (exit code or signal).
        status: String,
        /// Its log file.
        log: String,
        /// The last lines of the log, indented, or nothing.
        tail: String,
    },
    /// A follower speaks another version of the follower protocol (docs/protocol.md).
    #[error(
        "follower {follower} speaks follower protocol {theirs}, this muv speaks {ours} (docs/protocol.md): \
         update the follower or muv"
    )]
    ProtocolMismatch {
        /// The follower.
        follower: u32,
        /// The version its hello carried.
        theirs: u32,
        /// This muv's, [`crate::ipc::PROTOCOL_VERSION`].
        ours: u32,
    },
    /// `muv replay --from/--to`: a window that is not a time span of the run, or that holds no
    /// sample the follower ran; a comparison of nothing would say "identical".
    #[error("muv replay{}: {why}", window(*from_s, *to_s))]
    ReplayWindow {
        /// `--from`, s.
        from_s: Option<f64>,
        /// `--to`, s.
        to_s: Option<f64>,
        /// What is wrong with it.
        why: String,
    },
    /// Other I/O.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

/// Follower ids for a message, runs of consecutive ids as ranges (`2, 5–9, 12`), and how many
/// when there are more than a few: a message about 1000 followers stays a line.
pub fn id_ranges(ids: &[u32]) -> String {
    let mut sorted = ids.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut runs: Vec<(u32, u32)> = Vec::new();
    for id in sorted.iter().copied() {
        match runs.last_mut() {
            Some((_, end)) if *end + 1 == id => *end = id,
            _ => runs.push((id, id)),
        }
    }
    let shown: Vec<String> =
        runs.iter().take(8).map(|&(a, b)| if a == b { a.to_string() } else { format!("{a}–{b}") }).collect();
    let more = if runs.len() > 8 { ", …" } else { "" };
    let count = if sorted.len() > 3 { format!(" ({} followers)", sorted.len()) } else { String::new() };
    format!("{}{more}{count}", shown.join(", "))
}

impl Error {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Scenario(_)
            | Error::Env(_)
            | Error::NotInScenario { .. }
            | Error::EmptyCommand { .. }
            | Error::Pack(_)
            | Error::Cpus(_)
            | Error::Wakeup(_)
            | Error::Grid(_)
            | Error::Rebuild(_)
            | Error::Agent(_)
            | Error::Prefix { .. }
            | Error::NotInRun { .. }
            | Error::NotAReport { .. }
            | Error::NoSuchLabel { .. }
            | Error::Place(_)
            | Error::Fault(_)
            | Error::ExternalFollower { .. }
            | Error::ReplayWindow { .. }
            | Error::NoRecording { .. }
            | Error::RoleConfig { .. }
            | Error::OutOfRange { .. } => EXIT_USAGE,
            Error::Gen(e) if e.is_usage() => EXIT_USAGE,
            Error::RunDir(e) if e.is_usage() => EXIT_USAGE,
            // A run directory the user names whose files do not decode is theirs to fix, as in
            // `muv report`.
            Error::Plot(e) if e.is_usage() => EXIT_USAGE,
            Error::Export(e) if e.is_usage() => EXIT_USAGE,
            Error::Foxglove(e) if e.is_usage() => EXIT_USAGE,
            #[cfg(feature = "hosts")]
            Error::Hosts(e) if e.is_usage() => EXIT_USAGE,
            Error::Diverged(_) => EXIT_DIVERGED,
            Error::Interrupted { .. } | Error::InterruptedStarting { .. } | Error::SweepInterrupted { .. } => {
                EXIT_INTERRUPTED
            }
            // A full disk is no input the user got wrong: the run failed, its report is written.
            Error::NoSpace { .. } => EXIT_FAILURE,
            _ => EXIT_FAILURE,
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
        move |source| Error::Io { path: path.display().to_string(), source }
    }
}

/// ` --from A --to B` as given (each part when given), for [`Error::ReplayWindow`].
fn window(from_s: Option<f64>, to_s: Option<f64>) -> String {
    use crate::paper::math::Num;
    let from = from_s.map(|t| format!(" --from {}", Num(t)));
    let to = to_s.map(|t| format!(" --to {}", Num(t)));
    from.into_iter().chain(to).collect()
}

impl Error {
    /// The end of a run whose report says the disk filled (`no_space`) in run directory `dir`.
    pub fn no_space(dir: &std::path::Path, report: &crate::output::report::Report) -> Option<Error> {
        report.no_space.as_ref().map(|n| Error::NoSpace {
            file: dir.join(&n.file).display().to_string(),
            at_s: n.at_s,
            samples: report.steps,
        })
    }
}

impl From<crate::output::digest::Halt> for Error {
    fn from(h: crate::output::digest::Halt) -> Self {
        match h {
            crate::output::digest::Halt::Diverged(d) => d.into(),
            crate::output::digest::Halt::Record(e) => e.into(),
        }
    }
}

impl From<crate::fleet::engine::Divergence> for Error {
    fn from(d: crate::fleet::engine::Divergence) -> Self {
        Error::Diverged(d.into())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn id_ranges_keep_a_message_to_a_line() {
        assert_eq!(super::id_ranges(&[3]), "3");
        assert_eq!(super::id_ranges(&[4, 2, 3]), "2–4");
        assert_eq!(super::id_ranges(&[1, 2, 5, 9, 10]), "1–2, 5, 9–10 (5 followers)");
        let many: Vec<u32> = (5..=1024).collect();
        assert_eq!(super::id_ranges(&many), "5–1024 (1020 followers)");
        let odd: Vec<u32> = (1..=40).filter(|i| i % 2 == 1).collect();
        assert!(super::id_ranges(&odd).ends_with(", … (20 followers)"), "{}", super::id_ranges(&odd));
    }

    /// The usage errors say what they said as free messages, word for word; scripts and the
    /// tests of the commands match on them.
    #[test]
    fn usage_errors_keep_their_words() {
        use super::*;
        let io = || std::io::Error::from_raw_os_error(libc::EPERM);
        let json = || serde_json::from_str::<u32>("x").unwrap_err();
        let rebuild = |why| Error::from(RebuildError { dir: "runs/a".into(), why });
        let cases: Vec<(Error, String)> = vec![
            (EnvError::RunUnset { var: "MUV_RUN" }.into(), "MUV_RUN is not set: start this through `muv run`".into()),
            (
                EnvError::FollowerUnset { var: "MUV_FOLLOWER" }.into(),
                "MUV_FOLLOWER is not set: a follower program is started by `muv run --follower-cmd`".into(),
            ),
            (
                EnvError::NotANumber { var: "MUV_PROTOCOL", value: "x".into() }.into(),
                "MUV_PROTOCOL=x: not a whole number".into(),
            ),
            (EnvError::NotAnId { var: "MUV_FOLLOWER" }.into(), "MUV_FOLLOWER: not a follower id".into()),
            (
                EnvError::Wakeup { var: "MUV_WAKEUP", value: "poll".into() }.into(),
                "MUV_WAKEUP=poll: futex or sockets".into(),
            ),
            (
                EnvError::Controller { var: "MUV_CONTROLLER", value: "pid".into() }.into(),
                "MUV_CONTROLLER=pid: not a law of this muv".into(),
            ),
            (Error::NotInScenario { follower: 7 }, "the scenario has no follower with id 7".into()),
            (Error::EmptyCommand { follower: 2 }, "follower 2: an empty command".into()),
            (PackError::Zero.into(), "--pack 0: at least one follower per process".into()),
            (
                PackError::WithFaults { pack: 3 }.into(),
                "--kill/--restart with --pack 3: a kill ends a process, and with it every follower it runs; use \
                 --pack 1 (the default) for follower faults"
                    .into(),
            ),
            (
                CpusError::NotAllowed { cpu: 5, allowed: "0-1".into() }.into(),
                "--cpus: CPU 5 is not one this process may run on (it may run on 0-1)".into(),
            ),
            (
                PlaceError::CommandOnAgent { id: 2, agent: "b".into(), command: "python3 c.py".into() }.into(),
                "--place 2@b: follower 2 runs a program of its own (`python3 c.py`), and an agent never runs a \
                 command sent over the network: run it on this host, or have the agent's operator allow it (`muv \
                 agent --allow-follower NAME=COMMAND`) and name it in the follower's table (`program = \"NAME\"`)"
                    .into(),
            ),
            (WakeupError::SpinWithSockets.into(), "--spin-us: only --wakeup futex spins before it blocks".into()),
            (
                WakeupError::PriorityRange { priority: 0 }.into(),
                "--rt-priority 0: SCHED_FIFO priorities are 1 to 99".into(),
            ),
            (
                WakeupError::PriorityWithSpin.into(),
                "--rt-priority with --spin-us: a spinning real-time process can starve the machine".into(),
            ),
            (
                WakeupError::PriorityNotAllowed { priority: 5 }.into(),
                "--rt-priority 5: not allowed to this user (needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at \
                 least 5)"
                    .into(),
            ),
            (
                WakeupError::EnterFifo { priority: 5, source: io() }.into(),
                format!("--rt-priority 5: cannot enter SCHED_FIFO: {}", io()),
            ),
            (GridError::EmptyKey.into(), "--grid: empty key (expected key=v1,v2,…)".into()),
            (GridError::NoValues { key: "a.x".into() }.into(), "--grid a.x: no values (expected key=v1,v2,…)".into()),
            (GridError::KeyTwice { key: "a.x".into() }.into(), "--grid a.x: the key is given twice".into()),
            (
                rebuild(Unrebuildable::NoProcesses),
                "runs/a: cannot rebuild its report: no processes.json (not a muv run)".into(),
            ),
            (
                rebuild(Unrebuildable::RunGoing { why: "nodes alive: physics".into() }),
                "runs/a: cannot rebuild its report: the run is still going (nodes alive: physics); its launcher \
                 writes the report at its end"
                    .into(),
            ),
            (
                rebuild(Unrebuildable::NoController),
                "runs/a: cannot rebuild its report: processes.json does not name the controller (a run of an \
                 older muv)"
                    .into(),
            ),
            (
                rebuild(Unrebuildable::NoJournal { file: "sim.json", source: io() }),
                format!("runs/a: cannot rebuild its report: no sim.json ({}): not a muv sim", io()),
            ),
            (
                rebuild(Unrebuildable::BadJournal { path: "runs/a/sim.json".into(), source: json() }),
                format!("runs/a: cannot rebuild its report: runs/a/sim.json: {} (written by another muv?)", json()),
            ),
            (
                rebuild(Unrebuildable::SimGoing { pid: 42 }),
                "runs/a: cannot rebuild its report: the run is still going (muv sim, pid 42); it writes its \
                 report at its end"
                    .into(),
            ),
            (
                rebuild(Unrebuildable::BadPlan { path: "runs/a/sim.json".into(), why: "bad".into() }),
                "runs/a: cannot rebuild its report: runs/a/sim.json: bad".into(),
            ),
            (
                AgentError::from(AgentNameError::Length { name: String::new(), max: 32 }).into(),
                "agent name \"\": 1 to 32 characters".into(),
            ),
            (
                AgentError::from(AgentNameError::Characters { name: "a b".into() }).into(),
                "agent name \"a b\": only ASCII letters, digits, '_' and '-'".into(),
            ),
            (
                AgentError::Allowed { name: "a b".into() }.into(),
                "--allow-follower a b=…: a name is 1 to 32 ASCII letters, digits, '_', '-' or '.', and the command \
                 names the program to run"
                    .into(),
            ),
            (
                AgentError::NoHostsFeature { name: "b".into() }.into(),
                "muv agent --name b: this muv was built without the `hosts` feature (Zenoh); build it with \
                 `cargo build --release --features hosts`"
                    .into(),
            ),
            (
                Error::NotInRun { dir: "runs/a".into(), follower: 9, ids: vec![1, 2, 3] },
                "runs/a: --follower 9: the run has followers [1, 2, 3]".into(),
            ),
        ];
        for (e, said) in cases {
            assert_eq!(e.to_string(), said);
            assert_eq!(e.exit_code(), EXIT_USAGE, "{said}");
        }
        let prefix = crate::ipc::RunId::parse("a b").unwrap_err();
        let said = format!("--prefix: {prefix}");
        let e = Error::Prefix { source: prefix };
        assert_eq!((e.to_string(), e.exit_code()), (said, EXIT_USAGE));
    }
}

/// A placement (`--connect`, `--place`) that cannot run; input the user can fix.
#[derive(Debug, thiserror::Error)]
pub enum PlaceError {
    /// Agents named, no follower placed on one.
    #[error("--connect without --place: no follower is placed on an agent")]
    ConnectWithoutPlace,
    /// Followers placed on agents by a muv that cannot reach agents.
    #[error(
        "--place: this muv was built without the `hosts` feature (Zenoh); build it with `cargo build --release --features hosts`"
    )]
    NoHostsFeature,
    /// Followers placed, no agent to reach.
    #[error("--place needs --connect ENDPOINT (where the agents listen)")]
    PlaceWithoutConnect,
    /// A placed id that is no follower of the scenario.
    #[error("--place {place}: the scenario has no follower {id}")]
    NoSuchFollower {
        /// The placement as given.
        place: String,
        /// The id.
        id: u32,
    },
    /// A follower placed on two agents (or twice on one).
    #[error("--place {place}: follower {id} is placed twice")]
    PlacedTwice {
        /// The second placement naming it.
        place: String,
        /// The id.
        id: u32,
    },
    /// A planned kill or restart of a follower on an agent: the physics injects faults by pid.
    #[error(
        "--kill/--restart of follower {id}: it runs on agent {agent}; faults are injected by pid on the physics' host only (kill its process on its host instead)"
    )]
    RemoteFault {
        /// The follower.
        id: u32,
        /// Its agent.
        agent: String,
    },
    /// Remote followers with socket wake-ups, which the bridge does not relay.
    #[error("--place: remote followers are bridged with --wakeup futex only")]
    SocketsWakeup,
    /// `--tls` or `--insecure` with no follower on an agent.
    #[error("{flag} without --place: it secures the links to agents, and no follower is placed on one")]
    HostFlagWithoutPlace {
        /// The flag.
        flag: &'static str,
    },
    /// A follower with a command placed on an agent: an agent never runs a command it was sent.
    #[error(
        "--place {id}@{agent}: follower {id} runs a program of its own (`{command}`), and an agent never runs a \
         command sent over the network: run it on this host, or have the agent's operator allow it (`muv agent \
         --allow-follower NAME=COMMAND`) and name it in the follower's table (`program = \"NAME\"`)"
    )]
    CommandOnAgent {
        /// The follower.
        id: u32,
        /// The agent it is placed on.
        agent: String,
        /// Its command, as a shell shows it.
        command: String,
    },
    /// A follower naming an agent's program that runs on this host: only an agent runs it.
    #[error(
        "follower {id} names the program {name:?} of an agent's operator (`program` in its table): place it on that \
         agent (`--place {id}@AGENT`), or give it a `command` to run here"
    )]
    ProgramHere {
        /// The follower.
        id: u32,
        /// The program's name.
        name: String,
    },
}

/// The environment `muv run` gives the processes it starts (docs/protocol.md lists a follower
/// program's), missing or malformed: the process was started some other way.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// A variable every process of a run gets (the run's prefix).
    #[error("{var} is not set: start this through `muv run`")]
    RunUnset {
        /// The variable.
        var: &'static str,
    },
    /// A variable a follower program gets.
    #[error("{var} is not set: a follower program is started by `muv run --follower-cmd`")]
    FollowerUnset {
        /// The variable.
        var: &'static str,
    },
    /// A variable that holds a count or a sample number.
    #[error("{var}={value}: not a whole number")]
    NotANumber {
        /// The variable.
        var: &'static str,
        /// Its value.
        value: String,
    },
    /// A follower id past `u32`.
    #[error("{var}: not a follower id")]
    NotAnId {
        /// The variable.
        var: &'static str,
    },
    /// A wake-up mechanism muv does not have.
    #[error("{var}={value}: futex or sockets")]
    Wakeup {
        /// The variable.
        var: &'static str,
        /// Its value.
        value: String,
    },
    /// A control law muv does not have.
    #[error("{var}={value}: not a law of this muv")]
    Controller {
        /// The variable.
        var: &'static str,
        /// Its value.
        value: String,
    },
}

/// `--pack K` that the run cannot have.
#[derive(Debug, thiserror::Error)]
pub enum PackError {
    /// No follower per process.
    #[error("--pack 0: at least one follower per process")]
    Zero,
    /// Follower faults with several followers per process: a kill would end the whole pack.
    #[error(
        "--kill/--restart with --pack {pack}: a kill ends a process, and with it every follower it runs; \
         use --pack 1 (the default) for follower faults"
    )]
    WithFaults {
        /// Followers per process.
        pack: usize,
    },
}

/// CPUs (`muv run --cpus LIST`) that the run's processes cannot be confined to.
#[derive(Debug, thiserror::Error)]
pub enum CpusError {
    /// A list that is no list of CPUs.
    #[error("--cpus {value}: {why}")]
    Syntax {
        /// As given.
        value: String,
        /// What is wrong with it.
        why: String,
    },
    /// A CPU beyond the largest an affinity mask holds.
    #[error("--cpus: CPU {cpu} is beyond the largest an affinity can name ({max})")]
    TooLarge {
        /// The CPU.
        cpu: usize,
        /// The largest there is.
        max: usize,
    },
    /// A CPU this process may not run on (it does not exist, is offline, or is outside the
    /// affinity of a container or of `taskset`).
    #[error("--cpus: CPU {cpu} is not one this process may run on (it may run on {allowed})")]
    NotAllowed {
        /// The CPU.
        cpu: usize,
        /// The CPUs it may run on, as a list of ranges.
        allowed: String,
    },
    /// The kernel does not let this process set a CPU affinity.
    #[error("--cpus: the CPU affinity cannot be read or set here: {source}")]
    Unavailable {
        /// What the kernel said.
        source: std::io::Error,
    },
}

/// Wake-ups (`--wakeup`, `--spin-us`, `--rt-priority P`) that the run cannot have, or a process
/// that could not take its real-time priority.
#[derive(Debug, thiserror::Error)]
pub enum WakeupError {
    /// A spin before blocking with socket wake-ups, which only block.
    #[error("--spin-us: only --wakeup futex spins before it blocks")]
    SpinWithSockets,
    /// A priority outside `SCHED_FIFO`'s.
    #[error("--rt-priority {priority}: SCHED_FIFO priorities are 1 to 99")]
    PriorityRange {
        /// The priority.
        priority: u8,
    },
    /// A real-time priority with a spin.
    #[error("--rt-priority with --spin-us: a spinning real-time process can starve the machine")]
    PriorityWithSpin,
    /// A priority this user may not take.
    #[error(
        "--rt-priority {priority}: not allowed to this user (needs root, CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority})"
    )]
    PriorityNotAllowed {
        /// The priority.
        priority: u8,
    },
    /// `sched_setscheduler(2)` refused.
    #[error("--rt-priority {priority}: cannot enter SCHED_FIFO: {source}")]
    EnterFifo {
        /// The priority.
        priority: u8,
        /// What the OS said.
        source: std::io::Error,
    },
}

/// `--grid key=v1,v2,…` axes that make no grid.
#[derive(Debug, thiserror::Error)]
pub enum GridError {
    /// An axis with no key.
    #[error("--grid: empty key (expected key=v1,v2,…)")]
    EmptyKey,
    /// An axis with no value.
    #[error("--grid {key}: no values (expected key=v1,v2,…)")]
    NoValues {
        /// The key.
        key: String,
    },
    /// Two axes of one key.
    #[error("--grid {key}: the key is given twice")]
    KeyTwice {
        /// The key.
        key: String,
    },
}

/// A run directory whose report `muv report DIR` cannot rebuild.
#[derive(Debug, thiserror::Error)]
#[error("{dir}: cannot rebuild its report: {why}")]
pub struct RebuildError {
    /// The run directory.
    pub dir: String,
    /// Why not.
    pub why: Unrebuildable,
}

/// Why a run directory's report cannot be rebuilt ([`RebuildError`]).
#[derive(Debug, thiserror::Error)]
pub enum Unrebuildable {
    /// A `muv run` directory has processes.json from its start.
    #[error("no processes.json (not a muv run)")]
    NoProcesses,
    /// A process of the `muv run` lives: it would read recordings still being written.
    #[error("the run is still going ({why}); its launcher writes the report at its end")]
    RunGoing {
        /// What shows it alive.
        why: String,
    },
    /// processes.json of a muv from before it named the controller.
    #[error("processes.json does not name the controller (a run of an older muv)")]
    NoController,
    /// A `muv sim` directory has its journal from its start.
    #[error("no {file} ({source}): not a muv sim")]
    NoJournal {
        /// The journal's file name.
        file: &'static str,
        /// Why it cannot be opened.
        source: std::io::Error,
    },
    /// A journal that does not decode.
    #[error("{path}: {source} (written by another muv?)")]
    BadJournal {
        /// The journal.
        path: String,
        /// What serde_json said.
        source: serde_json::Error,
    },
    /// The `muv sim` process lives (it holds its journal's lock).
    #[error("the run is still going (muv sim, pid {pid}); it writes its report at its end")]
    SimGoing {
        /// Its pid.
        pid: u32,
    },
    /// A journal whose fault plan does not parse.
    #[error("{path}: {why}")]
    BadPlan {
        /// The journal.
        path: String,
        /// What is wrong with the plan.
        why: String,
    },
}

/// `muv agent` cannot serve as asked.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// A name that is not one.
    #[error(transparent)]
    Name(#[from] AgentNameError),
    /// A program allowed under a name no scenario can give, or with no program to run.
    #[error(
        "--allow-follower {name}=…: a name is 1 to 32 ASCII letters, digits, '_', '-' or '.', and the command names \
         the program to run"
    )]
    Allowed {
        /// The name.
        name: String,
    },
    /// A muv built without Zenoh.
    #[error(
        "muv agent --name {name}: this muv was built without the `hosts` feature (Zenoh); build it with \
         `cargo build --release --features hosts`"
    )]
    NoHostsFeature {
        /// The agent's name.
        name: String,
    },
    /// `muv certs` of a muv built without Zenoh (whose TLS the certificates are for).
    #[error(
        "muv certs {dir}: this muv was built without the `hosts` feature (Zenoh); build it with \
         `cargo build --release --features hosts`"
    )]
    CertsNoHostsFeature {
        /// The directory asked for.
        dir: String,
    },
}

/// An agent name that cannot be one: it is a Zenoh key-expression chunk and a directory name.
#[derive(Debug, thiserror::Error)]
pub enum AgentNameError {
    /// Empty, or too long.
    #[error("agent name {name:?}: 1 to {max} characters")]
    Length {
        /// The name.
        name: String,
        /// The longest allowed.
        max: usize,
    },
    /// A character other than an ASCII letter, a digit, `_` or `-`.
    #[error("agent name {name:?}: only ASCII letters, digits, '_' and '-'")]
    Characters {
        /// The name.
        name: String,
    },
}

/// Why the live view (`muv run --foxglove`, `muv replay --live --foxglove`) cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    /// `--foxglove` in a muv built without the feature.
    #[error(
        "--foxglove: this muv was built without the `foxglove` feature; build it with \
         `cargo build --release --features foxglove`"
    )]
    NoFeature,
    /// An address that is no HOST:PORT.
    #[error("--foxglove {given}: {why}")]
    BadAddress {
        /// What was given.
        given: String,
        /// What is wrong with it.
        why: String,
    },
    /// The address cannot be bound (a port in use, a host not of this machine).
    #[error("--foxglove: cannot listen on {address}: {reason}")]
    Bind {
        /// HOST:PORT.
        address: String,
        /// The system's reason.
        reason: String,
    },
    /// The server failed while serving.
    #[error("the foxglove server: {reason}")]
    Serve {
        /// Why.
        reason: String,
    },
}

impl FoxgloveError {
    /// Whether the user can fix it (exit code 2): all but a failure while serving.
    pub fn is_usage(&self) -> bool {
        !matches!(self, FoxgloveError::Serve { .. })
    }
}
