//! The exchange over Unix domain stream sockets: one socket per peer, blocking reads, the
//! payloads copied as bytes ([`plain`](super::plain)).

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use muv::ipc::{RunId, StateMsg, StepDoneMsg, ThrustMsg};

use super::plain::{bytes_of, from_bytes};
use super::{
    Options, PEER_SILENCE, PeerEnv, Peers, START_DEADLINE, STEP_DEADLINE, Stats, Transport, WARMUP, Window, command,
    state, usage,
};

const STATE_BYTES: usize = StateMsg::SIZE;
const REPLY_BYTES: usize = ThrustMsg::SIZE + StepDoneMsg::SIZE;

/// Removes the socket file at the end, also on error.
struct SocketFile(PathBuf);

impl Drop for SocketFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The physics' side of one run with `n` peers and `steps` measured steps.
pub(super) fn run(o: &Options, n: usize, steps: u64) -> Result<Stats> {
    let path = std::env::temp_dir().join(format!("muv-bench-{}-{}.sock", std::process::id(), RunId::generate().name()));
    let _file = SocketFile(path.clone());
    let listener = UnixListener::bind(&path).with_context(|| format!("bind {}", path.display()))?;
    let total = WARMUP + steps;
    let mut peers = Peers(Vec::new());
    peers.spawn_all(&PeerEnv {
        transport: Transport::Uds,
        id: 0,
        n,
        total,
        endpoint: path.to_str().context("socket path")?.to_owned(),
        work: o.work,
        cpu: o.pin.cpus().map(|c| c.1),
        monitor: o.monitor,
    })?;

    // Accept the N peers; each says its id first. Non-blocking accept so start-up has a deadline.
    listener.set_nonblocking(true)?;
    let mut socks: Vec<Option<UnixStream>> = (0..n).map(|_| None).collect();
    let start_deadline = Instant::now() + START_DEADLINE;
    let mut connected = 0;
    while connected < n {
        match listener.accept() {
            Ok((mut s, _)) => {
                s.set_nonblocking(false)?;
                s.set_read_timeout(Some(STEP_DEADLINE))?;
                s.set_write_timeout(Some(STEP_DEADLINE))?;
                let mut idb = [0u8; 4];
                s.read_exact(&mut idb)?;
                let id = u32::from_le_bytes(idb) as usize;
                if id == 0 || id > n || socks[id - 1].is_some() {
                    bail!("bad peer id {id}");
                }
                socks[id - 1] = Some(s);
                connected += 1;
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if Instant::now() > start_deadline {
                    bail!("only {connected} of {n} peers connected");
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(e.into()),
        }
    }
    drop(listener);
    let mut socks: Vec<UnixStream> = socks.into_iter().map(|s| s.expect("all connected")).collect();

    let mut round_trips = Vec::with_capacity(steps as usize);
    let mut window = Window::start();
    let mut out = vec![0u8; 2 * STATE_BYTES];
    let mut reply = [0u8; REPLY_BYTES];
    let mut check = 0.0;
    for step in 0..total {
        if step == WARMUP {
            window = Window::start();
        }
        let t0 = Instant::now();
        // The states of the step (the physics computes them once, N+1 of them) ...
        let states: Vec<StateMsg> = (0..=n as u32).map(|v| state(step, v)).collect();
        // ... and every peer gets its own and its neighbour's, in one write.
        for (i, s) in socks.iter_mut().enumerate() {
            let id = i + 1;
            let neighbour = id % n + 1;
            out[..STATE_BYTES].copy_from_slice(bytes_of(&states[id]));
            out[STATE_BYTES..].copy_from_slice(bytes_of(&states[neighbour]));
            s.write_all(&out).with_context(|| format!("step {step}: write to peer {id}"))?;
        }
        for (i, s) in socks.iter_mut().enumerate() {
            s.read_exact(&mut reply).with_context(|| format!("step {step}: read from peer {}", i + 1))?;
            let cmd: ThrustMsg = from_bytes(&reply[..ThrustMsg::SIZE]);
            let done: StepDoneMsg = from_bytes(&reply[ThrustMsg::SIZE..]);
            if done.step != step || cmd.step != step || done.id as usize != i + 1 {
                bail!("step {step}: peer {} answered step {} (id {})", i + 1, done.step, done.id);
            }
            check += cmd.tau[0];
        }
        let rt = t0.elapsed();
        if step >= WARMUP {
            round_trips.push(rt.as_nanos() as u64);
        }
    }
    let physics_window = window;
    // End of run: closing the sockets tells the peers (they also stop after the last step).
    drop(socks);
    let peers_usage = peers.collect()?;
    std::hint::black_box(check);
    Ok(physics_window.finish(round_trips, peers_usage))
}

/// A peer: connects, then answers every step; returns its (context switches, CPU ns) over the
/// measured steps.
pub(super) fn peer(env: &PeerEnv) -> Result<(u64, u64)> {
    let (id, path) = (env.id, &env.endpoint);
    let deadline = Instant::now() + START_DEADLINE;
    let mut s = loop {
        match UnixStream::connect(path) {
            Ok(s) => break s,
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => return Err(e).with_context(|| format!("peer {id}: connect {path}")),
        }
    };
    s.set_read_timeout(Some(PEER_SILENCE))?;
    s.set_write_timeout(Some(PEER_SILENCE))?;
    s.write_all(&id.to_le_bytes())?;
    let mut input = [0u8; 2 * STATE_BYTES];
    let mut reply = [0u8; REPLY_BYTES];
    let mut usage0 = usage();
    for k in 0..env.total {
        if k == WARMUP {
            usage0 = usage();
        }
        s.read_exact(&mut input).with_context(|| format!("peer {id}: read step {k}"))?;
        let own: StateMsg = from_bytes(&input[..STATE_BYTES]);
        let other: StateMsg = from_bytes(&input[STATE_BYTES..]);
        if own.step != k || own.id != id {
            bail!("peer {id}: expected step {k}, got step {} of vehicle {}", own.step, own.id);
        }
        let cmd = command(k, id, k + 1, &own, &other, env.work.ns);
        let done = StepDoneMsg::new(k, id, (k + 1) as u32);
        reply[..ThrustMsg::SIZE].copy_from_slice(bytes_of(&cmd));
        reply[ThrustMsg::SIZE..].copy_from_slice(bytes_of(&done));
        s.write_all(&reply).with_context(|| format!("peer {id}: write step {k}"))?;
    }
    let usage1 = usage();
    Ok((usage1.0 - usage0.0, usage1.1 - usage0.1))
}
