//! `muv-monitor`: subscribes to every thrust service and counts what really crossed shared
//! memory — messages and bytes per service and per follower — and proves with the sequence
//! numbers that it missed none; with links that are not ideal, also every delivery service
//! (`link/to/<id>`), counting the packets that arrived per edge from the real messages.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::ipc::{self, ControlKind, ControlMsg, DeliveryMsg, RECLAIM_TIMEOUT, Role, Sub, ThrustMsg};
use crate::output::record::{EventRow, write_bin};
use crate::output::report::MessageCount;
use crate::output::run_dir::RunDir;
use crate::runtime::lifecycle::Process;
use crate::runtime::process::{ProcessRole, RoleConfig};
use crate::runtime::{self, DeliveredCount, Flow, MonitorSummary};

/// How often the monitor drains the thrust queues.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(5);

/// A validated `muv-monitor` request: its role's configuration (`roles/monitor.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MonitorConfig {
    /// The run directory (receives events.bin and monitor.json).
    pub dir: RunDir,
    /// Print a live table of the counts about once a second (real-time runs on a terminal).
    pub live: bool,
    /// Serve the run to Foxglove (`--foxglove`; the `foxglove` feature).
    #[serde(default)]
    pub foxglove: Option<crate::runtime::foxglove::FoxgloveConfig>,
}

impl RoleConfig for MonitorConfig {
    const ROLE: ProcessRole = ProcessRole::Monitor;

    fn file(&self) -> PathBuf {
        self.dir.monitor_config()
    }
}

/// How often the live table is redrawn.
pub const LIVE_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// The live table: per follower, messages so far, their rate over the last refresh, and the
/// savings against one message per sample so far.
fn live_table(counter: &Counter, previous: &BTreeMap<u32, u64>, step: u64, dt: f64, elapsed_s: f64) -> String {
    let mut s = format!("muv-monitor  t = {:7.2} s  sample {step}\n", step as f64 * dt);
    s += "follower  messages   msg/s  savings %  seq gaps\n";
    for (id, c) in &counter.summary.followers {
        let rate = (c.count - previous.get(id).copied().unwrap_or(0)) as f64 / elapsed_s.max(1e-9);
        let savings = if step > 0 { 100.0 * (1.0 - c.count as f64 / (step + 1) as f64) } else { 0.0 };
        s += &format!("{id:>8}  {:>8}  {rate:>6.1}  {savings:>9.2}  {:>8}\n", c.count, counter.summary.sequence_gaps);
    }
    s
}

struct Counter {
    summary: MonitorSummary,
    last_seq: BTreeMap<u32, u64>,
    events: Vec<EventRow>,
}

impl Counter {
    fn count(&mut self, msg: &ThrustMsg) {
        let c = self.summary.followers.entry(msg.id).or_default();
        c.count += 1;
        c.bytes += ThrustMsg::SIZE as u64;
        let last = self.last_seq.entry(msg.id).or_insert(0);
        // A restarted follower numbers its commands from 1 again.
        if msg.seq == 1 {
            *last = 0;
        }
        if msg.seq > *last + 1 {
            self.summary.sequence_gaps += msg.seq - *last - 1;
        }
        *last = msg.seq.max(*last);
        self.events.push(EventRow { step: msg.step, follower: msg.id, seq: msg.seq });
    }

    fn drain(&mut self, subs: &[Sub<ThrustMsg>]) -> Result<(), Error> {
        for sub in subs {
            while let Some(sample) = sub.receive().map_err(runtime::receive_err("thrust"))? {
                self.count(&sample);
            }
        }
        Ok(())
    }
}

/// The packets delivered to one follower, counted per sender.
struct Deliveries {
    to: u32,
    sub: Sub<DeliveryMsg>,
    // Per sender id: packets seen.
    from: BTreeMap<u32, u64>,
    last_seq: u64,
    // Per sender id: the send sample of the newest packet seen (the live view's edge ages).
    newest: BTreeMap<u32, u64>,
}

