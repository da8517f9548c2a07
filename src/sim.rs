//! `muv sim`: the whole fleet in one process, the reference of every other mode.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::error::{Error, RebuildError, Unrebuildable};
use crate::fleet::engine::Engine;
use crate::fleet::fault::{DeathPolicy, FaultAt, FaultPlan};
use crate::fleet::scenario::{Override, Scenario};
use crate::output::atomic::AtomicFile;
use crate::output::digest::{self, CsvViews, Halt, RunWriter};
use crate::output::report::{self, Fault, FaultKind, FollowerCount, NoSpace, Report, RunFacts, RunInfo, RunMode};
use crate::output::run_dir::{self, RunDir, RunDirError};
use crate::paper::control::ControllerKind;

/// A validated `muv sim` request.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The scenario file.
    pub scenario: PathBuf,
    /// `--set` overrides.
    pub overrides: Vec<Override>,
    /// The law.
    pub controller: ControllerKind,
    /// The run directory (default `runs/<scenario>-<controller>-<time>`).
    pub out: Option<PathBuf>,
    /// No progress bar, no table.
    pub quiet: bool,
    /// Replace what a run directory given as `out` holds.
    pub force: bool,
    /// Kills and restarts of followers' controllers (no start-up delay in one process).
    pub faults: FaultPlan,
    /// The CSV views to write (`--csv`).
    pub csv: CsvViews,
}

impl SimConfig {
    /// A run of `scenario` with the paper's law (`afxdo-et`), no overrides, no faults, into the
    /// default run directory with the default views, progress shown: set what differs,
    /// `SimConfig { quiet: true, ..SimConfig::new(path) }`.
    pub fn new(scenario: impl Into<PathBuf>) -> Self {
        SimConfig {
            scenario: scenario.into(),
            overrides: Vec::new(),
            controller: ControllerKind::AfxdoEt,
            out: None,
            quiet: false,
            force: false,
            faults: FaultPlan::default(),
            csv: CsvViews::Auto,
        }
    }
}

/// What a finished run leaves: its directory and its report.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The run directory.
    pub dir: RunDir,
    /// `report.json`, parsed.
    pub report: Report,
}

impl RunOutcome {
    /// What the command ends with once the run directory is complete (figures included): a
    /// diverged run is [`Error::Diverged`] (exit code 3), naming where and when.
    pub fn verdict(&self) -> Result<(), Error> {
        self.report.diverged.clone().map_or(Ok(()), |d| Err(Error::Diverged(d)))
    }
}

/// The run-level facts of a single-process run whose followers recorded `counts` and that
/// completed `steps_run` samples (a follower's own count is less once it has been killed) with
/// the faults of `faults`.
pub fn run_info(
    scenario: &Scenario,
    kind: ControllerKind,
    counts: &[FollowerCount],
    steps_run: u64,
    faults: &FaultPlan,
    wall_s: f64,
) -> RunInfo {
    RunInfo::assemble(RunFacts {
        wall_s,
        faults: report::fault_log(faults, scenario.dt(), steps_run),
        ..RunFacts::new(scenario, kind, RunMode::Sim, steps_run, counts)
    })
}

/// Refuses a scenario with a follower that is a program of the user's: `what` (a command
/// without a process per follower) never executes it.
pub fn refuse_external(scenario: &Scenario, what: &'static str) -> Result<(), Error> {
    if let Some((follower, command)) = scenario.external_followers().first() {
        let command = crate::fleet::scenario::shown(command);
        return Err(Error::ExternalFollower { follower: *follower, command, what });
    }
    match scenario.agent_programs().first() {
        Some((follower, name)) => {
            Err(Error::ExternalFollower { follower: *follower, command: format!("an agent's program {name}"), what })
        }
        None => Ok(()),
    }
}

