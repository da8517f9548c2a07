//! `muv run --pack K`: several followers per process (to lift the floor of one wake-up per
//! process), still one node, one set of ports and one log per follower; and `--rt-priority P`
//! (SCHED_FIFO for the physics and the followers).

use std::process::Command;
use std::time::Duration;

use crate::common::{MUV, deaths, leftovers, muv_into, muv_into_ok, processes, report, scenario, serial, shm_files};

#[test]
fn packed_followers_equal_sim_byte_for_byte() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let helix = scenario("helix");
    let h = helix.to_str().unwrap();
    let before = shm_files();
    let sim = tmp.path().join("sim");
    muv_into_ok(["sim", h, "--set", "scenario.duration=20"], &sim);
    for pack in ["2", "3", "4"] {
        let run = tmp.path().join(format!("pack{pack}"));
        let out = muv_into(["run", h, "--set", "scenario.duration=20", "--pack", pack], &run);
        assert!(out.status.success(), "--pack {pack}: {}", String::from_utf8_lossy(&out.stderr));
        for f in ["states.csv", "events.csv", "follower-1.csv", "follower-2.csv", "follower-3.csv", "follower-4.csv"] {
            assert!(std::fs::read(run.join(f)).unwrap() == std::fs::read(sim.join(f)).unwrap(), "--pack {pack}: {f}");
        }
        assert_eq!(report(&run)["followers"], report(&sim)["followers"], "--pack {pack}");
        let p = processes(&run);
        let pids: std::collections::BTreeSet<u64> =
            p["followers"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).collect();
        let k: usize = pack.parse().unwrap();
        assert_eq!(pids.len(), 4usize.div_ceil(k), "--pack {pack}: follower processes");
        assert_eq!(p["pack"], k);
        assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "--pack {pack}: files left in shared memory");
    }
}

#[test]
fn a_killed_pack_is_the_death_of_every_follower_it_ran() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let before = shm_files();
    let mut child = Command::new(MUV)
        .args(["run", scenario("helix").to_str().unwrap(), "--pack", "2", "--realtime", "4"])
        .args(["--set", "scenario.duration=8", "--quiet", "--no-plot", "--out"])
        .arg(&run)
        .spawn()
        .unwrap();
    let p = processes(&run);
    std::thread::sleep(Duration::from_millis(800));
    let pid = p["followers"]["3"].as_i64().unwrap() as i32;
    unsafe { libc::kill(pid, libc::SIGKILL) };
    assert!(child.wait().unwrap().success());
    let r = report(&run);
    let mut dead = deaths(&r);
    dead.sort_unstable();
    assert_eq!(dead, vec![3, 4], "followers 3 and 4 shared the killed process: {}", r["faults"]);
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "files left in shared memory");
}

#[test]
fn a_pack_refuses_planned_kills_and_zero() {
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    for (args, says) in [
        (vec!["--pack", "2", "--kill", "2@5"], "--pack 2"),
        (vec!["--pack", "2", "--kill", "2@3", "--restart", "2@5"], "--pack 2"),
        (vec!["--pack", "0"], "--pack 0"),
    ] {
        let dir = tmp.path().join("x");
        let out = muv_into([&["run", h.to_str().unwrap()], &args[..]].concat(), &dir);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!dir.exists(), "{args:?}: a refused run left its directory");
    }
}

/// The scheduling policy of a process (field 41 of /proc/<pid>/stat: 1 is SCHED_FIFO).
fn policy(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(") ")?.1.split(' ').nth(38)?.parse().ok()
}

#[test]
fn rt_priority_puts_physics_and_followers_under_sched_fifo() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let h = scenario("helix");
    for (args, says) in
        [(vec!["--rt-priority", "0"], "1 to 99"), (vec!["--rt-priority", "5", "--spin-us", "10"], "spin")]
    {
        let dir = tmp.path().join("refused");
        let out = muv_into([&["run", h.to_str().unwrap()], &args[..]].concat(), &dir);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!dir.exists());
    }
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("rt_priority: not root, SCHED_FIFO itself not tested");
        return;
    }
    let run = tmp.path().join("run");
    let before = shm_files();
    let mut child = Command::new(MUV)
        .args(["run", h.to_str().unwrap(), "--rt-priority", "5", "--pack", "2", "--realtime", "4"])
        .args(["--set", "scenario.duration=4", "--quiet", "--no-plot", "--out"])
        .arg(&run)
        .spawn()
        .unwrap();
    let p = processes(&run);
    std::thread::sleep(Duration::from_millis(300));
    let physics = p["physics"].as_u64().unwrap() as u32;
    let follower = p["followers"]["1"].as_u64().unwrap() as u32;
    let monitor = p["monitor"].as_u64().unwrap() as u32;
    assert_eq!(policy(physics), Some(1), "the physics runs under SCHED_FIFO");
    assert_eq!(policy(follower), Some(1), "a follower runs under SCHED_FIFO");
    assert_eq!(policy(monitor), Some(0), "the monitor stays under the ordinary scheduler");
    assert!(child.wait().unwrap().success());
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "files left in shared memory");
}
