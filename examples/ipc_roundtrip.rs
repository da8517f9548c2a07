//! Measures the lockstep round trip of the multi-process runtime on this machine: one physics
//! process and N follower processes (this executable re-executed with `--child`), per step the
//! physics publishes N+1 states, wakes the followers, and waits for the step-done of all N.
//! Prints mean / p50 / p99 / max of the round trip (first state published → last step-done
//! received), the CPU time per step and how busy the machine was otherwise, for several
//! wake-up designs, so the fastest blocking one can be chosen.
//!
//!     cargo run --release --example ipc_roundtrip -- --followers 4 --steps 5000 --repeat 6
//!
//! Modes (`--mode a,b,…` or `all`; all block in the kernel, none spins):
//! * `listener`: the library's `PhysicsLockstep` / `FollowerLockstep`: one step-ready Event
//!   service (physics → all), one step-done Event service (all → physics), `Listener::timed_wait`
//!   with the time left until the deadline.
//! * `waitset`: the same services, both sides wait in a `WaitSet` with a timeout.
//! * `per-follower`: like `listener`, but every follower has its own wake-up Event service
//!   (`muv/<run>/vehicle/<id>/wake`) and the physics notifies each one.
//! * `blocking`: `Listener::blocking_wait`, no timeout at all: a lower bound, not usable (a dead
//!   follower would hang the physics).
//! * `last-rings`: followers also receive each other's step-done samples and only the one that
//!   completes the step wakes the physics (the live count travels as the wake-up's event id).
//!
//! Other options: `--pin none|one|split` (no affinity, everything on CPU 0, or physics on CPU 0
//! and followers on CPU 1, via `taskset`), `--monitor none|listen|poll` (a monitor process
//! counting every thrust event, woken by every step or looking every 10 ms), `--follower-nice N`,
//! `--work-ns N` (stand-in for a follower's numerics), `--warmup N`.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::prelude::{CallbackProgression, EventId, SignalHandlingMode, WaitSetBuilder};
use iceoryx2::waitset::WaitSet;
use muv::ipc::{
    self, EventService, IpcListener, IpcNode, IpcNotifier, IpcService, Pub, Role, RunId, StateMsg, StepDoneMsg, Sub,
    ThrustMsg, Wake,
};

const MODES: [&str; 5] = ["listener", "waitset", "per-follower", "blocking", "last-rings"];
/// A follower sends a thrust command every this many steps (an event-triggered controller
/// transmits on roughly one step in ten).
const EVENT_EVERY: u64 = 10;
const STEP_DEADLINE: Duration = Duration::from_secs(2);

struct Options {
    followers: usize,
    steps: u64,
    warmup: u64,
    modes: Vec<String>,
    repeat: usize,
    pin: String,
    work_ns: u64,
    /// Niceness added to the followers (a positive value lowers their priority, which needs
    /// no privileges): the physics then finishes its wake-ups before a woken follower
    /// preempts it.
    follower_nice: i32,
    /// `none`, `listen` or `poll`: whether a monitor process runs and how it wakes up.
    monitor: String,
}

