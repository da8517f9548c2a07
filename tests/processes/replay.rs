//! `muv replay` on directories that `muv run` wrote (lockstep): every follower's controller,
//! run again in one process on what its process received, is bit-identical to what the
//! process recorded — on the helix, the Dubins path, and with a kill, a restart and lossy links.

use std::process::Command;

use muv::replay::{ReplayConfig, replay};

use crate::common::{MUV, leftovers, muv, muv_into_ok, scenario, serial, shm_files};

fn replays_bit_for_bit(name: &str, args: &[&str]) {
    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("run");
    let before = shm_files();
    let scen = scenario(name);
    muv_into_ok([&["run", scen.to_str().unwrap(), "--set", "scenario.duration=8"], args].concat(), &dir);
    for id in 1..=4 {
        let run = muv::output::run_dir::RunDir::new(&dir);
        let cfg = ReplayConfig { dir: run, follower: id, overrides: Vec::new(), from_s: None, to_s: None };
        let o = replay(&cfg).unwrap();
        assert!(o.samples > 0, "{name} F{id}: nothing replayed");
        assert!(o.identical(), "{name} {args:?} F{id}: {} samples differ from {:?}", o.differing, o.first_divergent);
    }
    let check = muv(["replay", "--check", "--follower", "2", dir.to_str().unwrap()]);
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

/// `muv replay --live`: a watcher subscribed before the replay starts sees vehicle 1's states
/// exactly as recorded (a subsequence: its buffer keeps the newest 4), in step order, up to the
/// last sample, every command of follower 1, and the stop; the replay keeps its pace (never
/// faster than `--speed`); nothing is left in shared memory.
#[test]
fn a_live_replay_publishes_the_recording_at_its_pace() {
    use muv::ipc::{self, ControlKind, Role, RunId};
    use muv::runtime::physics::state_msg;
    use std::time::{Duration, Instant};

    let _s = serial();
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sim");
    muv_into_ok(["sim", scenario("helix").to_str().unwrap(), "--set", "scenario.duration=4"], &dir);
    let (_, record) = muv::output::run_dir::RunDir::new(&dir).read_record().unwrap();
    let before = shm_files();

    let run = RunId::generate();
    let node = ipc::create_node(&run.config().unwrap(), Role::Monitor).unwrap();
    let states =
        ipc::create_subscriber(&node, &ipc::open_fleet_state(&node, 4).unwrap(), ipc::RECLAIM_TIMEOUT).unwrap();
    let thrust = ipc::create_subscriber(&node, &ipc::open_thrust(&node, 1, 4).unwrap(), ipc::RECLAIM_TIMEOUT).unwrap();
    let control = ipc::create_subscriber(&node, &ipc::open_control(&node, 4).unwrap(), ipc::RECLAIM_TIMEOUT).unwrap();
    let began = Instant::now();
    let mut child = Command::new(MUV)
        .args(["replay", "--live", "--speed", "10", "--prefix", run.prefix()])
        .arg(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (mut seen, mut commands, mut stopped) = (Vec::new(), Vec::new(), false);
    while !stopped && began.elapsed() < Duration::from_secs(30) {
        while let Some(s) = states.receive().unwrap() {
            seen.extend(s.iter().filter(|s| s.id == 1).copied());
        }
        while let Some(t) = thrust.receive().unwrap() {
            commands.push(*t);
        }
        stopped = matches!(ipc::receive_latest(&control).unwrap(), Some(m) if m.kind() == Some(ControlKind::Stop));
        std::thread::sleep(Duration::from_millis(1));
    }
    while let Some(t) = thrust.receive().unwrap() {
        commands.push(*t);
    }
    let elapsed = began.elapsed();
    let status = child.wait().unwrap();
    assert!(status.success(), "muv replay --live: {status}");
    assert!(stopped, "no stop within 30 s");

    let dt = 0.01;
    let recorded: Vec<_> = record.states.iter().filter(|s| s.id == 1).map(|s| state_msg(s, dt)).collect();
    assert!(seen.len() * 10 >= recorded.len(), "only {} of {} states seen", seen.len(), recorded.len());
    assert!(seen.windows(2).all(|w| w[0].step < w[1].step), "states out of order");
    for s in &seen {
        assert_eq!(*s, recorded[s.step as usize], "state of vehicle 1 at sample {}", s.step);
    }
    assert_eq!(seen.last().map(|s| s.step), recorded.last().map(|s| s.step), "the last sample");
    let events: Vec<_> = record.followers[0].1.iter().filter(|x| x.event).collect();
    assert_eq!(commands.len(), events.len(), "every command of follower 1");
    for (c, e) in commands.iter().zip(&events) {
        assert_eq!((c.step, c.seq, c.tau, c.thrust), (e.step, e.seq, e.tau, e.thrust));
    }
    // 4 s at 10× real time: at least 0.4 s, whatever the machine (pacing never runs early).
    assert!(elapsed >= Duration::from_millis(390), "{elapsed:?}");

    drop((states, thrust, control, node));
    let _ = ipc::remove_run_files(run.prefix());
    let left: Vec<_> = shm_files().into_iter().filter(|f| !before.contains(f) && f.starts_with(run.prefix())).collect();
    assert_eq!(left, Vec::<String>::new(), "the live replay left files in /dev/shm or /tmp/iceoryx2");

    // Bad input: exit 2, nothing started.
    for bad in [&["--speed", "0"][..], &["--follower", "1"], &["--prefix", "a b"]] {
        let o = muv([&["replay", "--live"], bad, &[dir.to_str().unwrap()]].concat());
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", String::from_utf8_lossy(&o.stderr));
    }
}
