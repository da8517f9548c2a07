//! The multi-process runtime: real processes on iceoryx2, checked against `muv sim`.
//!
//! The tests of this file share the machine's two cores, so they run one at a time (a lock);
//! the test of two simultaneous runs starts its two runs itself.

use std::ffi::OsStr;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use crate::common::{
    MUV, alive, leftovers, muv, muv_into, muv_into_ok, muv_ok, pids, processes, report, scenario, serial, shm_files,
};

/// The per-follower numbers of a report, without what only the transport knows.
fn follower_numbers(r: &serde_json::Value) -> serde_json::Value {
    r["followers"].clone()
}

fn assert_same_as_sim(name: &str, controller: &str, duration: Option<&str>) {
    let tmp = tempfile::tempdir().unwrap();
    let (run, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
    let scen = scenario(name);
    let mut args = vec![scen.to_str().unwrap(), "--controller", controller];
    if let Some(d) = duration {
        args.extend(["--set", d]);
    }
    let before = shm_files();
    muv_into_ok([&["run"], &args[..]].concat(), &run);
    muv_into_ok([&["sim"], &args[..]].concat(), &sim);
    for file in ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"] {
        let (a, b) = (std::fs::read(run.join(file)).unwrap(), std::fs::read(sim.join(file)).unwrap());
        assert!(a == b, "{name} {controller}: {file} differs between muv run and muv sim");
    }
    let (rr, rs) = (report(&run), report(&sim));
    assert_eq!(follower_numbers(&rr), follower_numbers(&rs), "{name} {controller}: per-follower report numbers");
    assert_eq!(rr["mode"], "lockstep");
    assert_eq!(rr["runtime"]["sequence_gaps"], 0);
    // The monitor counted real messages: one per event of events.csv, as the follower itself says.
    let events = std::fs::read_to_string(run.join("events.csv")).unwrap();
    for f in rr["followers"].as_array().unwrap() {
        let id = f["id"].as_u64().unwrap();
        let in_csv = events.lines().skip(1).filter(|l| l.split(',').nth(1) == Some(&id.to_string())).count() as u64;
        assert_eq!(f["messages_sent"].as_u64().unwrap(), in_csv, "follower {id}: monitor vs events.csv");
        assert_eq!(f["events"].as_u64().unwrap(), in_csv, "follower {id}: own count vs events.csv");
        let own = std::fs::read_to_string(run.join(format!("follower-{id}.csv"))).unwrap();
        let last_seq: u64 = own.lines().last().unwrap().rsplit(',').next().unwrap().parse().unwrap();
        assert_eq!(last_seq, in_csv, "follower {id}: its last sequence number");
        assert_eq!(f["bytes_sent"].as_u64().unwrap(), in_csv * 144);
    }
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
    for pid in pids(&processes(&run)) {
        assert!(!alive(pid), "process {pid} outlived muv run");
    }
}

#[test]
fn lockstep_equals_sim_helix_afxdo_et() {
    let _s = serial();
    assert_same_as_sim("helix", "afxdo-et", None);
}

#[test]
fn lockstep_equals_sim_helix_ndo_dsc() {
    let _s = serial();
    assert_same_as_sim("helix", "ndo-dsc", None);
}

#[test]
fn lockstep_equals_sim_dubins_afxdo_et() {
    let _s = serial();
    assert_same_as_sim("dubins", "afxdo-et", None);
}

#[test]
fn lockstep_equals_sim_dubins_ndo_dsc() {
    let _s = serial();
    assert_same_as_sim("dubins", "ndo-dsc", None);
}

