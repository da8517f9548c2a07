//! The live view itself: the server, the monitor's subscriptions to the states, and what it
//! makes of them.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::FoxgloveConfig;
use crate::error::{Error, FoxgloveError};
use crate::fleet::scenario::Scenario;
use crate::ipc::{self, IpcNode, RECLAIM_TIMEOUT, StateMsg, Sub};
use crate::output::channels::{self, FaultLine, FollowerStats, Out, Scene, Schema, Sink, Trail, step_ns};
use crate::output::gather::StallMeter;
use crate::output::record::{EventRow, Tail};
use crate::output::run_dir::RunDir;
use crate::paper::control::FollowerSample;
use crate::paper::control::{Edge, NeighbourState, consensus};

/// The live server as a [`Sink`]: a raw JSON channel per topic on the server's context.
struct LiveSink {
    context: Arc<foxglove::Context>,
    channels: Vec<Arc<foxglove::RawChannel>>,
}

impl Sink for LiveSink {
    type Channel = usize;

    fn channel(&mut self, topic: &str, schema: &Schema) -> Result<usize, String> {
        let channel = self
            .context
            .channel_builder(topic)
            .message_encoding("json")
            .schema(foxglove::Schema::new(schema.name, "jsonschema", schema.data.clone()))
            .build_raw()
            .map_err(|e| e.to_string())?;
        self.channels.push(channel);
        Ok(self.channels.len() - 1)
    }

    fn message(&mut self, channel: usize, stamp: u64, msg: &[u8]) -> Result<(), String> {
        if let Some(c) = self.channels.get(channel) {
            // Never blocks: each client's queue drops what it cannot take.
            c.log_with_meta(msg, foxglove::PartialMetadata { log_time: Some(stamp) });
        }
        Ok(())
    }
}

/// How often the transform is sent again (a viewer that connects late still gets it) and the
/// scene drawn at most, wall time.
const TF_EVERY: Duration = Duration::from_secs(1);
const SCENE_EVERY: Duration = Duration::from_millis(100);
/// How long the server stays up after the run's last message, wall time.
const LAST_WORDS: Duration = Duration::from_millis(200);
/// Samples kept while waiting for a follower's neighbours' states of the same sample.
const WINDOW: usize = 8;

/// The live view of a run, inside the monitor process.
pub struct LiveView {
    out: Out<LiveSink>,
    server: Option<foxglove::WebSocketServerHandle>,
    fleet: Sub<[StateMsg]>,
    dt: f64,
    wrap: bool,
    edges: Vec<(u32, u32)>,
    follower_edges: BTreeMap<u32, Vec<Edge>>,
    // Each follower's transmissions so far (samples, ascending), and how many of the monitor's
    // events are already in them.
    events: BTreeMap<u32, Vec<u64>>,
    seen_events: usize,
    // The last samples' states, per sample and vehicle.
    window: BTreeMap<u64, BTreeMap<u32, StateMsg>>,
    latest: BTreeMap<u32, StateMsg>,
    // Planned faults (sample, line), in order, and how many are logged.
    planned: Vec<(u64, FaultLine)>,
    logged: usize,
    // Planned kills and restarts (sample, follower, killed): a follower found dead while the
    // last of its own before that sample is a kill is no death.
    plan: Vec<(u64, u32, bool)>,
    trail: Trail,
    fired: BTreeSet<u32>,
    last_tf: Option<Instant>,
    last_scene: Instant,
    // The followers' logs as they are written (this host's), each with its stall meter and the
    // stalls of it already logged.
    logs: Vec<(Tail<FollowerSample>, StallMeter, usize)>,
    // With links that are not ideal: per edge (i, j), the send sample of the newest state
    // delivered to i from j (none yet: the state of t = 0 the receiver starts with).
    held: Option<BTreeMap<(u32, u32), u64>>,
}

