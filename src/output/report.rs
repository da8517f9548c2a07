//! `report.json` (schema `muv-report/2`, docs/report.md): the metrics of a run, computed from its
//! record by the same function in every mode.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

use crate::record::RunRecord;
use muv_fleet::fault::DeathPolicy;
use muv_paper::control::{ControllerKind, FollowerSample};
use muv_paper::math::Vector6;

/// The version of the report format; scripts check it.
pub const SCHEMA: &str = "muv-report/2";
/// ‖η̃_i‖ below which a follower counts as settled.
pub const SETTLING_THRESHOLD: f64 = 0.1;
/// The settling and RMS metrics skip the transient before this time, s.
pub const RMS_FROM_S: f64 = 20.0;

/// Minimum, mean and maximum of the intervals between consecutive events, s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IntervalStats {
    /// Shortest interval, s.
    pub min: Option<f64>,
    /// Mean interval, s.
    pub mean: Option<f64>,
    /// Longest interval, s.
    pub max: Option<f64>,
}

/// Inter-event intervals in bins of `bin_s`: `counts[i]` intervals lie in
/// [i·bin_s, (i+1)·bin_s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Histogram {
    /// Bin width, s.
    pub bin_s: f64,
    /// Intervals per bin.
    pub counts: Vec<u64>,
}

/// Width of the inter-event histogram's bins, s (five samples of the paper's dt).
pub const HISTOGRAM_BIN_S: f64 = 0.05;

/// One edge j → i of the graph: follower i reads vehicle j's state every sample it runs.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EdgeLoad {
    /// The reading follower i.
    pub reader: u32,
    /// The vehicle read, j (0 = leader).
    pub source: u32,
    /// State samples i read of j (one per sample i ran).
    pub samples_read: u64,
    /// Their payload bytes.
    pub bytes_read: u64,
}

/// Per follower.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowerReport {
    /// Vehicle id.
    pub id: u32,
    /// Transmissions, the one at t = 0 included.
    pub events: u64,
    /// Samples the follower ran (what a time-triggered scheme would transmit).
    pub steps_run: u64,
    /// 100·(1 − events/steps) over the samples the follower ran, %.
    pub savings_pct: f64,
    /// Between consecutive events.
    pub inter_event_s: IntervalStats,
    /// Their distribution.
    pub inter_event_histogram: Histogram,
    /// sqrt(mean ‖η̃_i‖²) over the samples with t ≥ 20 s.
    pub rms_formation_error_after_20s: Option<f64>,
    /// ‖η̃_i‖ at the last sample.
    pub final_formation_error: Option<f64>,
    /// First t after which ‖η̃_i‖ < 0.1 to the end, s; null if it never settles.
    pub settling_time_s: Option<f64>,
    /// Largest thruster force actually produced (after the clamp), N.
    pub max_thrust_n: f64,
    /// Samples where at least one thruster command exceeded its limit.
    pub saturated_steps: u64,
    /// Whether its process was alive at the end.
    pub alive_at_end: bool,
    /// When it was found dead, s.
    pub died_at_s: Option<f64>,
    /// When a new process took it back, s.
    pub restarted_at_s: Option<f64>,
    /// Thrust messages that crossed shared memory (from the monitor; in `muv sim`, what would
    /// have been sent).
    pub messages_sent: u64,
    /// Their payload bytes.
    pub bytes_sent: u64,
    /// Each `[[thruster_fault]]` of this follower, in file order, with what followed it (absent
    /// in runs without thruster faults).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub thruster_faults: Vec<ThrusterFaultReport>,
    /// What followed its last restart (absent if it was never restarted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub after_restart: Option<AfterFault>,
    /// The program of the user's that ran this follower's controller, as a shell shows it, or
    /// `program NAME` for the one an agent's operator allowed under NAME (absent: muv's own
    /// law, the report's `controller`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub program: Option<String>,
    /// Why the run directory has no recording of this follower (`follower-<id>.bin`), in words
    /// (absent when it has one: an agent that did not hand it back says where it is). Its entry
    /// then holds what others counted of it — `events` is the monitor's (events.bin),
    /// `messages_sent` and `bytes_sent` too — and nothing of its recording: `steps_run` 0 and
    /// the numbers computed from it 0 or null.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording_missing: Option<String>,
}

/// How a follower allocated its thrust after a thruster fault; in `report.json` by its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AllocationKind {
    /// `unaware`: the paper's E⁺ (`controller.fault_aware = false`): the follower is never told.
    Unaware,
    /// `weighted`: told, it allocates with (E·diag(w))⁺ and the working thrusters span the six
    /// degrees of freedom.
    Weighted,
    /// `least-squares`: told, but the working thrusters do not span the six degrees of freedom:
    /// (E·diag(w))⁺ is the least-squares allocation (the least-norm T of the least residual).
    LeastSquares,
}

impl AllocationKind {
    /// The name in `report.json` and in the tables.
    pub fn name(self) -> &'static str {
        match self {
            AllocationKind::Unaware => "unaware",
            AllocationKind::Weighted => "weighted",
            AllocationKind::LeastSquares => "least-squares",
        }
    }
}

/// A thruster fault as the scenario plans it, with what it leaves of the thrusters: the facts a
/// report needs besides the record ([`thruster_fault_infos`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ThrusterFaultInfo {
    /// The fault.
    pub fault: muv_fleet::fault::ThrusterFault,
    /// Its first sample.
    pub start: u64,
    /// Whether the thrusters that work at `start` (every fault of the follower active then
    /// counted) span the six degrees of freedom.
    pub spans_6dof: bool,
    /// How the follower allocates once it knows (`controller.fault_aware`).
    pub allocation: AllocationKind,
}

/// One thruster fault of a follower and what followed it, from its sample to the end of the
/// run (or to the divergence).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThrusterFaultReport {
    /// The thruster, 1…8.
    pub thruster: u32,
    /// `off`, `stuck` or `scale`.
    pub mode: muv_fleet::fault::ThrusterMode,
    /// `scale`'s factor (dimensionless); null otherwise.
    pub scale: Option<f64>,
    /// When it failed (its sample's time), s.
    pub at_s: f64,
    /// When it recovered, s; null if it did not.
    pub until_s: Option<f64>,
    /// Whether the thrusters working at `at_s` span the six degrees of freedom; when false,
    /// ODIN cannot produce every τ: a fault-aware follower allocates by least squares.
    pub spans_6dof: bool,
    /// `unaware`, `weighted` or `least-squares` ([`AllocationKind`]).
    pub allocation: AllocationKind,
    /// What followed, from `at_s` on.
    #[serde(flatten)]
    pub after: AfterFault,
}

