//! The services of a run: their names (`muv/<run>/…`) and one `open_*` function each, so that
//! every process opens every service with identical settings (iceoryx2 treats the settings of an
//! open as minimum requirements, and the first process to create a service fixes them for the
//! whole run).

use iceoryx2::prelude::ServiceName;
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe};

use super::error::{IpcError, Result, ice};
use super::node::{IpcNode, IpcService};
use super::payload::{ControlMsg, DeliveryMsg, DiagnosisMsg, StateMsg, StepDoneMsg, ThrustMsg};
use super::run_id::RunId;

/// A publish-subscribe service of a run, carrying payload `T`.
pub type PubSubService<T> = publish_subscribe::PortFactory<IpcService, T, ()>;
/// An Event service of a run.
pub type EventService = event_factory::PortFactory<IpcService>;

/// The publish-subscribe services a process holds open for a run, named by what they carry: a
/// port factory that goes closes its service for the process, so a process keeps these as long
/// as the ports made from them (and drops them before its node).
#[derive(Default)]
pub struct Services {
    /// The fleet's states (`fleet/state`), once opened.
    pub fleet: Option<PubSubService<[StateMsg]>>,
    /// Thrust commands (`vehicle/<id>/thrust`), in the order opened.
    pub thrust: Vec<PubSubService<ThrustMsg>>,
    /// Link deliveries (`link/to/<id>`), in the order opened.
    pub deliveries: Vec<PubSubService<DeliveryMsg>>,
    /// Diagnoses (`vehicle/<id>/diagnosis`), in the order opened.
    pub diagnoses: Vec<PubSubService<DiagnosisMsg>>,
    /// The run's control service.
    pub control: Option<PubSubService<ControlMsg>>,
}

/// `muv/<run>/fleet/state`: every vehicle's state of a sample, in one sample.
pub fn fleet_state_service(run: &RunId) -> String {
    format!("muv/{}/fleet/state", run.name())
}

/// `muv/<run>/vehicle/<id>/thrust`: the event-triggered commands of follower `id`.
pub fn thrust_service(run: &RunId, id: u32) -> String {
    format!("muv/{}/vehicle/{id}/thrust", run.name())
}

/// `muv/<run>/link/to/<id>`: the packets the links delivered to follower `id`.
pub fn delivery_service(run: &RunId, id: u32) -> String {
    format!("muv/{}/link/to/{id}", run.name())
}

/// `muv/<run>/vehicle/<id>/diagnosis`: what follower `id` is told of its thrusters.
pub fn diagnosis_service(run: &RunId, id: u32) -> String {
    format!("muv/{}/vehicle/{id}/diagnosis", run.name())
}

/// `muv/<run>/step-done`: the step-done samples of all followers (publish-subscribe), and the
/// Event service of the same name that wakes the physics up.
pub fn step_done_service(run: &RunId) -> String {
    format!("muv/{}/step-done", run.name())
}

/// `muv/<run>/step-ready`: the Event service by which the physics wakes the followers up.
pub fn step_ready_service(run: &RunId) -> String {
    format!("muv/{}/step-ready", run.name())
}

/// `muv/<run>/control`: start, stop, physics gone.
pub fn control_service(run: &RunId) -> String {
    format!("muv/{}/control", run.name())
}

fn service_name(name: &str) -> Result<ServiceName> {
    ServiceName::new(name).map_err(|e| IpcError::InvalidName { name: name.to_owned(), reason: format!("{e:?}") })
}

/// Event ids on `step-ready`.
pub mod wake {
    use iceoryx2::prelude::EventId;
    /// The states of a new step are published.
    pub const STEP: EventId = EventId::new(0);
    /// A [`super::ControlMsg`] was published.
    pub const CONTROL: EventId = EventId::new(1);
    /// The physics' notifier was dropped or found dead: the physics is gone.
    pub const PHYSICS_GONE: EventId = EventId::new(2);
    /// On `step-done`: a follower's step is done.
    pub const DONE: EventId = EventId::new(0);
    /// On `step-done`: a follower's notifier was dropped or found dead.
    pub const FOLLOWER_GONE: EventId = EventId::new(1);
    /// Largest id in use; the services are created with it as maximum.
    pub const MAX: usize = 3;
}

/// Nodes that may hold a service open at once: physics, launcher, monitor, n followers, and one
/// restarted follower whose dead predecessor has not been cleaned up yet.
fn max_nodes(n: usize) -> usize {
    n + 4
}

