//! `muv run`: validates the scenario, spawns the physics, the monitor and one follower process
//! per follower (real OS processes, visible in `ps`), waits, gathers the run directory and
//! removes every file the run put in shared memory.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::{Child, ExitStatus};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::error::{Error, PackError, RebuildError, Unrebuildable, WakeupError};
use crate::fleet::fault::FaultPlan;
use crate::fleet::scenario::{Override, Scenario};
use crate::ipc::{self, RunId};
use crate::output::report::{Fault, FaultKind, FollowerCount, Report, RunFacts, RunInfo, RunMode};
use crate::output::run_dir::{self, RunDir};
use crate::paper::control::ControllerKind;
use crate::paper::math::Num;
use crate::runtime::cpus::CpuList;
use crate::runtime::follower::PackConfig;
use crate::runtime::lifecycle::{self, Process};
use crate::runtime::monitor::MonitorConfig;
use crate::runtime::physics::{Pacing, PhysicsConfig};
use crate::runtime::process::RoleConfig;
use crate::runtime::{self, Flow, MonitorSummary, PhysicsSummary, stale};
use crate::sim::RunOutcome;

/// How long a node of another program (a viewer) still attached at the end of a run gets to
/// detach before the run's files are removed from under it.
pub const FOREIGN_GRACE: Duration = Duration::from_secs(1);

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
    /// Lockstep: a follower alive but silent this long ends the run with an error, ms (`None`:
    /// [`HANG_LIMIT`](crate::runtime::physics::HANG_LIMIT), 30 s).
    pub hang_limit_ms: Option<u64>,
    /// Kills and restarts to inject.
    pub faults: FaultPlan,
    /// How the processes wake each other up (`--wakeup`, `--spin-us`).
    pub wakeup: ipc::WakeupConfig,
    /// The CSV views to write (`--csv`).
    pub csv: crate::output::digest::CsvViews,
    /// Followers on agents of other hosts (`--connect`, `--place`); empty: all here.
    pub placement: crate::runtime::place::Placement,
    /// Followers per process on this host (`--pack`, 1: a process per follower).
    pub pack: usize,
    /// How long a follower program of the user's may take to join the run (its first hello),
    /// ms (`None`: [`JOIN_TIMEOUT`](crate::runtime::physics::JOIN_TIMEOUT)).
    pub join_timeout_ms: Option<u64>,
    /// Serve the run to Foxglove on this HOST:PORT (`--foxglove`; port 0: any free one).
    pub foxglove: Option<String>,
    /// The CPUs the physics, the monitor and the followers run on (`--cpus`; `None`: wherever
    /// the kernel puts them).
    pub cpus: Option<CpuList>,
}

/// The children of a run.
struct Children {
    physics: Child,
    monitor: Child,
    // The followers each process runs (one, or `--pack` of them).
    followers: Vec<(Vec<u32>, Child)>,
    /// The CPUs they run on (`--cpus` or its default; `None`: not pinned).
    cpus: Option<CpuList>,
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
            crate::runtime::process::reap_by(child, until);
        }
    }
}

