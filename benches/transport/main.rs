//! The lockstep exchange of the multi-process runtime, in real processes, over several
//! transports and wake-up designs: iceoryx2 zero-copy publish-subscribe with Event wake-ups
//! (the `muv::ipc` layer `muv run` uses, and four alternatives to its wake-up) against Unix
//! domain sockets (`std::os::unix::net`, blocking reads).
//!
//!     cargo bench --bench transport                                      # futex, iceoryx2, uds; N = 4 and 16
//!     cargo bench --bench transport -- --followers 4,16,64 --steps 5000,2000,500   # BENCHMARKS.md §4.4
//!     cargo bench --bench transport -- --reps 5 --followers 4,16 --steps 5000,2000
//!     cargo bench --bench transport -- --transport all --followers 4 --steps 5000 \
//!         --work-ns 2000 --command-every 10 --reps 6                     # the wake-up designs
//!
//! Per step, one "physics" process (this one) sends the states of the step to N peer
//! processes (this executable re-executed with `MUV_BENCH_ROLE=peer`), each peer reads its own
//! state and one neighbour's (a ring: peer i reads i and i mod N + 1), spins `--work-ns` ns
//! (a stand-in for its numerics, 0 by default), answers with a 144 B command ([`ThrustMsg`])
//! every `--command-every` steps and with a step-done every step, and the physics waits for
//! all of them. `--transport` (comma-separated, or `all`; default `iceoryx2,uds`):
//!
//! * `futex`: the library's lockstep with `--wakeup futex`, what `muv run` uses by default: the
//!   same samples, woken through futex words in a page every process maps (`muv::ipc::FutexPage`):
//!   one `FUTEX_WAKE` for all peers, and only the last peer to answer wakes the physics.
//!   `--spin-us N` spins that long before blocking (`muv run --spin-us`).
//! * `iceoryx2`: the library's [`PhysicsLockstep`](muv::ipc::PhysicsLockstep) /
//!   [`FollowerLockstep`](muv::ipc::FollowerLockstep) with `--wakeup sockets` (`sockets` is an
//!   alias), what `muv run` used before the futex page: the physics writes
//!   N+1 [`StateMsg`] (168 B) into shared memory once (loan, write, send), wakes every peer
//!   with one `step-ready` Event, and blocks in `Listener::timed_wait` on `step-done`; a peer
//!   blocks likewise, reads the two samples in place, publishes its command and its step-done.
//! * `waitset`: the same services, both sides wait in an iceoryx2 `WaitSet` with a timeout.
//! * `per-peer`: every peer has its own wake-up Event service and the physics notifies each.
//! * `blocking`: `Listener::blocking_wait`, no timeout: a lower bound, not usable in the
//!   runtime (a dead follower would hang the physics).
//! * `last-rings`: peers also receive each other's step-done samples and only the one that
//!   completes the step wakes the physics (the live count travels as the wake-up's event id).
//! * `uds`: one stream socket per peer (connected to a listening socket file in `/tmp`); the
//!   physics writes each peer its two states (336 B, one `write`), then reads every peer's reply
//!   (command + step-done, 160 B, blocking `read`; the command every step whatever
//!   `--command-every` says); a peer blocks in `read`.
//!
//! `--pin none|one|split`: no affinity, every process on CPU 0, or the physics on CPU 0 and
//! the peers on CPU 1. `--monitor none|listen|poll` (iceoryx2 designs only): one more process
//! that counts every command, woken by every `step-ready` announcement (`listen`) or looking
//! every 10 ms (`poll`), as the runtime's monitor does.
//!
//! Printed per run and as medians over the repetitions: the round trip of a step (first state
//! sent → last step-done received) p50/p99/mean, steps/s, context switches per step of the
//! physics and of all other processes together (`getrusage(RUSAGE_SELF)` in each process,
//! voluntary + involuntary, counted over the measured steps only), CPU time per step of all
//! processes, and the share of the two CPUs that other programs used meanwhile (`bg %`, from
//! `/proc/stat`). Unknown arguments (cargo passes `--bench`) are ignored. Every run ends by
//! itself: all waits have deadlines (but `blocking`'s), peers give up when the physics is gone,
//! and the physics kills and reaps its own children on any error; the iceoryx2 files of each run
//! and the socket file are removed.

mod iox2;
mod plain;
mod uds;

use std::io::{BufRead, BufReader};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use muv::ipc::{StateMsg, ThrustMsg};

const ROLE_ENV: &str = "MUV_BENCH_ROLE";
/// Steps before the measured ones (page faults, first wake-ups, caches).
const WARMUP: u64 = 200;
/// A step that takes longer than this means something is broken: the run is abandoned.
const STEP_DEADLINE: Duration = Duration::from_secs(5);
/// Start-up (spawning the peers and connecting them) must finish within this.
const START_DEADLINE: Duration = Duration::from_secs(30);
/// A peer that hears nothing for this long exits.
const PEER_SILENCE: Duration = Duration::from_secs(10);

