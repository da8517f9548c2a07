//! The lockstep exchange of the multi-process runtime over two transports, in real processes:
//! iceoryx2 zero-copy publish-subscribe with Event wake-ups (the `muv::ipc` layer `muv run`
//! uses) against Unix domain sockets (`std::os::unix::net`, blocking reads).
//!
//!     cargo bench --bench transport
//!     cargo bench --bench transport -- --reps 5 --followers 4,16 --steps 5000,2000
//!
//! Per step, one "physics" process (this one) sends the states of the step to N peer
//! processes (this executable re-executed with `MUV_BENCH_ROLE=peer`), each peer reads its own
//! state and one neighbour's (a ring: peer i reads i and i mod N + 1), answers with a 144 B
//! command ([`ThrustMsg`]) and a step-done, and the physics waits for all of them:
//!
//! * `iceoryx2`: the physics writes N+1 [`StateMsg`] (168 B) into shared memory once
//!   (loan, write, send), wakes every peer with one `step-ready` Event, and blocks in
//!   [`PhysicsLockstep::wait_step_done`]; a peer blocks in [`FollowerLockstep::wait_ready`],
//!   reads the two samples in place, publishes its command and its step-done and notifies.
//! * `uds`: one stream socket per peer (connected to a listening socket file in `/tmp`); the
//!   physics writes each peer its two states (336 B, one `write`), then reads every peer's reply
//!   (command + step-done, 160 B, blocking `read`); a peer blocks in `read`.
//!
//! Printed per run and as medians over the repetitions: the round trip of a step (first state
//! sent → last step-done received) p50/p99/mean, steps/s, context switches per step of the
//! physics and of all peers together (`getrusage(RUSAGE_SELF)` in each process, voluntary +
//! involuntary, counted over the measured steps only), CPU time per step of all processes, and
//! the share of the two CPUs that other programs used meanwhile (`bg %`, from `/proc/stat`).
//! Unknown arguments (cargo passes `--bench`) are ignored. Every run ends by itself: all waits
//! have deadlines, peers give up when the physics is gone, and the physics kills and reaps its
//! own children on any error; the iceoryx2 files of each run and the socket file are removed.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use muv::ipc::{self, FollowerLockstep, PhysicsLockstep, Role, RunId, StateMsg, StepDoneMsg, ThrustMsg};

const ROLE_ENV: &str = "MUV_BENCH_ROLE";
/// Steps before the measured ones (page faults, first wake-ups, caches).
const WARMUP: u64 = 200;
/// A step that takes longer than this means something is broken: the run is abandoned.
const STEP_DEADLINE: Duration = Duration::from_secs(5);
/// Start-up (spawning the peers and connecting them) must finish within this.
const START_DEADLINE: Duration = Duration::from_secs(30);
/// A peer that hears nothing for this long exits.
const PEER_SILENCE: Duration = Duration::from_secs(10);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Iceoryx2,
    Uds,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Uds => "uds",
        }
    }
    fn parse(s: &str) -> Result<Self> {
        match s {
            "iceoryx2" | "iox2" => Ok(Transport::Iceoryx2),
            "uds" | "unix" => Ok(Transport::Uds),
            _ => bail!("unknown transport {s:?} (iceoryx2, uds)"),
        }
    }
}

struct Options {
    followers: Vec<usize>,
    steps: Vec<u64>,
    reps: usize,
    transports: Vec<Transport>,
}

fn parse_options() -> Result<Options> {
    let mut o = Options {
        followers: vec![4, 16],
        steps: vec![5000, 2000],
        reps: 5,
        transports: vec![Transport::Iceoryx2, Transport::Uds],
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--followers" | "-n" => o.followers = value()?.split(',').map(str::parse).collect::<Result<_, _>>()?,
            "--steps" | "-s" => o.steps = value()?.split(',').map(str::parse).collect::<Result<_, _>>()?,
            "--reps" | "-r" => o.reps = value()?.parse()?,
            "--transport" => o.transports = value()?.split(',').map(Transport::parse).collect::<Result<_>>()?,
            // cargo bench passes --bench (and a filter may follow): not ours, ignored.
            _ => {}
        }
    }
    if o.steps.len() == 1 {
        o.steps = vec![o.steps[0]; o.followers.len()];
    }
    if o.steps.len() != o.followers.len() {
        bail!("--steps takes one value, or one per --followers value");
    }
    if o.followers.iter().any(|&n| n == 0 || n > 256) || o.reps == 0 {
        bail!("followers must be 1..=256 and reps ≥ 1");
    }
    Ok(o)
}

