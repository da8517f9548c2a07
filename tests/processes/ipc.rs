//! The shared-memory layer against real iceoryx2 resources: a zero-copy round trip, cleanup to
//! the last file after a clean run and after a SIGKILL, slot reclaiming for a restart, and the
//! lockstep handshake. Every test uses its own run prefix, so they run in parallel, and removes
//! its files even when it fails.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use muv::ipc::{self, IpcError, Role, RunId, StateMsg, StepDoneMsg, ThrustMsg, Wakeup, WakeupConfig};

use crate::common::Reaped;

/// Tells the re-executed test binary to act as a child process of run `<prefix>`.
const CHILD_ENV: &str = "MUV_IPC_TEST_CHILD";
/// What the child prints once its node and ports exist.
const CHILD_READY: &str = "MUV-IPC-CHILD-READY";
/// A child never outlives this, even if its parent died without killing it.
const CHILD_MAX_LIFE: Duration = Duration::from_secs(60);

/// Removes the run's files when the test ends, passed or failed. Declare it before the nodes so
/// that it is dropped after them.
struct RunGuard {
    run: RunId,
}

impl RunGuard {
    fn new() -> Self {
        Self { run: RunId::generate() }
    }
}

impl Drop for RunGuard {
    fn drop(&mut self) {
        if let Err(e) = ipc::remove_run_files(self.run.prefix()) {
            eprintln!("cleanup of {} failed: {e}", self.run);
        }
    }
}

/// Lists, independently of the code under test, every entry whose name starts with `prefix`
/// in `dir` and (when `recurse`) below it.
fn entries_with_prefix(dir: &Path, prefix: &str, recurse: bool) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if entry.file_name().to_string_lossy().contains(prefix) {
            out.push(path.clone());
        }
        if recurse && path.is_dir() {
            out.extend(entries_with_prefix(&path, prefix, true));
        }
    }
    out
}

fn leftovers(run: &RunId) -> Vec<PathBuf> {
    let mut all = entries_with_prefix(Path::new("/dev/shm"), run.prefix(), false);
    all.extend(entries_with_prefix(Path::new("/tmp/iceoryx2"), run.prefix(), true));
    all
}

fn sample_state(step: u64, id: u32) -> StateMsg {
    let f = step as f64;
    StateMsg {
        step,
        t: f * 0.01,
        id,
        alive: 1,
        eta: [1.0 + f, -2.0, 3.5, 0.1, -0.2, std::f64::consts::PI],
        nu: [0.5, 0.0, -0.25, 1e-3, 2e-3, -3e-3],
        eta_dot: [f64::MIN_POSITIVE, 1e300, -0.0, 7.0, 8.0, 9.0],
    }
}

#[test]
fn state_round_trip_is_zero_copy_and_intact() {
    let guard = RunGuard::new();
    let cfg = guard.run.config().expect("config");
    let node = ipc::create_node(&cfg, Role::Physics).expect("node");
    let service = ipc::open_fleet_state(&node, 4).expect("fleet state service");
    // A second open from "another process" with the same settings must succeed.
    let reader_node = ipc::create_node(&cfg, Role::Follower(1)).expect("node");
    let reader_service = ipc::open_fleet_state(&reader_node, 4).expect("reopen");
    let publisher = ipc::create_slice_publisher(&node, &service, ipc::fleet_len(4), ipc::RECLAIM_TIMEOUT).expect("pub");
    let subscriber = ipc::create_subscriber(&reader_node, &reader_service, ipc::RECLAIM_TIMEOUT).expect("sub");

    let sent: Vec<StateMsg> = (0..5).map(|id| sample_state(42, id)).collect();
    let sample = publisher.loan_slice_uninit(5).expect("loan");
    let reached = sample.write_from_slice(&sent).send().expect("send");
    assert_eq!(reached, 1);

    let got = subscriber.receive().expect("receive").expect("a sample");
    assert_eq!(&*got, &sent[..]);
    assert_eq!(got[3].eta_dot[1].to_bits(), 1e300f64.to_bits());
    assert!(got[4].eta_dot[2].is_sign_negative());
    drop(got);
    assert!(subscriber.receive().expect("receive").is_none());

    // The helpers do the same; only the latest sample counts, and a sample of another length
    // is refused.
    for k in 0..3 {
        let states: Vec<StateMsg> = (0..5).map(|id| sample_state(k, id)).collect();
        ipc::publish_slice(&publisher, &states).expect("publish");
    }
    let mut latest = vec![StateMsg::default(); 5];
    assert!(ipc::receive_latest_slice(&subscriber, &mut latest).expect("receive"));
    assert!(latest.iter().enumerate().all(|(id, s)| s.step == 2 && s.id == id as u32));
    ipc::publish_slice(&publisher, &latest[..3]).expect("publish");
    assert!(matches!(
        ipc::receive_latest_slice(&subscriber, &mut latest),
        Err(IpcError::SliceLength { expected: 5, got: 3 })
    ));
}

