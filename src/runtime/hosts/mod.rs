//! Several hosts (docs/runtime.md §7): followers on other machines, reached over Zenoh, while
//! every host keeps its own processes on iceoryx2 shared memory.
//!
//! ```text
//!  host A (the run's)                                   host B (`muv agent --name b`)
//!  physics ─┐ iceoryx2 A                 Zenoh          iceoryx2 B ┌─ follower 3
//!  monitor  ├──────────── bridge  ═══ down/b ═══►  agent ──────────┤
//!  followers┘  (proxies of 3, 4)  ◄══ up/b ═════         (stand-in └─ follower 4
//!                                                          physics)
//! ```
//!
//! - [`bridge`] runs in the launcher: in the run's iceoryx2 domain it stands for the remote
//!   followers (one node per follower, named as the follower's would be, with its thrust and
//!   step-done ports), so the physics, the monitor and the lockstep cannot tell a remote
//!   follower from a local one; it forwards every sample those followers need to their agent
//!   and publishes their answers.
//! - [`agent`] is `muv agent`: a long-lived process that starts the followers a run asks for,
//!   as its own children, in an iceoryx2 domain of its own (its own prefix and root), and
//!   stands for the physics there (its node is named `physics`; it publishes the states and
//!   announces the samples).
//! - [`wire`] (in `crate::net`) is what crosses: key expressions and messages.
//! - Deaths are Zenoh liveliness tokens: an agent holds one per live follower and one for
//!   itself, the launcher one for the run. A lost token is a death on the other side, whether
//!   the process was killed, its agent was, or the connection went ([`LEASE_MS`]).
//!
//! Built with the `hosts` feature only (Zenoh doubles the dependency tree).

pub mod agent;
pub mod bridge;

pub use crate::net::{ASK_TIMEOUT, HostError, LEASE_MS, open_session, wire};
pub use crate::runtime::place::host_name;