/// Writes a role's configuration into the run directory and starts its process on it, on
/// `cpus` if given.
fn spawn<C: RoleConfig>(cfg: &C, run: &RunId, cpus: Option<&CpuList>) -> Result<Child, Error> {
    let role = C::ROLE.process_name();
    let mut cmd = cfg.command(run)?;
    if let Some(cpus) = cpus {
        cpus.confine(&mut cmd);
    }
    cmd.spawn().map_err(|source| Error::Spawn { role: role.into(), source })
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

/// How often the launcher looks at its children.
pub const POLL: Duration = Duration::from_millis(10);

/// The configuration of `muv-physics` for this run (`live`: the monitor draws the live table,
/// so the physics draws no progress bar).
fn physics_config(cfg: &RunConfig, dir: &RunDir, live: bool) -> PhysicsConfig {
    PhysicsConfig {
        dir: dir.clone(),
        pacing: Pacing::from_flags(cfg.realtime, cfg.deadline_ms, cfg.hang_limit_ms),
        quiet: cfg.quiet || live,
        // The thruster faults travel in the resolved scenario.toml, which the physics reads.
        faults: FaultPlan { thrusters: Vec::new(), ..cfg.faults.clone() },
        controller: cfg.controller,
        wakeup: cfg.wakeup,
        join_timeout: runtime::physics::join_timeout(cfg.join_timeout_ms),
    }
}

/// `--foxglove`: a muv with the feature, an address, one that binds now (a port in use stops
/// the run before anything exists; the monitor binds it again a moment later).
fn check_foxglove(cfg: &RunConfig) -> Result<(), Error> {
    let Some(address) = &cfg.foxglove else { return Ok(()) };
    if !cfg!(feature = "foxglove") {
        return Err(crate::error::FoxgloveError::NoFeature.into());
    }
    let (host, port) = crate::runtime::foxglove::parse_address(address)?;
    Ok(crate::runtime::foxglove::check_address(&host, port)?)
}

/// The longest `--deadline-ms` and `--hang-limit-ms`: a day of waiting for one follower.
pub const MAX_WAIT_MS: u64 = 86_400_000;
/// The longest `--spin-us`: a second of spinning, longer than any wait worth spinning through.
pub const MAX_SPIN_US: u128 = 1_000_000;
/// The longest wall time of a real-time run (`--realtime`), s: about 31 years.
pub const MAX_REALTIME_WALL_S: f64 = 1e9;

/// The durations the flags make, checked before anything starts: each must be a duration the
/// processes can wait for (no panic, no wrap-around), within explicit bounds.
fn check_pacing(cfg: &RunConfig, scenario: &Scenario) -> Result<(), Error> {
    let range = |flag: &'static str, value: String, why: String| Error::OutOfRange { flag, value, why };
    if let Some(f) = cfg.realtime {
        if !(f.is_finite() && f > 0.0) {
            return Err(range("--realtime", Num(f).to_string(), "the factor must be a finite number > 0".into()));
        }
        let wall = scenario.steps() as f64 * scenario.dt() / f;
        let fits = Duration::try_from_secs_f64(wall).ok().and_then(|d| Instant::now().checked_add(d)).is_some();
        if !(fits && wall <= MAX_REALTIME_WALL_S) {
            return Err(range(
                "--realtime",
                Num(f).to_string(),
                format!(
                    "the run would take {} s of wall time ({} s a sample): at most {} s",
                    Num(wall),
                    Num(scenario.dt() / f),
                    Num(MAX_REALTIME_WALL_S)
                ),
            ));
        }
    }
    for (flag, ms) in [("--deadline-ms", cfg.deadline_ms), ("--hang-limit-ms", cfg.hang_limit_ms)] {
        if let Some(ms) = ms
            && !(1..=MAX_WAIT_MS).contains(&ms)
        {
            return Err(range(flag, ms.to_string(), format!("must lie in 1…{MAX_WAIT_MS} ms (a day)")));
        }
    }
    if cfg.wakeup.spin.as_micros() > MAX_SPIN_US {
        let us = cfg.wakeup.spin.as_micros().to_string();
        return Err(range("--spin-us", us, format!("at most {MAX_SPIN_US} µs (a second)")));
    }
    Ok(())
}

/// `--pack K`: at least 1; with more than one follower per process, no planned kill or
/// restart (a kill ends a process, so it would take the other followers of its pack along).
fn check_pack(cfg: &RunConfig) -> Result<(), PackError> {
    if cfg.pack == 0 {
        return Err(PackError::Zero);
    }
    if cfg.pack > 1 && !(cfg.faults.kills.is_empty() && cfg.faults.restarts.is_empty()) {
        return Err(PackError::WithFaults { pack: cfg.pack });
    }
    Ok(())
}

/// The launcher of a `muv run`, a [`Process`] run by the loop every role runs by
/// ([`lifecycle::run`]): [`Process::start`] validates, prepares the run directory and spawns
/// every process, [`Process::step`] is one poll of the children (forwarding a stop to the
/// physics), [`Process::stop`] reaps them, removes the run's shared memory and gathers the run
/// directory, or, after a step that failed, aborts the run.
pub struct Launcher<'a> {
    cfg: &'a RunConfig,
    scenario: Scenario,
    dir: RunDir,
    run: RunId,
    children: Children,
    started: Instant,
    // The stop was forwarded to the physics.
    interrupted: bool,
    // When the monitor's process ended (simulated time): if it left no summary, it died there.
    monitor_ended_at: Option<f64>,
    // The run directory is this run's own (it did not exist): a run refused before its first
    // sample removes it.
    created: bool,
    // Followers on other hosts: the bridge to their agents.
    #[cfg(feature = "hosts")]
    bridge: Option<crate::runtime::hosts::bridge::Bridge>,
    // The blocks report.json is written into at the end (a disk that fills still takes it).
    _report_room: crate::output::atomic::Reservation,
    // Held while the launcher lives: no other run replaces the directory (`RunDir::prepare`).
    _dir_lock: run_dir::DirLock,
    // Last: held until the run's files are gone; while it is, no `muv clean` touches them.
    _lock: stale::RunLock,
}

/// The launcher heeds a stop in its step (it passes it to the physics, which ends the run), so
/// the loop's own check of one stays off ([`Process::ON_STOP`] is `None`).
impl<'a> Process for Launcher<'a> {
    type Config = &'a RunConfig;
    /// How the physics' process ended (`None` if that cannot be known).
    type Ending = Option<ExitStatus>;
    type Summary = RunOutcome;
    type Error = Error;

