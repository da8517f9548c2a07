//! Faults: follower processes killed (on schedule and from outside), restarted, and the physics
//! killed. Real processes; one test at a time (they share two cores).

use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use crate::common::{
    MUV, alive, leftovers, muv, muv_into, muv_into_ok, pids, processes, report, scenario, serial, shm_files,
};

/// Runs a fault test once with each wake-up mechanism of `muv run`: `name::futex`
/// and `name::sockets` call `name(wakeup)`.
macro_rules! each_wakeup {
    ($name:ident) => {
        mod $name {
            #[test]
            fn futex() {
                super::$name("futex");
            }
            #[test]
            fn sockets() {
                super::$name("sockets");
            }
        }
    };
}

/// Waits (up to 30 s) until the physics has recorded at least `samples` samples of the helix
/// (5 vehicles; a record takes at most 210 bytes): a loaded machine can take a second to start
/// a fleet, and a fault injected before the run runs tests nothing.
fn wait_for_samples(dir: &Path, samples: u64) {
    use std::io::Read;
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let mut header = [0u8; 16];
        let recorded = std::fs::File::open(dir.join("states.bin"))
            .and_then(|mut f| f.read_exact(&mut header))
            .map_or(0, |()| u64::from_le_bytes(header[8..].try_into().unwrap()));
        if recorded >= samples * 5 * 210 {
            return;
        }
        assert!(Instant::now() < until, "{}: fewer than {samples} samples after 30 s", dir.display());
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The first fault of `kind` in a report (real-time runs may also list short stalls).
fn fault<'a>(r: &'a serde_json::Value, kind: &str) -> &'a serde_json::Value {
    r["faults"].as_array().unwrap().iter().find(|f| f["kind"] == kind).unwrap_or(&serde_json::Value::Null)
}

/// ‖η̃‖ per row of a follower CSV: (t, error).
fn errors(dir: &Path, id: u32) -> Vec<(f64, f64)> {
    std::fs::read_to_string(dir.join(format!("follower-{id}.csv")))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split(',').take(7).map(|x| x.parse().unwrap()).collect();
            (v[0], v[1..7].iter().map(|x| x * x).sum::<f64>().sqrt())
        })
        .collect()
}

/// Seconds after `from` until ‖η̃‖ stays under 0.1 (the report's settling rule), from `errors`.
fn settles_after(e: &[(f64, f64)], from: f64) -> f64 {
    e.iter().filter(|(t, e)| *t >= from && *e >= 0.1).map(|(t, _)| *t).fold(from, f64::max) - from
}

/// Every recording and CSV file of two run directories, compared byte for byte.
fn assert_same_files(a: &Path, b: &Path, ids: &[u32]) {
    let mut names: Vec<String> =
        ["states", "events"].iter().flat_map(|n| [format!("{n}.csv"), format!("{n}.bin")]).collect();
    names.extend(ids.iter().flat_map(|i| [format!("follower-{i}.csv"), format!("follower-{i}.bin")]));
    for name in names {
        let (x, y) = (std::fs::read(a.join(&name)).unwrap(), std::fs::read(b.join(&name)).unwrap());
        assert!(x == y, "{name} differs between {} and {}", a.display(), b.display());
    }
}

