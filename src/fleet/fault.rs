//! Faults of a run (docs/runtime.md §4): which follower is killed and restarted when, and what a dead
//! vehicle's thrusters do.
//!
//! The plan is plain data shared by both runtimes: `muv run` turns a kill into a SIGKILL of the
//! follower's process and a restart into a new process; `muv sim` stops and restarts the
//! follower's controller inside [`crate::engine::Engine`] at exactly those samples, with no
//! start-up delay. A plan with kills only gives the same numbers in both, byte for byte.

use serde::{Deserialize, Serialize};

use muv_paper::math::Num;

/// What happens to a dead follower's thrusters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DeathPolicy {
    /// All thrusters off: the vehicle drifts under disturbance and restoring forces.
    #[default]
    Zero,
    /// The last command is kept.
    Hold,
}

/// `<follower>@<sim-seconds>` of `--kill` and `--restart`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FaultAt {
    /// The follower.
    pub id: u32,
    /// Simulated time, s.
    pub t: f64,
}

impl FaultAt {
    /// The sample at which it happens: the nearest t_k = k·dt.
    ///
    /// ```
    /// let f: muv_fleet::fault::FaultAt = "2@0.305".parse().unwrap();
    /// assert_eq!(f.step(0.01), 31);
    /// ```
    pub fn step(&self, dt: f64) -> u64 {
        (self.t / dt).round() as u64
    }
}

impl std::str::FromStr for FaultAt {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (id, t) =
            s.split_once('@').ok_or_else(|| format!("`{s}`: expected <follower>@<sim-seconds>, e.g. 2@40"))?;
        let id = id.trim().parse().map_err(|_| format!("`{s}`: `{id}` is not a follower id"))?;
        let t: f64 = t.trim().parse().map_err(|_| format!("`{s}`: `{t}` is not a time in seconds"))?;
        if !(t.is_finite() && t >= 0.0) {
            return Err(format!("`{s}`: the time must be ≥ 0 s"));
        }
        Ok(FaultAt { id, t })
    }
}

impl std::fmt::Display for FaultAt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}@{}", self.id, Num(self.t))
    }
}

/// The two faults a plan injects, named by their flag in messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FaultAction {
    /// `--kill`: the follower's controller stops (its process gets SIGKILL in `muv run`).
    Kill,
    /// `--restart`: a new controller (a new process) takes a killed follower back.
    Restart,
}

impl FaultAction {
    /// The flag that asks for it: `--kill` or `--restart`.
    pub fn flag(self) -> &'static str {
        match self {
            FaultAction::Kill => "--kill",
            FaultAction::Restart => "--restart",
        }
    }
}

impl std::fmt::Display for FaultAction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.flag())
    }
}

/// Why a [`FaultPlan`] does not fit its scenario ([`FaultPlan::validate`]); the message names
/// the flag and its value, e.g. `--kill 7@30: the scenario has no follower 7`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// The follower of a fault is not in the scenario.
    #[error("{action} {at}: the scenario has no follower {}", at.id)]
    NoSuchFollower {
        /// Kill or restart.
        action: FaultAction,
        /// The fault as given.
        at: FaultAt,
    },
    /// A fault is at or after the end of the run.
    #[error("{action} {at}: not before the end of the run ({} s)", Num(*duration_s))]
    AfterTheEnd {
        /// Kill or restart.
        action: FaultAction,
        /// The fault as given.
        at: FaultAt,
        /// The run's duration, s.
        duration_s: f64,
    },
    /// A fault before the end of the run whose time rounds to a sample the run does not reach
    /// (e.g. 4.999 s of a 5 s run at dt = 0.01 s is sample 500; the last is 499): it would never
    /// happen.
    #[error(
        "{action} {at}: {} s is sample {step}, after the run's last sample (k = {last}, t = {} s)",
        Num(at.t), Num::sample_time(*last, *dt_s)
    )]
    NoSample {
        /// Kill or restart.
        action: FaultAction,
        /// The fault as given.
        at: FaultAt,
        /// The sample its time rounds to.
        step: u64,
        /// The run's last sample.
        last: u64,
        /// The sample period, s.
        dt_s: f64,
    },
    /// Two faults of one follower round to the same sample.
    #[error("--kill/--restart {at}: follower {} has another fault on the same sample", at.id)]
    SameSample {
        /// The later of the two in the follower's timeline.
        at: FaultAt,
    },
    /// A kill of a follower that is dead then.
    #[error("--kill {at}: follower {} is already dead then (killed at {} s)", at.id, Num(killed.t))]
    AlreadyDead {
        /// The refused kill.
        at: FaultAt,
        /// The kill it is dead from.
        killed: FaultAt,
    },
    /// A restart of a follower that is alive then.
    #[error("--restart {at}: follower {} is alive then (no --kill before it)", at.id)]
    NotDead {
        /// The refused restart.
        at: FaultAt,
    },
    /// A `--thruster-fault` that does not fit the scenario.
    #[error("--thruster-fault {fault}: {field}: {reason}")]
    Thruster {
        /// The fault as given.
        fault: ThrusterFault,
        /// The field of `[[thruster_fault]]` it is wrong in.
        field: &'static str,
        /// Why.
        reason: String,
    },
}