    /// Validates the request (bad input stops here, before any process or file exists),
    /// prepares the run directory, removes what runs killed earlier left, and starts the
    /// physics, the monitor and every follower; `processes.json` says which pid is which.
    fn start(cfg: &'a RunConfig, _stop: &AtomicBool) -> Result<Self, Error> {
        let mut scenario = Scenario::load(&cfg.scenario, &cfg.overrides)?;
        check_pacing(cfg, &scenario)?;
        cfg.faults.validate(&scenario)?;
        if cfg.wakeup.mechanism == ipc::Wakeup::Sockets && !cfg.wakeup.spin.is_zero() {
            return Err(WakeupError::SpinWithSockets.into());
        }
        cfg.placement.validate(&scenario, &cfg.faults, cfg.wakeup.mechanism)?;
        check_pack(cfg)?;
        if let Some(cpus) = &cfg.cpus {
            cpus.check()?;
        }
        crate::runtime::process::check_rt_priority(&cfg.wakeup)?;
        check_foxglove(cfg)?;
        // The physics finds the `--thruster-fault`s in the resolved scenario.toml, as `muv sim`'s
        // engine finds them in its scenario.
        cfg.faults.into_scenario(&mut scenario);
        // An unreachable endpoint or an unknown agent stops the run before anything exists.
        #[cfg(feature = "hosts")]
        let connected = match cfg.placement.is_local() {
            true => None,
            false => Some(crate::runtime::hosts::bridge::connect(&cfg.placement)?),
        };
        let run_dir = RunDir::for_run(cfg.out.as_deref(), &scenario, cfg.controller);
        let created = !run_dir.path().exists();
        let dir_lock = run_dir.prepare(&scenario, cfg.force, cfg.csv)?;
        let report_room = run_dir.reserve_report(&scenario)?;
        // What runs killed outright (their launcher SIGKILLed) left in shared memory goes first:
        // nobody else would ever remove it (runtime::stale says how a dead run is told apart).
        let removed = stale::clean(false);
        report_cleanup(&removed, cfg.quiet);
        let run = RunId::generate();
        let lock = stale::RunLock::acquire(&run)?;
        let started = Instant::now();
        #[cfg(feature = "hosts")]
        let bridge = match connected {
            None => None,
            Some(c) => {
                let request = crate::runtime::hosts::bridge::RunRequest {
                    run: &run,
                    dir: &run_dir,
                    scenario: &scenario,
                    controller: cfg.controller,
                    spin: cfg.wakeup.spin,
                    sample_period: cfg
                        .realtime
                        .map(|f| Duration::try_from_secs_f64(scenario.dt() / f).unwrap_or(Duration::MAX)),
                };
                // A refusal leaves nothing: no process started, the new directory removed.
                Some(c.start(&request).inspect_err(|_| {
                    if created {
                        let _ = std::fs::remove_dir_all(run_dir.path());
                    }
                    let _ = ipc::remove_run_files(run.prefix());
                })?)
            }
        };
        // Every process of the run holds the directory's lock with the launcher: it is not
        // replaced while any of them writes, even once a killed launcher is gone.
        dir_lock.share_with_children().map_err(Error::io(run_dir.path()))?;
        let children = spawn_children(cfg, &scenario, &run_dir, &run)?;
        #[cfg(feature = "hosts")]
        let remote = bridge.as_ref().map(|b| remote_processes(b.agents())).unwrap_or_default();
        #[cfg(not(feature = "hosts"))]
        let remote = serde_json::Value::Null;
        write_processes(cfg, &scenario, &run_dir, &run, &children, remote)?;
        Ok(Launcher {
            cfg,
            scenario,
            dir: run_dir,
            run,
            children,
            started,
            interrupted: false,
            monitor_ended_at: None,
            created,
            #[cfg(feature = "hosts")]
            bridge,
            _report_room: report_room,
            _dir_lock: dir_lock,
            _lock: lock,
        })
    }

    /// One poll of the children: a `stop` raised (by the binary's signal handler: SIGINT,
    /// SIGTERM, SIGHUP) is forwarded to the physics (once), which ends the run cleanly; the
    /// monitor's end is noted, and the physics' end ends the run ([`Flow::Done`] with its exit
    /// status, `None` if it cannot be known).
    fn step(&mut self, stop: &AtomicBool) -> Result<Flow<Option<ExitStatus>>, Error> {
        if stop.load(Ordering::SeqCst) && !self.interrupted {
            self.interrupted = true;
            interrupt(&self.children.physics);
        }
        self.check_monitor_bound()?;
        if self.monitor_ended_at.is_none() && matches!(self.children.monitor.try_wait(), Ok(Some(_))) {
            self.monitor_ended_at =
                Some(crate::output::gather::whole_samples(&self.dir, &self.scenario)? as f64 * self.scenario.dt());
        }
        match self.children.physics.try_wait() {
            Ok(Some(status)) => Ok(Flow::Done(Some(status))),
            Ok(None) => {
                std::thread::sleep(POLL);
                Ok(Flow::Continue)
            }
            Err(_) => Ok(Flow::Done(None)),
        }
    }

    /// Ends the run: gathered once the physics ended (`finish`), aborted after a step that
    /// failed (`abort`: the error is the run's).
    fn stop(self, ended: Result<Option<ExitStatus>, Error>) -> Result<RunOutcome, Error> {
        match ended {
            Ok(physics_status) => self.finish(physics_status),
            Err(e) => {
                self.abort();
                Err(e)
            }
        }
    }
}