/// A follower's numbers from a fault's sample (a thruster fault, a restart) to the end of the
/// run (or to the divergence).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AfterFault {
    /// Samples from then on where at least one thruster command exceeded its limit.
    pub saturated_steps: u64,
    /// Largest force a thruster of the follower gave from then on (after the clamp and the
    /// thruster faults: thrusters.csv), N; null in runs without thruster faults (nothing
    /// records the applied forces then).
    pub max_applied_thrust_n: Option<f64>,
    /// sqrt(mean ‖η̃_i‖²) over the samples from then on.
    pub rms_formation_error_after: Option<f64>,
    /// Seconds from then until ‖η̃_i‖ < 0.1 to the end (0 if it never left that band); null if
    /// it never settles.
    pub settling_after_s: Option<f64>,
}

/// Messages and bytes of one service.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MessageCount {
    /// Samples sent.
    pub count: u64,
    /// Payload bytes.
    pub bytes: u64,
}

/// What a [`Fault`] was; in `report.json` by its [`name`](Self::name), e.g. `"kill"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// `kill`: a planned `--kill`.
    Kill,
    /// `restart`: a planned `--restart`.
    Restart,
    /// `death`: a follower found dead without a planned kill.
    Death,
    /// `stall`: a live follower that missed samples (real time only).
    Stall,
    /// `physics-death`: the physics process died before the end.
    PhysicsDeath,
    /// `monitor-death`: the monitor process died before the end.
    MonitorDeath,
    /// `launcher-death`: the launcher died before the end.
    LauncherDeath,
    /// `hang`: a follower alive but silent past the hang limit in lockstep, which ended the
    /// run at that sample (`report.stopped` says it in words).
    Hang,
    /// `thruster`: a `[[thruster_fault]]` (`detected_at_s`: when a fault-aware follower was
    /// told; `duration_s`: until its recovery).
    Thruster,
}

impl FaultKind {
    /// The name in `report.json` and in the figures' legends.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Restart => "restart",
            FaultKind::Death => "death",
            FaultKind::Stall => "stall",
            FaultKind::PhysicsDeath => "physics-death",
            FaultKind::MonitorDeath => "monitor-death",
            FaultKind::LauncherDeath => "launcher-death",
            FaultKind::Hang => "hang",
            FaultKind::Thruster => "thruster",
        }
    }

    /// Whether the follower is dead from then on (a stall is not a death: the process lives on).
    pub fn is_death(self) -> bool {
        matches!(self, FaultKind::Kill | FaultKind::Death)
    }
}

impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// How a run was driven; in `report.json` by its [`name`](Self::name).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunMode {
    /// `sim`: one process, `muv sim`.
    Sim,
    /// `lockstep`: `muv run`, the physics waits for every live follower at every sample.
    Lockstep,
    /// `realtime`: `muv run --realtime`, samples on a wall-clock schedule.
    Realtime,
}

impl RunMode {
    /// The name in `report.json`.
    pub fn name(self) -> &'static str {
        match self {
            RunMode::Sim => "sim",
            RunMode::Lockstep => "lockstep",
            RunMode::Realtime => "realtime",
        }
    }
}

impl std::fmt::Display for RunMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// One injected or detected fault. Faults are ordered as a report lists them ([`Ord`]): by
/// time, then follower, then kind.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Fault {
    /// What happened.
    pub kind: FaultKind,
    /// The follower; 0 for the physics, the monitor and the launcher.
    pub follower: u32,
    /// Simulated time of the action, s (a stall: its first missed sample; the physics' death:
    /// the first sample it did not record in whole; the monitor's: when it was found dead).
    pub at_s: f64,
    /// Simulated time at which it was seen, s (a stall: the sample it resumed at).
    pub detected_at_s: Option<f64>,
    /// Thruster policy for the dead vehicle (`hold` for a stall: its last command stays).
    pub policy: Option<DeathPolicy>,
    /// A stall: the simulated time it missed, s (missed samples × dt); null otherwise.
    #[serde(default)]
    pub duration_s: Option<f64>,
}

/// The order of a report's faults: time (`at_s`), follower, kind (in the order [`FaultKind`]
/// declares them: planned before detected), then the remaining fields, so that the order is
/// total and agrees with `==`.
impl Ord for Fault {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        let opt = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => a.total_cmp(&b),
            (a, b) => a.is_some().cmp(&b.is_some()),
        };
        self.at_s
            .total_cmp(&other.at_s)
            .then(self.follower.cmp(&other.follower))
            .then(self.kind.cmp(&other.kind))
            .then(opt(self.detected_at_s, other.detected_at_s))
            .then(self.policy.map(DeathPolicy::name).cmp(&other.policy.map(DeathPolicy::name)))
            .then(opt(self.duration_s, other.duration_s))
    }
}

