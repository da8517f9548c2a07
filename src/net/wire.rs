//! What crosses hosts: the Zenoh key expressions of a run and the messages sent on them
//! (bincode, the same encoding as the recordings). The payloads inside are the iceoryx2 payload
//! types themselves, copied field by field, so a state arrives on the other host with the very
//! bits it left with — what keeps a lockstep run across hosts byte-identical to `muv sim`.

use serde::{Deserialize, Serialize};

use super::HostError;
use muv_ipc::{ControlMsg, DeliveryMsg, DiagnosisMsg, StateMsg, StepDoneMsg, ThrustMsg};
use muv_paper::control::ControllerKind;

/// The version of these messages: an agent answers only a launcher that speaks its own.
pub const PROTOCOL: u32 = 2;

/// Key expressions. Every one starts with `muv/`; a run's carry the launcher's run name, so two
/// runs over the same Zenoh network never see each other's traffic.
pub mod key {
    /// The liveliness token an agent holds while it serves: `muv/agent/<name>`.
    pub fn agent(name: &str) -> String {
        format!("muv/agent/{name}")
    }

    /// Every agent's token.
    pub const AGENTS: &str = "muv/agent/*";

    /// Where an agent takes requests to start followers (a queryable).
    pub fn start(name: &str) -> String {
        format!("muv/agent/{name}/start")
    }

    /// The liveliness token the launcher holds for the run: its loss ends the run's followers on
    /// every agent.
    pub fn launcher(run: &str) -> String {
        format!("muv/run/{run}/launcher")
    }

    /// The run's host → agent `name`: the samples and control messages its followers need.
    pub fn down(run: &str, name: &str) -> String {
        format!("muv/run/{run}/down/{name}")
    }

    /// Agent `name` → the run's host: its followers' commands and step-dones.
    pub fn up(run: &str, name: &str) -> String {
        format!("muv/run/{run}/up/{name}")
    }

    /// The liveliness token of remote follower `id`, held by its agent while the process lives.
    pub fn follower(run: &str, id: u32) -> String {
        format!("muv/run/{run}/follower/{id}")
    }

    /// Every remote follower's token of a run.
    pub fn followers(run: &str) -> String {
        format!("muv/run/{run}/follower/*")
    }

    /// The follower id of a token of [`follower`], if it is one.
    pub fn follower_id(key: &str) -> Option<u32> {
        key.rsplit_once("/follower/")?.1.parse().ok()
    }

    /// The name of the agent of a token of [`agent`], if it is one.
    pub fn agent_name(key: &str) -> Option<&str> {
        key.strip_prefix("muv/agent/").filter(|n| !n.contains('/'))
    }

    /// Where agent `name` hands back the recordings of a run once its followers ended (a
    /// queryable the agent declares for all its runs: `muv/run/*/finish/<name>`).
    pub fn finish(run: &str, name: &str) -> String {
        format!("muv/run/{run}/finish/{name}")
    }

    /// The run name of a key of [`finish`].
    pub fn finish_run(key: &str) -> Option<&str> {
        key.strip_prefix("muv/run/")?.split('/').next()
    }
}

/// The launcher asks an agent to run some followers of its run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartRequest {
    /// [`PROTOCOL`] of the launcher.
    pub protocol: u32,
    /// The run's name on its host (its iceoryx2 prefix without the trailing `_`).
    pub run: String,
    /// The run directory's scenario.toml, as written (resolved: every value explicit).
    pub scenario_toml: String,
    /// The run directory's vehicle.toml.
    pub vehicle_toml: String,
    /// The hash every process of the run checks control messages against
    /// (`runtime::config_hash`: FNV-1a of scenario.toml).
    pub hash: u64,
    /// The followers this agent runs.
    pub followers: Vec<u32>,
    /// Their law.
    pub controller: ControllerKind,
    /// `--spin-us` of the run, µs.
    pub spin_us: u64,
}

/// An agent's answer to a [`StartRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum StartReply {
    /// The followers are starting.
    Started {
        /// The agent's host name.
        host: String,
        /// (follower id, pid on the agent's host).
        pids: Vec<(u32, u32)>,
        /// The agent serves without authentication on a network (`muv agent --insecure`): the
        /// run's report says so.
        insecure: bool,
    },
    /// The agent refused the run, and why.
    Refused(Refusal),
}