impl LiveView {
    /// Starts the server on `cfg`'s address and subscribes to every vehicle's state. `dir`: the
    /// run's directory when the view is its monitor's (it then reads the followers' logs as
    /// they grow, for stalls, and is told the links' deliveries); `None` for a replay.
    pub fn start(
        cfg: &FoxgloveConfig,
        scenario: &Scenario,
        node: &IpcNode,
        services: &mut ipc::Services,
        dir: Option<&RunDir>,
    ) -> Result<Self, Error> {
        let n = scenario.file.followers.len();
        let service = ipc::open_fleet_state(node, n)?;
        let fleet = ipc::create_subscriber(node, &service, RECLAIM_TIMEOUT)?;
        services.fleet = Some(service);
        let dt = scenario.dt();
        let context = foxglove::Context::new();
        let info: std::collections::HashMap<String, String> =
            channels::metadata(&scenario.file.scenario.name, cfg.controller.name(), dt).into_iter().collect();
        let address = format!("{}:{}", cfg.host, cfg.port);
        let server = foxglove::WebSocketServer::new()
            .name("muv")
            .bind(cfg.host.clone(), cfg.port)
            .server_info(info)
            .context(&context)
            .start_blocking()
            .map_err(|e| FoxgloveError::Bind { address, reason: e.to_string() })?;
        eprintln!("foxglove: ws://{}:{} (subprotocol foxglove.sdk.v1)", cfg.host, server.port());
        let mut planned: Vec<(u64, FaultLine)> = Vec::new();
        let mut plan = Vec::new();
        for (kind, list) in [("kill", &cfg.kills), ("restart", &cfg.restarts)] {
            for f in list {
                planned.push((f.step(dt), FaultLine::new(kind, f.id, f.step(dt) as f64 * dt)));
                plan.push((f.step(dt), f.id, kind == "kill"));
            }
        }
        plan.sort_unstable();
        for f in &scenario.file.thruster_faults {
            let step = (f.at_s / dt).round() as u64;
            planned.push((step, FaultLine::new("thruster", f.follower, step as f64 * dt)));
        }
        for f in &cfg.recorded {
            planned.push(((f.at_s / dt).round() as u64, FaultLine::of(f)));
        }
        if let Some(d) = &cfg.diverged {
            planned.push((d.step, FaultLine::divergence(d)));
        }
        planned.sort_by(|a, b| a.0.cmp(&b.0).then_with(|| a.1.text.cmp(&b.1.text)));
        let mut out = Out::new(LiveSink { context, channels: Vec::new() });
        out.open_all(&scenario.follower_ids()).map_err(server_err)?;
        let follower_edges = scenario.file.followers.iter().map(|f| (f.id, scenario.edges(f))).collect();
        Ok(LiveView {
            out,
            server: Some(server),
            fleet,
            dt,
            wrap: scenario.control_params(cfg.controller).controller.wrap_angles,
            edges: channels::edges(scenario),
            follower_edges,
            events: BTreeMap::new(),
            seen_events: 0,
            window: BTreeMap::new(),
            latest: BTreeMap::new(),
            planned,
            logged: 0,
            plan,
            trail: Trail::default(),
            fired: BTreeSet::new(),
            last_tf: None,
            last_scene: Instant::now(),
            logs: match dir.filter(|_| cfg.stall_samples > 0) {
                Some(dir) => scenario
                    .follower_ids()
                    .into_iter()
                    .map(|id| (Tail::new(&dir.follower_bin(id)), StallMeter::new(id, dt, cfg.stall_samples), 0))
                    .collect(),
                None => Vec::new(),
            },
            // The monitor of a run reads its deliveries; a replay has none to read.
            held: (dir.is_some() && !scenario.network().is_ideal()).then(BTreeMap::new),
        })
    }

    /// A packet delivered to follower `to` from `from`, sent at sample `sent` (the monitor
    /// reads every delivery): the age its edge is drawn with.
    pub fn delivered(&mut self, to: u32, from: u32, sent: u64) {
        if let Some(held) = &mut self.held {
            let newest = held.entry((to, from)).or_insert(0);
            *newest = (*newest).max(sent);
        }
    }

    /// The stalls the followers' logs show since the last look, each logged at its start.
    fn stalls(&mut self) -> Result<(), Error> {
        let mut found = Vec::new();
        for (tail, meter, logged) in &mut self.logs {
            for s in tail.poll()? {
                meter.push(&s);
            }
            found.extend(meter.found()[*logged..].iter().cloned());
            *logged = meter.found().len();
        }
        for f in found {
            self.out.log(&FaultLine::of(&f), channels::seconds_ns(f.at_s)).map_err(server_err)?;
        }
        Ok(())
    }

