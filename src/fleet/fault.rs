//! Faults of a run (docs/runtime.md §4): which follower is killed and restarted when, and what a dead
//! vehicle's thrusters do.
//!
//! The plan is plain data shared by both runtimes: `muv run` turns a kill into a SIGKILL of the
//! follower's process and a restart into a new process; `muv sim` stops and restarts the
//! follower's controller inside [`crate::fleet::engine::Engine`] at exactly those samples, with no
//! start-up delay. A plan with kills only gives the same numbers in both, byte for byte.

use serde::{Deserialize, Serialize};

use crate::fleet::scenario::Scenario;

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
#[derive(Debug, Clone, Copy, PartialEq)]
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
    /// let f: muv::fleet::fault::FaultAt = "2@0.305".parse().unwrap();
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
        write!(f, "{}@{}", self.id, self.t)
    }
}

/// Faults to inject, at simulated times.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultPlan {
    /// Kill follower `id` at simulated time `t` s (before the states of that sample go out,
    /// so it never answers that sample).
    pub kills: Vec<FaultAt>,
    /// Start follower `id` again at simulated time `t` s, its observer and filter from the
    /// state of that sample.
    pub restarts: Vec<FaultAt>,
    /// Thrusters of a dead follower.
    pub on_death: DeathPolicy,
}

impl FaultPlan {
    /// Whether the plan does anything.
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

    /// Checks the plan against the scenario before anything runs: every follower exists, every
    /// time lies in the run, and each follower's faults alternate kill, restart, kill, … on
    /// distinct samples (a restart needs a dead follower, a kill a live one).
    pub fn validate(&self, scenario: &Scenario) -> Result<(), String> {
        let duration = scenario.file.scenario.duration;
        let dt = scenario.dt();
        for (flag, f) in self.kills.iter().map(|f| ("--kill", f)).chain(self.restarts.iter().map(|f| ("--restart", f)))
        {
            if scenario.follower(f.id).is_none() {
                return Err(format!("{flag} {f}: the scenario has no follower {}", f.id));
            }
            if f.t >= duration {
                return Err(format!("{flag} {f}: not before the end of the run ({duration} s)"));
            }
        }
        for id in scenario.follower_ids() {
            let mut timeline: Vec<(u64, bool, &FaultAt)> = self
                .kills
                .iter()
                .filter(|f| f.id == id)
                .map(|f| (f.step(dt), true, f))
                .chain(self.restarts.iter().filter(|f| f.id == id).map(|f| (f.step(dt), false, f)))
                .collect();
            timeline.sort_by_key(|(step, is_kill, _)| (*step, !*is_kill));
            let mut dead_since: Option<&FaultAt> = None;
            let mut last_step: Option<u64> = None;
            for (step, is_kill, f) in timeline {
                if last_step == Some(step) {
                    return Err(format!("--kill/--restart {f}: follower {id} has another fault on the same sample"));
                }
                last_step = Some(step);
                match (is_kill, dead_since) {
                    (true, Some(k)) => {
                        return Err(format!("--kill {f}: follower {id} is already dead then (killed at {} s)", k.t));
                    }
                    (false, None) => {
                        return Err(format!("--restart {f}: follower {id} is alive then (no --kill before it)"));
                    }
                    (true, None) => dead_since = Some(f),
                    (false, Some(_)) => dead_since = None,
                }
            }
        }
        Ok(())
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
