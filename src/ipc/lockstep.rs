//! The lockstep wake-up (see the module doc of [`crate`]): [`PhysicsLockstep`] announces a
//! step and collects the step-done of every follower, [`FollowerLockstep`] waits for the
//! announcement and reports its step done; [`Wake`] says what woke a follower up. How a process
//! is woken is a [`Wakeup`] mechanism: a futex word in the run's shared memory (the default) or
//! iceoryx2's socket events; the data (the [`StepDoneMsg`] samples, the states) is the same.

use std::cell::Cell;
use std::time::{Duration, Instant};

use iceoryx2::prelude::EventId;

use super::error::{Result, ice, map_wait};
use super::futex::{FutexPage, Seen};
use super::node::IpcNode;
use super::payload::{HELLO_STEP, StepDoneMsg};
use super::port::{IpcListener, IpcNotifier, Pub, RECLAIM_TIMEOUT, Sub};
use super::port::{create_listener, create_notifier, create_publisher, create_subscriber, publish};
use super::run_id::RunId;
use super::service::{EventService, PubSubService, open_step_done, open_step_done_event, open_step_ready_event, wake};

/// How often a follower repeats its hello until it sees the first state. Short against a
/// human but long against a step, so the repeats cost nothing measurable.
pub const HELLO_RESEND: Duration = Duration::from_millis(20);

/// How the processes of a lockstep run wake each other up. Every process of a run must use the
/// same one (the launcher passes it to every role).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wakeup {
    /// iceoryx2 0.10's events: a Unix datagram socket per listener, 7 system calls per blocking
    /// wait (the mechanism before the futex page; kept to measure against).
    Sockets,
    /// A futex word per direction in one page of shared memory every process of the run maps
    /// (`ipc::futex`): one `FUTEX_WAKE` for all followers, one `FUTEX_WAIT` per wait, and only
    /// the last follower to finish wakes the physics.
    #[default]
    Futex,
}

impl Wakeup {
    /// Every mechanism, for the command line.
    pub const ALL: [Wakeup; 2] = [Wakeup::Sockets, Wakeup::Futex];

    /// The name on the command line and in benchmarks.
    pub fn name(self) -> &'static str {
        match self {
            Wakeup::Sockets => "sockets",
            Wakeup::Futex => "futex",
        }
    }
}

/// The wake-up settings of a run: the mechanism, how long to spin before blocking, and the
/// scheduling class the woken processes run in.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct WakeupConfig {
    /// The mechanism.
    pub mechanism: Wakeup,
    /// Spin (look without a system call) this long before blocking, futex only; zero (the
    /// default) blocks at once. Only worth it with a core per process: on fewer cores a spinner
    /// steals the time slice of the process it waits for.
    pub spin: Duration,
    /// Run the physics and the followers under `SCHED_FIFO` at this priority (1–99), so that a
    /// woken process runs at once instead of after whatever else the machine runs (`None`, the
    /// default: the ordinary scheduler). Needs root or `RLIMIT_RTPRIO`.
    pub rt_priority: Option<u8>,
}

impl WakeupConfig {
    /// `mechanism`, blocking at once, ordinary scheduling.
    pub fn blocking(mechanism: Wakeup) -> Self {
        WakeupConfig { mechanism, spin: Duration::ZERO, rt_priority: None }
    }
}

/// What woke a follower up.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Wake {
    /// New states were announced.
    pub step: bool,
    /// A control message was announced.
    pub control: bool,
    /// The physics' notifier went away.
    pub physics_gone: bool,
}

impl Wake {
    /// Notes one activation seen on `step-ready`; ids of no meaning here are ignored.
    pub fn record(&mut self, id: EventId) {
        self.step |= id == wake::STEP;
        self.control |= id == wake::CONTROL;
        self.physics_gone |= id == wake::PHYSICS_GONE;
    }

    /// Nothing arrived before the timeout.
    pub fn timed_out(&self) -> bool {
        !(self.step || self.control || self.physics_gone)
    }
}