    /// The run is over: what the physics said of its end (`physics.json`) — a divergence, a
    /// follower that hung — logged at its time, and the stalls found last.
    pub fn ended(&mut self, physics: Option<&crate::runtime::PhysicsSummary>) -> Result<(), Error> {
        self.stalls()?;
        let Some(p) = physics else { return Ok(()) };
        for f in p.faults.iter().filter(|f| f.kind == crate::output::report::FaultKind::Hang) {
            self.out.log(&FaultLine::of(f), channels::seconds_ns(f.at_s)).map_err(server_err)?;
        }
        if let Some(d) = &p.diverged {
            self.out.log(&FaultLine::divergence(d), channels::seconds_ns(d.at_s)).map_err(server_err)?;
        }
        Ok(())
    }

    /// Reads the states queued since the last poll and serves their poses; call before the
    /// monitor drains the thrust queues, then [`LiveView::publish`].
    pub fn receive(&mut self) -> Result<(), Error> {
        if self.last_tf.is_none_or(|t| t.elapsed() >= TF_EVERY) {
            let stamp = self.latest.get(&0).map_or(0, |s| step_ns(s.step, self.dt));
            self.out.transform(stamp).map_err(server_err)?;
            self.last_tf = Some(Instant::now());
        }
        let mut received = Vec::new();
        while let Some(sample) = self.fleet.receive().map_err(crate::runtime::receive_err("state"))? {
            received.extend_from_slice(&sample);
        }
        for s in received {
            {
                self.out.pose(s.id, &s.eta, step_ns(s.step, self.dt)).map_err(server_err)?;
                self.alive_changed(&s)?;
                if s.id == 0 {
                    self.trail.push(s.t, [s.eta[0], s.eta[1], s.eta[2]]);
                }
                self.latest.insert(s.id, s);
                self.window.entry(s.step).or_default().insert(s.id, s);
            }
        }
        Ok(())
    }

    /// After the thrust queues are drained (`events`: every command the monitor has seen): the
    /// plot topics of the samples now complete, the faults due, the scene when due.
    pub fn publish(&mut self, events: &[EventRow]) -> Result<(), Error> {
        for e in events.get(self.seen_events..).unwrap_or_default() {
            self.events.entry(e.follower).or_default().push(e.step);
            self.fired.insert(e.follower);
        }
        self.seen_events = events.len();
        let Some(&newest) = self.window.keys().next_back() else { return Ok(()) };
        // A sample's commands are all queued once a later sample's states are out.
        let done: Vec<u64> = self.window.range(..newest).map(|(k, _)| *k).collect();
        for step in done {
            if let Some(states) = self.window.remove(&step) {
                self.stats(step, &states)?;
            }
        }
        while self.window.len() > WINDOW {
            self.window.pop_first();
        }
        while let Some((step, line)) = self.planned.get(self.logged).filter(|(s, _)| *s <= newest) {
            let (stamp, line) = (step_ns(*step, self.dt), line.clone());
            self.out.log(&line, stamp).map_err(server_err)?;
            self.logged += 1;
        }
        if self.last_scene.elapsed() >= SCENE_EVERY {
            self.stalls()?;
            self.scene()?;
        }
        Ok(())
    }

    /// A follower found dead that no planned kill explains is a death.
    fn alive_changed(&mut self, s: &StateMsg) -> Result<(), Error> {
        let was = self.latest.get(&s.id).is_none_or(|p| p.is_alive());
        if s.id != 0 && was && !s.is_alive() {
            let killed = self.plan.iter().rfind(|(k, id, _)| *id == s.id && *k <= s.step).is_some_and(|p| p.2);
            if !killed {
                self.out.log(&FaultLine::new("death", s.id, s.t), step_ns(s.step, self.dt)).map_err(server_err)?;
            }
        }
        Ok(())
    }