impl PartialOrd for Fault {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// Two faults are equal when they are the same in every field (times compared by their bits'
/// order, [`f64::total_cmp`]), as [`Ord`] says.
impl PartialEq for Fault {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}

impl Eq for Fault {}

impl Fault {
    /// The death of a process that is not a follower's (`follower` 0): the physics, the monitor
    /// or the launcher, at `at_s`, seen at `detected_at_s`.
    pub fn of_process(kind: FaultKind, at_s: f64, detected_at_s: Option<f64>) -> Fault {
        Fault { kind, follower: 0, at_s, detected_at_s, policy: None, duration_s: None }
    }
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// Scenario name.
    pub scenario: String,
    /// `afxdo-et`, `afxdo-tt` or `ndo-dsc`.
    pub controller: ControllerKind,
    /// `sim`, `lockstep` or `realtime`.
    pub mode: RunMode,
    /// Sample period, s.
    pub dt: f64,
    /// Samples run.
    pub steps: u64,
    /// Simulated time, s.
    pub duration_s: f64,
    /// Wall-clock time of the run, s.
    pub wall_s: f64,
    /// duration_s / wall_s.
    pub realtime_factor: f64,
    /// Per follower, in scenario order.
    pub followers: Vec<FollowerReport>,
    /// Per service (`vehicle/<id>/thrust`, …).
    pub messages: BTreeMap<String, MessageCount>,
    /// Per edge of the graph: the state samples each follower read of each neighbour.
    pub edges: Vec<EdgeLoad>,
    /// Per directed edge j → i, what its link did: packets, losses, age of information.
    #[serde(default)]
    pub links: Vec<LinkReport>,
    /// The shared channel, when the vehicles share one (`links.medium = "shared"`; absent
    /// otherwise): airtime per vehicle, losses per receiver, the channel's busy share.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub medium: Option<MediumReport>,
    /// Faults, in time order.
    pub faults: Vec<Fault>,
    /// The run was stopped (Ctrl-C) before its end.
    pub interrupted: bool,
    /// Real time only: samples whose commands were not all in by the deadline.
    pub deadline_misses: u64,
    /// The fixed-time bounds of Theorems 1–2 for this scenario's gains, with the proof
    /// constants measured on this run (see [`muv_fleet::bounds`]).
    pub bounds: Option<muv_fleet::bounds::FixedTimeBounds>,
    /// Multi-process runs only: what the transport did.
    pub runtime: Option<RuntimeStats>,
    /// Where the run diverged (absent when it did not): it stopped at that sample, and every
    /// metric above covers only the samples before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diverged: Option<Diverged>,
    /// The file the disk had no room for (absent when it had): the run stopped at the first
    /// sample it could not record, and every metric above covers the samples before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub no_space: Option<NoSpace>,
    /// Why the run stopped before its end when none of the above says it (absent otherwise): a
    /// follower hung past the hang limit, a restarted one that never joined, a delivery buffer
    /// that overflowed — the physics' error, in words. The metrics cover the samples run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<String>,
}

impl Report {
    /// The followers whose recording the run directory does not have
    /// ([`FollowerReport::recording_missing`]), in scenario order.
    pub fn missing_recordings(&self) -> Vec<u32> {
        self.followers.iter().filter(|f| f.recording_missing.is_some()).map(|f| f.id).collect()
    }
}

/// What the shared-memory transport did in a `muv run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuntimeStats {
    /// Per sample, from publishing the states to the last step-done, µs: p50, p99, max.
    pub round_trip_us: [f64; 3],
    /// Real time: lateness of each sample's start against the wall-clock schedule, µs: p50, p99, max.
    pub jitter_us: [f64; 3],
    /// Real time: commands applied after the sample they were computed for.
    pub late_commands: u64,
    /// Command sequence numbers the monitor never saw.
    pub sequence_gaps: u64,
    /// The monitor stopped early; its counts end there.
    pub monitor_incomplete: bool,
    /// Wall time of the whole `muv run`, start-up and gathering included, s.
    pub launcher_wall_s: f64,
    /// Wall time from each planned kill to its detection by the physics, ms.
    pub detection_ms: Vec<f64>,
    /// Links that are not ideal: the edges whose packets the monitor counted on the delivery
    /// services differ from what the physics' links delivered, one sentence each (absent when
    /// they all agree).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub link_mismatches: Vec<String>,
    /// Followers on other hosts (`--place`): what crossed to and from each agent (absent when
    /// every follower ran on the run's host).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<HostReport>,
}

/// What crossed between the run's host and one agent (docs/runtime.md §7), counted by the
/// launcher's bridge from the Zenoh messages it sent and received.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostReport {
    /// The agent's name (`--place IDS@NAME`).
    pub agent: String,
    /// Its host's name.
    pub host: String,
    /// The followers it ran.
    pub followers: Vec<u32>,
    /// Messages sent to it (one per sample, one per control message).
    pub messages_to: u64,
    /// Their bytes (encoded payloads, without Zenoh's framing).
    pub bytes_to: u64,
    /// Messages received from it (one per follower and sample, hellos included).
    pub messages_from: u64,
    /// Their bytes.
    pub bytes_from: u64,
    /// Per sample, from sending it to the last of the agent's followers' step-done, µs: p50,
    /// p99, max.
    pub round_trip_us: [f64; 3],
    /// Real time: samples whose answers from this agent took longer than a sample period.
    pub deadline_misses: u64,
    /// Each side's certificate was checked against the fleet's authority (mutual TLS, `--tls`).
    /// `false`: plain TCP, nobody authenticated.
    #[serde(default)]
    pub authenticated: bool,
    /// What crossed was encrypted (TLS). `false`: plain TCP, readable on the network.
    #[serde(default)]
    pub encrypted: bool,
    /// The agent served without authentication on a network (`muv agent --insecure`).
    #[serde(default)]
    pub agent_insecure: bool,
}

/// The run-level facts a report needs besides the record.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// Scenario name.
    pub scenario: String,
    /// The law the followers ran.
    pub controller: ControllerKind,
    /// `sim`, `lockstep` or `realtime`.
    pub mode: RunMode,
    /// Sample period, s.
    pub dt: f64,
    /// Samples run.
    pub steps: u64,
    /// Thruster limit, N.
    pub thrust_limit: f64,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// Per follower id: (messages, bytes) that crossed shared memory.
    pub sent: BTreeMap<u32, MessageCount>,
    /// Per service.
    pub messages: BTreeMap<String, MessageCount>,
    /// Per edge (see [`edge_loads`]).
    pub edges: Vec<EdgeLoad>,
    /// Per directed edge, what its link did (see [`link_reports`]).
    pub links: Vec<LinkReport>,
    /// The shared channel, if the vehicles share one (see [`medium_report`]).
    pub medium: Option<MediumReport>,
    /// Faults.
    pub faults: Vec<Fault>,
    /// Stopped early.
    pub interrupted: bool,
    /// Real-time deadline misses.
    pub deadline_misses: u64,
    /// Where the run diverged, if it did: the metrics then cover the samples before.
    pub diverged: Option<Diverged>,
    /// The scenario's thruster faults ([`thruster_fault_infos`]).
    pub thruster_faults: Vec<ThrusterFaultInfo>,
    /// The file the disk had no room for, if it had none: the metrics cover the samples before.
    pub no_space: Option<NoSpace>,
    /// Why the run stopped early, where nothing above says it (the physics' error).
    pub stopped: Option<String>,
}