impl Launcher<'_> {
    /// `--foxglove`'s address is checked before anything starts, and the monitor binds it a
    /// moment later: should another program take it in between, the monitor ends at once with a
    /// usage error, before the first sample. The run then ends as if the check had failed:
    /// every process stopped, its shared memory and a directory it created removed, exit 2.
    fn check_monitor_bound(&mut self) -> Result<(), Error> {
        let Some(address) = &self.cfg.foxglove else { return Ok(()) };
        if self.monitor_ended_at.is_some()
            || !matches!(self.children.monitor.try_wait(), Ok(Some(s)) if s.code() == Some(i32::from(crate::error::EXIT_USAGE)))
            || crate::output::gather::whole_samples(&self.dir, &self.scenario)? > 0
        {
            return Ok(());
        }
        interrupt(&self.children.physics);
        self.children.reap(SHUTDOWN_GRACE);
        let _ = ipc::remove_run_files(self.run.prefix());
        if self.created {
            let _ = std::fs::remove_dir_all(self.dir.path());
        }
        Err(crate::error::FoxgloveError::Bind {
            address: address.clone(),
            reason: "taken by another program after muv checked it (the monitor could not listen there)".into(),
        }
        .into())
    }

    /// Ends a run that cannot go on (the launcher failed): stops the physics, reaps every
    /// child and removes the run's shared memory. No report is gathered.
    fn abort(mut self) {
        interrupt(&self.children.physics);
        self.children.reap(SHUTDOWN_GRACE);
        let _ = ipc::remove_run_files(self.run.prefix());
    }

    /// Ends the run after the physics ended with `physics_status`: reaps the others, removes
    /// what the run left in shared memory, gathers the run directory (report.json and the CSV
    /// files) and says how it went. A physics that failed or died is an error
    /// ([`Error::PhysicsFailed`]) once the run is gathered, unless the run was interrupted.
    fn finish(mut self, physics_status: Option<ExitStatus>) -> Result<RunOutcome, Error> {
        self.children.reap(SHUTDOWN_GRACE);
        // The remote followers' recordings come back before anything is read; the bridge's
        // nodes go before the run's files do.
        #[cfg(feature = "hosts")]
        let hosts = match self.bridge.take() {
            Some(b) => b.finish(&self.dir),
            None => Ok(Default::default()),
        };
        #[cfg(not(feature = "hosts"))]
        let hosts: Result<(Vec<crate::output::report::HostReport>, BTreeMap<String, String>), Error> =
            Ok(Default::default());
        let wall_s = self.started.elapsed().as_secs_f64();
        // Every process of the run is gone: remove what iceoryx2 left (dead nodes' files included).
        let _ = ipc::cleanup_dead_nodes(&self.run.config()?);
        // Every process the run started is gone: a foreign node still attached (a viewer, a
        // user's tool) gets a moment to detach, then the run's files go all the same.
        let leftovers = ipc::remove_ended_run_files(self.run.prefix(), FOREIGN_GRACE).map(|(_, attached)| {
            if !attached.is_empty() && !self.cfg.quiet {
                eprintln!(
                    "muv: note: {attached:?} still attached to the run at its end; its files are removed (nothing \
                     more arrives there)"
                );
            }
        });
        let dir = self.dir;
        let (hosts, hosts_failed) = match hosts {
            Ok((hosts, unanswered)) => (HostsEnd { hosts, unanswered }, None),
            Err(e) => (HostsEnd::default(), Some(e)),
        };
        let outcome = gather(&dir, &self.scenario, self.cfg, wall_s, self.interrupted, self.monitor_ended_at, hosts);
        leftovers?;
        if let Some(e) = hosts_failed {
            return Err(e);
        }
        let report = outcome?;
        for w in warnings(&report) {
            eprintln!("muv: warning: {w}");
        }
        // A divergence of a follower program of the user's: say which program and process it was.
        if let Some(d) = &report.diverged
            && let Some(command) = self.scenario.command_of(d.follower)
        {
            let pid = self.children.followers.iter().find(|(ids, _)| ids.contains(&d.follower)).map(|(_, c)| c.id());
            eprintln!(
                "muv: follower {} is the program `{}`{}; its output is in {}",
                d.follower,
                crate::runtime::process::shown(command),
                pid.map(|p| format!(" (pid {p})")).unwrap_or_default(),
                dir.follower_log(d.follower).display()
            );
        }
        // The disk filled: the physics stopped the run at the sample it could not record.
        if let Some(e) = Error::no_space(dir.path(), &report) {
            if !self.cfg.quiet {
                eprint!("{}", crate::output::table::summary_table(&report));
                eprintln!("run directory: {}", dir.path().display());
            }
            return Err(e);
        }
        if physics_status.is_none_or(|s| !s.success()) && !report.interrupted {
            use std::os::unix::process::ExitStatusExt;
            let signal = physics_status.and_then(|s| s.signal());
            let pid = self.children.physics.id();
            let why = runtime::read_json::<PhysicsSummary>(&dir.physics_summary())
                .ok()
                .and_then(|s| s.error)
                .unwrap_or_else(|| match signal {
                    Some(sig) => format!("the physics process (pid {pid}) was killed by signal {sig}"),
                    None => "the physics process died".into(),
                });
            return Err(Error::PhysicsFailed { why, dir: dir.path().display().to_string() });
        }
        if !self.cfg.quiet {
            eprint!("{}", crate::output::table::summary_table(&report));
            eprintln!("run directory: {}", dir.path().display());
        }
        Ok(RunOutcome { dir, report })
    }
}

