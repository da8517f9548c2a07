//! The run directory of docs/runtime.md §5, shared by `muv sim` and `muv run`: [`RunDir`] names
//! every file in it and is the one reader and writer of it.
//!
//! | file | written by | what |
//! | --- | --- | --- |
//! | `scenario.toml` | [`RunDir::prepare`] | the resolved scenario (`muv sim <dir>/scenario.toml` runs it again) |
//! | `vehicle.toml` | [`RunDir::prepare`] | the vehicle file the resolved scenario names |
//! | `states.bin`, `follower-<id>.bin`, `events.bin` | `muv sim`; the processes of `muv run` | the recordings ([`record`]) |
//! | `links.bin` | `muv sim`; the physics of `muv run` | what every edge did at every sample (runs whose links are not ideal) |
//! | `thrusters.bin` (runs with thruster faults) | `muv sim`; the physics of `muv run` | the applied thrust per thruster |
//! | `states.csv`, `follower-<id>.csv`, `events.csv`, `thrusters.csv` | [`digest::finish`](crate::digest::finish) | the CSV views of the recordings |
//! | `report.json` | [`digest::finish`](crate::digest::finish) | the report ([`report`](crate::report)) |
//! | `processes.json`, `physics.json`, `monitor.json` | `muv run` | the launcher's and the processes' summaries |
//! | `figures/` | [`crate::plot`] | the figures, PNG and SVG |

use std::path::{Path, PathBuf};

use crate::atomic;
use crate::record::{
    self, CSV_AGE_COLUMN, CSV_EVENT_ROW, CSV_FOLLOWER_ROW, CSV_STATE_ROW, CSV_THRUSTER_ROW, RecordError, RunRecord,
};
use crate::report::Report;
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
    #[error("{}: {samples} samples of {vehicles} vehicles {what}; shorten scenario.duration or raise scenario.dt", .scenario.display())]
    NoRoom {
        /// The scenario file.
        scenario: PathBuf,
        /// Samples the run would take.
        samples: u64,
        /// Vehicles, leader included.
        vehicles: usize,
        /// What does not fit, and where.
        what: String,
    },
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
                | RunDirError::NoRoom { .. }
                | RunDirError::NotARun { .. }
                | RunDirError::Unfinished { .. }
                | RunDirError::Format { .. }
                | RunDirError::Scenario(_)
        )
    }

    fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError + '_ {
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
#[derive(Debug, Clone, PartialEq, Eq)]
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
    /// thrusters.bin) to its header and whole records ([`record::repair`]): a killed writer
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
    /// [`RunDirError::Format`] when it does not decode.
    pub fn read_report(&self) -> Result<Report, RunDirError> {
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
        let bytes = std::fs::read(&path).map_err(RunDirError::io(&path))?;
        // A cut or foreign file is the user's to fix, whether it breaks UTF-8 or only JSON.
        let report: Report = serde_json::from_slice(&bytes)
            .map_err(|e| RunDirError::Format { path: path.clone(), reason: e.to_string() })?;
        Ok(report)
    }
}