/// What a runtime knows of a run when it ends: the one input from which a [`RunInfo`] is made
/// ([`RunInfo::assemble`]), by `muv sim`, `muv sweep`, the launcher of `muv run` and the rebuilds
/// of a killed run alike.
#[derive(Debug, Clone)]
pub struct RunFacts<'a> {
    /// The scenario run (its thruster faults included).
    pub scenario: &'a muv_fleet::scenario::Scenario,
    /// The law the followers ran.
    pub controller: ControllerKind,
    /// `sim`, `lockstep` or `realtime`.
    pub mode: RunMode,
    /// Samples run (the physics' count; a killed follower's own is less).
    pub steps: u64,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// What each follower recorded: its events and samples.
    pub counts: &'a [FollowerCount],
    /// Per follower, the thrust messages a monitor counted as they crossed shared memory;
    /// `None` where nothing counted them (one process): then they are the followers' events.
    pub counted: Option<BTreeMap<u32, MessageCount>>,
    /// What the links did, per directed edge.
    pub links: Vec<LinkReport>,
    /// What the shared channel did, if the vehicles share one.
    pub medium: Option<MediumReport>,
    /// The kills, restarts, deaths and stalls of the run; the scenario's thruster faults that
    /// started within the run are added, and all put in their order.
    pub faults: Vec<Fault>,
    /// Stopped early.
    pub interrupted: bool,
    /// Real-time deadline misses.
    pub deadline_misses: u64,
    /// Where the run diverged, if it did.
    pub diverged: Option<Diverged>,
    /// The file the disk had no room for, if it had none.
    pub no_space: Option<NoSpace>,
    /// Why the run stopped early, where nothing above says it.
    pub stopped: Option<String>,
}

impl<'a> RunFacts<'a> {
    /// The facts of a run of `scenario` that ran `steps` samples and said nothing more yet:
    /// no monitor, no links, no faults, not stopped.
    pub fn new(
        scenario: &'a muv_fleet::scenario::Scenario,
        controller: ControllerKind,
        mode: RunMode,
        steps: u64,
        counts: &'a [FollowerCount],
    ) -> Self {
        RunFacts {
            scenario,
            controller,
            mode,
            steps,
            wall_s: 0.0,
            counts,
            counted: None,
            links: Vec::new(),
            medium: None,
            faults: Vec::new(),
            interrupted: false,
            deadline_misses: 0,
            diverged: None,
            no_space: None,
            stopped: None,
        }
    }
}

impl RunInfo {
    /// The run-level facts of the report, from what the runtime knew: the one place a
    /// [`RunInfo`] of a run is made. The thrust messages are those counted, else the
    /// followers' events; the state messages and edge loads follow from the scenario and the
    /// samples run, at [`wire::STATE_BYTES`](muv_fleet::wire::STATE_BYTES) a state; the faults
    /// gain the scenario's thruster faults and are sorted.
    pub fn assemble(facts: RunFacts<'_>) -> RunInfo {
        let scenario = facts.scenario;
        let state_bytes = muv_fleet::wire::STATE_BYTES as u64;
        let sent = facts.counted.unwrap_or_else(|| logical_messages(facts.counts).0);
        let mut messages = thrust_messages(&sent);
        messages.extend(state_messages(scenario, facts.steps, state_bytes));
        let mut faults = facts.faults;
        faults.extend(thruster_faults_run(scenario, facts.steps));
        faults.sort();
        RunInfo {
            scenario: scenario.file.scenario.name.clone(),
            controller: facts.controller,
            mode: facts.mode,
            dt: scenario.dt(),
            steps: facts.steps,
            thrust_limit: scenario.vehicle.thrusters.limit,
            wall_s: facts.wall_s,
            sent,
            messages,
            edges: edge_loads(scenario, facts.counts, state_bytes),
            links: facts.links,
            medium: facts.medium,
            faults,
            interrupted: facts.interrupted,
            deadline_misses: facts.deadline_misses,
            diverged: facts.diverged,
            thruster_faults: thruster_fault_infos(scenario),
            no_space: facts.no_space,
            stopped: facts.stopped,
        }
    }

    /// The run-level facts a written report holds, for deriving its views again from the
    /// recordings (`muv export DIR --csv`): the counts of messages are not needed there.
    pub fn of_report(report: &Report, scenario: &muv_fleet::scenario::Scenario) -> RunInfo {
        RunInfo {
            scenario: report.scenario.clone(),
            controller: report.controller,
            mode: report.mode,
            dt: report.dt,
            steps: report.steps,
            thrust_limit: scenario.vehicle.thrusters.limit,
            wall_s: report.wall_s,
            sent: BTreeMap::new(),
            messages: BTreeMap::new(),
            edges: Vec::new(),
            links: Vec::new(),
            medium: report.medium.clone(),
            faults: report.faults.clone(),
            interrupted: report.interrupted,
            deadline_misses: report.deadline_misses,
            diverged: report.diverged.clone(),
            thruster_faults: thruster_fault_infos(scenario),
            no_space: report.no_space.clone(),
            stopped: report.stopped.clone(),
        }
    }

    /// The first sample the metrics leave out: the one where the run diverged or could not be
    /// recorded (`u64::MAX` for a run that did neither).
    pub fn end(&self) -> u64 {
        let diverged = self.diverged.as_ref().map_or(u64::MAX, |d| d.step);
        diverged.min(self.no_space.as_ref().map_or(u64::MAX, |n| n.step))
    }
}

/// The scenario's `[[thruster_fault]]`s with whether the thrusters left at each one's sample
/// span the six degrees of freedom ([`muv_paper::allocation::Allocation::weighted`] with the
/// weights of every fault of that follower active then) and how its follower allocates.
pub fn thruster_fault_infos(scenario: &muv_fleet::scenario::Scenario) -> Vec<ThrusterFaultInfo> {
    let dt = scenario.dt();
    let faults = &scenario.file.thruster_faults;
    let aware = scenario.file.controller.fault_aware;
    faults
        .iter()
        .map(|f| {
            let start = f.start(dt);
            // What works at `start`: the fleet's known weights with no delay.
            let w = muv_fleet::engine::known_weights(faults, f.follower, start, 0, dt).unwrap_or([1.0; 8]);
            let spans_6dof = scenario.allocation.weighted(&w.into()).1;
            let allocation = match (aware, spans_6dof) {
                (false, _) => AllocationKind::Unaware,
                (true, true) => AllocationKind::Weighted,
                (true, false) => AllocationKind::LeastSquares,
            };
            ThrusterFaultInfo { fault: *f, start, spans_6dof, allocation }
        })
        .collect()
}

/// ‖η̃‖ of a sample.
pub fn formation_error(s: &FollowerSample) -> f64 {
    Vector6::from(s.eta_tilde).norm()
}

