//! The lost-wake-up torture test, once per wake-up mechanism: a physics (this test's
//! thread) and no-op peer processes (this test binary re-executed) run 200 000 lockstep steps
//! through the library's `PhysicsLockstep` / `FollowerLockstep`, while a third party pokes both
//! directions with wake-ups that carry nothing (`SpuriousWaker`) at random. In the middle a
//! peer is SIGKILLed while it waits and later restarted at its sample, and another is
//! SIGSTOPped while it waits and continued. Checked: no step lost (a peer exits with an error
//! when the step it sees is not the one after its last), none doubled (the physics refuses a
//! second step-done of a step), every wait ends at its deadline (a step that takes 10 s is a
//! hang: the test fails instead of hanging), no wake-up lost (a lost one costs a timeout, not
//! a step, so the peers count steps found only after a wait that timed out by the clock, and the
//! physics deadlines passed without a fault: at most 5 each), the kill is detected in < 500 ms,
//! and the run's files are gone at the end.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use muv::ipc::{self, Role, RunId, StateMsg, Wakeup, WakeupConfig};

use crate::common::{Reaped, serial};

/// Tells the re-executed test binary to be peer `<id>` of run `<prefix>`: `prefix,id,wakeup[,restart_at]`.
const PEER_ENV: &str = "MUV_TORTURE_PEER";
/// What a peer prints once its ports exist.
const PEER_READY: &str = "MUV-TORTURE-PEER-READY";
/// Peers of the fleet (ids 1..=PEERS).
const PEERS: u32 = 3;
/// Lockstep steps of a run.
const STEPS: u64 = 200_000;
/// Peer 1 is killed (mid-wait) at this step, and restarted at `RESTART_AT`.
const KILL_AT: u64 = 80_000;
const RESTART_AT: u64 = 81_000;
/// Peer 2 is stopped (mid-wait) at this step and continued after the first deadline.
const STOP_AT: u64 = 120_000;
/// The physics' step deadline, after which it asks node liveness (as `muv run` in lockstep).
const DEADLINE: Duration = Duration::from_millis(200);
/// A step that takes this long is a hang.
const HANG: Duration = Duration::from_secs(10);
/// The whole run must end within this (≈ 10–25 s on the 2-core machine).
const RUN_LIMIT: Duration = Duration::from_secs(180);
/// Lost wake-ups tolerated per peer or at the physics (a step found only after a timeout, or
/// waited for past a deadline): a lost wake-up costs a timeout, not a step, so it is counted;
/// a few may be a busy machine or a wake-up that raced with the timeout.
const LATE_TOLERATED: u32 = 5;
/// A peer that hears nothing new for this long gives up (an orphan never lives on).
const PEER_SILENCE: Duration = Duration::from_secs(20);

#[test]
fn torture_futex() {
    torture(Wakeup::Futex);
}

#[test]
fn torture_sockets() {
    torture(Wakeup::Sockets);
}