#[test]
fn clean_shutdown_leaves_nothing_after_remove_run_files_futex() {
    clean_shutdown_leaves_nothing_after_remove_run_files(Wakeup::Futex);
}

#[test]
fn clean_shutdown_leaves_nothing_after_remove_run_files_sockets() {
    clean_shutdown_leaves_nothing_after_remove_run_files(Wakeup::Sockets);
}

fn clean_shutdown_leaves_nothing_after_remove_run_files(wakeup: Wakeup) {
    let guard = RunGuard::new();
    let run = guard.run.clone();
    let cfg = run.config().expect("config");
    assert!(leftovers(&run).is_empty(), "fresh run has files");
    {
        let node = ipc::create_node(&cfg, Role::Physics).expect("node");
        let state = ipc::open_fleet_state(&node, 2).expect("state");
        let thrust = ipc::open_thrust(&node, 1, 2).expect("thrust");
        let control = ipc::open_control(&node, 2).expect("control");
        let lockstep = ipc::PhysicsLockstep::new(&node, 2, WakeupConfig::blocking(wakeup)).expect("lockstep");
        let follower_node = ipc::create_node(&cfg, Role::Follower(1)).expect("node");
        let follower =
            ipc::FollowerLockstep::new(&follower_node, 1, 2, WakeupConfig::blocking(wakeup)).expect("lockstep");
        let p = ipc::create_slice_publisher(&node, &state, ipc::fleet_len(2), ipc::RECLAIM_TIMEOUT).expect("pub");
        let t = ipc::create_publisher(&follower_node, &thrust, ipc::RECLAIM_TIMEOUT).expect("pub");
        let c = ipc::create_publisher(&node, &control, ipc::RECLAIM_TIMEOUT).expect("pub");
        ipc::publish_slice(&p, &[sample_state(0, 0), sample_state(0, 1), sample_state(0, 2)]).expect("publish");
        ipc::publish(&t, ThrustMsg::new(0, 0.0, 1, 1, [0.0; 6], [0.0; 8])).expect("publish");
        ipc::publish(&c, ipc::ControlMsg::new(ipc::ControlKind::Start, 0, 0xfeed)).expect("publish");
        lockstep.announce().expect("announce");
        follower.done(0, 1).expect("done");

        assert!(!leftovers(&run).is_empty(), "a live run has files");
        match ipc::remove_run_files(run.prefix()) {
            Err(IpcError::RunStillAlive { names, .. }) => {
                assert!(names.contains(&"physics".to_owned()), "{names:?}")
            }
            other => panic!("removal of a live run must be refused, got {other:?}"),
        }
        assert_eq!(ipc::node_alive(&cfg, "follower-1").expect("list"), Some(true));
    }
    // All nodes dropped: iceoryx2 removes almost everything itself, not all of it.
    let before = leftovers(&run);
    let removed = ipc::remove_run_files(run.prefix()).expect("remove");
    assert!(!removed.is_empty(), "iceoryx2 is known to leave files behind; did it stop? {before:?}");
    assert_eq!(leftovers(&run), Vec::<PathBuf>::new());
    assert!(!run.root_dir().exists());
}

