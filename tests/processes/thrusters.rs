//! Thruster faults in `muv run`: the physics applies them through the plant `muv sim`
//! uses and records the applied thrust (thrusters.bin, thrusters.csv); a fault-aware follower
//! process is told by the physics' diagnosis messages (`vehicle/<id>/diagnosis`) where the
//! engine tells its follower, so a lockstep run is the one-process run byte for byte.

use std::path::Path;

use crate::common::{leftovers, muv_into_ok, report, scenario, serial, shm_files};

/// Column `c` of every row of follower `id`'s CSV, with its t.
fn column(dir: &Path, id: u32, c: usize) -> Vec<(f64, f64)> {
    std::fs::read_to_string(dir.join(format!("follower-{id}.csv")))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[0].parse().unwrap(), v[c].parse().unwrap())
        })
        .collect()
}

/// The commanded force of thruster `t` (1…8) in a follower CSV: after t, η̃, ν̃, f̂, γ̂, τ̄, τ.
fn thrust_column(t: usize) -> usize {
    1 + 6 + 6 + 6 + 1 + 6 + 6 + (t - 1)
}

#[test]
fn lockstep_equals_sim_with_thruster_faults_fault_aware_and_a_kill_and_restart() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let (run, sim) = (tmp.path().join("run"), tmp.path().join("sim"));
    let helix = scenario("helix");
    let args = [
        helix.to_str().unwrap(),
        "--set",
        "scenario.duration=30",
        "--set",
        "controller.fault_aware=true",
        "--set",
        "controller.diagnosis_delay_s=1",
        // Off before F2's death: its restarted process must be told again at once.
        "--thruster-fault",
        "2:1@5=off",
        // Stuck with a recovery: the diagnosis of the recovery.
        "--thruster-fault",
        "3:5@8=stuck,until:20",
        "--thruster-fault",
        "1:2@10=scale:0.5",
        "--thruster-fault",
        "4:3@12=off,until:22",
        // While F2 is dead: known at 19 s, told to the new process at 25 s.
        "--thruster-fault",
        "2:6@18=scale:0.3",
        "--kill",
        "2@15",
        "--restart",
        "2@25",
    ];
    let before = shm_files();
    muv_into_ok([&["run"], &args[..]].concat(), &run);
    muv_into_ok([&["sim"], &args[..]].concat(), &sim);
    let mut names: Vec<String> =
        ["states", "events", "thrusters"].iter().flat_map(|n| [format!("{n}.csv"), format!("{n}.bin")]).collect();
    names.extend((1..=4).flat_map(|i| [format!("follower-{i}.csv"), format!("follower-{i}.bin")]));
    for name in &names {
        let (a, b) = (std::fs::read(run.join(name)).unwrap(), std::fs::read(sim.join(name)).unwrap());
        assert!(a == b, "{name} differs between muv run and muv sim");
    }
    let (rr, rs) = (report(&run), report(&sim));
    assert_eq!(rr["followers"], rs["followers"], "per-follower numbers");
    let thruster_faults = |r: &serde_json::Value| -> Vec<serde_json::Value> {
        r["faults"].as_array().unwrap().iter().filter(|f| f["kind"] == "thruster").cloned().collect()
    };
    assert_eq!(thruster_faults(&rr), thruster_faults(&rs));
    assert_eq!(thruster_faults(&rr).len(), 5);
    // The diagnoses reached the processes: a follower told that thruster T is off allocates
    // nothing to it (to rounding: the pseudo-inverse's row is ~1e-14 N per N·m), from the
    // sample it is told (1 s after the fault) to its recovery's.
    let off = |x: &f64| x.abs() < 1e-9;
    let f2 = column(&run, 2, thrust_column(1));
    assert!(f2.iter().any(|(t, x)| (5.0..6.0).contains(t) && !off(x)), "F2 not told before 6 s");
    assert!(f2.iter().filter(|(t, _)| (6.0..15.0).contains(t)).all(|(_, x)| off(x)), "F2 told at 6 s");
    // The restarted process is told at its first sample, 25 s.
    let restarted: Vec<_> = f2.iter().filter(|(t, _)| *t >= 25.0 - 1e-9).collect();
    assert!(!restarted.is_empty() && restarted.iter().all(|(_, x)| off(x)), "restarted F2 not told at once");
    let f4 = column(&run, 4, thrust_column(3));
    assert!(f4.iter().filter(|(t, _)| (13.0..23.0).contains(t)).all(|(_, x)| off(x)), "F4 told at 13 s");
    assert!(f4.iter().any(|(t, x)| *t >= 23.0 && !off(x)), "F4 told of its recovery at 23 s");
    // The physics recorded what the thrusters gave: F2's thruster 1 off from 5 s.
    let rows = std::fs::read_to_string(run.join("thrusters.csv")).unwrap();
    for l in rows.lines().skip(1) {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        if v[1] == 2.0 && v[0] >= 5.0 {
            assert_eq!(v[2], 0.0, "F2 thruster 1 at {} s", v[0]);
        }
    }
    assert_eq!(leftovers(&before, &run), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}

/// In real time a restarted process joins at a sample nobody knows in advance (it is not waited
/// for): the physics tells it at every sample until its first step-done, and it starts only
/// once it has its diagnosis, so it never allocates to a thruster it has been told is off.
#[test]
fn in_real_time_a_restarted_fault_aware_process_is_told_before_its_first_sample() {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rt");
    let helix = scenario("helix");
    let before = shm_files();
    muv_into_ok(
        [
            "run",
            helix.to_str().unwrap(),
            "--realtime",
            "10",
            "--set",
            "scenario.duration=20",
            "--set",
            "controller.fault_aware=true",
            "--set",
            "controller.diagnosis_delay_s=1",
            "--thruster-fault",
            "2:1@5=off",
            "--kill",
            "2@8",
            "--restart",
            "2@12",
        ],
        &dir,
    );
    let f2 = column(&dir, 2, thrust_column(1));
    let restarted: Vec<_> = f2.iter().filter(|(t, _)| *t >= 12.0 - 1e-9).collect();
    assert!(!restarted.is_empty(), "the restarted process ran no sample");
    for (t, x) in f2.iter().filter(|(t, _)| *t >= 6.0 - 1e-9) {
        assert!(x.abs() < 1e-9, "F2 allocates {x} N to its failed thruster 1 at {t} s");
    }
    assert!(dir.join("thrusters.csv").exists());
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new(), "the run left files in /dev/shm or /tmp/iceoryx2");
}
