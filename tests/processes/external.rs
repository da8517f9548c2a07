//! Follower programs of the user's (`--follower-cmd`, `command` in the scenario): a Python
//! follower on iceoryx2's wheel (python/muv_follower) and a Rust one on the library
//! (examples/pd_follower.rs) join a run as that follower's process, with the same lockstep,
//! faults and message counts as muv's own; a misbehaving one is a result, never a hang.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{
    MUV, alive, deaths, leftovers, muv, muv_into, muv_into_ok, processes, python, report, scenario, serial, shm_files,
    source,
};

const VIEWS: [&str; 6] =
    ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"];

/// `--follower-cmd 2=…` running the Python script `script` (a path of the source tree or a file).
fn py(id: u32, script: &Path) -> String {
    format!("{id}={} {}", python().display(), script.display())
}

/// A Python follower of a few lines, written into `dir`.
fn script(dir: &Path, name: &str, body: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, format!("import math, sys, time\nimport muv_follower\n{body}\n")).unwrap();
    path
}

fn same_views(a: &Path, b: &Path, what: &str) {
    for f in VIEWS {
        assert!(std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(), "{what}: {f} differs");
    }
}

fn no_process_left(dir: &Path) {
    // Every pid of the run is gone (the launcher reaped them; a restarted one too).
    let p = processes(dir);
    for pid in p["followers"].as_object().unwrap().values() {
        let pid = pid.as_u64().unwrap() as u32;
        assert!(!alive(pid), "follower process {pid} outlived its run");
    }
}

#[test]
fn the_paper_follower_in_python_gives_the_all_rust_bytes() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    let h = h.to_str().unwrap();
    let before = shm_files();
    let rust = tmp.path().join("rust");
    muv_into_ok(["sim", h], &rust);
    let run = tmp.path().join("python");
    let cmd = py(2, &source("examples/python/afxdo_et.py"));
    let out = muv_into(["run", h, "--follower-cmd", &cmd], &run);
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stderr), log(&run, 2));
    same_views(&run, &rust, "follower 2 in Python");
    // The same report but for the program it names.
    let mut followers = report(&run)["followers"].clone();
    let program = followers[1].as_object_mut().unwrap().remove("program").unwrap();
    assert!(program.as_str().unwrap().ends_with("examples/python/afxdo_et.py"), "{program}");
    assert_eq!(followers, report(&rust)["followers"]);
    let table = muv([OsStr::new("report"), "--markdown".as_ref(), run.as_os_str()]);
    let table = String::from_utf8_lossy(&table.stdout);
    assert!(table.lines().any(|l| l.contains("afxdo_et.py`") && l.contains("| F2 |")), "{table}");
    // The monitor counted the Python process's messages, as it counts muv's own.
    let events = report(&run)["followers"][1]["events"].as_u64().unwrap();
    assert_eq!(report(&run)["followers"][1]["messages_sent"].as_u64(), Some(events));
    assert!(events > 100, "follower 2 sent {events} commands");
    let p = processes(&run);
    assert!(p["commands"]["2"].is_array(), "processes.json names the command: {p}");
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "files left in shared memory");
    no_process_left(&run);
}

#[test]
fn a_python_follower_killed_and_restarted_equals_muv_sim() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    let h = h.to_str().unwrap();
    let faults = ["--set", "scenario.duration=8", "--kill", "2@3", "--restart", "2@5"];
    let sim = tmp.path().join("sim");
    muv_into_ok([&["sim", h][..], &faults].concat(), &sim);
    let before = shm_files();
    let run = tmp.path().join("run");
    let cmd = py(2, &source("examples/python/afxdo_et.py"));
    let out = muv_into([&["run", h, "--follower-cmd", &cmd][..], &faults].concat(), &run);
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stderr), log(&run, 2));
    same_views(&run, &sim, "a Python follower killed at 3 s, restarted at 5 s");
    let kinds: Vec<String> =
        report(&run)["faults"].as_array().unwrap().iter().map(|f| f["kind"].as_str().unwrap().to_string()).collect();
    assert_eq!(kinds, ["kill", "restart"], "{}", report(&run)["faults"]);
    assert_eq!(leftovers(&before, &run), Vec::<String>::new());
    no_process_left(&run);

    // Real time: the kill is seen, the restarted program joins and runs to the end.
    let rt = tmp.path().join("realtime");
    let out = muv_into([&["run", h, "--realtime", "4", "--follower-cmd", &cmd][..], &faults].concat(), &rt);
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stderr), log(&rt, 2));
    let r = report(&rt);
    let f2 = &r["followers"][1];
    assert_eq!(f2["alive_at_end"], true, "{f2}\n{}\n{}", r["faults"], log(&rt, 2));
    assert_eq!(f2["restarted_at_s"].as_f64(), Some(5.0), "{f2}");
    assert_eq!(leftovers(&before, &rt), Vec::<String>::new());
}

