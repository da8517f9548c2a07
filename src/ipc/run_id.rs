//! [`RunId`]: the iceoryx2 prefix of one run, and the configuration (prefix, own root directory)
//! every process of that run must use.

use std::fmt;
use std::path::{Path as StdPath, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString};

use super::error::{IpcError, Result};

/// Where every run gets its own root directory. Kept short on purpose: iceoryx2 puts its
/// Unix-domain event sockets under the root path, and `sun_path` holds only 107 bytes.
pub const ROOT_BASE: &str = "/tmp/iceoryx2";

/// Where POSIX shared memory appears on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The environment variable a launcher uses to hand the run prefix to its children.
pub const RUN_ENV: &str = "MUV_RUN";

/// Longest accepted prefix: an event socket is `/tmp/iceoryx2/<prefix>/<prefix><port id>.event`
/// with a port id of up to 39 digits, i.e. 2·len + 60 bytes, and `sun_path` holds 107.
pub const MAX_PREFIX_LEN: usize = 22;

/// The identity of one run: its iceoryx2 prefix. Every file of the run starts with it and lives
/// under [`RunId::root_dir`], and service names embed it.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

impl RunId {
    /// A fresh prefix `muv<pid>_<µs>_` (both base 36), unique on this machine: the pid
    /// separates concurrent processes, a per-process strictly increasing microsecond clock
    /// separates the runs of one process (parallel tests) and later reuses of the pid.
    pub fn generate() -> Self {
        static LAST: AtomicU64 = AtomicU64::new(0);
        let now = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0);
        let mut prev = LAST.load(Ordering::Relaxed);
        let stamp = loop {
            let next = now.max(prev + 1);
            match LAST.compare_exchange_weak(prev, next, Ordering::Relaxed, Ordering::Relaxed) {
                Ok(_) => break next,
                Err(p) => prev = p,
            }
        };
        let pid = u64::from(std::process::id());
        Self(format!("muv{}_{}_", base36(pid), base36(stamp)))
    }

    /// Accepts a prefix handed over by a launcher (see [`RUN_ENV`]). Only `[A-Za-z0-9_-]`,
    /// 4..=[`MAX_PREFIX_LEN`] characters: the prefix becomes part of file names and of a
    /// directory name, and [`remove_run_files`](super::remove_run_files) deletes everything
    /// that starts with it, so an empty or short prefix could match other programs' files.
    pub fn parse(prefix: &str) -> Result<Self> {
        let bad = |reason| IpcError::InvalidPrefix { prefix: prefix.to_owned(), reason };
        if prefix.len() < 4 {
            return Err(bad("shorter than 4 characters"));
        }
        if prefix.len() > MAX_PREFIX_LEN {
            return Err(bad("longer than 22 characters (socket paths are limited)"));
        }
        if !prefix.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-') {
            return Err(bad("only ASCII letters, digits, '_' and '-' are allowed"));
        }
        if prefix == "iox2_" {
            return Err(bad("is iceoryx2's default prefix"));
        }
        Ok(Self(prefix.to_owned()))
    }

    /// The run of a process started by a launcher: [`RUN_ENV`] if set, `None` otherwise.
    pub fn from_env() -> Result<Option<Self>> {
        match std::env::var(RUN_ENV) {
            Ok(v) => Self::parse(&v).map(Some),
            Err(_) => Ok(None),
        }
    }

    /// The iceoryx2 prefix, e.g. `muv1a2_lx0q3k1_`.
    pub fn prefix(&self) -> &str {
        &self.0
    }

    /// The run as it appears in service names: the prefix without its trailing `_`.
    pub fn name(&self) -> &str {
        self.0.trim_end_matches('_')
    }

    /// The run's own iceoryx2 root directory, `/tmp/iceoryx2/<prefix>`.
    pub fn root_dir(&self) -> PathBuf {
        StdPath::new(ROOT_BASE).join(&self.0)
    }

    /// The iceoryx2 configuration every process of this run must use.
    pub fn config(&self) -> Result<Config> {
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(self.0.as_bytes())
            .map_err(|e| IpcError::InvalidName { name: self.0.clone(), reason: format!("{e:?}") })?;
        let root = format!("{}/{}/", ROOT_BASE, self.0);
        let root_path = iceoryx2::prelude::Path::new(root.as_bytes())
            .map_err(|e| IpcError::InvalidName { name: root.clone(), reason: format!("{e:?}") })?;
        cfg.global.set_root_path(&root_path);
        // A new node (a restarted follower) frees the slots of its dead predecessor, and a node
        // going away cleans up after the dead ones, so a run does not rely on one process alone.
        cfg.global.node.cleanup_dead_nodes_on_creation = true;
        cfg.global.node.cleanup_dead_nodes_on_destruction = true;
        Ok(cfg)
    }

    /// The run a configuration belongs to, read back from its prefix.
    pub fn of_config(cfg: &Config) -> Result<Self> {
        let prefix = String::from_utf8_lossy(cfg.global.prefix.as_bytes()).into_owned();
        Self::parse(&prefix)
    }
}

impl fmt::Display for RunId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

fn base36(mut v: u64) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = Vec::new();
    loop {
        out.push(DIGITS[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    out.reverse();
    String::from_utf8(out).unwrap_or_default()
}

/// The iceoryx2 configuration of run `run` (its prefix): the one function every process of a
/// run goes through, so that all of them see the same files.
pub fn config_for(run: &str) -> Result<Config> {
    RunId::parse(run)?.config()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_prefixes_are_valid_and_unique() {
        let a = RunId::generate();
        let b = RunId::generate();
        assert_ne!(a, b);
        assert!(RunId::parse(a.prefix()).is_ok(), "{a}");
        assert!(a.prefix().len() <= MAX_PREFIX_LEN);
        assert!(a.prefix().ends_with('_'));
        assert_eq!(a.name(), a.prefix().trim_end_matches('_'));
    }

    #[test]
    fn bad_prefixes_are_refused() {
        for p in ["", "ab", "iox2_", "a/b/c", "muv run", "x".repeat(40).as_str()] {
            assert!(RunId::parse(p).is_err(), "{p:?}");
        }
    }
}
