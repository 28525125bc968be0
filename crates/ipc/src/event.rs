//! Event services: the wake-up half of every data service.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::{EventId, ServiceName, ipc};
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::port_factory::event::PortFactory;

use crate::error::{IpcError, Result};
use crate::node::IpcNode;

/// Event id of an ordinary wake-up ("there is something for you").
pub(crate) const WAKE: EventId = EventId::new(0);
/// Event id iceoryx2 emits when a notifier of the service is dropped (its process exits).
pub(crate) const NOTIFIER_DROPPED: EventId = EventId::new(1);
/// Event id iceoryx2 emits when a dead notifier's node is cleaned up.
pub(crate) const NOTIFIER_DEAD: EventId = EventId::new(2);
const MAX_EVENT_ID: usize = 7;

/// How long opening a service is retried on transient failures (a concurrent creation or
/// cleanup by another process).
pub(crate) const OPEN_RETRY: Duration = Duration::from_secs(3);
/// How long creating a port is retried when the service is full: the first dead-node
/// cleanup between attempts frees the slots of crashed peers, so this can be short.
pub(crate) const PORT_RETRY: Duration = Duration::from_millis(300);

/// Retries `f` while `transient` says the failure may go away (another process creating the
/// same service, a dead node still holding a slot, ...), running a dead-node cleanup between
/// attempts.
pub(crate) fn retry<T, E>(
    node: &IpcNode,
    limit: Duration,
    op: &'static str,
    service: &str,
    mut f: impl FnMut() -> std::result::Result<T, E>,
    transient: impl Fn(&E) -> bool,
) -> Result<T>
where
    E: Into<crate::error::Iox2Error>,
{
    let deadline = Instant::now() + limit;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if transient(&e) && Instant::now() < deadline => {
                node.cleanup_dead_nodes();
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => return Err(IpcError::iox(op, service, e)),
        }
    }
}

pub(crate) fn service_name(name: &str) -> Result<ServiceName> {
    ServiceName::new(name).map_err(|_| IpcError::InvalidName {
        what: "service name",
        value: name.to_owned(),
        reason: "rejected by iceoryx2",
    })
}

fn event_transient(e: &EventOpenOrCreateError) -> bool {
    matches!(
        e,
        EventOpenOrCreateError::SystemInFlux
            | EventOpenOrCreateError::EventOpenError(
                EventOpenError::HangsInCreation
                    | EventOpenError::IsMarkedForDestruction
                    | EventOpenError::ServiceInCorruptedState
                    | EventOpenError::ExceedsMaxNumberOfNodes
                    | EventOpenError::DoesNotExist
            )
            | EventOpenOrCreateError::EventCreateError(
                EventCreateError::IsBeingCreatedByAnotherInstance
                    | EventCreateError::AlreadyExists
                    | EventCreateError::ServiceInCorruptedState
            )
    )
}

/// Opens or creates an event service with the crate-wide settings. `lifecycle` enables the
/// notifier-dropped / notifier-dead events (so listeners learn that a peer went away).
pub(crate) fn open_event(
    node: &IpcNode,
    name: &'static str,
    lifecycle: bool,
) -> Result<PortFactory<ipc::Service>> {
    let svc = service_name(name)?;
    let l = node.config().limits();
    retry(
        node,
        OPEN_RETRY,
        "open event service",
        name,
        || {
            let b = node
                .iox()
                .service_builder(&svc)
                .event()
                .max_nodes(l.max_nodes)
                .max_listeners(l.max_ports_per_service)
                .max_notifiers(l.max_ports_per_service)
                .event_id_max_value(MAX_EVENT_ID)
                .disable_notifier_created_event()
                .disable_deadline();
            let b = if lifecycle {
                b.notifier_dropped_event(NOTIFIER_DROPPED)
                    .notifier_dead_event(NOTIFIER_DEAD)
            } else {
                b.disable_notifier_dropped_event()
                    .disable_notifier_dead_event()
            };
            b.open_or_create()
        },
        event_transient,
    )
}

/// What [`Wakeup::drain`] found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Drained {
    /// Ordinary wake-ups (coalesced count).
    pub wakes: u64,
    /// A notifier of the service went away (its process exited, or died and was cleaned up).
    pub peer_gone: bool,
}

impl Drained {
    /// Whether anything at all was pending.
    pub fn any(&self) -> bool {
        self.wakes > 0 || self.peer_gone
    }
}

/// The listening end of a wake-up event service. Attach it to a
/// [`WaitLoop`](crate::WaitLoop), or wait on it directly.
#[derive(Debug)]
pub struct Wakeup {
    pub(crate) listener: Listener<ipc::Service>,
    service: &'static str,
}

impl Wakeup {
    pub(crate) fn new(
        factory: &PortFactory<ipc::Service>,
        node: &IpcNode,
        service: &'static str,
    ) -> Result<Self> {
        let listener = retry(
            node,
            PORT_RETRY,
            "create listener",
            service,
            || factory.listener_builder().create(),
            |e| {
                matches!(
                    e,
                    iceoryx2::port::listener::ListenerCreateError::ExceedsMaxSupportedListeners
                )
            },
        )?;
        Ok(Self { listener, service })
    }

    /// The event service this listens to.
    pub fn service(&self) -> &'static str {
        self.service
    }

    /// Consumes all pending notifications without blocking.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the listener fails.
    pub fn drain(&self) -> Result<Drained> {
        let mut d = Drained::default();
        self.listener
            .try_wait(|a| record(&mut d, a))
            .map_err(|e| IpcError::iox("drain listener", self.service, e))?;
        Ok(d)
    }

    /// Waits up to `timeout` for a notification, then consumes all pending ones. A signal
    /// interrupting the wait returns early with nothing drained (check
    /// [`termination_requested`](crate::termination_requested)).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the listener fails.
    pub fn wait(&self, timeout: Duration) -> Result<Drained> {
        let mut d = Drained::default();
        match self.listener.timed_wait(|a| record(&mut d, a), timeout) {
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(d),
            Err(e) => Err(IpcError::iox("wait on listener", self.service, e)),
        }
    }
}

fn record(d: &mut Drained, a: iceoryx2::prelude::EventActivation) {
    if a.id == NOTIFIER_DROPPED || a.id == NOTIFIER_DEAD {
        d.peer_gone = true;
    } else {
        d.wakes += a.count;
    }
}

/// The notifying end of a wake-up event service.
#[derive(Debug)]
pub(crate) struct Bell {
    pub(crate) notifier: Notifier<ipc::Service>,
    service: &'static str,
}

impl Bell {
    pub(crate) fn new(
        factory: &PortFactory<ipc::Service>,
        node: &IpcNode,
        service: &'static str,
    ) -> Result<Self> {
        let notifier = retry(
            node,
            PORT_RETRY,
            "create notifier",
            service,
            || factory.notifier_builder().default_event_id(WAKE).create(),
            |e| {
                matches!(
                    e,
                    iceoryx2::port::notifier::NotifierCreateError::ExceedsMaxSupportedNotifiers
                )
            },
        )?;
        Ok(Self { notifier, service })
    }

    /// Wakes every listener; returns how many were reached.
    pub(crate) fn ring(&self) -> Result<usize> {
        self.notifier
            .notify()
            .map_err(|e| IpcError::iox("notify", self.service, e))
    }
}
