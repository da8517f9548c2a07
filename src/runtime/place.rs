//! Where the followers of a `muv run` run: on this host (the default) or on agents of other
//! hosts (`--connect ENDPOINT… --place 3,4@NAME`, docs/runtime.md §7).
//!
//! This part is plain data and validation, compiled with or without the `hosts` feature, so a
//! build without Zenoh still says what a flag means and why it cannot honour it.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use crate::error::{AgentNameError, Error, PlaceError};
use crate::fleet::fault::FaultPlan;
use crate::fleet::scenario::Scenario;

/// The longest agent name: it becomes part of Zenoh key expressions and of file names.
pub const MAX_AGENT_NAME: usize = 32;

/// Checks an agent's name: 1–32 ASCII letters, digits, `_` or `-` (it is a key-expression chunk
/// and a directory name on the agent's host).
pub fn check_agent_name(name: &str) -> Result<(), AgentNameError> {
    if name.is_empty() || name.len() > MAX_AGENT_NAME {
        return Err(AgentNameError::Length { name: name.to_owned(), max: MAX_AGENT_NAME });
    }
    if !name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-') {
        return Err(AgentNameError::Characters { name: name.to_owned() });
    }
    Ok(())
}

/// A validated `muv agent` request (the agent itself is built with the `hosts` feature; without
/// it, `muv agent` says how to get one).
#[derive(Debug, Clone)]
pub struct AgentConfig {
    /// The agent's name, which `--place IDS@NAME` names.
    pub name: String,
    /// Zenoh endpoints to listen on (`tcp/0.0.0.0:7447`).
    pub listen: Vec<String>,
    /// Zenoh endpoints to connect to (a router, or the run's host).
    pub connect: Vec<String>,
    /// Where the runs' directories go (default: `$TMPDIR/muv-agent-<name>`).
    pub work: Option<std::path::PathBuf>,
    /// Say nothing but errors.
    pub quiet: bool,
    /// `--tls DIR`: the agent's credentials (`muv certs`); every peer must hold a certificate of
    /// the same authority.
    pub tls: Option<std::path::PathBuf>,
    /// `--insecure`: serve over plain TCP off loopback, authenticating nobody.
    pub insecure: bool,
    /// `--allow-follower NAME=COMMAND`: the programs a run may ask for by name (a scenario's
    /// `program = "NAME"`), name → argument vector. Nothing else is ever executed.
    pub allow: BTreeMap<String, Vec<String>>,
    /// What one agent takes on at most.
    pub limits: AgentLimits,
}

/// What an agent takes on at most (`muv agent --max-…`): a request beyond one is refused,
/// naming it. The defaults suit a vehicle's computer or a workstation beside other work.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AgentLimits {
    /// Followers of one run (`--max-followers-per-run`).
    pub followers_per_run: u64,
    /// Runs served at once (`--max-runs`).
    pub runs: u64,
    /// Followers of all its runs together (`--max-followers`).
    pub followers: u64,
    /// The followers' recordings of all its runs together, bytes at most as the run's length
    /// bounds them (`--max-recording-bytes`).
    pub recording_bytes: u64,
}

impl Default for AgentLimits {
    fn default() -> Self {
        AgentLimits { followers_per_run: 64, runs: 4, followers: 128, recording_bytes: 4 << 30 }
    }
}

/// This host's name (the kernel's), for processes.json and the report.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").map(|s| s.trim().to_owned()).unwrap_or_else(|_| "?".into())
}

/// One `--place IDS@NAME`: these followers run on agent `NAME`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place {
    /// The agent's name (`muv agent --name`).
    pub agent: String,
    /// Follower ids, in the order given.
    pub followers: Vec<u32>,
}

impl FromStr for Place {
    type Err = String;

    /// `3,4@b`: followers 3 and 4 on agent `b`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (ids, agent) = s.split_once('@').ok_or_else(|| format!("{s:?}: expected IDS@AGENT, e.g. 3,4@b"))?;
        check_agent_name(agent).map_err(|e| e.to_string())?;
        let followers = ids
            .split(',')
            .map(|id| id.trim().parse::<u32>().map_err(|_| format!("{s:?}: {id:?} is not a follower id")))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Place { agent: agent.to_owned(), followers })
    }
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ids: Vec<String> = self.followers.iter().map(u32::to_string).collect();
        write!(f, "{}@{}", ids.join(","), self.agent)
    }
}

