//! The multi-process runtime (docs/runtime.md §2–3): `muv-physics`, one `muv-follower` per follower
//! and `muv-monitor`, started and gathered by `muv run`.
//!
//! Every process reads the same resolved `scenario.toml` of the run directory and calls the
//! same engine functions as `muv sim` ([`crate::fleet::engine::Plant`], [`crate::paper::control::Follower`]);
//! only the transport differs. Each process writes its own recording into the run directory
//! through a buffer, and the launcher derives the CSV files and the report from them with the
//! functions `muv sim` uses, so that a lockstep run and `muv sim` agree byte for byte.

pub mod controller;
pub mod cpus;
pub mod follower;
pub mod foxglove;
#[cfg(feature = "hosts")]
pub mod hosts;
pub mod launch;
pub mod lifecycle;
pub mod live;
pub mod monitor;
pub mod physics;
pub mod place;
pub mod process;
pub mod stale;

use std::path::Path;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::fleet::scenario::Scenario;
use crate::ipc::{IpcError, RunId};
use crate::output::report::{Fault, MessageCount};
use crate::output::run_dir::RunDir;

pub use place::{AgentConfig, AgentLimits};

/// `muv agent`: serves runs of other hosts until `stop` ([`hosts::agent::run`]).
#[cfg(feature = "hosts")]
pub fn serve_agent(cfg: &AgentConfig, stop: &std::sync::atomic::AtomicBool) -> Result<(), Error> {
    hosts::agent::run(cfg, stop)
}

/// `muv agent` in a build without the `hosts` feature: says how to get one.
#[cfg(not(feature = "hosts"))]
pub fn serve_agent(cfg: &AgentConfig, _stop: &std::sync::atomic::AtomicBool) -> Result<(), Error> {
    Err(crate::error::AgentError::NoHostsFeature { name: cfg.name.clone() }.into())
}

/// `muv certs`: the fleet's authority in `dir` (made, or reused) and credentials for each of
/// `names`, valid for `days` ([`crate::net::certs::make`]); returns their directories.
#[cfg(feature = "hosts")]
pub fn make_certs(dir: &std::path::Path, names: &[String], days: u32) -> Result<Vec<std::path::PathBuf>, Error> {
    Ok(crate::net::certs::make(dir, names, crate::net::certs::Validity::days(days))?)
}

/// `muv certs` in a build without the `hosts` feature: says how to get one.
#[cfg(not(feature = "hosts"))]
pub fn make_certs(dir: &std::path::Path, _: &[String], _: u32) -> Result<Vec<std::path::PathBuf>, Error> {
    Err(crate::error::AgentError::CertsNoHostsFeature { dir: dir.display().to_string() }.into())
}

/// How long a follower or the monitor waits for the physics before asking whether it is alive.
pub const PHYSICS_SILENCE: Duration = Duration::from_millis(500);
/// How long the physics waits at start-up with no new follower saying hello: the wait goes on
/// while followers keep joining (a fleet of 1024 takes minutes on two cores), and ends after
/// this much silence.
pub const STARTUP_TIMEOUT: Duration = Duration::from_secs(30);

/// What the physics leaves for the launcher besides `states.bin`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PhysicsSummary {
    /// Samples integrated.
    pub steps: u64,
    /// Wall-clock time of the stepping loop, s.
    pub wall_s: f64,
    /// Stopped by a signal before the end.
    pub interrupted: bool,
    /// Real time: samples whose step-dones were not all in by the deadline.
    pub deadline_misses: u64,
    /// Real time: commands applied one or more samples after the step they were computed for.
    pub late_commands: u64,
    /// Per-sample round trip (publish states → last step-done), µs: p50, p99, max.
    pub round_trip_us: [f64; 3],
    /// Real time: lateness of each sample's start against its schedule, µs: p50, p99, max.
    pub jitter_us: [f64; 3],
    /// Faults seen.
    pub faults: Vec<Fault>,
    /// Wall time from each planned kill to its detection, ms.
    pub detection_ms: Vec<f64>,
    /// Why the run ended early, if it did.
    pub error: Option<String>,
    /// Where the run diverged, if it did (docs/model.md §5): it ended there, cleanly.
    #[serde(default)]
    pub diverged: Option<crate::output::report::Diverged>,
    /// The launcher died during the run (so the physics stopped it, and nobody gathered it:
    /// `muv report DIR` does).
    #[serde(default)]
    pub launcher_gone: bool,
    /// The file the disk had no room for, if it filled: the run stopped at that sample, cleanly
    /// (`error` says it in words).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_space: Option<crate::output::report::NoSpace>,
    /// Per directed edge (from, to, its link, its counts), as the physics' [`Network`] decided
    /// them: report.json's `links`.
    ///
    /// [`Network`]: crate::fleet::link::Network
    #[serde(default)]
    pub links: Vec<(u32, u32, crate::fleet::link::LinkParams, crate::fleet::link::EdgeStats)>,
    /// What the shared channel did, when the vehicles share one: report.json's `medium`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub medium: Option<crate::fleet::link::medium::MediumStats>,
}

