//! The exchange over iceoryx2: the library's lockstep (`iceoryx2`, what `muv run` uses), the
//! four wake-up designs it was chosen against (`waitset`, `per-peer`, `blocking`,
//! `last-rings`), and the optional monitor process.
//!
//! All designs move the data the same way (the `muv::ipc` services and payloads, zero-copy);
//! they differ only in how a process is woken: [`PhysicsWake`] and [`FollowerWake`] are the two
//! halves of a design, implemented by the library's `PhysicsLockstep` / `FollowerLockstep` and
//! by the hand-built ports below.

use std::cell::Cell;
use std::io::{BufRead, BufReader};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::prelude::{CallbackProgression, EventId, SignalHandlingMode, WaitSetBuilder};
use iceoryx2::waitset::{WaitSet as IoxWaitSet, WaitSetGuard};
use muv::ipc::{
    self, EventService, FollowerLockstep, IpcListener, IpcNode, IpcNotifier, IpcService, PhysicsLockstep, Pub,
    PubSubService, Role, RunId, StepDoneMsg, Sub, Wake,
};

use super::{
    Monitor, Options, PEER_SILENCE, PeerEnv, Peers, START_DEADLINE, STEP_DEADLINE, Stats, Transport, WARMUP, Window,
    command, state, usage,
};

/// Removes the run's iceoryx2 files at the end, also on error.
struct RunFiles(RunId);

impl Drop for RunFiles {
    fn drop(&mut self) {
        if let Err(e) = ipc::remove_run_files(self.0.prefix()) {
            eprintln!("cleanup of {}: {e}", self.0);
        }
    }
}