fn main() -> Result<()> {
    // As the runtime does: iceoryx2's warnings (e.g. that no config file was found) off,
    // unless IOX2_LOG_LEVEL asks for them.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    if std::env::var(ROLE_ENV).as_deref() == Ok("peer") {
        return peer_main();
    }
    let o = parse_options()?;
    println!(
        "lockstep exchange, physics + N peer processes; {} repetitions, {WARMUP} warm-up steps not counted; \
         {} CPUs, load average at start {}",
        o.reps,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        loadavg()
    );
    println!("{}", header());
    let mut results: Vec<(Transport, usize, Stats)> = Vec::new();
    // Interleaved (rep, N, transport), so a change of background load hits both transports.
    for rep in 0..o.reps {
        for (&n, &steps) in o.followers.iter().zip(&o.steps) {
            for &t in &o.transports {
                let s = match t {
                    Transport::Iceoryx2 => run_iceoryx2(n, steps),
                    Transport::Uds => run_uds(n, steps),
                }
                .with_context(|| format!("{} with {n} peers, repetition {}", t.name(), rep + 1))?;
                println!("{}", row(&format!("{} N={n} #{}", t.name(), rep + 1), steps, &s));
                results.push((t, n, s));
            }
        }
    }
    println!("\nmedian over the {} repetitions:", o.reps);
    println!("{}", header());
    for (&n, &steps) in o.followers.iter().zip(&o.steps) {
        let mut medians = Vec::new();
        for &t in &o.transports {
            let runs: Vec<&Stats> = results.iter().filter(|r| r.0 == t && r.1 == n).map(|r| &r.2).collect();
            let m = median(&runs);
            println!("{}", row(&format!("{} N={n}", t.name()), steps, &m));
            medians.push(m);
        }
        if let [a, b] = &medians[..] {
            println!(
                "  -> N={n}: {} / {}: p50 x{:.2}, p99 x{:.2}, steps/s x{:.2}, CPU x{:.2}",
                o.transports[1].name(),
                o.transports[0].name(),
                b.p50 / a.p50,
                b.p99 / a.p99,
                b.steps_per_s / a.steps_per_s,
                b.cpu_us / a.cpu_us
            );
        }
    }
    println!("load average at end {}", loadavg());
    Ok(())
}

fn header() -> String {
    format!(
        "{:<18} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>5}",
        "run", "steps", "p50 µs", "p99 µs", "mean µs", "steps/s", "cs phys", "cs peers", "CPU µs", "bg %"
    ) + "\n(cs: context switches per step, voluntary + involuntary; CPU: µs of CPU per step, all processes)"
}

fn row(label: &str, steps: u64, s: &Stats) -> String {
    format!(
        "{:<18} {:>6} {:>8.1} {:>8.1} {:>8.1} {:>8.0} {:>8.2} {:>8.2} {:>8.1} {:>5.0}",
        label, steps, s.p50, s.p99, s.mean, s.steps_per_s, s.cs_physics, s.cs_peers, s.cpu_us, s.background
    )
}

/// What one run measured, per measured step.
#[derive(Debug, Clone, Copy)]
struct Stats {
    p50: f64,
    p99: f64,
    mean: f64,
    steps_per_s: f64,
    cs_physics: f64,
    cs_peers: f64,
    cpu_us: f64,
    background: f64,
}

