//! The publish-subscribe services `model`, `results` and `control`, each paired with an event
//! service of the same name that the publisher rings after every send.

use std::cell::Cell;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::{Publisher as IoxPublisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber as IoxSubscriber, SubscriberCreateError};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo, SendError};
use iceoryx2::prelude::{AllocationStrategy, BackpressureStrategy, PortFactory as _, ipc};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;

use crate::error::{IpcError, Result};
use crate::event::{Bell, OPEN_RETRY, PORT_RETRY, Wakeup, open_event, retry, service_name};
use crate::node::IpcNode;

/// The publish-subscribe topics of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Topic {
    /// The object model, contour → everyone. History 1, newest wins (safe overflow).
    Model,
    /// Evaluation results, workers → aggregate. No overflow, bounded backpressure.
    Results,
    /// Authoritative control state (stop/cancel), anyone → everyone. History 1 per publisher.
    Control,
}

impl Topic {
    /// The iceoryx2 service name (the same name carries the paired event service).
    pub fn service_name(self) -> &'static str {
        match self {
            Topic::Model => "pushgrasp/model",
            Topic::Results => "pushgrasp/results",
            Topic::Control => "pushgrasp/control",
        }
    }
}

/// The QoS of one topic, derived from the configuration.
#[derive(Debug, Clone, Copy)]
struct Spec {
    history: usize,
    safe_overflow: bool,
    buffer: usize,
    max_publishers: usize,
    max_subscribers: usize,
    initial_slice: usize,
    /// Zero recipients or a full subscriber is an error.
    no_loss: bool,
}

impl Spec {
    fn of(topic: Topic, node: &IpcNode) -> Self {
        let cfg = node.config();
        let l = cfg.limits();
        match topic {
            Topic::Model => Spec {
                history: 1,
                safe_overflow: true,
                buffer: 1,
                max_publishers: l.model_publishers,
                max_subscribers: l.max_ports_per_service,
                initial_slice: cfg.model_slice(),
                no_loss: false,
            },
            Topic::Results => Spec {
                history: 0,
                safe_overflow: false,
                buffer: cfg.results_buffer(),
                max_publishers: l.results_publishers,
                max_subscribers: l.results_subscribers,
                initial_slice: 16 << 10,
                no_loss: true,
            },
            Topic::Control => Spec {
                history: 1,
                safe_overflow: true,
                // One history sample per control publisher must fit.
                buffer: l.control_publishers,
                max_publishers: l.control_publishers,
                max_subscribers: l.max_ports_per_service,
                initial_slice: 4 << 10,
                no_loss: false,
            },
        }
    }
}

type Factory = PortFactory<ipc::Service, [u8], ()>;

fn transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenOrCreateError as E;
    matches!(
        e,
        E::SystemInFlux
            | E::PublishSubscribeOpenError(
                PublishSubscribeOpenError::HangsInCreation
                    | PublishSubscribeOpenError::IsMarkedForDestruction
                    | PublishSubscribeOpenError::ServiceInCorruptedState
                    | PublishSubscribeOpenError::ExceedsMaxNumberOfNodes
                    | PublishSubscribeOpenError::DoesNotExist
            )
            | E::PublishSubscribeCreateError(
                PublishSubscribeCreateError::IsBeingCreatedByAnotherInstance
                    | PublishSubscribeCreateError::AlreadyExists
                    | PublishSubscribeCreateError::ServiceInCorruptedState
            )
    )
}

fn open(node: &IpcNode, topic: Topic, spec: &Spec) -> Result<Factory> {
    let name = topic.service_name();
    let svc = service_name(name)?;
    let l = node.config().limits();
    retry(
        node,
        OPEN_RETRY,
        "open publish-subscribe service",
        name,
        || {
            node.iox()
                .service_builder(&svc)
                .publish_subscribe::<[u8]>()
                .history_size(spec.history)
                .enable_safe_overflow(spec.safe_overflow)
                .subscriber_max_buffer_size(spec.buffer)
                .subscriber_max_borrowed_samples(1)
                .max_publishers(spec.max_publishers)
                .max_subscribers(spec.max_subscribers)
                .max_nodes(l.max_nodes)
                .open_or_create()
        },
        transient,
    )
}

/// Name of the "a subscriber joined" event service of a topic with history.
fn join_service(topic: Topic) -> Option<&'static str> {
    match topic {
        Topic::Model => Some("pushgrasp/model/join"),
        Topic::Control => Some("pushgrasp/control/join"),
        Topic::Results => None,
    }
}