/// Runs a scenario in one process and writes its run directory. `stop` (raised by Ctrl-C,
/// SIGTERM or SIGHUP in `muv sim`) ends the run after the sample it is raised in: its report
/// then covers the samples run and says `"interrupted": true`.
pub fn run(cfg: &SimConfig, stop: &AtomicBool) -> Result<RunOutcome, Error> {
    let mut scenario = Scenario::load(&cfg.scenario, &cfg.overrides)?;
    refuse_external(&scenario, "muv sim")?;
    cfg.faults.validate(&scenario)?;
    cfg.faults.into_scenario(&mut scenario);
    let out = RunDir::for_run(cfg.out.as_deref(), &scenario, cfg.controller);
    // Held to the end: no other run replaces the directory while this one writes it.
    let _dir_lock = out.prepare(&scenario, cfg.force, cfg.csv)?;
    let (views, skipped) = cfg.csv.resolve(&scenario);
    let journal = Journal::begin(&out, cfg, views)?;
    // The report's room, taken now: a disk that fills during the run still takes the report.
    let _report_room = out.reserve_report(&scenario)?;
    let steps = scenario.steps();
    let mut engine = Engine::new(&scenario, cfg.controller).with_faults(cfg.faults.clone());
    // The recordings are written as the run goes: memory does not grow with its length, and a
    // run killed at any sample leaves what it recorded.
    let mut rec = RunWriter::create(&out, &scenario)?;
    let bar = crate::progress::bar(steps, cfg.quiet);
    let start = Instant::now();
    let (steps_run, result) = engine.run_while(&mut rec, |k| {
        if k % 256 == 0 {
            bar.set_position(k);
        }
        !stop.load(Ordering::Relaxed)
    });
    let interrupted = result.is_ok() && steps_run < steps;
    let wall_s = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    // A divergence is the run's result, and so is a disk that filled: stated in the report, the
    // exit code is the caller's. Any other failure of a recording is muv's (the journal stays,
    // `muv report DIR` rebuilds what was recorded).
    let (diverged, no_space) = match result {
        Ok(()) => (None, None),
        Err(Halt::Diverged(d)) => (Some(d.into()), None),
        Err(Halt::Record(e)) => match e.no_space_path() {
            Some(path) => (None, Some(NoSpace::at(Path::new(path), steps_run, scenario.dt()))),
            None => return Err(e.into()),
        },
    };
    let counts = rec.counts.clone();
    rec.finish()?;
    let mut info = run_info(&scenario, cfg.controller, &counts, steps_run, &cfg.faults, wall_s);
    info.links =
        crate::output::report::link_reports(&engine.network.stats(), scenario.dt(), steps_run as f64 * scenario.dt());
    info.medium = engine
        .network
        .medium_stats()
        .map(|m| crate::output::report::medium_report(&m, &info.links, steps_run as f64 * scenario.dt()));
    info.diverged = diverged;
    info.interrupted = interrupted;
    if let Some(why) = skipped {
        eprintln!("muv: {why}");
    }
    // On a full disk the report goes in its reserved room, and the views, which the
    // recordings hold, wait for `muv export DIR --csv`.
    let views = match no_space.is_some() {
        true => no_views(views, out.path()),
        false => views,
    };
    info.no_space = no_space;
    let report = match digest::finish(&out, &scenario, &info, false, views) {
        // The report is written, the views had no room: the run is finished all the same.
        Err(e @ RunDirError::ViewsNoRoom { .. }) => {
            journal.end()?;
            return Err(e.into());
        }
        other => other?,
    };
    journal.end()?;
    if !cfg.quiet {
        eprint!("{}", crate::output::table::summary_table(&report));
        eprintln!("run directory: {}", out.path().display());
    }
    if let Some(e) = Error::no_space(out.path(), &report) {
        return Err(e);
    }
    Ok(RunOutcome { dir: out, report })
}

/// The views of a run whose disk filled: none, said on stderr if `views` were to be written.
pub fn no_views(views: CsvViews, dir: &Path) -> CsvViews {
    if views != CsvViews::None {
        eprintln!(
            "muv: no CSV views written (no space left); `muv export {} --csv` writes them from the recordings once there is room",
            dir.display()
        );
    }
    CsvViews::None
}

/// `sim.json`: what a `muv sim` in progress is, beside its recordings, for `muv report` to
/// rebuild the report of a run killed before its end ([`rebuild`]). The running process holds
/// an exclusive lock on the file (released by the kernel however the process ends) and removes
/// it once report.json is written: a run directory with it and without report.json is a run
/// that was killed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimJournal {
    /// The law.
    pub controller: ControllerKind,
    /// The process of the run.
    pub pid: u32,
    /// `--kill` times, as given (`ID@SECONDS`).
    pub kills: Vec<String>,
    /// `--restart` times.
    pub restarts: Vec<String>,
    /// `--on-death`.
    pub on_death: DeathPolicy,
    /// The CSV views the run writes (`--csv`, resolved).
    pub csv: CsvViews,
}

impl SimJournal {
    /// The kills and restarts of the run (its thruster faults are in its scenario.toml).
    fn plan(&self) -> Result<FaultPlan, String> {
        let parse = |v: &[String]| v.iter().map(|f| f.parse::<FaultAt>()).collect::<Result<Vec<_>, String>>();
        Ok(FaultPlan {
            kills: parse(&self.kills)?,
            restarts: parse(&self.restarts)?,
            on_death: self.on_death,
            thrusters: Vec::new(),
        })
    }
}