/// Where every follower of a run runs: the endpoints to reach the agents by, and which
/// followers each agent runs. Empty: every follower on this host.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Placement {
    /// Zenoh endpoints to connect to (`--connect`, e.g. `tcp/10.0.0.2:7447`).
    pub connect: Vec<String>,
    /// The `--place` flags, in order.
    pub places: Vec<Place>,
    /// `--tls DIR`: this launcher's credentials (`muv certs`), for mutual TLS with the agents.
    pub tls: Option<std::path::PathBuf>,
    /// `--insecure`: plain TCP to agents off loopback, nobody authenticated.
    pub insecure: bool,
}

impl Placement {
    /// Whether every follower runs here (no agent involved).
    pub fn is_local(&self) -> bool {
        self.places.is_empty()
    }

    /// The agent that runs follower `id`, if one does.
    pub fn agent_of(&self, id: u32) -> Option<&str> {
        self.places.iter().find(|p| p.followers.contains(&id)).map(|p| p.agent.as_str())
    }

    /// Agent name → its followers (each agent once, however many `--place` name it).
    pub fn by_agent(&self) -> BTreeMap<&str, Vec<u32>> {
        let mut out: BTreeMap<&str, Vec<u32>> = BTreeMap::new();
        for p in &self.places {
            out.entry(p.agent.as_str()).or_default().extend(&p.followers);
        }
        out
    }

    /// Checks the placement against the run before anything starts: every placed id a follower
    /// of `scenario`, none placed twice, endpoints given, no planned kill or restart of a
    /// remote follower (the physics injects those by pid, on its own host), and the `hosts`
    /// feature built in.
    pub fn validate(&self, scenario: &Scenario, faults: &FaultPlan, wakeup: crate::ipc::Wakeup) -> Result<(), Error> {
        if self.is_local() {
            if !self.connect.is_empty() {
                return Err(PlaceError::ConnectWithoutPlace.into());
            }
            if self.tls.is_some() {
                return Err(PlaceError::HostFlagWithoutPlace { flag: "--tls" }.into());
            }
            if self.insecure {
                return Err(PlaceError::HostFlagWithoutPlace { flag: "--insecure" }.into());
            }
            return self.check_programs(scenario);
        }
        if !cfg!(feature = "hosts") {
            return Err(PlaceError::NoHostsFeature.into());
        }
        if self.connect.is_empty() {
            return Err(PlaceError::PlaceWithoutConnect.into());
        }
        let ids = scenario.follower_ids();
        let mut seen = std::collections::BTreeSet::new();
        for p in &self.places {
            for id in &p.followers {
                if !ids.contains(id) {
                    return Err(PlaceError::NoSuchFollower { place: p.to_string(), id: *id }.into());
                }
                if !seen.insert(*id) {
                    return Err(PlaceError::PlacedTwice { place: p.to_string(), id: *id }.into());
                }
            }
        }
        for id in seen {
            if faults.kills.iter().any(|k| k.id == id) || faults.restarts.iter().any(|r| r.id == id) {
                return Err(PlaceError::RemoteFault { id, agent: self.agent_of(id).unwrap_or("?").to_string() }.into());
            }
        }
        if wakeup != crate::ipc::Wakeup::Futex {
            return Err(PlaceError::SocketsWakeup.into());
        }
        self.check_programs(scenario)
    }

    /// A follower's `command` runs on this host only (an agent never runs a command it was
    /// sent); its `program`, an agent's operator's, on an agent only.
    fn check_programs(&self, scenario: &Scenario) -> Result<(), Error> {
        for (id, command) in scenario.external_followers() {
            if let Some(agent) = self.agent_of(id) {
                let command = crate::fleet::scenario::shown(command);
                return Err(PlaceError::CommandOnAgent { id, agent: agent.to_owned(), command }.into());
            }
        }
        for (id, name) in scenario.agent_programs() {
            if self.agent_of(id).is_none() {
                return Err(PlaceError::ProgramHere { id, name: name.to_owned() }.into());
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_place_reads_ids_and_a_name() {
        let p: Place = "3,4@b".parse().unwrap();
        assert_eq!(p, Place { agent: "b".into(), followers: vec![3, 4] });
        assert_eq!(p.to_string(), "3,4@b");
        for bad in ["3,4", "@b", "x@b", "3@", "3@a/b", "3@a b"] {
            assert!(bad.parse::<Place>().is_err(), "{bad}");
        }
    }

    #[test]
    fn followers_are_grouped_by_agent() {
        let placement = Placement {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            places: vec!["3@b".parse().unwrap(), "1@c".parse().unwrap(), "4@b".parse().unwrap()],
            ..Placement::default()
        };
        let by = placement.by_agent();
        assert_eq!(by["b"], vec![3, 4]);
        assert_eq!(by["c"], vec![1]);
        assert_eq!(placement.agent_of(4), Some("b"));
        assert_eq!(placement.agent_of(2), None);
    }
}
