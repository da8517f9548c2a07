//! `muv agent --name NAME`: the process on an extra host that runs the followers a run places
//! there (`muv run … --place 3,4@NAME`).
//!
//! For each run it is asked to serve it checks the scenario (same hash, same resolution:
//! another muv version is refused), makes an iceoryx2 domain of its own (a prefix and a root
//! of its own, so it shares nothing with any other run on its host), writes the scenario to a
//! directory of its own, and starts the followers as its children. In that domain it stands
//! for the physics: a node named `physics` publishes the states each sample brings and
//! announces the sample on the domain's futex page; another node reads the followers'
//! step-dones and commands and sends them back. When the run ends it hands back the
//! followers' recordings and removes everything the run had on this host.
//!
//! Its followers die with it (`PR_SET_PDEATHSIG`, and a follower whose physics node is gone
//! stops), and a run whose launcher is gone (its liveliness token lost, or never shown) is ended
//! here too.
//!
//! What it serves is its operator's to decide: only peers with the fleet's certificates
//! (`--tls`; plain TCP on loopback, or off it with `--insecure`), only muv's own follower or a
//! program the operator listed by name (`--allow-follower`; never a command sent to it), and no
//! more than its limits (`--max-…`, [`AgentLimits`]).

use std::collections::BTreeMap;
use std::path::Path;

use std::process::Child;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::handlers::RingChannel;
use zenoh::sample::SampleKind;

use super::bridge::needed_states;
use crate::error::{AgentError, Error};
use crate::fleet::scenario::Scenario;
use crate::ipc::{self, ControlMsg, DeliveryMsg, DiagnosisMsg, FutexPage, Pub, RECLAIM_TIMEOUT, Role, RunId, StateMsg};
use crate::ipc::{StepDoneMsg, Sub, ThrustMsg, Wakeup, WakeupConfig};
use crate::net::wire::{self, Down, Finished, Refusal, StartReply, StartRequest, Up, key};
use crate::net::{ASK_TIMEOUT, HostError, Security, zerr};
use crate::output::run_dir::RunDir;
use crate::runtime::follower::PackConfig;
use crate::runtime::process::RoleConfig;
use crate::runtime::{place, stale};

pub use crate::runtime::place::{AgentConfig, AgentLimits};

/// How long the agent waits between looks at its queries and children.
const POLL: Duration = Duration::from_millis(20);
/// How long the threads of a run wait for something before they look at their quit flag.
const IDLE: Duration = Duration::from_millis(50);
/// How long a run's followers get to end after their run did, before they are killed.
const GRACE: Duration = Duration::from_secs(5);

/// How many start (and finish) requests wait for the agent at most: a flood of them drops the
/// oldest (their launchers time out) rather than growing without bound.
const QUEUE: usize = 16;

/// Where an agent listens when told nothing: this host's loopback only.
pub const DEFAULT_PORT: u16 = 7447;