fn spawn_peer(run: &RunId, id: u32, wakeup: Wakeup, restart_at: Option<u64>) -> Reaped {
    let mut spec = format!("{},{id},{}", run.prefix(), wakeup.name());
    if let Some(k) = restart_at {
        spec += &format!(",{k}");
    }
    let mut child = Command::new(std::env::current_exe().expect("own executable"))
        .args(["wakeups::torture_peer", "--exact", "--nocapture", "--test-threads=1"])
        .env(PEER_ENV, spec)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn peer");
    let stdout = child.stdout.take().expect("peer stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if line.contains(PEER_READY) {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(30)).expect("peer did not get ready");
    Reaped(child)
}

fn signal(peer: &Reaped, sig: i32) {
    // SAFETY: kill(2) on our own child, not yet reaped; no memory is touched.
    unsafe {
        libc::kill(peer.0.id() as i32, sig);
    }
}

/// Waits until the kernel shows `peer` in `state` (`T` stopped, `Z` dead and not reaped): a
/// signal is delivered asynchronously, and the step must not go out before it took effect.
fn await_state(peer: &Reaped, state: char) {
    let until = Instant::now() + Duration::from_secs(5);
    let path = format!("/proc/{}/stat", peer.0.id());
    while !std::fs::read_to_string(&path).is_ok_and(|s| s.rsplit(") ").next().is_some_and(|r| r.starts_with(state))) {
        assert!(Instant::now() < until, "peer {} never reached state {state}", peer.0.id());
        thread::sleep(Duration::from_micros(200));
    }
}

fn state(step: u64, id: u32) -> StateMsg {
    StateMsg { step, t: step as f64 * 0.01, id, alive: 1, eta: [0.0; 6], nu: [0.0; 6], eta_dot: [0.0; 6] }
}

/// A tiny xorshift: random gaps between spurious wake-ups, reproducible.
fn next(x: &mut u64) -> u64 {
    *x ^= *x << 13;
    *x ^= *x >> 7;
    *x ^= *x << 17;
    *x
}

fn torture(wakeup: Wakeup) {
    let _s = serial();
    let run = RunId::generate();
    let cfg = run.config().expect("config");
    let n = PEERS as usize;
    let started = Instant::now();
    {
        let node = ipc::create_node(&cfg, Role::Physics).expect("node");
        let service = ipc::open_fleet_state(&node, n).expect("state");
        let fleet = ipc::create_slice_publisher(&node, &service, ipc::fleet_len(n), ipc::RECLAIM_TIMEOUT).expect("pub");
        let lockstep = ipc::PhysicsLockstep::new(&node, n, WakeupConfig::blocking(wakeup)).expect("lockstep");

        // The noise: wake-ups with nothing behind them, both directions, every 0–255 µs.
        let quit = Arc::new(AtomicBool::new(false));
        let noise = {
            let (cfg, quit) = (cfg.clone(), quit.clone());
            thread::spawn(move || -> u64 {
                let node = ipc::create_node(&cfg, Role::Monitor).expect("noise node");
                let waker = ipc::SpuriousWaker::new(&node, n, wakeup).expect("waker");
                let (mut x, mut pokes) = (0x9e37_79b9_7f4a_7c15u64, 0);
                while !quit.load(Ordering::Relaxed) {
                    thread::sleep(Duration::from_micros(next(&mut x) % 256));
                    waker.poke().expect("poke");
                    pokes += 1;
                }
                pokes
            })
        };

        let mut peers: Vec<Option<Reaped>> = (1..=PEERS).map(|id| Some(spawn_peer(&run, id, wakeup, None))).collect();
        let mut pending: Vec<u32> = (1..=PEERS).collect();
        let hellos = lockstep
            .wait_step_done(ipc::HELLO_STEP, &mut pending, Instant::now() + Duration::from_secs(30), |_| {})
            .expect("hellos");
        assert!(hellos, "no hello from {pending:?}");

        let mut alive = [true; PEERS as usize];
        // The last step each peer reported: a second report of a step is a doubled step.
        let mut last: Vec<Option<u64>> = vec![None; n];
        let mut detection = None;
        let mut stop_waits = 0;
        // Deadlines passed at steps without a fault: lost wake-ups (or a very busy machine).
        let mut missed = 0;
        for k in 0..STEPS {
            assert!(started.elapsed() < RUN_LIMIT, "{}: only {k} steps in {RUN_LIMIT:?}", wakeup.name());
            if k == KILL_AT {
                // Peer 1 answered k - 1 and waits for k's announcement.
                let p = peers[0].as_ref().expect("peer 1");
                signal(p, libc::SIGKILL);
                detection = Some(Instant::now());
                await_state(p, 'Z');
            }
            if k == RESTART_AT {
                peers[0] = Some(spawn_peer(&run, 1, wakeup, Some(k)));
                let mut pending = vec![1];
                let ok = lockstep
                    .wait_step_done(ipc::HELLO_STEP, &mut pending, Instant::now() + Duration::from_secs(30), |_| {})
                    .expect("hello of the restart");
                assert!(ok, "the restarted peer never said hello");
                alive[0] = true;
                last[0] = None;
            }
            if k == STOP_AT {
                let p = peers[1].as_ref().expect("peer 2");
                signal(p, libc::SIGSTOP);
                await_state(p, 'T');
            }
            let states: Vec<ipc::StateMsg> = (0..=PEERS).map(|id| state(k, id)).collect();
            ipc::publish_slice(&fleet, &states).expect("publish");
            lockstep.announce().expect("announce");
            pending.clear();
            pending.extend((1..=PEERS).filter(|id| alive[*id as usize - 1]));
            let step_start = Instant::now();
            let mut doubled = None;
            loop {
                let mut note = |m: &ipc::StepDoneMsg| {
                    if m.is_hello() {
                        return;
                    }
                    let i = m.id as usize - 1;
                    if last[i].is_some_and(|l| m.step <= l) {
                        doubled = Some((m.id, m.step));
                    }
                    last[i] = Some(m.step);
                };
                let done =
                    lockstep.wait_step_done(k, &mut pending, Instant::now() + DEADLINE, &mut note).expect("wait");
                assert_eq!(doubled, None, "{}: a step-done came twice", wakeup.name());
                if done {
                    break;
                }
                if k != KILL_AT && k != STOP_AT {
                    missed += 1;
                }
                assert!(step_start.elapsed() < HANG, "{}: step {k} hangs, missing {pending:?}", wakeup.name());
                for id in pending.clone() {
                    match ipc::node_alive(&cfg, &Role::Follower(id).node_name()).expect("liveness") {
                        // Alive but silent: the stopped one, continued now (any other is slow,
                        // on a busy machine: waited for, up to `HANG`).
                        Some(true) if (id, k) == (2, STOP_AT) => {
                            stop_waits += 1;
                            signal(peers[1].as_ref().expect("peer 2"), libc::SIGCONT);
                        }
                        Some(true) => {}
                        _ => {
                            assert_eq!((id, k), (1, KILL_AT), "{}: peer {id} died at step {k}", wakeup.name());
                            let ms = detection.take().expect("killed").elapsed().as_secs_f64() * 1e3;
                            assert!(ms < 500.0, "{}: the kill was detected after {ms} ms", wakeup.name());
                            alive[0] = false;
                            pending.retain(|p| *p != 1);
                            let _ = ipc::cleanup_dead_nodes(&cfg);
                            if let Some(mut p) = peers[0].take() {
                                let _ = p.0.wait();
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(stop_waits, 1, "the stopped peer was waited for past one deadline");
        assert!(missed <= LATE_TOLERATED, "{}: {missed} deadlines passed without a fault", wakeup.name());
        assert!(detection.is_none(), "the kill was never detected");
        quit.store(true, Ordering::Relaxed);
        let pokes = noise.join().expect("noise thread");
        assert!(pokes > 1000, "only {pokes} spurious wake-ups");
        // Dropping the lockstep tells the peers the physics is gone; they end with status 0
        // unless they saw a step out of order.
        drop(lockstep);
        for (i, p) in peers.iter_mut().enumerate() {
            let p = p.as_mut().expect("peer");
            let until = Instant::now() + Duration::from_secs(10);
            let status = loop {
                if let Some(s) = p.0.try_wait().expect("wait") {
                    break s;
                }
                assert!(Instant::now() < until, "peer {} did not end", i + 1);
                thread::sleep(Duration::from_millis(5));
            };
            // 2: a step lost; 3: more than LATE_TOLERATED steps found only after a timeout.
            assert!(status.success(), "{}: peer {}: {status}", wakeup.name(), i + 1);
        }
        eprintln!("{}: {STEPS} steps, {pokes} spurious wake-ups, in {:?}", wakeup.name(), started.elapsed());
    }
    let _ = ipc::cleanup_dead_nodes(&cfg);
    ipc::remove_run_files(run.prefix()).expect("remove");
    assert_eq!(ipc::run_files(run.prefix()).expect("list"), Vec::<std::path::PathBuf>::new());
}

/// The peer side: answers every step it sees, checking that each is the one after the last.
/// Only acts when re-executed by [`torture`].
#[test]
fn torture_peer() {
    let Ok(spec) = std::env::var(PEER_ENV) else {
        return;
    };
    let parts: Vec<&str> = spec.split(',').collect();
    let cfg = ipc::config_for(parts[0]).expect("config");
    let id: u32 = parts[1].parse().expect("id");
    let wakeup = Wakeup::ALL.into_iter().find(|w| w.name() == parts[2]).expect("mechanism");
    let restart_at: Option<u64> = parts.get(3).map(|k| k.parse().expect("restart step"));
    let node = ipc::create_node(&cfg, Role::Follower(id)).expect("node");
    let service = ipc::open_fleet_state(&node, PEERS as usize).expect("state");
    let sub = ipc::create_subscriber(&node, &service, ipc::RECLAIM_TIMEOUT).expect("sub");
    let mut fleet = vec![ipc::StateMsg::default(); ipc::fleet_len(PEERS as usize)];
    let lockstep =
        ipc::FollowerLockstep::new(&node, id, PEERS as usize, WakeupConfig::blocking(wakeup)).expect("lockstep");
    println!("{PEER_READY}");
    let mut last: Option<u64> = None;
    let mut heard = Instant::now();
    // Steps found after a wait that timed out: a lost wake-up (the state was there, nobody woke
    // us), up to the rare step announced just as the timeout expired.
    let mut late = 0;
    loop {
        if last.is_none() {
            lockstep.hello(0).expect("hello");
        }
        let waited = Instant::now();
        let wake = match lockstep.wait_ready(ipc::HELLO_RESEND) {
            Err(ipc::IpcError::Interrupted) => continue,
            other => other.expect("wait"),
        };
        if wake.physics_gone {
            eprintln!("peer {id} ({}): {late} steps found only after a timeout", wakeup.name());
            if late > LATE_TOLERATED {
                std::process::exit(3);
            }
            return;
        }
        if !ipc::receive_latest_slice(&sub, &mut fleet).expect("receive") {
            continue;
        }
        let s = fleet[id as usize];
        if restart_at.is_some_and(|k| s.step < k) || Some(s.step) == last {
            // History from before the restart, or nothing new (a spurious wake-up).
            assert!(heard.elapsed() < PEER_SILENCE, "peer {id}: silence");
            continue;
        }
        let expected = last.map_or(restart_at.unwrap_or(0), |l| l + 1);
        if s.step != expected {
            eprintln!("peer {id}: step {} after {last:?}: a step was lost", s.step);
            std::process::exit(2);
        }
        heard = Instant::now();
        // Timed out by the clock, not just woken with nothing to say (a wake-up that raced
        // with a spurious one can come back empty, early: that is no loss).
        if last.is_some() && wake.timed_out() && waited.elapsed() >= ipc::HELLO_RESEND {
            late += 1;
        }
        last = Some(s.step);
        lockstep.done(s.step, 0).expect("done");
    }
}