/// The physics' end of the lockstep: it announces every step and collects the step-done of
/// every live follower.
#[derive(Debug)]
pub struct PhysicsLockstep {
    done: Sub<StepDoneMsg>,
    wake: PhysicsWake,
    spin: Duration,
    _done_service: PubSubService<StepDoneMsg>,
}

/// The physics' wake-up ports of one mechanism.
#[derive(Debug)]
#[expect(clippy::large_enum_variant, reason = "one per process, built once: no array of them to bloat")]
enum PhysicsWake {
    Sockets { ready: IpcNotifier, done_listener: IpcListener, _ready_service: EventService, _done_event: EventService },
    Futex(FutexPage),
}

impl PhysicsLockstep {
    /// Opens the services and creates the ports for a fleet of `n` followers, woken by
    /// `wakeup`.
    pub fn new(node: &IpcNode, n: usize, wakeup: WakeupConfig) -> Result<Self> {
        let done_service = open_step_done(node, n)?;
        let done = create_subscriber(node, &done_service, RECLAIM_TIMEOUT)?;
        let wake = match wakeup.mechanism {
            Wakeup::Sockets => {
                let ready_service = open_step_ready_event(node, n)?;
                let done_event = open_step_done_event(node, n)?;
                let done_listener = create_listener(node, &done_event, RECLAIM_TIMEOUT)?;
                let ready = create_notifier(node, &ready_service, wake::STEP, RECLAIM_TIMEOUT)?;
                PhysicsWake::Sockets { ready, done_listener, _ready_service: ready_service, _done_event: done_event }
            }
            Wakeup::Futex => PhysicsWake::Futex(FutexPage::open(&RunId::of_config(node.config())?)?),
        };
        Ok(Self { done, wake, spin: wakeup.spin, _done_service: done_service })
    }

    /// Wakes the followers up: the states of a step are published. Call it after the last
    /// state was sent. Returns the number of listeners (sockets) or waiters (futex) reached.
    pub fn announce(&self) -> Result<usize> {
        match &self.wake {
            PhysicsWake::Sockets { ready, .. } => ready.notify().map_err(ice("notify step-ready")),
            PhysicsWake::Futex(page) => page.announce(),
        }
    }

    /// Wakes everyone up for a control message just published.
    pub fn announce_control(&self) -> Result<usize> {
        match &self.wake {
            PhysicsWake::Sockets { ready, .. } => {
                ready.notify_with_custom_event_id(wake::CONTROL).map_err(ice("notify step-ready (control)"))
            }
            PhysicsWake::Futex(page) => page.announce_control(),
        }
    }

    /// Waits until every follower in `pending` has reported `step` done, or until `deadline`.
    /// Reported followers are removed from `pending`; `on_msg` sees every sample received,
    /// whatever its step (hellos and late or rejoining followers included), so the caller can
    /// take a restarted follower back. Returns `true` when `pending` became empty, `false` on
    /// the deadline. Use [`HELLO_STEP`] as `step` to wait for the start-up hellos.
    ///
    /// Wake-ups are only a hint: the samples decide, so a wake-up for another reason (a
    /// follower leaving, a duplicate) just leads to waiting again for the time that is left.
    pub fn wait_step_done(
        &self,
        step: u64,
        pending: &mut Vec<u32>,
        deadline: Instant,
        mut on_msg: impl FnMut(&StepDoneMsg),
    ) -> Result<bool> {
        loop {
            // Before the samples are read: an arrival after this makes the futex wait return
            // at once (see `FutexPage::wait_arrivals`).
            let seen = match &self.wake {
                PhysicsWake::Futex(page) => page.arrivals(),
                PhysicsWake::Sockets { .. } => 0,
            };
            while let Some(sample) = self.done.receive().map_err(ice("receive step-done"))? {
                let msg = *sample;
                on_msg(&msg);
                if msg.step == step
                    && let Some(pos) = pending.iter().position(|&id| id == msg.id)
                {
                    pending.swap_remove(pos);
                }
            }
            if pending.is_empty() {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(false);
            }
            match &self.wake {
                PhysicsWake::Sockets { done_listener, .. } => {
                    done_listener.timed_wait(|_| {}, deadline - now).map_err(map_wait)?;
                }
                PhysicsWake::Futex(page) => page.wait_arrivals(seen, pending.len(), deadline, self.spin)?,
            }
        }
    }
}