fn log(dir: &Path, id: u32) -> String {
    std::fs::read_to_string(dir.join(format!("follower-{id}.log"))).unwrap_or_default()
}

#[test]
fn a_consensus_pd_in_python_and_one_in_rust_fly_in_the_fleet() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    let h = h.to_str().unwrap();
    let before = shm_files();
    let rust_example = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/debug/examples/pd_follower");
    let py_cmd = py(2, &source("examples/python/pd_consensus.py"));
    let rs_cmd = format!("3={}", rust_example.display());
    // Follower 2 in Python, 3 in Rust on the library, 1 and 4 muv's own packed in one process.
    let run = tmp.path().join("mixed");
    let args = ["run", h, "--set", "scenario.duration=30", "--follower-cmd", &py_cmd, "--pack", "2"];
    let out = muv_into([&args[..], &["--follower-cmd", &rs_cmd]].concat(), &run);
    assert!(out.status.success(), "{}\n{}\n{}", String::from_utf8_lossy(&out.stderr), log(&run, 2), log(&run, 3));
    let r = report(&run);
    for i in [1, 2] {
        let f = &r["followers"][i];
        let events = f["events"].as_u64().unwrap();
        assert!(events > 10 && events < 3000, "follower {}: {events} events (its own trigger): {f}", i + 1);
        assert_eq!(f["messages_sent"].as_u64(), Some(events), "the monitor counts what it sent");
        assert!(f["final_formation_error"].as_f64().unwrap() < 0.5, "follower {} holds the formation: {f}", i + 1);
    }
    let p = processes(&run);
    assert_eq!(p["followers"]["1"], p["followers"]["4"], "1 and 4 share a process: {p}");
    assert_ne!(p["followers"]["2"], p["followers"]["3"]);
    assert_eq!(leftovers(&before, &run), Vec::<String>::new());
    no_process_left(&run);
}

