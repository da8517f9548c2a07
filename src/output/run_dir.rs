//! The run directory of docs/runtime.md §5, shared by `muv sim` and `muv run`.

use std::path::{Path, PathBuf};

use crate::error::Error;
use crate::fleet::bounds;
use crate::fleet::scenario::Scenario;
use crate::output::record::{self, RunRecord};
use crate::output::report::{self, Report, RunInfo};
use crate::paper::control::ControllerKind;

/// Name of the vehicle file copied into a run directory.
pub const VEHICLE_FILE: &str = "vehicle.toml";
/// Name of the resolved scenario in a run directory.
pub const SCENARIO_FILE: &str = "scenario.toml";

/// `runs/<scenario>-<controller>-<UTC date-time>` unless the user named one.
pub fn run_dir(out: Option<&Path>, scenario: &Scenario, kind: ControllerKind) -> PathBuf {
    match out {
        Some(dir) => dir.to_path_buf(),
        None => {
            let stamp = humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string();
            let stamp: String = stamp.chars().filter(|c| c.is_ascii_digit()).collect();
            let (date, time) = stamp.split_at(8.min(stamp.len()));
            PathBuf::from("runs").join(format!("{}-{}-{date}-{time}", scenario.file.scenario.name, kind.name()))
        }
    }
}

