//! The run directory of docs/runtime.md §5, shared by `muv sim` and `muv run`: [`RunDir`] names
//! every file in it and is the one reader and writer of it.
//!
//! | file | written by | what |
//! | --- | --- | --- |
//! | `scenario.toml` | [`RunDir::prepare`] | the resolved scenario (`muv sim <dir>/scenario.toml` runs it again) |
//! | `vehicle.toml` | [`RunDir::prepare`] | the vehicle file the resolved scenario names |
//! | `states.bin`, `follower-<id>.bin`, `events.bin` | `muv sim`; the processes of `muv run` | the recordings ([`record`]) |
//! | `links.bin` | `muv sim`; the physics of `muv run` | what every edge did at every sample (runs whose links are not ideal) |
//! | `medium.bin` | `muv sim`; the physics of `muv run` | every transmission on the shared channel (runs whose vehicles share one) |
//! | `thrusters.bin` (runs with thruster faults) | `muv sim`; the physics of `muv run` | the applied thrust per thruster |
//! | `states.csv`, `follower-<id>.csv`, `events.csv`, `thrusters.csv` | [`digest::finish`](crate::digest::finish) | the CSV views of the recordings |
//! | `report.json` | [`digest::finish`](crate::digest::finish) | the report ([`report`](crate::report)) |
//! | `processes.json`, `physics.json`, `monitor.json` | `muv run` | the launcher's and the processes' summaries |
//! | `figures/` | [`crate::plot`] | the figures, PNG and SVG |

use std::path::{Path, PathBuf};

use crate::atomic;
use crate::record::{self, RecordError, RunRecord};
use crate::report::Report;
use crate::room::{CsvViews, check_room, report_size};
use muv_fleet::scenario::{Scenario, ScenarioError};
use muv_paper::control::ControllerKind;

/// Why a run directory could not be prepared, written or read. Every variant names the path;
/// [`RunDirError::is_usage`] tells the ones the user can fix.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    /// The directory `--out` names cannot hold the run: a file, not creatable or writable, or
    /// holding files already (another run, without `--force`).
    #[error("run directory {}: {reason}", .path.display())]
    Unusable {
        /// The directory.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The directory is being written by a live run (or sweep): it is never replaced, whatever
    /// `--force` says.
    #[error("run directory {}: {holder} is writing it; a live run's directory is never replaced (wait for its end, or give another directory)", .path.display())]
    Live {
        /// The directory.
        path: PathBuf,
        /// Who holds it: the command and its pid, e.g. `muv run (pid 4242)`.
        holder: String,
    },
    /// Where an export is to go cannot take it (`muv export --parquet DIR`).
    #[error("{}: {reason}", .path.display())]
    Output {
        /// The directory or file named.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The run would not fit: its recordings on the disk, or its record in memory.
    #[error(transparent)]
    NoRoom(#[from] crate::room::NoRoom),
    /// The directory is not a run directory (a file it must hold is missing).
    #[error("{}: not a run directory ({reason})", .path.display())]
    NotARun {
        /// The directory.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// A run directory without its report: its run was killed before it wrote one (`muv report
    /// DIR` rebuilds it from the recordings).
    #[error("{}: no report.json: its {runner} did not finish (killed?); `muv report {}` rebuilds it from the recordings", .path.display(), .path.display())]
    Unfinished {
        /// The directory.
        path: PathBuf,
        /// What ran it.
        runner: Runner,
    },
    /// `report.json` does not decode (cut, foreign, or another muv's): said as [`Self::Format`]
    /// is, with the schema the file names kept for a command that explains schemas.
    #[error("{}: {reason}", .path.display())]
    BadReport {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
        /// The `schema` it names, if it parses as JSON with one.
        schema: Option<String>,
    },
    /// A file of the run could not be decoded.
    #[error("{}: {reason}", .path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The resolved scenario of the run does not load.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A recording could not be written or read.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The disk had no room for the CSV views at the end of a run: its report.json is written
    /// (in the room the run reserved), the views are not.
    #[error("{source}: the CSV views are not written, report.json is; `muv export {} --csv` writes them once there is room", .dir.display())]
    ViewsNoRoom {
        /// The view that had no room ([`RecordError::NoSpace`]).
        source: RecordError,
        /// The run directory.
        dir: PathBuf,
    },
    /// A report could not be encoded.
    #[error("{0}")]
    Encode(String),
    /// The file system said no.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl RunDirError {
    /// Whether the user can fix it (exit code 2): a bad `--out`, a run that does not fit, a
    /// directory that is not a run or whose files do not decode, a bad resolved scenario.
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            RunDirError::Unusable { .. }
                | RunDirError::Live { .. }
                | RunDirError::Output { .. }
                | RunDirError::NoRoom(_)
                | RunDirError::NotARun { .. }
                | RunDirError::Unfinished { .. }
                | RunDirError::BadReport { .. }
                | RunDirError::Format { .. }
                | RunDirError::Scenario(_)
        )
    }

    pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
        move |source| RunDirError::Io { path: path.to_path_buf(), source }
    }
}