/// One way of doing the exchange: a transport, and for iceoryx2 a wake-up design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Futex,
    Iceoryx2,
    WaitSet,
    PerPeer,
    Blocking,
    LastRings,
    Uds,
}

impl Transport {
    const ALL: [Transport; 7] = [
        Transport::Futex,
        Transport::Iceoryx2,
        Transport::WaitSet,
        Transport::PerPeer,
        Transport::Blocking,
        Transport::LastRings,
        Transport::Uds,
    ];

    fn name(self) -> &'static str {
        match self {
            Transport::Futex => "futex",
            Transport::Iceoryx2 => "iceoryx2",
            Transport::WaitSet => "waitset",
            Transport::PerPeer => "per-peer",
            Transport::Blocking => "blocking",
            Transport::LastRings => "last-rings",
            Transport::Uds => "uds",
        }
    }

    /// The library's wake-up settings of a design that is the library's lockstep.
    fn library(self, spin_us: u64) -> Option<muv::ipc::WakeupConfig> {
        let mechanism = match self {
            Transport::Futex => muv::ipc::Wakeup::Futex,
            Transport::Iceoryx2 => muv::ipc::Wakeup::Sockets,
            _ => return None,
        };
        Some(muv::ipc::WakeupConfig { mechanism, spin: Duration::from_micros(spin_us), rt_priority: None })
    }

    fn parse(s: &str) -> Result<Self> {
        let s = match s {
            "iox2" | "sockets" => "iceoryx2",
            "unix" => "uds",
            s => s,
        };
        Self::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .with_context(|| format!("unknown transport {s:?} ({})", Self::ALL.map(Transport::name).join(", ")))
    }
}

/// Where the processes may run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pin {
    None,
    One,
    Split,
}

impl Pin {
    /// The CPU of the physics and the CPU of every other process.
    fn cpus(self) -> Option<(usize, usize)> {
        match self {
            Pin::None => None,
            Pin::One => Some((0, 0)),
            Pin::Split => Some((0, 1)),
        }
    }
}

/// The third process kind: a monitor counting commands, and how it wakes up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Monitor {
    None,
    Listen,
    Poll,
}

struct Options {
    followers: Vec<usize>,
    steps: Vec<u64>,
    reps: usize,
    transports: Vec<Transport>,
    work: Work,
    pin: Pin,
    monitor: Monitor,
}

/// What a peer does besides the exchange.
#[derive(Debug, Clone, Copy)]
struct Work {
    /// Busy CPU time per step, ns: a stand-in for a follower's numerics (~1–2 µs in `muv sim`).
    ns: u64,
    /// A command every this many steps (an event-triggered controller sends on about one step
    /// in ten); the iceoryx2 designs only, `uds` replies with one every step.
    command_every: u64,
    /// `futex` only: spin this many µs before blocking (`muv run --spin-us`).
    spin_us: u64,
}

fn parse_options() -> Result<Options> {
    let mut o = Options {
        followers: vec![4, 16],
        steps: vec![5000, 2000],
        reps: 5,
        transports: vec![Transport::Futex, Transport::Iceoryx2, Transport::Uds],
        work: Work { ns: 0, command_every: 1, spin_us: 0 },
        pin: Pin::None,
        monitor: Monitor::None,
    };
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--followers" | "-n" => o.followers = value()?.split(',').map(str::parse).collect::<Result<_, _>>()?,
            "--steps" | "-s" => o.steps = value()?.split(',').map(str::parse).collect::<Result<_, _>>()?,
            "--reps" | "-r" => o.reps = value()?.parse()?,
            "--transport" | "--mode" => {
                let v = value()?;
                o.transports = if v == "all" {
                    Transport::ALL.to_vec()
                } else {
                    v.split(',').map(Transport::parse).collect::<Result<_>>()?
                };
            }
            "--work-ns" => o.work.ns = value()?.parse()?,
            "--command-every" => o.work.command_every = value()?.parse()?,
            "--spin-us" => o.work.spin_us = value()?.parse()?,
            "--pin" => {
                o.pin = match value()?.as_str() {
                    "none" => Pin::None,
                    "one" => Pin::One,
                    "split" => Pin::Split,
                    other => bail!("--pin takes none, one or split, not {other:?}"),
                }
            }
            "--monitor" => {
                o.monitor = match value()?.as_str() {
                    "none" => Monitor::None,
                    "listen" => Monitor::Listen,
                    "poll" => Monitor::Poll,
                    other => bail!("--monitor takes none, listen or poll, not {other:?}"),
                }
            }
            "--help" | "-h" => {
                println!("{}", USAGE);
                std::process::exit(0);
            }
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
    if o.followers.iter().any(|&n| n == 0 || n > 256) || o.reps == 0 || o.work.command_every == 0 {
        bail!("followers must be 1..=256, reps ≥ 1 and --command-every ≥ 1");
    }
    if o.transports.contains(&Transport::LastRings) && o.followers.iter().any(|&n| n > 63) {
        bail!("last-rings keeps the peers done in a 64-bit mask: at most 63 followers");
    }
    Ok(o)
}