/// Computes the report of a run from its record in memory (the metrics of each follower as
/// [`FollowerMetrics`] computes them in one pass).
pub fn build(info: &RunInfo, record: &RunRecord) -> Report {
    // A diverged run's metrics cover the samples before the divergence: the sample where a
    // follower's numbers stopped being numbers is recorded, but is no result.
    let end = info.end();
    let followers = record
        .followers
        .iter()
        .map(|(id, samples)| {
            let mut m = FollowerMeters::new(*id, info, !record.thrusters.is_empty());
            samples.iter().take_while(|s| s.step < end).for_each(|s| m.push(s));
            record.thrusters.iter().filter(|r| r.follower == *id && r.step < end).for_each(|r| m.applied(r));
            m.finish(info)
        })
        .collect();
    build_with(info, followers)
}

/// Everything a follower's entry of `report.json` is computed from, one sample at a time: its
/// [`FollowerMetrics`], and what followed each of its thruster faults and its last restart
/// ([`AfterMeter`]). Feed it the follower's samples before the divergence, in step order, and
/// its applied thrust ([`ThrustRow`](crate::record::ThrustRow)) of the same samples.
#[derive(Debug, Clone)]
pub struct FollowerMeters {
    metrics: FollowerMetrics,
    faults: Vec<(ThrusterFaultInfo, AfterMeter)>,
    restart: Option<AfterMeter>,
}

impl FollowerMeters {
    /// Nothing seen yet of follower `id` of the run `info` describes; `applied`: whether the
    /// run records the applied thrust (runs with thruster faults).
    pub fn new(id: u32, info: &RunInfo, applied: bool) -> Self {
        let faults = info
            .thruster_faults
            .iter()
            .filter(|t| t.fault.follower == id)
            .map(|t| (t.clone(), AfterMeter::new(t.start, info, applied)))
            .collect();
        let restart = info.faults.iter().rfind(|x| x.follower == id && x.kind == FaultKind::Restart);
        let restart = restart.map(|x| AfterMeter::new((x.at_s / info.dt).round() as u64, info, applied));
        FollowerMeters { metrics: FollowerMetrics::new(id, info), faults, restart }
    }

    /// The follower's next sample.
    pub fn push(&mut self, s: &FollowerSample) {
        self.metrics.push(s);
        self.faults.iter_mut().map(|(_, m)| m).chain(self.restart.as_mut()).for_each(|m| m.push(s));
    }

    /// The forces the follower's thrusters gave over one sample.
    pub fn applied(&mut self, r: &crate::record::ThrustRow) {
        self.faults.iter_mut().map(|(_, m)| m).chain(self.restart.as_mut()).for_each(|m| m.applied(r));
    }

    /// The follower's entry of `report.json`.
    pub fn finish(self, info: &RunInfo) -> FollowerReport {
        let dt = info.dt;
        let mut f = self.metrics.finish(info);
        f.thruster_faults = self
            .faults
            .into_iter()
            .map(|(t, m)| ThrusterFaultReport {
                thruster: t.fault.thruster,
                mode: t.fault.mode,
                scale: t.fault.scale.filter(|_| t.fault.mode == muv_fleet::fault::ThrusterMode::Scale),
                at_s: t.start as f64 * dt,
                until_s: t.fault.until_s.map(|_| t.fault.end(dt) as f64 * dt),
                spans_6dof: t.spans_6dof,
                allocation: t.allocation,
                after: m.finish(),
            })
            .collect();
        f.after_restart = self.restart.map(AfterMeter::finish);
        f
    }
}

/// A follower's numbers from sample `start` on ([`AfterFault`]), one sample at a time.
#[derive(Debug, Clone)]
pub struct AfterMeter {
    start: u64,
    dt: f64,
    limit: f64,
    saturated: u64,
    samples: u64,
    squares: f64,
    settling: Settling,
    /// The largest applied force seen; `None` when the run records none.
    max_applied: Option<f64>,
}

impl AfterMeter {
    /// From sample `start` of the run `info` describes; `applied`: whether the run records the
    /// applied thrust.
    pub fn new(start: u64, info: &RunInfo, applied: bool) -> Self {
        AfterMeter {
            start,
            dt: info.dt,
            limit: info.thrust_limit,
            saturated: 0,
            samples: 0,
            squares: 0.0,
            settling: Settling::Empty,
            max_applied: applied.then_some(0.0),
        }
    }

    /// The follower's next sample (those before `start` count for nothing).
    pub fn push(&mut self, s: &FollowerSample) {
        if s.step < self.start {
            return;
        }
        let limit = self.limit;
        self.saturated += u64::from(s.thrust.iter().any(|f| f.abs() > limit));
        let e = formation_error(s);
        self.samples += 1;
        self.squares += e.powi(2);
        self.settling = self.settling.after(s.step, e);
    }

    /// The forces the follower's thrusters gave over one sample.
    pub fn applied(&mut self, r: &crate::record::ThrustRow) {
        if r.step >= self.start
            && let Some(m) = self.max_applied.as_mut()
        {
            *m = r.applied.iter().fold(*m, |m, f| m.max(f.abs()));
        }
    }

    /// What followed.
    pub fn finish(self) -> AfterFault {
        let at_s = self.start as f64 * self.dt;
        let rms = (self.samples > 0).then(|| (self.squares / self.samples as f64).sqrt()).filter(|x| x.is_finite());
        let settling_after_s = match self.settling {
            Settling::Empty | Settling::Not => None,
            Settling::Always(_) => Some(0.0),
            Settling::Since(k) => Some(k as f64 * self.dt - at_s),
        };
        AfterFault {
            saturated_steps: self.saturated,
            max_applied_thrust_n: self.max_applied,
            rms_formation_error_after: rms,
            settling_after_s,
        }
    }
}

/// The report of a run whose followers' metrics are already computed (in scenario order).
pub fn build_with(info: &RunInfo, followers: Vec<FollowerReport>) -> Report {
    let duration_s = info.steps as f64 * info.dt;
    Report {
        schema: SCHEMA.into(),
        scenario: info.scenario.clone(),
        controller: info.controller,
        mode: info.mode,
        dt: info.dt,
        steps: info.steps,
        duration_s,
        wall_s: info.wall_s,
        // 0 when the wall time is too short to measure: JSON has no ∞.
        realtime_factor: if info.wall_s > 0.0 { duration_s / info.wall_s } else { 0.0 },
        followers,
        messages: info.messages.clone(),
        edges: info.edges.clone(),
        links: info.links.clone(),
        medium: info.medium.clone(),
        faults: info.faults.clone(),
        interrupted: info.interrupted,
        deadline_misses: info.deadline_misses,
        bounds: None,
        runtime: None,
        diverged: info.diverged.clone(),
        no_space: info.no_space.clone(),
        stopped: info.stopped.clone(),
    }
}