/// Serves runs until `stop` (Ctrl-C, SIGTERM): then ends every run it serves, its followers
/// included, and removes what they had in shared memory.
pub fn run(cfg: &AgentConfig, stop: &AtomicBool) -> Result<(), Error> {
    place::check_agent_name(&cfg.name).map_err(AgentError::Name)?;
    check_allowed(&cfg.allow)?;
    let security = Security::from_flags(cfg.tls.as_deref(), cfg.insecure)?;
    let listen = match cfg.listen.is_empty() && cfg.connect.is_empty() {
        true => vec![format!("{}/127.0.0.1:{DEFAULT_PORT}", if security.authenticated() { "tls" } else { "tcp" })],
        false => cfg.listen.clone(),
    };
    // The endpoints are checked before anything else is done (the session checks them again).
    security.check("--listen", &listen)?;
    security.check("--connect", &cfg.connect)?;
    crate::runtime::quiet_iceoryx2_logs();
    // What an agent killed outright left on this host (its runs' domains) goes first.
    for c in stale::clean(false) {
        if let stale::Cleaned::Removed { prefix, files } = c
            && !cfg.quiet
        {
            eprintln!(
                "muv agent: removed {files} shared-memory files left by run {prefix}, whose processes are all gone"
            );
        }
    }
    let work = cfg.work.clone().unwrap_or_else(|| std::env::temp_dir().join(format!("muv-agent-{}", cfg.name)));
    std::fs::create_dir_all(&work).map_err(Error::io(&work))?;
    if cfg.insecure {
        eprintln!(
            "muv agent {}: --insecure: no authentication, no encryption; whoever reaches {} can start runs here \
             and read or forge their messages (every run's report says so)",
            cfg.name,
            listen.join(", ")
        );
    }
    {
        let name = cfg.name.clone();
        crate::net::refusals::listen(move |why| eprintln!("muv agent {name}: refused a connection: {why}"));
    }
    let session = crate::net::open_session(&listen, &cfg.connect, ASK_TIMEOUT, &security)?;
    // On standard output, one line, once it serves: scripts and tests wait for it.
    let ready = |what: &str, v: &[String]| (!v.is_empty()).then(|| format!("{what} {}", v.join(" ")));
    let said: Vec<String> =
        [ready("listening on", &listen), ready("connected to", &cfg.connect)].into_iter().flatten().collect();
    let link = if security.authenticated() { "mutual TLS" } else { "plain TCP" };
    println!("muv agent {}: {} ({link})", cfg.name, said.join(", "));
    let _token = session.liveliness().declare_token(key::agent(&cfg.name)).wait().map_err(zerr("declare the agent"))?;
    let starts = session
        .declare_queryable(key::start(&cfg.name))
        .with(RingChannel::new(QUEUE))
        .wait()
        .map_err(zerr("serve start requests"))?;
    let finishes = session
        .declare_queryable(format!("muv/run/*/finish/{}", cfg.name))
        .with(RingChannel::new(QUEUE))
        .wait()
        .map_err(zerr("serve finish requests"))?;
    let mut runs: Vec<AgentRun> = Vec::new();
    while !stop.load(Ordering::SeqCst) {
        if let Ok(Some(query)) = starts.recv_timeout(POLL) {
            let reply = match query.payload().map(|p| wire::decode::<StartRequest>(&p.to_bytes(), "start request")) {
                Some(Ok(req)) => match AgentRun::start(&session, cfg, &work, &req, &runs) {
                    Ok(run) => {
                        let reply = StartReply::Started {
                            host: crate::runtime::place::host_name(),
                            pids: run.pids(),
                            insecure: cfg.insecure,
                        };
                        if !cfg.quiet {
                            eprintln!("muv agent {}: run {}: followers {:?} started", cfg.name, req.run, req.followers);
                        }
                        runs.push(run);
                        reply
                    }
                    Err(why) => {
                        if !cfg.quiet {
                            eprintln!("muv agent {}: refused run {}: {why}", cfg.name, req.run);
                        }
                        StartReply::Refused(why)
                    }
                },
                Some(Err(e)) => StartReply::Refused(Refusal::Other(e.to_string())),
                None => StartReply::Refused(Refusal::Other("an empty start request".into())),
            };
            let _ = query.reply(query.key_expr().clone(), wire::encode(&reply)?).wait();
        }
        while let Ok(Some(query)) = finishes.try_recv() {
            let name = key::finish_run(query.key_expr().as_str()).unwrap_or("").to_owned();
            let answer = match runs.iter().position(|r| r.name == name) {
                Some(i) => runs.swap_remove(i).finish(Ending::Asked),
                None => Finished::Unknown(format!("no run {name} here")),
            };
            let _ = query.reply(query.key_expr().clone(), wire::encode(&answer)?).wait();
        }
        for r in &mut runs {
            r.poll();
        }
        // A run whose launcher is gone, or never showed itself: nobody will ask for its end.
        while let Some(i) = runs.iter().position(AgentRun::is_orphaned) {
            let r = runs.swap_remove(i);
            eprintln!(
                "muv agent {}: run {}: its launcher is gone; ending its followers (their recordings stay in {})",
                cfg.name,
                r.name,
                r.dir.path().display()
            );
            r.finish(Ending::Orphaned);
        }
    }
    for r in runs {
        eprintln!(
            "muv agent {}: run {}: stopped; its followers' recordings stay in {}",
            cfg.name,
            r.name,
            r.dir.path().display()
        );
        r.finish(Ending::Stopped);
    }
    Ok(())
}

