//! `muv replay`: every follower of a helix and a Dubins run (a kill and restart included)
//! replays bit for bit (`--check` exit 0); a changed gain differs (`--check` exit 1) from the
//! first sample where the changed law acts; a follower that does not exist is exit 2.

use std::path::Path;

use muv::fleet::fault::{FaultAt, FaultPlan};
use muv::replay::{ReplayConfig, replay};
use muv::sim::{SimConfig, run};

use crate::common::{Scratch, muv};

fn sim(name: &str, scenario: &str, faults: FaultPlan) -> Scratch {
    let dir = Scratch::new(name);
    run(
        &SimConfig {
            overrides: vec!["scenario.duration=8".parse().expect("override")],
            out: Some(dir.0.clone()),
            quiet: true,
            faults,
            ..SimConfig::new(crate::common::scenario(scenario))
        },
        &Default::default(),
    )
    .expect("simulation");
    dir
}

fn cfg(dir: &Path, follower: u32, overrides: &[&str]) -> ReplayConfig {
    ReplayConfig {
        dir: muv::output::run_dir::RunDir::new(dir),
        follower,
        overrides: overrides.iter().map(|o| o.parse().expect("override")).collect(),
        from_s: None,
        to_s: None,
    }
}

#[test]
fn every_follower_replays_bit_for_bit_faults_included() {
    let kill_restart = FaultPlan {
        kills: vec![FaultAt { id: 2, t: 3.0 }],
        restarts: vec![FaultAt { id: 2, t: 6.0 }],
        ..Default::default()
    };
    for (name, scenario, faults) in [
        ("helix", "helix", FaultPlan::default()),
        ("dubins", "dubins", FaultPlan::default()),
        ("fault", "helix", kill_restart),
    ] {
        let run = sim(name, scenario, faults);
        for id in 1..=4 {
            let o = replay(&cfg(&run.0, id, &[])).expect("replay");
            assert!(o.samples > 0);
            assert!(o.identical(), "{name} follower {id}: {} differ from {:?}", o.differing, o.first_divergent);
            assert_eq!(o.max_tau_bar_diff, 0.0);
        }
        let o = muv(["replay", "--check", "--follower", "2", run.0.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    }
}

#[test]
fn a_changed_gain_differs_where_the_trigger_first_acts() {
    let run = sim("gain", "helix", FaultPlan::default());
    let o = replay(&cfg(&run.0, 1, &["controller.mu1=40"])).expect("replay");
    assert!(!o.identical());
    // μ1 only enters the trigger (32): everything before its first different decision is the
    // same, and that decision is where the replay first differs.
    let first = o.first_divergent.expect("differs");
    let k = o.replayed.iter().zip(&o.recorded).position(|(a, b)| a.event != b.event).expect("an event differs");
    assert_eq!(first, o.recorded[k].step);
    assert!(o.max_tau_bar_diff > 0.0);

    let out = muv(["replay", "--check", "--follower", "1", "--set", "controller.mu1=40", run.0.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(&format!("first divergent sample {first}")), "{text}");
    // The figure of both, where the run directory keeps its figures, whole (no partial file).
    let png = run.0.join("figures/replay-f1.png");
    assert!(text.contains(&format!("figure: {}", png.display())), "{text}");
    let bytes = std::fs::read(&png).expect("replay figure");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let size = |b: &[u8], at: usize| u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
    assert_eq!((size(&bytes, 16), size(&bytes, 20)), (1800, 1300));
    assert!(bytes.len() > 20_000, "{} bytes", bytes.len());
    let names: Vec<_> =
        std::fs::read_dir(run.0.join("figures")).expect("figures").flatten().map(|e| e.file_name()).collect();
    assert_eq!(names, ["replay-f1.png"], "nothing but the figure");
    // --figure puts it elsewhere; an identical replay draws nothing.
    let elsewhere = run.0.join("both.png");
    let figure = ["replay", "--follower", "1", "--set", "controller.mu1=40", "--figure"];
    let out = muv([&figure[..], &[elsewhere.to_str().unwrap(), run.0.to_str().unwrap()]].concat());
    assert_eq!(out.status.code(), Some(0));
    assert!(elsewhere.is_file());
    let out = muv(["replay", "--follower", "3", run.0.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(0));
    assert!(!run.0.join("figures/replay-f3.png").exists());

    let out = muv(["replay", "--follower", "9", run.0.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--follower 9"));
}

/// A fault-aware follower with a thruster off (told 0.5 s late), killed and restarted: its
/// replay is told of the fault at the same samples and is bit-identical; the same run replayed
/// unaware (`--set controller.fault_aware=false`) differs from the first sample it would have
/// been told.
#[test]
fn a_fault_aware_follower_replays_its_diagnosis() {
    let run = Scratch::new("thruster");
    let helix = crate::common::scenario("helix");
    let o = muv([
        &["sim", "--quiet", "--set", "scenario.duration=8", "--set", "controller.fault_aware=true"][..],
        &["--set", "controller.diagnosis_delay_s=0.5", "--thruster-fault", "2:3@2=off"],
        &["--thruster-fault", "3:1@1=scale:0.5,until:5", "--kill", "2@4", "--restart", "2@6"],
        &[helix.to_str().unwrap(), "--out", run.0.to_str().unwrap()],
    ]
    .concat());
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    for id in 1..=4 {
        let o = replay(&cfg(&run.0, id, &[])).expect("replay");
        assert!(o.identical(), "follower {id}: {} differ from {:?}", o.differing, o.first_divergent);
    }
    let o = replay(&cfg(&run.0, 2, &["controller.fault_aware=false"])).expect("replay");
    // Told at 2 s + 0.5 s = sample 250: the allocation differs from then on, not before.
    assert_eq!(o.first_divergent, Some(250));
}

/// Bad input, exit 2 with the reason: a directory that is not a run, a truncated recording
/// (for the replay and for the live replay alike).
#[test]
fn a_directory_that_is_not_a_whole_run_is_exit_2() {
    let empty = Scratch::new("empty");
    let run = sim("truncated", "helix", FaultPlan::default());
    let bin = run.0.join("follower-2.bin");
    let bytes = std::fs::read(&bin).expect("follower-2.bin");
    std::fs::write(&bin, &bytes[..bytes.len() - 7]).expect("truncate");
    for (dir, what) in [(&empty.0, "not a run"), (&run.0, "truncated")] {
        for args in [&["replay", "--follower", "2"][..], &["replay", "--live", "--speed", "100"]] {
            let o = muv([args, &[dir.to_str().unwrap()]].concat());
            let stderr = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{what} {args:?}: {stderr}");
            assert!(stderr.contains(&dir.display().to_string()), "{what}: the error names the directory: {stderr}");
        }
    }
}
