//! `muv replay` on directories that `muv run` wrote (lockstep): every follower's controller,
//! run again in one process on what its process received, is bit-identical to what the
//! process recorded — on the helix, the Dubins path, and with a kill, a restart and lossy links.

use std::process::Command;

use muv::replay::{ReplayConfig, replay};

use crate::common::{leftovers, scenario, serial, shm_files};

const MUV: &str = env!("CARGO_BIN_EXE_muv");

fn replays_bit_for_bit(name: &str, args: &[&str]) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let before = shm_files();
    let out = Command::new(MUV)
        .arg("run")
        .arg(scenario(name))
        .args(["--quiet", "--no-plot", "--set", "scenario.duration=8"])
        .args(args)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "muv run {name} {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    for id in 1..=4 {
        let cfg = ReplayConfig { dir: dir.clone(), follower: id, overrides: Vec::new(), from_s: None, to_s: None };
        let o = replay(&cfg).unwrap();
        assert!(o.samples > 0, "{name} F{id}: nothing replayed");
        assert!(o.identical(), "{name} {args:?} F{id}: {} samples differ from {:?}", o.differing, o.first_divergent);
    }
    let check = Command::new(MUV).args(["replay", "--check", "--follower", "2"]).arg(&dir).output().unwrap();
    assert_eq!(check.status.code(), Some(0), "{}", String::from_utf8_lossy(&check.stderr));
    assert_eq!(leftovers(&before, &dir), Vec::<String>::new());
}

#[test]
fn replay_of_a_muv_run_is_bit_identical_helix() {
    replays_bit_for_bit("helix", &[]);
}

#[test]
fn replay_of_a_muv_run_is_bit_identical_dubins() {
    replays_bit_for_bit("dubins", &[]);
}

#[test]
fn replay_of_a_muv_run_with_a_kill_a_restart_and_lossy_links_is_bit_identical() {
    replays_bit_for_bit(
        "helix",
        &["--kill", "2@3", "--restart", "2@6", "--set", "links.loss=\"bernoulli\"", "--set", "links.loss_p=0.1"],
    );
}
