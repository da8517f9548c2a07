//! The launcher's side of a run across hosts: it finds the agents, asks them to start their
//! followers, and then stands in the run's iceoryx2 domain for those followers.
//!
//! Two threads, because each direction blocks on something else:
//! - *down* waits on the run's futex page like a follower, and after each announcement sends
//!   every agent the sample its followers need (one Zenoh message per agent per sample);
//! - *up* waits on what the agents send and, per remote follower, publishes its thrust command
//!   and then its step-done on the follower's own services and bumps the page, from a node
//!   named `follower-<id>` — so the physics waits for it, applies its command and tells its
//!   death (the node goes when the follower's liveliness token does) exactly as for a local one.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::Wait;
use zenoh::sample::SampleKind;

use crate::error::Error;
use crate::fleet::scenario::Scenario;
use crate::ipc::{
    self, ControlMsg, DeliveryMsg, DiagnosisMsg, FutexPage, HELLO_STEP, Pub, RECLAIM_TIMEOUT, Role, RunId, StateMsg,
    StepDoneMsg, Sub, ThrustMsg,
};
use crate::net::wire::{self, Down, Finished, StartReply, StartRequest, Up, key};
use crate::net::{ASK_TIMEOUT, HostError, zerr};
use crate::output::report::HostReport;
use crate::output::run_dir::RunDir;
use crate::paper::control::ControllerKind;
use crate::runtime::place::Placement;

/// How long the launcher waits for an agent to hand back its followers' recordings.
pub const FINISH_TIMEOUT: Duration = Duration::from_secs(15);

/// How long every `--connect` endpoint gets to answer.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(3);

/// How often the bridge's threads look at their quit flag when nothing arrives.
const IDLE: Duration = Duration::from_millis(50);

/// A Zenoh session on which every agent of a placement answered: the step before anything of
/// the run exists (an unreachable endpoint or an unknown agent stops the run here).
pub struct Connected {
    session: zenoh::Session,
    placement: Placement,
    authenticated: bool,
}

/// Opens the session and checks that every agent `placement` names is there.
pub fn connect(placement: &Placement) -> Result<Connected, HostError> {
    let security = crate::net::Security::from_flags(placement.tls.as_deref(), placement.insecure)?;
    let session = crate::net::open_session(&[], &placement.connect, CONNECT_TIMEOUT, &security)?;
    let wanted: BTreeSet<&str> = placement.by_agent().into_keys().collect();
    let mut seen = BTreeSet::new();
    let until = Instant::now() + ASK_TIMEOUT;
    // Tokens travel with the connection's first messages: ask until every agent is seen.
    while Instant::now() < until && !wanted.iter().all(|w| seen.contains(*w)) {
        let replies = session
            .liveliness()
            .get(key::AGENTS)
            .timeout(Duration::from_millis(500))
            .wait()
            .map_err(zerr("ask for agents"))?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result()
                && let Some(name) = key::agent_name(sample.key_expr().as_str())
            {
                seen.insert(name.to_owned());
            }
        }
        if !wanted.iter().all(|w| seen.contains(*w)) {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    if let Some(missing) = wanted.iter().find(|w| !seen.contains(**w)) {
        return Err(HostError::UnknownAgent {
            name: (*missing).to_owned(),
            endpoints: placement.connect.join(", "),
            seen: if seen.is_empty() { "none".into() } else { seen.into_iter().collect::<Vec<_>>().join(", ") },
            after: ASK_TIMEOUT,
        });
    }
    Ok(Connected { session, placement: placement.clone(), authenticated: security.authenticated() })
}

/// An agent of the run, as it answered.
#[derive(Debug, Clone)]
pub struct RemoteAgent {
    /// Its name.
    pub name: String,
    /// Its host's name.
    pub host: String,
    /// (follower id, pid on its host).
    pub pids: Vec<(u32, u32)>,
    /// It serves without authentication (`muv agent --insecure`).
    pub insecure: bool,
}

/// What the bridge measured of one agent (shared by its two threads).
#[derive(Debug, Default)]
struct Traffic {
    to: (u64, u64),
    from: (u64, u64),
    // The sample last sent, when, and how many of its followers have yet to answer it.
    pending: Option<(u64, Instant, usize)>,
    live: usize,
    round_trips_us: Vec<f64>,
    late: u64,
}

/// What the up thread is told: an agent's message, or a death.
enum UpEvent {
    Answer { agent: usize, bytes: Vec<u8> },
    FollowerGone(u32),
    AgentGone(String),
}

/// The bridge of a running run: the session, the agents, the two threads.
pub struct Bridge {
    session: zenoh::Session,
    run: String,
    agents: Vec<RemoteAgent>,
    traffic: Arc<Mutex<Vec<Traffic>>>,
    quit: Arc<AtomicBool>,
    threads: Vec<JoinHandle<Result<(), Error>>>,
    // The links to the agents are mutual TLS.
    authenticated: bool,
    // Held for the run: their loss tells the agents the launcher is gone.
    _token: zenoh::liveliness::LivelinessToken,
    _listeners: Vec<zenoh::pubsub::Subscriber<()>>,
}

/// The settings of the run the agents need besides its directory.
pub struct RunRequest<'a> {
    /// The run's prefix on this host.
    pub run: &'a RunId,
    /// The run directory (its scenario.toml and vehicle.toml are sent).
    pub dir: &'a RunDir,
    /// The resolved scenario.
    pub scenario: &'a Scenario,
    /// The law of every follower.
    pub controller: ControllerKind,
    /// `--spin-us`.
    pub spin: Duration,
    /// Real time: the period of a sample, for the deadline misses per host (`None`: lockstep).
    pub sample_period: Option<Duration>,
}