/// Starts the physics, the monitor and one process per follower. Should a follower not
/// start, the others are stopped and reaped and the run's shared memory removed.
fn spawn_children(cfg: &RunConfig, scenario: &Scenario, dir: &RunDir, run: &RunId) -> Result<Children, Error> {
    // In real time on a terminal the monitor's live table replaces the progress bar.
    let live = cfg.realtime.is_some() && !cfg.quiet && std::io::IsTerminal::is_terminal(&std::io::stderr());
    // Followers placed on agents are started there, by their agents.
    let here: Vec<u32> =
        scenario.follower_ids().into_iter().filter(|id| cfg.placement.agent_of(*id).is_none()).collect();
    // The user's programs run one per process, whatever `--pack` packs of muv's own.
    let (external, builtin): (Vec<u32>, Vec<u32>) = here.iter().partition(|id| scenario.command_of(**id).is_some());
    let follower_processes = external.len() + builtin.len().div_ceil(cfg.pack.max(1));
    let placed = match &cfg.cpus {
        Some(asked) => Some(asked.clone()),
        None => CpuList::default_for(follower_processes, cfg.realtime.is_none()),
    };
    let cpus = placed.as_ref().filter(|c| !c.is_all());
    let physics = spawn(&physics_config(cfg, dir, live), run, cpus)?;
    let foxglove = match &cfg.foxglove {
        Some(address) => {
            let (host, port) = crate::runtime::foxglove::parse_address(address)?;
            Some(crate::runtime::foxglove::FoxgloveConfig {
                host,
                port,
                controller: cfg.controller,
                kills: cfg.faults.kills.clone(),
                restarts: cfg.faults.restarts.clone(),
                stall_samples: stall_samples(cfg, scenario.dt()),
                recorded: Vec::new(),
                diverged: None,
            })
        }
        None => None,
    };
    let monitor = spawn(&MonitorConfig { dir: dir.clone(), live, foxglove }, run, cpus)?;
    let mut children = Children { physics, monitor, followers: vec![], cpus: cpus.cloned() };
    let delivered = !scenario.network().is_ideal();
    for id in external {
        let command = scenario.command_of(id).unwrap_or_default();
        let program = crate::runtime::process::FollowerProgram {
            id,
            command,
            controller: cfg.controller,
            wakeup: cfg.wakeup,
            delivered,
        };
        let started = program.command(run, dir, None).and_then(|mut c| {
            if let Some(cpus) = cpus {
                cpus.confine(&mut c);
            }
            c.spawn().map_err(|source| Error::Spawn {
                role: format!("follower {id} (`{}`)", crate::runtime::process::shown(command)),
                source,
            })
        });
        match started {
            Ok(c) => children.followers.push((vec![id], c)),
            Err(e) => {
                interrupt(&children.physics);
                children.reap(SHUTDOWN_GRACE);
                let _ = ipc::remove_run_files(run.prefix());
                return Err(e);
            }
        }
    }
    for ids in builtin.chunks(cfg.pack.max(1)) {
        let pack = PackConfig {
            dir: dir.clone(),
            ids: ids.to_vec(),
            controller: cfg.controller,
            restart_at: None,
            wakeup: cfg.wakeup,
            of_agent: false,
        };
        match spawn(&pack, run, cpus) {
            Ok(c) => children.followers.push((ids.to_vec(), c)),
            Err(e) => {
                interrupt(&children.physics);
                children.reap(SHUTDOWN_GRACE);
                let _ = ipc::remove_run_files(run.prefix());
                return Err(e);
            }
        }
    }
    Ok(children)
}

/// Which OS process is which, for `ps`, for a user who wants to `kill -9` one, and for tests;
/// and what `muv report DIR` needs to rebuild the report should the launcher die.
///
/// `followers` are the pids of this host (the physics kills and restarts by them);
/// `remote_followers` those of followers on agents, each with its agent and host.
fn write_processes(
    cfg: &RunConfig,
    scenario: &Scenario,
    dir: &RunDir,
    run: &RunId,
    children: &Children,
    remote: serde_json::Value,
) -> Result<(), Error> {
    let mut pids = serde_json::json!({
        "host": crate::runtime::place::host_name(),
        "launcher": std::process::id(),
        "prefix": run.prefix(),
        "controller": cfg.controller.name(),
        "realtime": cfg.realtime,
        "deadline_ms": cfg.deadline_ms,
        "wakeup": cfg.wakeup.mechanism.name(),
        "physics": children.physics.id(),
        "monitor": children.monitor.id(),
        "pack": cfg.pack.max(1),
        "cpus": children.cpus.as_ref().map(ToString::to_string),
        "followers": children
            .followers
            .iter()
            .flat_map(|(ids, c)| ids.iter().map(move |id| (id.to_string(), c.id())))
            .collect::<std::collections::BTreeMap<_, _>>(),
    });
    if !remote.is_null() {
        pids["remote_followers"] = remote;
    }
    // The followers that are programs of the user's, with their commands.
    let external = scenario.external_followers();
    if !external.is_empty() {
        pids["commands"] = external.iter().map(|(id, c)| (id.to_string(), c.to_vec())).collect();
    }
    runtime::write_json(&dir.processes(), &pids)
}

/// The remote followers for processes.json: id → agent, host, pid.
#[cfg(feature = "hosts")]
fn remote_processes(agents: &[crate::runtime::hosts::bridge::RemoteAgent]) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for a in agents {
        for (id, pid) in &a.pids {
            out.insert(id.to_string(), serde_json::json!({ "agent": a.name, "host": a.host, "pid": pid }));
        }
    }
    serde_json::Value::Object(out)
}

/// Runs a scenario as separate processes and writes its run directory: the [`Launcher`] from
/// its start, through its steps until the physics ends, to its stop.
///
/// `stop` is raised by the binary's signal handler (SIGINT, SIGTERM, SIGHUP): the launcher
/// passes the stop to the physics, which ends the run cleanly, and still gathers the report.
pub fn run(cfg: &RunConfig, stop: &AtomicBool) -> Result<RunOutcome, Error> {
    lifecycle::run::<Launcher>(cfg, stop)
}

/// What the launcher knows at the end of a run with followers on agents: what crossed to and
/// from each agent, and the agents that handed back no recordings, with why (agent name →
/// reason).
#[derive(Debug, Default)]
struct HostsEnd {
    hosts: Vec<crate::output::report::HostReport>,
    unanswered: BTreeMap<String, String>,
}

