//! The room a run needs before it starts: the bytes of each file it writes (by the CSV views
//! chosen), against the free space of the file system and, for a run held in memory, the
//! memory available. A run that does not fit is refused before it writes anything.

use std::path::{Path, PathBuf};

use crate::record::{self, CSV_AGE_COLUMN, CSV_EVENT_ROW, CSV_FOLLOWER_ROW, CSV_STATE_ROW, CSV_THRUSTER_ROW};
use muv_fleet::scenario::Scenario;

/// The run would not fit: its recordings on the disk, or its record in memory.
#[derive(Debug, thiserror::Error)]
#[error("{}: {samples} samples of {vehicles} vehicles {what}; shorten scenario.duration or raise scenario.dt", .scenario.display())]
pub struct NoRoom {
    /// The scenario file.
    pub scenario: PathBuf,
    /// Samples the run would take.
    pub samples: u64,
    /// Vehicles, leader included.
    pub vehicles: usize,
    /// What does not fit, and where.
    pub what: String,
}

/// An upper estimate of the bytes of a run's CSV views (states.csv and the follower CSVs): what
/// `--csv auto` weighs.
pub fn csv_size(scenario: &Scenario) -> u64 {
    let n = scenario.file.followers.len() as u64;
    scenario.steps().saturating_mul((n + 1) * CSV_STATE_ROW + n * CSV_FOLLOWER_ROW)
}

/// An estimate of the bytes of report.json for `scenario`, high (the helix's 4 followers: 16 KB
/// of 28 KiB), and what a run reserves for it when it starts ([`RunDir::reserve_report`](crate::run_dir::RunDir::reserve_report)).
pub fn report_size(scenario: &Scenario) -> u64 {
    let n = scenario.file.followers.len() as u64;
    let faults = scenario.file.thruster_faults.len() as u64;
    REPORT_BYTES + n * REPORT_FOLLOWER_BYTES + edges(scenario) * REPORT_EDGE_BYTES + faults * REPORT_FAULT_BYTES
}

/// An estimate of the bytes of physics.json (the physics' summary of a `muv run`), high, and
/// what the physics reserves for it when it starts.
pub fn physics_summary_size(scenario: &Scenario) -> u64 {
    let faults = scenario.file.thruster_faults.len() as u64;
    REPORT_BYTES + edges(scenario) * REPORT_EDGE_BYTES + faults * REPORT_FAULT_BYTES
}

/// report.json without its followers, edges and faults (the helix: 3 KB), bytes, high.
const REPORT_BYTES: u64 = 8 << 10;
/// report.json per follower (the helix: 2.5 KB), per directed edge (its `edges` and `links`
/// entries: under 500 B) and per fault (under 300 B), bytes, high.
const REPORT_FOLLOWER_BYTES: u64 = 4 << 10;
const REPORT_EDGE_BYTES: u64 = 1 << 10;
const REPORT_FAULT_BYTES: u64 = 1 << 9;
/// The run's small files: scenario.toml, vehicle.toml, sim.json or processes.json and
/// monitor.json (under 4 KB each for the helix), bytes, high.
const RUN_FILES_BYTES: u64 = 64 << 10;

fn edges(scenario: &Scenario) -> u64 {
    scenario.file.followers.iter().map(|f| f.neighbours.len() as u64).sum()
}

/// The bytes a run writes to its directory, file by file: what the free-space check counts
/// ([`disk_size`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DiskSize {
    /// (file, bytes at most), in the order a run writes them; `follower-<id>.bin` and
    /// `follower-<id>.csv` stand for every follower's.
    pub files: Vec<(&'static str, u64)>,
}

impl DiskSize {
    /// The bytes of one file (0 for one the run does not write).
    pub fn of(&self, file: &str) -> u64 {
        self.files.iter().filter(|(f, _)| *f == file).map(|(_, b)| b).sum()
    }
    /// All of them (checked: `None` past a u64).
    pub fn total(&self) -> Option<u64> {
        self.files.iter().try_fold(0u64, |t, (_, b)| t.checked_add(*b))
    }
}