/// The child side of the dead-node tests: it only acts when re-executed by them.
#[test]
fn child_process_entry() {
    let Ok(prefix) = std::env::var(CHILD_ENV) else {
        return;
    };
    let cfg = ipc::config_for(&prefix).expect("config");
    let node = ipc::create_node(&cfg, Role::Follower(7)).expect("node");
    let thrust = ipc::open_thrust(&node, 7, 2).expect("thrust");
    let publisher = ipc::create_publisher(&node, &thrust, ipc::RECLAIM_TIMEOUT).expect("pub");
    let lockstep = ipc::FollowerLockstep::new(&node, 7, 2, WakeupConfig::default()).expect("lockstep");
    ipc::publish(&publisher, ThrustMsg::new(0, 0.0, 7, 1, [1.0; 6], [2.0; 8])).expect("publish");
    lockstep.hello(1).expect("hello");
    println!("{CHILD_READY}");
    // Blocks until killed; the bound keeps an orphan from living forever.
    let start = Instant::now();
    while start.elapsed() < CHILD_MAX_LIFE {
        let _ = lockstep.wait_ready(Duration::from_secs(1));
    }
}

/// Starts this test binary again as a child of run `run` and waits until its ports exist.
fn spawn_child(run: &RunId) -> Reaped {
    let exe = std::env::current_exe().expect("own executable");
    let mut child = Command::new(exe)
        .args(["ipc::child_process_entry", "--exact", "--nocapture", "--test-threads=1"])
        .env(CHILD_ENV, run.prefix())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn child");
    let stdout = child.stdout.take().expect("child stdout");
    let guard = Reaped(child);
    let (tx, rx) = mpsc::channel();
    thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains(CHILD_READY) {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(20)).expect("child did not get ready");
    guard
}

fn kill(mut child: Reaped) -> i32 {
    let pid = child.0.id() as i32;
    child.0.kill().expect("SIGKILL");
    child.0.wait().expect("reap");
    pid
}

#[test]
fn killed_node_is_reported_dead_and_cleaned() {
    let guard = RunGuard::new();
    let run = guard.run.clone();
    let cfg = run.config().expect("config");
    {
        // The parent's node exists before the child dies: a node created later would clean the
        // dead one on creation, before cleanup_dead_nodes could report it.
        let node = ipc::create_node(&cfg, Role::Physics).expect("node");
        let thrust = ipc::open_thrust(&node, 7, 2).expect("thrust");
        let subscriber = ipc::create_subscriber(&node, &thrust, ipc::RECLAIM_TIMEOUT).expect("sub");

        let child = spawn_child(&run);
        assert_eq!(ipc::node_alive(&cfg, "follower-7").expect("list"), Some(true));
        let got = ipc::receive_latest(&subscriber).expect("receive");
        assert_eq!(got.map(|m| m.seq), Some(1), "history delivers the child's command");

        let pid = kill(child);
        assert_eq!(ipc::node_alive(&cfg, "follower-7").expect("list"), Some(false));
        let dead = ipc::cleanup_dead_nodes(&cfg).expect("cleanup");
        assert_eq!(dead.len(), 1, "{dead:?}");
        assert_eq!(dead[0].name, "follower-7");
        assert_eq!(dead[0].pid, Some(pid));
        assert!(dead[0].cleaned);
        assert_eq!(ipc::node_alive(&cfg, "follower-7").expect("list"), None);
        assert!(ipc::cleanup_dead_nodes(&cfg).expect("cleanup").is_empty());

        // The single publisher slot is free again: a restarted follower can take it at once.
        let t0 = Instant::now();
        let restarted = ipc::create_node(&cfg, Role::Follower(7)).expect("node");
        let publisher = ipc::create_publisher(&restarted, &thrust, Duration::ZERO).expect("slot is free");
        ipc::publish(&publisher, ThrustMsg::new(5, 0.05, 7, 2, [0.0; 6], [0.0; 8])).expect("publish");
        assert!(t0.elapsed() < Duration::from_secs(1));
        assert_eq!(ipc::receive_latest(&subscriber).expect("receive").map(|m| m.seq), Some(2));
    }
    ipc::remove_run_files(run.prefix()).expect("remove");
    assert_eq!(leftovers(&run), Vec::<PathBuf>::new());
}