/// Reads every process's recording and writes the CSV files and report.json, as `muv sim` does.
///
/// What a dead process did not leave is made up from what the others recorded: without the
/// physics' summary, the samples are those of `states.bin` in whole and the physics' death is
/// a fault; without the monitor's, the message counts are the followers' own (the event flags
/// of their logs, which is what each sent) and its death is a fault (`monitor_ended_at`: when
/// its process was seen gone, if anyone watched). Stalls come from the followers' logs. A
/// follower without a recording is said to have none ([`missing_recordings`]), with the
/// monitor's count of its events.
fn gather(
    run_dir: &RunDir,
    scenario: &Scenario,
    cfg: &RunConfig,
    wall_s: f64,
    interrupted: bool,
    monitor_ended_at: Option<f64>,
    hosts: HostsEnd,
) -> Result<crate::output::report::Report, Error> {
    run_dir.trim_recordings(scenario)?;
    let mut ended = Ended::read(run_dir);
    let dt = scenario.dt();
    // What the recordings say, streamed (output::gather): the followers' counts and stalls.
    let logs = crate::output::gather::follower_logs(run_dir, scenario, dt, stall_samples(cfg, dt))?;
    let derive_events = ended.make_up(run_dir, scenario, &logs.counts)?;
    let never_started = ended.never_started(interrupted);
    let mut faults = ended.faults(dt, interrupted, monitor_ended_at);
    faults.extend(logs.stalls);
    let info = ended.run_info(scenario, cfg, faults, &logs.counts, wall_s, interrupted);
    let (views, skipped) = cfg.csv.resolve(scenario);
    if let Some(why) = skipped {
        eprintln!("muv: {why}");
    }
    // On a full disk the report goes in its reserved room; the views wait for `muv export`.
    let views = if info.no_space.is_some() { crate::sim::no_views(views, run_dir.path()) } else { views };
    let missing = missing_recordings(run_dir, scenario, &hosts.unanswered);
    let recorded = match !missing.is_empty() && !never_started {
        true => crate::output::gather::recorded_events(run_dir)?.unwrap_or_default(),
        false => Default::default(),
    };
    let runtime = ended.runtime_stats(scenario, wall_s, hosts.hosts);
    let complete = |report: &mut crate::output::report::Report| {
        if !never_started {
            for f in &mut report.followers {
                if let Some(why) = missing.get(&f.id) {
                    // Not 0: what the monitor recorded of its commands is what it sent.
                    f.events = recorded.get(&f.id).copied().unwrap_or(f.messages_sent);
                    f.recording_missing = Some(why.clone());
                }
            }
        }
        report.runtime = Some(runtime);
    };
    let report = crate::output::digest::finish_with(run_dir, scenario, &info, derive_events, views, complete)?;
    Ok(report)
}

/// What the physics and the monitor said at their end (physics.json, monitor.json), and which
/// of them died without saying it.
struct Ended {
    physics: PhysicsSummary,
    physics_died: bool,
    monitor: MonitorSummary,
    monitor_died: bool,
}

impl Ended {
    fn read(dir: &RunDir) -> Ended {
        let physics_summary = runtime::read_json::<PhysicsSummary>(&dir.physics_summary());
        let physics_died = physics_summary.is_err();
        let physics = physics_summary.unwrap_or_default();
        let monitor_summary = runtime::read_json::<MonitorSummary>(&dir.monitor_summary());
        let monitor_died = monitor_summary.is_err();
        let monitor = monitor_summary.unwrap_or_else(|_| MonitorSummary { incomplete: true, ..Default::default() });
        Ended { physics, physics_died, monitor, monitor_died }
    }

    /// Makes up what a dead process did not say from the recordings: the physics' samples, the
    /// monitor's counts from the followers' `counts`. Returns whether events.csv comes from the
    /// followers' flags (the monitor died before recording any event).
    fn make_up(&mut self, run_dir: &RunDir, scenario: &Scenario, counts: &[FollowerCount]) -> Result<bool, Error> {
        if self.physics_died {
            // Killed before it could say how far it got: as far as its recording goes in whole.
            self.physics.steps = crate::output::gather::whole_samples(run_dir, scenario)?;
        }
        // The monitor's events when it recorded any; else the followers' flags.
        let recorded_events = if self.monitor_died { crate::output::gather::recorded_events(run_dir)? } else { None };
        let derive_events = self.monitor_died && recorded_events.is_none();
        if self.monitor_died {
            // Each follower's log has the event flag of every sample it ran, and it sent a command
            // on exactly those: the counts, and events.csv, come from there.
            let counts: Vec<FollowerCount> = counts
                .iter()
                .map(|c| FollowerCount {
                    events: recorded_events.as_ref().map_or(c.events, |per| per.get(&c.id).copied().unwrap_or(0)),
                    ..*c
                })
                .collect();
            self.monitor.followers = crate::output::report::logical_messages(&counts).0;
        }
        Ok(derive_events)
    }

    /// Stopped before its first sample: the monitor, which the launcher ended, had nothing to
    /// count, and no follower anything to record.
    fn never_started(&self, interrupted: bool) -> bool {
        (interrupted || self.physics.interrupted) && self.physics.steps == 0
    }