/// What a failed thruster does (`mode` of a `[[thruster_fault]]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ThrusterMode {
    /// It gives no force.
    Off,
    /// It stays at the force it gave at the fault's sample.
    Stuck,
    /// It gives `scale` times its (clamped) command.
    Scale,
}

impl ThrusterMode {
    /// The name in files, flags and reports.
    pub fn name(self) -> &'static str {
        match self {
            ThrusterMode::Off => "off",
            ThrusterMode::Stuck => "stuck",
            ThrusterMode::Scale => "scale",
        }
    }
}

/// The number of thrusters of the vehicle (E is 6×8, eq. 44); a fault names one of 1…8.
pub const THRUSTERS: u32 = 8;

/// One `[[thruster_fault]]` (or `--thruster-fault F:T@S=MODE[,until:S2]`): thruster `thruster`
/// of follower `follower` fails at `at_s` and, with `until_s`, recovers then.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrusterFault {
    /// The follower's id.
    pub follower: u32,
    /// The thruster, 1…8 (the columns of E, docs/model.md §1).
    pub thruster: u32,
    /// When it fails, s of simulated time (the nearest sample).
    pub at_s: f64,
    /// What it does from then on.
    pub mode: ThrusterMode,
    /// The factor of mode `scale`, dimensionless, ≥ 0 (ignored by the other modes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// When it works again, s (the nearest sample; none: for the rest of the run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until_s: Option<f64>,
}

impl ThrusterFault {
    /// The first sample it is failed at.
    pub fn start(&self, dt: f64) -> u64 {
        (self.at_s / dt).round() as u64
    }

    /// The first sample it works again at (`u64::MAX`: never).
    pub fn end(&self, dt: f64) -> u64 {
        self.until_s.map_or(u64::MAX, |t| (t / dt).round() as u64)
    }

    /// What the thruster gives for its force `force` (clamped command) while failed, with
    /// `stuck` the force it gave at the fault's sample.
    #[inline]
    pub fn force(&self, force: f64, stuck: f64) -> f64 {
        match self.mode {
            ThrusterMode::Off => 0.0,
            ThrusterMode::Stuck => stuck,
            ThrusterMode::Scale => self.scale.unwrap_or(1.0) * force,
        }
    }

    /// The share of its command the follower can count on once it knows (0 for off and stuck:
    /// a stuck thruster does not follow the command).
    pub fn weight(&self) -> f64 {
        match self.mode {
            ThrusterMode::Off | ThrusterMode::Stuck => 0.0,
            ThrusterMode::Scale => self.scale.unwrap_or(1.0),
        }
    }
}