#[test]
fn a_misbehaving_python_follower_is_a_result_never_a_hang() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    let h = h.to_str().unwrap();
    let before = shm_files();
    let short = ["--set", "scenario.duration=3"];
    let base = "class C:\n    def step(self, t, own, neighbours, leader):\n";

    // A NaN thrust: the run diverges there (exit 3), naming the follower.
    let nan = script(
        tmp.path(),
        "nan.py",
        &format!("{base}        return [math.nan] * 8 if t > 1 else None\nmuv_follower.run(C())"),
    );
    let dir = tmp.path().join("nan");
    let out = muv_into([&["run", h, "--follower-cmd", &py(2, &nan)][..], &short].concat(), &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}\n{}", log(&dir, 2));
    assert!(err.contains("follower 2") && err.contains("nan.py") && err.contains("pid "), "{err}");
    assert!(report(&dir)["diverged"]["follower"] == 2, "{}", report(&dir)["diverged"]);

    // An exception at 1 s: the follower's death, the traceback in its log.
    let raise = script(
        tmp.path(),
        "raise.py",
        &format!("{base}        if t > 1: raise ValueError('my controller broke')\nmuv_follower.run(C())"),
    );
    let dir = tmp.path().join("raise");
    let out = muv_into([&["run", h, "--follower-cmd", &py(2, &raise)][..], &short].concat(), &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(deaths(&report(&dir)), vec![2], "{}", report(&dir)["faults"]);
    assert!(log(&dir, 2).contains("ValueError: my controller broke"), "{}", log(&dir, 2));

    // A payload of the wrong type: refused when it joins, naming what was expected and found.
    let wrong = script(
        tmp.path(),
        "wrong.py",
        &format!(
            "import ctypes\nclass T(ctypes.Structure):\n    _fields_ = [('step', ctypes.c_uint64)]\n    @staticmethod\n    def type_name(): return 'muv::Thrust/v0'\nmuv_follower.payload.ThrustMsg = T\n{base}        return None\nmuv_follower.run(C())"
        ),
    );
    let dir = tmp.path().join("wrong");
    let out = muv_into([&["run", h, "--follower-cmd", &py(2, &wrong)][..], &short].concat(), &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    for says in ["follower 2", "muv::Thrust/v1 of 144 bytes", "muv::Thrust/v0 of 8 bytes"] {
        assert!(err.contains(says), "says {says:?}: {err}");
    }

    // A program that never joins: refused after the join timeout, naming it; nothing left.
    let silent = script(tmp.path(), "silent.py", "time.sleep(60)");
    let dir = tmp.path().join("silent");
    let args = ["run", h, "--join-timeout-ms", "1500", "--follower-cmd"];
    let out = muv_into([&args[..], &[&py(2, &silent)], &short].concat(), &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("follower 2") && err.contains("silent.py") && err.contains("did not join"), "{err}");
    no_process_left(&dir);

    // A program that is not there: the same, at once, with what it said.
    let dir = tmp.path().join("missing");
    let out = muv_into([&["run", h, "--follower-cmd", "2=/nonexistent/ctrl"][..], &short].concat(), &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{err}");
    assert!(err.contains("follower 2") && err.contains("/nonexistent/ctrl"), "{err}");

    // Another protocol version: refused, naming both.
    let old = script(
        tmp.path(),
        "old.py",
        &format!("muv_follower.PROTOCOL_VERSION = 0\n{base}        return None\nmuv_follower.run(C())"),
    );
    let dir = tmp.path().join("old");
    let out = muv_into([&["run", h, "--follower-cmd", &py(2, &old)][..], &short].concat(), &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("protocol 2") && err.contains("speaks 0"), "{err}");

    // Hung in lockstep: the hang limit ends the run, naming it.
    let hung = script(tmp.path(), "hung.py", &format!("{base}        if t > 1: time.sleep(60)\nmuv_follower.run(C())"));
    let dir = tmp.path().join("hung");
    let args = ["run", h, "--hang-limit-ms", "1500", "--follower-cmd"];
    let out = muv_into([&args[..], &[&py(2, &hung)], &short].concat(), &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("[2]") && err.contains("hung"), "{err}");
    // How it ended is in its report too.
    let stopped = report(&dir)["stopped"].as_str().unwrap_or_default().to_string();
    assert!(stopped.contains("[2]") && stopped.contains("hung"), "report.json stopped: {stopped:?}");

    // Too slow for real time: deadline misses, as for any follower.
    let slow = script(
        tmp.path(),
        "slow.py",
        &format!("{base}        time.sleep(0.02)\n        return None\nmuv_follower.run(C())"),
    );
    let dir = tmp.path().join("slow");
    let out = muv_into([&["run", h, "--realtime", "1", "--follower-cmd", &py(2, &slow)][..], &short].concat(), &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(report(&dir)["deadline_misses"].as_u64().unwrap() > 10, "{}", report(&dir));

    let left: Vec<String> = shm_files().into_iter().filter(|f| !before.contains(f)).collect();
    assert_eq!(left, Vec::<String>::new(), "files left in shared memory");
}

#[test]
fn only_muv_run_executes_a_follower_command() {
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    let h = h.to_str().unwrap();
    let cmd = ["--set", "follower.2.command=[\"python3\", \"ctrl.py\"]"];
    for what in ["sim", "sweep"] {
        let dir = tmp.path().join(what);
        let out = match what {
            "sim" => muv_into([&[what, h][..], &cmd].concat(), &dir),
            _ => muv([&[what, h, "--grid", "controller.mu1=5", "--quiet", "--out", dir.to_str().unwrap()][..], &cmd]
                .concat()),
        };
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "muv {what}: {err}");
        assert!(err.contains("follower 2") && err.contains("python3 ctrl.py") && err.contains("muv run"), "{err}");
        assert!(!dir.exists(), "muv {what} left its directory");
    }
    // An empty command is refused with the file, the field and the reason.
    let dir = tmp.path().join("empty");
    let out = muv_into(["run", h, "--set", "follower.2.command=[]"], &dir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("follower[1].command"), "{err}");
}

#[test]
fn a_viewer_still_attached_at_the_end_leaves_nothing_behind() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let before = shm_files();
    let mut child = Command::new(MUV)
        .args(["run", scenario("helix").to_str().unwrap(), "--realtime", "2", "--set", "scenario.duration=3"])
        .args(["--quiet", "--no-plot", "--out"])
        .arg(&run)
        .spawn()
        .unwrap();
    let p = processes(&run);
    let prefix = p["prefix"].as_str().unwrap().to_string();
    // A program of another kind: its own node, subscribed to the fleet's states, that never leaves.
    let viewer = script(
        tmp.path(),
        "viewer.py",
        &format!(
            "import iceoryx2 as iox2\nprefix = {prefix:?}\ncfg = iox2.config.default()\n\
             cfg.global_cfg.prefix = iox2.FileName.new(prefix)\ncfg.global_cfg.root_path = iox2.Path.new('/tmp/iceoryx2/' + prefix + '/')\n\
             node = iox2.NodeBuilder.new().name(iox2.NodeName.new('viewer')).config(cfg).create(iox2.ServiceType.Ipc)\n\
             s = node.service_builder(iox2.ServiceName.new('muv/' + prefix.rstrip('_') + '/fleet/state')).publish_subscribe(iox2.Slice[muv_follower.payload.StateMsg]).open()\n\
             sub = s.subscriber_builder().create()\nprint('attached', flush=True)\ntime.sleep(60)"
        ),
    );
    let mut v = Command::new(python()).arg(&viewer).stdout(std::process::Stdio::piped()).spawn().unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(v.stdout.take().unwrap()), &mut line).unwrap();
    assert_eq!(line.trim(), "attached");
    assert!(child.wait().unwrap().success());
    let left = leftovers(&before, &run);
    let _ = v.kill();
    let _ = v.wait();
    assert_eq!(left, Vec::<String>::new(), "a viewer attached at the end kept the run's files");
}