/// What the monitor leaves for the launcher besides `events.bin`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MonitorSummary {
    /// Per follower id (each follower has one thrust service, `vehicle/<id>/thrust`).
    pub followers: std::collections::BTreeMap<u32, MessageCount>,
    /// Missing sequence numbers, summed over followers.
    pub sequence_gaps: u64,
    /// The monitor stopped before the run ended: its counts end there.
    pub incomplete: bool,
    /// Per directed edge with a non-ideal link: the packets that arrived on it, counted from
    /// the delivery messages that crossed shared memory (empty with ideal links).
    #[serde(default)]
    pub delivered: Vec<DeliveredCount>,
    /// Delivery sequence numbers the monitor never saw (its buffer overflowed).
    #[serde(default)]
    pub delivery_gaps: u64,
}

/// Packets that arrived on one directed edge, as the monitor counted them.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DeliveredCount {
    /// The sender (0 = leader).
    pub from: u32,
    /// The receiving follower.
    pub to: u32,
    /// Delivery messages seen.
    pub delivered: u64,
}

/// Reads the resolved scenario of a run directory.
pub fn load_run_scenario(dir: &RunDir) -> Result<Scenario, Error> {
    Ok(dir.load_scenario()?)
}

/// The run of a child process: from `MUV_RUN` set by the launcher.
pub fn run_from_env() -> Result<RunId, Error> {
    Ok(RunId::from_env()?.ok_or(crate::error::EnvError::RunUnset { var: crate::ipc::RUN_ENV })?)
}

/// How one step of a process's loop ended: go on, or the process is done (with why).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow<T = ()> {
    /// Step again.
    Continue,
    /// The loop is over; call `stop`.
    Done(T),
}

/// What a subscriber's `receive` failed with, as an [`IpcError`] naming what was received.
pub fn receive_err<E>(what: &str) -> impl FnOnce(E) -> Error + '_
where
    E: std::error::Error + Send + Sync + 'static,
{
    move |source| Error::Ipc(IpcError::Iceoryx { what: format!("receive {what}"), source: Box::new(source) })
}

/// iceoryx2 logs only errors in a process of the runtime, unless `IOX2_LOG_LEVEL` says otherwise.
pub fn quiet_iceoryx2_logs() {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// Writes a JSON summary file, whole or not at all (a reservation of this process's for it is
/// used: [`crate::output::atomic`]).
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), Error> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|source| Error::Json { what: path.display().to_string(), source })?;
    Ok(crate::output::atomic::write(path, text.as_bytes())?)
}

/// Reads a JSON summary file.
pub fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, Error> {
    let text = std::fs::read_to_string(path).map_err(Error::io(path))?;
    serde_json::from_str(&text).map_err(|source| Error::Json { what: path.display().to_string(), source })
}

/// p50, p99 and max of a list of µs values (sorted in place).
pub fn percentiles(values: &mut [f64]) -> [f64; 3] {
    if values.is_empty() {
        return [0.0; 3];
    }
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    [at(0.5), at(0.99), values[values.len() - 1]]
}

/// A stable hash of the resolved scenario, so that a process started with another file refuses
/// to join the run.
pub fn config_hash(dir: &RunDir) -> Result<u64, Error> {
    let path = dir.scenario();
    let bytes = std::fs::read(&path).map_err(Error::io(&path))?;
    Ok(scenario_hash(&bytes))
}

/// The hash of [`config_hash`] over a scenario's bytes (an agent checks a scenario it was sent
/// with it). FNV-1a: stable across Rust versions, unlike DefaultHasher.
pub fn scenario_hash(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ u64::from(*b)).wrapping_mul(0x0100_0000_01b3))
}