/// A run that diverges ends in `muv run` at the sample where `muv sim` ends it, with the same
/// bytes, the same report and exit code 3, cleanly (every process gone, nothing left in shared
/// memory): a follower's own numbers (the physics learns of them from its step-done) and a
/// vehicle's state (the physics' own check).
#[test]
fn lockstep_equals_sim_when_the_run_diverges() {
    let _s = serial();
    let scen = scenario("helix");
    let cases: [(&[&str], &str); 2] = [
        (&["--set", "scenario.dt=0.1"], "follower 4: f̂ not finite at t = 4.7 s"),
        (
            &["--set", "follower.1.eta0=[1,6,4,0.1,1.5,0.1]", "--set", "follower.1.nu0=[0,0,0,0,20,0]"],
            "follower 1: pitch θ crossed ±π/2 (from 1.5 to 1.671 rad) at t = 0.01 s",
        ),
    ];
    for (set, message) in cases {
        let tmp = tempfile::tempdir().unwrap();
        let (run, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
        let before = shm_files();
        let go = |mode: &str, out: &Path| {
            let o = muv_into([&[mode, scen.to_str().unwrap()], set].concat(), out);
            let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
            assert_eq!(o.status.code(), Some(3), "muv {mode} {set:?}: {stderr}");
            assert!(stderr.contains(message), "muv {mode} {set:?}: expected `{message}` in {stderr}");
        };
        go("run", &run);
        go("sim", &sim);
        for file in ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"]
        {
            let (a, b) = (std::fs::read(run.join(file)).unwrap(), std::fs::read(sim.join(file)).unwrap());
            let why = || format!("{}\nvs\n{}", String::from_utf8_lossy(&a), String::from_utf8_lossy(&b));
            assert!(
                a == b,
                "{set:?}: {file} differs between muv run and muv sim (runtime {}): {}",
                report(&run)["runtime"],
                why()
            );
        }
        let (rr, rs) = (report(&run), report(&sim));
        assert_eq!(rr["mode"], "lockstep");
        assert_eq!(rr["diverged"], rs["diverged"], "{set:?}");
        assert_eq!(rr["steps"], rs["steps"], "{set:?}");
        assert_eq!(follower_numbers(&rr), follower_numbers(&rs), "{set:?}: per-follower report numbers");
        assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
        for pid in pids(&processes(&run)) {
            assert!(!alive(pid), "process {pid} outlived a diverged muv run");
        }
    }
}

#[test]
fn two_simultaneous_runs_both_equal_sim() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let scen = scenario("helix");
    let args = |out: &Path| {
        let mut c = Command::new(MUV);
        c.arg("run").arg(&scen).args(["--quiet", "--no-plot", "--set", "scenario.duration=20", "--out"]).arg(out);
        c
    };
    let (a, b, sim) = (tmp.path().join("a"), tmp.path().join("b"), tmp.path().join("sim"));
    let mut ca = args(&a).spawn().unwrap();
    let mut cb = args(&b).spawn().unwrap();
    assert!(ca.wait().unwrap().success());
    assert!(cb.wait().unwrap().success());
    muv_into_ok(["sim", scen.to_str().unwrap(), "--set", "scenario.duration=20"], &sim);
    for dir in [&a, &b] {
        for file in ["states.csv", "events.csv", "follower-2.csv"] {
            assert!(std::fs::read(dir.join(file)).unwrap() == std::fs::read(sim.join(file)).unwrap(), "{file}");
        }
    }
}