/// Where a follower's ‖η̃‖ last stood at or above [`SETTLING_THRESHOLD`], as its samples go by.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Settling {
    /// No sample yet.
    Empty,
    /// Never at or above the threshold: settled from its first sample (this step).
    Always(u64),
    /// At or above it at the latest sample seen.
    Not,
    /// Below it since this step (the sample after the last one at or above it).
    Since(u64),
}

impl Settling {
    /// After one more sample, at `step`, of ‖η̃‖ = `e`.
    fn after(self, step: u64, e: f64) -> Settling {
        match (self, e >= SETTLING_THRESHOLD) {
            (_, true) => Settling::Not,
            (Settling::Empty, false) => Settling::Always(step),
            (Settling::Not, false) => Settling::Since(step),
            (settled, false) => settled,
        }
    }
}

/// A follower's report metrics, computed one sample at a time (its samples in step order, those
/// of a diverged run up to the divergence): memory that does not grow with the run. The one
/// implementation behind `report.json`'s `followers`, in every runtime and in `muv sweep`.
#[derive(Debug, Clone, PartialEq)]
pub struct FollowerMetrics {
    id: u32,
    dt: f64,
    limit: f64,
    events: u64,
    ran: u64,
    /// The previous event's step (for the inter-event intervals).
    last_event: Option<u64>,
    gaps: u64,
    gap_sum: f64,
    gap_min: Option<f64>,
    gap_max: Option<f64>,
    counts: Vec<u64>,
    late: u64,
    late_sum: f64,
    settling: Settling,
    last_error: Option<f64>,
    max_thrust: f64,
    saturated: u64,
}

impl FollowerMetrics {
    /// No sample yet, for follower `id` of the run `info` describes.
    pub fn new(id: u32, info: &RunInfo) -> Self {
        FollowerMetrics {
            id,
            dt: info.dt,
            limit: info.thrust_limit,
            events: 0,
            ran: 0,
            last_event: None,
            gaps: 0,
            gap_sum: 0.0,
            gap_min: None,
            gap_max: None,
            counts: Vec::new(),
            late: 0,
            late_sum: 0.0,
            settling: Settling::Empty,
            last_error: None,
            max_thrust: 0.0,
            saturated: 0,
        }
    }

    /// The follower's next sample (in step order).
    pub fn push(&mut self, s: &FollowerSample) {
        let dt = self.dt;
        self.ran += 1;
        if s.event {
            self.events += 1;
            // As `record::intervals`: a restarted process numbers from 1 again, and the dead
            // time before its first command is no interval of the trigger.
            if let Some(p) = self.last_event
                && s.seq != 1
            {
                let g = (s.step - p) as f64 * dt;
                self.gaps += 1;
                self.gap_sum += g;
                self.gap_min = Some(self.gap_min.map_or(g, |m| m.min(g)));
                self.gap_max = Some(self.gap_max.map_or(g, |m| m.max(g)));
                let bin = (g / HISTOGRAM_BIN_S + 1e-9).floor() as usize;
                if self.counts.len() <= bin {
                    self.counts.resize(bin + 1, 0);
                }
                self.counts[bin] += 1;
            }
            self.last_event = Some(s.step);
        }
        let e = formation_error(s);
        if s.step as f64 * dt >= RMS_FROM_S {
            self.late += 1;
            self.late_sum += e.powi(2);
        }
        self.settling = self.settling.after(s.step, e);
        self.last_error = Some(e);
        let limit = self.limit;
        self.max_thrust = s.thrust.iter().fold(self.max_thrust, |m, f| m.max(f.abs().min(limit)));
        self.saturated += u64::from(s.thrust.iter().any(|f| f.abs() > limit));
    }

    /// The follower's entry of `report.json`.
    pub fn finish(self, info: &RunInfo) -> FollowerReport {
        let dt = self.dt;
        let id = self.id;
        let inter = IntervalStats {
            min: self.gap_min,
            mean: (self.gaps > 0).then(|| self.gap_sum / self.gaps as f64),
            max: self.gap_max,
        };
        let rms = (self.late > 0).then(|| (self.late_sum / self.late as f64).sqrt());
        let settling_time_s = match self.settling {
            Settling::Empty | Settling::Not => None,
            Settling::Always(k) | Settling::Since(k) => Some(k as f64 * dt),
        };
        let sent = info.sent.get(&id).copied().unwrap_or_default();
        let died = info
            .faults
            .iter()
            // 0 is no follower's id: the deaths of other processes never match.
            .filter(|f| f.follower == id && f.kind.is_death())
            .filter_map(|f| f.detected_at_s)
            .next_back();
        let restarted =
            info.faults.iter().filter(|f| f.follower == id && f.kind == FaultKind::Restart).map(|f| f.at_s).next_back();
        let ran = self.ran;
        FollowerReport {
            id,
            events: self.events,
            steps_run: ran,
            savings_pct: if ran > 0 { 100.0 * (1.0 - self.events as f64 / ran as f64) } else { 0.0 },
            inter_event_s: inter,
            inter_event_histogram: Histogram { bin_s: HISTOGRAM_BIN_S, counts: self.counts },
            // The samples are finite (a run stops at the first that is not), but a square can
            // still overflow: JSON would write ∞ as null, which means "none" here.
            rms_formation_error_after_20s: rms.filter(|x| x.is_finite()),
            final_formation_error: self.last_error.filter(|x| x.is_finite()),
            settling_time_s,
            max_thrust_n: self.max_thrust,
            saturated_steps: self.saturated,
            alive_at_end: match (died, restarted) {
                (Some(d), Some(r)) => r > d,
                (Some(_), None) => false,
                _ => true,
            },
            died_at_s: died,
            restarted_at_s: restarted,
            messages_sent: sent.count,
            bytes_sent: sent.bytes,
            thruster_faults: Vec::new(),
            after_restart: None,
            program: None,
            recording_missing: None,
        }
    }
}

/// How much of a follower a run recorded: its samples, and of them events.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FollowerCount {
    /// The follower.
    pub id: u32,
    /// Samples it ran.
    pub samples: u64,
    /// Samples whose command it sent.
    pub events: u64,
}

