//! Ports (publishers, subscribers, notifiers, listeners) whose creation survives a dead
//! predecessor, and the two ways a run moves a payload: [`publish`] and [`receive_latest`].

use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::{EventId, IceoryxSend, PortFactory, ZeroCopySend};

use super::error::{Result, ice};
use super::node::{IpcNode, IpcService};
use super::service::{EventService, PubSubService};

/// A publisher of payload `T`.
pub type Pub<T> = Publisher<IpcService, T, ()>;
/// A subscriber of payload `T`.
pub type Sub<T> = Subscriber<IpcService, T, ()>;
/// A listener of an Event service.
pub type IpcListener = Listener<IpcService>;
/// A notifier of an Event service.
pub type IpcNotifier = Notifier<IpcService>;

/// How long a port creation keeps reclaiming slots of dead nodes before it gives up.
pub const RECLAIM_TIMEOUT: Duration = Duration::from_secs(2);

/// Runs `create` until it succeeds; when it fails because the service is full (`is_full`), the
/// slot may still belong to a dead process (a killed follower whose restart is coming up), so
/// the dead nodes of the run are cleaned up and the creation retried, for at most `timeout`.
fn create_reclaiming<P, E>(
    node: &IpcNode,
    what: &str,
    timeout: Duration,
    is_full: impl Fn(&E) -> bool,
    mut create: impl FnMut() -> std::result::Result<P, E>,
) -> Result<P>
where
    E: std::error::Error + Send + Sync + 'static,
{
    let deadline = Instant::now() + timeout;
    loop {
        match create() {
            Ok(p) => return Ok(p),
            Err(e) if is_full(&e) && Instant::now() < deadline => {
                // Wait for another process that is cleaning the same dead node, then retry;
                // the 1 ms sleep bounds the retry rate when the slot is held by a live (hung)
                // process, which only the timeout ends.
                let _ = node.blocking_cleanup_dead_nodes(Duration::from_millis(50));
                std::thread::sleep(Duration::from_millis(1));
            }
            Err(e) => return Err(ice(what.to_owned())(e)),
        }
    }
}

/// Creates a publisher, taking over the slot of a dead predecessor if need be (a restarted
/// follower on a service with one publisher).
pub fn create_publisher<T: fmt::Debug + ZeroCopySend>(
    node: &IpcNode,
    service: &PubSubService<T>,
    timeout: Duration,
) -> Result<Pub<T>> {
    create_reclaiming(
        node,
        &format!("create publisher of {}", service.name()),
        timeout,
        |e| *e == PublisherCreateError::ExceedsMaxSupportedPublishers,
        || service.publisher_builder().create(),
    )
}

/// Creates a publisher of slices of up to `max_len` elements, taking over the slot of a dead
/// predecessor if need be.
pub fn create_slice_publisher<T: fmt::Debug + ZeroCopySend>(
    node: &IpcNode,
    service: &PubSubService<[T]>,
    max_len: usize,
    timeout: Duration,
) -> Result<Pub<[T]>> {
    create_reclaiming(
        node,
        &format!("create publisher of {}", service.name()),
        timeout,
        |e| *e == PublisherCreateError::ExceedsMaxSupportedPublishers,
        || service.publisher_builder().initial_max_slice_len(max_len).create(),
    )
}

/// Creates a subscriber, taking over the slot of a dead predecessor if need be.
pub fn create_subscriber<T: fmt::Debug + IceoryxSend + ?Sized>(
    node: &IpcNode,
    service: &PubSubService<T>,
    timeout: Duration,
) -> Result<Sub<T>> {
    create_reclaiming(
        node,
        &format!("create subscriber of {}", service.name()),
        timeout,
        |e| *e == SubscriberCreateError::ExceedsMaxSupportedSubscribers,
        || service.subscriber_builder().create(),
    )
}

/// Creates a notifier, taking over the slot of a dead predecessor if need be.
pub fn create_notifier(
    node: &IpcNode,
    service: &EventService,
    default_id: EventId,
    timeout: Duration,
) -> Result<IpcNotifier> {
    create_reclaiming(
        node,
        &format!("create notifier of {}", service.name()),
        timeout,
        |e| *e == NotifierCreateError::ExceedsMaxSupportedNotifiers,
        || service.notifier_builder().default_event_id(default_id).create(),
    )
}

/// Creates a listener, taking over the slot of a dead predecessor if need be.
pub fn create_listener(node: &IpcNode, service: &EventService, timeout: Duration) -> Result<IpcListener> {
    create_reclaiming(
        node,
        &format!("create listener of {}", service.name()),
        timeout,
        |e| *e == ListenerCreateError::ExceedsMaxSupportedListeners,
        || service.listener_builder().create(),
    )
}

/// Publishes `value`, written in place in shared memory (loan, write, send: no copy through a
/// socket). Returns the number of subscribers it reached.
pub fn publish<T: fmt::Debug + ZeroCopySend>(publisher: &Pub<T>, value: T) -> Result<usize> {
    let sample = publisher.loan_uninit().map_err(ice("loan a sample"))?;
    sample.write_payload(value).send().map_err(ice("send a sample"))
}

/// Publishes `values` as one slice sample, each written in place in shared memory. Returns the
/// number of subscribers it reached.
pub fn publish_slice<T: fmt::Debug + ZeroCopySend + Copy>(publisher: &Pub<[T]>, values: &[T]) -> Result<usize> {
    let sample = publisher.loan_slice_uninit(values.len()).map_err(ice("loan a sample"))?;
    sample.write_from_slice(values).send().map_err(ice("send a sample"))
}

/// The states of the newest fleet sample in `subscriber`'s buffer (older ones discarded) into
/// `latest`, by position; `false` if none was queued. A sample of another length than
/// `latest`'s is a foreign one and is an error.
pub fn receive_latest_slice<T: fmt::Debug + ZeroCopySend + Copy>(
    subscriber: &Sub<[T]>,
    latest: &mut [T],
) -> Result<bool> {
    let mut got = false;
    while let Some(sample) = subscriber.receive().map_err(ice("receive a sample"))? {
        let values: &[T] = &sample;
        if values.len() != latest.len() {
            return Err(super::error::IpcError::SliceLength { expected: latest.len(), got: values.len() });
        }
        latest.copy_from_slice(values);
        got = true;
    }
    Ok(got)
}

/// The newest sample in `subscriber`'s buffer, older ones discarded: a reader of states only
/// ever wants the latest one.
pub fn receive_latest<T: fmt::Debug + ZeroCopySend + Copy>(subscriber: &Sub<T>) -> Result<Option<T>> {
    let mut last = None;
    while let Some(sample) = subscriber.receive().map_err(ice("receive a sample"))? {
        last = Some(*sample);
    }
    Ok(last)
}