impl Connected {
    /// Asks every agent to start its followers, then starts the bridge. A refusal (another
    /// scenario hash, an unknown follower) is [`HostError::Refused`]; the agents that did start
    /// end their followers when this session goes.
    pub fn start(self, req: &RunRequest) -> Result<Bridge, Error> {
        let Connected { session, placement, authenticated } = self;
        let run = req.run.name().to_owned();
        let token = session.liveliness().declare_token(key::launcher(&run)).wait().map_err(zerr("declare the run"))?;
        let read = |p: std::path::PathBuf| std::fs::read_to_string(&p).map_err(Error::io(&p));
        let (scenario_toml, vehicle_toml) = (read(req.dir.scenario())?, read(req.dir.vehicle())?);
        let hash = crate::runtime::config_hash(req.dir)?;
        let by_agent = placement.by_agent();
        let mut agents = Vec::new();
        for (name, followers) in &by_agent {
            let request = StartRequest {
                protocol: wire::PROTOCOL,
                run: run.clone(),
                scenario_toml: scenario_toml.clone(),
                vehicle_toml: vehicle_toml.clone(),
                hash,
                followers: followers.clone(),
                controller: req.controller,
                spin_us: req.spin.as_micros() as u64,
            };
            match request_start(&session, name, &request)? {
                Some(StartReply::Started { host, pids, insecure }) => {
                    agents.push(RemoteAgent { name: (*name).to_owned(), host, pids, insecure });
                }
                Some(StartReply::Refused(reason)) => {
                    return Err(HostError::Refused { agent: (*name).to_owned(), reason: reason.to_string() }.into());
                }
                None => {
                    let reason = format!("no answer to the start request within {ASK_TIMEOUT:?}");
                    return Err(HostError::Refused { agent: (*name).to_owned(), reason }.into());
                }
            }
        }
        let traffic: Vec<Traffic> =
            agents.iter().map(|a| Traffic { live: a.pids.len(), ..Traffic::default() }).collect();
        let traffic = Arc::new(Mutex::new(traffic));
        let quit = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel();
        let listeners = listen(&session, &run, &agents, &tx)?;
        let n = req.scenario.file.followers.len();
        let remote: Vec<(String, Vec<u32>)> =
            agents.iter().map(|a| (a.name.clone(), a.pids.iter().map(|(id, _)| *id).collect())).collect();
        let up = {
            let (run, traffic, quit, remote) = (req.run.clone(), traffic.clone(), quit.clone(), remote.clone());
            let period = req.sample_period;
            std::thread::Builder::new()
                .name("muv-bridge-up".into())
                .spawn(move || up_loop(&run, n, &remote, &rx, &traffic, &quit, period))
                .map_err(|source| Error::Spawn { role: "the bridge's up thread".into(), source })?
        };
        let feeds = agents
            .iter()
            .zip(&remote)
            .map(|(a, (_, ids))| Feed::new(&session, &run, &a.name, ids, req.scenario))
            .collect::<Result<Vec<_>, _>>()?;
        let down = {
            let (run, traffic, quit, scenario) = (req.run.clone(), traffic.clone(), quit.clone(), req.scenario.clone());
            std::thread::Builder::new()
                .name("muv-bridge-down".into())
                .spawn(move || down_loop(&run, &scenario, feeds, &traffic, &quit))
                .map_err(|source| Error::Spawn { role: "the bridge's down thread".into(), source })?
        };
        Ok(Bridge {
            session,
            run,
            agents,
            traffic,
            quit,
            threads: vec![up, down],
            authenticated,
            _token: token,
            _listeners: listeners,
        })
    }
}