/// Why an agent refused a run: what its operator decided (the programs it runs, its limits) or
/// what does not fit (another muv, another scenario).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, thiserror::Error)]
pub enum Refusal {
    /// The request breaks a limit the agent's operator set (`muv agent --max-…`).
    #[error("{what} {asked} exceeds this agent's limit of {max} (`muv agent {flag}`)")]
    Limit {
        /// What is limited, in words ("followers in one run", …).
        what: String,
        /// The flag that sets it.
        flag: String,
        /// What the request would make it.
        asked: u64,
        /// The limit.
        max: u64,
    },
    /// A follower names a program the agent's operator did not allow.
    #[error(
        "follower {follower} asks for the program {name:?}, which this agent does not run (its operator allows: \
         {allowed}; `muv agent --allow-follower NAME=COMMAND`)"
    )]
    NotAllowed {
        /// The follower.
        follower: u32,
        /// The program's name it asks for.
        name: String,
        /// The names the agent allows, comma-separated ("none" for none).
        allowed: String,
    },
    /// A follower carries a command: an agent never runs a command sent over the network.
    #[error(
        "follower {follower} carries a command, and an agent never runs a command sent over the network: name a \
         program its operator allowed (`program = \"NAME\"` in the follower's table)"
    )]
    Command {
        /// The follower.
        follower: u32,
    },
    /// Anything else: another protocol, another scenario hash or resolution, a follower the
    /// scenario does not have, a process that would not start.
    #[error("{0}")]
    Other(String),
}

/// The run's host → an agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Down {
    /// Sample `step` as the physics published it: the states the agent's followers read, the
    /// packets delivered to them (links not ideal), their diagnoses (fault-aware fleets).
    Sample {
        /// The sample.
        step: u64,
        /// States, one per vehicle the agent's followers read.
        states: Vec<StateMsg>,
        /// (receiver id, delivery), in the order the physics published them.
        deliveries: Vec<(u32, DeliveryMsg)>,
        /// Diagnoses (each names its follower).
        diagnoses: Vec<DiagnosisMsg>,
    },
    /// A control message of the physics (the run's stop).
    Control(ControlMsg),
}

/// An agent → the run's host: one follower's answer to a sample (or its hello).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Up {
    /// The thrust commands it published since its last step-done (at most one per sample).
    pub thrusts: Vec<ThrustMsg>,
    /// Its step-done.
    pub done: StepDoneMsg,
}

/// An agent's answer to the launcher's finish query: the recordings of its followers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Finished {
    /// What its followers left.
    Files {
        /// (follower id, the bytes of its `follower-<id>.bin`), for each follower that left one.
        recordings: Vec<(u32, Vec<u8>)>,
        /// (follower id, its `follower-<id>.log`) of each follower that is a program (muv's own
        /// log nothing there).
        logs: Vec<(u32, Vec<u8>)>,
    },
    /// The agent knows no such run (it ended it already, or never started it).
    Unknown(String),
}

const BINCODE: bincode::config::Configuration = bincode::config::standard();

/// Encodes a message.
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, HostError> {
    bincode::serde::encode_to_vec(msg, BINCODE).map_err(|e| HostError::Protocol(format!("cannot encode: {e}")))
}

/// Decodes a message; `what` names it in the error.
pub fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, HostError> {
    match bincode::serde::decode_from_slice(bytes, BINCODE) {
        Ok((msg, used)) if used == bytes.len() => Ok(msg),
        Ok(_) => Err(HostError::Protocol(format!("{what}: trailing bytes (another muv version?)"))),
        Err(e) => Err(HostError::Protocol(format!("{what}: {e} (another muv version?)"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_round_trip() {
        assert_eq!(key::follower_id(&key::follower("muvab_c", 17)), Some(17));
        assert_eq!(key::agent_name(&key::agent("b-2")), Some("b-2"));
        assert_eq!(key::agent_name(&key::start("b")), None);
        assert_eq!(key::finish_run(&key::finish("muvab_c", "b")), Some("muvab_c"));
    }

    #[test]
    fn messages_round_trip_bit_for_bit() {
        let state = StateMsg {
            step: 7,
            t: 0.07,
            id: 3,
            alive: 1,
            eta: [f64::MIN_POSITIVE, -0.0, 1e300, 0.1, 0.2, 0.3],
            nu: [1.0; 6],
            eta_dot: [-1.5; 6],
        };
        let msg = Down::Sample { step: 7, states: vec![state], deliveries: vec![], diagnoses: vec![] };
        let back: Down = decode(&encode(&msg).unwrap(), "down").unwrap();
        assert_eq!(back, msg);
        let Down::Sample { states, .. } = back else { unreachable!() };
        assert_eq!(states[0].eta[1].to_bits(), (-0.0f64).to_bits());
        assert!(decode::<Down>(&[0xff, 0xff], "down").is_err());
    }
}