/// What runs a run directory's run: `muv sim` (one process) or `muv run` (a launcher and its
/// processes); each leaves its own file of how it was started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Runner {
    /// `muv sim`: `sim.json` while it runs.
    Sim,
    /// `muv run`: `processes.json`.
    Run,
}

impl std::fmt::Display for Runner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Runner::Sim => "muv sim",
            Runner::Run => "muv run",
        })
    }
}

/// One run directory: where each of its files is, and how it is prepared, finished and read.
///
/// A `RunDir` is only a path until one of its methods touches the disk; it holds no file open.
/// It is written and read as its path (a role's configuration holds one).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(transparent)]
pub struct RunDir {
    path: PathBuf,
}

impl RunDir {
    /// The resolved scenario.
    pub const SCENARIO: &str = "scenario.toml";
    /// The vehicle file the resolved scenario names (a copy of the scenario's own).
    pub const VEHICLE: &str = "vehicle.toml";
    /// The report.
    pub const REPORT: &str = "report.json";
    /// Every vehicle's states, leader first in each sample.
    pub const STATES_BIN: &str = "states.bin";
    /// The CSV view of [`Self::STATES_BIN`].
    pub const STATES_CSV: &str = "states.csv";
    /// Every transmission.
    pub const EVENTS_BIN: &str = "events.bin";
    /// The CSV view of [`Self::EVENTS_BIN`].
    pub const EVENTS_CSV: &str = "events.csv";
    /// The applied thrust per thruster, after the clamp and the faults (runs with thruster
    /// faults only: the files of every other run stay as they were).
    pub const THRUSTERS_BIN: &str = "thrusters.bin";
    /// The CSV view of [`Self::THRUSTERS_BIN`].
    pub const THRUSTERS_CSV: &str = "thrusters.csv";
    /// What every directed edge did at every sample ([`muv_fleet::link::LinkSample`]):
    /// written only when the links are not ideal (the files of every other run stay as they
    /// were).
    pub const LINKS_BIN: &str = "links.bin";
    /// Every transmission on the shared channel ([`muv_fleet::link::medium::Transmission`]):
    /// written only when the vehicles share one (`links.medium = "shared"`).
    pub const MEDIUM_BIN: &str = "medium.bin";
    /// The launcher's list of the processes of a `muv run` (and how it was started).
    pub const PROCESSES: &str = "processes.json";
    /// What a `muv sim` in progress is (controller, fault plan, pid), locked by its process and
    /// removed once report.json is written: left only by a `muv sim` that was killed.
    pub const SIM_JOURNAL: &str = "sim.json";
    /// What the physics process leaves for the launcher.
    pub const PHYSICS_SUMMARY: &str = "physics.json";
    /// What the monitor process leaves for the launcher.
    pub const MONITOR_SUMMARY: &str = "monitor.json";
    /// The configuration of each process of a `muv run` (JSON, one file per process), written by
    /// whoever starts it: the launcher, the physics for a restarted follower, an agent.
    pub const ROLES: &str = "roles";
    /// The figures.
    pub const FIGURES: &str = "figures";