impl Deliveries {
    /// Counts what is queued; a `seq` skipped is a packet the buffer lost before it was read.
    fn drain(&mut self, gaps: &mut u64) -> Result<(), Error> {
        while let Some(sample) = self.sub.receive().map_err(runtime::receive_err("delivery"))? {
            *self.from.entry(sample.id).or_insert(0) += 1;
            let newest = self.newest.entry(sample.id).or_insert(0);
            *newest = (*newest).max(sample.sent);
            *gaps += sample.seq.saturating_sub(self.last_seq + 1);
            self.last_seq = self.last_seq.max(sample.seq);
        }
        Ok(())
    }
}

/// The monitor process of a run, as a [`Process`]: [`Process::start`] subscribes to every
/// thrust service, [`Process::step`] is one poll, [`Process::stop`] writes `events.bin` and
/// `monitor.json`.
///
/// A signal (Ctrl-C reaches every process of the terminal's group) does not stop this process:
/// the physics decides when the run stops and says so, so that no log is cut short. The binary
/// installs a handler that only records it.
pub struct MonitorProcess {
    live: bool,
    dir: RunDir,
    dt: f64,
    icfg: iceoryx2::config::Config,
    counter: Counter,
    subs: Vec<Sub<ThrustMsg>>,
    deliveries: Vec<Deliveries>,
    control: Sub<ControlMsg>,
    // The leader's state, for the live table; the live view reads it instead when it runs.
    clock: Option<Sub<[ipc::StateMsg]>>,
    #[cfg(feature = "foxglove")]
    view: Option<crate::runtime::foxglove::LiveView>,
    // The live table: the sample shown, the lines drawn, when, and the counts then.
    step: u64,
    drawn_lines: usize,
    last_draw: Instant,
    previous: BTreeMap<u32, u64>,
    // The physics has said start: from then on its absence is its death.
    started: bool,
    last_check: Instant,
    // Kept alive for the run: dropping a port factory closes the service.
    _services: ipc::Services,
    // Last: the ports above go before their node.
    _node: ipc::IpcNode,
}

/// The monitor counts until the physics says the run is over, or is gone: a stop does not end it.
impl Process for MonitorProcess {
    type Config = MonitorConfig;
    type Ending = ();
    type Summary = MonitorSummary;
    type Error = Error;

    /// Joins the run: a subscriber on every follower's thrust service, the control service and
    /// the leader's state (the live table's clock).
    fn start(cfg: MonitorConfig, _stop: &AtomicBool) -> Result<Self, Error> {
        MonitorProcess::join(&cfg)
    }

    /// One poll: sleeps [`POLL`], drains the thrust queues, reads the control service, redraws
    /// the live table when due and now and then asks whether the physics is alive.
    /// [`Flow::Done`]: the physics said stop, or is gone.
    fn step(&mut self, _stop: &AtomicBool) -> Result<Flow, Error> {
        self.poll()
    }

    /// Once the run is over: drains what is still queued, then writes `events.bin` and
    /// `monitor.json`.
    fn stop(self, ended: Result<(), Error>) -> Result<MonitorSummary, Error> {
        ended?;
        self.finish()
    }
}