/// The operator's programs: each name one a scenario can give (`program = "NAME"`), each
/// command a program to run.
fn check_allowed(allow: &BTreeMap<String, Vec<String>>) -> Result<(), AgentError> {
    for (name, command) in allow {
        if !crate::fleet::scenario::is_program_name(name) || command.first().is_none_or(|p| p.trim().is_empty()) {
            return Err(AgentError::Allowed { name: name.clone() });
        }
    }
    Ok(())
}

/// What an agent's runs hold: what its limits are weighed against.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Held {
    runs: u64,
    followers: u64,
    recording_bytes: u64,
}

impl Held {
    fn of(runs: &[AgentRun]) -> Self {
        Held {
            runs: runs.len() as u64,
            followers: runs.iter().map(|r| r.children.len() as u64).sum(),
            recording_bytes: runs.iter().map(|r| r.recording_bytes).sum(),
        }
    }
}

/// Refuses a request for `followers` more beyond the operator's limits, given what the agent
/// holds; `recording`: the bytes their recordings take at most (`None`: not yet known).
fn admit(limits: &AgentLimits, held: Held, followers: u64, recording: Option<u64>) -> Result<(), Refusal> {
    let over = |what: &str, flag: &str, asked: u64, max: u64| {
        (asked > max).then(|| Refusal::Limit { what: what.into(), flag: flag.into(), asked, max })
    };
    let refusal = over("followers in one run:", "--max-followers-per-run", followers, limits.followers_per_run)
        .or_else(|| over("runs at once:", "--max-runs", held.runs + 1, limits.runs))
        .or_else(|| over("followers of all runs:", "--max-followers", held.followers + followers, limits.followers))
        .or_else(|| {
            let asked = held.recording_bytes.saturating_add(recording?);
            over("recording bytes of all runs:", "--max-recording-bytes", asked, limits.recording_bytes)
        });
    refusal.map_or(Ok(()), Err)
}

/// Why a run ends on the agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ending {
    /// The launcher asked for the recordings: the run's stop has come.
    Asked,
    /// The launcher is gone: nobody will ask; the recordings are kept on this host.
    Orphaned,
    /// The agent itself stops (Ctrl-C): its followers end now; their recordings, which the
    /// launcher can no longer fetch, are kept on this host.
    Stopped,
    /// The run did not start (a follower could not be spawned): nothing of it stays.
    Refused,
}

/// One run this agent serves.
struct AgentRun {
    name: String,
    run: RunId,
    dir: RunDir,
    children: Vec<(u32, Child, Option<zenoh::liveliness::LivelinessToken>)>,
    quit: Arc<AtomicBool>,
    threads: Vec<JoinHandle<Result<(), Error>>>,
    orphaned: Arc<AtomicBool>,
    // The launcher's token was seen (a run whose launcher never shows is a forged request).
    launcher_seen: Arc<AtomicBool>,
    started: Instant,
    // Its followers' recordings at most, bytes (what `--max-recording-bytes` counts).
    recording_bytes: u64,
    // The followers that are the operator's programs (their logs go back with the recordings).
    programs: Vec<u32>,
    _launcher_watch: zenoh::pubsub::Subscriber<()>,
    // Last: held until the run's files are gone.
    _lock: stale::RunLock,
}