/// Creates the directory and writes the resolved scenario and the vehicle file into it, so
/// that `muv sim <dir>/scenario.toml` runs the same thing again.
///
/// Before anything is written it checks what the user can get wrong, as [`Error::Usage`]
/// (exit code 2): a directory that is a file, that cannot be created or written, or that holds
/// files already (refused, unless `force` and it is a run directory: then it is emptied), and
/// a run whose recordings would not fit the file system's free space or whose record would not
/// fit the machine's available memory ([`check_room`]).
pub fn prepare(dir: &Path, scenario: &Scenario, force: bool) -> Result<(), Error> {
    let usage = |reason: String| Error::Usage(format!("run directory {}: {reason}", dir.display()));
    check_room(Some(dir), scenario, 1)?;
    match std::fs::read_dir(dir) {
        Ok(entries) => {
            let names: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
            if !names.is_empty() {
                let is_run = dir.join(SCENARIO_FILE).exists();
                if !force {
                    return Err(usage(format!(
                        "holds {} files already: give a new directory{}",
                        names.len(),
                        if is_run { ", or --force to replace that run" } else { "" }
                    )));
                }
                if !is_run {
                    return Err(usage("--force replaces only a run directory (one with scenario.toml)".into()));
                }
                for path in names {
                    let removed =
                        if path.is_dir() { std::fs::remove_dir_all(&path) } else { std::fs::remove_file(&path) };
                    removed.map_err(|e| usage(format!("cannot clear {}: {e}", path.display())))?;
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(dir).map_err(|e| usage(format!("cannot be created: {e}")))?
        }
        Err(e) if dir.exists() && !dir.is_dir() => return Err(usage(format!("exists and is not a directory ({e})"))),
        Err(e) => return Err(usage(e.to_string())),
    }
    let s = dir.join(SCENARIO_FILE);
    std::fs::write(&s, scenario.resolved_toml(VEHICLE_FILE)).map_err(|e| usage(format!("cannot be written: {e}")))?;
    let v = dir.join(VEHICLE_FILE);
    std::fs::write(&v, scenario.vehicle_toml()).map_err(Error::io(&v))?;
    Ok(())
}

/// Bytes per sample of the recordings and their CSV views, an upper estimate from real runs
/// (helix: 196 + 321 B per vehicle state, 364 + 780 B per follower sample).
const STATE_BYTES_PER_SAMPLE: u64 = 560;
/// See [`STATE_BYTES_PER_SAMPLE`].
const FOLLOWER_BYTES_PER_SAMPLE: u64 = 1200;

/// What a run of `scenario` will write to disk and hold in memory, bytes (checked arithmetic:
/// `None` when it does not even fit in a u64).
pub fn run_size(scenario: &Scenario) -> Option<(u64, u64)> {
    let samples = scenario.steps();
    let n = scenario.file.followers.len() as u64;
    let per_sample_disk =
        (n + 1).checked_mul(STATE_BYTES_PER_SAMPLE)?.checked_add(n.checked_mul(FOLLOWER_BYTES_PER_SAMPLE)?)?;
    let state = std::mem::size_of::<crate::fleet::engine::StateSample>() as u64;
    let follower = std::mem::size_of::<crate::paper::control::FollowerSample>() as u64;
    let per_sample_memory = (n + 1).checked_mul(state)?.checked_add(n.checked_mul(follower)?)?;
    Some((samples.checked_mul(per_sample_disk)?, samples.checked_mul(per_sample_memory)?))
}

/// Refuses a run whose outputs would not fit the free space of the file system `dir` is on (if
/// it writes a run directory), or whose record (held in memory to derive the report), times
/// `copies` run at once, would not fit the available memory.
pub fn check_room(dir: Option<&Path>, scenario: &Scenario, copies: u64) -> Result<(), Error> {
    let samples = scenario.steps();
    let too_big = |what: String| {
        Error::Usage(format!(
            "{}: {samples} samples of {} vehicles {what}; shorten scenario.duration or raise scenario.dt",
            scenario.path.display(),
            scenario.file.followers.len() + 1
        ))
    };
    let Some((disk, memory)) = run_size(scenario) else {
        return Err(too_big("are more bytes than a 64-bit count holds".into()));
    };
    if let Some(dir) = dir
        && let Some(free) = free_space(dir)
        && disk > free
    {
        return Err(too_big(format!(
            "need about {} of disk, and {} has {} free",
            mib(disk),
            existing_ancestor(dir).display(),
            mib(free)
        )));
    }
    let memory = memory.saturating_mul(copies);
    if let Some(available) = available_memory()
        && memory > available
    {
        return Err(too_big(format!("need about {} of memory, and {} is available", mib(memory), mib(available))));
    }
    Ok(())
}

fn mib(bytes: u64) -> String {
    format!("{:.0} MiB", bytes as f64 / (1u64 << 20) as f64)
}

/// The nearest ancestor of `dir` that exists (the file system the run directory will be on).
fn existing_ancestor(dir: &Path) -> &Path {
    let absolute = dir.ancestors().find(|p| p.exists());
    absolute.filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Free bytes for an unprivileged user on the file system of `dir`, if the system says.
fn free_space(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let path = std::ffi::CString::new(existing_ancestor(dir).as_os_str().as_bytes()).ok()?;
    let mut st = std::mem::MaybeUninit::<libc::statvfs>::uninit();
    // SAFETY: statvfs writes a `struct statvfs` into `st` and reads the NUL-terminated `path`;
    // `st` is read only when it returned 0.
    let st = unsafe {
        if libc::statvfs(path.as_ptr(), st.as_mut_ptr()) != 0 {
            return None;
        }
        st.assume_init()
    };
    // A pseudo file system (/proc, /sys) has no blocks and says nothing about room.
    if st.f_blocks == 0 {
        return None;
    }
    st.f_bavail.checked_mul(st.f_frsize)
}

/// `MemAvailable` of /proc/meminfo, bytes.
fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// ω of Lemma 2 for the bounds in the report (any value in (0, 1) gives a residual set).
pub const REPORT_OMEGA: f64 = 0.5;

/// Writes the CSV views and `report.json` of a finished (or interrupted) run.
pub fn finish(dir: &Path, scenario: &Scenario, record: &RunRecord, info: &RunInfo) -> Result<Report, Error> {
    record::write_csvs(dir, info.dt, record)?;
    let mut report = report::build(info, record);
    // The proofs' constants measured on a diverged run: over the samples before, as the metrics.
    let before = info.diverged.as_ref().map(|d| record.before(d.step));
    let measured = before.as_ref().unwrap_or(record);
    let constants =
        bounds::proof_constants_from_record(scenario, &measured.states, &measured.followers, report::RMS_FROM_S);
    // JSON has no NaN or ∞: bounds that are not all finite numbers (gains at the edge of f64)
    // are left out rather than written as nulls that would read as "no bound".
    report.bounds = Some(bounds::fixed_time_bounds_with(scenario, REPORT_OMEGA, &constants)).filter(|b| b.is_finite());
    write_report(dir, &report)?;
    Ok(report)
}

/// Writes `report.json`.
pub fn write_report(dir: &Path, report: &Report) -> Result<(), Error> {
    let path = dir.join("report.json");
    let json = serde_json::to_string_pretty(report)
        .map_err(|source| Error::Json { what: path.display().to_string(), source })?;
    std::fs::write(&path, json + "\n").map_err(Error::io(&path))
}

/// The short table printed after a run.
pub fn summary_table(report: &Report) -> String {
    let mut s = format!(
        "{} / {} / {}: {} samples in {:.3} s wall ({:.0}x real time)\n",
        report.scenario, report.controller, report.mode, report.steps, report.wall_s, report.realtime_factor
    );
    if let Some(d) = &report.diverged {
        s += &format!("diverged: {d}; the numbers below cover the samples before\n");
    }
    s += "follower  events  savings%  max interval s  RMS err >20s  settling s  final err\n";
    let opt = |x: Option<f64>, prec: usize| x.map_or("-".to_string(), |v| format!("{v:.prec$}"));
    for f in &report.followers {
        s += &format!(
            "{:>8}  {:>6}  {:>8.2}  {:>14}  {:>12}  {:>10}  {:>9}\n",
            f.id,
            f.events,
            f.savings_pct,
            opt(f.inter_event_s.max, 2),
            opt(f.rms_formation_error_after_20s, 4),
            opt(f.settling_time_s, 2),
            opt(f.final_formation_error, 5),
        );
    }
    s
}