#[test]
fn a_python_follower_on_socket_wakeups_gives_the_same_bytes() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    let h = h.to_str().unwrap();
    let short = ["--set", "scenario.duration=20"];
    let sim = tmp.path().join("sim");
    muv_into_ok([&["sim", h][..], &short].concat(), &sim);
    let before = shm_files();
    let run = tmp.path().join("sockets");
    let cmd = py(2, &source("examples/python/afxdo_et.py"));
    let out = muv_into([&["run", h, "--wakeup", "sockets", "--follower-cmd", &cmd][..], &short].concat(), &run);
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stderr), log(&run, 2));
    same_views(&run, &sim, "follower 2 in Python, socket wake-ups");
    assert_eq!(leftovers(&before, &run), Vec::<String>::new());
}

#[test]
fn the_python_port_checks_against_a_recorded_run_without_ipc() {
    // python/tests/offline_afxdo.py feeds afxdo_et.py the inputs follower 2 had in a muv sim run
    // and compares every field it logged, bit for bit (the same check as the live run, with no
    // process in between: where a difference would be the port's, not the protocol's).
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sim");
    let out =
        muv_into(["sim", scenario("dubins").to_str().unwrap(), "--set", "scenario.duration=10", "--csv", "all"], &dir);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let check = Command::new(python())
        .arg(source("python/tests/offline_afxdo.py"))
        .arg(&dir)
        .args(["--follower", "3"])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(check.status.success(), "{said}\n{}", String::from_utf8_lossy(&check.stderr));
    assert!(said.contains("identical: 1000 samples"), "{said}");
}

#[test]
fn a_python_follower_stopped_in_real_time_resumes_and_the_stall_is_reported() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("stall");
    let before = shm_files();
    let cmd = py(2, &source("examples/python/afxdo_et.py"));
    let mut child = Command::new(MUV)
        .args(["run", scenario("helix").to_str().unwrap(), "--realtime", "1", "--set", "scenario.duration=6"])
        .args(["--follower-cmd", &cmd, "--quiet", "--no-plot", "--out"])
        .arg(&run)
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(2));
    let p = processes(&run);
    let pid = p["followers"]["2"].as_i64().unwrap() as i32;
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    std::thread::sleep(std::time::Duration::from_millis(1500));
    unsafe { libc::kill(pid, libc::SIGCONT) };
    assert!(child.wait().unwrap().success(), "{}", log(&run, 2));
    let r = report(&run);
    let stalls: Vec<&serde_json::Value> =
        r["faults"].as_array().unwrap().iter().filter(|f| f["kind"] == "stall" && f["follower"] == 2).collect();
    assert_eq!(stalls.len(), 1, "{}", r["faults"]);
    assert_eq!(r["followers"][1]["alive_at_end"], true, "{}\n{}", r["followers"][1], log(&run, 2));
    assert!(r["followers"][1]["final_formation_error"].as_f64().unwrap().is_finite());
    assert_eq!(leftovers(&before, &run), Vec::<String>::new());
}