    /// The physics' faults, then the deaths of the physics, the monitor (`monitor_ended_at`:
    /// when its process was seen gone) and the launcher.
    fn faults(&self, dt: f64, interrupted: bool, monitor_ended_at: Option<f64>) -> Vec<Fault> {
        let physics = &self.physics;
        let mut faults = physics.faults.clone();
        // (Stopped by the launcher's stop during start-up, the physics ends without a summary too.)
        if self.physics_died && !interrupted {
            faults.push(Fault::of_process(FaultKind::PhysicsDeath, physics.steps as f64 * dt, None));
        }
        if self.monitor_died {
            let at = monitor_ended_at.unwrap_or(physics.steps as f64 * dt);
            if !self.never_started(interrupted) {
                faults.push(Fault::of_process(FaultKind::MonitorDeath, at, Some(at)));
            }
        }
        if physics.launcher_gone {
            faults.push(Fault::of_process(
                FaultKind::LauncherDeath,
                physics.steps as f64 * dt,
                Some(physics.steps as f64 * dt),
            ));
        }
        faults
    }

    /// The run's facts for the report, from the processes' summaries, every fault and the
    /// followers' `counts`.
    fn run_info(
        &self,
        scenario: &Scenario,
        cfg: &RunConfig,
        faults: Vec<Fault>,
        counts: &[FollowerCount],
        wall_s: f64,
        interrupted: bool,
    ) -> RunInfo {
        let (physics, monitor, dt) = (&self.physics, &self.monitor, scenario.dt());
        let mode = if cfg.realtime.is_some() { RunMode::Realtime } else { RunMode::Lockstep };
        let links = crate::output::report::link_reports(&physics.links, dt, physics.steps as f64 * dt);
        let medium =
            physics.medium.as_ref().map(|m| crate::output::report::medium_report(m, &links, physics.steps as f64 * dt));
        RunInfo::assemble(RunFacts {
            wall_s: if physics.wall_s > 0.0 { physics.wall_s } else { wall_s },
            // Thrust: what the monitor counted; states: what the physics published.
            counted: Some(monitor.followers.clone()),
            // What the physics' links decided, as `muv sim` reports its engine's.
            links,
            medium,
            faults,
            interrupted: interrupted || physics.interrupted,
            deadline_misses: physics.deadline_misses,
            diverged: physics.diverged.clone(),
            no_space: physics.no_space.clone(),
            // The physics' own error, when no other key says how the run ended.
            stopped: physics.error.clone().filter(|_| physics.no_space.is_none() && physics.diverged.is_none()),
            ..RunFacts::new(scenario, cfg.controller, mode, physics.steps, counts)
        })
    }

    /// report.json's runtime statistics: the physics' and the monitor's, the launcher's wall
    /// time and what crossed `hosts`.
    fn runtime_stats(
        self,
        scenario: &Scenario,
        wall_s: f64,
        hosts: Vec<crate::output::report::HostReport>,
    ) -> crate::output::report::RuntimeStats {
        let Ended { physics, monitor, monitor_died, .. } = self;
        crate::output::report::RuntimeStats {
            round_trip_us: physics.round_trip_us,
            jitter_us: physics.jitter_us,
            late_commands: physics.late_commands,
            sequence_gaps: monitor.sequence_gaps,
            monitor_incomplete: monitor.incomplete,
            launcher_wall_s: wall_s,
            detection_ms: physics.detection_ms.clone(),
            link_mismatches: if monitor_died || scenario.network().is_ideal() {
                Vec::new()
            } else {
                link_mismatches(&physics, &monitor)
            },
            hosts,
        }
    }
}

/// The followers whose `follower-<id>.bin` is not in the run directory, each with why in words:
/// a follower on an agent (processes.json's `remote_followers`) whose agent handed back nothing
/// (`unanswered`: agent name → why) is there, with where the agent keeps it; a local one's
/// process never wrote it.
fn missing_recordings(
    run_dir: &RunDir,
    scenario: &Scenario,
    unanswered: &BTreeMap<String, String>,
) -> BTreeMap<u32, String> {
    let processes: serde_json::Value = runtime::read_json(&run_dir.processes()).unwrap_or_default();
    let run = processes["prefix"].as_str().unwrap_or_default().trim_end_matches('_');
    let mut out = BTreeMap::new();
    for id in scenario.follower_ids().into_iter().filter(|id| !run_dir.follower_bin(*id).is_file()) {
        let remote = &processes["remote_followers"][id.to_string()];
        let why = match (remote["agent"].as_str(), remote["host"].as_str()) {
            (Some(agent), host) => {
                let host = host.unwrap_or("?");
                match unanswered.get(agent) {
                    Some(why) => format!(
                        "agent {agent} (host {host}) did not hand it back: {why}; an agent keeps the recordings it \
                         could not hand back in its work directory (muv agent --work), under {run}/"
                    ),
                    None => format!("agent {agent} (host {host}) had no recording of it to hand back"),
                }
            }
            (None, _) => "its process left none in the run directory".to_owned(),
        };
        out.insert(id, why);
    }
    out
}

/// The edges on which the monitor counted other deliveries than the physics' links made, one
/// sentence each (the monitor counts the messages that really crossed shared memory).
pub fn link_mismatches(physics: &PhysicsSummary, monitor: &MonitorSummary) -> Vec<String> {
    let mut out = Vec::new();
    for (from, to, _, stats) in &physics.links {
        let seen = monitor.delivered.iter().find(|d| d.from == *from && d.to == *to).map_or(0, |d| d.delivered);
        if seen != stats.delivered {
            out.push(format!(
                "link {from} → {to}: the physics delivered {} packets, the monitor saw {seen}",
                stats.delivered
            ));
        }
    }
    if monitor.delivery_gaps > 0 {
        out.push(format!("the monitor missed {} deliveries (its buffer overflowed)", monitor.delivery_gaps));
    }
    out
}

