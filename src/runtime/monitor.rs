//! `muv-monitor`: subscribes to every thrust service and counts what really crossed shared
//! memory — messages and bytes per service and per follower — and proves with the sequence
//! numbers that it missed none.

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::error::Error;
use crate::ipc::{self, ControlKind, ControlMsg, RECLAIM_TIMEOUT, Role, Sub, ThrustMsg};
use crate::output::record::{EventRow, write_bin};
use crate::output::report::MessageCount;
use crate::output::run_dir::RunDir;
use crate::runtime::{self, MonitorSummary, ipc_err};

/// How often the monitor drains the thrust queues.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(5);

/// A validated `muv-monitor` request.
#[derive(Debug, Clone)]
pub struct MonitorConfig {
    /// The run directory (receives events.bin and monitor.json).
    pub dir: PathBuf,
    /// Print a live table of the counts about once a second (real-time runs on a terminal).
    pub live: bool,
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
            while let Some(sample) = sub.receive().map_err(|e| Error::Runtime(format!("receive thrust: {e:?}")))? {
                self.count(&sample);
            }
        }
        Ok(())
    }
}

/// Counts until the run ends, then writes `events.bin` and `monitor.json`.
pub fn run(cfg: &MonitorConfig) -> Result<MonitorSummary, Error> {
    // A signal (Ctrl-C reaches every process of the terminal's group) does not stop this
    // process: the physics decides when the run stops and says so, so that no log is cut short.
    // The binary installs a handler that only records it.
    runtime::quiet_iceoryx2_logs();
    let scenario = runtime::load_run_scenario(&cfg.dir)?;
    let n = scenario.file.followers.len();
    let run = runtime::run_from_env()?;
    let icfg = run.config().map_err(ipc_err)?;
    let node = ipc::create_node(&icfg, Role::Monitor).map_err(ipc_err)?;
    let mut services = Vec::new();
    let mut subs = Vec::new();
    let mut counter = Counter { summary: MonitorSummary::default(), last_seq: BTreeMap::new(), events: Vec::new() };
    for id in scenario.follower_ids() {
        let service = ipc::open_thrust(&node, id, n).map_err(ipc_err)?;
        subs.push(ipc::create_subscriber(&node, &service, RECLAIM_TIMEOUT).map_err(ipc_err)?);
        services.push(service);
        counter.summary.followers.insert(id, MessageCount::default());
    }
    let control_service = ipc::open_control(&node, n).map_err(ipc_err)?;
    let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT).map_err(ipc_err)?;
    // The leader's state tells the live table which sample the run is at.
    let clock_service = ipc::open_state(&node, 0, n).map_err(ipc_err)?;
    let clock = ipc::create_subscriber(&node, &clock_service, RECLAIM_TIMEOUT).map_err(ipc_err)?;
    let (mut step, mut drawn_lines, mut last_draw) = (0u64, 0usize, std::time::Instant::now());
    let mut previous: BTreeMap<u32, u64> = BTreeMap::new();
    // The monitor is not part of the lockstep: it drains its queues (1024 commands deep) every
    // POLL, which costs the run nothing, where waking it on every sample cost ~9 µs a sample.
    let mut started = false;
    let mut last_check = std::time::Instant::now();
    loop {
        std::thread::sleep(POLL);
        counter.drain(&subs)?;
        match ipc::receive_latest::<ControlMsg>(&control).map_err(ipc_err)? {
            Some(msg) if msg.kind() == Some(ControlKind::Stop) => break,
            Some(_) => started = true,
            None => {}
        }
        if cfg.live && last_draw.elapsed() >= LIVE_EVERY {
            if let Some(state) = ipc::receive_latest::<ipc::StateMsg>(&clock).map_err(ipc_err)? {
                step = state.step;
            }
            let table = live_table(&counter, &previous, step, scenario.dt(), last_draw.elapsed().as_secs_f64());
            // Redraw in place: move up over the previous table.
            if drawn_lines > 0 {
                eprint!("\x1b[{drawn_lines}A");
            }
            eprint!("{table}");
            drawn_lines = table.lines().count();
            previous = counter.summary.followers.iter().map(|(id, c)| (*id, c.count)).collect();
            last_draw = std::time::Instant::now();
        }
        // Asking for liveness lists the run's nodes: only now and then.
        if last_check.elapsed() > runtime::PHYSICS_SILENCE {
            last_check = std::time::Instant::now();
            let alive = matches!(ipc::node_alive(&icfg, &Role::Physics.node_name()).map_err(ipc_err)?, Some(true));
            if started && !alive {
                counter.summary.incomplete = false;
                break;
            }
        }
    }
    // Commands sent just before the stop are still queued.
    counter.drain(&subs)?;
    counter.events.sort();
    write_bin(&RunDir::new(&cfg.dir).events_bin(), &counter.events)?;
    runtime::write_json(&runtime::monitor_summary_path(&cfg.dir), &counter.summary)?;
    drop((subs, services, control, control_service, clock, clock_service));
    Ok(counter.summary)
}
