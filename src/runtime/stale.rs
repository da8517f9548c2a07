//! What runs killed outright leave in shared memory, and how to tell a dead run from a live one.
//!
//! A launcher killed by SIGKILL cannot remove its run's files: its children stop (they get
//! SIGTERM from `PR_SET_PDEATHSIG`, and the physics also sees its parent change), but iceoryx2
//! leaves the `…global_mgmt` segment in `/dev/shm` and the run's root `/tmp/iceoryx2/<prefix>/`
//! behind. `muv clean`, and every `muv run` before it starts, removes those of runs that are
//! dead — and only those.
//!
//! A run is dead when both hold (docs/runtime.md §2):
//!
//! 1. **Its launcher is gone.** The launcher holds an exclusive `flock` on
//!    `/tmp/iceoryx2/<prefix>.lock` from before the run's first file exists until after its
//!    last one is removed ([`RunLock`]); the kernel releases it when the process dies, however
//!    it dies, so a lock that can be taken means a dead launcher, whatever the pid namespace
//!    and however often pids were reused since. A prefix without a lock file (from a muv
//!    before the lock, or a program that uses `ipc::RunId` itself, like the tests) falls back
//!    to the pid in the prefix: `muv<pid>_<µs>_` names its creator, which is alive if a
//!    process with that pid exists and started before the prefix was made.
//! 2. **None of its iceoryx2 nodes is alive** (`Node::list`, which asks each node's own lock):
//!    the physics, the monitor and the followers outlive a killed launcher by up to a second
//!    while they stop, and a node whose state cannot be read counts as alive.
//!
//! Any doubt keeps the files: a leftover costs a few kilobytes, removing a live run's shared
//! memory would crash it.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::{CallbackProgression, NodeState};

use crate::error::Error;
use crate::ipc::{self, IpcNode, ROOT_BASE, RunId, SHM_DIR};

/// The lock file of run `prefix`: `/tmp/iceoryx2/<prefix>.lock` (it starts with the prefix, so
/// `ipc::remove_run_files` removes it with the rest of the run).
pub fn lock_path(prefix: &str) -> PathBuf {
    Path::new(ROOT_BASE).join(format!("{prefix}.lock"))
}

/// The launcher's proof of life for its run: an exclusive lock on [`lock_path`], held while the
/// `RunLock` lives and released by the kernel when the launcher dies. The file is opened
/// close-on-exec, so the children do not hold it (a run whose launcher is dead is then told
/// by its nodes). Dropping it removes the file, should the run's cleanup not have done so.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
    _file: File,
}

impl RunLock {
    /// Creates and locks the lock file of `run`; call it before any process of the run starts.
    pub fn acquire(run: &RunId) -> Result<RunLock, Error> {
        let root = Path::new(ROOT_BASE);
        {
            use std::os::unix::fs::DirBuilderExt;
            // The mode iceoryx2 gives the directory when it creates it.
            std::fs::DirBuilder::new().recursive(true).mode(0o750).create(root).map_err(Error::io(root))?;
        }
        // Locked under a temporary name, then renamed into place (the lock goes with the file),
        // so that no cleaner ever finds the lock file unlocked while its launcher lives.
        let path = lock_path(run.prefix());
        let staged = path.with_extension("lock-new");
        let file =
            std::fs::OpenOptions::new().write(true).create_new(true).open(&staged).map_err(Error::io(&staged))?;
        match crate::output::run_dir::try_lock(&file) {
            Ok(true) => {}
            Ok(false) => return Err(Error::Locked { path: staged.display().to_string() }),
            Err(e) => return Err(Error::io(&staged)(e)),
        }
        std::fs::rename(&staged, &path).map_err(Error::io(&path))?;
        Ok(RunLock { path, _file: file })
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Usually gone already (`remove_run_files` takes every file of the prefix).
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether a run is alive, and why.
#[derive(Debug)]
pub enum Liveness {
    /// Keep its files; the reason, for `muv clean`'s report.
    Alive(String),
    /// Every process of it is gone; the lock, when it had one, is held by the caller until this
    /// is dropped, so that no other cleaner removes the same files at the same time.
    Dead(Option<File>),
}

/// The run prefix (`muv<pid>_<µs>_`, both base 36) that a file name of `/dev/shm` or
/// `/tmp/iceoryx2` starts with, with the pid and the microsecond stamp it encodes; `None` for
/// a name that is not a muv run's.
pub fn parse_prefix(name: &str) -> Option<(&str, u32, u64)> {
    let rest = name.strip_prefix("muv")?;
    let (pid, rest) = rest.split_once('_')?;
    let (stamp, _) = rest.split_once('_')?;
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit() || b.is_ascii_lowercase());
    if !digits(pid) || !digits(stamp) {
        return None;
    }
    let len = 3 + pid.len() + 1 + stamp.len() + 1;
    let pid = u32::try_from(u64::from_str_radix(pid, 36).ok()?).ok()?;
    let stamp = u64::from_str_radix(stamp, 36).ok()?;
    // A stamp from before 2020 or from the future is not one `RunId::generate` made.
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).ok()?.as_micros() as u64;
    if !(1_577_836_800_000_000..=now + 86_400_000_000).contains(&stamp) {
        return None;
    }
    Some((&name[..len], pid, stamp))
}