each_wakeup!(dubins_kill_follower_1_at_40s);
fn dubins_kill_follower_1_at_40s(wakeup: &str) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (faulty, clean, single) = (tmp.path().join("kill"), tmp.path().join("clean"), tmp.path().join("single"));
    let before = shm_files();
    let s = scenario("dubins");
    let out = muv_into(["run", s.to_str().unwrap(), "--kill", "1@40", "--wakeup", wakeup], &faulty);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    muv_into_ok(["sim", s.to_str().unwrap()], &clean);
    muv_into_ok(["sim", s.to_str().unwrap(), "--kill", "1@40"], &single);
    // The fault run of real processes is the one-process fault run, every file byte for byte.
    assert_same_files(&faulty, &single, &[1, 2, 3, 4]);
    let r = report(&faulty);
    let fault = &r["faults"][0];
    assert_eq!(fault["kind"], "kill");
    assert_eq!(fault["follower"], 1);
    assert_eq!(fault["at_s"], 40.0);
    let detection_ms = r["runtime"]["detection_ms"][0].as_f64().unwrap();
    assert!(detection_ms < 500.0, "detected after {detection_ms} ms");
    assert_eq!(r["runtime"]["sequence_gaps"], 0);
    let f1 = &r["followers"][0];
    assert_eq!(f1["alive_at_end"], false);
    assert_eq!(f1["died_at_s"], 40.0);
    // F3 reads only the leader: its rows are those of the fault-free run, byte for byte.
    assert!(
        std::fs::read(faulty.join("follower-3.csv")).unwrap() == std::fs::read(clean.join("follower-3.csv")).unwrap()
    );
    // F2 and F4 lose F1 and keep flying on F3 with a bounded error.
    for id in [2, 4] {
        let e = errors(&faulty, id);
        let worst = e.iter().filter(|(t, _)| *t >= 40.0).map(|(_, e)| *e).fold(0.0, f64::max);
        assert!(worst < 5.0, "follower {id}: formation error up to {worst} after the kill");
        assert!(e.last().unwrap().1 < 0.01, "follower {id}: final error {}", e.last().unwrap().1);
    }
    assert_eq!(leftovers(&before, &faulty), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

each_wakeup!(helix_kill_and_restart_follower_2);
fn helix_kill_and_restart_follower_2(wakeup: &str) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (dir, single) = (tmp.path().join("restart"), tmp.path().join("single"));
    let before = shm_files();
    let helix = scenario("helix");
    let flags = ["--kill", "2@30", "--restart", "2@60"];
    let out = muv_into([&["run", helix.to_str().unwrap(), "--wakeup", wakeup][..], &flags].concat(), &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = report(&dir);
    let f2 = &r["followers"][1];
    assert_eq!(f2["alive_at_end"], true);
    assert_eq!(f2["died_at_s"], 30.0);
    assert_eq!(f2["restarted_at_s"], 60.0);
    assert_eq!(r["runtime"]["sequence_gaps"], 0);
    // Lockstep waits for the new process: it is back at exactly its restart sample, and the
    // whole run is the one-process run with the same faults, byte for byte.
    assert_eq!(r["faults"][1]["detected_at_s"], 60.0);
    muv_into_ok([&["sim", helix.to_str().unwrap()][..], &flags].concat(), &single);
    assert_same_files(&dir, &single, &[1, 2, 3, 4]);
    let e = errors(&dir, 2);
    // The log has the gap of the dead time and goes on from the restart.
    assert!(!e.iter().any(|(t, _)| *t > 29.995 && *t < 59.995), "samples while dead");
    assert!(e.iter().any(|(t, _)| (*t - 60.0).abs() < 1e-9), "no sample at the restart");
    let after = settles_after(&e, 60.0);
    // Dead for 30 s, F2 comes back ≈ 10 m off its slot; with the paper's velocity gains it
    // settles in ≈ 36.5 s, not within 30 s (tests/commands/fault_plan.rs says why, and
    // shows that K12 = K22 = 15 gets under 30 s); the next test runs that as processes.
    assert!((33.0..40.0).contains(&after), "settled {after} s after the restart");
    assert!(e.last().unwrap().1 < 0.01);
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn a_restarted_process_with_stiffer_velocity_gains_settles_within_30s() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("stiff");
    let before = shm_files();
    let helix = scenario("helix");
    let args = ["run", helix.to_str().unwrap(), "--kill", "2@30", "--restart", "2@60"];
    let gains = ["--set", "controller.k12=15", "--set", "controller.k22=15"];
    let out = muv_into([&args[..], &gains].concat(), &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let e = errors(&dir, 2);
    let after = settles_after(&e, 60.0);
    assert!(after < 30.0, "settled {after} s after the restart");
    assert_eq!(report(&dir)["runtime"]["sequence_gaps"], 0);
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

each_wakeup!(follower_killed_from_outside_and_physics_killed);
fn follower_killed_from_outside_and_physics_killed(wakeup: &str) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let before = shm_files();
    let s = scenario("helix");
    // A user's `kill -9` on follower 2 in the middle of a real-time run.
    let dir = tmp.path().join("outside");
    let mut child = Command::new(MUV)
        .arg("run")
        .arg(&s)
        .args(["--realtime", "4", "--set", "scenario.duration=8", "--wakeup", wakeup, "--quiet", "--no-plot", "--out"])
        .arg(&dir)
        .spawn()
        .unwrap();
    let p = processes(&dir);
    wait_for_samples(&dir, 50);
    unsafe { libc::kill(p["followers"]["2"].as_i64().unwrap() as i32, libc::SIGKILL) };
    assert!(child.wait().unwrap().success());
    let r = report(&dir);
    assert_eq!(fault(&r, "death")["follower"], 2);
    assert_eq!(r["followers"][1]["alive_at_end"], false);
    for pid in pids(&p) {
        assert!(!alive(pid), "pid {pid} outlived the run");
    }
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");

    // The physics killed: everyone notices, `muv run` fails naming it, nothing is left.
    let dir = tmp.path().join("physics");
    let child = Command::new(MUV)
        .arg("run")
        .arg(&s)
        .args(["--realtime", "2", "--wakeup", wakeup, "--quiet", "--no-plot", "--out"])
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let p = processes(&dir);
    wait_for_samples(&dir, 60);
    unsafe { libc::kill(p["physics"].as_i64().unwrap() as i32, libc::SIGKILL) };
    let killed = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("physics"), "{err}");
    assert!(killed.elapsed() < Duration::from_secs(4), "took {:?}", killed.elapsed());
    for pid in pids(&p) {
        assert!(!alive(pid), "pid {pid} outlived the physics");
    }
    // What was recorded is kept: every sample the physics published until it died.
    let rows = std::fs::read_to_string(dir.join("states.csv")).unwrap().lines().count() - 1;
    assert!(rows >= 5 * 50, "only {rows} state rows kept");
    assert_eq!(rows % 5, 0, "a sample's states are kept whole");
    // A dead physics is in the report: it counts those samples and lists the physics' death.
    let r = report(&dir);
    assert_eq!(r["steps"].as_u64().unwrap() as usize, rows / 5);
    let death = fault(&r, "physics-death");
    assert_eq!(death["at_s"].as_f64().unwrap(), (rows / 5) as f64 * 0.01);
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn soak_ten_random_kills() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let before = shm_files();
    let s = scenario("helix");
    // A fixed linear congruential sequence: random enough, and the same on every machine.
    let mut x: u64 = 12345;
    let mut next = |m: u64| {
        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (x >> 33) % m
    };
    for run in 0..10 {
        let id = 1 + next(4);
        let at = 0.5 + next(40) as f64 / 10.0;
        let kill = format!("{id}@{at}");
        let mut args = vec!["run".to_string(), s.display().to_string(), "--set".into(), "scenario.duration=5".into()];
        args.extend(["--kill".into(), kill.clone()]);
        if run % 3 == 0 {
            args.extend(["--restart".into(), format!("{id}@{}", at + 0.3)]);
        }
        let dir = tmp.path().join(format!("soak-{run}"));
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let started = Instant::now();
        let out = muv_into(&argv, &dir);
        assert!(out.status.success(), "run {run} ({kill}): {}", String::from_utf8_lossy(&out.stderr));
        assert!(started.elapsed() < Duration::from_secs(30), "run {run} hung");
        let r = report(&dir);
        assert_eq!(r["steps"], 500, "run {run}");
        assert_eq!(r["runtime"]["sequence_gaps"], 0, "run {run}");
        assert!(r["faults"][0]["detected_at_s"].is_number(), "run {run}: kill {kill} not detected");
        assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "run {run} left files");
        // Nothing lost, whatever the moment of the kill: every file is the one-process run's.
        args[0] = "sim".into();
        let single = tmp.path().join(format!("soak-{run}-sim"));
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        assert!(muv_into(&argv, &single).status.success(), "run {run}: muv sim");
        assert_same_files(&dir, &single, &[1, 2, 3, 4]);
    }
}