impl std::str::FromStr for ThrusterFault {
    type Err = String;
    /// `F:T@S=off|stuck|scale:X[,until:S2]`, e.g. `2:3@40=scale:0.5,until:80`.
    fn from_str(s: &str) -> Result<Self, String> {
        let usage = || format!("`{s}`: expected <follower>:<thruster>@<seconds>=off|stuck|scale:X[,until:<seconds>]");
        let (who, what) = s.split_once('=').ok_or_else(usage)?;
        let (ft, at) = who.split_once('@').ok_or_else(usage)?;
        let (f, t) = ft.split_once(':').ok_or_else(usage)?;
        let follower = f.trim().parse().map_err(|_| format!("`{s}`: `{f}` is not a follower id"))?;
        let thruster = t.trim().parse().map_err(|_| format!("`{s}`: `{t}` is not a thruster number"))?;
        let at_s = at.trim().parse().map_err(|_| format!("`{s}`: `{at}` is not a time in seconds"))?;
        let mut parts = what.split(',');
        let mode = parts.next().unwrap_or_default().trim();
        let (mode, scale) = match mode.split_once(':') {
            Some(("scale", x)) => {
                (ThrusterMode::Scale, Some(x.trim().parse().map_err(|_| format!("`{s}`: `{x}` is not a factor"))?))
            }
            None if mode == "off" => (ThrusterMode::Off, None),
            None if mode == "stuck" => (ThrusterMode::Stuck, None),
            _ => return Err(format!("`{s}`: unknown mode `{mode}`: expected off, stuck or scale:X")),
        };
        let mut until_s = None;
        for p in parts {
            match p.trim().split_once(':') {
                Some(("until", _)) if until_s.is_some() => {
                    return Err(format!("`{s}`: until is given twice: a fault has one recovery"));
                }
                Some(("until", u)) => {
                    until_s = Some(u.trim().parse().map_err(|_| format!("`{s}`: `{u}` is not a time in seconds"))?)
                }
                _ => return Err(format!("`{s}`: unknown `{p}`: expected until:<seconds>")),
            }
        }
        Ok(ThrusterFault { follower, thruster, at_s, mode, scale, until_s })
    }
}

impl std::fmt::Display for ThrusterFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:{}@{}={}", self.follower, self.thruster, Num(self.at_s), self.mode.name())?;
        if let (ThrusterMode::Scale, Some(x)) = (self.mode, self.scale) {
            write!(f, ":{}", Num(x))?;
        }
        if let Some(u) = self.until_s {
            write!(f, ",until:{}", Num(u))?;
        }
        Ok(())
    }
}

/// The first pair of `faults` that fail one thruster at once: (i, j) with j the later-starting
/// of the two. Their windows [start, end) of samples intersect, and which one the thruster
/// follows then would be an accident of their order.
pub fn overlapping(faults: &[ThrusterFault], dt: f64) -> Option<(usize, usize)> {
    let mut order: Vec<usize> = (0..faults.len()).collect();
    order.sort_by_key(|&i| (faults[i].follower, faults[i].thruster, faults[i].start(dt)));
    // Sorted by start within a thruster, an overlap exists only if two neighbours overlap.
    order.windows(2).find_map(|w| {
        let (a, b) = (&faults[w[0]], &faults[w[1]]);
        let same = a.follower == b.follower && a.thruster == b.thruster;
        (same && b.start(dt) < a.end(dt)).then_some((w[0], w[1]))
    })
}

/// Faults to inject, at simulated times.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct FaultPlan {
    /// Kill follower `id` at simulated time `t` s (before the states of that sample go out,
    /// so it never answers that sample).
    pub kills: Vec<FaultAt>,
    /// Start follower `id` again at simulated time `t` s, its observer and filter from the
    /// state of that sample.
    pub restarts: Vec<FaultAt>,
    /// Thrusters of a dead follower.
    pub on_death: DeathPolicy,
    /// `--thruster-fault`s: added to the scenario's `[[thruster_fault]]` before the run
    /// ([`FaultPlan::into_scenario`]), so that the physics of either runtime finds them there.
    pub thrusters: Vec<ThrusterFault>,
}

impl FaultPlan {
    /// Whether the plan kills or restarts anything.
    pub fn is_empty(&self) -> bool {
        self.kills.is_empty() && self.restarts.is_empty()
    }

    /// Whether follower `id` is killed at sample `step`.
    pub fn kills_at(&self, id: u32, step: u64, dt: f64) -> bool {
        self.kills.iter().any(|f| f.id == id && f.step(dt) == step)
    }

    /// Whether follower `id` is restarted at sample `step`.
    pub fn restarts_at(&self, id: u32, step: u64, dt: f64) -> bool {
        self.restarts.iter().any(|f| f.id == id && f.step(dt) == step)
    }

    /// `on_death` as the report writes it.
    pub fn policy_name(&self) -> &'static str {
        self.on_death.name()
    }
}

impl DeathPolicy {
    /// Both policies, in the order of the help text.
    pub const ALL: [DeathPolicy; 2] = [DeathPolicy::Zero, DeathPolicy::Hold];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            DeathPolicy::Zero => "zero",
            DeathPolicy::Hold => "hold",
        }
    }
}

impl std::str::FromStr for DeathPolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        DeathPolicy::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown policy `{s}`: expected zero or hold"))
    }
}