impl RunDir {
    /// Reads the whole record of a finished run: `report.json` (which names the followers),
    /// `states.bin`, every `follower-<id>.bin`, `thrusters.bin` (when the run has one) and
    /// `events.bin` (derived from the followers' event flags when absent). A missing or cut recording is [`RunDirError::NotARun`] or
    /// [`RunDirError::Format`], naming the file: the user's to fix.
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

/// An upper estimate of the bytes of a run's CSV views (states.csv and the follower CSVs): what
/// `--csv auto` weighs.
pub fn csv_size(scenario: &Scenario) -> u64 {
    let n = scenario.file.followers.len() as u64;
    scenario.steps().saturating_mul((n + 1) * CSV_STATE_ROW + n * CSV_FOLLOWER_ROW)
}

/// An estimate of the bytes of report.json for `scenario`, high (the helix's 4 followers: 16 KB
/// of 28 KiB), and what a run reserves for it when it starts ([`RunDir::reserve_report`]).
pub fn report_size(scenario: &Scenario) -> u64 {
    let n = scenario.file.followers.len() as u64;
    let faults = scenario.file.thruster_faults.len() as u64;
    REPORT_BYTES + n * REPORT_FOLLOWER_BYTES + edges(scenario) * REPORT_EDGE_BYTES + faults * REPORT_FAULT_BYTES
}

/// An estimate of the bytes of physics.json (the physics' summary of a `muv run`), high, and
/// what the physics reserves for it when it starts.
pub fn physics_summary_size(scenario: &Scenario) -> u64 {
    let faults = scenario.file.thruster_faults.len() as u64;
    REPORT_BYTES + edges(scenario) * REPORT_EDGE_BYTES + faults * REPORT_FAULT_BYTES
}

/// report.json without its followers, edges and faults (the helix: 3 KB), bytes, high.
const REPORT_BYTES: u64 = 8 << 10;
/// report.json per follower (the helix: 2.5 KB), per directed edge (its `edges` and `links`
/// entries: under 500 B) and per fault (under 300 B), bytes, high.
const REPORT_FOLLOWER_BYTES: u64 = 4 << 10;
const REPORT_EDGE_BYTES: u64 = 1 << 10;
const REPORT_FAULT_BYTES: u64 = 1 << 9;
/// The run's small files: scenario.toml, vehicle.toml, sim.json or processes.json and
/// monitor.json (under 4 KB each for the helix), bytes, high.
const RUN_FILES_BYTES: u64 = 64 << 10;

fn edges(scenario: &Scenario) -> u64 {
    scenario.file.followers.iter().map(|f| f.neighbours.len() as u64).sum()
}

/// The bytes a run writes to its directory, file by file: what the free-space check counts
/// ([`disk_size`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DiskSize {
    /// (file, bytes at most), in the order a run writes them; `follower-<id>.bin` and
    /// `follower-<id>.csv` stand for every follower's.
    pub files: Vec<(&'static str, u64)>,
}

impl DiskSize {
    /// The bytes of one file (0 for one the run does not write).
    pub fn of(&self, file: &str) -> u64 {
        self.files.iter().filter(|(f, _)| *f == file).map(|(_, b)| b).sum()
    }
    /// All of them (checked: `None` past a u64).
    pub fn total(&self) -> Option<u64> {
        self.files.iter().try_fold(0u64, |t, (_, b)| t.checked_add(*b))
    }
}

/// What a run of `scenario` writes with the CSV `views` (`auto` resolved as the run resolves it):
/// the recordings at most (every record at its largest encoding, [`record::STATE_RECORD_MAX`]
/// and the others, which the writers reserve per sample; an event for every follower at every
/// sample; the [`record::POPULATE_BYTES`] each writer allocates ahead), the views and the JSON
/// files estimated high. `None` when the bytes do not even fit in a u64.
pub fn disk_size(scenario: &Scenario, views: CsvViews) -> Option<DiskSize> {
    let steps = scenario.steps();
    let n = scenario.file.followers.len() as u64;
    let ideal = scenario.network().is_ideal();
    let thrusters = !scenario.file.thruster_faults.is_empty();
    let edges = edges(scenario);
    // One recording: `records` records of at most `len` bytes, its header, the room ahead.
    let bin = |records: u64, len: usize| -> Option<u64> {
        steps
            .checked_mul(records)?
            .checked_mul(len as u64)?
            .checked_add((record::HEADER + record::POPULATE_BYTES) as u64)
    };
    let rows = |rows: u64, len: u64| steps.checked_mul(rows)?.checked_mul(len);
    let mut files = vec![
        ("states.bin", bin(n + 1, record::STATE_RECORD_MAX)?),
        ("follower-<id>.bin", bin(1, record::FOLLOWER_RECORD_MAX)?.checked_mul(n)?),
        ("events.bin", bin(n, record::EVENT_RECORD_MAX)?),
    ];
    if thrusters {
        files.push(("thrusters.bin", bin(n, record::THRUST_RECORD_MAX)?));
    }
    if !ideal {
        files.push(("links.bin", bin(edges, record::LINK_RECORD_MAX)?));
    }
    let views = views.resolve(scenario).0;
    if views != CsvViews::None {
        files.push(("states.csv", rows(n + 1, CSV_STATE_ROW)?));
        files.push(("events.csv", rows(n, CSV_EVENT_ROW)?));
        if thrusters {
            files.push(("thrusters.csv", rows(n, CSV_THRUSTER_ROW)?));
        }
    }
    if matches!(views, CsvViews::All | CsvViews::Auto) {
        // A follower's rows, and an age column per neighbour where the links are not ideal.
        let ages = if ideal { 0 } else { rows(edges, CSV_AGE_COLUMN)? };
        files.push(("follower-<id>.csv", rows(n, CSV_FOLLOWER_ROW)?.checked_add(ages)?));
    }
    files.push(("report.json", report_size(scenario)));
    files.push(("physics.json", physics_summary_size(scenario)));
    files.push(("scenario.toml, vehicle.toml, sim.json, processes.json, monitor.json", RUN_FILES_BYTES));
    Some(DiskSize { files })
}

/// What a run of `scenario` will write to disk ([`disk_size`]: its recordings, the CSV `views`
/// it writes, its JSON files) and what its record takes in memory where one is held (`muv
/// sweep` derives its reports from records in memory), bytes (checked arithmetic: `None` when
/// it does not even fit in a u64).
pub fn run_size(scenario: &Scenario, views: CsvViews) -> Option<(u64, u64)> {
    let samples = scenario.steps();
    let n = scenario.file.followers.len() as u64;
    let state = std::mem::size_of::<muv_fleet::engine::StateSample>() as u64;
    let follower = std::mem::size_of::<muv_paper::control::FollowerSample>() as u64;
    let per_sample_memory = (n + 1).checked_mul(state)?.checked_add(n.checked_mul(follower)?)?;
    // Links that are not ideal: one `LinkSample` per edge per sample.
    let link_memory = if scenario.network().is_ideal() {
        0
    } else {
        edges(scenario).checked_mul(std::mem::size_of::<muv_fleet::link::LinkSample>() as u64)?
    };
    let per_sample_memory = per_sample_memory.checked_add(link_memory)?;
    let disk = disk_size(scenario, views)?.total()?;
    Some((disk, samples.checked_mul(per_sample_memory)?))
}

/// Refuses a run whose recordings and CSV `views` would not fit the free space of the file
/// system `dir` is on (if it writes a run directory), or whose record, held in memory to derive
/// the reports `records_held` times at once (`muv sweep`'s threads; 0 for `muv sim` and
/// `muv run`, whose recordings stream to disk), would not fit the available memory.
pub fn check_room(
    dir: Option<&Path>,
    scenario: &Scenario,
    views: CsvViews,
    records_held: u64,
) -> Result<(), RunDirError> {
    let free = dir.and_then(|d| free_space(d).map(|free| (existing_ancestor(d), free)));
    let available = if records_held > 0 { available_memory() } else { None };
    room(scenario, views, records_held, free, available)
}

/// The verdict of [`check_room`] given the free bytes of the output's file system (with the
/// directory they are of) and the available memory, bytes: apart, so that a test can give them.
fn room(
    scenario: &Scenario,
    views: CsvViews,
    records_held: u64,
    free: Option<(&Path, u64)>,
    available: Option<u64>,
) -> Result<(), RunDirError> {
    let too_big = |what: String| RunDirError::NoRoom {
        scenario: scenario.path.clone(),
        samples: scenario.steps(),
        vehicles: scenario.file.followers.len() + 1,
        what,
    };
    let Some((disk, memory)) = run_size(scenario, views) else {
        return Err(too_big("are more bytes than a 64-bit count holds".into()));
    };
    if let Some((dir, free)) = free
        && disk > free
    {
        return Err(too_big(format!(
            "need about {} of disk for the recordings and the CSV views, and {} has {} free",
            bytes(disk),
            dir.display(),
            bytes(free)
        )));
    }
    let memory = memory.saturating_mul(records_held);
    if let Some(available) = available
        && memory > available
    {
        return Err(too_big(format!("need about {} of memory, and {} is available", bytes(memory), bytes(available))));
    }
    Ok(())
}

/// Bytes as a user reads them: MiB, and the exact count.
fn bytes(n: u64) -> String {
    format!("{} ({n} bytes)", mib(n))
}

fn mib(bytes: u64) -> String {
    format!("{:.0} MiB", bytes as f64 / (1u64 << 20) as f64)
}

/// The nearest ancestor of `dir` that exists (the file system the run directory will be on).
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

fn existing_ancestor(dir: &Path) -> &Path {
    let absolute = dir.ancestors().find(|p| p.exists());
    absolute.filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Free bytes for an unprivileged user on the file system of `dir`, if the system says.
fn free_space(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(existing_ancestor(dir).as_os_str().as_bytes()).ok()?;
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: statvfs writes a `struct statvfs` into `st` and reads the NUL-terminated `path`;
    // `st` is read only when it returned 0.
    let st = unsafe {
        if libc::statvfs(path.as_ptr(), st.as_mut_ptr()) != 0 {
            return None;
        }
        st.assume_init()
    };
    // A pseudo file system (/proc, /sys) has no blocks and says nothing about room.
    if st.f_blocks == 0 {
        return None;
    }
    st.f_bavail.checked_mul(st.f_frsize)
}

/// `MemAvailable` of /proc/meminfo, bytes.
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// ω of Lemma 2 for the bounds in the report (any value in (0, 1) gives a residual set).
pub const REPORT_OMEGA: f64 = 0.5;

/// The short table printed after a run.
pub fn summary_table(report: &Report) -> String {
    let mut s = format!(
        "{} / {} / {}: {} samples in {:.3} s wall ({:.0}x real time)\n",
        report.scenario, report.controller, report.mode, report.steps, report.wall_s, report.realtime_factor
    );
    if let Some(d) = &report.diverged {
        s += &format!("diverged: {d}; the numbers below cover the samples before\n");
    }
    s += "follower  events  savings%  max interval s  RMS err >20s  settling s  final err\n";
    let opt = |x: Option<f64>, prec: usize| x.map_or("-".to_string(), |v| format!("{v:.prec$}"));
    for f in &report.followers {
        s += &format!(
            "{:>8}  {:>6}  {:>8.2}  {:>14}  {:>12}  {:>10}  {:>9}\n",
            f.id,
            f.events,
            f.savings_pct,
            opt(f.inter_event_s.max, 2),
            opt(f.rms_formation_error_after_20s, 4),
            opt(f.settling_time_s, 2),
            opt(f.final_formation_error, 5),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn helix(duration_s: f64) -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../topology/helix.toml");
        let duration = format!("scenario.duration={duration_s}").parse().expect("override");
        Scenario::load(&path, &[duration]).expect("helix")
    }

    #[test]
    fn a_file_system_too_small_for_the_recordings_is_refused_naming_it_and_the_bytes() {
        let s = helix(150.0);
        let (need, _) = run_size(&s, CsvViews::Auto).expect("size");
        let dir = Path::new("/mnt/small");
        let e = room(&s, CsvViews::Auto, 0, Some((dir, 2 << 20)), None).expect_err("refused");
        let text = e.to_string();
        assert!(e.is_usage(), "exit 2: {text}");
        assert!(text.contains("/mnt/small has 2 MiB (2097152 bytes) free"), "{text}");
        assert!(text.contains(&format!("({need} bytes) of disk")), "{text}");
        // Just enough room is enough.
        assert!(room(&s, CsvViews::Auto, 0, Some((dir, need)), None).is_ok());
        // Without the views, the recordings alone.
        let (records, _) = run_size(&s, CsvViews::None).expect("size");
        assert!(records < need / 2, "{records} of {need}");
        assert!(room(&s, CsvViews::None, 0, Some((dir, records)), None).is_ok());
    }

    /// Every file a run writes is in the estimate, at the record sizes the writers reserve:
    /// thrusters.bin and its view with thruster faults, links.bin and the age columns with links
    /// that are not ideal, the followers' logs, events.bin, the views `--csv` writes, report.json.
    #[test]
    fn the_estimate_counts_every_file_a_run_writes() {
        let plain = helix(30.0);
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../topology/helix.toml");
        let sets = ["scenario.duration=30", "links.loss=\"gilbert_elliott\"", "links.latency_s=0.05"];
        let overrides: Vec<muv_fleet::scenario::Override> = sets.iter().map(|s| s.parse().expect("override")).collect();
        let mut faulty = Scenario::load(&path, &overrides).expect("helix");
        faulty.file.thruster_faults.push("2:3@10=off".parse().expect("thruster fault"));
        let (steps, n, edges) = (plain.steps(), 4u64, edges(&plain));
        let bin =
            |records: u64, len: usize| steps * records * len as u64 + (record::HEADER + record::POPULATE_BYTES) as u64;

        let p = disk_size(&plain, CsvViews::All).expect("size");
        assert_eq!(p.of("states.bin"), bin(n + 1, record::STATE_RECORD_MAX));
        assert_eq!(p.of("follower-<id>.bin"), n * bin(1, record::FOLLOWER_RECORD_MAX));
        assert_eq!(p.of("events.bin"), bin(n, record::EVENT_RECORD_MAX));
        assert_eq!((p.of("thrusters.bin"), p.of("links.bin"), p.of("thrusters.csv")), (0, 0, 0));
        assert_eq!(p.of("report.json"), report_size(&plain));
        assert!(p.of("states.csv") > 0 && p.of("events.csv") > 0 && p.of("follower-<id>.csv") > 0);

        let f = disk_size(&faulty, CsvViews::All).expect("size");
        assert_eq!(f.of("thrusters.bin"), bin(n, record::THRUST_RECORD_MAX));
        assert_eq!(f.of("links.bin"), bin(edges, record::LINK_RECORD_MAX));
        assert_eq!(f.of("thrusters.csv"), steps * n * CSV_THRUSTER_ROW);
        assert_eq!(f.of("follower-<id>.csv"), p.of("follower-<id>.csv") + steps * edges * CSV_AGE_COLUMN);
        assert!(f.of("report.json") > p.of("report.json"));
        assert_eq!(run_size(&faulty, CsvViews::All).expect("size").0, f.total().expect("total"));

        // The views `--csv` writes, and only those.
        let none = disk_size(&faulty, CsvViews::None).expect("size");
        assert!(none.files.iter().all(|(file, _)| !file.ends_with(".csv")), "{none:?}");
        let vehicles = disk_size(&faulty, CsvViews::Vehicles).expect("size");
        assert_eq!(vehicles.of("follower-<id>.csv"), 0);
        assert_eq!(vehicles.of("thrusters.csv"), f.of("thrusters.csv"));
    }

    #[test]
    fn memory_counts_only_where_a_record_is_held() {
        let s = helix(150.0);
        let (_, memory) = run_size(&s, CsvViews::None).expect("size");
        // muv sim and muv run hold no record: whatever memory there is, it is not asked.
        assert!(room(&s, CsvViews::None, 0, None, Some(1)).is_ok());
        // muv sweep holds one per thread.
        assert!(room(&s, CsvViews::None, 2, None, Some(2 * memory)).is_ok());
        let e = room(&s, CsvViews::None, 2, None, Some(2 * memory - 1)).expect_err("refused");
        assert!(e.to_string().contains("of memory"), "{e}");
    }
}

/// Which CSV views a run writes (`--csv`): they are derived from the recordings, which are the
/// record, and `muv export RUN_DIR --csv` writes them later.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CsvViews {
    /// `all` when the views would take at most [`AUTO_CSV_BYTES`], else `none` (said on stderr).
    #[default]
    Auto,
    /// Every view: `states.csv`, `events.csv`, `follower-<i>.csv`, `thrusters.csv`.
    All,
    /// The views of the vehicles and of the communication: states.csv, events.csv and
    /// thrusters.csv, no per-follower file.
    Vehicles,
    /// None: the recordings, report.json and the figures only.
    None,
}

/// Above this estimate of their bytes, `--csv auto` writes no CSV view: 1 GiB, which the 4-,
/// 16- and 32-follower runs of 150 s stay under and a 64-follower one passes.
pub const AUTO_CSV_BYTES: u64 = 1 << 30;

impl CsvViews {
    /// Every choice, in the order `--help` lists them.
    pub const ALL: [CsvViews; 4] = [CsvViews::Auto, CsvViews::All, CsvViews::Vehicles, CsvViews::None];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            CsvViews::Auto => "auto",
            CsvViews::All => "all",
            CsvViews::Vehicles => "vehicles",
            CsvViews::None => "none",
        }
    }

    /// The views a run of `scenario` writes, and, when `auto` skips them, why (for stderr).
    pub fn resolve(self, scenario: &Scenario) -> (CsvViews, Option<String>) {
        if self != CsvViews::Auto {
            return (self, None);
        }
        let bytes = csv_size(scenario);
        if bytes <= AUTO_CSV_BYTES {
            (CsvViews::All, None)
        } else {
            let why = format!(
                "the CSV views of this run would take about {} MiB: not written (the recordings hold everything; \
                 `muv export RUN_DIR --csv` writes them, `--csv all` writes them during the run)",
                bytes >> 20
            );
            (CsvViews::None, Some(why))
        }
    }

    pub(crate) fn vehicles(self) -> bool {
        matches!(self, CsvViews::All | CsvViews::Vehicles | CsvViews::Auto)
    }
    pub(crate) fn followers(self) -> bool {
        matches!(self, CsvViews::All | CsvViews::Auto)
    }
}