fn parse_options(args: &[String]) -> Result<Options> {
    let mut o = Options {
        followers: 4,
        steps: 20_000,
        warmup: 500,
        modes: vec!["all".into()],
        repeat: 1,
        pin: "none".into(),
        work_ns: 2_000,
        follower_nice: 0,
        monitor: "none".into(),
    };
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--followers" | "-n" => o.followers = value()?.parse()?,
            "--steps" | "-s" => o.steps = value()?.parse()?,
            "--warmup" => o.warmup = value()?.parse()?,
            "--mode" => o.modes = value()?.split(',').map(str::to_owned).collect(),
            "--pin" => o.pin = value()?.clone(),
            "--repeat" => o.repeat = value()?.parse()?,
            "--work-ns" => o.work_ns = value()?.parse()?,
            "--follower-nice" => o.follower_nice = value()?.parse()?,
            "--monitor" => o.monitor = value()?.clone(),
            other => bail!("unknown argument {other:?}"),
        }
    }
    if o.modes == ["all"] {
        o.modes = MODES.iter().map(|s| s.to_string()).collect();
    }
    for m in &o.modes {
        if !MODES.contains(&m.as_str()) {
            bail!("unknown mode {m:?}, expected one of {MODES:?} or all");
        }
    }
    if !["none", "listen", "poll"].contains(&o.monitor.as_str()) {
        bail!("--monitor takes none, listen or poll");
    }
    if !["none", "one", "split"].contains(&o.pin.as_str()) {
        bail!("--pin takes none, one or split");
    }
    Ok(o)
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--child") {
        return child_main(&args[1..]);
    }
    let o = parse_options(&args)?;
    println!(
        "{} followers, {} steps (+{} warm-up) x {} repeats, work {} ns/step/follower, pin {}, \
         follower nice {}, monitor {}",
        o.followers, o.steps, o.warmup, o.repeat, o.work_ns, o.pin, o.follower_nice, o.monitor
    );
    println!(
        "{:<15} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>5}",
        "mode", "mean µs", "p50 µs", "p99 µs", "max µs", "steps/s", "pub µs", "wake µs", "CPU phys", "CPU all", "bg %"
    );
    println!("{:<15} (CPU: µs of CPU per step; wake: time in the physics' notify; bg: other load)", "");
    let mut all: Vec<(String, Report)> = Vec::new();
    for _ in 0..o.repeat {
        for mode in &o.modes {
            let r = run_mode(mode, &o)?;
            print_row(mode, &r);
            all.push((mode.clone(), r));
        }
    }
    if o.repeat > 1 {
        println!("\nmedian over the {} repeats (and over the runs with < 10 % background load):", o.repeat);
        for mode in &o.modes {
            let runs: Vec<&Report> = all.iter().filter(|(m, _)| m == mode).map(|(_, r)| r).collect();
            print_row(mode, &median_report(&runs));
            let quiet: Vec<&Report> = runs.iter().copied().filter(|r| r.background < 10.0).collect();
            if !quiet.is_empty() {
                print_row(&format!("  quiet ({})", quiet.len()), &median_report(&quiet));
            }
        }
    }
    Ok(())
}

fn print_row(label: &str, r: &Report) {
    let waits = r.waits.map_or(String::new(), |w| format!("  ({w:.2} physics waits/step)"));
    println!(
        "{:<15} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.0} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>5.0}{}",
        label,
        r.mean,
        r.p50,
        r.p99,
        r.max,
        r.steps_per_s,
        r.publish,
        r.announce,
        r.physics_cpu,
        r.total_cpu,
        r.background,
        waits
    );
}

