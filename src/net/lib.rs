//! Across hosts (docs/runtime.md §7): the Zenoh side of the multi-host runtime — opening a
//! session ([`open_session`]), what crosses ([`wire`]) and what can go wrong ([`HostError`]).
//! The shared-memory side within a host is [`muv_ipc`]; the processes that use both are
//! `runtime::hosts` (the agent, the launcher's bridge). Built with the `hosts` feature only.

#![warn(missing_docs)]

pub mod certs;
pub mod refusals;
pub mod security;
pub mod wire;

use std::time::Duration;

use zenoh::Wait;

pub use security::Security;
/// The Zenoh this crate is built on, for a program that speaks to agents itself (a test
/// that floods one, a tool of the operator's) without a second copy of it.
pub use zenoh;

/// Zenoh's lease of a link, ms: a peer silent this long is gone (its tokens with it). Zenoh
/// sends keep-alives four times per lease; a process that dies closes its sockets and is seen
/// gone at once, a cut cable after this long. A message that finds the link's queue full for as
/// long closes the session too (a link too slow for what it must carry is a lost one).
pub const LEASE_MS: u64 = 800;

/// How long a launcher waits for agents to answer (discovery, a start request).
pub const ASK_TIMEOUT: Duration = Duration::from_secs(5);

/// What can go wrong between hosts; [`HostError::is_usage`] says which are the user's to fix (exit 2).
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// Zenoh could not reach the endpoints given to `--connect`.
    #[error("cannot reach {endpoints}: {reason}")]
    Unreachable {
        /// The endpoints given.
        endpoints: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// Zenoh could not listen on the endpoints given to `--listen` (not an address of this
    /// host, a port taken or not allowed).
    #[error("cannot listen on {endpoints}: {reason}")]
    CannotListen {
        /// The endpoints given.
        endpoints: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// An endpoint that is not one (`--listen`, `--connect`).
    #[error("{flag} {endpoint}: {reason}; an endpoint is <protocol>/<address>, e.g. tcp/10.0.0.2:7447")]
    BadEndpoint {
        /// The flag it was given to.
        flag: &'static str,
        /// The endpoint as given.
        endpoint: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// No agent of that name answered.
    #[error("no agent named {name} answered on {endpoints} within {after:?} (agents seen: {seen})")]
    UnknownAgent {
        /// The name asked for.
        name: String,
        /// The endpoints given.
        endpoints: String,
        /// The agents that did answer, comma-separated ("none" for none).
        seen: String,
        /// How long the launcher waited.
        after: Duration,
    },
    /// An agent refused the run.
    #[error("agent {agent} refused the run: {reason}")]
    Refused {
        /// The agent.
        agent: String,
        /// Its reason.
        reason: String,
    },
    /// Credentials that cannot be used (`--tls DIR`, `muv certs`): a file missing, unreadable,
    /// or a private key others can read.
    #[error("{}: {reason}", path.display())]
    Credentials {
        /// The file or directory.
        path: std::path::PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A link that would carry a run unauthenticated where that was not allowed (plain TCP off
    /// loopback without `--insecure`, a `tcp/` endpoint beside `--tls`).
    #[error("{reason}")]
    Insecure {
        /// Which endpoint, and what to do.
        reason: String,
    },
    /// A setting Zenoh's configuration refused.
    #[error("zenoh configuration {key} = {value}: {reason}")]
    Config {
        /// The configuration key.
        key: String,
        /// The value, as JSON5.
        value: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// A Zenoh operation failed.
    #[error("zenoh: {what}: {reason}")]
    Zenoh {
        /// What was being done.
        what: String,
        /// Zenoh's reason.
        reason: String,
    },
    /// A message that does not decode, or an answer that makes no sense.
    #[error("between hosts: {0}")]
    Protocol(String),
}

impl HostError {
    /// Whether the user can fix it (exit 2).
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            HostError::Unreachable { .. }
                | HostError::CannotListen { .. }
                | HostError::BadEndpoint { .. }
                | HostError::UnknownAgent { .. }
                | HostError::Refused { .. }
                | HostError::Credentials { .. }
                | HostError::Insecure { .. }
                | HostError::Config { .. }
        )
    }
}

/// Maps a Zenoh error, naming what was being done.
pub fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> HostError {
    let what = what.into();
    move |e| HostError::Zenoh { what, reason: reason(&e.to_string()) }
}

/// Zenoh's message without what only its build knows: each ` at <source file>.rs:<line>.` it
/// appends (a path into the build machine's cargo registry) goes, the words stay.
///
/// ```
/// let z = "invalid port value at /root/.cargo/registry/src/x/zenoh-link-commons/src/lib.rs:62.";
/// assert_eq!(muv_net::reason(z), "invalid port value");
/// ```
pub fn reason(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find(" at ") {
        let after = &rest[i + 4..];
        let end = after.find(|c: char| c.is_whitespace() || c == ']' || c == ')').unwrap_or(after.len());
        let token = after[..end].strip_suffix('.').unwrap_or(&after[..end]);
        let is_location = token
            .rsplit_once(".rs:")
            .is_some_and(|(_, line)| !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit()));
        if is_location {
            out.push_str(&rest[..i]);
            rest = &after[end..];
        } else {
            out.push_str(&rest[..i + 4]);
            rest = after;
        }
    }
    out.push_str(rest);
    out.trim_end().to_string()
}

/// Opens a Zenoh session: a peer listening on `listen` and connecting to `connect`, with no
/// scouting (traffic only to the endpoints given: no multicast discovery, and no gossip that
/// would connect it to the peers its peers know) and a short lease. With `connect` given,
/// every endpoint must answer within `connect_timeout` or the open fails
/// ([`HostError::Unreachable`], with the TLS handshake's reason when that is what failed).
/// The endpoints are checked against `security` first ([`Security::check`]).
pub fn open_session(
    listen: &[String],
    connect: &[String],
    connect_timeout: Duration,
    security: &security::Security,
) -> Result<zenoh::Session, HostError> {
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    // Each endpoint checked with Zenoh's own parser first, so that a bad one is named with its
    // flag rather than as a configuration error.
    for (flag, list) in [("--listen", listen), ("--connect", connect)] {
        for e in list {
            if let Err(err) = e.parse::<zenoh::config::EndPoint>() {
                let why = reason(&err.to_string());
                return Err(HostError::BadEndpoint { flag, endpoint: e.clone(), reason: why });
            }
        }
    }
    security.check("--listen", listen)?;
    security.check("--connect", connect)?;
    refusals::record();
    let mut cfg = zenoh::Config::default();
    let set = |cfg: &mut zenoh::Config, key: &str, value: String| {
        cfg.insert_json5(key, &value).map_err(|e| HostError::Config {
            key: key.to_owned(),
            reason: reason(&e.to_string()),
            value,
        })
    };
    set(&mut cfg, "mode", "\"peer\"".into())?;
    set(&mut cfg, "scouting/multicast/enabled", "false".into())?;
    set(&mut cfg, "scouting/gossip/enabled", "false".into())?;
    for (key, value) in security.zenoh_keys() {
        set(&mut cfg, key, value)?;
    }
    set(&mut cfg, "transport/link/tx/lease", LEASE_MS.to_string())?;
    // A reliable message waiting for room in a dead link's queue would hold the session open
    // for Zenoh's default 5 s: a lost connection is then seen after the lease, not after that.
    set(&mut cfg, "transport/link/tx/queue/congestion_control/block/wait_before_close", (LEASE_MS * 1000).to_string())?;
    set(&mut cfg, "listen/endpoints", json(listen))?;
    set(&mut cfg, "connect/endpoints", json(connect))?;
    if !connect.is_empty() {
        set(&mut cfg, "connect/timeout_ms", connect_timeout.as_millis().to_string())?;
        set(&mut cfg, "connect/exit_on_failure", "true".into())?;
    }
    zenoh::open(cfg).wait().map_err(|e| {
        let why = reason(&e.to_string());
        // Zenoh opens both at once; its words say which failed: a listener it cannot bind, or
        // endpoints it cannot connect to.
        let listening = connect.is_empty() || (!listen.is_empty() && why.to_lowercase().contains("listen"));
        if listening {
            HostError::CannotListen { endpoints: listen.join(", "), reason: why }
        } else {
            // A refused handshake is the reason worth saying; Zenoh's own is "unable to connect".
            let why = match (security.authenticated(), refusals::last()) {
                (true, Some(tls)) => format!("the TLS handshake failed: {tls}"),
                _ => why,
            };
            HostError::Unreachable { endpoints: connect.join(", "), reason: why }
        }
    })
}

/// A publisher a lockstep sample waits for: reliable, blocking rather than dropping when the
/// link's queue is full, and `express` (sent at once, not batched).
pub fn lockstep_publisher(
    session: &zenoh::Session,
    key: String,
) -> Result<zenoh::pubsub::Publisher<'static>, HostError> {
    session
        .declare_publisher(key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(zerr(format!("publish on {key}")))
}