/// Asks agent `agent` to start followers: its answer, `None` if it gave none within
/// [`ASK_TIMEOUT`].
pub fn request_start(
    session: &zenoh::Session,
    agent: &str,
    request: &StartRequest,
) -> Result<Option<StartReply>, HostError> {
    ask::<StartReply>(session, &key::start(agent), wire::encode(request)?, ASK_TIMEOUT, "start reply")
}

/// One query, one answer decoded (`None`: nobody answered in `timeout`).
fn ask<T: serde::de::DeserializeOwned>(
    session: &zenoh::Session,
    key: &str,
    payload: Vec<u8>,
    timeout: Duration,
    what: &str,
) -> Result<Option<T>, HostError> {
    let replies = session.get(key).payload(payload).timeout(timeout).wait().map_err(zerr(format!("ask {key}")))?;
    // The first answer is the one: an agent's name is one queryable.
    let Ok(reply) = replies.recv() else { return Ok(None) };
    match reply.result() {
        Ok(sample) => wire::decode(&sample.payload().to_bytes(), what).map(Some),
        Err(e) => Err(HostError::Protocol(format!("{key}: {}", String::from_utf8_lossy(&e.payload().to_bytes())))),
    }
}

/// The subscriptions of the up thread: every agent's answers, and the liveliness of the remote
/// followers and of the agents (a deletion is a death).
fn listen(
    session: &zenoh::Session,
    run: &str,
    agents: &[RemoteAgent],
    tx: &Sender<UpEvent>,
) -> Result<Vec<zenoh::pubsub::Subscriber<()>>, Error> {
    let mut out = Vec::new();
    for (i, a) in agents.iter().enumerate() {
        let tx = tx.clone();
        let sub = session
            .declare_subscriber(key::up(run, &a.name))
            .callback(move |s| {
                let _ = tx.send(UpEvent::Answer { agent: i, bytes: s.payload().to_bytes().into_owned() });
            })
            .wait()
            .map_err(zerr("subscribe to an agent"))?;
        out.push(sub);
    }
    let tx_f = tx.clone();
    let followers = session
        .liveliness()
        .declare_subscriber(key::followers(run))
        // With the tokens alive now: a deletion is delivered for a token the subscriber knows.
        .history(true)
        .callback(move |s| {
            if s.kind() == SampleKind::Delete
                && let Some(id) = key::follower_id(s.key_expr().as_str())
            {
                let _ = tx_f.send(UpEvent::FollowerGone(id));
            }
        })
        .wait()
        .map_err(zerr("watch the remote followers"))?;
    out.push(followers);
    let tx_a = tx.clone();
    let names: Vec<String> = agents.iter().map(|a| a.name.clone()).collect();
    let agents_sub = session
        .liveliness()
        .declare_subscriber(key::AGENTS)
        .history(true)
        .callback(move |s| {
            if s.kind() == SampleKind::Delete
                && let Some(name) = key::agent_name(s.key_expr().as_str())
                && names.iter().any(|n| n == name)
            {
                let _ = tx_a.send(UpEvent::AgentGone(name.to_owned()));
            }
        })
        .wait()
        .map_err(zerr("watch the agents"))?;
    out.push(agents_sub);
    Ok(out)
}