/// Sending end of a topic. Every [`Publisher::send`] is followed by a wake-up of the
/// subscribers' [`Wakeup`]s.
///
/// For `model` and `control` the last sample is kept as history **in this publisher**: a
/// subscriber that joins later receives it only while this publisher is alive and after it
/// ran [`Publisher::refresh`] (iceoryx2 has no background thread; history is delivered when
/// the publisher updates its connections). Call `refresh` on every tick and when
/// [`Publisher::join_wakeup`] fires.
#[derive(Debug)]
pub struct Publisher {
    topic: Topic,
    spec: Spec,
    factory: Factory,
    publisher: IoxPublisher<ipc::Service, [u8], ()>,
    bell: Bell,
    join: Option<Wakeup>,
    subscribers_seen: Cell<usize>,
    max_payload: usize,
    backpressure: Duration,
}

impl Publisher {
    pub(crate) fn new(node: &IpcNode, topic: Topic) -> Result<Self> {
        let spec = Spec::of(topic, node);
        let factory = open(node, topic, &spec)?;
        let name = topic.service_name();
        let backpressure = node.config().backpressure();
        let publisher = retry(
            node,
            PORT_RETRY,
            "create publisher",
            name,
            || {
                let b = factory
                    .publisher_builder()
                    .initial_max_slice_len(spec.initial_slice)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .max_loaned_samples(1);
                if spec.no_loss {
                    b.backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                        .set_backpressure_handler(move |i: &BackpressureInfo| {
                            if i.elapsed_time < backpressure {
                                BackpressureAction::Retry
                            } else {
                                BackpressureAction::DiscardDataAndFail
                            }
                        })
                        .create()
                } else {
                    b.create()
                }
            },
            |e| matches!(e, PublisherCreateError::ExceedsMaxSupportedPublishers),
        )?;
        let events = open_event(node, name, true)?;
        let bell = Bell::new(&events, node, name)?;
        let join = match join_service(topic) {
            Some(j) => {
                let f = open_event(node, j, false)?;
                Some(Wakeup::new(&f, node, j)?)
            }
            None => None,
        };
        let p = Self {
            topic,
            spec,
            subscribers_seen: Cell::new(factory.dynamic_config().number_of_subscribers()),
            factory,
            publisher,
            bell,
            join,
            max_payload: node.config().max_payload(),
            backpressure,
        };
        p.publisher
            .update_connections()
            .map_err(|e| IpcError::iox("update connections", name, e))?;
        Ok(p)
    }

    /// The topic.
    pub fn topic(&self) -> Topic {
        self.topic
    }

    /// Publishes `payload` (copied into shared memory) and wakes the subscribers. Returns the
    /// number of subscribers reached.
    ///
    /// # Errors
    /// * [`IpcError::PayloadTooLarge`] above the configured maximum;
    /// * `results` only: [`IpcError::Backpressure`] if a subscriber's buffer stayed full for
    ///   the configured bound (the sample was not delivered to it; retry or report), and
    ///   [`IpcError::NoSubscriber`] if no subscriber is registered, or none was reached
    ///   within the bound (a registered subscriber that never receives, e.g. a dead one not
    ///   yet cleaned up, is only reached once it connects its end).
    /// * [`IpcError::Iceoryx`] otherwise.
    pub fn send(&self, payload: &[u8]) -> Result<usize> {
        let reached = self.send_unrung(payload)?;
        self.ring()?;
        Ok(reached)
    }

    /// Like [`Publisher::send`] but leaves the subscribers asleep: for a burst of samples,
    /// rung once with [`Publisher::ring`] after the last (every wake-up costs the receivers
    /// a context switch). Ring before the subscribers' buffer can fill.
    ///
    /// # Errors
    /// As [`Publisher::send`].
    pub fn send_unrung(&self, payload: &[u8]) -> Result<usize> {
        let name = self.topic.service_name();
        if payload.len() > self.max_payload {
            return Err(IpcError::PayloadTooLarge {
                service: name,
                len: payload.len(),
                max: self.max_payload,
            });
        }
        let start = Instant::now();
        let reached = loop {
            let reached = self.send_once(payload)?;
            if reached > 0 || !self.spec.no_loss {
                break reached;
            }
            // Zero recipients on a no-loss topic. Either nobody subscribed, or a subscriber
            // is registered but has not mapped its end of a new connection yet (iceoryx2
            // skips such a receiver once its queue is full): ring it and retry within the
            // bound.
            if self.subscriber_count() == 0 || start.elapsed() >= self.backpressure {
                return Err(IpcError::NoSubscriber { service: name });
            }
            self.bell.ring()?;
            std::thread::sleep(Duration::from_micros(200));
        };
        self.subscribers_seen.set(self.subscriber_count());
        Ok(reached)
    }

    /// Wakes the subscribers (after [`Publisher::send_unrung`]).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the notification fails.
    pub fn ring(&self) -> Result<()> {
        self.bell.ring().map(drop)
    }

