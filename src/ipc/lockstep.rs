//! The lockstep wake-up (see the module doc of [`crate::ipc`]): [`PhysicsLockstep`] announces a
//! step and collects the step-done of every follower, [`FollowerLockstep`] waits for the
//! announcement and reports its step done; [`Wake`] says what woke a follower up.

use std::time::{Duration, Instant};

use iceoryx2::prelude::EventId;

use super::error::{Result, ice, map_wait};
use super::node::IpcNode;
use super::payload::{HELLO_STEP, StepDoneMsg};
use super::port::{IpcListener, IpcNotifier, Pub, RECLAIM_TIMEOUT, Sub};
use super::port::{create_listener, create_notifier, create_publisher, create_subscriber, publish};
use super::service::{EventService, PubSubService, open_step_done, open_step_done_event, open_step_ready_event, wake};

/// How often a follower repeats its hello until it sees the first state. Short against a
/// human but long against a step, so the repeats cost nothing measurable.
pub const HELLO_RESEND: Duration = Duration::from_millis(20);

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
    ready: IpcNotifier,
    done_listener: IpcListener,
    done: Sub<StepDoneMsg>,
    _ready_service: EventService,
    _done_event: EventService,
    _done_service: PubSubService<StepDoneMsg>,
}

impl PhysicsLockstep {
    /// Opens the services and creates the ports for a fleet of `n` followers.
    pub fn new(node: &IpcNode, n: usize) -> Result<Self> {
        let ready_service = open_step_ready_event(node, n)?;
        let done_event = open_step_done_event(node, n)?;
        let done_service = open_step_done(node, n)?;
        let done = create_subscriber(node, &done_service, RECLAIM_TIMEOUT)?;
        let done_listener = create_listener(node, &done_event, RECLAIM_TIMEOUT)?;
        let ready = create_notifier(node, &ready_service, wake::STEP, RECLAIM_TIMEOUT)?;
        Ok(Self {
            ready,
            done_listener,
            done,
            _ready_service: ready_service,
            _done_event: done_event,
            _done_service: done_service,
        })
    }

    /// Wakes the followers up: the states of a step are published. Call it after the last
    /// state was sent. Returns the number of listeners reached.
    pub fn announce(&self) -> Result<usize> {
        self.ready.notify().map_err(ice("notify step-ready"))
    }

    /// Wakes everyone up for a control message just published.
    pub fn announce_control(&self) -> Result<usize> {
        self.ready.notify_with_custom_event_id(wake::CONTROL).map_err(ice("notify step-ready (control)"))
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
            self.done_listener.timed_wait(|_| {}, deadline - now).map_err(map_wait)?;
        }
    }
}

/// A follower's end of the lockstep: it waits for the physics' announcement and reports every
/// step done.
#[derive(Debug)]
pub struct FollowerLockstep {
    id: u32,
    ready: IpcListener,
    done: Pub<StepDoneMsg>,
    done_notifier: IpcNotifier,
    _ready_service: EventService,
    _done_event: EventService,
    _done_service: PubSubService<StepDoneMsg>,
}

impl FollowerLockstep {
    /// Opens the services and creates the ports of follower `id` in a fleet of `n`.
    pub fn new(node: &IpcNode, id: u32, n: usize) -> Result<Self> {
        let ready_service = open_step_ready_event(node, n)?;
        let done_event = open_step_done_event(node, n)?;
        let done_service = open_step_done(node, n)?;
        let ready = create_listener(node, &ready_service, RECLAIM_TIMEOUT)?;
        let done = create_publisher(node, &done_service, RECLAIM_TIMEOUT)?;
        let done_notifier = create_notifier(node, &done_event, wake::DONE, RECLAIM_TIMEOUT)?;
        Ok(Self {
            id,
            ready,
            done,
            done_notifier,
            _ready_service: ready_service,
            _done_event: done_event,
            _done_service: done_service,
        })
    }

    /// The follower id.
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Blocks until the physics announces something or `timeout` passes. After a timeout at
    /// start-up the caller repeats its [`hello`](Self::hello); in the run, it checks whether
    /// the physics is still alive.
    pub fn wait_ready(&self, timeout: Duration) -> Result<Wake> {
        let mut got = Wake::default();
        self.ready.timed_wait(|a| got.record(a.id), timeout).map_err(map_wait)?;
        Ok(got)
    }

    /// Like [`wait_ready`](Self::wait_ready) but without blocking: collects what is pending.
    pub fn poll_ready(&self) -> Result<Wake> {
        let mut got = Wake::default();
        self.ready.try_wait(|a| got.record(a.id)).map_err(map_wait)?;
        Ok(got)
    }

    /// Reports `step` done, with the number of thrust events sent so far. Publish the step's
    /// thrust command *before* calling this: the physics reads the thrust services once it has
    /// every step-done, and the publish-then-publish order of one process is what guarantees
    /// that it then sees the command.
    pub fn done(&self, step: u64, events: u32) -> Result<()> {
        self.done_diverged(step, events, 0)
    }

    /// [`done`](Self::done), saying that the sample of `step` diverged: `diverged` is the
    /// [`Quantity::code`](crate::fleet::engine::Quantity::code) of its first number that is not finite
    /// (0 for none).
    pub fn done_diverged(&self, step: u64, events: u32, diverged: u32) -> Result<()> {
        publish(&self.done, StepDoneMsg { diverged, ..StepDoneMsg::new(step, self.id, events) })?;
        self.done_notifier.notify().map_err(ice("notify step-done"))?;
        Ok(())
    }

    /// Announces the follower before its first step; repeat every [`HELLO_RESEND`] until the
    /// first state arrives, since a hello sent before the physics subscribed is lost.
    pub fn hello(&self, events: u32) -> Result<()> {
        self.done(HELLO_STEP, events)
    }
}
