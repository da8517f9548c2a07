//! Liveness and cleanup: which nodes of a run are alive or dead, the stale resources of dead
//! ones, and every file a run leaves in `/dev/shm` and `/tmp/iceoryx2`.

use std::path::{Path as StdPath, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::{CallbackProgression, NodeState};

use super::error::{IpcError, Result, ice};
use super::node::IpcNode;
use super::run_id::{ROOT_BASE, RunId, SHM_DIR};

/// A node found dead by [`cleanup_dead_nodes`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeadNode {
    /// Its node name (`follower-2`, …); empty when iceoryx2 could not read its details.
    pub name: String,
    /// Its iceoryx2 node id.
    pub node_id: u128,
    /// The process it belonged to, when known.
    pub pid: Option<i32>,
    /// Whether this call removed its resources (false when another process was already doing
    /// it or had done it).
    pub cleaned: bool,
}

fn node_name_of<V: NodeView>(view: &V) -> String {
    view.details().as_ref().map(|d| d.name().as_str().to_owned()).unwrap_or_default()
}

/// Finds the dead nodes of the run `cfg` belongs to and removes their stale resources (ports,
/// connections, shared memory), which frees their slots for a restart. Liveness is only ever
/// known by asking: the physics calls this when a follower misses a step deadline.
pub fn cleanup_dead_nodes(cfg: &Config) -> Result<Vec<DeadNode>> {
    let mut dead = Vec::new();
    IpcNode::list(cfg, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    })
    .map_err(ice("list nodes"))?;

    let mut found = Vec::with_capacity(dead.len());
    for view in dead {
        let name = node_name_of(&view);
        let node_id = view.id().value();
        let pid = view.details().as_ref().map(|d| d.process_id().value());
        let cleaned = view.try_remove_stale_resources().is_ok();
        found.push(DeadNode { name, node_id, pid, cleaned });
    }
    Ok(found)
}

/// Whether a node called `name` (see [`Role::node_name`](super::Role::node_name)) of the run
/// `cfg` belongs to is alive: `Some(true)` if at least one is alive, `Some(false)` if there are
/// only dead ones (not yet cleaned up), `None` if there is none. A hung process counts as alive:
/// pair this with a deadline.
pub fn node_alive(cfg: &Config, name: &str) -> Result<Option<bool>> {
    let mut result = None;
    IpcNode::list(cfg, |state| {
        match &state {
            NodeState::Alive(view) if node_name_of(view) == name => {
                result = Some(true);
                return CallbackProgression::Stop;
            }
            NodeState::Dead(view) if node_name_of(view) == name => result = Some(false),
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(ice("list nodes"))?;
    Ok(result)
}

/// The names of the live nodes of the run `cfg` belongs to.
pub fn live_nodes(cfg: &Config) -> Result<Vec<String>> {
    let mut names = Vec::new();
    IpcNode::list(cfg, |state| {
        if let NodeState::Alive(view) = &state {
            names.push(node_name_of(view));
        }
        CallbackProgression::Continue
    })
    .map_err(ice("list nodes"))?;
    Ok(names)
}

/// Every file of run `prefix` that exists now: in `/dev/shm` and anywhere under
/// `/tmp/iceoryx2` (its own root directory and, should a process have used the default root,
/// prefixed files there).
pub fn run_files(prefix: &str) -> Result<Vec<PathBuf>> {
    let run = RunId::parse(prefix)?;
    let mut out = Vec::new();
    collect_prefixed(StdPath::new(SHM_DIR), run.prefix(), false, &mut out)?;
    collect_prefixed(StdPath::new(ROOT_BASE), run.prefix(), true, &mut out)?;
    Ok(out)
}

fn collect_prefixed(dir: &StdPath, prefix: &str, recurse: bool, out: &mut Vec<PathBuf>) -> Result<()> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(IpcError::Io { op: "read directory", path: dir.to_owned(), source });
        }
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let matches = entry.file_name().to_string_lossy().starts_with(prefix);
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        if matches {
            out.push(path);
        } else if recurse && is_dir {
            collect_prefixed(&path, prefix, true, out)?;
        }
    }
    Ok(())
}

/// Removes every file of run `prefix` (see [`run_files`]), the `…global_mgmt` segment that
/// iceoryx2 leaves in `/dev/shm` even after a clean shutdown and everything a killed process
/// left behind included. Refuses ([`IpcError::RunStillAlive`]) while a node of the run is
/// alive, since it would pull shared memory from under it; dead nodes are fine. Returns what
/// was removed.
pub fn remove_run_files(prefix: &str) -> Result<Vec<PathBuf>> {
    let run = RunId::parse(prefix)?;
    if run.root_dir().exists() {
        let cfg = run.config()?;
        let alive = live_nodes(&cfg)?;
        if !alive.is_empty() {
            return Err(IpcError::RunStillAlive { prefix: prefix.to_owned(), names: alive });
        }
    }
    remove_files(prefix)
}

/// Removes the files of a run that has ended — every process it started is gone — even while a
/// node of another program (a viewer, a user's tool) is still attached: it gets up to `grace`
/// to detach, then the run's files go (what it has mapped stays valid for it; nothing new ever
/// arrives). Returns what was removed and the nodes that were still attached.
pub fn remove_ended_run_files(prefix: &str, grace: std::time::Duration) -> Result<(Vec<PathBuf>, Vec<String>)> {
    let run = RunId::parse(prefix)?;
    let mut attached = Vec::new();
    if run.root_dir().exists() {
        let cfg = run.config()?;
        let until = std::time::Instant::now() + grace;
        loop {
            attached = live_nodes(&cfg)?;
            if attached.is_empty() || std::time::Instant::now() >= until {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
    Ok((remove_files(prefix)?, attached))
}

fn remove_files(prefix: &str) -> Result<Vec<PathBuf>> {
    let files = run_files(prefix)?;
    for path in &files {
        let result = if path.is_dir() { std::fs::remove_dir_all(path) } else { std::fs::remove_file(path) };
        match result {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(IpcError::Io { op: "remove", path: path.clone(), source });
            }
        }
    }
    Ok(files)
}