/// The fewest missed samples that make a stall: as many as span the real-time liveness silence
/// (`--deadline-ms`, 100 ms by default) of wall time, the silence after which the physics asks
/// whether a follower is dead. A follower missing fewer was only late (`deadline_misses` counts
/// those samples; it still resumes from the current state). In lockstep nothing is missed.
fn stall_samples(cfg: &RunConfig, dt: f64) -> u64 {
    let silence = cfg.deadline_ms.map_or(runtime::physics::REALTIME_SILENCE, Duration::from_millis);
    let factor = cfg.realtime.unwrap_or(1.0);
    ((silence.as_secs_f64() * factor / dt).ceil() as u64).max(1)
}

/// What a user must know about a run's numbers, one sentence each: link counts the monitor and the
/// physics disagree on, a dead monitor (the message
/// counts are not its own) and followers that stalled.
pub fn warnings(report: &Report) -> Vec<String> {
    let mut out: Vec<String> = report.runtime.iter().flat_map(|r| r.link_mismatches.iter().cloned()).collect();
    for f in &report.faults {
        match f.kind {
            FaultKind::MonitorDeath => out.push(format!(
                "the monitor process died (found at t = {:.2} s): the message counts are the followers' own \
                 (the event flags of follower-<i>.bin), not counts of what crossed shared memory",
                f.at_s
            )),
            FaultKind::Stall => out.push(format!(
                "follower {} stalled: it missed {:.2} s of samples from t = {:.2} s and resumed at t = {:.2} s \
                 from the current state (its thrusters held their last command meanwhile)",
                f.follower,
                f.duration_s.unwrap_or(0.0),
                f.at_s,
                f.detected_at_s.unwrap_or(f.at_s)
            )),
            _ => {}
        }
    }
    for f in report.followers.iter().filter(|f| f.recording_missing.is_some()) {
        out.push(format!(
            "follower {} has no recording in the run directory: {}; its entry counts only the monitor's messages",
            f.id,
            f.recording_missing.as_deref().unwrap_or_default()
        ));
    }
    out
}

/// Says what the start of a run removed of runs killed earlier (nothing when nothing was).
fn report_cleanup(cleaned: &[stale::Cleaned], quiet: bool) {
    for c in cleaned {
        match c {
            stale::Cleaned::Removed { prefix, files } if !quiet => {
                eprintln!("muv: removed {files} shared-memory files left by run {prefix}, whose processes are all gone")
            }
            stale::Cleaned::Failed { prefix, error } => {
                eprintln!("muv: warning: cannot remove what dead run {prefix} left: {error}")
            }
            _ => {}
        }
    }
}

/// Rebuilds the report (report.json and the CSV files) of a `muv run` directory whose launcher
/// died before writing it, from the recordings, by the same `gather` the launcher runs.
/// Refused while a process of the run is still alive (it would read recordings still being
/// written).
pub fn rebuild(dir: &RunDir) -> Result<Report, Error> {
    let not_a_run = |why| RebuildError { dir: dir.path().display().to_string(), why };
    let processes: serde_json::Value =
        runtime::read_json(&dir.processes()).map_err(|_| not_a_run(Unrebuildable::NoProcesses))?;
    if let Some((prefix, pid, stamp)) = processes["prefix"].as_str().and_then(stale::parse_prefix)
        && let stale::Liveness::Alive(why) = stale::liveness(prefix, pid, stamp)?
    {
        return Err(not_a_run(Unrebuildable::RunGoing { why }).into());
    }
    let controller: ControllerKind =
        serde_json::from_value(processes["controller"].clone()).map_err(|_| not_a_run(Unrebuildable::NoController))?;
    let scenario = runtime::load_run_scenario(dir)?;
    let cfg = RunConfig {
        scenario: dir.scenario(),
        overrides: Vec::new(),
        controller,
        out: Some(dir.path().to_path_buf()),
        quiet: true,
        force: false,
        realtime: processes["realtime"].as_f64(),
        deadline_ms: processes["deadline_ms"].as_u64(),
        hang_limit_ms: None,
        faults: FaultPlan::default(),
        // Not used to gather a report.
        wakeup: ipc::WakeupConfig::default(),
        csv: crate::output::digest::CsvViews::Auto,
        placement: crate::runtime::place::Placement::default(),
        pack: processes["pack"].as_u64().map_or(1, |p| p as usize),
        join_timeout_ms: None,
        foxglove: None,
        cpus: None,
    };
    // The launcher's own wall time is lost with it: from its first file to the last recording.
    let wall_s = run_dir::seconds_between(&dir.processes(), &dir.states_bin());
    dir.remove_temporaries()?;
    // Nobody fetched the recordings of the followers on agents.
    let unanswered = processes["remote_followers"]
        .as_object()
        .into_iter()
        .flat_map(|r| r.values().filter_map(|f| f["agent"].as_str()))
        .map(|agent| (agent.to_owned(), "the launcher died before it asked for it".to_owned()))
        .collect();
    gather(dir, &scenario, &cfg, wall_s, false, None, HostsEnd { hosts: Vec::new(), unanswered })
}