/// Whether the process `pid` exists and started no later than the prefix it made (`stamp_us`,
/// µs since the epoch): a pid reused by a later process is not the run's creator. Start times
/// are known to 1 s (the boot time's resolution), so a margin of 2 s is given, on the side of
/// keeping files.
fn creator_alive(pid: u32, stamp_us: u64) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // Fields after the command name, which may itself hold spaces and parentheses: state is
    // field 3, starttime (clock ticks after boot) field 22.
    let started_ticks =
        stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().nth(19)?.parse::<f64>().ok());
    let boot_s = std::fs::read_to_string("/proc/stat")
        .ok()
        .and_then(|s| s.lines().find_map(|l| l.strip_prefix("btime ")?.trim().parse::<f64>().ok()));
    // SAFETY: sysconf(3) reads a constant of the system.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    match (started_ticks, boot_s) {
        (Some(t), Some(boot)) if ticks > 0.0 => boot + t / ticks <= stamp_us as f64 * 1e-6 + 2.0,
        // Unknown: assume it is the creator.
        _ => true,
    }
}

/// Whether run `prefix` (with the pid and stamp of [`parse_prefix`]) is alive.
pub fn liveness(prefix: &str, pid: u32, stamp_us: u64) -> Result<Liveness, Error> {
    let path = lock_path(prefix);
    let lock = match File::open(&path) {
        Ok(file) => match crate::output::run_dir::try_lock(&file) {
            Ok(true) => Some(file),
            Ok(false) => return Ok(Liveness::Alive("its launcher holds its lock".into())),
            Err(e) => return Ok(Liveness::Alive(format!("its lock cannot be tested: {e}"))),
        },
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            if creator_alive(pid, stamp_us) {
                return Ok(Liveness::Alive(format!("process {pid}, which made it, is running")));
            }
            None
        }
        Err(e) => return Ok(Liveness::Alive(format!("its lock cannot be opened: {e}"))),
    };
    let run = RunId::parse(prefix)?;
    if run.root_dir().exists() {
        let cfg = run.config()?;
        let mut live = Vec::new();
        let listed = IpcNode::list(&cfg, |state| {
            match &state {
                NodeState::Dead(_) | NodeState::Undefined(_) => {}
                NodeState::Alive(view) => live.push(
                    iceoryx2::node::NodeView::details(view)
                        .as_ref()
                        .map(|d| d.name().as_str().to_owned())
                        .unwrap_or_default(),
                ),
                NodeState::Inaccessible(_) => live.push("(inaccessible)".into()),
            }
            CallbackProgression::Continue
        });
        if let Err(e) = listed {
            return Ok(Liveness::Alive(format!("its nodes cannot be listed: {e:?}")));
        }
        if !live.is_empty() {
            return Ok(Liveness::Alive(format!("nodes alive: {}", live.join(", "))));
        }
    }
    Ok(Liveness::Dead(lock))
}

/// The muv runs that have files in `/dev/shm` or `/tmp/iceoryx2` now: (prefix, pid, stamp).
pub fn runs_with_files() -> Vec<(String, u32, u64)> {
    let mut out: Vec<(String, u32, u64)> = Vec::new();
    for dir in [SHM_DIR, ROOT_BASE] {
        let Ok(entries) = std::fs::read_dir(dir) else { continue };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some((prefix, pid, stamp)) = parse_prefix(&name)
                && !out.iter().any(|(p, ..)| p == prefix)
            {
                out.push((prefix.to_owned(), pid, stamp));
            }
        }
    }
    out.sort();
    out
}

/// What [`clean`] did with one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Cleaned {
    /// Dead: its files were removed (or would be, in a dry run).
    Removed {
        /// The run's prefix.
        prefix: String,
        /// How many files and directories.
        files: usize,
    },
    /// Alive, or not known to be dead: left alone.
    Kept {
        /// The run's prefix.
        prefix: String,
        /// Why it counts as alive.
        why: String,
    },
    /// Dead, but removing its files failed.
    Failed {
        /// The run's prefix.
        prefix: String,
        /// The error.
        error: String,
    },
}

