//! `muv run`: validates the scenario, spawns the physics, the monitor and one follower process
//! per follower (real OS processes, visible in `ps`), waits, gathers the run directory and
//! removes every file the run put in shared memory.

use std::path::{Path, PathBuf};
use std::process::Child;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::control::{ControllerKind, FollowerSample};
use crate::engine::StateSample;
use crate::error::Error;
use crate::fault::FaultPlan;
use crate::ipc::{self, RunId};
use crate::output;
use crate::record::{EventRow, RunRecord, read_bin};
use crate::report::RunInfo;
use crate::runtime::process::ProcessRole;
use crate::runtime::{self, MonitorSummary, PhysicsSummary, ipc_err};
use crate::sim::RunOutcome;
use crate::topology::{Override, Scenario};

/// How long the followers and the monitor get to finish after the physics.
pub const SHUTDOWN_GRACE: Duration = Duration::from_secs(2);

/// A validated `muv run` request.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The scenario file.
    pub scenario: PathBuf,
    /// `--set` overrides.
    pub overrides: Vec<Override>,
    /// The law of every follower.
    pub controller: ControllerKind,
    /// The run directory.
    pub out: Option<PathBuf>,
    /// No progress bar, no table.
    pub quiet: bool,
    /// Replace what a run directory given as `out` holds.
    pub force: bool,
    /// `None`: lockstep; `Some(factor)`: real time at `factor` simulated seconds per second.
    pub realtime: Option<f64>,
    /// A follower silent this long is checked for liveness, ms (`None`: 200 in lockstep, 100 in
    /// real time).
    pub deadline_ms: Option<u64>,
    /// Kills and restarts to inject.
    pub faults: FaultPlan,
}

/// The children of a run.
struct Children {
    physics: Child,
    monitor: Child,
    followers: Vec<(u32, Child)>,
}

impl Children {
    fn all_mut(&mut self) -> impl Iterator<Item = &mut Child> {
        std::iter::once(&mut self.physics)
            .chain(std::iter::once(&mut self.monitor))
            .chain(self.followers.iter_mut().map(|(_, c)| c))
    }

