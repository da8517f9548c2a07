//! [`IpcError`], the error of the whole shared-memory layer.

use std::path::PathBuf;

use iceoryx2::port::listener::ListenerWaitError;

/// Errors of the shared-memory layer. The iceoryx2 error is kept as the source and the message
/// names the service or node concerned, so that a failing process says what it was doing.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The run prefix would make iceoryx2 file names invalid or ambiguous.
    #[error("invalid run prefix {prefix:?}: {reason}")]
    InvalidPrefix {
        /// The rejected prefix.
        prefix: String,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// A fleet sample of another number of states than the run's vehicles (another run's
    /// publisher, or one of another protocol).
    #[error("a fleet sample of {got} states where the run has {expected} vehicles")]
    SliceLength {
        /// The run's vehicles, leader included.
        expected: usize,
        /// The states the sample held.
        got: usize,
    },
    /// A service, node or path name was refused by iceoryx2.
    #[error("invalid iceoryx2 name {name:?}: {reason}")]
    InvalidName {
        /// The rejected name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// An iceoryx2 call failed.
    #[error("{what}: {source}")]
    Iceoryx {
        /// What was being done, with the service or node name.
        what: String,
        /// The iceoryx2 error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// A file-system operation of the cleanup failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// The operation.
        op: &'static str,
        /// The path concerned.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A blocking wait was interrupted by a signal (SIGINT/SIGTERM caught by the process):
    /// the caller should look at its stop flag.
    #[error("wait interrupted by a signal")]
    Interrupted,
    /// A `futex(2)` call of the lockstep wake-ups failed (other than a timeout, a signal or a
    /// changed word, which are normal returns).
    #[error("futex {op}: {source}")]
    Futex {
        /// `wait` or `wake`.
        op: &'static str,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The run's wake-up page exists but holds something else than muv's layout.
    #[error("{path}: not a muv wake-up page (first word {found:#x})")]
    ForeignWakeupPage {
        /// The page's file.
        path: PathBuf,
        /// Its first word.
        found: u32,
    },
    /// Files of a run were about to be removed while some of its nodes are still alive.
    #[error("run {prefix:?} still has live nodes {names:?}; not removing its files")]
    RunStillAlive {
        /// The run prefix.
        prefix: String,
        /// The names of the live nodes.
        names: Vec<String>,
    },
}

/// Result of this module.
pub type Result<T, E = IpcError> = std::result::Result<T, E>;

pub(super) fn ice<E>(what: impl Into<String>) -> impl FnOnce(E) -> IpcError
where
    E: std::error::Error + Send + Sync + 'static,
{
    let what = what.into();
    move |source| IpcError::Iceoryx { what, source: Box::new(source) }
}

/// A wait that a signal interrupted is [`IpcError::Interrupted`], so that the caller looks at
/// its stop flag rather than failing.
pub(super) fn map_wait(e: ListenerWaitError) -> IpcError {
    match e {
        ListenerWaitError::InterruptSignal => IpcError::Interrupted,
        other => ice("wait on a listener")(other),
    }
}