/// Removes the files of every dead muv run (see the module's rules); with `dry_run`, only
/// says what it would remove. Live runs are reported and left alone.
pub fn clean(dry_run: bool) -> Vec<Cleaned> {
    let mut out = Vec::new();
    for (prefix, pid, stamp) in runs_with_files() {
        let lock = match liveness(&prefix, pid, stamp) {
            Ok(Liveness::Alive(why)) => {
                out.push(Cleaned::Kept { prefix, why });
                continue;
            }
            Ok(Liveness::Dead(lock)) => lock,
            Err(e) => {
                out.push(Cleaned::Failed { prefix, error: e.to_string() });
                continue;
            }
        };
        let result = if dry_run {
            ipc::run_files(&prefix).map(|f| f.len())
        } else {
            ipc::remove_run_files(&prefix).map(|f| f.len())
        };
        // The lock (when there was one) is held until the files are gone.
        drop(lock);
        out.push(match result {
            Ok(files) => Cleaned::Removed { prefix, files },
            Err(e) => Cleaned::Failed { prefix, error: e.to_string() },
        });
    }
    out
}

/// How long the last follower of a dead agent's run waits for the others to end before it
/// leaves the run's files to `muv clean` (they end within a second of their agent).
pub const ORPHAN_WAIT: Duration = Duration::from_secs(2);

/// The shared memory of a run on an agent's host (`muv agent`), removed by the last of the
/// run's followers to end should the agent die outright: nobody else on that host would, and a
/// finished run leaves nothing. Each follower an agent starts (`muv-follower --of-agent`) holds
/// one for its life; while its agent lives it does nothing (the agent removes the run's files).
#[derive(Debug)]
pub struct OrphanedRun {
    run: Option<RunId>,
}

impl OrphanedRun {
    /// The run of this process (from its environment).
    pub fn of_this_process() -> Self {
        OrphanedRun { run: RunId::from_env().ok().flatten() }
    }
}

impl Drop for OrphanedRun {
    fn drop(&mut self) {
        if let Some(run) = &self.run
            && crate::runtime::process::parent_gone()
        {
            remove_when_dead(run.prefix(), ORPHAN_WAIT);
        }
    }
}

/// Removes the files of run `prefix` once it is dead (by [`liveness`]), asking again for up to
/// `wait` while its other processes end; returns whether it is gone. Of several processes of
/// the run calling this as they end, the last one finds every other node gone.
pub fn remove_when_dead(prefix: &str, wait: Duration) -> bool {
    let Some((prefix, pid, stamp)) = parse_prefix(prefix) else { return false };
    let until = Instant::now() + wait;
    loop {
        // Alive: another process of the run, or another cleaner holding the lock for a moment.
        if let Ok(Liveness::Dead(lock)) = liveness(prefix, pid, stamp) {
            let removed = ipc::remove_run_files(prefix).is_ok();
            drop(lock);
            return removed;
        }
        if Instant::now() >= until {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_of_file_names() {
        let run = RunId::generate();
        let name = format!("{}node.0_10_0.global_mgmt", run.prefix());
        let (prefix, pid, _) = parse_prefix(&name).expect("a generated prefix parses");
        assert_eq!(prefix, run.prefix());
        assert_eq!(pid, std::process::id());
        assert_eq!(parse_prefix(&format!("{}.lock", run.prefix())).map(|p| p.0), Some(run.prefix()));
        for other in ["muv", "muvx", "muv_1_", "muvtest_1_", "muvAB_cd_x", "iox2_abc", "muv-fleet-x"] {
            assert_eq!(parse_prefix(other), None, "{other}");
        }
    }

    #[test]
    fn a_held_lock_keeps_a_run_alive_and_goes_with_it() {
        let run = RunId::generate();
        let (prefix, pid, stamp) = parse_prefix(run.prefix()).expect("a generated prefix parses");
        let lock = RunLock::acquire(&run).expect("lock");
        // flock is per open file: this process's second open of the file cannot take it.
        assert!(matches!(liveness(prefix, pid, stamp), Ok(Liveness::Alive(why)) if why.contains("lock")));
        drop(lock);
        assert!(!lock_path(prefix).exists());
        // No lock file: the creator's pid (this process) says alive.
        assert!(matches!(liveness(prefix, pid, stamp), Ok(Liveness::Alive(why)) if why.contains("running")));
    }

    #[test]
    fn the_creator_of_a_fresh_prefix_is_this_process_and_a_later_one_is_not() {
        let run = RunId::generate();
        let (_, pid, stamp) = parse_prefix(run.prefix()).expect("a generated prefix parses");
        assert!(creator_alive(pid, stamp));
        // A prefix stamped long before this process started belongs to an earlier one.
        assert!(!creator_alive(pid, stamp - 3_600_000_000 * 24 * 365));
    }
}
