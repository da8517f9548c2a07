//! `muv run --cpus LIST`: the run's processes on the CPUs asked for, the same bytes as
//! `muv sim`, and a CPU that cannot be had refused before anything starts.

use std::process::Command;

use crate::common::{MUV, leftovers, muv_into_ok, pids, processes, report, scenario, serial, shm_files};

/// The shared-memory files whose prefix a launcher of pid `pid` would have made (`muv`, its
/// pid in base 36, `_`): other runs on the machine do not count.
fn files_of_launcher(pid: u32) -> Vec<String> {
    let (mut v, mut digits) = (pid, Vec::new());
    loop {
        digits.push(b"0123456789abcdefghijklmnopqrstuvwxyz"[(v % 36) as usize]);
        v /= 36;
        if v == 0 {
            break;
        }
    }
    digits.reverse();
    let prefix = format!("muv{}_", String::from_utf8(digits).unwrap());
    shm_files().into_iter().filter(|f| f.starts_with(&prefix)).collect()
}

/// A CPU beyond any affinity mask, one that does not exist (or that this process may not use),
/// a list that is no list: exit 2, naming the flag and the CPU, no run directory, nothing in
/// shared memory.
#[test]
fn cpus_that_cannot_be_had_are_refused_before_anything_starts() {
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    for (cpus, says) in
        [("4000", "CPU 4000"), ("0,1000", "CPU 1000 is not one"), ("1-0", "--cpus 1-0"), ("x", "--cpus x")]
    {
        let dir = tmp.path().join("refused");
        let child = Command::new(MUV)
            .args(["run", h.to_str().unwrap(), "--quiet", "--cpus", cpus, "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&child.stderr);
        assert_eq!(child.status.code(), Some(2), "--cpus {cpus}: {err}");
        assert!(err.contains("--cpus") && err.contains(says), "--cpus {cpus}: {err}");
        assert!(!dir.exists(), "--cpus {cpus}: a refused run left its directory");
    }
    // The launcher's own pid names its run's files: started by hand to know it (1000: the
    // check at the start of the run, past the flag's parsing).
    let dir = tmp.path().join("refused");
    let mut child = Command::new(MUV)
        .args(["run", h.to_str().unwrap(), "--quiet", "--cpus", "1000", "--out"])
        .arg(&dir)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    assert_eq!(child.wait().unwrap().code(), Some(2));
    assert_eq!(files_of_launcher(pid), Vec::<String>::new(), "a refused run left files in shared memory");
}

/// The CPUs a process may run on, as /proc says (`Cpus_allowed_list`).
fn allowed(pid: u32) -> Option<String> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status.lines().find_map(|l| l.strip_prefix("Cpus_allowed_list:")).map(|v| v.trim().to_owned())
}

/// `--cpus 0`: lockstep on one CPU gives `muv sim`'s bytes, and every process of a run (the
/// physics, the monitor, each follower) runs on CPU 0, while the launcher keeps its own CPUs;
/// processes.json says where they run, `--cpus` or its default.
#[test]
fn a_run_on_cpu_0_equals_sim_and_its_processes_run_there() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (run, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
    let h = scenario("helix");
    let args = [h.to_str().unwrap(), "--set", "scenario.duration=30"];
    let before = shm_files();
    muv_into_ok([&["run", "--cpus", "0"], &args[..]].concat(), &run);
    muv_into_ok([&["sim"], &args[..]].concat(), &sim);
    for file in ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"] {
        assert!(std::fs::read(run.join(file)).unwrap() == std::fs::read(sim.join(file)).unwrap(), "{file} differs");
    }
    assert_eq!(report(&run)["followers"], report(&sim)["followers"]);
    assert_eq!(processes(&run)["cpus"], "0");
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");

    // In real time the processes live long enough to be looked at.
    let paced = tmp.path().join("paced");
    let mut child = Command::new(MUV)
        .args(["run", h.to_str().unwrap(), "--quiet", "--cpus", "0", "--realtime", "1"])
        .args(["--set", "scenario.duration=4", "--out"])
        .arg(&paced)
        .spawn()
        .unwrap();
    let p = processes(&paced);
    let roles = pids(&p);
    assert_eq!(roles.len(), 6, "physics, monitor and 4 followers: {p}");
    for pid in roles {
        assert_eq!(allowed(pid).as_deref(), Some("0"), "process {pid}");
    }
    assert_eq!(allowed(child.id()), allowed(std::process::id()), "the launcher keeps its CPUs");
    assert!(child.wait().unwrap().success());
    // Real time without --cpus: unpinned, as are `--cpus all` and lockstep fleets of more than
    // four follower processes; a lockstep helix without it runs on one CPU.
    assert_eq!(processes(&paced)["cpus"], "0");
    let unpinned = tmp.path().join("unpinned");
    muv_into_ok(["run", h.to_str().unwrap(), "--cpus", "all", "--set", "scenario.duration=2"], &unpinned);
    assert_eq!(processes(&unpinned)["cpus"], serde_json::Value::Null);
    let default = tmp.path().join("default");
    muv_into_ok(["run", h.to_str().unwrap(), "--set", "scenario.duration=2"], &default);
    let one = processes(&default)["cpus"].as_str().map(str::to_owned).expect("one CPU");
    assert!(one.parse::<usize>().is_ok(), "{one}");
    let five = tmp.path().join("five");
    muv_into_ok(["run", "--followers", "5", "--set", "scenario.duration=2"], &five);
    assert_eq!(processes(&five)["cpus"], serde_json::Value::Null);
}