fn median(runs: &[&Stats]) -> Stats {
    let med = |f: fn(&Stats) -> f64| {
        let mut v: Vec<f64> = runs.iter().map(|r| f(r)).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Stats {
        p50: med(|s| s.p50),
        p99: med(|s| s.p99),
        mean: med(|s| s.mean),
        steps_per_s: med(|s| s.steps_per_s),
        cs_physics: med(|s| s.cs_physics),
        cs_peers: med(|s| s.cs_peers),
        cpu_us: med(|s| s.cpu_us),
        background: med(|s| s.background),
    }
}

// ---------------------------------------------------------------------------------------------
// Accounting
// ---------------------------------------------------------------------------------------------

/// (context switches voluntary + involuntary, CPU ns) of this process, all threads.
fn usage() -> (u64, u64) {
    // SAFETY: getrusage only writes the struct it is given.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let cs = (ru.ru_nvcsw + ru.ru_nivcsw) as u64;
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    (cs, ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
}

/// (busy, total) jiffies of all CPUs.
fn cpu_jiffies() -> (u64, u64) {
    let stat = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let v: Vec<u64> =
        stat.lines().next().unwrap_or("").split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
    let total: u64 = v.iter().sum();
    let idle = v.get(3).copied().unwrap_or(0) + v.get(4).copied().unwrap_or(0);
    (total.saturating_sub(idle), total)
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default()
}

/// The physics' measurement window: from the first measured step to the end.
struct Window {
    wall0: Instant,
    usage0: (u64, u64),
    jiffies0: (u64, u64),
}

impl Window {
    fn start() -> Self {
        Self { wall0: Instant::now(), usage0: usage(), jiffies0: cpu_jiffies() }
    }

    /// Closes the window; `peers` are the (context switches, CPU ns) the peers reported.
    fn finish(self, mut round_trips: Vec<u64>, peers: (u64, u64)) -> Stats {
        let wall = self.wall0.elapsed();
        let usage1 = usage();
        let jiffies1 = cpu_jiffies();
        let steps = round_trips.len() as f64;
        round_trips.sort_unstable();
        let pct = |p: f64| round_trips[((round_trips.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
        let physics_cpu = usage1.1 - self.usage0.1;
        let ours_s = (physics_cpu + peers.1) as f64 * 1e-9;
        // Jiffies are 10 ms: coarse, but enough to tell a quiet run from one beside a compiler.
        let busy_s = (jiffies1.0 - self.jiffies0.0) as f64 / 100.0;
        let total_s = (jiffies1.1 - self.jiffies0.1) as f64 / 100.0;
        Stats {
            p50: pct(0.5),
            p99: pct(0.99),
            mean: round_trips.iter().sum::<u64>() as f64 / steps / 1e3,
            steps_per_s: steps / wall.as_secs_f64(),
            cs_physics: (usage1.0 - self.usage0.0) as f64 / steps,
            cs_peers: peers.0 as f64 / steps,
            cpu_us: (physics_cpu + peers.1) as f64 / steps / 1e3,
            background: if total_s > 0.0 { (100.0 * (busy_s - ours_s) / total_s).clamp(0.0, 100.0) } else { 0.0 },
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Peers: spawning, reaping
// ---------------------------------------------------------------------------------------------

/// Our own children: killed and reaped whatever happens (by their handle, nobody else's).
struct Peers(Vec<Child>);

impl Drop for Peers {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Peers {
    fn spawn(transport: Transport, n: usize, total: u64, endpoint: &str) -> Result<Self> {
        let exe = std::env::current_exe()?;
        let mut peers = Peers(Vec::new());
        for id in 1..=n {
            let child = Command::new(&exe)
                .env(ROLE_ENV, "peer")
                .env("MUV_BENCH_TRANSPORT", transport.name())
                .env("MUV_BENCH_ID", id.to_string())
                .env("MUV_BENCH_N", n.to_string())
                .env("MUV_BENCH_TOTAL", total.to_string())
                .env("MUV_BENCH_ENDPOINT", endpoint)
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .spawn()
                .context("spawn a peer")?;
            peers.0.push(child);
        }
        Ok(peers)
    }

    /// Waits for every peer to exit and sums what they report over the measured steps.
    fn collect(mut self) -> Result<(u64, u64)> {
        let (mut cs, mut cpu) = (0u64, 0u64);
        for c in &mut self.0 {
            let stdout = c.stdout.take().context("peer stdout")?;
            for line in BufReader::new(stdout).lines() {
                let line = line?;
                if let Some(rest) = line.strip_prefix("usage ") {
                    let v: Vec<u64> = rest.split_whitespace().map(str::parse).collect::<Result<_, _>>()?;
                    cs += v[0];
                    cpu += v[1];
                }
            }
            let status = c.wait()?;
            if !status.success() {
                bail!("a peer failed: {status}");
            }
        }
        self.0.clear();
        Ok((cs, cpu))
    }
}

fn env_u64(name: &str) -> Result<u64> {
    std::env::var(name)
        .with_context(|| format!("{name} not set"))?
        .parse()
        .with_context(|| format!("{name} is not a number"))
}

fn peer_main() -> Result<()> {
    let id = env_u64("MUV_BENCH_ID")? as u32;
    let n = env_u64("MUV_BENCH_N")? as usize;
    let total = env_u64("MUV_BENCH_TOTAL")?;
    let endpoint = std::env::var("MUV_BENCH_ENDPOINT")?;
    let (cs, cpu) = match Transport::parse(&std::env::var("MUV_BENCH_TRANSPORT")?)? {
        Transport::Iceoryx2 => peer_iceoryx2(id, n, total, &endpoint)?,
        Transport::Uds => peer_uds(id, n, total, &endpoint)?,
    };
    println!("usage {cs} {cpu}");
    Ok(())
}

fn state(step: u64, id: u32) -> StateMsg {
    let f = step as f64;
    StateMsg { step, t: f * 0.01, id, alive: 1, eta: [f; 6], nu: [0.5; 6], eta_dot: [0.25; 6] }
}

/// The peer's "controller": touches both states it read, so they are really read.
fn command(step: u64, id: u32, own: &StateMsg, other: &StateMsg) -> ThrustMsg {
    let mut tau = [0.0; 6];
    for (i, t) in tau.iter_mut().enumerate() {
        *t = own.eta[i] - other.eta[i] + own.nu[i] - other.eta_dot[i];
    }
    ThrustMsg::new(step, own.t, id, step + 1, tau, [own.eta[0]; 8])
}

// ---------------------------------------------------------------------------------------------
// iceoryx2
// ---------------------------------------------------------------------------------------------

/// Removes the run's iceoryx2 files at the end, also on error.
struct RunFiles(RunId);

impl Drop for RunFiles {
    fn drop(&mut self) {
        if let Err(e) = ipc::remove_run_files(self.0.prefix()) {
            eprintln!("cleanup of {}: {e}", self.0);
        }
    }
}

fn run_iceoryx2(n: usize, steps: u64) -> Result<Stats> {
    let run = RunId::generate();
    let _files = RunFiles(run.clone());
    let total = WARMUP + steps;
    let peers_cpu;
    let stats;
    {
        let cfg = run.config()?;
        let node = ipc::create_node(&cfg, Role::Physics)?;
        let mut state_services = Vec::new();
        let mut state_pubs = Vec::new();
        for v in 0..=n as u32 {
            let s = ipc::open_state(&node, v, n)?;
            state_pubs.push(ipc::create_publisher(&node, &s, ipc::RECLAIM_TIMEOUT)?);
            state_services.push(s);
        }
        let mut thrust_services = Vec::new();
        let mut thrust_subs = Vec::new();
        for v in 1..=n as u32 {
            let s = ipc::open_thrust(&node, v, n)?;
            thrust_subs.push(ipc::create_subscriber(&node, &s, ipc::RECLAIM_TIMEOUT)?);
            thrust_services.push(s);
        }
        let lockstep = PhysicsLockstep::new(&node, n)?;
        let peers = Peers::spawn(Transport::Iceoryx2, n, total, run.prefix())?;

        let mut pending: Vec<u32> = (1..=n as u32).collect();
        if !lockstep.wait_step_done(ipc::HELLO_STEP, &mut pending, Instant::now() + START_DEADLINE, |_| {})? {
            bail!("peers {pending:?} never said hello");
        }
        let mut round_trips = Vec::with_capacity(steps as usize);
        let mut window = Window::start();
        let mut commands = 0u64;
        let mut check = 0.0;
        for step in 0..total {
            if step == WARMUP {
                window = Window::start();
            }
            let t0 = Instant::now();
            for (v, p) in state_pubs.iter().enumerate() {
                ipc::publish(p, state(step, v as u32))?;
            }
            lockstep.announce()?;
            pending.clear();
            pending.extend(1..=n as u32);
            if !lockstep.wait_step_done(step, &mut pending, t0 + STEP_DEADLINE, |_| {})? {
                bail!("step {step}: peers {pending:?} missed the deadline");
            }
            let rt = t0.elapsed();
            for s in &thrust_subs {
                while let Some(m) = s.receive()? {
                    commands += u64::from(m.step == step);
                    check += m.tau[0];
                }
            }
            if step >= WARMUP {
                round_trips.push(rt.as_nanos() as u64);
            }
        }
        let physics_window = window;
        // The peers exit after the last step; their usage comes on stdout.
        peers_cpu = peers.collect()?;
        if commands != n as u64 * total {
            bail!("{commands} commands received, {} sent", n as u64 * total);
        }
        std::hint::black_box(check);
        stats = physics_window.finish(round_trips, peers_cpu);
        drop(lockstep);
        drop(thrust_subs);
        drop(state_pubs);
        drop(thrust_services);
        drop(state_services);
        drop(node);
    }
    Ok(stats)
}

fn peer_iceoryx2(id: u32, n: usize, total: u64, prefix: &str) -> Result<(u64, u64)> {
    let run = RunId::parse(prefix)?;
    let cfg = run.config()?;
    let node = ipc::create_node(&cfg, Role::Follower(id))?;
    let neighbour = id % n as u32 + 1;
    let own_service = ipc::open_state(&node, id, n)?;
    let other_service = ipc::open_state(&node, neighbour, n)?;
    let own_sub = ipc::create_subscriber(&node, &own_service, ipc::RECLAIM_TIMEOUT)?;
    let other_sub = ipc::create_subscriber(&node, &other_service, ipc::RECLAIM_TIMEOUT)?;
    let thrust_service = ipc::open_thrust(&node, id, n)?;
    let thrust = ipc::create_publisher(&node, &thrust_service, ipc::RECLAIM_TIMEOUT)?;
    let lockstep = FollowerLockstep::new(&node, id, n)?;

    let mut last: Option<u64> = None;
    let mut usage0 = usage();
    let mut heard = Instant::now();
    loop {
        if last.is_none() {
            lockstep.hello(0)?;
        }
        let wake = lockstep.wait_ready(ipc::HELLO_RESEND)?;
        if wake.physics_gone {
            bail!("peer {id}: physics gone");
        }
        let Some(own) = ipc::receive_latest(&own_sub)? else {
            if heard.elapsed() > PEER_SILENCE {
                bail!("peer {id}: physics silent");
            }
            continue;
        };
        if Some(own.step) == last {
            continue;
        }
        heard = Instant::now();
        let k = own.step;
        if k == WARMUP {
            usage0 = usage();
        }
        // The neighbour's sample of step k is published before the wake-up, like our own.
        let other = ipc::receive_latest(&other_sub)?.unwrap_or(own);
        ipc::publish(&thrust, command(k, id, &own, &other))?;
        lockstep.done(k, (k + 1) as u32)?;
        last = Some(k);
        if k + 1 == total {
            break;
        }
    }
    let usage1 = usage();
    Ok((usage1.0 - usage0.0, usage1.1 - usage0.1))
}

// ---------------------------------------------------------------------------------------------
// Unix domain sockets
// ---------------------------------------------------------------------------------------------

const STATE_BYTES: usize = StateMsg::SIZE;
const REPLY_BYTES: usize = ThrustMsg::SIZE + StepDoneMsg::SIZE;

/// The bytes of a plain-old-data payload (`repr(C)`, no padding: asserted in `muv::ipc`).
fn bytes_of<T: Copy>(v: &T) -> &[u8] {
    // SAFETY: T is one of the payloads, repr(C) without padding bytes, so every byte is
    // initialised; the slice lives as long as the borrow.
    unsafe { std::slice::from_raw_parts((v as *const T).cast::<u8>(), std::mem::size_of::<T>()) }
}

/// A payload read back from its bytes.
fn from_bytes<T: Copy>(b: &[u8]) -> T {
    assert_eq!(b.len(), std::mem::size_of::<T>());
    // SAFETY: the payloads consist of integers and floats only, for which every bit pattern is
    // valid; read_unaligned copes with the buffer's alignment.
    unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<T>()) }
}

/// Removes the socket file at the end, also on error.
struct SocketFile(PathBuf);

impl Drop for SocketFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn run_uds(n: usize, steps: u64) -> Result<Stats> {
    let path = std::env::temp_dir().join(format!("muv-bench-{}-{}.sock", std::process::id(), RunId::generate().name()));
    let _file = SocketFile(path.clone());
    let listener = UnixListener::bind(&path).with_context(|| format!("bind {}", path.display()))?;
    let total = WARMUP + steps;
    let peers = Peers::spawn(Transport::Uds, n, total, path.to_str().context("socket path")?)?;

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

fn peer_uds(id: u32, _n: usize, total: u64, path: &str) -> Result<(u64, u64)> {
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
    for k in 0..total {
        if k == WARMUP {
            usage0 = usage();
        }
        s.read_exact(&mut input).with_context(|| format!("peer {id}: read step {k}"))?;
        let own: StateMsg = from_bytes(&input[..STATE_BYTES]);
        let other: StateMsg = from_bytes(&input[STATE_BYTES..]);
        if own.step != k || own.id != id {
            bail!("peer {id}: expected step {k}, got step {} of vehicle {}", own.step, own.id);
        }
        let cmd = command(k, id, &own, &other);
        let done = StepDoneMsg::new(k, id, (k + 1) as u32);
        reply[..ThrustMsg::SIZE].copy_from_slice(bytes_of(&cmd));
        reply[ThrustMsg::SIZE..].copy_from_slice(bytes_of(&done));
        s.write_all(&reply).with_context(|| format!("peer {id}: write step {k}"))?;
    }
    let usage1 = usage();
    Ok((usage1.0 - usage0.0, usage1.1 - usage0.1))
}