impl AgentRun {
    /// Checks the request against what this agent runs and holds (`runs`: the runs it serves)
    /// and starts its followers; `Err` is the reason of a refusal.
    fn start(
        session: &zenoh::Session,
        cfg: &AgentConfig,
        work: &Path,
        req: &StartRequest,
        runs: &[AgentRun],
    ) -> Result<Self, Refusal> {
        let other = Refusal::Other;
        if req.protocol != wire::PROTOCOL {
            return Err(other(format!("protocol {} asked, this agent speaks {}", req.protocol, wire::PROTOCOL)));
        }
        admit(&cfg.limits, Held::of(runs), req.followers.len() as u64, None)?;
        let hash = crate::runtime::scenario_hash(req.scenario_toml.as_bytes());
        if hash != req.hash {
            return Err(other(format!(
                "scenario hash {:016x} differs from the hash of its text here, {hash:016x}",
                req.hash
            )));
        }
        place::check_agent_name(&req.run).map_err(|_| other(format!("run name {:?} is not one muv makes", req.run)))?;
        if runs.iter().any(|r| r.name == req.run) {
            return Err(other(format!("run {} is served here already", req.run)));
        }
        let dir = RunDir::new(work.join(&req.run));
        let refuse = |why: Refusal| {
            let _ = std::fs::remove_dir_all(dir.path());
            Err(why)
        };
        let scenario = match write_scenario(&dir, req) {
            Ok(s) => s,
            Err(why) => return refuse(other(why)),
        };
        if let Some(id) = req.followers.iter().find(|id| scenario.follower(**id).is_none()) {
            return refuse(other(format!("the scenario has no follower {id}")));
        }
        let mut programs = Vec::new();
        for &id in &req.followers {
            if scenario.command_of(id).is_some() {
                return refuse(Refusal::Command { follower: id });
            }
            if let Some(name) = scenario.follower(id).and_then(|f| f.program.as_deref()) {
                if !cfg.allow.contains_key(name) {
                    let names: Vec<&str> = cfg.allow.keys().map(String::as_str).collect();
                    let allowed = if names.is_empty() { "none".into() } else { names.join(", ") };
                    return refuse(Refusal::NotAllowed { follower: id, name: name.to_owned(), allowed });
                }
                programs.push(id);
            }
        }
        let n = scenario.file.followers.len().max(1) as u64;
        let bins = crate::output::room::disk_size(&scenario, crate::output::room::CsvViews::None)
            .map(|d| d.of("follower-<id>.bin") / n * req.followers.len() as u64)
            .unwrap_or(u64::MAX);
        if let Err(why) = admit(&cfg.limits, Held::of(runs), req.followers.len() as u64, Some(bins)) {
            return refuse(why);
        }
        let placed = Placed { bins, programs };
        Self::launch(session, cfg, req, dir, scenario, placed).map_err(other)
    }

    /// The domain, the threads, the followers (in that order: their hellos find the threads).
    fn launch(
        session: &zenoh::Session,
        cfg: &AgentConfig,
        req: &StartRequest,
        dir: RunDir,
        scenario: Scenario,
        placed: Placed,
    ) -> Result<Self, String> {
        let s = |e: Error| e.to_string();
        let z = |e: HostError| e.to_string();
        let run = RunId::generate();
        let lock = stale::RunLock::acquire(&run).map_err(s)?;
        let quit = Arc::new(AtomicBool::new(false));
        let down_sub =
            session.declare_subscriber(key::down(&req.run, &cfg.name)).wait().map_err(|e| z(zerr("subscribe")(e)))?;
        let up_pub = crate::net::lockstep_publisher(session, key::up(&req.run, &cfg.name)).map_err(z)?;
        let spin = Duration::from_micros(req.spin_us);
        let mut threads = Vec::new();
        {
            let (run, scenario, followers, quit) = (run.clone(), scenario.clone(), req.followers.clone(), quit.clone());
            threads.push(
                std::thread::Builder::new()
                    .name("muv-agent-down".into())
                    .spawn(move || down_loop(&run, &scenario, &followers, &down_sub, &quit))
                    .map_err(|e| e.to_string())?,
            );
        }
        {
            let (run, followers, quit) = (run.clone(), req.followers.clone(), quit.clone());
            let n = scenario.file.followers.len();
            threads.push(
                std::thread::Builder::new()
                    .name("muv-agent-up".into())
                    .spawn(move || up_loop(&run, n, &followers, &up_pub, &quit, spin))
                    .map_err(|e| e.to_string())?,
            );
        }
        let orphaned = Arc::new(AtomicBool::new(false));
        let launcher_seen = Arc::new(AtomicBool::new(false));
        let (gone, seen) = (orphaned.clone(), launcher_seen.clone());
        let watch = session
            .liveliness()
            .declare_subscriber(key::launcher(&req.run))
            .history(true)
            .callback(move |s| match s.kind() {
                SampleKind::Delete => gone.store(true, Ordering::SeqCst),
                SampleKind::Put => seen.store(true, Ordering::SeqCst),
            })
            .wait()
            .map_err(|e| z(zerr("watch the launcher")(e)))?;
        let mut me = AgentRun {
            name: req.run.clone(),
            run,
            dir,
            children: Vec::new(),
            quit,
            threads,
            orphaned,
            launcher_seen,
            started: Instant::now(),
            recording_bytes: placed.bins,
            programs: placed.programs,
            _launcher_watch: watch,
            _lock: lock,
        };
        let wakeup = WakeupConfig { mechanism: Wakeup::Futex, spin, rt_priority: None };
        for &id in &req.followers {
            match me.spawn(session, cfg, &scenario, id, req, &wakeup) {
                Ok(()) => {}
                Err(e) => {
                    me.finish(Ending::Refused);
                    return Err(e);
                }
            }
        }
        Ok(me)
    }