    /// The run directory at `path` (nothing is read or created).
    pub fn new(path: impl Into<PathBuf>) -> RunDir {
        RunDir { path: path.into() }
    }

    /// `--out`, or `runs/<scenario>-<controller>-<UTC date-time>` unless the user named one.
    pub fn for_run(out: Option<&Path>, scenario: &Scenario, kind: ControllerKind) -> RunDir {
        match out {
            Some(dir) => RunDir::new(dir),
            None => {
                let stamp = humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string();
                let stamp: String = stamp.chars().filter(|c| c.is_ascii_digit()).collect();
                let (date, time) = stamp.split_at(8.min(stamp.len()));
                RunDir::new(PathBuf::from("runs").join(format!(
                    "{}-{}-{date}-{time}",
                    scenario.file.scenario.name,
                    kind.name()
                )))
            }
        }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `scenario.toml`, the resolved scenario.
    pub fn scenario(&self) -> PathBuf {
        self.path.join(Self::SCENARIO)
    }
    /// `vehicle.toml`.
    pub fn vehicle(&self) -> PathBuf {
        self.path.join(Self::VEHICLE)
    }
    /// `report.json`.
    pub fn report(&self) -> PathBuf {
        self.path.join(Self::REPORT)
    }
    /// `states.bin`.
    pub fn states_bin(&self) -> PathBuf {
        self.path.join(Self::STATES_BIN)
    }
    /// `states.csv`.
    pub fn states_csv(&self) -> PathBuf {
        self.path.join(Self::STATES_CSV)
    }
    /// `events.bin`.
    pub fn events_bin(&self) -> PathBuf {
        self.path.join(Self::EVENTS_BIN)
    }
    /// `events.csv`.
    pub fn events_csv(&self) -> PathBuf {
        self.path.join(Self::EVENTS_CSV)
    }
    /// `thrusters.bin`.
    pub fn thrusters_bin(&self) -> PathBuf {
        self.path.join(Self::THRUSTERS_BIN)
    }
    /// `thrusters.csv`.
    pub fn thrusters_csv(&self) -> PathBuf {
        self.path.join(Self::THRUSTERS_CSV)
    }
    /// `<view>.parquet`, the Parquet file of a view (`states`, `events`, `follower-<id>`,
    /// `thrusters`: `muv export --parquet`).
    pub fn parquet(&self, view: &str) -> PathBuf {
        self.path.join(format!("{view}.parquet"))
    }
    /// `links.bin`.
    pub fn links_bin(&self) -> PathBuf {
        self.path.join(Self::LINKS_BIN)
    }
    /// `medium.bin`.
    pub fn medium_bin(&self) -> PathBuf {
        self.path.join(Self::MEDIUM_BIN)
    }
    /// `follower-<id>.bin`, follower `id`'s samples.
    pub fn follower_bin(&self, id: u32) -> PathBuf {
        self.path.join(format!("follower-{id}.bin"))
    }
    /// `follower-<id>.log`, what a follower program of the user's printed (standard output and
    /// error, a Python traceback included); muv's own followers have none.
    pub fn follower_log(&self, id: u32) -> PathBuf {
        self.path.join(format!("follower-{id}.log"))
    }
    /// `follower-<id>.csv`, the CSV view of [`Self::follower_bin`].
    pub fn follower_csv(&self, id: u32) -> PathBuf {
        self.path.join(format!("follower-{id}.csv"))
    }
    /// The recordings a run of `scenario` leaves: `states.bin`, then `follower-<id>.bin` in
    /// scenario order (`events.bin` is the monitor's, not a vehicle's).
    pub fn vehicle_recordings(&self, scenario: &Scenario) -> Vec<PathBuf> {
        std::iter::once(self.states_bin())
            .chain(scenario.follower_ids().into_iter().map(|id| self.follower_bin(id)))
            .collect()
    }
    /// Cuts every recording a run of `scenario` left (the vehicles', events.bin, links.bin,
    /// medium.bin, thrusters.bin) to its header and whole records ([`record::repair`]): a killed writer
    /// leaves its mapped file at the size it had room for, a file cut short (its last record)
    /// loses that record, an empty one (a process that died creating it) reads as no records. A
    /// file written whole is left as it is.
    pub fn trim_recordings(&self, scenario: &Scenario) -> Result<(), RecordError> {
        use muv_fleet::engine::StateSample;
        fn repair<T: serde::Serialize + serde::de::DeserializeOwned>(path: PathBuf) -> Result<(), RecordError> {
            if path.exists() { record::repair::<T>(&path) } else { Ok(()) }
        }
        repair::<StateSample>(self.states_bin())?;
        for id in scenario.follower_ids() {
            repair::<muv_paper::control::FollowerSample>(self.follower_bin(id))?;
        }
        repair::<record::EventRow>(self.events_bin())?;
        repair::<muv_fleet::link::LinkSample>(self.links_bin())?;
        repair::<muv_fleet::link::medium::Transmission>(self.medium_bin())?;
        repair::<record::ThrustRow>(self.thrusters_bin())
    }

    /// Removes what processes of the run that died left of their writes ([`atomic::temporary`]
    /// files: a reservation, a view cut short), before a report is rebuilt from the recordings.
    pub fn remove_temporaries(&self) -> Result<(), RunDirError> {
        let entries = std::fs::read_dir(&self.path).map_err(RunDirError::io(&self.path))?;
        for entry in entries.flatten() {
            if entry.file_name().to_str().is_some_and(atomic::is_temporary) {
                let path = entry.path();
                std::fs::remove_file(&path).map_err(RunDirError::io(&path))?;
            }
        }
        Ok(())
    }
    /// `processes.json`.
    pub fn processes(&self) -> PathBuf {
        self.path.join(Self::PROCESSES)
    }
    /// `sim.json`.
    pub fn sim_journal(&self) -> PathBuf {
        self.path.join(Self::SIM_JOURNAL)
    }
    /// `physics.json`.
    pub fn physics_summary(&self) -> PathBuf {
        self.path.join(Self::PHYSICS_SUMMARY)
    }
    /// `monitor.json`.
    pub fn monitor_summary(&self) -> PathBuf {
        self.path.join(Self::MONITOR_SUMMARY)
    }
    /// `roles/physics.json`, the physics' configuration.
    pub fn physics_config(&self) -> PathBuf {
        self.path.join(Self::ROLES).join("physics.json")
    }
    /// `roles/monitor.json`, the monitor's configuration.
    pub fn monitor_config(&self) -> PathBuf {
        self.path.join(Self::ROLES).join("monitor.json")
    }
    /// The configuration of the follower process that runs the followers `ids` (restarted at
    /// sample `restart_at`): `roles/follower-<id>.json` for one, `roles/follower-<id>-restart-<k>.json`
    /// for one restarted at k, `roles/followers-<first>-<last>.json` for several (`--pack`).
    pub fn follower_config(&self, ids: &[u32], restart_at: Option<u64>) -> PathBuf {
        let restart = restart_at.map(|k| format!("-restart-{k}")).unwrap_or_default();
        let name = match ids {
            [id] => format!("follower-{id}{restart}.json"),
            [first, .., last] => format!("followers-{first}-{last}{restart}.json"),
            [] => format!("followers{restart}.json"),
        };
        self.path.join(Self::ROLES).join(name)
    }
    /// `figures/`.
    pub fn figures(&self) -> PathBuf {
        self.path.join(Self::FIGURES)
    }
    /// `figures/replay-f<id>.png`, the figure of `muv replay --follower <id>`.
    pub fn replay_figure(&self, id: u32) -> PathBuf {
        self.figures().join(format!("replay-f{id}.png"))
    }

    /// Creates the directory, locks it for the run ([`DirLock`], held as long as the returned
    /// value lives) and writes the resolved scenario and the vehicle file into it, so that
    /// `muv sim <dir>/scenario.toml` runs the same thing again.
    ///
    /// Before anything is written it checks what the user can get wrong: a directory a live
    /// run writes (refused, with `force` too: [`RunDirError::Live`] names it), that is a
    /// file, that cannot be created or written, or that holds files already (refused, unless
    /// `force` and it is a run directory: then it is emptied), as [`RunDirError::Unusable`];
    /// a run whose recordings and CSV `views` would not fit the file system's free space, as
    /// [`RunDirError::NoRoom`] ([`check_room`]; the recordings stream to disk as the run goes,
    /// so nothing of the run's length is held in memory).
    pub fn prepare(&self, scenario: &Scenario, force: bool, views: CsvViews) -> Result<DirLock, RunDirError> {
        let dir = self.path();
        let usage = |reason: String| RunDirError::Unusable { path: dir.to_path_buf(), reason };
        check_room(Some(dir), scenario, views, 0)?;
        let (lock, names) = DirLock::take(dir)?;
        if !names.is_empty() {
            let is_run = self.scenario().exists();
            if !force {
                return Err(usage(format!(
                    "holds {} files already: give a new directory{}",
                    names.len(),
                    if is_run { ", or --force to replace that run" } else { "" }
                )));
            }
            if !is_run {
                return Err(usage("--force replaces only a run directory (one with scenario.toml)".into()));
            }
            clear(dir, names)?;
        }
        let s = self.scenario();
        atomic::write(&s, scenario.resolved_toml(Self::VEHICLE).as_bytes())
            .map_err(|e| usage(format!("cannot be written: {e}")))?;
        atomic::write(&self.vehicle(), scenario.vehicle_toml().as_bytes())?;
        Ok(lock)
    }

    /// Reserves the blocks of the report of a run of `scenario` ([`atomic::reserve`]): taken
    /// when the run starts, so that a disk full at its end still takes its report.
    pub fn reserve_report(&self, scenario: &Scenario) -> Result<atomic::Reservation, RunDirError> {
        Ok(atomic::reserve(&self.report(), report_size(scenario))?)
    }

    /// The resolved scenario of the run (what every process of `muv run` and the figures read).
    pub fn load_scenario(&self) -> Result<Scenario, ScenarioError> {
        Scenario::load(&self.scenario(), &[])
    }

    /// Writes `report.json`.
    pub fn write_report(&self, report: &Report) -> Result<(), RunDirError> {
        let path = self.report();
        let json = serde_json::to_string_pretty(report).map_err(|e| RunDirError::Encode(e.to_string()))?;
        // Whole or not at all: a report cut by a full disk would block every later command.
        Ok(atomic::write(&path, (json + "\n").as_bytes())?)
    }

    /// A run that ended without its report (killed before it wrote one), and what ran it: `None`
    /// when report.json is there, or the directory is no run's.
    pub fn unfinished(&self) -> Option<Runner> {
        if self.report().exists() {
            None
        } else if self.sim_journal().is_file() {
            Some(Runner::Sim)
        } else if self.processes().is_file() {
            Some(Runner::Run)
        } else {
            None
        }
    }

    /// Reads `report.json`: [`RunDirError::NotARun`] when the directory or the file is missing
    /// ([`RunDirError::Unfinished`] when the directory is a run killed before its end),
    /// [`RunDirError::BadReport`] when it does not decode.
    pub fn read_report(&self) -> Result<Report, RunDirError> {
        // A cut or foreign file is the user's to fix, whether it breaks UTF-8 or only JSON.
        self.decode_report(&self.report_bytes()?)
    }

    /// The bytes of `report.json`, read as [`Self::read_report`] reads them (and failing as it
    /// does but for the decoding).
    pub fn report_bytes(&self) -> Result<Vec<u8>, RunDirError> {
        let not_a_run = |reason: &str| RunDirError::NotARun { path: self.path.clone(), reason: reason.into() };
        if !self.path.is_dir() {
            return Err(not_a_run("no such directory"));
        }
        let path = self.report();
        if !path.is_file() {
            return Err(match self.unfinished() {
                Some(runner) => RunDirError::Unfinished { path: self.path.clone(), runner },
                None => not_a_run("no report.json"),
            });
        }
        std::fs::read(&path).map_err(RunDirError::io(&path))
    }

    /// Decodes `bytes` as this directory's `report.json`: [`RunDirError::BadReport`], with the
    /// schema they name, when they are no report this muv reads.
    pub fn decode_report(&self, bytes: &[u8]) -> Result<Report, RunDirError> {
        serde_json::from_slice(bytes).map_err(|e| {
            let value: Option<serde_json::Value> = serde_json::from_slice(bytes).ok();
            let schema = value.as_ref().and_then(|v| v.get("schema")).and_then(|s| s.as_str()).map(str::to_owned);
            RunDirError::BadReport { path: self.report(), reason: e.to_string(), schema }
        })
    }
}

impl RunDir {
    /// Reads the whole record of a finished run: `report.json` (which names the followers),
    /// `states.bin`, every `follower-<id>.bin`, `thrusters.bin` (when the run has one) and
    /// `events.bin` (derived from the followers' event flags when absent). A missing or cut recording is [`RunDirError::NotARun`] or
    /// [`RunDirError::Format`], naming the file: the user's to fix. A follower whose recording
    /// the report says is missing ([`Report::missing_recordings`]) is left out of the record.
    pub fn read_record(&self) -> Result<(Report, RunRecord), RunDirError> {
        let report = self.read_report()?;
        let read = |path: PathBuf| {
            if !path.is_file() {
                let reason = format!("no {}", path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
                return Err(RunDirError::NotARun { path: self.path.clone(), reason });
            }
            Ok(path)
        };
        let decode = |e: RecordError, path: &Path| match e {
            RecordError::Format { reason, .. } => RunDirError::Format { path: path.to_path_buf(), reason },
            e => RunDirError::Record(e),
        };
        let states_path = read(self.states_bin())?;
        let states = record::read_bin(&states_path).map_err(|e| decode(e, &states_path))?;
        let mut followers = Vec::with_capacity(report.followers.len());
        for f in &report.followers {
            if f.recording_missing.is_some() && !self.follower_bin(f.id).is_file() {
                continue;
            }
            let path = read(self.follower_bin(f.id))?;
            followers.push((f.id, record::read_bin(&path).map_err(|e| decode(e, &path))?));
        }
        let mut rec = RunRecord { states, followers, events: Vec::new(), thrusters: Vec::new(), links: Vec::new() };
        let links_path = self.links_bin();
        if links_path.is_file() {
            rec.links = record::read_bin(&links_path).map_err(|e| decode(e, &links_path))?;
        }
        let thrusters_path = self.thrusters_bin();
        if thrusters_path.is_file() {
            rec.thrusters = record::read_bin(&thrusters_path).map_err(|e| decode(e, &thrusters_path))?;
        }
        let events_path = self.events_bin();
        if events_path.is_file() {
            rec.events = record::read_bin(&events_path).map_err(|e| decode(e, &events_path))?;
        } else {
            rec.derive_events();
        }
        Ok((report, rec))
    }
}

impl AsRef<Path> for RunDir {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

/// The wall time from the last change of `first` to the last change of `last`, s (0 when either
/// is missing, or `last` is older): how long a run whose process died with its clock lasted.
pub fn seconds_between(first: &Path, last: &Path) -> f64 {
    let modified = |p: &Path| std::fs::metadata(p).and_then(|m| m.modified()).ok();
    match (modified(first), modified(last)) {
        (Some(a), Some(b)) => b.duration_since(a).map_or(0.0, |d| d.as_secs_f64()),
        _ => 0.0,
    }
}

/// Removes `names`, the entries of `dir` (a directory being replaced under its [`DirLock`]).
pub fn clear(dir: &Path, names: Vec<PathBuf>) -> Result<(), RunDirError> {
    for path in names {
        let removed = if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
        removed.map_err(|e| RunDirError::Unusable {
            path: dir.to_path_buf(),
            reason: format!("cannot clear {}: {e}", path.display()),
        })?;
    }
    Ok(())
}

/// A run's (or a sweep's) hold on its directory: an exclusive `flock` on the directory itself,
/// taken before anything is written and held while the value lives; the kernel releases it
/// when its holders end, however they end. A directory whose lock is held is a live run's, and
/// is never replaced ([`RunDirError::Live`]).
#[derive(Debug)]
#[must_use = "the directory is locked only while the lock lives"]
pub struct DirLock {
    file: std::fs::File,
}

impl DirLock {
    /// Locks `dir`, created if it does not exist, and lists what it holds: refused as
    /// [`RunDirError::Live`] when a live run holds it, [`RunDirError::Unusable`] when it is a
    /// file or cannot be created or read.
    pub fn take(dir: &Path) -> Result<(DirLock, Vec<PathBuf>), RunDirError> {
        let usage = |reason: String| RunDirError::Unusable { path: dir.to_path_buf(), reason };
        if dir.exists() && !dir.is_dir() {
            return Err(usage("exists and is not a directory".into()));
        }
        if !dir.exists() {
            std::fs::create_dir_all(dir).map_err(|e| usage(format!("cannot be created: {e}")))?;
        }
        let file = std::fs::File::open(dir).map_err(|e| usage(e.to_string()))?;
        match try_lock(&file) {
            Ok(true) => {}
            Ok(false) => return Err(RunDirError::Live { path: dir.to_path_buf(), holder: holder(dir) }),
            Err(e) => return Err(usage(format!("cannot be locked: {e}"))),
        }
        let names = std::fs::read_dir(dir).map_err(|e| usage(e.to_string()))?.flatten().map(|e| e.path()).collect();
        Ok((DirLock { file }, names))
    }