/// What a run of `scenario` writes with the CSV `views` (`auto` resolved as the run resolves it):
/// the recordings at most (every record at its largest encoding, [`record::STATE_RECORD_MAX`]
/// and the others, which the writers reserve per sample; an event for every follower at every
/// sample; the [`record::POPULATE_BYTES`] each writer allocates ahead), the views and the JSON
/// files estimated high. `None` when the bytes do not even fit in a u64.
pub fn disk_size(scenario: &Scenario, views: CsvViews) -> Option<DiskSize> {
    let steps = scenario.steps();
    let n = scenario.file.followers.len() as u64;
    let ideal = scenario.network().is_ideal();
    let thrusters = !scenario.file.thruster_faults.is_empty();
    let edges = edges(scenario);
    // One recording: `records` records of at most `len` bytes, its header, the room ahead.
    let bin = |records: u64, len: usize| -> Option<u64> {
        steps
            .checked_mul(records)?
            .checked_mul(len as u64)?
            .checked_add((record::HEADER + record::POPULATE_BYTES) as u64)
    };
    let rows = |rows: u64, len: u64| steps.checked_mul(rows)?.checked_mul(len);
    let mut files = vec![
        ("states.bin", bin(n + 1, record::STATE_RECORD_MAX)?),
        ("follower-<id>.bin", bin(1, record::FOLLOWER_RECORD_MAX)?.checked_mul(n)?),
        ("events.bin", bin(n, record::EVENT_RECORD_MAX)?),
    ];
    if thrusters {
        files.push(("thrusters.bin", bin(n, record::THRUST_RECORD_MAX)?));
    }
    if !ideal {
        files.push(("links.bin", bin(edges, record::LINK_RECORD_MAX)?));
    }
    if scenario.file.links.medium == muv_fleet::link::MediumKind::Shared {
        // At most one transmission per vehicle and sample.
        files.push(("medium.bin", bin(n + 1, record::TRANSMISSION_RECORD_MAX)?));
    }
    let views = views.resolve(scenario).0;
    if views != CsvViews::None {
        files.push(("states.csv", rows(n + 1, CSV_STATE_ROW)?));
        files.push(("events.csv", rows(n, CSV_EVENT_ROW)?));
        if thrusters {
            files.push(("thrusters.csv", rows(n, CSV_THRUSTER_ROW)?));
        }
    }
    if matches!(views, CsvViews::All | CsvViews::Auto) {
        // A follower's rows, and an age column per neighbour where the links are not ideal.
        let ages = if ideal { 0 } else { rows(edges, CSV_AGE_COLUMN)? };
        files.push(("follower-<id>.csv", rows(n, CSV_FOLLOWER_ROW)?.checked_add(ages)?));
    }
    files.push(("report.json", report_size(scenario)));
    files.push(("physics.json", physics_summary_size(scenario)));
    files.push(("scenario.toml, vehicle.toml, sim.json, processes.json, monitor.json", RUN_FILES_BYTES));
    Some(DiskSize { files })
}

/// What a run of `scenario` will write to disk ([`disk_size`]: its recordings, the CSV `views`
/// it writes, its JSON files) and what its record takes in memory where one is held (`muv
/// sweep` derives its reports from records in memory), bytes (checked arithmetic: `None` when
/// it does not even fit in a u64).
pub fn run_size(scenario: &Scenario, views: CsvViews) -> Option<(u64, u64)> {
    let samples = scenario.steps();
    let n = scenario.file.followers.len() as u64;
    let state = std::mem::size_of::<muv_fleet::engine::StateSample>() as u64;
    let follower = std::mem::size_of::<muv_paper::control::FollowerSample>() as u64;
    let per_sample_memory = (n + 1).checked_mul(state)?.checked_add(n.checked_mul(follower)?)?;
    // Links that are not ideal: one `LinkSample` per edge per sample.
    let link_memory = if scenario.network().is_ideal() {
        0
    } else {
        edges(scenario).checked_mul(std::mem::size_of::<muv_fleet::link::LinkSample>() as u64)?
    };
    let per_sample_memory = per_sample_memory.checked_add(link_memory)?;
    let disk = disk_size(scenario, views)?.total()?;
    Some((disk, samples.checked_mul(per_sample_memory)?))
}

/// Refuses a run whose recordings and CSV `views` would not fit the free space of the file
/// system `dir` is on (if it writes a run directory), or whose record, held in memory to derive
/// the reports `records_held` times at once (`muv sweep`'s threads; 0 for `muv sim` and
/// `muv run`, whose recordings stream to disk), would not fit the available memory.
pub fn check_room(dir: Option<&Path>, scenario: &Scenario, views: CsvViews, records_held: u64) -> Result<(), NoRoom> {
    let free = dir.and_then(|d| free_space(d).map(|free| (existing_ancestor(d), free)));
    let available = if records_held > 0 { available_memory() } else { None };
    room(scenario, views, records_held, free, available)
}