/// The physics' side of one run of design `t` with `n` peers and `steps` measured steps.
pub(super) fn run(t: Transport, o: &Options, n: usize, steps: u64) -> Result<Stats> {
    let run = RunId::generate();
    let _files = RunFiles(run.clone());
    let total = WARMUP + steps;
    let cfg = run.config()?;
    let node = ipc::create_node(&cfg, Role::Physics)?;
    // The fleet's states of a step in one sample, as the physics publishes them.
    let _fleet_service = ipc::open_fleet_state(&node, n)?;
    let fleet = ipc::create_slice_publisher(&node, &_fleet_service, ipc::fleet_len(n), ipc::RECLAIM_TIMEOUT)?;
    let mut fleet_out = Vec::with_capacity(ipc::fleet_len(n));
    let mut thrust_services = Vec::new();
    let mut thrust_subs = Vec::new();
    for v in 1..=n as u32 {
        let s = ipc::open_thrust(&node, v, n)?;
        thrust_subs.push(ipc::create_subscriber(&node, &s, ipc::RECLAIM_TIMEOUT)?);
        thrust_services.push(s);
    }
    let library = t.library(o.work.spin_us).map(|w| PhysicsLockstep::new(&node, n, w)).transpose()?;
    let manual = library.is_none().then(|| ManualPhysics::new(&node, &run, t, n)).transpose()?;
    let attached = manual.as_ref().map(AttachedPhysics::new).transpose()?;
    let wake: &dyn PhysicsWake = match (&library, &attached) {
        (Some(l), _) => l,
        (_, Some(a)) => a,
        _ => unreachable!("one of them is built"),
    };

    let env = PeerEnv {
        transport: t,
        id: 0,
        n,
        total,
        endpoint: run.prefix().to_owned(),
        work: o.work,
        cpu: o.pin.cpus().map(|c| c.1),
        monitor: o.monitor,
    };
    let mut children = Peers(Vec::new());
    if o.monitor != Monitor::None {
        let m = children.spawn("monitor", &env)?;
        // Its subscribers must exist before the first command, or history 1 would hide a loss.
        let mut line = String::new();
        BufReader::new(m.stdout.as_mut().context("monitor stdout")?).read_line(&mut line)?;
        if line.trim() != "monitor-ready" {
            bail!("the monitor did not start");
        }
    }
    children.spawn_all(&env)?;

    let mut pending: Vec<u32> = (1..=n as u32).collect();
    if !wake.wait_done(ipc::HELLO_STEP, &mut pending, Instant::now() + START_DEADLINE)? {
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
        fleet_out.clear();
        fleet_out.extend((0..=n as u32).map(|v| state(step, v)));
        ipc::publish_slice(&fleet, &fleet_out)?;
        wake.announce()?;
        pending.clear();
        pending.extend(1..=n as u32);
        if !wake.wait_done(step, &mut pending, t0 + STEP_DEADLINE)? {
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
    // The peers (and the monitor) exit after the last step; their usage comes on stdout.
    let others = children.collect()?;
    let sent = n as u64 * total.div_ceil(o.work.command_every);
    if commands != sent {
        bail!("{commands} commands received, {sent} sent");
    }
    std::hint::black_box(check);
    // Ports, then services, then the node go (reverse order of declaration), then the files.
    Ok(physics_window.finish(round_trips, others))
}

/// A peer of design `env.transport`: answers every step; returns its (context switches, CPU
/// ns) over the measured steps.
pub(super) fn peer(env: &PeerEnv) -> Result<(u64, u64)> {
    let (id, n) = (env.id, env.n);
    let run = RunId::parse(&env.endpoint)?;
    let cfg = run.config()?;
    let node = ipc::create_node(&cfg, Role::Follower(id))?;
    let neighbour = id % n as u32 + 1;
    let fleet_service = ipc::open_fleet_state(&node, n)?;
    let fleet = ipc::create_subscriber(&node, &fleet_service, ipc::RECLAIM_TIMEOUT)?;
    let mut fleet_in = vec![ipc::StateMsg::default(); ipc::fleet_len(n)];
    let thrust_service = ipc::open_thrust(&node, id, n)?;
    let thrust = ipc::create_publisher(&node, &thrust_service, ipc::RECLAIM_TIMEOUT)?;
    let t = env.transport;
    let library = t.library(env.work.spin_us).map(|w| FollowerLockstep::new(&node, id, n, w)).transpose()?;
    let manual = library.is_none().then(|| ManualFollower::new(&node, &run, t, id, n)).transpose()?;
    let attached = manual.as_ref().map(AttachedFollower::new).transpose()?;
    let wake: &dyn FollowerWake = match (&library, &attached) {
        (Some(l), _) => l,
        (_, Some(a)) => a,
        _ => unreachable!("one of them is built"),
    };

    let mut last: Option<u64> = None;
    let mut seq = 0u64;
    let mut usage0 = usage();
    let mut heard = Instant::now();
    loop {
        if last.is_none() {
            // The hello, repeated until the first state arrives.
            wake.done(ipc::HELLO_STEP, 0)?;
        }
        if wake.wait(ipc::HELLO_RESEND)?.physics_gone {
            bail!("peer {id}: physics gone");
        }
        let got = ipc::receive_latest_slice(&fleet, &mut fleet_in)?;
        let Some(own) = Some(fleet_in[id as usize]).filter(|s| got && Some(s.step) != last) else {
            if heard.elapsed() > PEER_SILENCE {
                bail!("peer {id}: physics silent");
            }
            continue;
        };
        heard = Instant::now();
        let k = own.step;
        if k == WARMUP {
            usage0 = usage();
        }
        // The neighbour's state of step k is in the same sample as our own.
        let other = fleet_in[neighbour as usize];
        let cmd = command(k, id, seq + 1, &own, &other, env.work.ns);
        if k % env.work.command_every == 0 {
            seq += 1;
            ipc::publish(&thrust, cmd)?;
        }
        wake.done(k, seq as u32)?;
        last = Some(k);
        if k + 1 == env.total {
            break;
        }
    }
    let usage1 = usage();
    Ok((usage1.0 - usage0.0, usage1.1 - usage0.1))
}

/// The monitor: counts every command. `listen`: woken by every `step-ready` announcement like
/// a peer (in `per-peer` and `last-rings` nobody notifies that service, so it looks every
/// 100 ms); `poll`: looks every 10 ms and never takes part in the step's wake-ups.
pub(super) fn monitor_main(env: &PeerEnv) -> Result<()> {
    let n = env.n;
    let run = RunId::parse(&env.endpoint)?;
    let cfg = run.config()?;
    let node = ipc::create_node(&cfg, Role::Monitor)?;
    let mut services = Vec::new();
    let mut subs = Vec::new();
    for id in 1..=n as u32 {
        let s = ipc::open_thrust(&node, id, n)?;
        subs.push(ipc::create_subscriber(&node, &s, ipc::RECLAIM_TIMEOUT)?);
        services.push(s);
    }
    let ready_service = ipc::open_step_ready_event(&node, n)?;
    let ready = (env.monitor == Monitor::Listen)
        .then(|| ipc::create_listener(&node, &ready_service, ipc::RECLAIM_TIMEOUT))
        .transpose()?;
    println!("monitor-ready");
    let expected = n as u64 * env.total.div_ceil(env.work.command_every);
    let mut seen = 0u64;
    let mut usage0 = None;
    let mut heard = Instant::now();
    while seen < expected {
        match &ready {
            Some(l) => {
                l.timed_wait(|_| {}, Duration::from_millis(100))?;
            }
            None => std::thread::sleep(Duration::from_millis(10)),
        }
        let before = seen;
        for s in &subs {
            while let Some(m) = s.receive()? {
                seen += 1;
                if usage0.is_none() && m.step >= WARMUP {
                    usage0 = Some(usage());
                }
            }
        }
        if seen > before {
            heard = Instant::now();
        } else if heard.elapsed() > PEER_SILENCE {
            bail!("monitor: {seen} of {expected} commands, then silence");
        }
    }
    let usage1 = usage();
    let usage0 = usage0.unwrap_or(usage1);
    println!("usage {} {}", usage1.0 - usage0.0, usage1.1 - usage0.1);
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// The services only the alternative designs use
// ---------------------------------------------------------------------------------------------

/// `per-peer`: the wake-up service of peer `id` alone.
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

/// `last-rings`: step-done samples go to the physics *and* to every peer, so that only the
/// peer that completes the step wakes the physics up.
fn step_done_all_service(node: &IpcNode, run: &RunId, n: usize) -> Result<PubSubService<StepDoneMsg>> {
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

/// `last-rings`: the step-ready event carries the number of live peers as event id
/// (`COUNT_BASE + live`), so a peer knows how many step-done samples complete the step.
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

fn new_waitset(t: Transport) -> Result<Option<IoxWaitSet<IpcService>>> {
    Ok((t == Transport::WaitSet)
        .then(|| WaitSetBuilder::new().signal_handling_mode(SignalHandlingMode::Disabled).create::<IpcService>())
        .transpose()?)
}

// ---------------------------------------------------------------------------------------------
// Physics side
// ---------------------------------------------------------------------------------------------

/// The physics' half of a wake-up design.
trait PhysicsWake {
    /// Wakes the peers up: the states of a step are published.
    fn announce(&self) -> Result<()>;
    /// Waits until all of `pending` reported `step`; false on the deadline.
    fn wait_done(&self, step: u64, pending: &mut Vec<u32>, deadline: Instant) -> Result<bool>;
}

impl PhysicsWake for PhysicsLockstep {
    fn announce(&self) -> Result<()> {
        PhysicsLockstep::announce(self)?;
        Ok(())
    }
    fn wait_done(&self, step: u64, pending: &mut Vec<u32>, deadline: Instant) -> Result<bool> {
        Ok(self.wait_step_done(step, pending, deadline, |_| {})?)
    }
}

/// The physics' ports of the designs the library does not implement.
struct ManualPhysics {
    ready: Vec<IpcNotifier>,
    done_listener: IpcListener,
    done: Sub<StepDoneMsg>,
    waitset: Option<IoxWaitSet<IpcService>>,
    blocking: bool,
    _services: Vec<EventService>,
    _done_service: PubSubService<StepDoneMsg>,
}

impl ManualPhysics {
    fn new(node: &IpcNode, run: &RunId, t: Transport, n: usize) -> Result<Self> {
        let done_event = ipc::open_step_done_event(node, n)?;
        let done_service = if t == Transport::LastRings {
            step_done_all_service(node, run, n)?
        } else {
            ipc::open_step_done(node, n)?
        };
        let done = ipc::create_subscriber(node, &done_service, ipc::RECLAIM_TIMEOUT)?;
        let done_listener = ipc::create_listener(node, &done_event, ipc::RECLAIM_TIMEOUT)?;
        // Whom to notify, and with which event id.
        let targets: Vec<(EventService, EventId)> = match t {
            Transport::LastRings => vec![(step_ready_count_service(node, run, n)?, EventId::new(COUNT_BASE + n))],
            Transport::PerPeer => {
                (1..=n as u32).map(|id| Ok((wake_service(node, run, id)?, ipc::wake::STEP))).collect::<Result<_>>()?
            }
            _ => vec![(ipc::open_step_ready_event(node, n)?, ipc::wake::STEP)],
        };
        let mut services = vec![done_event];
        let mut ready = Vec::new();
        for (s, id) in targets {
            ready.push(ipc::create_notifier(node, &s, id, ipc::RECLAIM_TIMEOUT)?);
            services.push(s);
        }
        Ok(Self {
            ready,
            done_listener,
            done,
            waitset: new_waitset(t)?,
            blocking: t == Transport::Blocking,
            _services: services,
            _done_service: done_service,
        })
    }
}

/// A [`ManualPhysics`] with its listener attached to its WaitSet (if any) once for the whole
/// run: the guard borrows both, so it lives next to them rather than inside.
struct AttachedPhysics<'a> {
    m: &'a ManualPhysics,
    _guard: Option<WaitSetGuard<'a, 'a, IpcService>>,
}

impl<'a> AttachedPhysics<'a> {
    fn new(m: &'a ManualPhysics) -> Result<Self> {
        let guard = m.waitset.as_ref().map(|ws| ws.attach_notification(&m.done_listener)).transpose()?;
        Ok(Self { m, _guard: guard })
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

// ---------------------------------------------------------------------------------------------
// Peer side
// ---------------------------------------------------------------------------------------------

/// A peer's half of a wake-up design.
trait FollowerWake {
    /// Blocks until the physics announces something or `timeout` passes.
    fn wait(&self, timeout: Duration) -> Result<Wake>;
    /// Reports `step` done (the hello with [`ipc::HELLO_STEP`]).
    fn done(&self, step: u64, events: u32) -> Result<()>;
}

impl FollowerWake for FollowerLockstep {
    fn wait(&self, timeout: Duration) -> Result<Wake> {
        Ok(self.wait_ready(timeout)?)
    }
    fn done(&self, step: u64, events: u32) -> Result<()> {
        Ok(FollowerLockstep::done(self, step, events)?)
    }
}

/// A peer's ports of the designs the library does not implement.
struct ManualFollower {
    id: u32,
    ready: IpcListener,
    done: Pub<StepDoneMsg>,
    done_notifier: IpcNotifier,
    waitset: Option<IoxWaitSet<IpcService>>,
    blocking: bool,
    /// `last-rings`: the other peers' step-done samples.
    peers: Option<Sub<StepDoneMsg>>,
    /// `last-rings`: live peers of the step being worked on, from the wake-up.
    expected: Cell<usize>,
    /// `last-rings`: (step, bit mask of peer ids done) for the last two steps seen.
    seen: Cell<[(u64, u64); 2]>,
    _services: Vec<EventService>,
    _done_service: PubSubService<StepDoneMsg>,
}

impl ManualFollower {
    fn new(node: &IpcNode, run: &RunId, t: Transport, id: u32, n: usize) -> Result<Self> {
        let ready_service = match t {
            Transport::PerPeer => wake_service(node, run, id)?,
            Transport::LastRings => step_ready_count_service(node, run, n)?,
            _ => ipc::open_step_ready_event(node, n)?,
        };
        let done_event = ipc::open_step_done_event(node, n)?;
        let done_service = if t == Transport::LastRings {
            step_done_all_service(node, run, n)?
        } else {
            ipc::open_step_done(node, n)?
        };
        let ready = ipc::create_listener(node, &ready_service, ipc::RECLAIM_TIMEOUT)?;
        let done = ipc::create_publisher(node, &done_service, ipc::RECLAIM_TIMEOUT)?;
        let peers = (t == Transport::LastRings)
            .then(|| ipc::create_subscriber(node, &done_service, ipc::RECLAIM_TIMEOUT))
            .transpose()?;
        let done_notifier = ipc::create_notifier(node, &done_event, ipc::wake::DONE, ipc::RECLAIM_TIMEOUT)?;
        Ok(Self {
            id,
            ready,
            done,
            done_notifier,
            waitset: new_waitset(t)?,
            blocking: t == Transport::Blocking,
            peers,
            expected: Cell::new(0),
            seen: Cell::new([(u64::MAX, 0); 2]),
            _services: vec![ready_service, done_event],
            _done_service: done_service,
        })
    }
}

/// A [`ManualFollower`] with its listener attached to its WaitSet (if any) once for the run.
struct AttachedFollower<'a> {
    m: &'a ManualFollower,
    _guard: Option<WaitSetGuard<'a, 'a, IpcService>>,
}

impl<'a> AttachedFollower<'a> {
    fn new(m: &'a ManualFollower) -> Result<Self> {
        let guard = m.waitset.as_ref().map(|ws| ws.attach_notification(&m.ready)).transpose()?;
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
            } else {
                wake.record(id);
            }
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
        // Dekker: publish, full fence, then read. Of peers finishing at the same time at least
        // the one whose fence comes last sees all the others' samples, so the physics is
        // always woken, possibly twice.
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