    /// Lets the processes started from now on hold the lock too (its descriptor is inherited
    /// across exec): the directory stays locked until the last of them ends, so that a run whose
    /// launcher was killed is not replaced while its processes still write.
    pub fn share_with_children(&self) -> std::io::Result<()> {
        use std::os::fd::AsRawFd;
        let fd = self.file.as_raw_fd();
        // SAFETY: fcntl(2) on a descriptor this value owns; only its FD_CLOEXEC flag changes.
        let ok = unsafe {
            let flags = libc::fcntl(fd, libc::F_GETFD);
            flags >= 0 && libc::fcntl(fd, libc::F_SETFD, flags & !libc::FD_CLOEXEC) == 0
        };
        if ok { Ok(()) } else { Err(std::io::Error::last_os_error()) }
    }
}

/// Who holds the lock of `dir`, for [`RunDirError::Live`]: the command and pid the kernel
/// names in /proc/locks (else the pid `sim.json` or `processes.json` gives).
fn holder(dir: &Path) -> String {
    let run = RunDir::new(dir);
    let read_pid = |path: PathBuf, key: &str| -> Option<u32> {
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).ok()?).ok()?;
        v.get(key)?.as_u64().and_then(|p| u32::try_from(p).ok())
    };
    let pid = lock_holder(dir)
        .or_else(|| read_pid(run.sim_journal(), "pid"))
        .or_else(|| read_pid(run.processes(), "launcher"));
    let Some(pid) = pid else { return "another process".into() };
    // `muv run`, `muv sim`, `muv sweep`: the executable's name and its command.
    let command = std::fs::read(format!("/proc/{pid}/cmdline")).ok().map(|c| {
        let args: Vec<String> = c.split(|b| *b == 0).take(2).map(|a| String::from_utf8_lossy(a).into_owned()).collect();
        let exe =
            args.first().map(|a| Path::new(a).file_name().map_or(a.clone(), |n| n.to_string_lossy().into_owned()));
        [exe.unwrap_or_default(), args.get(1).cloned().unwrap_or_default()].join(" ").trim().to_string()
    });
    match command.filter(|c| !c.is_empty()) {
        Some(c) => format!("{c} (pid {pid})"),
        None => format!("process {pid}"),
    }
}

/// The pid holding a `flock` on `dir`, from /proc/locks (`N: FLOCK ADVISORY WRITE PID
/// MAJ:MIN:INODE 0 EOF`, the device in hex).
fn lock_holder(dir: &Path) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    let meta = std::fs::metadata(dir).ok()?;
    let text = std::fs::read_to_string("/proc/locks").ok()?;
    text.lines().find_map(|line| {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.get(1) != Some(&"FLOCK") {
            return None;
        }
        let pid = f.get(4)?.parse().ok()?;
        let mut id = f.get(5)?.split(':');
        let (major, minor) = (u32::from_str_radix(id.next()?, 16).ok()?, u32::from_str_radix(id.next()?, 16).ok()?);
        let inode: u64 = id.next()?.parse().ok()?;
        let same = inode == meta.ino() && major == libc::major(meta.dev()) && minor == libc::minor(meta.dev());
        same.then_some(pid)
    })
}

