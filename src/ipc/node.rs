//! The node of a process: its [`Role`] names it, so that liveness checks and cleanup reports
//! speak of `follower-2` rather than of a 128-bit node id.

use iceoryx2::config::Config;
use iceoryx2::node::node_name::NodeName;
use iceoryx2::prelude::{Node, NodeBuilder, SignalHandlingMode};

use super::error::{IpcError, Result, ice};

/// The iceoryx2 service flavour of every process of a run: inter-process, single-threaded ports.
pub type IpcService = iceoryx2::service::ipc::Service;
/// A node of a run.
pub type IpcNode = Node<IpcService>;

/// The roles a process of a run can have; the node name says which, so that liveness checks
/// and cleanup reports speak of "follower-2" rather than of a 128-bit node id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    /// `muv run`, which spawns and supervises the others.
    Launcher,
    /// The physics server, owner of the vehicle states.
    Physics,
    /// The controller of follower `id`.
    Follower(u32),
    /// The communication monitor.
    Monitor,
    /// A bridge between hosts (docs/runtime.md §7): the launcher's, for the states it sends to
    /// agents, or an agent's, for the step-dones it sends back.
    Bridge,
}

impl Role {
    /// The node name of this role: `launcher`, `physics`, `follower-<id>`, `monitor`, `bridge`.
    pub fn node_name(&self) -> String {
        match self {
            Role::Launcher => "launcher".to_owned(),
            Role::Physics => "physics".to_owned(),
            Role::Follower(id) => format!("follower-{id}"),
            Role::Monitor => "monitor".to_owned(),
            Role::Bridge => "bridge".to_owned(),
        }
    }
}

/// Creates the node of a process of the run `cfg` belongs to. Signal handling is left to the
/// process (ctrlc): iceoryx2's own handler is installed only lazily (pitfall 6), and a caught
/// signal makes a blocking wait return [`IpcError::Interrupted`] instead of killing the
/// process with its files.
pub fn create_node(cfg: &Config, role: Role) -> Result<IpcNode> {
    let name = role.node_name();
    let node_name =
        NodeName::new(&name).map_err(|e| IpcError::InvalidName { name: name.clone(), reason: format!("{e:?}") })?;
    NodeBuilder::new()
        .name(&node_name)
        .config(cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<IpcService>()
        .map_err(ice(format!("create node {name}")))
}