    /// Starts follower `id`: muv's own follower, or the program the operator allowed under
    /// the name its table gives (`program`), with the environment of the follower protocol.
    fn spawn(
        &mut self,
        session: &zenoh::Session,
        agent: &AgentConfig,
        scenario: &Scenario,
        id: u32,
        req: &StartRequest,
        wakeup: &WakeupConfig,
    ) -> Result<(), String> {
        let program = scenario.follower(id).and_then(|f| f.program.as_deref());
        let command = match program.map(|name| (name, agent.allow.get(name))) {
            Some((_, Some(command))) => crate::runtime::process::FollowerProgram {
                id,
                command,
                controller: req.controller,
                wakeup: *wakeup,
                delivered: !scenario.network().is_ideal(),
            }
            .command(&self.run, &self.dir, None),
            // Checked when the request came: never reached.
            Some((name, None)) => return Err(format!("follower {id}: no program {name:?} here")),
            None => PackConfig {
                dir: self.dir.clone(),
                ids: vec![id],
                controller: req.controller,
                restart_at: None,
                wakeup: *wakeup,
                of_agent: true,
            }
            .command(&self.run),
        };
        let child =
            command.map_err(|e| e.to_string())?.spawn().map_err(|e| format!("cannot start follower {id}: {e}"))?;
        let token = session.liveliness().declare_token(key::follower(&req.run, id)).wait().ok();
        self.children.push((id, child, token));
        Ok(())
    }

    /// Whether nobody will ask for the run's end: its launcher's token went, or never came
    /// within [`ASK_TIMEOUT`] of the request (a request no launcher stands behind).
    fn is_orphaned(&self) -> bool {
        self.orphaned.load(Ordering::SeqCst)
            || (!self.launcher_seen.load(Ordering::SeqCst) && self.started.elapsed() > ASK_TIMEOUT)
    }

    /// (follower id, pid).
    fn pids(&self) -> Vec<(u32, u32)> {
        self.children.iter().map(|(id, c, _)| (*id, c.id())).collect()
    }

    /// A follower whose process ended loses its token: the run's host takes it for dead.
    fn poll(&mut self) {
        for (_, child, token) in &mut self.children {
            if token.is_some() && matches!(child.try_wait(), Ok(Some(_)) | Err(_)) {
                *token = None;
            }
        }
    }

    /// Ends the run here: the followers get [`GRACE`] to end (they stop on the run's stop, or
    /// when the stand-in physics closes, at once unless the launcher asked), then are killed;
    /// the recordings are read, and the run's shared memory removed, and its directory once
    /// they are handed back (or the run never started). Returns the recordings, and the logs
    /// of the followers that are programs.
    fn finish(mut self, ending: Ending) -> Finished {
        if ending != Ending::Asked {
            // No stop will come: closing the lockstep tells the followers the physics is gone.
            self.quit.store(true, Ordering::SeqCst);
        }
        let until = Instant::now() + GRACE;
        for (_, child, token) in &mut self.children {
            crate::runtime::process::reap_by(child, until);
            *token = None;
        }
        self.quit.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        let recordings = self
            .children
            .iter()
            .filter_map(|(id, _, _)| {
                let path = self.dir.follower_bin(*id);
                crate::output::record::trim(&path).ok()?;
                std::fs::read(&path).ok().map(|bytes| (*id, bytes))
            })
            .collect();
        let logs = self
            .programs
            .iter()
            .filter_map(|id| std::fs::read(self.dir.follower_log(*id)).ok().map(|bytes| (*id, bytes)))
            .collect();
        remove_domain(&self.run);
        if matches!(ending, Ending::Asked | Ending::Refused) {
            let _ = std::fs::remove_dir_all(self.dir.path());
        }
        Finished::Files { recordings, logs }
    }
}

/// What a request places on this agent, once checked: its recordings' bytes at most and the
/// followers that are the operator's programs.
struct Placed {
    bins: u64,
    programs: Vec<u32>,
}