/// A remote follower in the run's domain: a node of its name with its thrust and step-done
/// publishers. Dropped when the follower dies, which the physics sees as that node's death.
struct Proxy {
    agent: usize,
    thrust: Pub<ThrustMsg>,
    done: Pub<StepDoneMsg>,
    _services: (ipc::PubSubService<ThrustMsg>, ipc::PubSubService<StepDoneMsg>),
    // Last: the ports above go before their node.
    _node: ipc::IpcNode,
}

impl Proxy {
    fn new(icfg: &iceoryx2::config::Config, agent: usize, id: u32, n: usize) -> Result<Self, Error> {
        let node = ipc::create_node(icfg, Role::Follower(id))?;
        let thrust_service = ipc::open_thrust(&node, id, n)?;
        let thrust = ipc::create_publisher(&node, &thrust_service, RECLAIM_TIMEOUT)?;
        let done_service = ipc::open_step_done(&node, n)?;
        let done = ipc::create_publisher(&node, &done_service, RECLAIM_TIMEOUT)?;
        Ok(Proxy { agent, thrust, done, _services: (thrust_service, done_service), _node: node })
    }

    /// What the follower did, in its order: the command, then the step-done, then the bump.
    fn forward(&self, up: &Up, page: &FutexPage) -> Result<(), Error> {
        for t in &up.thrusts {
            ipc::publish(&self.thrust, *t)?;
        }
        ipc::publish(&self.done, up.done)?;
        page.arrive()?;
        Ok(())
    }
}

fn up_loop(
    run: &RunId,
    n: usize,
    remote: &[(String, Vec<u32>)],
    rx: &Receiver<UpEvent>,
    traffic: &Mutex<Vec<Traffic>>,
    quit: &AtomicBool,
    period: Option<Duration>,
) -> Result<(), Error> {
    let icfg = run.config()?;
    let page = FutexPage::open(run)?;
    let mut proxies = BTreeMap::new();
    for (agent, (_, ids)) in remote.iter().enumerate() {
        for &id in ids {
            proxies.insert(id, Proxy::new(&icfg, agent, id, n)?);
        }
    }
    loop {
        match rx.recv_timeout(IDLE) {
            Ok(UpEvent::Answer { agent, bytes }) => {
                let up: Up = wire::decode(&bytes, "an agent's answer")?;
                let Some(proxy) = proxies.get(&up.done.id).filter(|p| p.agent == agent) else { continue };
                proxy.forward(&up, &page)?;
                let mut t = lock(traffic);
                let t = &mut t[agent];
                t.from.0 += 1;
                t.from.1 += bytes.len() as u64;
                answered(t, up.done.step, period);
            }
            Ok(UpEvent::FollowerGone(id)) => drop_proxy(&mut proxies, id, traffic),
            Ok(UpEvent::AgentGone(name)) => {
                // Its followers' tokens go with it; this covers a token deletion not seen.
                if let Some((_, ids)) = remote.iter().find(|(agent, _)| *agent == name) {
                    ids.iter().for_each(|id| drop_proxy(&mut proxies, *id, traffic));
                }
            }
            Err(RecvTimeoutError::Timeout) if quit.load(Ordering::SeqCst) => return Ok(()),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        }
    }
}

fn drop_proxy(proxies: &mut BTreeMap<u32, Proxy>, id: u32, traffic: &Mutex<Vec<Traffic>>) {
    if let Some(p) = proxies.remove(&id) {
        let mut t = lock(traffic);
        let t = &mut t[p.agent];
        t.live = t.live.saturating_sub(1);
        if let Some((_, _, left)) = t.pending.as_mut() {
            *left = left.saturating_sub(1);
        }
    }
}

