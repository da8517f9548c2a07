//! A running `muv run` seen from outside, through its shared memory: this program joins the
//! run as one more iceoryx2 node and prints one vehicle's state stream until the run ends.
//!
//!     cargo run --release -- run topology/helix.toml --realtime 1 --out runs/watch &
//!     cargo run --release --example watch_run -- runs/watch 1     # vehicle 1 (0 = the leader)
//!
//! * A run is an iceoryx2 prefix ([`RunId`]): every file of the run starts with it, in
//!   `/dev/shm` and under `/tmp/iceoryx2/<prefix>/`. The launcher writes it to
//!   `<run-dir>/processes.json` (key `prefix`) and hands it to its children in the environment
//!   variable [`ipc::RUN_ENV`]; [`RunId::config`] is the iceoryx2 configuration of the run.
//! * The physics publishes one sample per step on `muv/<run>/fleet/state`: a slice of
//!   [`StateMsg`](ipc::StateMsg) (168 B each, `#[repr(C)]`), the leader's then every follower's;
//!   [`ipc::open_fleet_state`] opens it with the settings every process uses. A subscriber reads
//!   the samples in place (zero-copy), and history 1 hands a late subscriber the newest at once.
//! * After each sample's states the physics wakes the followers up: with `--wakeup futex` (the
//!   default) through the run's page of futex words ([`ipc::FutexPage`],
//!   `/dev/shm/<prefix>lockstep.futex`), with `--wakeup sockets` through the Event
//!   `muv/<run>/step-ready`; `processes.json` says which (key `wakeup`). This program waits
//!   like a follower, so it also hears the stop (a [`ControlMsg`](ipc::ControlMsg) on
//!   `muv/<run>/control`) and leaves then: the launcher removes the run's files only when no
//!   node of the run is alive.
//!
//! It takes the slots a run keeps for a restarted follower: do not watch a run with `--restart`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use muv::ipc::{self, ControlKind, FutexPage, Role, RunId, Wake, Wakeup};

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(dir) = args.first() else {
        return Err("usage: watch_run <run-dir> [vehicle id, 0 = leader; default 1]".into());
    };
    let id: u32 = args.get(1).map_or(Ok(1), |s| s.parse())?;
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);

    // processes.json appears once the launcher has started every process (written in place:
    // a read may catch it half-written, so retry).
    let path = std::path::Path::new(dir).join("processes.json");
    let started = Instant::now();
    let processes: serde_json::Value = loop {
        match std::fs::read_to_string(&path).ok().and_then(|text| serde_json::from_str(&text).ok()) {
            Some(v) => break v,
            None if started.elapsed() < Duration::from_secs(30) => std::thread::sleep(Duration::from_millis(100)),
            None => return Err(format!("{}: not there or not JSON after 30 s", path.display()).into()),
        }
    };
    let run = RunId::parse(processes["prefix"].as_str().ok_or("processes.json has no prefix")?)?;
    let n = processes["followers"].as_object().map_or(0, |f| f.len());
    if !run.root_dir().exists() {
        return Err(format!("{} is gone: the run is over", run.root_dir().display()).into());
    }

    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))?;
    // A run of a muv from before the futex page has no key: it used the sockets.
    let wakeup = if processes["wakeup"] == "futex" { Wakeup::Futex } else { Wakeup::Sockets };
    watch(&run, id, n, wakeup, &stop)?;
    // If the run ended while this node was still up, what it left is ours to remove; while the
    // run's nodes are alive this refuses and removes nothing.
    let _ = ipc::remove_run_files(run.prefix());
    Ok(())
}

fn watch(run: &RunId, id: u32, n: usize, wakeup: Wakeup, stop: &AtomicBool) -> Result<()> {
    // One more node of the run (`ipc::Role` has no watcher: it is named like the monitor).
    let node = ipc::create_node(&run.config()?, Role::Monitor)?;
    let fleet_service = ipc::open_fleet_state(&node, n)?;
    let fleet = ipc::create_subscriber(&node, &fleet_service, ipc::RECLAIM_TIMEOUT)?;
    let control_service = ipc::open_control(&node, n)?;
    let control = ipc::create_subscriber(&node, &control_service, ipc::RECLAIM_TIMEOUT)?;
    // The wake-ups of the run's mechanism (opening the other would wait for nothing).
    let (ready, _ready_service, page) = match wakeup {
        Wakeup::Sockets => {
            let service = ipc::open_step_ready_event(&node, n)?;
            (Some(ipc::create_listener(&node, &service, ipc::RECLAIM_TIMEOUT)?), Some(service), None)
        }
        Wakeup::Futex => (None, None, Some(FutexPage::open(run)?)),
    };
    let mut seen = page.as_ref().map(FutexPage::seen);

    println!("run {run} ({n} followers), vehicle {id}; Ctrl-C leaves");
    println!(
        "{:>7} {:>8} {:>5} {:>9} {:>9} {:>9} {:>8} {:>7}",
        "step", "t s", "alive", "x m", "y m", "z m", "ψ rad", "u m/s"
    );
    let mut printed: Option<Instant> = None;
    while !stop.load(Ordering::SeqCst) {
        let mut wake = Wake::default();
        let timeout = Duration::from_millis(100);
        if let (Some(page), Some(seen)) = (&page, seen.as_mut()) {
            wake.physics_gone = page.wait_announced(seen, timeout, Duration::ZERO)?.gone;
        } else if let Some(ready) = &ready
            && let Err(e) = ready.timed_wait(|a| wake.record(a.id), timeout)
        {
            if stop.load(Ordering::SeqCst) {
                break; // Ctrl-C interrupted the wait
            }
            return Err(e.into());
        }
        // A few lines a second, whatever the pace of the run.
        let mut newest = None;
        while let Some(sample) = fleet.receive()? {
            newest = sample.iter().find(|s| s.id == id).copied();
        }
        if let Some(s) = newest
            && printed.is_none_or(|p| p.elapsed() >= Duration::from_millis(250))
        {
            let (e, v) = (s.eta, s.nu);
            println!(
                "{:>7} {:>8.2} {:>5} {:>9.3} {:>9.3} {:>9.3} {:>8.3} {:>7.3}",
                s.step, s.t, s.alive, e[0], e[1], e[2], e[5], v[0]
            );
            printed = Some(Instant::now());
        }
        let stopped = matches!(ipc::receive_latest(&control)?, Some(m) if m.kind() == Some(ControlKind::Stop));
        if stopped || wake.physics_gone {
            println!("the run ends: leaving");
            break;
        }
    }
    Ok(()) // ports, then services, then the node go: the run sees this node leave
}