/// Removes a run's domain once its processes are gone. A follower's node can outlive the
/// process's exit by a moment (iceoryx2 sees it alive until its files are released), so a
/// domain still in use is tried again for a second before the agent says what it leaves.
fn remove_domain(run: &RunId) {
    let until = Instant::now() + Duration::from_secs(1);
    loop {
        if let Ok(icfg) = run.config() {
            let _ = ipc::cleanup_dead_nodes(&icfg);
        }
        match ipc::remove_run_files(run.prefix()) {
            Ok(_) => return,
            Err(e) if Instant::now() >= until => {
                eprintln!("muv agent: cannot remove the shared memory of {}: {e} (`muv clean` will)", run.prefix());
                return;
            }
            Err(_) => std::thread::sleep(POLL),
        }
    }
}

/// Writes the run's scenario and vehicle files into `dir` and loads them as a follower will;
/// refuses a scenario this muv resolves to another text (another version).
fn write_scenario(run_dir: &RunDir, req: &StartRequest) -> Result<Scenario, String> {
    let dir = run_dir.path();
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    for (path, text) in [(run_dir.scenario(), &req.scenario_toml), (run_dir.vehicle(), &req.vehicle_toml)] {
        crate::output::atomic::write(&path, text.as_bytes()).map_err(|e| format!("cannot write it: {e}"))?;
    }
    let scenario = run_dir.load_scenario().map_err(|e| format!("the scenario does not load here: {e}"))?;
    if scenario.resolved_toml(RunDir::VEHICLE) != req.scenario_toml {
        return Err("this agent resolves the scenario to another text (another muv version?)".into());
    }
    Ok(scenario)
}

/// The stand-in physics: every sample the run's host sends is published here as the physics
/// publishes it there (deliveries, diagnoses, states, then the announcement).
fn down_loop(
    run: &RunId,
    scenario: &Scenario,
    followers: &[u32],
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    quit: &AtomicBool,
) -> Result<(), Error> {
    let icfg = run.config()?;
    let node = ipc::create_node(&icfg, Role::Physics)?;
    let n = scenario.file.followers.len();
    let mut services = ipc::Services::default();
    // The fleet sample the physics would publish, of the states this agent's followers need
    // (the bridge sends only those; the others stay zero, with their ids).
    let ids = scenario.follower_ids();
    let fleet_service = ipc::open_fleet_state(&node, n)?;
    let fleet: Pub<[StateMsg]> =
        ipc::create_slice_publisher(&node, &fleet_service, ipc::fleet_len(n), RECLAIM_TIMEOUT)?;
    services.fleet = Some(fleet_service);
    let mut fleet_out: Vec<StateMsg> =
        std::iter::once(0).chain(ids.iter().copied()).map(|id| StateMsg { id, ..Default::default() }).collect();
    let needed = needed_states(scenario, followers);
    let mut deliveries: Vec<(u32, Pub<DeliveryMsg>)> = Vec::new();
    if !scenario.network().is_ideal() {
        for &id in followers {
            let neighbours = scenario.follower(id).map_or(0, |s| s.neighbours.len());
            let service = ipc::open_delivery(&node, id, n, neighbours)?;
            deliveries.push((id, ipc::create_publisher(&node, &service, RECLAIM_TIMEOUT)?));
            services.deliveries.push(service);
        }
    }
    let mut diagnoses: Vec<(u32, Pub<DiagnosisMsg>)> = Vec::new();
    if scenario.file.controller.fault_aware && !scenario.file.thruster_faults.is_empty() {
        for &id in followers {
            let service = ipc::open_diagnosis(&node, id, n)?;
            diagnoses.push((id, ipc::create_publisher(&node, &service, RECLAIM_TIMEOUT)?));
            services.diagnoses.push(service);
        }
    }
    let control_service = ipc::open_control(&node, n)?;
    let control: Pub<ControlMsg> = ipc::create_publisher(&node, &control_service, RECLAIM_TIMEOUT)?;
    let page = FutexPage::open(run)?;
    let find = |list: &[(u32, Pub<_>)], id: u32| list.iter().position(|(i, _)| *i == id);
    while !quit.load(Ordering::SeqCst) {
        let sample = match sub.recv_timeout(IDLE) {
            Ok(Some(sample)) => sample,
            Ok(None) => continue,
            // The session is closing.
            Err(_) => break,
        };
        match wire::decode::<Down>(&sample.payload().to_bytes(), "a sample")? {
            Down::Sample { states: s, deliveries: d, diagnoses: g, .. } => {
                for (to, msg) in d {
                    if let Some(i) = find(&deliveries, to) {
                        ipc::publish(&deliveries[i].1, msg)?;
                    }
                }
                for msg in g {
                    if let Some(i) = diagnoses.iter().position(|(id, _)| *id == msg.id) {
                        ipc::publish(&diagnoses[i].1, msg)?;
                    }
                }
                for msg in s {
                    if let Some(i) =
                        crate::runtime::follower::fleet_index(&ids, msg.id).filter(|_| needed.contains(&msg.id))
                    {
                        fleet_out[i] = msg;
                    }
                }
                ipc::publish_slice(&fleet, &fleet_out)?;
                page.announce()?;
            }
            Down::Control(msg) => {
                ipc::publish(&control, msg)?;
                page.announce_control()?;
            }
        }
    }
    // Tells the followers the physics is gone, as the physics does when it closes.
    let _ = page.close();
    drop(services);
    Ok(())
}