/// Notes one follower's step-done of `step`: the last of its agent to answer closes the
/// agent's round trip for that sample.
fn answered(t: &mut Traffic, step: u64, period: Option<Duration>) {
    if step == HELLO_STEP {
        return;
    }
    if let Some((k, sent, left)) = t.pending.as_mut()
        && *k == step
    {
        *left = left.saturating_sub(1);
        if *left == 0 {
            let rt = sent.elapsed();
            t.round_trips_us.push(rt.as_secs_f64() * 1e6);
            if period.is_some_and(|p| rt > p) {
                t.late += 1;
            }
            t.pending = None;
        }
    }
}

fn lock(traffic: &Mutex<Vec<Traffic>>) -> std::sync::MutexGuard<'_, Vec<Traffic>> {
    traffic.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// What one agent is sent: the states its followers read, their deliveries and diagnoses.
struct Feed {
    publisher: zenoh::pubsub::Publisher<'static>,
    followers: Vec<u32>,
    states: Vec<u32>,
}

impl Feed {
    fn new(
        session: &zenoh::Session,
        run: &str,
        agent: &str,
        followers: &[u32],
        scenario: &Scenario,
    ) -> Result<Self, Error> {
        let publisher = crate::net::lockstep_publisher(session, key::down(run, agent))?;
        Ok(Feed { publisher, followers: followers.to_vec(), states: needed_states(scenario, followers) })
    }
}

/// The vehicles whose states the followers `ids` read: their own and their neighbours'.
pub fn needed_states(scenario: &Scenario, ids: &[u32]) -> Vec<u32> {
    let mut out = BTreeSet::new();
    for &id in ids {
        out.insert(id);
        if let Some(spec) = scenario.follower(id) {
            out.extend(spec.neighbours.iter().map(|nb| nb.id));
        }
    }
    out.into_iter().collect()
}

/// The down thread: forwards the run's control messages and, once all of a sample's states are
/// in, the sample to every agent, until `quit` or the physics' page is gone.
fn down_loop(
    run: &RunId,
    scenario: &Scenario,
    feeds: Vec<Feed>,
    traffic: &Mutex<Vec<Traffic>>,
    quit: &AtomicBool,
) -> Result<(), Error> {
    let mut ports = DownPorts::open(run, scenario, &feeds)?;
    let mut seen = ports.page.seen();
    let mut got = DownState::default();
    // Looked at before the first wait and after every wait, announced or not: the physics may
    // have announced a sample before this thread took `seen` (it starts once every hello is
    // in, and the hellos of remote followers come through the other thread), and a sample
    // missed here would never be answered.
    let mut woke = ipc::Announced::default();
    while !quit.load(Ordering::SeqCst) {
        ports.forward_control(&feeds, traffic, &mut got)?;
        ports.receive(&mut got)?;
        ports.send_sample(&feeds, traffic, &mut got)?;
        if woke.gone {
            break;
        }
        woke = match ports.page.wait_announced(&mut seen, IDLE, Duration::ZERO) {
            Err(ipc::IpcError::Interrupted) => ipc::Announced::default(),
            other => other?,
        };
    }
    Ok(())
}

/// The down thread's side of the run's domain, on a node of the bridge's role: the subscribers
/// of the states the agents' followers read (each with the last state it got), of the remote
/// followers' deliveries and diagnoses, of the control service, and the futex page. Dropped in
/// this order: the services first, the node last.
struct DownPorts {
    _services: ipc::Services,
    page: FutexPage,
    control: Sub<ControlMsg>,
    _control_service: ipc::PubSubService<ControlMsg>,
    diagnoses: Vec<(u32, Sub<DiagnosisMsg>)>,
    deliveries: Vec<(u32, Sub<DeliveryMsg>)>,
    // The fleet's states, the newest sample of them, and the followers' ids (where each is in it).
    fleet: Sub<[StateMsg]>,
    latest: Option<Vec<StateMsg>>,
    ids: Vec<u32>,
    _node: ipc::IpcNode,
}

/// What the down thread has forwarded (the last control message and sample) and received for
/// the next sample (the remote followers' deliveries and diagnoses).
#[derive(Default)]
struct DownState {
    last_step: Option<u64>,
    last_control: Option<ControlMsg>,
    deliveries: Vec<(u32, DeliveryMsg)>,
    diagnoses: Vec<DiagnosisMsg>,
}