impl Drop for PhysicsLockstep {
    /// Tells the followers that the physics is gone, as a dropped socket notifier does
    /// (`notifier_dropped_event`).
    fn drop(&mut self) {
        if let PhysicsWake::Futex(page) = &self.wake {
            let _ = page.close();
        }
    }
}

/// A follower's end of the lockstep: it waits for the physics' announcement and reports every
/// step done.
#[derive(Debug)]
pub struct FollowerLockstep {
    id: u32,
    done: Pub<StepDoneMsg>,
    wake: FollowerWake,
    spin: Duration,
    _done_service: PubSubService<StepDoneMsg>,
}

/// A follower's wake-up ports of one mechanism.
#[derive(Debug)]
#[expect(clippy::large_enum_variant, reason = "one per process, built once: no array of them to bloat")]
enum FollowerWake {
    Sockets {
        ready: IpcListener,
        done_notifier: IpcNotifier,
        _ready_service: EventService,
        _done_event: EventService,
    },
    Futex {
        page: FutexPage,
        // What the last wait saw; a cell because waiting is `&self` like a listener's.
        seen: Cell<Seen>,
    },
}

impl FollowerLockstep {
    /// Opens the services and creates the ports of follower `id` in a fleet of `n`, woken by
    /// `wakeup`.
    pub fn new(node: &IpcNode, id: u32, n: usize, wakeup: WakeupConfig) -> Result<Self> {
        let done_service = open_step_done(node, n)?;
        let done = create_publisher(node, &done_service, RECLAIM_TIMEOUT)?;
        let wake = match wakeup.mechanism {
            Wakeup::Sockets => {
                let ready_service = open_step_ready_event(node, n)?;
                let done_event = open_step_done_event(node, n)?;
                let ready = create_listener(node, &ready_service, RECLAIM_TIMEOUT)?;
                let done_notifier = create_notifier(node, &done_event, wake::DONE, RECLAIM_TIMEOUT)?;
                FollowerWake::Sockets { ready, done_notifier, _ready_service: ready_service, _done_event: done_event }
            }
            Wakeup::Futex => {
                let page = FutexPage::open(&RunId::of_config(node.config())?)?;
                // Only announcements from now on wake it: what came before is in the history of
                // the fleet's states, which the follower reads at its first wake-up anyway.
                let seen = Cell::new(page.seen());
                FollowerWake::Futex { page, seen }
            }
        };
        Ok(Self { id, done, wake, spin: wakeup.spin, _done_service: done_service })
    }

    /// The follower id.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Blocks until the physics announces something or `timeout` passes. After a timeout at
    /// start-up the caller repeats its [`hello`](Self::hello); in the run, it checks whether
    /// the physics is still alive.
    pub fn wait_ready(&self, timeout: Duration) -> Result<Wake> {
        match &self.wake {
            FollowerWake::Sockets { ready, .. } => {
                let mut got = Wake::default();
                ready.timed_wait(|a| got.record(a.id), timeout).map_err(map_wait)?;
                Ok(got)
            }
            FollowerWake::Futex { page, seen } => {
                let mut s = seen.get();
                let got = page.wait_announced(&mut s, timeout, self.spin);
                seen.set(s);
                // A closed physics is told (`FutexPage::close`), a killed one is not: the
                // caller's silence timeout asks node liveness then.
                got.map(|a| Wake { step: a.any && !a.gone, control: a.control, physics_gone: a.gone })
            }
        }
    }