/// The followers' answers, each sent on as it comes: the commands published since the last
/// step-done (read after the step-done, so a command published before it is always found),
/// then the step-done.
fn up_loop(
    run: &RunId,
    n: usize,
    followers: &[u32],
    publisher: &zenoh::pubsub::Publisher<'static>,
    quit: &AtomicBool,
    spin: Duration,
) -> Result<(), Error> {
    let icfg = run.config()?;
    let node = ipc::create_node(&icfg, Role::Bridge)?;
    let done_service = ipc::open_step_done(&node, n)?;
    let done: Sub<StepDoneMsg> = ipc::create_subscriber(&node, &done_service, RECLAIM_TIMEOUT)?;
    let mut services = ipc::Services::default();
    let mut thrusts: Vec<(u32, Sub<ThrustMsg>)> = Vec::new();
    for &id in followers {
        let service = ipc::open_thrust(&node, id, n)?;
        thrusts.push((id, ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?));
        services.thrust.push(service);
    }
    let page = FutexPage::open(run)?;
    loop {
        let seen = page.arrivals();
        while let Some(sample) = done.receive().map_err(crate::runtime::receive_err("step-done"))? {
            let msg = *sample;
            let mut up = Up { thrusts: Vec::new(), done: msg };
            if let Some((_, sub)) = thrusts.iter().find(|(id, _)| *id == msg.id) {
                while let Some(t) = sub.receive().map_err(crate::runtime::receive_err("thrust"))? {
                    up.thrusts.push(*t);
                }
            }
            publisher.put(wire::encode(&up)?).wait().map_err(zerr("send an answer"))?;
        }
        if quit.load(Ordering::SeqCst) {
            break;
        }
        match page.wait_arrivals(seen, 1, Instant::now() + IDLE, spin) {
            Err(ipc::IpcError::Interrupted) | Ok(()) => {}
            Err(e) => return Err(e.into()),
        }
    }
    drop(services);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_limit_is_named_when_a_request_breaks_it() {
        let limits = AgentLimits { followers_per_run: 4, runs: 2, followers: 6, recording_bytes: 1000 };
        let held = Held { runs: 1, followers: 3, recording_bytes: 400 };
        assert_eq!(admit(&limits, held, 3, Some(600)), Ok(()));
        let flag = |r: Result<(), Refusal>| match r {
            Err(Refusal::Limit { flag, .. }) => flag,
            other => panic!("{other:?}"),
        };
        assert_eq!(flag(admit(&limits, held, 5, None)), "--max-followers-per-run");
        assert_eq!(flag(admit(&limits, Held { runs: 2, ..held }, 1, None)), "--max-runs");
        assert_eq!(flag(admit(&limits, held, 4, None)), "--max-followers");
        assert_eq!(flag(admit(&limits, held, 1, Some(601))), "--max-recording-bytes");
        let said = admit(&limits, held, 4, None).unwrap_err().to_string();
        assert_eq!(said, "followers of all runs: 7 exceeds this agent's limit of 6 (`muv agent --max-followers`)");
    }
}