    /// The plot topic of each live follower whose neighbours' states of `step` are all here.
    fn stats(&mut self, step: u64, states: &BTreeMap<u32, StateMsg>) -> Result<(), Error> {
        for (id, edges) in &self.follower_edges {
            let Some(me) = states.get(id).filter(|s| s.is_alive()) else { continue };
            let neighbours: Option<Vec<NeighbourState>> = edges
                .iter()
                .map(|e| {
                    states.get(&e.neighbour).map(|s| NeighbourState {
                        eta: s.eta.into(),
                        eta_dot: s.eta_dot.into(),
                        alive: s.is_alive(),
                    })
                })
                .collect();
            let Some(neighbours) = neighbours else { continue };
            let Some(c) = consensus(&me.eta.into(), edges, &neighbours, self.wrap) else { continue };
            let eta_tilde: [f64; 6] = c.eta_tilde.into();
            let steps = self.events.get(id).map_or(&[][..], Vec::as_slice);
            let stats = FollowerStats::at(step, self.dt, &eta_tilde, steps);
            self.out.stats(*id, &stats, step_ns(step, self.dt)).map_err(server_err)?;
        }
        Ok(())
    }

    /// The fleet as it is now, with a pulse on the followers that transmitted since the last.
    fn scene(&mut self) -> Result<(), Error> {
        let Some(step) = self.latest.get(&0).map(|s| s.step) else { return Ok(()) };
        let scene = Scene {
            vehicles: self.latest.values().map(|s| (s.id, s.eta, s.is_alive())).collect(),
            edges: &self.edges,
            path: self.trail.points(),
            fired: std::mem::take(&mut self.fired).into_iter().collect(),
            ages: self.held.as_ref().map(|held| {
                let age = |e: &(u32, u32)| step.saturating_sub(held.get(e).copied().unwrap_or(0)) as f64 * self.dt;
                self.edges.iter().map(age).collect()
            }),
        };
        self.out.scene(&scene, step_ns(step, self.dt)).map_err(server_err)?;
        self.last_scene = Instant::now();
        Ok(())
    }

    /// The newest sample whose leader state the view has read.
    pub fn step(&self) -> Option<u64> {
        self.latest.get(&0).map(|s| s.step)
    }

    /// Stops the server (its clients are told the connection closes), after `LAST_WORDS`: the
    /// SDK sends from a queue per client and has no flush, and the run's last lines (its
    /// divergence, the stalls found last) are logged just before.
    pub fn stop(&mut self) {
        if let Some(server) = self.server.take() {
            std::thread::sleep(LAST_WORDS);
            server.stop().wait_blocking();
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.stop();
    }
}

fn server_err(reason: String) -> Error {
    FoxgloveError::Serve { reason }.into()
}

/// `muv replay --live --foxglove`: watches the playback under `run` on a node of its own, as
/// the monitor watches a run (the states, every follower's commands), and serves it until the
/// playback's stop or `done`; then removes the playback's files if nobody else holds them.
pub fn watch(
    cfg: &FoxgloveConfig,
    scenario: &Scenario,
    run: &ipc::RunId,
    done: &std::sync::atomic::AtomicBool,
) -> Result<(), Error> {
    let served = (|| {
        let node = ipc::create_node(&run.config()?, ipc::Role::Monitor)?;
        let n = scenario.file.followers.len();
        let mut services = ipc::Services::default();
        let mut view = LiveView::start(cfg, scenario, &node, &mut services, None)?;
        let mut thrust = Vec::with_capacity(n);
        for id in scenario.follower_ids() {
            let service = ipc::open_thrust(&node, id, n)?;
            thrust.push(ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?);
            services.thrust.push(service);
        }
        let control_service = ipc::open_control(&node, n)?;
        let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT)?;
        let mut events: Vec<EventRow> = Vec::new();
        loop {
            std::thread::sleep(crate::runtime::monitor::POLL);
            view.receive()?;
            for sub in &thrust {
                while let Some(m) = sub.receive().map_err(crate::runtime::receive_err("thrust"))? {
                    events.push(EventRow { step: m.step, follower: m.id, seq: m.seq });
                }
            }
            view.publish(&events)?;
            let stopped = matches!(ipc::receive_latest(&control)?, Some(m) if m.kind() == Some(ipc::ControlKind::Stop));
            if stopped || done.load(std::sync::atomic::Ordering::SeqCst) {
                break;
            }
        }
        // The ports before their services and node.
        drop((view, thrust, control));
        drop((services, control_service, node));
        Ok::<(), Error>(())
    })();
    match ipc::remove_run_files(run.prefix()) {
        Ok(_) | Err(ipc::IpcError::RunStillAlive { .. }) => {}
        Err(e) => return Err(e.into()),
    }
    served
}