fn median_report(runs: &[&Report]) -> Report {
    let med = |f: fn(&Report) -> f64| {
        let mut v: Vec<f64> = runs.iter().map(|r| f(r)).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    Report {
        mean: med(|r| r.mean),
        p50: med(|r| r.p50),
        p99: med(|r| r.p99),
        max: med(|r| r.max),
        steps_per_s: med(|r| r.steps_per_s),
        physics_cpu: med(|r| r.physics_cpu),
        total_cpu: med(|r| r.total_cpu),
        background: med(|r| r.background),
        publish: med(|r| r.publish),
        announce: med(|r| r.announce),
        waits: runs[0].waits.map(|_| med(|r| r.waits.unwrap_or(0.0))),
    }
}

/// (busy, total) jiffies of all CPUs, to tell how much else ran during a measurement.
fn cpu_jiffies() -> (u64, u64) {
    let stat = std::fs::read_to_string("/proc/stat").unwrap_or_default();
    let v: Vec<u64> =
        stat.lines().next().unwrap_or("").split_whitespace().skip(1).filter_map(|x| x.parse().ok()).collect();
    let total: u64 = v.iter().sum();
    let idle = v.get(3).copied().unwrap_or(0) + v.get(4).copied().unwrap_or(0);
    (total - idle, total)
}

struct Report {
    mean: f64,
    p50: f64,
    p99: f64,
    max: f64,
    steps_per_s: f64,
    physics_cpu: f64,
    total_cpu: f64,
    /// Share of both CPUs used by other processes during the run [%].
    background: f64,
    /// Time to publish the N+1 states [µs per step].
    publish: f64,
    /// Time to wake the followers up [µs per step]: includes whatever a woken follower runs
    /// when it preempts the physics.
    announce: f64,
    /// Times the physics blocked per step (unknown for the library's own implementation).
    waits: Option<f64>,
}

/// On-CPU time of this (single-threaded) process [ns], from the scheduler's own accounting.
fn cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Kills and reaps the children whatever happens, so no process outlives the measurement.
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Removes the run's files at the end, also on error.
struct RunFiles(RunId);

impl Drop for RunFiles {
    fn drop(&mut self) {
        if let Err(e) = ipc::remove_run_files(self.0.prefix()) {
            eprintln!("cleanup of {}: {e}", self.0);
        }
    }
}

fn spawn_followers(mode: &str, run: &RunId, o: &Options) -> Result<Children> {
    let exe = std::env::current_exe()?;
    let mut children = Children(Vec::new());
    for id in 1..=o.followers as u32 {
        let mut cmd = if o.pin == "none" {
            Command::new("nice")
        } else {
            let cpu = if o.pin == "one" { "0" } else { "1" };
            let mut c = Command::new("taskset");
            c.args(["-c", cpu, "nice"]);
            c
        };
        cmd.args(["-n", &o.follower_nice.to_string()]).arg(&exe);
        cmd.args([
            "--child",
            mode,
            run.prefix(),
            &id.to_string(),
            &o.followers.to_string(),
            &(o.steps + o.warmup).to_string(),
            &o.warmup.to_string(),
            &o.work_ns.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
        children.0.push(cmd.spawn().context("spawn follower")?);
    }
    Ok(children)
}

fn pin_self(o: &Options) -> Result<()> {
    if o.pin != "none" {
        let status = Command::new("taskset")
            .args(["-p", "-c", "0", &std::process::id().to_string()])
            .stdout(Stdio::null())
            .status()?;
        if !status.success() {
            bail!("taskset failed");
        }
    } else {
        let status = Command::new("taskset")
            .args(["-p", "-c", "0,1", &std::process::id().to_string()])
            .stdout(Stdio::null())
            .status()?;
        if !status.success() {
            bail!("taskset failed");
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Physics side
// ---------------------------------------------------------------------------------------------

/// The physics' half of a wake-up design.
trait PhysicsWake {
    fn announce(&self) -> Result<()>;
    /// Waits until all of `pending` reported `step`; false on the deadline.
    fn wait_done(&self, step: u64, pending: &mut Vec<u32>, deadline: Instant) -> Result<bool>;
}

impl PhysicsWake for ipc::PhysicsLockstep {
    fn announce(&self) -> Result<()> {
        ipc::PhysicsLockstep::announce(self)?;
        Ok(())
    }
    fn wait_done(&self, step: u64, pending: &mut Vec<u32>, deadline: Instant) -> Result<bool> {
        Ok(self.wait_step_done(step, pending, deadline, |_| {})?)
    }
}

/// The physics' ports, built by hand for the designs the library does not implement.
struct ManualPhysics {
    ready: Vec<IpcNotifier>,
    done_listener: IpcListener,
    done: Sub<StepDoneMsg>,
    waitset: Option<WaitSet<IpcService>>,
    blocking: bool,
    _services: Vec<EventService>,
    _done_service: ipc::PubSubService<StepDoneMsg>,
}

fn wake_service(node: &IpcNode, run: &RunId, id: u32) -> Result<EventService> {
    let name = format!("muv/{}/vehicle/{id}/wake", run.name());
    Ok(node
        .service_builder(&name.as_str().try_into()?)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .max_nodes(4)
        .event_id_max_value(ipc::wake::MAX)
        .notifier_dropped_event(ipc::wake::PHYSICS_GONE)
        .disable_notifier_dead_event()
        .disable_notifier_created_event()
        .open_or_create()?)
}

/// `last-rings`: step-done samples go to the physics *and* to every follower, so that only the
/// follower that completes the step wakes the physics up.
fn step_done_all_service(node: &IpcNode, run: &RunId, n: usize) -> Result<ipc::PubSubService<StepDoneMsg>> {
    let name = format!("muv/{}/step-done-all", run.name());
    Ok(node
        .service_builder(&name.as_str().try_into()?)
        .publish_subscribe::<StepDoneMsg>()
        .max_publishers(n)
        .max_subscribers(n + 1)
        .max_nodes(n + 4)
        .subscriber_max_buffer_size(4 * n)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()?)
}

/// `last-rings`: the step-ready event carries the number of live followers as event id
/// (`COUNT_BASE + live`), so a follower knows how many step-done samples complete the step.
const COUNT_BASE: usize = 3;

fn step_ready_count_service(node: &IpcNode, run: &RunId, n: usize) -> Result<EventService> {
    let name = format!("muv/{}/step-ready-count", run.name());
    Ok(node
        .service_builder(&name.as_str().try_into()?)
        .event()
        .max_notifiers(1)
        .max_listeners(n + 1)
        .max_nodes(n + 4)
        .event_id_max_value(COUNT_BASE + n)
        .notifier_dropped_event(ipc::wake::PHYSICS_GONE)
        .disable_notifier_dead_event()
        .disable_notifier_created_event()
        .open_or_create()?)
}

impl ManualPhysics {
    fn new(node: &IpcNode, run: &RunId, mode: &str, n: usize) -> Result<Self> {
        let done_event = ipc::open_step_done_event(node, n)?;
        let done_service =
            if mode == "last-rings" { step_done_all_service(node, run, n)? } else { ipc::open_step_done(node, n)? };
        let done = ipc::create_subscriber(node, &done_service, ipc::RECLAIM_TIMEOUT)?;
        let done_listener = ipc::create_listener(node, &done_event, ipc::RECLAIM_TIMEOUT)?;
        let mut services = vec![done_event];
        let mut ready = Vec::new();
        let mut announce_id = ipc::wake::STEP;
        if mode == "last-rings" {
            let s = step_ready_count_service(node, run, n)?;
            announce_id = EventId::new(COUNT_BASE + n);
            ready.push(ipc::create_notifier(node, &s, announce_id, ipc::RECLAIM_TIMEOUT)?);
            services.push(s);
        } else if mode == "per-follower" {
            for id in 1..=n as u32 {
                let s = wake_service(node, run, id)?;
                ready.push(ipc::create_notifier(node, &s, ipc::wake::STEP, ipc::RECLAIM_TIMEOUT)?);
                services.push(s);
            }
        } else {
            let s = ipc::open_step_ready_event(node, n)?;
            ready.push(ipc::create_notifier(node, &s, ipc::wake::STEP, ipc::RECLAIM_TIMEOUT)?);
            services.push(s);
        }
        let waitset = if mode == "waitset" {
            Some(WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<IpcService>()?)
        } else {
            None
        };
        let _ = announce_id; // the notifier's default id carries it
        Ok(Self {
            ready,
            done_listener,
            done,
            waitset,
            blocking: mode == "blocking",
            _services: services,
            _done_service: done_service,
        })
    }
}

/// A [`ManualPhysics`] with its listener attached to its WaitSet (if any) once for the whole
/// run: the guard borrows both, so it lives next to them rather than inside.
struct AttachedPhysics<'a> {
    m: &'a ManualPhysics,
    waits: std::cell::Cell<u64>,
    _guard: Option<iceoryx2::waitset::WaitSetGuard<'a, 'a, IpcService>>,
}

impl<'a> AttachedPhysics<'a> {
    fn new(m: &'a ManualPhysics) -> Result<Self> {
        let guard = match &m.waitset {
            Some(ws) => Some(ws.attach_notification(&m.done_listener)?),
            None => None,
        };
        Ok(Self { m, waits: std::cell::Cell::new(0), _guard: guard })
    }
}

impl PhysicsWake for AttachedPhysics<'_> {
    fn announce(&self) -> Result<()> {
        for r in &self.m.ready {
            r.notify()?;
        }
        Ok(())
    }

    fn wait_done(&self, step: u64, pending: &mut Vec<u32>, deadline: Instant) -> Result<bool> {
        let m = self.m;
        loop {
            while let Some(s) = m.done.receive()? {
                if s.step == step
                    && let Some(p) = pending.iter().position(|&id| id == s.id)
                {
                    pending.swap_remove(p);
                }
            }
            if pending.is_empty() {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            self.waits.set(self.waits.get() + 1);
            if m.blocking {
                m.done_listener.blocking_wait(|_| {})?;
            } else if let Some(ws) = &m.waitset {
                ws.wait_and_process_once_with_timeout(
                    |_| {
                        let _ = m.done_listener.try_wait(|_| {});
                        CallbackProgression::Continue
                    },
                    deadline - now,
                )?;
            } else {
                m.done_listener.timed_wait(|_| {}, deadline - now)?;
            }
        }
    }
}

fn run_mode(mode: &str, o: &Options) -> Result<Report> {
    pin_self(o)?;
    let n = o.followers;
    let run = RunId::generate();
    let _files = RunFiles(run.clone());
    let cfg = run.config()?;
    let node = ipc::create_node(&cfg, Role::Physics)?;

    let mut state_pubs: Vec<Pub<StateMsg>> = Vec::new();
    let mut state_services = Vec::new();
    for id in 0..=n as u32 {
        let s = ipc::open_state(&node, id, n)?;
        state_pubs.push(ipc::create_publisher(&node, &s, ipc::RECLAIM_TIMEOUT)?);
        state_services.push(s);
    }
    let mut thrust_subs: Vec<Sub<ThrustMsg>> = Vec::new();
    let mut thrust_services = Vec::new();
    for id in 1..=n as u32 {
        let s = ipc::open_thrust(&node, id, n)?;
        thrust_subs.push(ipc::create_subscriber(&node, &s, ipc::RECLAIM_TIMEOUT)?);
        thrust_services.push(s);
    }
    let (lib, manual) = if mode == "listener" {
        (Some(ipc::PhysicsLockstep::new(&node, n)?), None)
    } else {
        (None, Some(ManualPhysics::new(&node, &run, mode, n)?))
    };
    let attached = manual.as_ref().map(AttachedPhysics::new).transpose()?;
    let wake: &dyn PhysicsWake = match (&lib, &attached) {
        (Some(l), _) => l,
        (_, Some(a)) => a,
        _ => unreachable!("one of them is built"),
    };

    let mut monitor = Children(Vec::new());
    if o.monitor != "none" {
        let mut c = Command::new(std::env::current_exe()?)
            .args([
                "--child",
                &format!("monitor-{}", o.monitor),
                run.prefix(),
                "0",
                &n.to_string(),
                &(o.steps + o.warmup).to_string(),
                &o.warmup.to_string(),
                "0",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .context("spawn monitor")?;
        // Its subscribers must exist before the first event, or history-1 would hide a loss.
        let mut line = String::new();
        BufReader::new(c.stdout.as_mut().context("monitor stdout")?).read_line(&mut line)?;
        monitor.0.push(c);
    }
    let mut children = spawn_followers(mode, &run, o)?;

    // Start-up: the hellos of all followers (repeated by them until the first state).
    let mut pending: Vec<u32> = (1..=n as u32).collect();
    if !wake.wait_done(ipc::HELLO_STEP, &mut pending, Instant::now() + Duration::from_secs(20))? {
        bail!("followers {pending:?} never said hello");
    }

    let total = o.steps + o.warmup;
    let mut round_trips = Vec::with_capacity(o.steps as usize);
    let mut events = 0u64;
    let (mut pub_ns, mut ann_ns) = (0u64, 0u64);
    let mut cpu0 = cpu_ns();
    let mut wall0 = Instant::now();
    let mut jiffies0 = cpu_jiffies();
    for step in 0..total {
        if step == o.warmup {
            cpu0 = cpu_ns();
            wall0 = Instant::now();
            jiffies0 = cpu_jiffies();
        }
        let t0 = Instant::now();
        for (id, p) in state_pubs.iter().enumerate() {
            let f = step as f64;
            ipc::publish(
                p,
                StateMsg { step, t: f * 0.01, id: id as u32, alive: 1, eta: [f; 6], nu: [0.0; 6], eta_dot: [0.0; 6] },
            )?;
        }
        let t_pub = t0.elapsed();
        wake.announce()?;
        let t_ann = t0.elapsed();
        if step >= o.warmup {
            pub_ns += t_pub.as_nanos() as u64;
            ann_ns += (t_ann - t_pub).as_nanos() as u64;
        }
        pending.clear();
        pending.extend(1..=n as u32);
        if !wake.wait_done(step, &mut pending, t0 + STEP_DEADLINE)? {
            bail!("step {step}: followers {pending:?} missed the deadline");
        }
        let rt = t0.elapsed();
        for s in &thrust_subs {
            while let Some(m) = s.receive()? {
                events += u64::from(m.step == step);
            }
        }
        if step >= o.warmup {
            round_trips.push(rt.as_nanos() as u64);
        }
    }
    let wall = wall0.elapsed();
    let jiffies1 = cpu_jiffies();
    let waits = attached.as_ref().map(|a| a.waits.get() as f64 / total as f64);
    let physics_cpu = cpu_ns() - cpu0;

    let mut follower_cpu = 0u64;
    for c in &mut children.0 {
        let stdout = c.stdout.take().context("child stdout")?;
        for line in BufReader::new(stdout).lines() {
            let line = line?;
            if let Some(v) = line.strip_prefix("cpu_ns=") {
                follower_cpu += v.parse::<u64>()?;
            }
        }
        let status = c.wait()?;
        if !status.success() {
            bail!("a follower failed: {status}");
        }
    }
    for c in &mut monitor.0 {
        let stdout = c.stdout.take().context("monitor stdout")?;
        for line in BufReader::new(stdout).lines() {
            if let Some(v) = line?.strip_prefix("cpu_ns=") {
                follower_cpu += v.parse::<u64>()?;
            }
        }
        if !c.wait()?.success() {
            bail!("the monitor failed");
        }
    }
    let expected_events = n as u64 * total.div_ceil(EVENT_EVERY);
    if events != expected_events {
        bail!("{events} thrust events received, {expected_events} sent");
    }
    drop(attached);
    drop(manual);
    drop(lib);
    drop(thrust_subs);
    drop(state_pubs);
    drop(node);

    round_trips.sort_unstable();
    let us = |ns: u64| ns as f64 / 1000.0;
    let pct = |p: f64| us(round_trips[((round_trips.len() - 1) as f64 * p).round() as usize]);
    let steps = round_trips.len() as f64;
    // Jiffies are 10 ms: the background share is coarse, but it tells a quiet run from one
    // that competed with a compiler.
    let busy_s = (jiffies1.0 - jiffies0.0) as f64 / 100.0;
    let total_s = (jiffies1.1 - jiffies0.1) as f64 / 100.0;
    let ours_s = (physics_cpu + follower_cpu) as f64 * 1e-9;
    let background = if total_s > 0.0 { (100.0 * (busy_s - ours_s) / total_s).max(0.0) } else { 0.0 };
    Ok(Report {
        publish: pub_ns as f64 / steps / 1e3,
        announce: ann_ns as f64 / steps / 1e3,
        waits,
        background,
        mean: round_trips.iter().sum::<u64>() as f64 / steps / 1000.0,
        p50: pct(0.50),
        p99: pct(0.99),
        max: pct(1.0),
        steps_per_s: steps / wall.as_secs_f64(),
        physics_cpu: physics_cpu as f64 / steps / 1000.0,
        total_cpu: (physics_cpu + follower_cpu) as f64 / steps / 1000.0,
    })
}

// ---------------------------------------------------------------------------------------------
// Follower side
// ---------------------------------------------------------------------------------------------

/// The follower's half of a wake-up design.
trait FollowerWake {
    fn wait(&self, timeout: Duration) -> Result<Wake>;
    fn done(&self, step: u64, events: u32) -> Result<()>;
}

impl FollowerWake for ipc::FollowerLockstep {
    fn wait(&self, timeout: Duration) -> Result<Wake> {
        Ok(self.wait_ready(timeout)?)
    }
    fn done(&self, step: u64, events: u32) -> Result<()> {
        Ok(ipc::FollowerLockstep::done(self, step, events)?)
    }
}

struct ManualFollower {
    id: u32,
    ready: IpcListener,
    done: Pub<StepDoneMsg>,
    done_notifier: IpcNotifier,
    waitset: Option<WaitSet<IpcService>>,
    blocking: bool,
    /// `last-rings`: the other followers' step-done samples.
    peers: Option<Sub<StepDoneMsg>>,
    /// `last-rings`: live followers of the step being worked on, from the wake-up.
    expected: std::cell::Cell<usize>,
    /// `last-rings`: (step, bit mask of follower ids done) for the last two steps seen.
    seen: std::cell::Cell<[(u64, u64); 2]>,
    _services: Vec<EventService>,
    _done_service: ipc::PubSubService<StepDoneMsg>,
}

impl ManualFollower {
    fn new(node: &IpcNode, run: &RunId, mode: &str, id: u32, n: usize) -> Result<Self> {
        let ready_service = if mode == "per-follower" {
            wake_service(node, run, id)?
        } else if mode == "last-rings" {
            step_ready_count_service(node, run, n)?
        } else {
            ipc::open_step_ready_event(node, n)?
        };
        let done_event = ipc::open_step_done_event(node, n)?;
        let done_service =
            if mode == "last-rings" { step_done_all_service(node, run, n)? } else { ipc::open_step_done(node, n)? };
        let ready = ipc::create_listener(node, &ready_service, ipc::RECLAIM_TIMEOUT)?;
        let done = ipc::create_publisher(node, &done_service, ipc::RECLAIM_TIMEOUT)?;
        let peers = if mode == "last-rings" {
            Some(ipc::create_subscriber(node, &done_service, ipc::RECLAIM_TIMEOUT)?)
        } else {
            None
        };
        let done_notifier = ipc::create_notifier(node, &done_event, ipc::wake::DONE, ipc::RECLAIM_TIMEOUT)?;
        let waitset = if mode == "waitset" {
            Some(WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<IpcService>()?)
        } else {
            None
        };
        Ok(Self {
            id,
            ready,
            done,
            done_notifier,
            waitset,
            blocking: mode == "blocking",
            peers,
            expected: std::cell::Cell::new(0),
            seen: std::cell::Cell::new([(u64::MAX, 0); 2]),
            _services: vec![ready_service, done_event],
            _done_service: done_service,
        })
    }
}

struct AttachedFollower<'a> {
    m: &'a ManualFollower,
    _guard: Option<iceoryx2::waitset::WaitSetGuard<'a, 'a, IpcService>>,
}

impl<'a> AttachedFollower<'a> {
    fn new(m: &'a ManualFollower) -> Result<Self> {
        let guard = match &m.waitset {
            Some(ws) => Some(ws.attach_notification(&m.ready)?),
            None => None,
        };
        Ok(Self { m, _guard: guard })
    }
}

impl FollowerWake for AttachedFollower<'_> {
    fn wait(&self, timeout: Duration) -> Result<Wake> {
        let m = self.m;
        let mut wake = Wake::default();
        let mut record = |id: EventId| {
            if id.as_value() >= COUNT_BASE {
                wake.step = true;
                m.expected.set(id.as_value() - COUNT_BASE);
            }
            wake.step |= id == ipc::wake::STEP;
            wake.control |= id == ipc::wake::CONTROL;
            wake.physics_gone |= id == ipc::wake::PHYSICS_GONE;
        };
        if m.blocking {
            m.ready.blocking_wait(|a| record(a.id))?;
        } else if let Some(ws) = &m.waitset {
            ws.wait_and_process_once_with_timeout(
                |_| {
                    let _ = m.ready.try_wait(|a| record(a.id));
                    CallbackProgression::Continue
                },
                timeout,
            )?;
        } else {
            m.ready.timed_wait(|a| record(a.id), timeout)?;
        }
        Ok(wake)
    }

    fn done(&self, step: u64, events: u32) -> Result<()> {
        let m = self.m;
        ipc::publish(&m.done, StepDoneMsg::new(step, m.id, events))?;
        let Some(peers) = &m.peers else {
            m.done_notifier.notify()?;
            return Ok(());
        };
        // Dekker: publish, full fence, then read. Of followers finishing at the same time at
        // least the one whose fence comes last sees all the others' samples, so the physics
        // is always woken, possibly twice.
        std::sync::atomic::fence(std::sync::atomic::Ordering::SeqCst);
        let mut seen = m.seen.get();
        let mut mark = |s: u64, id: u32| {
            if let Some(e) = seen.iter_mut().find(|e| e.0 == s) {
                e.1 |= 1 << id;
            } else {
                let oldest =
                    if seen[0].0 == u64::MAX || (seen[1].0 != u64::MAX && seen[0].0 < seen[1].0) { 0 } else { 1 };
                seen[oldest] = (s, 1 << id);
            }
        };
        mark(step, m.id);
        while let Some(msg) = peers.receive()? {
            if msg.step != ipc::HELLO_STEP && msg.step + 1 >= step {
                mark(msg.step, msg.id);
            }
        }
        m.seen.set(seen);
        let done_count = seen.iter().find(|e| e.0 == step).map_or(0, |e| e.1.count_ones() as usize);
        let expected = m.expected.get();
        if step == ipc::HELLO_STEP || expected == 0 || done_count >= expected {
            m.done_notifier.notify()?;
        }
        Ok(())
    }
}

/// The monitor: counts every thrust event. `listen`: woken by every step-ready announcement
/// like a follower; `poll`: looks every 10 ms and never takes part in the step's wake-ups.
fn monitor_main(cfg: &iceoryx2::config::Config, style: &str, n: usize, total: u64, warmup: u64) -> Result<()> {
    let node = ipc::create_node(cfg, Role::Monitor)?;
    let mut subs = Vec::new();
    let mut services = Vec::new();
    for id in 1..=n as u32 {
        let s = ipc::open_thrust(&node, id, n)?;
        subs.push(ipc::create_subscriber(&node, &s, ipc::RECLAIM_TIMEOUT)?);
        services.push(s);
    }
    let ready_service = ipc::open_step_ready_event(&node, n)?;
    let ready =
        if style == "listen" { Some(ipc::create_listener(&node, &ready_service, ipc::RECLAIM_TIMEOUT)?) } else { None };
    println!("monitor-ready");
    let expected = n as u64 * total.div_ceil(EVENT_EVERY);
    let mut seen = 0u64;
    let mut cpu0 = None;
    let give_up = Instant::now() + Duration::from_secs(120);
    while seen < expected {
        if Instant::now() > give_up {
            bail!("monitor: {seen} of {expected} events");
        }
        match &ready {
            Some(l) => {
                l.timed_wait(|_| {}, Duration::from_millis(100))?;
            }
            None => std::thread::sleep(Duration::from_millis(10)),
        }
        for s in &subs {
            while let Some(m) = s.receive()? {
                seen += 1;
                if cpu0.is_none() && m.step >= warmup {
                    cpu0 = Some(cpu_ns());
                }
            }
        }
    }
    println!("cpu_ns={}", cpu_ns() - cpu0.unwrap_or(0));
    Ok(())
}

/// Stands for the follower's numerics (observer, controller, trigger: ~1–2 µs in `muv sim`).
fn busy_work(ns: u64, seed: f64) -> f64 {
    let start = Instant::now();
    let mut x = seed;
    while (start.elapsed().as_nanos() as u64) < ns {
        for _ in 0..32 {
            x = (x * 1.000_001 + 0.5).sin();
        }
    }
    x
}

fn child_main(args: &[String]) -> Result<()> {
    let [mode, prefix, id, n, total, warmup, work_ns] = args else {
        bail!("--child needs mode prefix id n steps warmup work_ns");
    };
    let warmup: u64 = warmup.parse()?;
    let run = RunId::parse(prefix)?;
    let id: u32 = id.parse()?;
    let n: usize = n.parse()?;
    let total: u64 = total.parse()?;
    let work_ns: u64 = work_ns.parse()?;
    let cfg = run.config()?;
    if let Some(style) = mode.strip_prefix("monitor-") {
        return monitor_main(&cfg, style, n, total, warmup);
    }
    let node = ipc::create_node(&cfg, Role::Follower(id))?;

    // Own state, the leader's, and one neighbour's (a ring), as a follower of the helix has.
    let neighbour = id % n as u32 + 1;
    let mut subs: Vec<Sub<StateMsg>> = Vec::new();
    let mut services = Vec::new();
    for v in [id, 0, neighbour] {
        let s = ipc::open_state(&node, v, n)?;
        subs.push(ipc::create_subscriber(&node, &s, ipc::RECLAIM_TIMEOUT)?);
        services.push(s);
    }
    let thrust_service = ipc::open_thrust(&node, id, n)?;
    let thrust = ipc::create_publisher(&node, &thrust_service, ipc::RECLAIM_TIMEOUT)?;
    let (lib, manual) = if mode == "listener" {
        (Some(ipc::FollowerLockstep::new(&node, id, n)?), None)
    } else {
        (None, Some(ManualFollower::new(&node, &run, mode, id, n)?))
    };
    let attached = manual.as_ref().map(AttachedFollower::new).transpose()?;
    let wake: &dyn FollowerWake = match (&lib, &attached) {
        (Some(l), _) => l,
        (_, Some(a)) => a,
        _ => unreachable!("one of them is built"),
    };

    let mut last: Option<u64> = None;
    let mut seq = 0u64;
    let mut sink = 0.0;
    let mut cpu0 = cpu_ns();
    let give_up = Instant::now() + Duration::from_secs(120);
    loop {
        if Instant::now() > give_up {
            bail!("follower {id}: physics silent");
        }
        if last.is_none() {
            wake.done(ipc::HELLO_STEP, 0)?;
        }
        let w = wake.wait(ipc::HELLO_RESEND)?;
        if w.physics_gone {
            bail!("follower {id}: physics gone");
        }
        let Some(own) = ipc::receive_latest(&subs[0])? else {
            continue;
        };
        if Some(own.step) == last {
            continue;
        }
        let leader = ipc::receive_latest(&subs[1])?;
        let other = ipc::receive_latest(&subs[2])?;
        let k = own.step;
        if k == warmup {
            cpu0 = cpu_ns();
        }
        sink += busy_work(work_ns, own.eta[0] + leader.map_or(0.0, |s| s.eta[0]) + other.map_or(0.0, |s| s.eta[0]));
        if k % EVENT_EVERY == 0 {
            seq += 1;
            ipc::publish(&thrust, ThrustMsg::new(k, own.t, id, seq, [sink; 6], [0.0; 8]))?;
        }
        wake.done(k, seq as u32)?;
        last = Some(k);
        if k + 1 == total {
            break;
        }
    }
    println!("cpu_ns={}", cpu_ns() - cpu0);
    Ok(())
}