    /// Like [`wait_ready`](Self::wait_ready) but without blocking: collects what is pending.
    pub fn poll_ready(&self) -> Result<Wake> {
        match &self.wake {
            FollowerWake::Sockets { ready, .. } => {
                let mut got = Wake::default();
                ready.try_wait(|a| got.record(a.id)).map_err(map_wait)?;
                Ok(got)
            }
            FollowerWake::Futex { .. } => self.wait_ready(Duration::ZERO),
        }
    }

    /// Reports `step` done, with the number of thrust events sent so far. Publish the step's
    /// thrust command *before* calling this: the physics reads the thrust services once it has
    /// every step-done, and the publish-then-publish order of one process is what guarantees
    /// that it then sees the command.
    pub fn done(&self, step: u64, events: u32) -> Result<()> {
        self.done_diverged(step, events, 0)
    }

    /// [`done`](Self::done), saying that the sample of `step` diverged: `diverged` is the
    /// [`Quantity::code`](muv_fleet::engine::Quantity::code) of its first number that is not finite
    /// (0 for none).
    pub fn done_diverged(&self, step: u64, events: u32, diverged: u32) -> Result<()> {
        publish(&self.done, StepDoneMsg { diverged, ..StepDoneMsg::new(step, self.id, events) })?;
        // After the sample is sent: a woken physics must find it.
        match &self.wake {
            FollowerWake::Sockets { done_notifier, .. } => {
                done_notifier.notify().map_err(ice("notify step-done"))?;
            }
            FollowerWake::Futex { page, .. } => page.arrive()?,
        }
        Ok(())
    }

    /// Announces the follower before its first step; repeat every [`HELLO_RESEND`] until the
    /// first state arrives, since a hello sent before the physics subscribed is lost.
    pub fn hello(&self, events: u32) -> Result<()> {
        self.done(HELLO_STEP, events)
    }
}

/// Wake-ups with nothing behind them, on both directions of a run's lockstep: what a signal, a
/// stray notification or a duplicate would do. For tests (the lost-wake-up torture test pokes a
/// run with it at random); a run never needs it.
#[derive(Debug)]
pub struct SpuriousWaker {
    wake: SpuriousWake,
}

#[derive(Debug)]
#[expect(clippy::large_enum_variant, reason = "one per process, built once: no array of them to bloat")]
enum SpuriousWake {
    Sockets { ready: IpcNotifier, done: IpcNotifier, _ready_service: EventService, _done_event: EventService },
    Futex(FutexPage),
}

impl SpuriousWaker {
    /// Joins the lockstep of a fleet of `n` on `node` with its own notifiers (sockets) or its
    /// own mapping of the page (futex).
    pub fn new(node: &IpcNode, n: usize, wakeup: Wakeup) -> Result<Self> {
        let wake = match wakeup {
            Wakeup::Sockets => {
                let ready_service = open_step_ready_event(node, n)?;
                let done_event = open_step_done_event(node, n)?;
                let ready = create_notifier(node, &ready_service, wake::STEP, RECLAIM_TIMEOUT)?;
                let done = create_notifier(node, &done_event, wake::DONE, RECLAIM_TIMEOUT)?;
                SpuriousWake::Sockets { ready, done, _ready_service: ready_service, _done_event: done_event }
            }
            Wakeup::Futex => SpuriousWake::Futex(FutexPage::open(&RunId::of_config(node.config())?)?),
        };
        Ok(Self { wake })
    }

    /// Wakes every follower and the physics, with no new sample anywhere.
    pub fn poke(&self) -> Result<()> {
        match &self.wake {
            SpuriousWake::Sockets { ready, done, .. } => {
                ready.notify().map_err(ice("notify step-ready (spurious)"))?;
                done.notify().map_err(ice("notify step-done (spurious)"))?;
                Ok(())
            }
            SpuriousWake::Futex(page) => page.spurious(),
        }
    }
}
