//! The harness every test binary shares: the `muv` executable and its runs, the scenario
//! files, processes.json, shared-memory leftovers, scratch directories and file systems.
#![allow(dead_code, reason = "each test binary uses its own subset")]

use std::ffi::{OsStr, OsString};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// The `muv` executable cargo built for these tests.
pub const MUV: &str = env!("CARGO_BIN_EXE_muv");

/// `muv ARGS`, and how it ended, whatever the exit.
pub fn muv<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    Command::new(MUV).args(args).output().expect("start muv")
}

/// `muv ARGS`, which must succeed (its stderr in the message should it not).
pub fn muv_ok<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let args: Vec<OsString> = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
    let out = muv(&args);
    assert!(out.status.success(), "muv {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// `muv ARGS --quiet --no-plot --out DIR`: a run into `dir` without figures, whatever the exit.
pub fn muv_into<I, S>(args: I, dir: &Path) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    Command::new(MUV).args(args).args(["--quiet", "--no-plot", "--out"]).arg(dir).output().expect("start muv")
}

/// [`muv_into`], which must succeed.
pub fn muv_into_ok<I, S>(args: I, dir: &Path) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let args: Vec<OsString> = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
    let out = muv_into(&args, dir);
    assert!(out.status.success(), "muv {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// processes.json of the run in `dir`, once its launcher has written it (up to 30 s: a loaded
/// machine can take seconds to start a fleet). It is written whole (a rename), and once.
pub fn processes(dir: &Path) -> serde_json::Value {
    let path = dir.join("processes.json");
    let until = Instant::now() + Duration::from_secs(30);
    while !path.exists() {
        assert!(Instant::now() < until, "no processes.json in {} after 30 s", dir.display());
        std::thread::sleep(Duration::from_millis(10));
    }
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// The pids of a run's processes.json: the physics, the monitor and every follower process
/// (a pack's once per follower it runs).
pub fn pids(processes: &serde_json::Value) -> Vec<u32> {
    let pid = |v: &serde_json::Value| u32::try_from(v.as_u64().unwrap()).unwrap();
    let mut v = vec![pid(&processes["physics"]), pid(&processes["monitor"])];
    v.extend(processes["followers"].as_object().unwrap().values().map(pid));
    v
}

/// Whether process `pid` runs. A zombie is gone for our purpose: it runs nothing and holds no
/// shared memory.
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| !s.contains(") Z "))
}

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
            let out = Command::new(&script).output().expect("run scripts/python-env.sh");
            assert!(out.status.success(), "scripts/python-env.sh: {}", String::from_utf8_lossy(&out.stderr));
            PathBuf::from(String::from_utf8_lossy(&out.stdout).trim())
        })
        .clone()
}