const USAGE: &str = "cargo bench --bench transport -- [--followers 4,16] [--steps 5000,2000] [--reps 5] \
[--transport futex,iceoryx2,waitset,per-peer,blocking,last-rings,uds|all] [--work-ns 0] [--command-every 1] [--spin-us 0] \
[--pin none|one|split] [--monitor none|listen|poll]   (see the head of benches/transport/main.rs)";

fn main() -> Result<()> {
    // As the runtime does: iceoryx2's warnings (e.g. that no config file was found) off,
    // unless IOX2_LOG_LEVEL asks for them.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match std::env::var(ROLE_ENV).as_deref() {
        Ok("peer") => return peer_main(),
        Ok("monitor") => return iox2::monitor_main(&PeerEnv::read()?),
        _ => {}
    }
    let o = parse_options()?;
    if let Some((physics_cpu, _)) = o.pin.cpus() {
        pin_to(physics_cpu)?;
    }
    println!(
        "lockstep exchange, physics + N peer processes; {} repetitions, {WARMUP} warm-up steps not counted; \
         peer work {} ns, a command every {} steps, pin {:?}, monitor {:?}; {} CPUs, load average at start {}",
        o.reps,
        o.work.ns,
        o.work.command_every,
        o.pin,
        o.monitor,
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        loadavg()
    );
    println!("{}", header());
    let mut results: Vec<(Transport, usize, Stats)> = Vec::new();
    // Interleaved (rep, N, transport), so a change of background load hits every transport.
    for rep in 0..o.reps {
        for (&n, &steps) in o.followers.iter().zip(&o.steps) {
            for &t in &o.transports {
                let s = match t {
                    Transport::Uds => uds::run(&o, n, steps),
                    _ => iox2::run(t, &o, n, steps),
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
        if let [a, rest @ ..] = &medians[..] {
            for (b, t) in rest.iter().zip(&o.transports[1..]) {
                println!(
                    "  -> N={n}: {} / {}: p50 x{:.2}, p99 x{:.2}, steps/s x{:.2}, CPU x{:.2}",
                    t.name(),
                    o.transports[0].name(),
                    b.p50 / a.p50,
                    b.p99 / a.p99,
                    b.steps_per_s / a.steps_per_s,
                    b.cpu_us / a.cpu_us
                );
            }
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

/// Restricts this process to one CPU.
fn pin_to(cpu: usize) -> Result<()> {
    // SAFETY: cpu_set_t is a plain bit set (zeroed = empty); CPU_SET and sched_setaffinity
    // only touch the set they are given.
    let ok = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    };
    if !ok {
        bail!("sched_setaffinity to CPU {cpu}: {}", std::io::Error::last_os_error());
    }
    Ok(())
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

    /// Closes the window; `peers` are the (context switches, CPU ns) the other processes reported.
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

/// What a peer (or the monitor) is told, through its environment.
#[derive(Debug, Clone)]
struct PeerEnv {
    transport: Transport,
    /// 1..=n for a peer, 0 for the monitor.
    id: u32,
    n: usize,
    /// Steps of the run, warm-up included.
    total: u64,
    /// The iceoryx2 run prefix, or the socket's path.
    endpoint: String,
    work: Work,
    /// The CPU to run on, if pinned.
    cpu: Option<usize>,
    monitor: Monitor,
}

impl PeerEnv {
    fn apply(&self, cmd: &mut Command) {
        cmd.env("MUV_BENCH_TRANSPORT", self.transport.name())
            .env("MUV_BENCH_ID", self.id.to_string())
            .env("MUV_BENCH_N", self.n.to_string())
            .env("MUV_BENCH_TOTAL", self.total.to_string())
            .env("MUV_BENCH_ENDPOINT", &self.endpoint)
            .env("MUV_BENCH_WORK_NS", self.work.ns.to_string())
            .env("MUV_BENCH_COMMAND_EVERY", self.work.command_every.to_string())
            .env("MUV_BENCH_SPIN_US", self.work.spin_us.to_string())
            .env("MUV_BENCH_MONITOR", if self.monitor == Monitor::Listen { "listen" } else { "poll" });
        if let Some(cpu) = self.cpu {
            cmd.env("MUV_BENCH_CPU", cpu.to_string());
        }
    }

    fn read() -> Result<Self> {
        let var = |name: &str| std::env::var(name).with_context(|| format!("{name} not set"));
        let num = |name: &str| -> Result<u64> { var(name)?.parse().with_context(|| format!("{name} is not a number")) };
        let env = Self {
            transport: Transport::parse(&var("MUV_BENCH_TRANSPORT")?)?,
            id: num("MUV_BENCH_ID")? as u32,
            n: num("MUV_BENCH_N")? as usize,
            total: num("MUV_BENCH_TOTAL")?,
            endpoint: var("MUV_BENCH_ENDPOINT")?,
            work: Work {
                ns: num("MUV_BENCH_WORK_NS")?,
                command_every: num("MUV_BENCH_COMMAND_EVERY")?,
                spin_us: num("MUV_BENCH_SPIN_US")?,
            },
            cpu: num("MUV_BENCH_CPU").ok().map(|c| c as usize),
            monitor: if var("MUV_BENCH_MONITOR")? == "listen" { Monitor::Listen } else { Monitor::Poll },
        };
        if let Some(cpu) = env.cpu {
            pin_to(cpu)?;
        }
        Ok(env)
    }
}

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
    /// Starts this executable as a process of `role` (`peer` or `monitor`), told `env`.
    fn spawn(&mut self, role: &str, env: &PeerEnv) -> Result<&mut Child> {
        let mut cmd = Command::new(std::env::current_exe()?);
        cmd.env(ROLE_ENV, role).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::inherit());
        env.apply(&mut cmd);
        self.0.push(cmd.spawn().with_context(|| format!("spawn a {role}"))?);
        Ok(self.0.last_mut().expect("just pushed"))
    }

    /// Starts the peers 1..=n of a run described by `env` (whose `id` is ignored).
    fn spawn_all(&mut self, env: &PeerEnv) -> Result<()> {
        for id in 1..=env.n as u32 {
            self.spawn("peer", &PeerEnv { id, ..env.clone() })?;
        }
        Ok(())
    }

    /// Waits for every child to exit and sums what they report over the measured steps.
    fn collect(mut self) -> Result<(u64, u64)> {
        let (mut cs, mut cpu) = (0u64, 0u64);
        for c in &mut self.0 {
            let stdout = c.stdout.take().context("peer stdout")?;
            let (a, b) = read_usage(stdout)?;
            cs += a;
            cpu += b;
            let status = c.wait()?;
            if !status.success() {
                bail!("a peer failed: {status}");
            }
        }
        self.0.clear();
        Ok((cs, cpu))
    }
}

/// The `usage <cs> <cpu ns>` line a child prints at its end.
fn read_usage(stdout: ChildStdout) -> Result<(u64, u64)> {
    let (mut cs, mut cpu) = (0, 0);
    for line in BufReader::new(stdout).lines() {
        if let Some(rest) = line?.strip_prefix("usage ") {
            let v: Vec<u64> = rest.split_whitespace().map(str::parse).collect::<Result<_, _>>()?;
            cs += v[0];
            cpu += v[1];
        }
    }
    Ok((cs, cpu))
}

fn peer_main() -> Result<()> {
    let env = PeerEnv::read()?;
    let (cs, cpu) = match env.transport {
        Transport::Uds => uds::peer(&env)?,
        _ => iox2::peer(&env)?,
    };
    println!("usage {cs} {cpu}");
    Ok(())
}

fn state(step: u64, id: u32) -> StateMsg {
    let f = step as f64;
    StateMsg { step, t: f * 0.01, id, alive: 1, eta: [f; 6], nu: [0.5; 6], eta_dot: [0.25; 6] }
}

/// The peer's "controller": spins `work_ns` (every step, whether it sends a command or not)
/// and touches both states it read, so they are really read.
fn command(step: u64, id: u32, seq: u64, own: &StateMsg, other: &StateMsg, work_ns: u64) -> ThrustMsg {
    let mut tau = [0.0; 6];
    for (i, t) in tau.iter_mut().enumerate() {
        *t = own.eta[i] - other.eta[i] + own.nu[i] - other.eta_dot[i];
    }
    tau[0] += busy_work(work_ns, own.eta[0]);
    ThrustMsg::new(step, own.t, id, seq, tau, [own.eta[0]; 8])
}

/// Stands for the follower's numerics: `ns` of CPU (nothing for 0).
fn busy_work(ns: u64, seed: f64) -> f64 {
    if ns == 0 {
        return 0.0;
    }
    let start = Instant::now();
    let mut x = seed;
    while (start.elapsed().as_nanos() as u64) < ns {
        for _ in 0..32 {
            x = (x * 1.000_001 + 0.5).sin();
        }
    }
    std::hint::black_box(x)
}
