//! Helpers shared by the tests that start real processes.
#![allow(dead_code, reason = "each test binary uses its own subset")]

use std::path::{Path, PathBuf};
use std::sync::Mutex;

pub static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

pub fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("topology/{name}.toml"))
}

pub fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// Files of `dir`'s run that appeared since `before` (its iceoryx2 prefix is in processes.json):
/// other programs' runs on the machine do not count.
pub fn leftovers(before: &[String], dir: &Path) -> Vec<String> {
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("processes.json")).unwrap()).unwrap();
    let prefix = p["prefix"].as_str().unwrap().to_string();
    shm_files().into_iter().filter(|f| !before.contains(f) && f.starts_with(&prefix)).collect()
}

pub fn shm_files() -> Vec<String> {
    let mut out = Vec::new();
    for dir in ["/dev/shm", "/tmp/iceoryx2"] {
        if let Ok(entries) = std::fs::read_dir(dir) {
            out.extend(
                entries
                    .flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with("muv")),
            );
        }
    }
    out.sort();
    out
}

/// The followers whose deaths a report lists (`faults[]` of kind `death`), in its order.
pub fn deaths(report: &serde_json::Value) -> Vec<u64> {
    report["faults"]
        .as_array()
        .map(|f| f.iter().filter(|f| f["kind"] == "death").map(|f| f["follower"].as_u64().unwrap()).collect())
        .unwrap_or_default()
}

/// The Python of muv's Python followers (scripts/python-env.sh: a virtual environment under
/// target/ with muv_follower installed from the checkout), made once per test binary.
pub fn python() -> PathBuf {
    static PYTHON: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PYTHON
        .get_or_init(|| {
            let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/python-env.sh");
            let out = std::process::Command::new(&script).output().expect("run scripts/python-env.sh");
            assert!(out.status.success(), "scripts/python-env.sh: {}", String::from_utf8_lossy(&out.stderr));
            PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
        })
        .clone()
}

/// A file of the source tree.
pub fn source(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}