    fn send_once(&self, payload: &[u8]) -> Result<usize> {
        let name = self.topic.service_name();
        let sample = self
            .publisher
            .loan_slice_uninit(payload.len())
            .map_err(|e| IpcError::iox("loan sample", name, e))?;
        match sample.write_from_slice(payload).send() {
            Ok(n) => Ok(n),
            Err(SendError::UnableToDeliver) => Err(IpcError::Backpressure {
                service: name,
                waited: self.backpressure,
            }),
            Err(e) => Err(IpcError::iox("send sample", name, e)),
        }
    }

    /// Updates connections, which delivers the history to subscribers that joined since the
    /// last send or refresh; rings the subscribers' wake-up when the set of subscribers
    /// changed. Cheap; call it on every tick.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if a connection cannot be established.
    pub fn refresh(&self) -> Result<()> {
        let name = self.topic.service_name();
        self.publisher
            .update_connections()
            .map_err(|e| IpcError::iox("update connections", name, e))?;
        let n = self.factory.dynamic_config().number_of_subscribers();
        if n != self.subscribers_seen.replace(n) && self.spec.history > 0 {
            self.bell.ring()?;
        }
        Ok(())
    }

    /// For `model` and `control`: a wake-up that fires when a subscriber joins, so the
    /// publisher can [`refresh`](Publisher::refresh) at once instead of on its next tick.
    pub fn join_wakeup(&self) -> Option<&Wakeup> {
        self.join.as_ref()
    }

    /// Number of subscribers currently registered with the service.
    pub fn subscriber_count(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }
}

/// Receiving end of a topic. Samples are always copied out to `Vec<u8>`, so nothing here
/// depends on the publisher's shared memory after [`Subscriber::recv`] returns.
#[derive(Debug)]
pub struct Subscriber {
    topic: Topic,
    subscriber: IoxSubscriber<ipc::Service, [u8], ()>,
    wakeup: Wakeup,
    max_payload: usize,
}

impl Subscriber {
    pub(crate) fn new(node: &IpcNode, topic: Topic) -> Result<Self> {
        let spec = Spec::of(topic, node);
        let factory = open(node, topic, &spec)?;
        let name = topic.service_name();
        // The listener exists before the subscriber registers, so a publisher's reaction to
        // the join (history + ring) cannot be missed.
        let events = open_event(node, name, true)?;
        let wakeup = Wakeup::new(&events, node, name)?;
        let subscriber = retry(
            node,
            PORT_RETRY,
            "create subscriber",
            name,
            || {
                factory
                    .subscriber_builder()
                    .buffer_size(spec.buffer)
                    .history_request(spec.history)
                    .create()
            },
            |e| matches!(e, SubscriberCreateError::ExceedsMaxSupportedSubscribers),
        )?;
        subscriber
            .update_connections()
            .map_err(|e| IpcError::iox("update connections", name, e))?;
        if let Some(j) = join_service(topic) {
            let f = open_event(node, j, false)?;
            // A short-lived notifier: ring once so history publishers refresh now.
            Bell::new(&f, node, j)?.ring()?;
        }
        Ok(Self {
            topic,
            subscriber,
            wakeup,
            max_payload: node.config().max_payload(),
        })
    }

    /// The topic.
    pub fn topic(&self) -> Topic {
        self.topic
    }

    /// The next sample, copied out, or `None` if nothing is queued. Never blocks.
    ///
    /// # Errors
    /// [`IpcError::PayloadTooLarge`] for a sample above the configured maximum (the sample is
    /// dropped; keep calling `recv`), [`IpcError::Iceoryx`] otherwise.
    pub fn recv(&self) -> Result<Option<Vec<u8>>> {
        let name = self.topic.service_name();
        let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| IpcError::iox("receive", name, e))?
        else {
            return Ok(None);
        };
        let bytes = sample.payload();
        if bytes.len() > self.max_payload {
            return Err(IpcError::PayloadTooLarge {
                service: name,
                len: bytes.len(),
                max: self.max_payload,
            });
        }
        Ok(Some(bytes.to_vec()))
    }

    /// Everything queued right now, oldest first.
    ///
    /// # Errors
    /// As [`Subscriber::recv`]; samples received before the error are lost to the caller, so
    /// prefer `recv` in a loop when the payload limit matters.
    pub fn recv_all(&self) -> Result<Vec<Vec<u8>>> {
        let mut out = Vec::new();
        while let Some(s) = self.recv()? {
            out.push(s);
        }
        Ok(out)
    }

    /// The wake-up rung by the topic's publishers after each send.
    pub fn wakeup(&self) -> &Wakeup {
        &self.wakeup
    }
}
