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