#[test]
fn followers_left_alone_hold_their_position_and_a_dead_monitor_does_not_stop_the_run() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let before = shm_files();
    // Dubins: F2 and F4 read only F1 and F3. Killing both leaves them with no live neighbour.
    let dir = tmp.path().join("alone");
    let s = scenario("dubins");
    let out = muv_into(
        ["run", s.to_str().unwrap(), "--set", "scenario.duration=40", "--kill", "1@20", "--kill", "3@20"],
        &dir,
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let states = std::fs::read_to_string(dir.join("states.csv")).unwrap();
    for id in ["2", "4"] {
        let pos = |t: f64| -> [f64; 3] {
            let line = states
                .lines()
                .skip(1)
                .find(|l| {
                    let mut c = l.split(',');
                    (c.next().unwrap().parse::<f64>().unwrap() - t).abs() < 1e-6 && c.next() == Some(id)
                })
                .unwrap();
            let v: Vec<f64> = line.split(',').skip(3).take(3).map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        };
        // The leader moves 0.6 m/s; a holding follower stays within a metre of where it was.
        let (a, b) = (pos(21.0), pos(39.99));
        let moved = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
        assert!(moved < 1.0, "follower {id} moved {moved} m while holding");
    }
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");

    // The monitor killed in the middle: the simulation goes on; the report says its counts end.
    let dir = tmp.path().join("monitor");
    let child = Command::new(MUV)
        .arg("run")
        .arg(scenario("helix"))
        .args(["--realtime", "4", "--set", "scenario.duration=6", "--quiet", "--no-plot", "--out"])
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let p = processes(&dir);
    wait_for_samples(&dir, 40);
    unsafe { libc::kill(p["monitor"].as_i64().unwrap() as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // A dead monitor is not silent: a warning, a fault, and the counts of the followers' logs.
    assert!(err.contains("warning: the monitor process died"), "{err}");
    let r = report(&dir);
    assert_eq!(r["steps"], 600, "the run went on to its end");
    assert_eq!(r["runtime"]["monitor_incomplete"], true);
    let death = fault(&r, "monitor-death");
    assert!((0.0..6.0).contains(&death["at_s"].as_f64().unwrap()), "{death}");
    let events = std::fs::read_to_string(dir.join("events.csv")).unwrap();
    for f in r["followers"].as_array().unwrap() {
        let id = f["id"].to_string();
        let in_csv = events.lines().skip(1).filter(|l| l.split(',').nth(1) == Some(id.as_str())).count() as u64;
        assert!(in_csv > 0, "follower {id}: no events");
        assert_eq!(f["messages_sent"].as_u64().unwrap(), f["events"].as_u64().unwrap(), "follower {id}");
        assert_eq!(f["messages_sent"].as_u64().unwrap(), in_csv, "follower {id}");
        assert!(f["savings_pct"].as_f64().unwrap() < 100.0);
    }
    let table = muv([OsStr::new("report"), dir.as_os_str()]);
    let table = String::from_utf8_lossy(&table.stdout);
    assert!(table.contains("| helix | afxdo-et | realtime* | F1 |"), "{table}");
    assert!(table.contains("the monitor process died"), "{table}");
    for pid in pids(&p) {
        assert!(!alive(pid));
    }
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn a_restart_in_real_time_joins_when_its_process_is_up() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("realtime-restart");
    let before = shm_files();
    let helix = scenario("helix");
    let args = ["run", helix.to_str().unwrap(), "--realtime", "4", "--set", "scenario.duration=6"];
    let out = muv_into([&args[..], &["--kill", "2@1", "--restart", "2@3"]].concat(), &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = report(&dir);
    // Real time cannot wait for a process to start: it is back a few samples after 3 s.
    let back = fault(&r, "restart")["detected_at_s"].as_f64().unwrap();
    assert!((3.0..5.0).contains(&back), "taken back at {back} s");
    assert_eq!(r["followers"][1]["alive_at_end"], true);
    assert_eq!(r["runtime"]["sequence_gaps"], 0);
    let e = errors(&dir, 2);
    assert!(e.iter().all(|(t, _)| *t < 1.0 || *t >= 3.0), "samples while dead");
    assert!(e.iter().any(|(t, _)| *t >= back), "no samples after the restart");
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn on_death_hold_keeps_the_last_command_as_in_muv_sim() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (dir, single, zero) = (tmp.path().join("hold"), tmp.path().join("single"), tmp.path().join("zero"));
    let before = shm_files();
    let helix = scenario("helix");
    let flags = ["--set", "scenario.duration=40", "--kill", "2@20.37"];
    let out = muv_into([&["run", helix.to_str().unwrap(), "--on-death", "hold"][..], &flags].concat(), &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(report(&dir)["faults"][0]["policy"], "hold");
    let sim = |policy: &str, out: &Path| {
        muv_into_ok([&["sim", helix.to_str().unwrap(), "--on-death", policy][..], &flags].concat(), out);
    };
    sim("hold", &single);
    sim("zero", &zero);
    assert_same_files(&dir, &single, &[1, 2, 3, 4]);
    // The policy reached the physics: the dead vehicle drifts differently with its thrusters off.
    let states = |d: &Path| std::fs::read(d.join("states.bin")).unwrap();
    assert_ne!(states(&dir), states(&zero));
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

#[test]
fn the_liveness_deadline_applies_in_real_time_too() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("slow-check");
    let before = shm_files();
    let helix = scenario("helix");
    // At factor 1 and a 1 s deadline the death cannot be confirmed before the follower has been
    // silent for 1 s (since its last step-done, a sample before the kill).
    let args = ["run", helix.to_str().unwrap(), "--realtime", "1", "--set", "scenario.duration=3"];
    let out = muv_into([&args[..], &["--kill", "2@0.5", "--deadline-ms", "1000"]].concat(), &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = report(&dir);
    let fault = fault(&r, "kill");
    let waited = fault["detected_at_s"].as_f64().unwrap() - fault["at_s"].as_f64().unwrap();
    assert!(waited >= 0.95, "confirmed after {waited} s");
    assert!(r["runtime"]["detection_ms"][0].as_f64().unwrap() >= 950.0);
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

/// Waits (up to 20 s, for a loaded machine) until none of `pids` runs; true if they all ended.
fn all_gone(pids: &[u32]) -> bool {
    let until = Instant::now() + Duration::from_secs(20);
    while pids.iter().any(|p| alive(*p)) {
        if Instant::now() > until {
            return false;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    true
}

/// The files of run `prefix` in /dev/shm and /tmp/iceoryx2.
fn files_of(prefix: &str) -> Vec<String> {
    shm_files().into_iter().filter(|f| f.starts_with(prefix)).collect()
}

fn prefix_of(p: &serde_json::Value) -> String {
    p["prefix"].as_str().unwrap().to_string()
}

/// A real-time helix run in the background (150 s unless `extra` says otherwise).
fn background_run(dir: &Path, extra: &[&str]) -> std::process::Child {
    Command::new(MUV)
        .arg("run")
        .arg(scenario("helix"))
        .args(["--realtime", "1", "--quiet", "--no-plot"])
        .args(extra)
        .arg("--out")
        .arg(dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// SIGTERM (what `kill`, `timeout` and supervisors send) and SIGHUP to the
/// launcher are Ctrl-C: a clean stop, the report written (`interrupted: true`), exit 130, no
/// process and no file of the run left.
#[test]
fn sigterm_and_sighup_to_the_launcher_stop_the_run_cleanly() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let before = shm_files();
    for (name, signal) in [("term", libc::SIGTERM), ("hup", libc::SIGHUP)] {
        let dir = tmp.path().join(name);
        let child = background_run(&dir, &[]);
        let p = processes(&dir);
        wait_for_samples(&dir, 30);
        unsafe { libc::kill(child.id() as i32, signal) };
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(130), "SIG{name}: {err}");
        assert!(err.contains("interrupted"), "SIG{name}: {err}");
        let r = report(&dir);
        assert_eq!(r["interrupted"], true, "SIG{name}");
        assert!(r["steps"].as_u64().unwrap() > 0 && r["steps"].as_u64().unwrap() < 15_000, "SIG{name}");
        assert!(all_gone(&pids(&p)), "SIG{name}: a process of the run outlived it");
        assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "SIG{name}: the run left files");
    }
}

/// SIGINT to `muv run` during its start-up, while the physics waits for a follower program that
/// never joins (before states.bin exists): an interrupted run like any other — exit 130, saying
/// it was interrupted during start-up, its report (`interrupted`, 0 samples, no fault: the
/// monitor the launcher ended had nothing to count), no process and no file of the run left.
#[test]
fn muv_run_interrupted_during_start_up_ends_as_an_interrupted_run() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("starting");
    let before = shm_files();
    let child = Command::new(MUV)
        .arg("run")
        .arg(scenario("helix"))
        .args(["--follower-cmd", "2=sleep 60", "--quiet", "--no-plot", "--out"])
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let p = processes(&dir);
    // Every process is up and the physics waits for follower 2's hello (10 s by default).
    std::thread::sleep(Duration::from_millis(800));
    assert!(!dir.join("states.bin").exists(), "the run started: nothing of its start-up is tested");
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("interrupted during start-up") && !err.contains("No such file"), "{err}");
    let r = report(&dir);
    assert_eq!(r["interrupted"], true);
    assert_eq!(r["steps"], 0);
    assert_eq!(r["faults"], serde_json::json!([]), "{}", r["faults"]);
    assert!(all_gone(&pids(&p)), "a process of the run outlived it");
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

/// `kill -9` of the launcher. Its fleet stops (the physics sees its parent
/// go, and every child gets SIGTERM), each process finishing its recording; `muv report DIR`
/// rebuilds the report from them; `muv clean` and the next `muv run` remove what the run left
/// in /dev/shm and /tmp/iceoryx2 — and nothing of a live run beside it.
#[test]
fn a_launcher_killed_outright_orphans_nothing_and_its_run_is_rebuilt_and_cleaned() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let before = shm_files();
    // A live run beside, for the whole test.
    let live_dir = tmp.path().join("live");
    let live = background_run(&live_dir, &[]);
    let live_p = processes(&live_dir);
    let live_prefix = prefix_of(&live_p);

    let kill_launcher = |name: &str| {
        let dir = tmp.path().join(name);
        let mut child = background_run(&dir, &[]);
        let p = processes(&dir);
        wait_for_samples(&dir, 30);
        unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
        child.wait().unwrap();
        assert!(all_gone(&pids(&p)), "{name}: the fleet outlived its launcher");
        let prefix = prefix_of(&p);
        assert!(
            !files_of(&prefix).is_empty(),
            "{name}: a killed launcher leaves its run's files (else clean proves nothing)"
        );
        (dir, prefix)
    };

    let (dir, prefix) = kill_launcher("killed");
    assert!(!dir.join("report.json").exists());
    let out = muv([OsStr::new("report"), dir.as_os_str()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("rebuilt"), "{err}");
    let r = report(&dir);
    assert_eq!(r["interrupted"], true);
    assert_eq!(r["mode"], "realtime");
    let steps = r["steps"].as_u64().unwrap();
    assert!(steps > 10, "{steps} samples");
    assert!(r["faults"].as_array().unwrap().iter().any(|f| f["kind"] == "launcher-death"), "{}", r["faults"]);
    let rows = std::fs::read_to_string(dir.join("states.csv")).unwrap().lines().count() as u64 - 1;
    assert_eq!(rows, steps * 5);
    assert!(String::from_utf8_lossy(&out.stdout).contains("| helix | afxdo-et | realtime | F2 |"));

    // `muv clean`: the dead run's files go, the live run's stay.
    let out = muv(["clean"]);
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(said.contains(&format!("removed {prefix}")), "{said}");
    assert!(said.contains(&format!("kept {live_prefix}")), "{said}");
    assert_eq!(files_of(&prefix), Vec::<String>::new(), "muv clean left the dead run's files");
    assert!(!files_of(&live_prefix).is_empty(), "muv clean removed a live run's files");

    // The next `muv run` does the same before it starts.
    let (_, prefix) = kill_launcher("killed-again");
    let out = muv_into(
        ["run", scenario("helix").to_str().unwrap(), "--set", "scenario.duration=1"],
        &tmp.path().join("next"),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(files_of(&prefix), Vec::<String>::new(), "the next muv run left the dead run's files");
    assert!(!files_of(&live_prefix).is_empty(), "the next muv run removed a live run's files");

    // The live run was never disturbed: it stops cleanly and leaves nothing.
    unsafe { libc::kill(live.id() as i32, libc::SIGINT) };
    let out = live.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(130), "{}", String::from_utf8_lossy(&out.stderr));
    let r = report(&live_dir);
    assert_eq!(r["interrupted"], true);
    assert!(all_gone(&pids(&live_p)));
    assert_eq!(leftovers(&before, &live_dir), Vec::<String>::new(), "the live run left files");
}

each_wakeup!(a_follower_stopped_for_2s_in_real_time_resumes_and_the_stall_is_reported);
/// A follower SIGSTOPped for 2 s in a real-time run. It knows from the step
/// numbers that it missed samples and resumes from the current state: no windup of γ̂, and its
/// savings stay within 10 points of the fault-free run (before: 96 % → 16 % over 150 s). The
/// report lists the stall with its duration.
fn a_follower_stopped_for_2s_in_real_time_resumes_and_the_stall_is_reported(wakeup: &str) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (dir, clean) = (tmp.path().join("stall"), tmp.path().join("clean"));
    let before = shm_files();
    let duration = ["--set", "scenario.duration=12"];
    let child = background_run(&dir, &[&duration[..], &["--wakeup", wakeup]].concat());
    let p = processes(&dir);
    let f2 = p["followers"]["2"].as_i64().unwrap() as i32;
    wait_for_samples(&dir, 100);
    std::thread::sleep(Duration::from_millis(1000));
    unsafe { libc::kill(f2, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(2000));
    unsafe { libc::kill(f2, libc::SIGCONT) };
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("follower 2 stalled"), "{err}");
    let r = report(&dir);
    let stalls: Vec<&serde_json::Value> =
        r["faults"].as_array().unwrap().iter().filter(|f| f["kind"] == "stall" && f["follower"] == 2).collect();
    assert_eq!(stalls.len(), 1, "{}", r["faults"]);
    let d = stalls[0]["duration_s"].as_f64().unwrap();
    assert!((1.5..4.0).contains(&d), "a 2 s stall reported as {d} s");
    let (at, back) = (stalls[0]["at_s"].as_f64().unwrap(), stalls[0]["detected_at_s"].as_f64().unwrap());
    assert!((back - at - d).abs() < 1e-6);
    assert_eq!(r["followers"][1]["alive_at_end"], true, "a stall is not a death");
    muv_into_ok(["sim", scenario("helix").to_str().unwrap(), duration[0], duration[1]], &clean);
    let savings = |d: &Path| report(d)["followers"][1]["savings_pct"].as_f64().unwrap();
    let (stalled, fault_free) = (savings(&dir), savings(&clean));
    eprintln!("F2 savings: {stalled:.1} % with a {d:.2} s stall, {fault_free:.1} % without");
    assert!((fault_free - stalled).abs() < 10.0, "savings {stalled} % after the stall, {fault_free} % without");
    // No windup: γ̂ after the stall stays at the level it had before it.
    let gamma: Vec<(f64, f64)> = std::fs::read_to_string(dir.join("follower-2.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[0].parse().unwrap(), v[19].parse().unwrap())
        })
        .collect();
    let max =
        |from: f64, to: f64| gamma.iter().filter(|(t, _)| (from..to).contains(t)).map(|x| x.1).fold(0.0, f64::max);
    let (g_before, g_after) = (max(0.0, at), max(back, f64::INFINITY));
    assert!(g_after < 1.5 * g_before, "γ̂ up to {g_after} after the stall, {g_before} before");
    assert!(all_gone(&pids(&p)));
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

each_wakeup!(a_follower_stopped_in_lockstep_ends_the_run_with_an_error_not_a_hang);
/// A follower SIGSTOPped in lockstep, with either wake-up mechanism. Its process stays
/// alive, so liveness never drops it; the physics waits for it past deadline after deadline and
/// ends the run with `Error::Hung` at the hang limit (1.5 s here instead of 30 s), naming the
/// follower: a clear error, never a hang, and nothing of the run left behind.
fn a_follower_stopped_in_lockstep_ends_the_run_with_an_error_not_a_hang(wakeup: &str) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("hung");
    let before = shm_files();
    // 600 s of samples, so that the run is still going when the follower is stopped.
    let child = Command::new(MUV)
        .arg("run")
        .arg(scenario("helix"))
        .args(["--set", "scenario.duration=600", "--hang-limit-ms", "1500", "--wakeup", wakeup])
        .args(["--quiet", "--no-plot", "--out"])
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let p = processes(&dir);
    wait_for_samples(&dir, 100);
    let f2 = p["followers"]["2"].as_i64().unwrap() as i32;
    unsafe { libc::kill(f2, libc::SIGSTOP) };
    let stopped = Instant::now();
    let out = child.wait_with_output().unwrap();
    let waited = stopped.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("followers [2] are alive but sent no step-done"), "{err}");
    assert!(waited >= Duration::from_millis(1500), "ended after {waited:?}, before the hang limit");
    assert!(waited < Duration::from_secs(10), "ended only after {waited:?}");
    // How it ended is in its report: a fault of the hung follower at the sample it did not
    // answer, the physics' error in words, and not an interruption.
    let r = report(&dir);
    let steps = r["steps"].as_u64().unwrap();
    let hangs: Vec<&serde_json::Value> =
        r["faults"].as_array().unwrap().iter().filter(|f| f["kind"] == "hang").collect();
    assert_eq!(hangs.len(), 1, "{}", r["faults"]);
    assert_eq!(hangs[0]["follower"], 2);
    let at = hangs[0]["at_s"].as_f64().unwrap();
    assert!((at - steps as f64 * r["dt"].as_f64().unwrap()).abs() < 1e-9, "hang at {at} s, {steps} samples run");
    assert!(
        r["stopped"].as_str().unwrap().contains("followers [2] are alive but sent no step-done"),
        "{}",
        r["stopped"]
    );
    assert_eq!(r["interrupted"], false);
    assert_eq!(r["followers"][1]["alive_at_end"], true, "a hung follower is not a dead one");
    // The stopped process is killed by the launcher's reaping (SIGKILL ends a stopped process).
    assert!(all_gone(&pids(&p)));
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

/// Pacing at its extremes: a run at `--realtime 1e-6` (10⁴ s of wall time a sample) stops on
/// SIGINT and on SIGTERM with exit 130 and a report, and its whole fleet ends after a `kill -9`
/// of its launcher (before, each ignored the stop until its sample was due: hours); a factor
/// whose run no wait can hold (`1e-22`: 10²⁰ s a sample, past what a Duration holds), and
/// waits and spins past their bounds, are exit 2 before anything starts, never a panic.
#[test]
fn a_run_paced_at_hours_a_sample_stops_at_once_and_unrepresentable_pacing_is_refused() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let helix = scenario("helix");
    let bad: [(&str, &str); 7] = [
        ("--realtime", "1e-22"),
        ("--realtime", "1e-300"),
        ("--realtime", "inf"),
        ("--deadline-ms", "0"),
        ("--deadline-ms", "18446744073709551615"),
        ("--hang-limit-ms", "100000000000"),
        ("--spin-us", "18446744073709551615"),
    ];
    for (flag, value) in bad {
        let dir = tmp.path().join("bad");
        let out = muv_into(["run", helix.to_str().unwrap(), flag, value], &dir);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flag} {value}: {stderr}");
        assert!(stderr.contains(flag) && !stderr.contains("panicked"), "{flag} {value}: {stderr}");
        assert!(!dir.exists(), "{flag} {value} left a run directory");
    }
    let slow = |dir: &Path| {
        let child = Command::new(MUV)
            .arg("run")
            .arg(&helix)
            .args(["--realtime", "1e-6", "--set", "scenario.duration=2", "--quiet", "--no-plot", "--out"])
            .arg(dir)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let pids = pids(&processes(dir));
        // Sample 0 is due at once, sample 1 in 10⁴ s: the run is in its wait once sample 0 is
        // recorded (states.bin's header counts the bytes recorded).
        let until = Instant::now() + Duration::from_secs(30);
        let recorded = || {
            std::fs::read(dir.join("states.bin"))
                .map_or(0, |b| b.get(8..16).map_or(0, |h| u64::from_le_bytes(h.try_into().unwrap())))
        };
        while recorded() == 0 && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(10));
        }
        std::thread::sleep(Duration::from_millis(300));
        Fleet { launcher: child, pids }
    };
    let before = shm_files();
    for (name, signal) in [("int", libc::SIGINT), ("term", libc::SIGTERM)] {
        let dir = tmp.path().join(name);
        let mut run = slow(&dir);
        unsafe { libc::kill(run.launcher.id() as i32, signal) };
        // Bounded generously for a loaded machine; before, it took 10⁴ s.
        let until = Instant::now() + Duration::from_secs(20);
        let status = loop {
            if let Some(s) = run.launcher.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < until, "{name}: muv run did not stop within 20 s");
            std::thread::sleep(Duration::from_millis(10));
        };
        assert_eq!(status.code(), Some(130), "{name}");
        assert!(all_gone(&run.pids), "{name}: processes outlived the run");
        assert_eq!(report(&dir)["interrupted"], true, "{name}");
        assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "{name}: files left in shared memory");
    }
    let dir = tmp.path().join("killed");
    let mut run = slow(&dir);
    let p = processes(&dir);
    unsafe { libc::kill(run.launcher.id() as i32, libc::SIGKILL) };
    run.launcher.wait().unwrap();
    assert!(all_gone(&run.pids), "the fleet outlived its launcher");
    // Its files are a dead run's: `muv clean` removes them.
    let out = muv(["clean"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(files_of(&prefix_of(&p)), Vec::<String>::new(), "muv clean left the dead run's files");
}

/// A run's launcher and processes, killed when dropped unless they ended: a failed test leaves
/// no fleet behind.
struct Fleet {
    launcher: std::process::Child,
    pids: Vec<u32>,
}

impl Drop for Fleet {
    fn drop(&mut self) {
        if matches!(self.launcher.try_wait(), Ok(None)) {
            let _ = self.launcher.kill();
            let _ = self.launcher.wait();
        }
        for pid in self.pids.iter().filter(|p| alive(**p)) {
            // SAFETY: kill(2) on a pid of this test's run; no memory is touched.
            unsafe { libc::kill(*pid as i32, libc::SIGKILL) };
        }
    }
}