    /// Waits up to `grace` for every child, then kills what is left. Nothing outlives the run.
    fn reap(&mut self, grace: Duration) {
        let until = Instant::now() + grace;
        for child in self.all_mut() {
            loop {
                match child.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() >= until => {
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        }
    }
}

fn spawn(role: ProcessRole, run: &RunId, args: &[String]) -> Result<Child, Error> {
    role.command(run)?
        .args(args)
        .spawn()
        .map_err(|e| Error::Runtime(format!("cannot start {}: {e}", role.process_name())))
}

/// Sends SIGINT to a child (the physics stops the run at the next sample and tells the others).
fn interrupt(child: &Child) {
    if let Ok(pid) = i32::try_from(child.id()) {
        // SAFETY: kill(2) on a pid we spawned and have not reaped yet; no memory is touched.
        unsafe {
            libc::kill(pid, libc::SIGINT);
        }
    }
}

/// Runs a scenario as separate processes and writes its run directory.
///
/// `stop` is raised by the binary's signal handler (SIGINT, SIGTERM, SIGHUP): the launcher
/// passes the stop to the physics, which ends the run cleanly, and still gathers the report.
pub fn run(cfg: &RunConfig, stop: &AtomicBool) -> Result<RunOutcome, Error> {
    // Bad input stops here, before any process or file exists.
    let scenario = Scenario::load(&cfg.scenario, &cfg.overrides)?;
    if let Some(f) = cfg.realtime
        && !(f.is_finite() && f > 0.0)
    {
        return Err(Error::Usage(format!("--realtime {f}: the factor must be a positive number")));
    }
    cfg.faults.validate(&scenario).map_err(Error::Usage)?;
    let dir = output::run_dir(cfg.out.as_deref(), &scenario, cfg.controller);
    output::prepare(&dir, &scenario, cfg.force)?;
    let run = RunId::generate();
    let d = dir.display().to_string();
    let mut physics_args = vec!["--dir".to_string(), d.clone()];
    if let Some(ms) = cfg.deadline_ms {
        physics_args.extend(["--deadline-ms".into(), ms.to_string()]);
    }
    if let Some(f) = cfg.realtime {
        physics_args.extend(["--realtime".into(), f.to_string()]);
    }
    // In real time on a terminal the monitor's live table replaces the progress bar.
    let live = cfg.realtime.is_some() && !cfg.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr());
    if cfg.quiet || live {
        physics_args.push("--quiet".into());
    }
    for f in &cfg.faults.kills {
        physics_args.extend(["--kill".into(), f.to_string()]);
    }
    for f in &cfg.faults.restarts {
        physics_args.extend(["--restart".into(), f.to_string()]);
    }
    physics_args.extend([
        "--on-death".into(),
        cfg.faults.policy_name().into(),
        "--controller".into(),
        cfg.controller.name().into(),
    ]);
    let started = Instant::now();
    let physics = spawn(ProcessRole::Physics, &run, &physics_args)?;
    let children_pid_physics = physics.id();
    let mut monitor_args = vec!["--dir".to_string(), d.clone()];
    if live {
        monitor_args.push("--live".into());
    }
    let mut children =
        Children { physics, monitor: spawn(ProcessRole::Monitor, &run, &monitor_args)?, followers: vec![] };
    for id in scenario.follower_ids() {
        let args = [
            "--dir".into(),
            d.clone(),
            "--id".into(),
            id.to_string(),
            "--controller".into(),
            cfg.controller.name().into(),
        ];
        match spawn(ProcessRole::Follower, &run, &args) {
            Ok(c) => children.followers.push((id, c)),
            Err(e) => {
                interrupt(&children.physics);
                children.reap(SHUTDOWN_GRACE);
                let _ = ipc::remove_run_files(run.prefix());
                return Err(e);
            }
        }
    }

    // Which OS process is which, for `ps`, for a user who wants to `kill -9` one, and for tests.
    let pids = serde_json::json!({
        "launcher": std::process::id(),
        "prefix": run.prefix(),
        "physics": children.physics.id(),
        "monitor": children.monitor.id(),
        "followers": children.followers.iter().map(|(id, c)| (id.to_string(), c.id())).collect::<std::collections::BTreeMap<_, _>>(),
    });
    runtime::write_json(&dir.join("processes.json"), &pids)?;

    // Wait for the physics; forward Ctrl-C to it so that it ends the run cleanly.
    let mut interrupted = false;
    let physics_status = loop {
        if stop.load(Ordering::SeqCst) && !interrupted {
            interrupted = true;
            interrupt(&children.physics);
        }
        match children.physics.try_wait() {
            Ok(Some(status)) => break Some(status),
            Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            Err(_) => break None,
        }
    };
    children.reap(SHUTDOWN_GRACE);
    let wall_s = started.elapsed().as_secs_f64();
    // Every process of the run is gone: remove what iceoryx2 left (dead nodes' files included).
    let _ = ipc::cleanup_dead_nodes(&run.config().map_err(ipc_err)?);
    let leftovers = ipc::remove_run_files(run.prefix());

    let outcome = gather(&dir, &scenario, cfg, wall_s, interrupted);
    leftovers.map_err(ipc_err)?;
    let report = outcome?;
    if physics_status.is_none_or(|s| !s.success()) && !report.interrupted {
        use std::os::unix::process::ExitStatusExt;
        let signal = physics_status.and_then(|s| s.signal());
        let why = runtime::read_json::<PhysicsSummary>(&runtime::physics_summary_path(&dir))
            .ok()
            .and_then(|s| s.error)
            .unwrap_or_else(|| match signal {
                Some(sig) => format!("the physics process (pid {}) was killed by signal {sig}", children_pid_physics),
                None => "the physics process died".into(),
            });
        return Err(Error::Runtime(format!("{why} (what was recorded is in {})", dir.display())));
    }
    if !cfg.quiet {
        eprint!("{}", output::summary_table(&report));
        eprintln!("run directory: {}", dir.display());
    }
    Ok(RunOutcome { dir, report })
}

/// Reads every process's recording and writes the CSV files and report.json, as `muv sim` does.
fn gather(
    dir: &Path,
    scenario: &Scenario,
    cfg: &RunConfig,
    wall_s: f64,
    interrupted: bool,
) -> Result<crate::report::Report, Error> {
    // A killed process leaves its mapped recording at the size it had room for: cut it.
    let logs = std::iter::once("states.bin".to_string())
        .chain(scenario.follower_ids().into_iter().map(|id| format!("follower-{id}.bin")));
    for path in logs.map(|name| dir.join(name)).filter(|p| p.exists()) {
        crate::record::trim(&path)?;
    }
    let physics: PhysicsSummary = runtime::read_json(&runtime::physics_summary_path(dir)).unwrap_or_default();
    let monitor: MonitorSummary = runtime::read_json(&runtime::monitor_summary_path(dir))
        .unwrap_or_else(|_| MonitorSummary { incomplete: true, ..Default::default() });
    let mut record = RunRecord {
        states: read_bin::<StateSample>(&dir.join("states.bin")).unwrap_or_default(),
        followers: Vec::new(),
        events: read_bin::<EventRow>(&dir.join("events.bin")).unwrap_or_default(),
    };
    // A physics killed in the middle of a sample's states leaves part of it: keep whole samples.
    let per_sample = scenario.file.followers.len() + 1;
    record.states.truncate(record.states.len() - record.states.len() % per_sample);
    for id in scenario.follower_ids() {
        let samples = read_bin::<FollowerSample>(&dir.join(format!("follower-{id}.bin"))).unwrap_or_default();
        record.followers.push((id, samples));
    }
    let info = RunInfo {
        scenario: scenario.file.scenario.name.clone(),
        controller: cfg.controller.name().into(),
        mode: if cfg.realtime.is_some() { "realtime".into() } else { "lockstep".into() },
        dt: scenario.dt(),
        steps: physics.steps,
        thrust_limit: scenario.vehicle.thrusters.limit,
        wall_s: if physics.wall_s > 0.0 { physics.wall_s } else { wall_s },
        sent: monitor.followers.clone(),
        messages: {
            // Thrust: what the monitor counted; states: what the physics published.
            let mut m = crate::report::thrust_messages(&monitor.followers);
            m.extend(crate::report::state_messages(scenario, physics.steps, crate::ipc::StateMsg::SIZE as u64));
            m
        },
        edges: crate::report::edge_loads(scenario, &record, crate::ipc::StateMsg::SIZE as u64),
        faults: physics.faults.clone(),
        interrupted: interrupted || physics.interrupted,
        deadline_misses: physics.deadline_misses,
        diverged: physics.diverged.clone(),
    };
    let mut report = output::finish(dir, scenario, &record, &info)?;
    report.runtime = Some(crate::report::RuntimeStats {
        round_trip_us: physics.round_trip_us,
        jitter_us: physics.jitter_us,
        late_commands: physics.late_commands,
        sequence_gaps: monitor.sequence_gaps,
        monitor_incomplete: monitor.incomplete,
        launcher_wall_s: wall_s,
        detection_ms: physics.detection_ms.clone(),
    });
    output::write_report(dir, &report)?;
    Ok(report)
}