/// The journal of a running `muv sim`: the file, written and locked.
struct Journal {
    path: PathBuf,
    _file: File,
}

impl Journal {
    fn begin(dir: &RunDir, cfg: &SimConfig, views: CsvViews) -> Result<Self, Error> {
        let path = dir.sim_journal();
        let journal = SimJournal {
            controller: cfg.controller,
            pid: std::process::id(),
            kills: cfg.faults.kills.iter().map(ToString::to_string).collect(),
            restarts: cfg.faults.restarts.iter().map(ToString::to_string).collect(),
            on_death: cfg.faults.on_death,
            csv: views,
        };
        // Another run's journal, locked by its process, is never replaced.
        if let Ok(other) = File::open(&path)
            && !run_dir::try_lock(&other).map_err(Error::io(&path))?
        {
            return Err(Error::Locked { path: path.display().to_string() });
        }
        // Written whole through a temporary, locked before it is renamed into place: whoever
        // opens sim.json finds the lock and the whole journal.
        let mut out = AtomicFile::create(&path)?;
        if !run_dir::try_lock(out.file()).map_err(Error::io(&path))? {
            return Err(Error::Locked { path: path.display().to_string() });
        }
        let json = serde_json::to_string_pretty(&journal)
            .map_err(|e| Error::Json { what: path.display().to_string(), source: e })?;
        std::io::Write::write_all(out.file(), (json + "\n").as_bytes()).map_err(Error::io(&path))?;
        let file = out.commit()?;
        Ok(Journal { path, _file: file })
    }

    /// The run is complete (report.json written): the journal goes.
    fn end(self) -> Result<(), Error> {
        std::fs::remove_file(&self.path).map_err(Error::io(&self.path))
    }
}

/// Rebuilds the report (report.json and the CSV views) of a `muv sim` directory whose process was
/// killed before writing it, from its recordings and its `sim.json`: the samples recorded in
/// whole, the planned faults before them and, unless it was killed after its last sample, a
/// `physics-death` at the first sample not recorded (the one process of a `muv sim` is its
/// physics), as `muv report` does for a `muv run` whose physics died. The links' statistics lived in the killed process: the report has none. Refused
/// while the run's process lives (it holds the journal's lock).
pub fn rebuild(run_dir: &RunDir) -> Result<Report, Error> {
    let cannot = |why| RebuildError { dir: run_dir.path().display().to_string(), why };
    let path = run_dir.sim_journal();
    let shown = path.display().to_string();
    let file =
        File::open(&path).map_err(|source| cannot(Unrebuildable::NoJournal { file: RunDir::SIM_JOURNAL, source }))?;
    let journal: SimJournal = serde_json::from_reader(&file)
        .map_err(|source| cannot(Unrebuildable::BadJournal { path: shown.clone(), source }))?;
    if !run_dir::try_lock(&file).map_err(Error::io(&path))? {
        return Err(cannot(Unrebuildable::SimGoing { pid: journal.pid }).into());
    }
    let plan = journal.plan().map_err(|why| cannot(Unrebuildable::BadPlan { path: shown, why }))?;
    let scenario = run_dir.load_scenario()?;
    let dt = scenario.dt();
    // The process's own wall time died with it: from its journal to its last recorded state
    // (read before the recordings are cut, which touches them).
    let wall_s = run_dir::seconds_between(&path, &run_dir.states_bin());
    run_dir.trim_recordings(&scenario)?;
    run_dir.remove_temporaries()?;
    let steps = crate::output::gather::whole_samples(run_dir, &scenario)?;
    // No stalls in one process: a follower's log has gaps only for its planned kills.
    let logs = crate::output::gather::follower_logs(run_dir, &scenario, dt, scenario.steps() + 1)?;
    let mut info = run_info(&scenario, journal.controller, &logs.counts, steps, &plan, wall_s);
    // Killed after its last sample (while it derived its views), the run itself is whole.
    if steps < scenario.steps() {
        info.faults.push(Fault::of_process(FaultKind::PhysicsDeath, steps as f64 * dt, None));
    }
    info.faults.sort();
    // events.bin misses the events of the last sample (written at the next one): the followers'
    // flags hold them all, and they are what `muv sim` transmits.
    let report = digest::finish(run_dir, &scenario, &info, true, journal.csv)?;
    drop(file);
    std::fs::remove_file(&path).map_err(Error::io(&path))?;
    Ok(report)
}
