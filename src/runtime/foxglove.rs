//! `muv run --foxglove`: the monitor serves the run to Foxglove over WebSocket while it goes
//! (the `foxglove` feature).
//!
//! The monitor is an observer: it subscribes to every vehicle's state like a follower does (safe
//! overflow, so a monitor that lags loses states, never holds the physics) and already reads
//! every thrust command. What it serves is written by the same
//! [`Out`](crate::output::channels::Out) as `muv export --mcap` ([`crate::output::channels`]):
//! the same topics, schemas and JSON messages, live. The Foxglove SDK's server runs on its own
//! threads and drops messages for a client that lags ([`foxglove::RawChannel::log_with_meta`]
//! never waits for a socket), so a viewer that connects, stalls or leaves costs the run nothing.

use serde::{Deserialize, Serialize};

use crate::error::FoxgloveError;
use crate::fleet::fault::FaultAt;

#[cfg(feature = "foxglove")]
mod view;
#[cfg(feature = "foxglove")]
pub use view::LiveView;

/// The address `--foxglove` listens on when given without one.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";

/// Where the server listens, and what the run's plan says will happen (for the log).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveConfig {
    /// Host (a name or an address) to bind.
    pub host: String,
    /// TCP port; 0 picks a free one (the monitor says which on stderr).
    pub port: u16,
    /// The run's law (the viewer's metadata; `controller.wrap_angles` comes with it).
    pub controller: crate::paper::control::ControllerKind,
    /// The planned kills (follower, simulated time s), logged at their samples.
    pub kills: Vec<FaultAt>,
    /// The planned restarts (follower, simulated time s).
    pub restarts: Vec<FaultAt>,
    /// The fewest missed samples that make a stall (as the report counts them); 0: stalls
    /// are not looked for.
    #[serde(default)]
    pub stall_samples: u64,
    /// Faults known before the view starts, logged at their times (a replay's recorded stalls,
    /// hangs, deaths of the runtime's processes).
    #[serde(default)]
    pub recorded: Vec<crate::output::report::Fault>,
    /// A replay's recorded divergence, logged at its time.
    #[serde(default)]
    pub diverged: Option<crate::output::report::Diverged>,
}

/// `HOST:PORT` as `--foxglove` takes it (an IPv6 host in brackets).
pub fn parse_address(given: &str) -> Result<(String, u16), FoxgloveError> {
    let bad = |why: &str| FoxgloveError::BadAddress { given: given.to_string(), why: why.to_string() };
    let (host, port) = given.rsplit_once(':').ok_or_else(|| bad("expected HOST:PORT"))?;
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err(bad("no host"));
    }
    let port = port.parse::<u16>().map_err(|_| bad("the port must be a number 0–65535"))?;
    Ok((host.to_string(), port))
}

/// Refuses an address that cannot be bound before anything of the run starts: a port in use, a
/// host that is not this machine's. Port 0 always binds.
pub fn check_address(host: &str, port: u16) -> Result<(), FoxgloveError> {
    std::net::TcpListener::bind((host, port))
        .map(drop)
        .map_err(|e| FoxgloveError::Bind { address: format!("{host}:{port}"), reason: e.to_string() })
}

/// `muv replay --live --foxglove ADDRESS`: the playback of [`live::play`](crate::runtime::live::play),
/// served to Foxglove by a watcher of its own (a thread with a node of its own, subscribed to
/// the playback's services like any program that watches it). The address is checked before
/// anything is published; the log gets the recorded kills and restarts at their times.
pub fn play_served(
    cfg: &crate::runtime::live::LiveConfig,
    address: &str,
    run: &crate::ipc::RunId,
    stop: &std::sync::atomic::AtomicBool,
    started: impl FnOnce(&crate::ipc::RunId),
) -> Result<crate::runtime::live::LiveSummary, crate::error::Error> {
    if !cfg!(feature = "foxglove") {
        return Err(FoxgloveError::NoFeature.into());
    }
    let (host, port) = parse_address(address)?;
    check_address(&host, port)?;
    let dir = &cfg.dir;
    let report = dir.read_report()?;
    let scenario = dir.load_scenario()?;
    let planned = |kind: crate::output::report::FaultKind| -> Vec<FaultAt> {
        report.faults.iter().filter(|f| f.kind == kind).map(|f| FaultAt { id: f.follower, t: f.at_s }).collect()
    };
    // Kills, restarts, deaths and thruster faults the view finds itself, as it does live.
    use crate::output::report::FaultKind::{Death, Kill, Restart, Thruster};
    let fox = FoxgloveConfig {
        host,
        port,
        controller: report.controller,
        kills: planned(Kill),
        restarts: planned(Restart),
        stall_samples: 0,
        recorded: report
            .faults
            .iter()
            .filter(|f| !matches!(f.kind, Kill | Restart | Death | Thruster))
            .cloned()
            .collect(),
        diverged: report.diverged.clone(),
    };
    let done = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|s| {
        #[cfg(feature = "foxglove")]
        let viewer = s.spawn(|| view::watch(&fox, &scenario, run, &done));
        #[cfg(not(feature = "foxglove"))]
        let _ = (s, &fox, &scenario);
        let played = crate::runtime::live::play(cfg, run, stop, started);
        done.store(true, std::sync::atomic::Ordering::SeqCst);
        #[cfg(feature = "foxglove")]
        match viewer.join() {
            Ok(Err(e)) => eprintln!("live: the foxglove view stopped: {e}"),
            Err(_) => eprintln!("live: the foxglove view stopped"),
            Ok(Ok(())) => {}
        }
        played
    })
}