impl DownPorts {
    /// Opens the subscriptions `feeds` need: the deliveries only on links that are not ideal,
    /// the diagnoses only for fault-aware followers with thruster faults to be told of.
    fn open(run: &RunId, scenario: &Scenario, feeds: &[Feed]) -> Result<Self, Error> {
        let icfg = run.config()?;
        let node = ipc::create_node(&icfg, Role::Bridge)?;
        let n = scenario.file.followers.len();
        let mut services = ipc::Services::default();
        let fleet_service = ipc::open_fleet_state(&node, n)?;
        let fleet = ipc::create_subscriber(&node, &fleet_service, RECLAIM_TIMEOUT)?;
        services.fleet = Some(fleet_service);
        let remote: Vec<u32> = feeds.iter().flat_map(|f| f.followers.iter().copied()).collect();
        let mut deliveries: Vec<(u32, Sub<DeliveryMsg>)> = Vec::new();
        if !scenario.network().is_ideal() {
            for &id in &remote {
                let neighbours = scenario.follower(id).map_or(0, |s| s.neighbours.len());
                let service = ipc::open_delivery(&node, id, n, neighbours)?;
                deliveries.push((id, ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?));
                services.deliveries.push(service);
            }
        }
        let mut diagnoses: Vec<(u32, Sub<DiagnosisMsg>)> = Vec::new();
        if scenario.file.controller.fault_aware && !scenario.file.thruster_faults.is_empty() {
            for &id in &remote {
                let service = ipc::open_diagnosis(&node, id, n)?;
                diagnoses.push((id, ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?));
                services.diagnoses.push(service);
            }
        }
        let control_service = ipc::open_control(&node, n)?;
        let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT)?;
        let page = FutexPage::open(run)?;
        Ok(DownPorts {
            _services: services,
            page,
            control,
            _control_service: control_service,
            diagnoses,
            deliveries,
            fleet,
            latest: None,
            ids: scenario.follower_ids(),
            _node: node,
        })
    }

    /// Sends every agent the run's latest control message, if it is a new one.
    fn forward_control(&self, feeds: &[Feed], traffic: &Mutex<Vec<Traffic>>, got: &mut DownState) -> Result<(), Error> {
        if let Some(msg) = ipc::receive_latest::<ControlMsg>(&self.control)?
            && got.last_control != Some(msg)
        {
            got.last_control = Some(msg);
            for (i, f) in feeds.iter().enumerate() {
                send(f, i, &Down::Control(msg), traffic, None)?;
            }
        }
        Ok(())
    }

    /// Takes in what came: the latest state of every vehicle, every delivery and diagnosis.
    fn receive(&mut self, got: &mut DownState) -> Result<(), Error> {
        while let Some(s) = self.fleet.receive().map_err(crate::runtime::receive_err("state"))? {
            self.latest = Some(s.to_vec());
        }
        for (id, sub) in &self.deliveries {
            while let Some(d) = sub.receive().map_err(crate::runtime::receive_err("delivery"))? {
                got.deliveries.push((*id, *d));
            }
        }
        for (_, sub) in &self.diagnoses {
            while let Some(d) = sub.receive().map_err(crate::runtime::receive_err("diagnosis"))? {
                got.diagnoses.push(*d);
            }
        }
        Ok(())
    }

    /// Sends every agent the sample its followers need, with the deliveries and diagnoses
    /// received for them, if it was not sent already (a fleet sample holds all of a sample's
    /// states at once).
    fn send_sample(&self, feeds: &[Feed], traffic: &Mutex<Vec<Traffic>>, got: &mut DownState) -> Result<(), Error> {
        let Some(states) = &self.latest else { return Ok(()) };
        let Some(step) = states.first().map(|s| s.step) else { return Ok(()) };
        if got.last_step.is_none_or(|l| l < step) {
            got.last_step = Some(step);
            let of =
                |id: &u32| crate::runtime::follower::fleet_index(&self.ids, *id).and_then(|i| states.get(i)).copied();
            for (i, f) in feeds.iter().enumerate() {
                let msg = Down::Sample {
                    step,
                    states: f.states.iter().filter_map(of).collect(),
                    deliveries: got.deliveries.iter().filter(|(id, _)| f.followers.contains(id)).copied().collect(),
                    diagnoses: got.diagnoses.iter().filter(|d| f.followers.contains(&d.id)).copied().collect(),
                };
                send(f, i, &msg, traffic, Some(step))?;
            }
            got.deliveries.clear();
            got.diagnoses.clear();
        }
        Ok(())
    }
}