impl MonitorProcess {
    /// [`Process::start`].
    fn join(cfg: &MonitorConfig) -> Result<Self, Error> {
        runtime::quiet_iceoryx2_logs();
        let scenario = runtime::load_run_scenario(&cfg.dir)?;
        let n = scenario.file.followers.len();
        let run = runtime::run_from_env()?;
        let icfg = run.config()?;
        let node = ipc::create_node(&icfg, Role::Monitor)?;
        let mut services = ipc::Services::default();
        let mut subs = Vec::new();
        let mut counter = Counter { summary: MonitorSummary::default(), last_seq: BTreeMap::new(), events: Vec::new() };
        // Before the thrust services: the physics starts once the monitor is on those, and by
        // then it is on these too.
        let mut deliveries = Vec::new();
        #[cfg(not(feature = "foxglove"))]
        if cfg.foxglove.is_some() {
            return Err(crate::error::FoxgloveError::NoFeature.into());
        }
        // Also before the thrust services, for the same reason: the live view's states.
        #[cfg(feature = "foxglove")]
        let view = match &cfg.foxglove {
            Some(f) => {
                Some(crate::runtime::foxglove::LiveView::start(f, &scenario, &node, &mut services, Some(&cfg.dir))?)
            }
            None => None,
        };
        if !scenario.network().is_ideal() {
            for f in &scenario.file.followers {
                let service = ipc::open_delivery(&node, f.id, n, f.neighbours.len())?;
                let sub = ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?;
                services.deliveries.push(service);
                let from = f.neighbours.iter().map(|nb| (nb.id, 0)).collect();
                deliveries.push(Deliveries { to: f.id, sub, from, last_seq: 0, newest: BTreeMap::new() });
            }
        }
        for id in scenario.follower_ids() {
            let service = ipc::open_thrust(&node, id, n)?;
            subs.push(ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT)?);
            services.thrust.push(service);
            counter.summary.followers.insert(id, MessageCount::default());
        }
        let control_service = ipc::open_control(&node, n)?;
        let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT)?;
        services.control = Some(control_service);
        // The fleet's states tell the live table which sample the run is at.
        // (The live view subscribes to them itself: a second subscriber here would take a slot
        // that a restarted follower may need.)
        let clock = if cfg.foxglove.is_none() {
            let clock_service = ipc::open_fleet_state(&node, n)?;
            let clock = ipc::create_subscriber(&node, &clock_service, RECLAIM_TIMEOUT)?;
            services.fleet = Some(clock_service);
            Some(clock)
        } else {
            None
        };
        Ok(MonitorProcess {
            live: cfg.live,
            dir: cfg.dir.clone(),
            dt: scenario.dt(),
            icfg,
            counter,
            subs,
            deliveries,
            control,
            clock,
            #[cfg(feature = "foxglove")]
            view,
            step: 0,
            drawn_lines: 0,
            last_draw: Instant::now(),
            previous: BTreeMap::new(),
            started: false,
            last_check: Instant::now(),
            _services: services,
            _node: node,
        })
    }

    /// [`Process::step`].
    ///
    /// The monitor is not part of the lockstep: it drains its queues (1024 commands deep) every
    /// POLL, which costs the run nothing, where waking it on every sample cost ~9 µs a sample.
    fn poll(&mut self) -> Result<Flow, Error> {
        std::thread::sleep(POLL);
        // The states before the commands: a sample's commands are all queued once a later
        // sample's states are out (LiveView::publish).
        #[cfg(feature = "foxglove")]
        self.view_do(|v, _| v.receive());
        self.counter.drain(&self.subs)?;
        self.drain_deliveries()?;
        #[cfg(feature = "foxglove")]
        self.view_do(|v, events| v.publish(events));
        match ipc::receive_latest::<ControlMsg>(&self.control)? {
            Some(msg) if msg.kind() == Some(ControlKind::Stop) => {
                // Commands sent between the drain above and the stop are still queued: the
                // physics sends the stop only after the last sample's step-dones.
                self.counter.drain(&self.subs)?;
                self.drain_deliveries()?;
                return Ok(Flow::Done(()));
            }
            Some(_) => self.started = true,
            None => {}
        }
        if self.live && self.last_draw.elapsed() >= LIVE_EVERY {
            self.draw()?;
        }
        // Asking for liveness lists the run's nodes: only now and then.
        if self.last_check.elapsed() > runtime::PHYSICS_SILENCE {
            self.last_check = Instant::now();
            let alive = matches!(ipc::node_alive(&self.icfg, &Role::Physics.node_name())?, Some(true));
            if self.started && !alive {
                self.counter.summary.incomplete = false;
                return Ok(Flow::Done(()));
            }
        }
        Ok(Flow::Continue)
    }

    /// One step of the live view; a view that fails is dropped with a word on stderr, and the
    /// monitor goes on counting: the view is no part of the run.
    #[cfg(feature = "foxglove")]
    fn view_do(&mut self, f: impl FnOnce(&mut crate::runtime::foxglove::LiveView, &[EventRow]) -> Result<(), Error>) {
        if let Some(v) = &mut self.view
            && let Err(e) = f(v, &self.counter.events)
        {
            eprintln!("muv-monitor: the foxglove view stops: {e}");
            self.view = None;
        }
    }

    /// Redraws the live table in place.
    fn draw(&mut self) -> Result<(), Error> {
        if let Some(clock) = &self.clock {
            while let Some(sample) = clock.receive().map_err(runtime::receive_err("state"))? {
                if let Some(leader) = sample.first() {
                    self.step = leader.step;
                }
            }
        }
        #[cfg(feature = "foxglove")]
        if let Some(step) = self.view.as_ref().and_then(|v| v.step()) {
            self.step = step;
        }
        let table =
            live_table(&self.counter, &self.previous, self.step, self.dt, self.last_draw.elapsed().as_secs_f64());
        // Redraw in place: move up over the previous table.
        if self.drawn_lines > 0 {
            eprint!("\x1b[{}A", self.drawn_lines);
        }
        eprint!("{table}");
        self.drawn_lines = table.lines().count();
        self.previous = self.counter.summary.followers.iter().map(|(id, c)| (*id, c.count)).collect();
        self.last_draw = Instant::now();
        Ok(())
    }

    fn drain_deliveries(&mut self) -> Result<(), Error> {
        let gaps = &mut self.counter.summary.delivery_gaps;
        self.deliveries.iter_mut().try_for_each(|d| d.drain(gaps))?;
        #[cfg(feature = "foxglove")]
        if let Some(v) = &mut self.view {
            for d in &self.deliveries {
                d.newest.iter().for_each(|(from, sent)| v.delivered(d.to, *from, *sent));
            }
        }
        Ok(())
    }

    /// What the physics says of the run's end (physics.json), for the live view: it writes it
    /// a moment after its stop, so the monitor waits for it while the physics lives, 2 s at most.
    #[cfg(feature = "foxglove")]
    fn physics_summary(&self) -> Option<crate::runtime::PhysicsSummary> {
        let path = self.dir.physics_summary();
        let until = Instant::now() + std::time::Duration::from_secs(2);
        loop {
            if path.is_file() {
                return runtime::read_json(&path).ok();
            }
            let alive = matches!(ipc::node_alive(&self.icfg, &Role::Physics.node_name()), Ok(Some(true)));
            if !alive || Instant::now() >= until {
                // Written just before the physics went?
                return runtime::read_json(&path).ok();
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
    }

    /// Drains what is still queued, then writes `events.bin` and `monitor.json`.
    fn finish(mut self) -> Result<MonitorSummary, Error> {
        // Commands sent just before the stop are still queued.
        #[cfg(feature = "foxglove")]
        self.view_do(|v, _| v.receive());
        self.counter.drain(&self.subs)?;
        self.drain_deliveries()?;
        #[cfg(feature = "foxglove")]
        self.view_do(|v, events| v.publish(events));
        #[cfg(feature = "foxglove")]
        if self.view.is_some() {
            let physics = self.physics_summary();
            self.view_do(|v, _| v.ended(physics.as_ref()));
        }
        self.counter.summary.delivered = self
            .deliveries
            .iter()
            .flat_map(|d| d.from.iter().map(|(from, n)| DeliveredCount { from: *from, to: d.to, delivered: *n }))
            .collect();
        self.counter.events.sort();
        write_bin(&self.dir.events_bin(), &self.counter.events)?;
        runtime::write_json(&self.dir.monitor_summary(), &self.counter.summary)?;
        Ok(std::mem::take(&mut self.counter.summary))
    }
}