/// Buffer of a subscriber of a thrust service. The physics drains it every step, but the
/// monitor is not in the lockstep and may lag: 1024 events (10 s of a sample-every-step
/// controller at dt = 0.01 s) before its `seq` check reports a loss. Costs ~0.4 MB per follower.
pub const THRUST_BUFFER: usize = 1024;

/// The states of a sample in the [`open_fleet_state`] sample: the leader's, then each
/// follower's in the scenario's order (`n + 1` of them).
pub fn fleet_len(n: usize) -> usize {
    n + 1
}

/// `muv/<run>/fleet/state`: one sample per step holding every vehicle's [`StateMsg`] (a slice
/// of [`fleet_len`]: the leader first, then the followers in the scenario's order), written once
/// by the physics and read in place by every process that needs any of them, so that a
/// follower takes one sample a step whatever its number of neighbours. One publisher (the
/// physics; on an agent, the agent); up to n+3 subscribers (each follower process, the
/// monitor, the bridge, one restarted follower); history 1 so a restarted follower reads the
/// current states as soon as it subscribes; safe overflow so a stalled reader never blocks the
/// physics, and only the latest sample matters.
pub fn open_fleet_state(node: &IpcNode, n: usize) -> Result<PubSubService<[StateMsg]>> {
    let run = RunId::of_config(node.config())?;
    let name = fleet_state_service(&run);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<[StateMsg]>()
        .max_publishers(1)
        .max_subscribers(n + 3)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(4)
        .subscriber_max_borrowed_samples(2)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/vehicle/<id>/thrust`. Exactly one publisher (one controller per vehicle: a
/// zombie that wakes up again must not fight its replacement; a restarted follower takes over
/// the slot once the dead one is cleaned up, see [`create_publisher`](super::create_publisher));
/// subscribers physics and monitor; history 1 so a late subscriber still gets the command in force; buffer
/// [`THRUST_BUFFER`] with safe overflow, so a lagging monitor costs it messages (which `seq`
/// reveals) rather than blocking a controller.
pub fn open_thrust(node: &IpcNode, id: u32, n: usize) -> Result<PubSubService<ThrustMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = thrust_service(&run, id);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<ThrustMsg>()
        .max_publishers(1)
        .max_subscribers(2)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(THRUST_BUFFER)
        .subscriber_max_borrowed_samples(2)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// Room per neighbour edge in a subscriber of a delivery service: 1024 packets, 10 s of one
/// packet per sample at dt = 0.01 s. The follower drains it every sample, but the monitor is
/// not in the lockstep and may lag by hundreds of samples, and a FIFO link can deliver several
/// packets of one edge in one sample.
pub const DELIVERY_BUFFER_PER_EDGE: usize = 1024;

/// Buffer of a subscriber of the delivery service of a follower with `neighbours` edges.
pub fn delivery_buffer(neighbours: usize) -> usize {
    DELIVERY_BUFFER_PER_EDGE * neighbours.max(1)
}

/// `muv/<run>/link/to/<id>`. One publisher (the physics, which plays the water); subscribers
/// the follower, the monitor and one restarted follower; a buffer of [`delivery_buffer`]
/// (`neighbours`: the receiver's edges), ~184 kB per edge and subscriber; no history: a
/// restarted follower starts from the states of its restart sample, not from old packets. Safe
/// overflow so a lagging reader never blocks the physics; every message carries its
/// receiver's `seq`, so a packet lost in a full buffer is seen and is an error (follower) or a
/// counted gap (monitor), never a silent drop.
pub fn open_delivery(node: &IpcNode, id: u32, n: usize, neighbours: usize) -> Result<PubSubService<DeliveryMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = delivery_service(&run, id);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<DeliveryMsg>()
        .max_publishers(1)
        .max_subscribers(3)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(delivery_buffer(neighbours))
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// Buffer of a subscriber of a diagnosis service: the physics sends at most one diagnosis of a
/// follower per sample, and only the newest matters, so a follower that lags (a real-time
/// stall) loses old ones, never the last.
pub const DIAGNOSIS_BUFFER: usize = 16;

/// `muv/<run>/vehicle/<id>/diagnosis` (fault-aware runs with thruster faults only). One
/// publisher (the physics, which knows the faults); subscribers the follower and one restarted
/// follower; buffer [`DIAGNOSIS_BUFFER`]; no history: the physics sends a restarted follower the
/// current diagnosis at every sample until its first step-done, and the new process waits for
/// the diagnosis of a sample before it runs its first. Safe overflow: a stalled reader never
/// blocks the physics.
pub fn open_diagnosis(node: &IpcNode, id: u32, n: usize) -> Result<PubSubService<DiagnosisMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = diagnosis_service(&run, id);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<DiagnosisMsg>()
        .max_publishers(1)
        .max_subscribers(2)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(DIAGNOSIS_BUFFER)
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/step-done` (publish-subscribe). n publishers (one per follower; a restart takes
/// over its predecessor's slot), one subscriber (the physics) with a buffer of 2n, i.e. two
/// full steps of acknowledgements, so a physics that is late by a step loses none; no history:
/// hellos are repeated instead.
pub fn open_step_done(node: &IpcNode, n: usize) -> Result<PubSubService<StepDoneMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = step_done_service(&run);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<StepDoneMsg>()
        .max_publishers(n.max(1))
        .max_subscribers(1)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size((2 * n).max(2))
        .subscriber_max_borrowed_samples(2)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/control`. Publishers launcher and physics; subscribers everyone (physics,
/// launcher, monitor, n followers, one restart); history 1 so that a process that subscribes
/// after the start message still gets it.
pub fn open_control(node: &IpcNode, n: usize) -> Result<PubSubService<ControlMsg>> {
    let run = RunId::of_config(node.config())?;
    let name = control_service(&run);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<ControlMsg>()
        .max_publishers(2)
        .max_subscribers(n + 4)
        .max_nodes(max_nodes(n))
        .subscriber_max_buffer_size(4)
        .subscriber_max_borrowed_samples(2)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(ice(format!("open service {name}")))
}

/// `muv/<run>/step-ready` (event, `--wakeup sockets` only). Notifiers physics and launcher (the launcher wakes everyone
/// up for a control message); listeners n followers, the monitor and one restart. When the
/// physics' notifier is dropped or found dead every listener gets [`wake::PHYSICS_GONE`], so
/// followers stop waiting at once after a clean physics exit.
///
/// Every listener costs one more process wake-up per step (~9 µs of round trip on the 2-core
/// machine, `cargo bench --bench transport -- --monitor listen` vs `poll`): a process that does
/// not take part in the step, like the monitor, should rather look every few milliseconds.
pub fn open_step_ready_event(node: &IpcNode, n: usize) -> Result<EventService> {
    let run = RunId::of_config(node.config())?;
    let name = step_ready_service(&run);
    node.service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(2)
        .max_listeners(n + 2)
        .max_nodes(max_nodes(n))
        .event_id_max_value(wake::MAX)
        .notifier_dropped_event(wake::PHYSICS_GONE)
        .notifier_dead_event(wake::PHYSICS_GONE)
        .disable_notifier_created_event()
        .disable_deadline()
        .open_or_create()
        .map_err(ice(format!("open event service {name}")))
}

/// `muv/<run>/step-done` (event, `--wakeup sockets` only). Notifiers the n followers, a
/// restarted one whose predecessor is not cleaned up yet and one outside waker (a test's
/// [`SpuriousWaker`](super::SpuriousWaker)); one listener (the physics). A
/// follower's notifier going away wakes the physics up with [`wake::FOLLOWER_GONE`], so a clean
/// follower exit does not cost a step deadline.
pub fn open_step_done_event(node: &IpcNode, n: usize) -> Result<EventService> {
    let run = RunId::of_config(node.config())?;
    let name = step_done_service(&run);
    node.service_builder(&service_name(&name)?)
        .event()
        .max_notifiers(n + 2)
        .max_listeners(1)
        .max_nodes(max_nodes(n))
        .event_id_max_value(wake::MAX)
        .notifier_dropped_event(wake::FOLLOWER_GONE)
        .notifier_dead_event(wake::FOLLOWER_GONE)
        .disable_notifier_created_event()
        .disable_deadline()
        .open_or_create()
        .map_err(ice(format!("open event service {name}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names() {
        let run = RunId::parse("muvtest_1_").expect("valid prefix");
        assert_eq!(fleet_state_service(&run), "muv/muvtest_1/fleet/state");
        assert_eq!(thrust_service(&run, 3), "muv/muvtest_1/vehicle/3/thrust");
        assert_eq!(step_done_service(&run), "muv/muvtest_1/step-done");
        assert_eq!(control_service(&run), "muv/muvtest_1/control");
        assert_eq!(delivery_service(&run, 2), "muv/muvtest_1/link/to/2");
        assert_eq!(diagnosis_service(&run, 4), "muv/muvtest_1/vehicle/4/diagnosis");
        assert_eq!(step_ready_service(&run), "muv/muvtest_1/step-ready");
    }
}