fn send(f: &Feed, agent: usize, msg: &Down, traffic: &Mutex<Vec<Traffic>>, step: Option<u64>) -> Result<(), Error> {
    let bytes = wire::encode(msg)?;
    let len = bytes.len() as u64;
    {
        // Before the put: an answer can come back before `put` returns.
        let mut t = lock(traffic);
        let t = &mut t[agent];
        t.to.0 += 1;
        t.to.1 += len;
        if let Some(k) = step
            && t.live > 0
        {
            t.pending = Some((k, Instant::now(), t.live));
        }
    }
    f.publisher.put(bytes).wait().map_err(zerr("send a sample to an agent"))?;
    Ok(())
}

impl Bridge {
    /// The agents, with their hosts and pids (for processes.json).
    pub fn agents(&self) -> &[RemoteAgent] {
        &self.agents
    }

    /// Ends the bridge after the physics ended: fetches every agent's recordings into the run
    /// directory, stops the threads and says what crossed hosts, and which agents handed back
    /// nothing and why (agent name → reason: an agent that is gone leaves no recording here,
    /// and the report says so of each of its followers).
    pub fn finish(self, run_dir: &RunDir) -> Result<(Vec<HostReport>, BTreeMap<String, String>), Error> {
        let mut unanswered = BTreeMap::new();
        for a in &self.agents {
            let answer =
                ask::<Finished>(&self.session, &key::finish(&self.run, &a.name), Vec::new(), FINISH_TIMEOUT, "finish");
            let why = match answer {
                Ok(Some(Finished::Files { recordings, logs })) => {
                    let ours = |id: u32| a.pids.iter().any(|(f, _)| *f == id);
                    for (id, bytes) in recordings.into_iter().filter(|(id, _)| ours(*id)) {
                        // Whole or not at all: a temporary renamed over it.
                        crate::output::atomic::write(&run_dir.follower_bin(id), &bytes)?;
                    }
                    for (id, bytes) in logs.into_iter().filter(|(id, _)| ours(*id)) {
                        crate::output::atomic::write(&run_dir.follower_log(id), &bytes)?;
                    }
                    continue;
                }
                Ok(Some(Finished::Unknown(why))) => why,
                Ok(None) => "it did not answer at the end of the run (gone?)".to_owned(),
                Err(e) => e.to_string(),
            };
            unanswered.insert(a.name.clone(), why);
        }
        self.quit.store(true, Ordering::SeqCst);
        let (mut failed, mut panicked) = (None, None);
        for t in self.threads {
            match t.join() {
                Ok(Err(e)) => failed = failed.or(Some(e)),
                Ok(Ok(())) => {}
                Err(panic) => panicked = panicked.or(Some(panic)),
            }
        }
        // A thread's panic is a bug of muv: it stays a panic (once every thread is joined),
        // never an error the user would look for in their input.
        if let Some(panic) = panicked {
            std::panic::resume_unwind(panic);
        }
        if let Some(e) = failed {
            return Err(e);
        }
        let mut traffic = lock(&self.traffic);
        let hosts = self
            .agents
            .iter()
            .zip(traffic.iter_mut())
            .map(|(a, t)| HostReport {
                agent: a.name.clone(),
                host: a.host.clone(),
                followers: a.pids.iter().map(|(id, _)| *id).collect(),
                messages_to: t.to.0,
                bytes_to: t.to.1,
                messages_from: t.from.0,
                bytes_from: t.from.1,
                round_trip_us: crate::runtime::percentiles(&mut t.round_trips_us),
                deadline_misses: t.late,
                authenticated: self.authenticated,
                encrypted: self.authenticated,
                agent_insecure: a.insecure,
            })
            .collect();
        Ok((hosts, unanswered))
    }
}
