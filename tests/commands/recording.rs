//! The recordings are the record, the CSV views are chosen (`--csv`) and can be
//! written later (`muv export RUN_DIR --csv`) with the same bytes; a one-process run killed at
//! any sample leaves recordings that read back whole.

use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

use muv::fleet::generate::{GenRequest, GraphKind, write_fleet};
use muv::fleet::scenario::Scenario;
use muv::output::digest::{AUTO_CSV_BYTES, CsvViews};
use muv::output::room::csv_size as csv_bytes;

use crate::common::{MUV, Tmpfs, muv, muv_into, muv_into_ok, scenario};

fn sim(dir: &Path, extra: &[&str]) {
    let helix = scenario("helix");
    let faults = ["--set", "scenario.duration=25", "--kill", "2@8", "--restart", "2@12"];
    muv_into_ok([&["sim", helix.to_str().unwrap()][..], &faults, extra].concat(), dir);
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
    let o = muv([OsStr::new("export"), none.as_os_str(), "--csv".as_ref()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(csvs(&none), every);
    for f in &every {
        assert!(std::fs::read(all.join(f)).unwrap() == std::fs::read(none.join(f)).unwrap(), "{f} differs");
    }
    assert_eq!(std::fs::read(none.join("report.json")).unwrap(), before);
    // Bad input: not a run, an unknown view.
    let o = muv([OsStr::new("export"), tmp.path().as_os_str(), "--csv".as_ref()]);
    assert_eq!(o.status.code(), Some(2));
    let o = muv(["sim", "--csv", "some"]);
    assert_eq!(o.status.code(), Some(2));
}

/// `--csv auto` keeps every view of the paper's fleets and writes none for a fleet whose views
/// would pass 1 GiB (64 followers × 150 s: about 1.1 GB), saying why.
#[test]
fn auto_views_are_proportionate_to_the_fleet() {
    let helix = Scenario::load(&scenario("helix"), &[]).unwrap();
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
        .arg(scenario("helix"))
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

/// The recordings' size is known before a run starts and checked against the free space of the
/// output's file system: on a 2 MiB tmpfs the 150 s helix (about 37 MB of recordings) is refused
/// with exit 2 by `muv sim` and by `muv run`, naming the directory, the bytes it needs and the
/// bytes free, and nothing is written there (and no process started: `muv run` checks before it
/// spawns).
#[test]
fn a_run_that_would_not_fit_the_file_system_is_refused_before_it_starts() {
    // A tmpfs of 2 MiB (root only; skipped where mounting is not allowed).
    let Some(fs) = Tmpfs::mount("2M") else { return };
    let mount = fs.path();
    let helix = scenario("helix");
    for command in ["sim", "run"] {
        let out = mount.join(format!("{command}-run"));
        let started = std::time::Instant::now();
        let o = muv_into([command, helix.to_str().unwrap()], &out);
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

/// Starts `muv sim` of the helix for `duration` s with `extra` into `dir`, and returns once its
/// states.bin holds `bytes` record bytes (some thousand samples in).
fn started_sim(dir: &Path, duration: u32, extra: &[&str], bytes: usize) -> std::process::Child {
    let mut child = Command::new(MUV)
        .arg("sim")
        .arg(scenario("helix"))
        .args(["--quiet", "--set", &format!("scenario.duration={duration}")])
        .args(extra)
        .arg("--out")
        .arg(dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let states = dir.join("states.bin");
    let started = std::time::Instant::now();
    while muv::output::record::recorded_bytes(&states).ok().flatten().unwrap_or(0) < bytes {
        assert!(started.elapsed().as_secs() < 60, "no samples recorded");
        assert!(child.try_wait().unwrap().is_none(), "muv sim ended before it was stopped");
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child
}

fn muv_report(dir: &Path) -> std::process::Output {
    muv([OsStr::new("report"), dir.as_os_str()])
}

/// A `muv sim` killed outright, SIGKILL in the middle of its run: `muv report` refuses while it
/// runs, then rebuilds report.json and the views from its recordings and sim.json. The report is
/// the report of exactly the samples recorded: its followers' numbers and the bounds' measured
/// constants equal those [`report::build`](muv::output::report::build) computes from the same
/// samples held in memory, its faults are the planned ones before the kill (not the one after)
/// and a `physics-death` at the first sample not recorded in whole.
#[test]
fn a_killed_muv_sim_is_reported_from_its_recordings() {
    use muv::fleet::bounds::{fixed_time_bounds_with, measured::proof_constants_from_record};
    use muv::fleet::engine::Engine;
    use muv::fleet::fault::FaultPlan;
    use muv::fleet::scenario::Override;
    use muv::output::record::{Records, RunRecord};
    use muv::output::report::{self, FaultKind, Report};
    use muv::paper::control::{ControllerKind, FollowerSample};

    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("killed");
    let faults = ["--kill", "2@3", "--restart", "2@5", "--kill", "3@5000", "--csv", "all"];
    let mut child = started_sim(&dir, 6000, &faults, 4 << 20);
    let running = muv_report(&dir);
    let stderr = String::from_utf8_lossy(&running.stderr);
    assert_eq!(running.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("the run is still going (muv sim, pid"), "{stderr}");
    assert!(!dir.join("report.json").exists(), "a report of a run still going");
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(dir.join("sim.json").exists() && !dir.join("report.json").exists());
    // The commands that read a report say how to get one.
    let plot = muv([OsStr::new("plot"), dir.as_os_str()]);
    let stderr = String::from_utf8_lossy(&plot.stderr);
    assert_eq!(plot.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("its muv sim did not finish (killed?); `muv report"), "{stderr}");

    let rebuilt = muv_report(&dir);
    let stderr = String::from_utf8_lossy(&rebuilt.stderr);
    assert!(rebuilt.status.success(), "{stderr}");
    assert!(stderr.contains("its muv sim was killed at t = ") && stderr.contains("rebuilt it"), "{stderr}");
    assert!(!dir.join("sim.json").exists(), "the journal of a reported run is gone");
    let r: Report = serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    let steps = r.steps;
    assert!(steps > 1000 && steps < 600_000, "{steps} samples");
    let kinds: Vec<FaultKind> = r.faults.iter().map(|f| f.kind).collect();
    assert_eq!(kinds, [FaultKind::Kill, FaultKind::Restart, FaultKind::PhysicsDeath], "{:?}", r.faults);
    assert!((r.faults[2].at_s - steps as f64 * 0.01).abs() < 1e-9);
    assert!(!r.interrupted && r.diverged.is_none());

    // The same samples in memory: the engine run one sample further, cut to what each file holds.
    let recorded = |name: String| Records::<FollowerSample>::open(&dir.join(name)).unwrap().count();
    let duration: Override = format!("scenario.duration={}", (steps + 1) as f64 * 0.01).parse().unwrap();
    let s = muv::fleet::scenario::Scenario::load(&dir.join("scenario.toml"), &[duration]).unwrap();
    let plan =
        FaultPlan { kills: vec!["2@3".parse().unwrap()], restarts: vec!["2@5".parse().unwrap()], ..Default::default() };
    let mut rec = RunRecord::new(&s.follower_ids(), s.steps());
    Engine::new(&s, ControllerKind::AfxdoEt).with_faults(plan.clone()).run(&mut rec, |_| {}).unwrap();
    rec.states.truncate(steps as usize * 5);
    for (id, samples) in &mut rec.followers {
        samples.truncate(recorded(format!("follower-{id}.bin")));
    }
    let counts = report::follower_counts(&rec);
    let mut info = muv::sim::run_info(&s, ControllerKind::AfxdoEt, &counts, steps, &plan, 0.0);
    info.faults.push(r.faults[2].clone());
    let mut memory = report::build(&info, &rec);
    let constants = proof_constants_from_record(&s, &rec.states, &rec.followers, report::RMS_FROM_S);
    memory.bounds =
        Some(fixed_time_bounds_with(&s, muv::output::run_dir::REPORT_OMEGA, &constants)).filter(|b| b.is_finite());
    // Compared as text, the wall time aside: every number as report.json writes it.
    let text = |json: &str| -> String {
        json.lines().filter(|l| !l.contains("\"wall_s\"") && !l.contains("\"realtime_factor\"")).collect()
    };
    let on_disk = std::fs::read_to_string(dir.join("report.json")).unwrap();
    assert_eq!(
        text(&on_disk),
        text(&serde_json::to_string_pretty(&memory).unwrap()),
        "the report of the samples recorded"
    );
    // The views (`--csv all`, from sim.json): states.csv of the whole samples, every event.
    let rows = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap().lines().count() as u64 - 1;
    assert_eq!(rows("states.csv"), steps * 5);
    assert_eq!(rows("events.csv"), r.followers.iter().map(|f| f.events).sum::<u64>());
    assert_eq!(rows("follower-2.csv"), r.followers[1].steps_run);

    // And from now on it is a run directory like any other.
    let again = muv_report(&dir);
    assert!(again.status.success() && !String::from_utf8_lossy(&again.stderr).contains("rebuilt"));
}

/// Ctrl-C and SIGTERM stop a `muv sim` as they stop a `muv run`: at the next sample, with its
/// report (`"interrupted": true`, the samples run), no figures, exit code 130 and no journal.
#[test]
fn ctrl_c_and_sigterm_stop_muv_sim_with_its_report() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("stopped");
        let mut child = started_sim(&dir, 6000, &[], 1 << 20);
        // SAFETY: a signal to the child this test started and has not reaped.
        unsafe { libc::kill(child.id() as i32, signal) };
        let status = child.wait().unwrap();
        let mut stderr = String::new();
        std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
        assert_eq!(status.code(), Some(130), "signal {signal}: {stderr}");
        assert!(stderr.contains("interrupted at t = "), "{stderr}");
        let r = crate::common::report(&dir);
        assert_eq!(r["interrupted"], true);
        let steps = r["steps"].as_u64().unwrap();
        assert!(steps > 0 && steps < 600_000);
        let whole = muv::output::gather::whole_samples(
            &muv::output::run_dir::RunDir::new(&dir),
            &muv::fleet::scenario::Scenario::load(&dir.join("scenario.toml"), &[]).unwrap(),
        )
        .unwrap();
        assert_eq!(whole, steps, "the report covers every sample recorded");
        assert!(!dir.join("figures").exists(), "an interrupted run draws no figures");
        assert!(!dir.join("sim.json").exists());
    }
}

/// A disk that passes the free-space check and then fills (another process takes the rest of it
/// while the run goes) stops a `muv sim` at the first sample it cannot record, never with
/// SIGBUS: exit 1, a message naming the file and the samples, report.json whole (in the room it
/// reserved at the start) covering exactly the samples the recordings hold, no journal left;
/// once there is room again, `muv export DIR --csv` writes the views it left out.
///
/// Deterministic in its outcome: the tmpfs is sized from the run's estimate, the test waits for
/// the first record (the check is behind the run) and then fills it to its last block; the
/// writers hold at most 64 KiB ahead each, so the run stops within a few dozen samples
/// (`common::run_on_a_filling_disk`, which runs it longer should it end first).
#[test]
fn a_disk_that_fills_during_muv_sim_stops_it_with_its_report() {
    use muv::fleet::engine::StateSample;
    use muv::output::record::Records;
    use muv::paper::control::FollowerSample;
    use std::os::unix::process::ExitStatusExt;
    let Some(run) = crate::common::run_on_a_filling_disk("sim") else { return };
    let (dir, stderr) = (&run.dir, &run.stderr);
    assert_eq!(run.status.signal(), None, "killed by a signal (SIGBUS is 7): {stderr}");
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(": no space left on device at t = "), "{stderr}");
    assert!(stderr.contains(&dir.display().to_string()), "names the file: {stderr}");
    let n = crate::common::samples_recorded(stderr).unwrap_or_else(|| panic!("the samples recorded: {stderr}"));
    assert!(n > 0 && n < run.steps, "{n} samples");

    let r = crate::common::report(dir);
    assert_eq!(r["steps"].as_u64(), Some(n));
    assert_eq!(r["no_space"]["step"].as_u64(), Some(n), "{}", r["no_space"]);
    assert!(r["no_space"]["file"].as_str().is_some_and(|f| f.ends_with(".bin")), "{}", r["no_space"]);
    assert_eq!(r["interrupted"], false);
    assert!(r.get("diverged").is_none());
    // The recordings hold those samples, whole.
    let states = Records::<StateSample>::open(&dir.join("states.bin")).unwrap().collect::<Result<Vec<_>, _>>().unwrap();
    let states = states.len();
    assert_eq!(states as u64, 5 * n);
    for id in 1..=4 {
        let samples = Records::<FollowerSample>::open(&dir.join(format!("follower-{id}.bin"))).unwrap().count();
        assert_eq!(samples as u64, n, "follower-{id}.bin");
    }
    let left: Vec<String> =
        std::fs::read_dir(dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert!(!left.iter().any(|f| f == "sim.json" || f.ends_with(".tmp")), "{left:?}");

    // Room again: the views from the recordings.
    run.fs.unfill();
    let o = muv([OsStr::new("export"), dir.as_os_str(), "--csv".as_ref()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = std::fs::read_to_string(dir.join("states.csv")).unwrap().lines().count() as u64 - 1;
    assert_eq!(rows, 5 * n);
}