/// The counts of every follower of `record` (scenario order).
pub fn follower_counts(record: &RunRecord) -> Vec<FollowerCount> {
    record
        .followers
        .iter()
        .map(|(id, samples)| FollowerCount {
            id: *id,
            samples: samples.len() as u64,
            events: samples.iter().filter(|s| s.event).count() as u64,
        })
        .collect()
}

/// The state reads of every edge of `scenario`'s graph, from the samples each follower ran.
pub fn edge_loads(
    scenario: &muv_fleet::scenario::Scenario,
    counts: &[FollowerCount],
    state_bytes: u64,
) -> Vec<EdgeLoad> {
    let mut out = Vec::new();
    for c in counts {
        if let Some(spec) = scenario.follower(c.id) {
            for n in &spec.neighbours {
                out.push(EdgeLoad {
                    reader: c.id,
                    source: n.id,
                    samples_read: c.samples,
                    bytes_read: c.samples * state_bytes,
                });
            }
        }
    }
    out
}

/// The thrust services' load (`vehicle/<id>/thrust`) from each follower's count: one service
/// per follower, so the per-service table is derived, never counted twice.
pub fn thrust_messages(per_follower: &BTreeMap<u32, MessageCount>) -> BTreeMap<String, MessageCount> {
    per_follower.iter().map(|(id, c)| (format!("vehicle/{id}/thrust"), *c)).collect()
}

/// The states' logical load: one broadcast per vehicle per step (over iceoryx2 they travel
/// together, one fleet sample a step).
pub fn state_messages(
    scenario: &muv_fleet::scenario::Scenario,
    steps: u64,
    state_bytes: u64,
) -> BTreeMap<String, MessageCount> {
    std::iter::once(0)
        .chain(scenario.follower_ids())
        .map(|id| (format!("vehicle/{id}/state"), MessageCount { count: steps, bytes: steps * state_bytes }))
        .collect()
}

/// Where and why a run left the model's domain (docs/model.md §5, "Divergence"), as the report,
/// `muv report`, the figures and the sweep state it: `follower 2: ν not finite at t = 4.81 s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Diverged {
    /// t_k of the sample where a check failed, s.
    pub at_s: f64,
    /// That sample, k: the metrics cover the samples before it.
    pub step: u64,
    /// The vehicle (0 = the leader).
    pub follower: u32,
    /// What failed, e.g. `ν not finite` or `speed 738 m/s, beyond scenario.max_speed_mps = 100 m/s`.
    pub what: String,
}

impl std::fmt::Display for Diverged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use muv_fleet::engine::divergence::{short_time, vehicle_name};
        write!(f, "{}: {} at t = {} s", vehicle_name(self.follower), self.what, short_time(self.at_s))
    }
}

impl From<muv_fleet::engine::Divergence> for Diverged {
    fn from(d: muv_fleet::engine::Divergence) -> Self {
        Diverged { at_s: d.at_s, step: d.step, follower: d.follower, what: d.what.to_string() }
    }
}

/// The end of a run whose disk filled (report.json's `no_space`): the file that had no room,
/// and the first sample that could not be recorded; the report covers the `step` samples before.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NoSpace {
    /// The file, by its name in the run directory (`states.bin`, `follower-2.bin`, …).
    pub file: String,
    /// The sample that could not be recorded, k: the metrics cover the samples before it.
    pub step: u64,
    /// Its time t_k, s.
    pub at_s: f64,
}

impl NoSpace {
    /// The end of a run at sample `step` (of `dt` s) because `path` had no room.
    pub fn at(path: &std::path::Path, step: u64, dt: f64) -> NoSpace {
        let file = path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned());
        NoSpace { file, step, at_s: step as f64 * dt }
    }
}

/// Age of the states a receiver used, s: one value per sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct AgeStats {
    /// Mean age, s.
    pub mean: f64,
    /// 99th percentile (the smallest age at least 99 % of the samples were at or below), s.
    pub p99: f64,
    /// Largest age, s.
    pub max: f64,
}

/// What the link of one directed edge j → i (i reads j) did over a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LinkReport {
    /// j, the sender (0 = leader).
    pub from: u32,
    /// i, the receiver.
    pub to: u32,
    /// Packets j offered to the link.
    pub sent: u64,
    /// Packets that arrived.
    pub delivered: u64,
    /// Packets lost (loss model, or replaced on a busy `latest` link).
    pub dropped: u64,
    /// Packets i was out of range for.
    pub dropped_out_of_range: u64,
    /// The longest run of consecutive packets that did not arrive.
    pub max_consecutive_dropped: u64,
    /// Packets still queued or travelling when the run ended.
    pub in_flight: u64,
    /// Shared channel: packets lost at i because another reception overlapped them (absent
    /// when 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub collisions: u64,
    /// Shared channel: packets lost because i was transmitting as they arrived (absent when 0).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub half_duplex: u64,
    /// Age of the state of j that i used, per sample.
    pub age_s: AgeStats,
    /// What j offered: sent × packet bits / duration, bit/s.
    pub offered_bps: f64,
    /// The link's capacity, bit/s (0: unlimited).
    pub bitrate_bps: f64,
    /// offered / capacity (0 when unlimited).
    pub utilisation: f64,
    /// Whether j offered more than the link can carry.
    pub saturated: bool,
}