/// The verdict of [`check_room`] given the free bytes of the output's file system (with the
/// directory they are of) and the available memory, bytes: apart, so that a test can give them.
fn room(
    scenario: &Scenario,
    views: CsvViews,
    records_held: u64,
    free: Option<(&Path, u64)>,
    available: Option<u64>,
) -> Result<(), NoRoom> {
    let too_big = |what: String| NoRoom {
        scenario: scenario.path.clone(),
        samples: scenario.steps(),
        vehicles: scenario.file.followers.len() + 1,
        what,
    };
    let Some((disk, memory)) = run_size(scenario, views) else {
        return Err(too_big("are more bytes than a 64-bit count holds".into()));
    };
    if let Some((dir, free)) = free
        && disk > free
    {
        return Err(too_big(format!(
            "need about {} of disk for the recordings and the CSV views, and {} has {} free",
            bytes(disk),
            dir.display(),
            bytes(free)
        )));
    }
    let memory = memory.saturating_mul(records_held);
    if let Some(available) = available
        && memory > available
    {
        return Err(too_big(format!("need about {} of memory, and {} is available", bytes(memory), bytes(available))));
    }
    Ok(())
}

/// Bytes as a user reads them: MiB, and the exact count.
fn bytes(n: u64) -> String {
    format!("{} ({n} bytes)", mib(n))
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

/// Which CSV views a run writes (`--csv`): they are derived from the recordings, which are the
/// record, and `muv export RUN_DIR --csv` writes them later.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CsvViews {
    /// `all` when the views would take at most [`AUTO_CSV_BYTES`], else `none` (said on stderr).
    #[default]
    Auto,
    /// Every view: `states.csv`, `events.csv`, `follower-<i>.csv`, `thrusters.csv`.
    All,
    /// The views of the vehicles and of the communication: states.csv, events.csv and
    /// thrusters.csv, no per-follower file.
    Vehicles,
    /// None: the recordings, report.json and the figures only.
    None,
}

/// Above this estimate of their bytes, `--csv auto` writes no CSV view: 1 GiB, which the 4-,
/// 16- and 32-follower runs of 150 s stay under and a 64-follower one passes.
pub const AUTO_CSV_BYTES: u64 = 1 << 30;

