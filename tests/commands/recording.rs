//! Issue 18: the recordings are the record, the CSV views are chosen (`--csv`) and can be
//! written later (`muv export RUN_DIR --csv`) with the same bytes; a one-process run killed at
//! any sample leaves recordings that read back whole.

use std::path::Path;
use std::process::Command;

use muv::fleet::generate::{GenRequest, GraphKind, write_fleet};
use muv::fleet::scenario::Scenario;
use muv::output::digest::{AUTO_CSV_BYTES, CsvViews};
use muv::output::run_dir::csv_size as csv_bytes;

const MUV: &str = env!("CARGO_BIN_EXE_muv");

fn sim(dir: &Path, extra: &[&str]) {
    let o = Command::new(MUV)
        .arg("sim")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml"))
        .args(["--quiet", "--no-plot", "--set", "scenario.duration=25", "--kill", "2@8", "--restart", "2@12"])
        .args(extra)
        .arg("--out")
        .arg(dir)
        .output()
        .expect("muv sim");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn csvs(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("run dir")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".csv"))
        .collect();
    v.sort();
    v
}

#[test]
fn csv_views_are_chosen_and_exported_later_with_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let (all, none, vehicles) = (tmp.path().join("all"), tmp.path().join("none"), tmp.path().join("vehicles"));
    sim(&all, &[]);
    sim(&none, &["--csv", "none"]);
    sim(&vehicles, &["--csv", "vehicles"]);
    let every = csvs(&all);
    assert_eq!(every.len(), 6, "{every:?}");
    assert_eq!(csvs(&none), Vec::<String>::new());
    assert_eq!(csvs(&vehicles), ["events.csv", "states.csv"]);
    // The same report whatever the views.
    let report = |d: &Path| {
        let mut r: serde_json::Value = serde_json::from_slice(&std::fs::read(d.join("report.json")).unwrap()).unwrap();
        r["wall_s"] = 0.into();
        r["realtime_factor"] = 0.into();
        r
    };
    assert_eq!(report(&all), report(&none));
    // Written later from the recordings: byte for byte those of the run, report.json untouched.
    let before = std::fs::read(none.join("report.json")).unwrap();
    let o = Command::new(MUV).arg("export").arg(&none).arg("--csv").output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(csvs(&none), every);
    for f in &every {
        assert!(std::fs::read(all.join(f)).unwrap() == std::fs::read(none.join(f)).unwrap(), "{f} differs");
    }
    assert_eq!(std::fs::read(none.join("report.json")).unwrap(), before);
    // Bad input: not a run, an unknown view.
    let o = Command::new(MUV).arg("export").arg(tmp.path()).arg("--csv").output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let o = Command::new(MUV).args(["sim", "--csv", "some"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}

/// `--csv auto` keeps every view of the paper's fleets and writes none for a fleet whose views
/// would pass 1 GiB (64 followers × 150 s: about 1.1 GB), saying why.
#[test]
fn auto_views_are_proportionate_to_the_fleet() {
    let helix = Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml"), &[]).unwrap();
    assert!(csv_bytes(&helix) < 100 << 20, "{}", csv_bytes(&helix));
    assert_eq!(CsvViews::Auto.resolve(&helix), (CsvViews::All, None));
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("fleet.toml");
    write_fleet(&GenRequest::new(64, GraphKind::Chain), &path).unwrap();
    let fleet = Scenario::load(&path, &[]).unwrap();
    assert!(csv_bytes(&fleet) > AUTO_CSV_BYTES);
    let (views, why) = CsvViews::Auto.resolve(&fleet);
    assert_eq!(views, CsvViews::None);
    assert!(why.unwrap().contains("muv export RUN_DIR --csv"));
    assert_eq!(CsvViews::All.resolve(&fleet), (CsvViews::All, None));
}

/// A `muv sim` killed outright leaves recordings whole up to the sample it reached: every record
/// reads back (the memory-mapped writers count a record only once its bytes are in).
#[test]
fn a_one_process_run_killed_outright_leaves_readable_recordings() {
    use muv::fleet::engine::StateSample;
    use muv::output::record::{Records, trim};
    use muv::paper::control::FollowerSample;
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("killed");
    let mut child = Command::new(MUV)
        .arg("sim")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml"))
        .args(["--quiet", "--no-plot", "--out"])
        .arg(&dir)
        .spawn()
        .unwrap();
    // Until some samples are in, then SIGKILL in the middle of the run (150 s takes seconds).
    let states = dir.join("states.bin");
    let started = std::time::Instant::now();
    while muv::output::record::recorded_bytes(&states).unwrap().unwrap_or(0) < 100_000 {
        assert!(started.elapsed().as_secs() < 30, "no samples recorded");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    trim(&states).unwrap();
    let n = Records::<StateSample>::open(&states).unwrap().collect::<Result<Vec<_>, _>>().unwrap().len();
    assert!(n >= 500, "{n} states");
    let f = dir.join("follower-1.bin");
    trim(&f).unwrap();
    let samples: Vec<FollowerSample> = Records::open(&f).unwrap().map(|r| r.unwrap()).collect();
    assert!(samples.windows(2).all(|w| w[1].step == w[0].step + 1), "follower-1.bin has a hole");
    assert!(samples.len() as u64 * 5 + 5 >= n as u64, "{} samples for {n} states", samples.len());
}

/// A tmpfs of 2 MiB mounted on a fresh directory for as long as it lives (root only): `None`,
/// said on stderr, where mounting is not allowed.
struct SmallFs(tempfile::TempDir);

impl SmallFs {
    fn mount() -> Option<Self> {
        let dir = tempfile::tempdir().ok()?;
        let o = Command::new("mount").args(["-t", "tmpfs", "-o", "size=2M", "tmpfs"]).arg(dir.path()).output();
        match o {
            Ok(o) if o.status.success() => Some(SmallFs(dir)),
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
}

impl Drop for SmallFs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.0.path()).status();
    }
}

/// The recordings' size is known before a run starts and checked against the free space of the
/// output's file system: on a 2 MiB tmpfs the 150 s helix (about 37 MB of recordings) is refused
/// with exit 2 by `muv sim` and by `muv run`, naming the directory, the bytes it needs and the
/// bytes free, and nothing is written there (and no process started: `muv run` checks before it
/// spawns).
#[test]
fn a_run_that_would_not_fit_the_file_system_is_refused_before_it_starts() {
    let Some(fs) = SmallFs::mount() else { return };
    let mount = fs.0.path();
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("topology/helix.toml");
    for command in ["sim", "run"] {
        let out = mount.join(format!("{command}-run"));
        let started = std::time::Instant::now();
        let o = Command::new(MUV)
            .arg(command)
            .arg(&scenario)
            .args(["--quiet", "--no-plot", "--out"])
            .arg(&out)
            .output()
            .expect("muv");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "muv {command}: {stderr}");
        assert!(stderr.contains(&format!("{} has 2 MiB (2097152 bytes) free", mount.display())), "{stderr}");
        assert!(stderr.contains("bytes) of disk"), "the bytes needed: {stderr}");
        let left: Vec<_> = std::fs::read_dir(mount).expect("mount").flatten().map(|e| e.path()).collect();
        assert!(left.is_empty(), "muv {command} wrote {left:?}");
        // A refusal, not a run: the 150 s helix takes seconds.
        assert!(started.elapsed() < std::time::Duration::from_secs(5), "muv {command} ran");
    }
}