/// Tries an exclusive lock on `file` without waiting (`flock(2)` on Linux): `Ok(true)` when
/// taken, `Ok(false)` when another open file holds it. The kernel releases it when the holder's
/// process ends, however it ends: a run's proof of life.
pub fn try_lock(file: &std::fs::File) -> std::io::Result<bool> {
    match file.try_lock() {
        Ok(()) => Ok(true),
        Err(std::fs::TryLockError::WouldBlock) => Ok(false),
        Err(std::fs::TryLockError::Error(e)) => Err(e),
    }
}

/// ω of Lemma 2 for the bounds in the report (any value in (0, 1) gives a residual set).
pub const REPORT_OMEGA: f64 = 0.5;

/// The note a command that reads the run in `dir` gives when followers of it have no recording
/// (report.json's `recording_missing`), `then` saying what that means for the command; `None`
/// when every recording is there.
pub fn missing_note(dir: &RunDir, then: &str) -> Option<String> {
    let missing = dir.read_report().map(|r| r.missing_recordings()).unwrap_or_default();
    (!missing.is_empty()).then(|| {
        format!(
            "muv: note: {}: followers {missing:?} have no recording (report.json's recording_missing says why); {then}",
            dir.path().display()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_that_does_not_fit_is_the_users_to_fix() {
        let e = crate::room::NoRoom { scenario: "helix.toml".into(), samples: 1, vehicles: 2, what: "need".into() };
        assert!(RunDirError::from(e).is_usage());
    }

    /// A report.json that does not decode keeps the schema it names, for `muv report` to say
    /// that it is another muv's; a cut one names none.
    #[test]
    fn a_report_that_does_not_decode_keeps_the_schema_it_names() {
        let tmp = tempfile::tempdir().unwrap();
        let run = RunDir::new(tmp.path());
        let schema = |text: &str| {
            std::fs::write(run.report(), text).unwrap();
            let e = run.read_report().unwrap_err();
            assert!(e.is_usage() && e.to_string().contains("report.json"), "{e}");
            match e {
                RunDirError::BadReport { schema, .. } => schema,
                other => panic!("{other:?}"),
            }
        };
        assert_eq!(schema(r#"{"schema": "muv-report/1"}"#), Some("muv-report/1".into()));
        assert_eq!(schema(r#"{"schema": "muv-report/1""#), None);
    }
}
