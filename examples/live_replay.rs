//! Watches a past run as if it were live: `muv replay RUN_DIR --live` publishes it on iceoryx2
//! under a prefix, and this program subscribes to the fleet's states as it would in a live run
//! and prints one vehicle's.
//!
//!     cargo run --release -- replay runs/helix --live --speed 5 --prefix muvlive1 &
//!     cargo run --release --example live_replay -- muvlive1 4 1   # prefix, followers, vehicle
use std::time::{Duration, Instant};

use muv::ipc::{self, ControlKind, Role, RunId};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [prefix, n, id] = &args[..] else { return Err("usage: live_replay <prefix> <followers> <vehicle id>".into()) };
    let (run, n, id): (_, usize, u32) = (RunId::parse(prefix)?, n.parse()?, id.parse()?);
    let node = ipc::create_node(&run.config()?, Role::Monitor)?;
    let fleet = ipc::create_subscriber(&node, &ipc::open_fleet_state(&node, n)?, ipc::RECLAIM_TIMEOUT)?;
    let control = ipc::create_subscriber(&node, &ipc::open_control(&node, n)?, ipc::RECLAIM_TIMEOUT)?;
    let mut printed = Instant::now() - Duration::from_secs(1);
    loop {
        let mut newest = None;
        while let Some(sample) = fleet.receive()? {
            newest = sample.iter().find(|s| s.id == id).copied();
        }
        if let Some(s) = newest
            && printed.elapsed() >= Duration::from_millis(250)
        {
            println!(
                "t = {:7.2} s  vehicle {id}  x {:8.3}  y {:8.3}  z {:8.3}  ψ {:6.3}",
                s.t, s.eta[0], s.eta[1], s.eta[2], s.eta[5]
            );
            printed = Instant::now();
        }
        if matches!(ipc::receive_latest(&control)?, Some(m) if m.kind() == Some(ControlKind::Stop)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    drop((fleet, control, node));
    // The replay leaves the files to the last node: if that is this one, remove them.
    let _ = ipc::remove_run_files(run.prefix());
    Ok(())
}