/// The report's `links` from the network's counts; `duration_s` is the simulated time run.
pub fn link_reports(
    stats: &[(u32, u32, muv_fleet::link::LinkParams, muv_fleet::link::EdgeStats)],
    dt: f64,
    duration_s: f64,
) -> Vec<LinkReport> {
    stats
        .iter()
        .map(|(from, to, params, s)| {
            let samples: u64 = s.ages.values().sum();
            let mean = if samples == 0 {
                0.0
            } else {
                s.ages.iter().map(|(age, n)| *age as f64 * *n as f64).sum::<f64>() / samples as f64 * dt
            };
            let mut p99 = 0.0;
            let mut seen = 0;
            for (age, n) in &s.ages {
                seen += n;
                if seen * 100 >= samples * 99 {
                    p99 = *age as f64 * dt;
                    break;
                }
            }
            let max = s.ages.keys().next_back().map_or(0.0, |a| *a as f64 * dt);
            let offered_bps = if duration_s > 0.0 {
                s.sent as f64 * f64::from(params.packet_bytes()) * 8.0 / duration_s
            } else {
                0.0
            };
            let utilisation = if params.bitrate_bps > 0.0 { offered_bps / params.bitrate_bps } else { 0.0 };
            LinkReport {
                from: *from,
                to: *to,
                sent: s.sent,
                delivered: s.delivered,
                dropped: s.dropped,
                dropped_out_of_range: s.dropped_out_of_range,
                max_consecutive_dropped: s.max_consecutive_dropped,
                in_flight: s.in_flight,
                collisions: s.collisions,
                half_duplex: s.half_duplex,
                age_s: AgeStats { mean, p99, max },
                offered_bps,
                bitrate_bps: params.bitrate_bps,
                utilisation,
                saturated: params.bitrate_bps > 0.0 && offered_bps > params.bitrate_bps,
            }
        })
        .collect()
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// What the shared channel did over a run (report.json's `medium`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MediumReport {
    /// The MAC scheme (`none`, `tdma`, `aloha`).
    pub scheme: muv_fleet::link::mac::MacScheme,
    /// `tdma`: a slot's length, s (0 otherwise).
    pub slot_s: f64,
    /// One packet's time on the air, s.
    pub packet_airtime_s: f64,
    /// Share of the run some transmission was on the air, in [0, 1].
    pub busy_share: f64,
    /// Share of the run the channel was silent: 1 − `busy_share`.
    pub idle_share: f64,
    /// Per vehicle, the leader first.
    pub vehicles: Vec<VehicleAirtime>,
    /// Per follower, what it lost to the shared channel, summed over its edges.
    pub receivers: Vec<ReceiverLosses>,
}

/// One vehicle's use of the shared channel.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VehicleAirtime {
    /// The vehicle (0 = leader).
    pub id: u32,
    /// Transmissions it started.
    pub transmissions: u64,
    /// Its time on the air, s (a transmission counted whole when it starts).
    pub airtime_s: f64,
    /// `airtime_s` / the run's duration.
    pub utilisation: f64,
}

/// What one receiver lost to the shared channel.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ReceiverLosses {
    /// The follower.
    pub id: u32,
    /// Its neighbours' packets lost to an overlapping reception.
    pub collisions: u64,
    /// Its neighbours' packets lost while it transmitted.
    pub half_duplex: u64,
}

/// The report's `medium` from the channel's counts and the edges' reports; `duration_s` is
/// the simulated time run.
pub fn medium_report(
    stats: &muv_fleet::link::medium::MediumStats,
    links: &[LinkReport],
    duration_s: f64,
) -> MediumReport {
    let share = |s: f64| if duration_s > 0.0 { (s / duration_s).clamp(0.0, 1.0) } else { 0.0 };
    // What of the last transmissions lies past the run's end is not the run's.
    let busy = share(stats.busy_s - (stats.busy_until_s - duration_s).max(0.0));
    let mut receivers: Vec<ReceiverLosses> = Vec::new();
    for l in links {
        match receivers.iter_mut().find(|r| r.id == l.to) {
            Some(r) => {
                r.collisions += l.collisions;
                r.half_duplex += l.half_duplex;
            }
            None => receivers.push(ReceiverLosses { id: l.to, collisions: l.collisions, half_duplex: l.half_duplex }),
        }
    }
    MediumReport {
        scheme: stats.scheme,
        slot_s: stats.slot_s,
        packet_airtime_s: stats.airtime_s,
        busy_share: busy,
        idle_share: 1.0 - busy,
        vehicles: stats
            .modems
            .iter()
            .map(|m| VehicleAirtime {
                id: m.id,
                transmissions: m.transmissions,
                airtime_s: m.airtime_s,
                utilisation: if duration_s > 0.0 { m.airtime_s / duration_s } else { 0.0 },
            })
            .collect(),
        receivers,
    }
}

/// The thrust messages of a run in which each follower sends one command per event: per
/// follower and per service (in one process these are the messages a run of one process per
/// follower would send).
pub fn logical_messages(counts: &[FollowerCount]) -> (BTreeMap<u32, MessageCount>, BTreeMap<String, MessageCount>) {
    let per_follower: BTreeMap<u32, MessageCount> = counts
        .iter()
        .map(|c| (c.id, MessageCount { count: c.events, bytes: c.events * muv_fleet::wire::THRUST_BYTES as u64 }))
        .collect();
    let services = thrust_messages(&per_follower);
    (per_follower, services)
}

/// The kills and restarts of `plan` in a one-process run that ran `steps_run` samples: every one
/// planned before then happens, and is seen, at exactly its sample (one planned later, in a run
/// that stopped or diverged first, did not happen).
pub fn fault_log(plan: &muv_fleet::fault::FaultPlan, dt: f64, steps_run: u64) -> Vec<Fault> {
    use muv_fleet::fault::FaultAt;
    let at = |f: &FaultAt| f.step(dt) as f64 * dt;
    let ran = |f: &&FaultAt| f.step(dt) < steps_run;
    let fault = |kind, policy, f: &FaultAt| Fault {
        kind,
        follower: f.id,
        at_s: at(f),
        detected_at_s: Some(at(f)),
        policy,
        duration_s: None,
    };
    let kills = plan.kills.iter().filter(ran).map(|f| fault(FaultKind::Kill, Some(plan.on_death), f));
    let restarts = plan.restarts.iter().filter(ran).map(|f| fault(FaultKind::Restart, None, f));
    // In no order: `RunInfo::assemble` puts a run's faults in theirs.
    kills.chain(restarts).collect()
}

/// The scenario's thruster faults (kind `thruster`) that start within the `steps_run` samples a
/// run ran: they happen in the plant at their samples, in either runtime.
fn thruster_faults_run(scenario: &muv_fleet::scenario::Scenario, steps_run: u64) -> impl Iterator<Item = Fault> + '_ {
    let dt = scenario.dt();
    let c = &scenario.file.controller;
    let delay = (c.diagnosis_delay_s / dt).round() * dt;
    scenario.file.thruster_faults.iter().filter(move |f| f.start(dt) < steps_run).map(move |f| {
        let at_s = f.start(dt) as f64 * dt;
        Fault {
            kind: FaultKind::Thruster,
            follower: f.follower,
            at_s,
            detected_at_s: c.fault_aware.then_some(at_s + delay),
            policy: None,
            duration_s: f.until_s.map(|_| (f.end(dt) - f.start(dt)) as f64 * dt),
        }
    })
}