#[test]
fn restart_reclaims_the_slot_of_an_uncleaned_dead_predecessor() {
    let guard = RunGuard::new();
    let run = guard.run.clone();
    let cfg = run.config().expect("config");
    {
        let node = ipc::create_node(&cfg, Role::Physics).expect("node");
        let thrust = ipc::open_thrust(&node, 7, 2).expect("thrust");
        let child = spawn_child(&run);
        // While the predecessor lives, its slot is taken: no second controller for vehicle 7.
        match ipc::create_publisher(&node, &thrust, Duration::from_millis(30)) {
            Err(IpcError::Iceoryx { .. }) => {}
            other => panic!("a second publisher must be refused, got {other:?}"),
        }
        kill(child);
        // Nobody has cleaned the dead node: the creation does it.
        let publisher = ipc::create_publisher(&node, &thrust, ipc::RECLAIM_TIMEOUT).expect("reclaimed slot");
        ipc::publish(&publisher, ThrustMsg::new(1, 0.01, 7, 2, [0.0; 6], [0.0; 8])).expect("publish");
        assert_eq!(ipc::node_alive(&cfg, "follower-7").expect("list"), None);
    }
    ipc::remove_run_files(run.prefix()).expect("remove");
    assert_eq!(leftovers(&run), Vec::<PathBuf>::new());
}

/// The whole run is SIGKILLed and nobody cleans up after it: the launcher's removal alone
/// leaves nothing behind.
#[test]
fn a_run_killed_outright_is_removed_completely() {
    let guard = RunGuard::new();
    let run = guard.run.clone();
    let cfg = run.config().expect("config");
    let child = spawn_child(&run);
    kill(child);
    let left = leftovers(&run);
    assert!(left.iter().any(|p| p.starts_with("/dev/shm")), "a killed node leaves shared memory: {left:?}");
    assert_eq!(ipc::node_alive(&cfg, "follower-7").expect("list"), Some(false));
    ipc::remove_run_files(run.prefix()).expect("a dead run may be removed");
    assert_eq!(leftovers(&run), Vec::<PathBuf>::new());
}

/// Followers come up before the physics (their first hellos are lost), then the fleet runs a
/// few lockstep steps; a follower that goes away makes the physics miss it at the deadline,
/// not hang.
#[test]
fn lockstep_survives_early_hellos_and_a_missing_follower_futex() {
    lockstep_survives_early_hellos_and_a_missing_follower(Wakeup::Futex);
}

#[test]
fn lockstep_survives_early_hellos_and_a_missing_follower_sockets() {
    lockstep_survives_early_hellos_and_a_missing_follower(Wakeup::Sockets);
}