/// A file of the source tree.
pub fn source(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// A scratch directory in the system's temporary directory, removed when dropped (a test that
/// fails included). `name` is unique within a test binary.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("muv-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch directory");
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A tmpfs of `size` (`mount -o size=…`) on a fresh directory for as long as it lives (root only;
/// `None`, with the reason on stderr, where mounting is refused). Unmounted when dropped, a
/// test that fails included.
pub struct Tmpfs(pub tempfile::TempDir);

impl Tmpfs {
    pub fn mount(size: &str) -> Option<Tmpfs> {
        let dir = tempfile::tempdir().ok()?;
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .output();
        match o {
            Ok(o) if o.status.success() => Some(Tmpfs(dir)),
            Ok(o) => {
                eprintln!("skipped: cannot mount a tmpfs ({})", String::from_utf8_lossy(&o.stderr).trim());
                None
            }
            Err(e) => {
                eprintln!("skipped: cannot run mount ({e})");
                None
            }
        }
    }

    pub fn path(&self) -> &Path {
        self.0.path()
    }

    /// Fills what is left of the file system with `filler` (its blocks allocated, which is
    /// quick: the run being filled goes on meanwhile), down to the last block; the file stays
    /// until [`Tmpfs::unfill`] or the tmpfs goes.
    pub fn fill(&self) {
        use rustix::fs::{FallocateFlags, fallocate, statvfs};
        let f = std::fs::File::create(self.path().join("filler")).unwrap();
        let mut end = 0u64;
        let mut chunk = statvfs(self.path()).map_or(1 << 30, |s| s.f_bavail * s.f_frsize).max(4096);
        // What the run takes meanwhile makes a chunk too big: halved down to a block.
        while chunk >= 4096 {
            match fallocate(&f, FallocateFlags::empty(), end, chunk) {
                Ok(()) => end += chunk,
                Err(_) => chunk /= 2,
            }
        }
    }

    /// Frees what [`Tmpfs::fill`] took.
    pub fn unfill(&self) {
        let _ = std::fs::remove_file(self.path().join("filler"));
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let unmounted = Command::new("umount").arg(self.0.path()).status().is_ok_and(|s| s.success());
        if !unmounted {
            // Still busy (a process of a failed test): detached now, gone once it closes.
            let _ = Command::new("umount").arg("-l").arg(self.0.path()).status();
        }
    }
}

/// A child process killed and reaped when dropped (a test that fails leaves none running).
pub struct Reaped(pub std::process::Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Waits up to 60 s for the recording at `path` to hold a record (the run is past its checks
/// and going); false if the child ended first.
pub fn recording_started(child: &mut std::process::Child, path: &Path) -> bool {
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(60) {
        if muv::output::record::recorded_bytes(path).ok().flatten().unwrap_or(0) > 0 {
            return true;
        }
        if child.try_wait().ok().flatten().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

/// The N of "the report covers the N samples recorded" in `stderr`.
pub fn samples_recorded(stderr: &str) -> Option<u64> {
    let (_, rest) = stderr.split_once("the report covers the ")?;
    rest.split_whitespace().next()?.parse().ok()
}

/// What [`run_on_a_filling_disk`] leaves: the tmpfs (mounted while it lives), the run directory
/// on it, how `muv` ended and what it said.
pub struct FilledRun {
    pub fs: Tmpfs,
    pub dir: PathBuf,
    pub status: std::process::ExitStatus,
    pub stderr: String,
    /// The samples of the run.
    pub steps: u64,
}

/// `muv <command>` of the helix without views into a tmpfs just larger than the run's estimate
/// (so the free-space check passes), filled to its last block from here once the run records
/// its first sample: the run then finds the disk full within a few samples. A run that ends
/// before the disk is full (a machine fast for the fill) is tried again four times longer.
/// `None` where a tmpfs cannot be mounted.
pub fn run_on_a_filling_disk(command: &str) -> Option<FilledRun> {
    use muv::output::digest::CsvViews;
    for duration in [150u64, 600, 2400] {
        let set = format!("scenario.duration={duration}");
        let s = muv::fleet::scenario::Scenario::load(&scenario("helix"), &[set.parse().unwrap()]).unwrap();
        let (estimate, _) = muv::output::room::run_size(&s, CsvViews::None).unwrap();
        let fs = Tmpfs::mount(&(estimate + (1 << 20)).to_string())?;
        let dir = fs.path().join("run");
        let child = Command::new(MUV)
            .arg(command)
            .arg(scenario("helix"))
            .args(["--quiet", "--no-plot", "--csv", "none", "--set", &set, "--out"])
            .arg(&dir)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut child = Reaped(child);
        assert!(recording_started(&mut child.0, &dir.join("states.bin")), "muv {command} did not start");
        fs.fill();
        let status = child.0.wait().unwrap();
        let mut stderr = String::new();
        std::io::Read::read_to_string(child.0.stderr.as_mut().unwrap(), &mut stderr).unwrap();
        if status.success() {
            eprintln!("muv {command} of {duration} s ended before the disk was full: again, longer");
            continue;
        }
        return Some(FilledRun { fs, dir, status, stderr, steps: s.steps() });
    }
    panic!("muv {command} always ended before the disk was full");
}
