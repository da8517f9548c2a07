//! `muv-monitor`: subscribes to every thrust service and counts what really crossed shared
//! memory — messages and bytes per service and per follower — and proves with the sequence
//! numbers that it missed none.

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::error::Error;
use crate::ipc::{self, ControlKind, ControlMsg, RECLAIM_TIMEOUT, Role, Sub, ThrustMsg};
use crate::record::{EventRow, write_bin};
use crate::report::MessageCount;
use crate::runtime::{self, MonitorSummary, ipc_err};

/// How often the monitor drains the thrust queues.
pub const POLL: std::time::Duration = std::time::Duration::from_millis(5);

/// A validated `muv-monitor` request.
#[derive(Debug, Clone)]
pub struct MonitorConfig {
    /// The run directory (receives events.bin and monitor.json).
    pub dir: PathBuf,
}

struct Counter {
    summary: MonitorSummary,
    last_seq: BTreeMap<u32, u64>,
    events: Vec<EventRow>,
}

impl Counter {
    fn count(&mut self, msg: &ThrustMsg) {
        let service = format!("vehicle/{}/thrust", msg.id);
        for c in [self.summary.services.entry(service).or_default(), self.summary.followers.entry(msg.id).or_default()]
        {
            c.count += 1;
            c.bytes += ThrustMsg::SIZE as u64;
        }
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
    let _ignored = runtime::stop_flag()?;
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
        counter.summary.services.insert(format!("vehicle/{id}/thrust"), MessageCount::default());
        counter.summary.followers.insert(id, MessageCount::default());
    }
    let control_service = ipc::open_control(&node, n).map_err(ipc_err)?;
    let control = ipc::create_subscriber(&node, &control_service, RECLAIM_TIMEOUT).map_err(ipc_err)?;
    let ready_service = ipc::open_step_ready_event(&node, n).map_err(ipc_err)?;
    let ready = ipc::create_listener(&node, &ready_service, RECLAIM_TIMEOUT).map_err(ipc_err)?;
    let mut started = false;
    loop {
        let (mut gone, mut woke) = (false, false);
        ready
            .timed_wait(
                |a| {
                    woke = true;
                    gone |= a.id == ipc::wake::PHYSICS_GONE;
                },
                runtime::PHYSICS_SILENCE,
            )
            .map_err(|e| Error::Runtime(format!("monitor wait: {e:?}")))?;
        counter.drain(&subs)?;
        match ipc::receive_latest::<ControlMsg>(&control).map_err(ipc_err)? {
            Some(msg) if msg.kind() == Some(ControlKind::Stop) => break,
            Some(_) => started = true,
            None => {}
        }
        if gone {
            break;
        }
        // Asking for liveness lists the run's nodes: only when the physics has been silent.
        if !woke
            && started
            && !matches!(ipc::node_alive(&icfg, &Role::Physics.node_name()).map_err(ipc_err)?, Some(true))
        {
            break;
        }
    }
    // Commands sent just before the stop are still queued.
    counter.drain(&subs)?;
    counter.events.sort();
    write_bin(&cfg.dir.join("events.bin"), &counter.events)?;
    runtime::write_json(&runtime::monitor_summary_path(&cfg.dir), &counter.summary)?;
    drop((subs, services, control, control_service));
    Ok(counter.summary)
}