fn lockstep_survives_early_hellos_and_a_missing_follower(wakeup: Wakeup) {
    const N: usize = 2;
    const STEPS: u64 = 50;
    let guard = RunGuard::new();
    let run = guard.run.clone();
    let cfg = run.config().expect("config");

    let followers: Vec<_> = (1..=N as u32)
        .map(|id| {
            let cfg = cfg.clone();
            thread::spawn(move || -> Result<u64, IpcError> {
                let node = ipc::create_node(&cfg, Role::Follower(id))?;
                let state = ipc::open_fleet_state(&node, N)?;
                let sub = ipc::create_subscriber(&node, &state, ipc::RECLAIM_TIMEOUT)?;
                let mut fleet = vec![StateMsg::default(); ipc::fleet_len(N)];
                let lockstep = ipc::FollowerLockstep::new(&node, id, N, WakeupConfig::blocking(wakeup))?;
                let mut last = None;
                let mut hellos = 0;
                let deadline = Instant::now() + Duration::from_secs(20);
                while Instant::now() < deadline {
                    if last.is_none() {
                        lockstep.hello(0)?;
                        hellos += 1;
                    }
                    let wake = lockstep.wait_ready(ipc::HELLO_RESEND)?;
                    if wake.physics_gone {
                        break;
                    }
                    if ipc::receive_latest_slice(&sub, &mut fleet)?
                        && let s = fleet[id as usize]
                        && Some(s.step) != last
                    {
                        assert_eq!(s.id, id);
                        last = Some(s.step);
                        lockstep.done(s.step, 0)?;
                        if s.step + 1 == STEPS && id == N as u32 {
                            // The last follower leaves one step early.
                            break;
                        }
                    }
                }
                assert!(hellos >= 1);
                Ok(last.unwrap_or(0))
            })
        })
        .collect();

    // Let the followers' first hellos go to nobody.
    thread::sleep(ipc::HELLO_RESEND * 3);
    let node = ipc::create_node(&cfg, Role::Physics).expect("node");
    let lockstep = ipc::PhysicsLockstep::new(&node, N, WakeupConfig::blocking(wakeup)).expect("lockstep");
    let fleet_service = ipc::open_fleet_state(&node, N).expect("state");
    let fleet =
        ipc::create_slice_publisher(&node, &fleet_service, ipc::fleet_len(N), ipc::RECLAIM_TIMEOUT).expect("pub");

    let mut pending: Vec<u32> = (1..=N as u32).collect();
    let mut hellos = 0;
    let ok = lockstep
        .wait_step_done(ipc::HELLO_STEP, &mut pending, Instant::now() + Duration::from_secs(10), |m| {
            hellos += u32::from(m.is_hello())
        })
        .expect("wait hellos");
    assert!(ok, "hellos missing from {pending:?}");
    assert!(hellos >= N as u32);

    for step in 0..=STEPS {
        let states: Vec<StateMsg> = (0..=N as u32).map(|id| sample_state(step, id)).collect();
        ipc::publish_slice(&fleet, &states).expect("publish");
        lockstep.announce().expect("announce");
        pending.clear();
        pending.extend(1..=N as u32);
        let t0 = Instant::now();
        let deadline = t0 + Duration::from_millis(200);
        let mut seen: Vec<StepDoneMsg> = Vec::new();
        let ok = lockstep.wait_step_done(step, &mut pending, deadline, |m| seen.push(*m)).expect("wait");
        if step < STEPS {
            assert!(ok, "step {step}: missing {pending:?}, seen {seen:?}");
        } else {
            // Follower N left after step STEPS-1: the wait ends at the deadline, not later.
            assert!(!ok);
            assert_eq!(pending, vec![N as u32]);
            let waited = t0.elapsed();
            assert!(waited >= Duration::from_millis(200), "{waited:?}");
            assert!(waited < Duration::from_millis(700), "{waited:?}");
        }
    }
    drop(lockstep); // followers see the physics' notifier go away (futex: the page's `gone`)
    for (i, f) in followers.into_iter().enumerate() {
        let last = f.join().expect("follower thread").expect("follower");
        let expected = if i + 1 == N { STEPS - 1 } else { STEPS };
        assert_eq!(last, expected, "follower {}", i + 1);
    }
}

#[test]
fn config_is_the_same_from_every_process() {
    let run = RunId::generate();
    let a = ipc::config_for(run.prefix()).expect("config");
    let b = run.config().expect("config");
    assert_eq!(a, b);
    assert_eq!(RunId::of_config(&a).expect("run"), run);
    assert!(ipc::config_for("").is_err());
    // Nothing was created by building a configuration.
    assert!(leftovers(&run).is_empty());
}