impl CsvViews {
    /// Every choice, in the order `--help` lists them.
    pub const ALL: [CsvViews; 4] = [CsvViews::Auto, CsvViews::All, CsvViews::Vehicles, CsvViews::None];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            CsvViews::Auto => "auto",
            CsvViews::All => "all",
            CsvViews::Vehicles => "vehicles",
            CsvViews::None => "none",
        }
    }

    /// The views a run of `scenario` writes, and, when `auto` skips them, why (for stderr).
    pub fn resolve(self, scenario: &Scenario) -> (CsvViews, Option<String>) {
        if self != CsvViews::Auto {
            return (self, None);
        }
        let bytes = csv_size(scenario);
        if bytes <= AUTO_CSV_BYTES {
            (CsvViews::All, None)
        } else {
            let why = format!(
                "the CSV views of this run would take about {} MiB: not written (the recordings hold everything; \
                 `muv export RUN_DIR --csv` writes them, `--csv all` writes them during the run)",
                bytes >> 20
            );
            (CsvViews::None, Some(why))
        }
    }

    pub(crate) fn vehicles(self) -> bool {
        matches!(self, CsvViews::All | CsvViews::Vehicles | CsvViews::Auto)
    }
    pub(crate) fn followers(self) -> bool {
        matches!(self, CsvViews::All | CsvViews::Auto)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn helix(duration_s: f64) -> Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../topology/helix.toml");
        let duration = format!("scenario.duration={duration_s}").parse().expect("override");
        Scenario::load(&path, &[duration]).expect("helix")
    }

    #[test]
    fn a_file_system_too_small_for_the_recordings_is_refused_naming_it_and_the_bytes() {
        let s = helix(150.0);
        let (need, _) = run_size(&s, CsvViews::Auto).expect("size");
        let dir = Path::new("/mnt/small");
        let e = room(&s, CsvViews::Auto, 0, Some((dir, 2 << 20)), None).expect_err("refused");
        let text = e.to_string();
        // The user's to fix (exit 2): `run_dir`'s test of `RunDirError::NoRoom` says so.
        assert!(text.contains("/mnt/small has 2 MiB (2097152 bytes) free"), "{text}");
        assert!(text.contains(&format!("({need} bytes) of disk")), "{text}");
        // Just enough room is enough.
        assert!(room(&s, CsvViews::Auto, 0, Some((dir, need)), None).is_ok());
        // Without the views, the recordings alone.
        let (records, _) = run_size(&s, CsvViews::None).expect("size");
        assert!(records < need / 2, "{records} of {need}");
        assert!(room(&s, CsvViews::None, 0, Some((dir, records)), None).is_ok());
    }

    /// Every file a run writes is in the estimate, at the record sizes the writers reserve:
    /// thrusters.bin and its view with thruster faults, links.bin and the age columns with links
    /// that are not ideal, the followers' logs, events.bin, the views `--csv` writes, report.json.
    #[test]
    fn the_estimate_counts_every_file_a_run_writes() {
        let plain = helix(30.0);
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../topology/helix.toml");
        let sets = ["scenario.duration=30", "links.loss=\"gilbert_elliott\"", "links.latency_s=0.05"];
        let overrides: Vec<muv_fleet::scenario::Override> = sets.iter().map(|s| s.parse().expect("override")).collect();
        let mut faulty = Scenario::load(&path, &overrides).expect("helix");
        faulty.file.thruster_faults.push("2:3@10=off".parse().expect("thruster fault"));
        let (steps, n, edges) = (plain.steps(), 4u64, edges(&plain));
        let bin =
            |records: u64, len: usize| steps * records * len as u64 + (record::HEADER + record::POPULATE_BYTES) as u64;

        let p = disk_size(&plain, CsvViews::All).expect("size");
        assert_eq!(p.of("states.bin"), bin(n + 1, record::STATE_RECORD_MAX));
        assert_eq!(p.of("follower-<id>.bin"), n * bin(1, record::FOLLOWER_RECORD_MAX));
        assert_eq!(p.of("events.bin"), bin(n, record::EVENT_RECORD_MAX));
        assert_eq!((p.of("thrusters.bin"), p.of("links.bin"), p.of("thrusters.csv")), (0, 0, 0));
        assert_eq!(p.of("report.json"), report_size(&plain));
        assert!(p.of("states.csv") > 0 && p.of("events.csv") > 0 && p.of("follower-<id>.csv") > 0);

        let f = disk_size(&faulty, CsvViews::All).expect("size");
        assert_eq!(f.of("thrusters.bin"), bin(n, record::THRUST_RECORD_MAX));
        assert_eq!(f.of("links.bin"), bin(edges, record::LINK_RECORD_MAX));
        assert_eq!(f.of("thrusters.csv"), steps * n * CSV_THRUSTER_ROW);
        assert_eq!(f.of("follower-<id>.csv"), p.of("follower-<id>.csv") + steps * edges * CSV_AGE_COLUMN);
        assert!(f.of("report.json") > p.of("report.json"));
        assert_eq!(run_size(&faulty, CsvViews::All).expect("size").0, f.total().expect("total"));

        // The views `--csv` writes, and only those.
        let none = disk_size(&faulty, CsvViews::None).expect("size");
        assert!(none.files.iter().all(|(file, _)| !file.ends_with(".csv")), "{none:?}");
        let vehicles = disk_size(&faulty, CsvViews::Vehicles).expect("size");
        assert_eq!(vehicles.of("follower-<id>.csv"), 0);
        assert_eq!(vehicles.of("thrusters.csv"), f.of("thrusters.csv"));
    }

    #[test]
    fn memory_counts_only_where_a_record_is_held() {
        let s = helix(150.0);
        let (_, memory) = run_size(&s, CsvViews::None).expect("size");
        // muv sim and muv run hold no record: whatever memory there is, it is not asked.
        assert!(room(&s, CsvViews::None, 0, None, Some(1)).is_ok());
        // muv sweep holds one per thread.
        assert!(room(&s, CsvViews::None, 2, None, Some(2 * memory)).is_ok());
        let e = room(&s, CsvViews::None, 2, None, Some(2 * memory - 1)).expect_err("refused");
        assert!(e.to_string().contains("of memory"), "{e}");
    }
}