#[test]
fn realtime_keeps_its_deadlines_and_ctrl_c_stops_everything() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let scen = scenario("helix");
    // 5 s at real time, 4 follower processes: no sample misses its 10 ms. A stall of the VM
    // itself (tens of ms, seen once in minutes of real-time runs here; BENCHMARKS.md §3.3) is
    // beyond any software, so a second run is allowed: one of the two must be clean.
    let mut misses = Vec::new();
    for attempt in 0..2 {
        let rt = tmp.path().join(format!("rt-{attempt}"));
        muv_into_ok(["run", scen.to_str().unwrap(), "--realtime", "1", "--set", "scenario.duration=5"], &rt);
        let r = report(&rt);
        assert_eq!(r["mode"], "realtime");
        assert_eq!(r["steps"], 500);
        assert!(r["realtime_factor"].as_f64().unwrap() < 1.2, "real time is paced: {}", r["realtime_factor"]);
        misses.push((r["deadline_misses"].as_u64().unwrap(), r["runtime"].clone()));
        if misses.last().is_some_and(|(m, _)| *m == 0) {
            break;
        }
    }
    assert_eq!(misses.last().map(|(m, _)| *m), Some(0), "deadline misses in both runs: {misses:?}");

    // Ctrl-C (SIGINT to muv run) in the middle of a real-time run.
    let before = shm_files();
    let out = tmp.path().join("int");
    let mut child = Command::new(MUV)
        .arg("run")
        .arg(&scen)
        .args(["--realtime", "--quiet", "--no-plot", "--out"])
        .arg(&out)
        .spawn()
        .unwrap();
    let p = processes(&out);
    std::thread::sleep(Duration::from_millis(800));
    let children = pids(&p);
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let sent = Instant::now();
    let status = child.wait().unwrap();
    let took = sent.elapsed();
    // A clean stop, but not a success: 130, as a shell reports a program ended by SIGINT.
    assert_eq!(status.code(), Some(130), "an interrupted run exits 130");
    assert!(took < Duration::from_secs(3), "muv run took {took:?} to stop");
    for pid in children {
        assert!(!alive(pid), "process {pid} still running after Ctrl-C");
    }
    let r = report(&out);
    assert_eq!(r["interrupted"], true);
    assert!(r["steps"].as_u64().unwrap() > 10 && r["steps"].as_u64().unwrap() < 15_000);
    assert!(std::fs::read_to_string(out.join("states.csv")).unwrap().lines().count() > 10);
    assert_eq!(leftovers(&before, &out), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn sixteen_follower_processes_equal_sim() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (run, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
    let before = shm_files();
    muv_into_ok(["run", "--followers", "16", "--set", "scenario.duration=10"], &run);
    muv_into_ok(["sim", "--followers", "16", "--set", "scenario.duration=10"], &sim);
    assert_eq!(pids(&processes(&run)).len(), 18, "physics, monitor and 16 follower processes");
    for file in ["states.csv", "events.csv", "follower-1.csv", "follower-16.csv"] {
        assert!(std::fs::read(run.join(file)).unwrap() == std::fs::read(sim.join(file)).unwrap(), "{file} differs");
    }
    assert_eq!(follower_numbers(&report(&run)), follower_numbers(&report(&sim)));
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

/// The `muv` executable alone, copied into an empty directory and started there, runs a whole
/// fleet of processes (its roles) and gives the bytes of `muv sim`: nothing else needs building
/// or installing.
#[test]
fn the_muv_executable_alone_runs_the_fleet() {
    let _g = serial();
    let tmp = tempfile::tempdir().unwrap();
    let exe = tmp.path().join("muv");
    std::fs::copy(MUV, &exe).unwrap();
    let (run, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
    let scen = scenario("helix");
    let before = shm_files();
    let child = Command::new(&exe)
        .current_dir(tmp.path())
        .args(["run", scen.to_str().unwrap(), "--set", "scenario.duration=150", "--quiet", "--no-plot", "--out"])
        .arg(&run)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Every process listed is alive during the run, under its role's name.
    let p = processes(&run);
    let mut roles =
        vec![(p["physics"].as_u64().unwrap(), "muv-physics"), (p["monitor"].as_u64().unwrap(), "muv-monitor")];
    roles.extend(p["followers"].as_object().unwrap().values().map(|x| (x.as_u64().unwrap(), "muv-follower")));
    assert!(roles.len() >= 6, "{} processes", roles.len());
    for (pid, name) in &roles {
        // A process names itself once it has started: give a loaded machine time.
        let comm = || std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap_or_default();
        let until = Instant::now() + Duration::from_secs(10);
        while comm().trim() != *name && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(2));
        }
        assert_eq!(comm().trim(), *name, "pid {pid} is not alive as {name}");
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        assert!(cmdline.starts_with(name.as_bytes()), "argv[0] of pid {pid} is not {name}");
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "muv run from a copy failed: {}", String::from_utf8_lossy(&out.stderr));
    let sim_out = Command::new(&exe)
        .current_dir(tmp.path())
        .args(["sim", scen.to_str().unwrap(), "--set", "scenario.duration=150", "--quiet", "--no-plot", "--out"])
        .arg(&sim)
        .output()
        .unwrap();
    assert!(sim_out.status.success());
    for file in ["states.csv", "events.csv"] {
        assert!(std::fs::read(run.join(file)).unwrap() == std::fs::read(sim.join(file)).unwrap(), "{file} differs");
    }
    assert!(leftovers(&before, &run).is_empty());
}

/// A disk that passes the free-space check and then fills stops a lockstep `muv run` the way it
/// stops `muv sim`: the physics ends the run at the first sample it cannot record (a follower
/// whose log has no room ends with its error, a death the physics sees), the launcher gathers
/// what was recorded into report.json (reserved at the start) and exits 1 naming the file and
/// the samples; `muv report DIR` reads it, and rebuilds the directory of a killed run from
/// recordings whose last record is cut and an empty events.bin once there is room.
#[test]
fn a_disk_that_fills_during_muv_run_stops_it_with_its_report() {
    use std::os::unix::process::ExitStatusExt;
    let _serial = serial();
    let before = shm_files();
    let Some(run) = crate::common::run_on_a_filling_disk("run") else { return };
    let (dir, stderr) = (&run.dir, &run.stderr);
    assert_eq!(run.status.signal(), None, "{stderr}");
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains(": no space left on device at t = "), "{stderr}");
    assert!(!stderr.contains("not a muv recording") && !stderr.contains("signal"), "{stderr}");
    let n = crate::common::samples_recorded(stderr).unwrap_or_else(|| panic!("the samples recorded: {stderr}"));
    assert!(n > 0 && n < run.steps, "{n} samples: {stderr}");
    let r = report(dir);
    assert_eq!(r["steps"].as_u64(), Some(n), "{stderr}");
    assert_eq!(r["no_space"]["step"].as_u64(), Some(n), "{}", r["no_space"]);
    let physics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("physics.json")).unwrap()).unwrap();
    assert!(physics["error"].as_str().is_some_and(|e| e.contains("no space left on device")), "{physics}");
    assert!(leftovers(&before, dir).is_empty(), "{:?}", leftovers(&before, dir));
    muv_ok([OsStr::new("report"), dir.as_os_str()]);

    // The directory of a run killed on a full disk by an older muv: no report, no physics
    // summary, the last record of states.bin cut, events.bin empty. Rebuilt once there is room.
    run.fs.unfill();
    std::fs::remove_file(dir.join("report.json")).unwrap();
    std::fs::remove_file(dir.join("physics.json")).unwrap();
    let states = dir.join("states.bin");
    let len = std::fs::metadata(&states).unwrap().len();
    std::fs::OpenOptions::new().write(true).open(&states).unwrap().set_len(len - 3).unwrap();
    std::fs::write(dir.join("events.bin"), b"").unwrap();
    let o = muv([OsStr::new("report"), dir.as_os_str()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("rebuilt it from the recordings"), "{stderr}");
    // The sample whose last state was cut is not whole: the report covers the ones before.
    assert_eq!(report(dir)["steps"].as_u64(), Some(n - 1));
}

/// A live run's directory is never replaced: while a `muv sim`, a `muv run` (real time) or a
/// `muv sweep` writes its directory, `--force` of any of them into it is exit 2 naming the
/// live one's command and pid, and the live one ends as it would have (before, the second
/// deleted the first's files, and a `muv sim` failed on its vanished sim.json). `muv sweep
/// --out` follows a run's rules: a file or a directory of other files is exit 2, a previous
/// sweep is replaced with `--force` only.
#[test]
fn a_live_runs_directory_is_never_replaced() {
    use std::process::{Child, Stdio};
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    let h = h.to_str().unwrap();
    let start = |args: &[&str], dir: &Path| -> Child {
        Command::new(MUV)
            .args(args)
            .args(["--quiet", "--out"])
            .arg(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let try_into = |dir: &Path| -> Vec<(String, Output)> {
        let d = dir.to_str().unwrap();
        let tries: [&[&str]; 3] = [
            &["sim", h, "--set", "scenario.duration=1", "--no-plot", "--force", "--out", d],
            &["run", h, "--set", "scenario.duration=1", "--no-plot", "--force", "--out", d],
            &["sweep", h, "--set", "scenario.duration=1", "--grid", "controller.mu1=10,20", "--force", "--out", d],
        ];
        tries.iter().map(|a| (a[0].to_string(), muv([*a, &["--quiet"]].concat()))).collect()
    };
    let wait_for = |path: &Path| {
        let until = Instant::now() + Duration::from_secs(30);
        while !path.exists() {
            assert!(Instant::now() < until, "no {}", path.display());
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    let interrupt = |child: Child, what: &str| {
        unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(130), "{what}: {}", String::from_utf8_lossy(&out.stderr));
    };
    // Fifty points: a sweep that lasts.
    let grid = format!("controller.mu1={}", (10..60).map(|v| v.to_string()).collect::<Vec<_>>().join(","));
    // Each live one is stopped (SIGSTOP) while the others try, so that it cannot end first.
    let lives: [(&str, Vec<&str>, &str); 3] = [
        ("sim", vec!["sim", h, "--set", "scenario.duration=600", "--csv", "none", "--no-plot"], "sim.json"),
        ("run", vec!["run", h, "--realtime", "1", "--no-plot"], "states.bin"),
        ("sweep", vec!["sweep", h, "--set", "scenario.duration=300", "--grid", &grid, "--jobs", "1"], ""),
    ];
    for (name, args, marker) in lives {
        let dir = tmp.path().join(name);
        let live = start(&args, &dir);
        if marker.is_empty() {
            wait_for(&dir);
            // Created and locked at once, before its first point.
            std::thread::sleep(Duration::from_millis(100));
        } else {
            wait_for(&dir.join(marker));
        }
        unsafe { libc::kill(live.id() as i32, libc::SIGSTOP) };
        let before: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.file_name()).collect();
        for (cmd, out) in try_into(&dir) {
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "muv {cmd} --force into a live muv {name}: {stderr}");
            let holder = format!("muv {name} (pid {})", live.id());
            assert!(stderr.contains(&holder) && stderr.contains("never replaced"), "expected `{holder}` in {stderr}");
        }
        let after: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().map(|e| e.file_name()).collect();
        unsafe { libc::kill(live.id() as i32, libc::SIGCONT) };
        assert!(before.iter().all(|f| after.contains(f)), "muv {name}'s files were touched: {before:?} → {after:?}");
        interrupt(live, name);
        if name != "sweep" {
            assert_eq!(report(&dir)["interrupted"], true, "muv {name} ended without its report");
        }
    }

    // `muv sweep --out`: a file, someone's files, a previous sweep.
    let sweep = |dir: &Path, force: bool| {
        let d = dir.to_str().unwrap();
        let args =
            ["sweep", h, "--set", "scenario.duration=1", "--grid", "controller.mu1=10,20", "--quiet", "--out", d];
        let force: &[&str] = if force { &["--force"] } else { &[] };
        let out = muv([&args[..], force].concat());
        (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    let file = tmp.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let (code, stderr) = sweep(&file, false);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("not a directory"), "{stderr}");
    let theirs = tmp.path().join("theirs");
    std::fs::create_dir(&theirs).unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    for force in [false, true] {
        let (code, stderr) = sweep(&theirs, force);
        assert_eq!(code, Some(2), "{stderr}");
        let expect = if force { "replaces only a sweep directory" } else { "holds 1 files already" };
        assert!(stderr.contains(expect), "{stderr}");
        assert_eq!(std::fs::read_to_string(theirs.join("notes.txt")).unwrap(), "mine");
    }
    let again = tmp.path().join("again");
    assert_eq!(sweep(&again, false).0, Some(0));
    std::fs::write(again.join("stale.txt"), "old").unwrap();
    let (code, stderr) = sweep(&again, false);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--force to replace that sweep"), "{stderr}");
    assert_eq!(sweep(&again, true).0, Some(0));
    assert!(!again.join("stale.txt").exists() && again.join("sweep.csv").is_file());
}
