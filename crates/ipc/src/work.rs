//! The `work` request-response service: the perturb stage is its only server, every worker
//! is a client that pulls ("give me work, here is what I finished") and gets exactly one
//! response back (a batch, "no work now" or "done": the payload decides, not the transport).
//!
//! Request-response ports have no file descriptor, so two event services carry the
//! wake-ups: clients ring `pushgrasp/work/request` after sending, the server rings the
//! requesting client's node on `pushgrasp/work/response` after responding.

use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::{AllocationStrategy, CallbackProgression, PortFactory as _, ipc};
use iceoryx2::service::builder::request_response::{
    RequestResponseCreateError, RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::request_response::PortFactory;
use iceoryx2::service::port_factory::server::ServerCreateError;

use crate::error::{IpcError, Result};
use crate::event::{Bell, OPEN_RETRY, PORT_RETRY, Wakeup, open_event, retry, service_name};
use crate::node::IpcNode;

/// Service name of the work request-response service.
pub const WORK_SERVICE: &str = "pushgrasp/work";
const REQUEST_EVENTS: &str = "pushgrasp/work/request";
const RESPONSE_EVENTS: &str = "pushgrasp/work/response";

/// Initial capacity of a request (what a worker finished): grows on demand.
const REQUEST_SLICE: usize = 4 << 10;
/// Initial capacity of a response (a batch of perturbations): grows on demand.
const RESPONSE_SLICE: usize = 256 << 10;
/// Requests a client may have outstanding (one pulled, one spare).
const ACTIVE_REQUESTS_PER_CLIENT: usize = 2;
/// Bound for a full request or response queue; with one response per request it can only be
/// hit by a peer that stopped reading.
const RR_BACKPRESSURE: Duration = Duration::from_millis(500);

type Factory = PortFactory<ipc::Service, [u8], (), [u8], ()>;
type Active = ActiveRequest<ipc::Service, [u8], (), [u8], ()>;
type Pending = PendingResponse<ipc::Service, [u8], (), [u8], ()>;

/// Stable identifier of a work client (iceoryx2's unique client port id). Use it as the lease
/// holder; compare with [`WorkServer::connected_clients`] to find leases of vanished workers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ClientId(pub u128);

impl fmt::Display for ClientId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:032x}", self.0)
    }
}

fn transient(e: &RequestResponseOpenOrCreateError) -> bool {
    use RequestResponseOpenOrCreateError as E;
    matches!(
        e,
        E::SystemInFlux
            | E::RequestResponseOpenError(
                RequestResponseOpenError::HangsInCreation
                    | RequestResponseOpenError::IsMarkedForDestruction
                    | RequestResponseOpenError::ServiceInCorruptedState
                    | RequestResponseOpenError::ExceedsMaxNumberOfNodes
                    | RequestResponseOpenError::DoesNotExist
            )
            | E::RequestResponseCreateError(
                RequestResponseCreateError::IsBeingCreatedByAnotherInstance
                    | RequestResponseCreateError::AlreadyExists
                    | RequestResponseCreateError::HangsInCreation
                    | RequestResponseCreateError::ServiceInCorruptedState
            )
    )
}

fn open(node: &IpcNode) -> Result<Factory> {
    let svc = service_name(WORK_SERVICE)?;
    let l = node.config().limits();
    retry(
        node,
        OPEN_RETRY,
        "open request-response service",
        WORK_SERVICE,
        || {
            node.iox()
                .service_builder(&svc)
                .request_response::<[u8], [u8]>()
                .enable_fire_and_forget_requests(false)
                .enable_safe_overflow_for_requests(false)
                .enable_safe_overflow_for_responses(false)
                .max_active_requests_per_client(ACTIVE_REQUESTS_PER_CLIENT)
                .max_loaned_requests(1)
                .max_response_buffer_size(2)
                .max_borrowed_responses_per_pending_response(1)
                .max_servers(1)
                .max_clients(l.max_clients)
                .max_nodes(l.max_nodes)
                .open_or_create()
        },
        transient,
    )
}

fn bounded(i: &BackpressureInfo) -> BackpressureAction {
    if i.elapsed_time < RR_BACKPRESSURE {
        BackpressureAction::Retry
    } else {
        BackpressureAction::DiscardDataAndFail
    }
}

/// A request received by the [`WorkServer`], held until it is answered with
/// [`WorkServer::respond`] (it may be held for a while, e.g. until work is available, as long
/// as the client keeps waiting). Dropping it without responding makes the client's
/// [`PendingWork`] fail with [`IpcError::ServerGone`].
#[derive(Debug)]
pub struct WorkRequest {
    active: Active,
    client: ClientId,
    payload: Vec<u8>,
}

impl WorkRequest {
    /// The requesting client.
    pub fn client(&self) -> ClientId {
        self.client
    }

    /// The request bytes (a copy; the client's memory is not referenced).
    pub fn payload(&self) -> &[u8] {
        &self.payload
    }

    /// Whether the client still waits for the response (false after it dropped its
    /// [`PendingWork`], or after its dead node was cleaned up).
    pub fn is_client_waiting(&self) -> bool {
        self.active.is_connected()
    }
}

/// Outcome of [`WorkServer::respond`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    /// The response is in the client's queue.
    Delivered,
    /// The client no longer waits (gave up, exited or died): requeue whatever it carried.
    ClientGone,
}

/// The single server of the `work` service (the perturb stage).
#[derive(Debug)]
pub struct WorkServer {
    factory: Factory,
    server: Server<ipc::Service, [u8], (), [u8], ()>,
    incoming: Wakeup,
    outgoing: Bell,
    max_payload: usize,
}

impl WorkServer {
    pub(crate) fn new(node: &IpcNode) -> Result<Self> {
        let factory = open(node)?;
        let req_ev = open_event(node, REQUEST_EVENTS, false)?;
        let incoming = Wakeup::new(&req_ev, node, REQUEST_EVENTS)?;
        let server = retry(
            node,
            PORT_RETRY,
            "create server",
            WORK_SERVICE,
            || {
                factory
                    .server_builder()
                    .initial_max_slice_len(RESPONSE_SLICE)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .set_backpressure_handler(bounded)
                    .create()
            },
            |e| matches!(e, ServerCreateError::ExceedsMaxSupportedServers),
        )?;
        server
            .update_connections()
            .map_err(|e| IpcError::iox("update connections", WORK_SERVICE, e))?;
        let resp_ev = open_event(node, RESPONSE_EVENTS, true)?;
        let outgoing = Bell::new(&resp_ev, node, RESPONSE_EVENTS)?;
        Ok(Self {
            factory,
            server,
            incoming,
            outgoing,
            max_payload: node.config().max_payload(),
        })
    }

    /// The next request, or `None` if none is queued. Never blocks.
    ///
    /// # Errors
    /// [`IpcError::PayloadTooLarge`] for an oversized request (it is dropped, and the client
    /// sees [`IpcError::ServerGone`]); [`IpcError::Iceoryx`] otherwise.
    pub fn receive(&self) -> Result<Option<WorkRequest>> {
        let Some(active) = self
            .server
            .receive()
            .map_err(|e| IpcError::iox("receive request", WORK_SERVICE, e))?
        else {
            return Ok(None);
        };
        let bytes = active.payload();
        if bytes.len() > self.max_payload {
            return Err(IpcError::PayloadTooLarge {
                service: WORK_SERVICE,
                len: bytes.len(),
                max: self.max_payload,
            });
        }
        let payload = bytes.to_vec();
        Ok(Some(WorkRequest {
            client: ClientId(active.origin().value()),
            active,
            payload,
        }))
    }

    /// Sends the one response to `request` and wakes the requesting worker.
    ///
    /// # Errors
    /// [`IpcError::PayloadTooLarge`], or [`IpcError::Iceoryx`] if the response cannot be sent
    /// (including a client that stopped reading for longer than the bounded backpressure).
    pub fn respond(&self, request: WorkRequest, payload: &[u8]) -> Result<Reply> {
        if payload.len() > self.max_payload {
            return Err(IpcError::PayloadTooLarge {
                service: WORK_SERVICE,
                len: payload.len(),
                max: self.max_payload,
            });
        }
        if !request.active.is_connected() {
            return Ok(Reply::ClientGone);
        }
        let response = request
            .active
            .loan_slice_uninit(payload.len())
            .map_err(|e| IpcError::iox("loan response", WORK_SERVICE, e))?;
        response
            .write_from_slice(payload)
            .send()
            .map_err(|e| IpcError::iox("send response", WORK_SERVICE, e))?;
        let client = request.client;
        // Dropping the active request ends the response stream for the client.
        drop(request);
        self.wake_client(client)?;
        Ok(Reply::Delivered)
    }

    /// Rings the response wake-up of the node that owns `client` (every listener of that
    /// node), or of everybody if the client is unknown.
    fn wake_client(&self, client: ClientId) -> Result<()> {
        let mut node_id = None;
        self.factory.dynamic_config().list_clients(|c| {
            if c.client_id.value() == client.0 {
                node_id = Some(c.node_id);
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        match node_id {
            Some(node_id) => {
                let mut result = Ok(());
                self.outgoing.notifier.for_each_listener(|m, d| {
                    if d.node_id == node_id
                        && let Err(e) = m.notify()
                    {
                        result = Err(IpcError::iox("notify", RESPONSE_EVENTS, e));
                    }
                    CallbackProgression::Continue
                });
                result
            }
            None => self.outgoing.ring().map(drop),
        }
    }

    /// Wakes every worker (e.g. "new work is available" after answering "no work now").
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if notifying fails.
    pub fn wake_all_clients(&self) -> Result<usize> {
        self.outgoing.ring()
    }

    /// Clients currently registered with the service. A crashed worker's client disappears
    /// from this list once a dead-node cleanup ran ([`IpcNode::cleanup_dead_nodes`]).
    pub fn connected_clients(&self) -> Vec<ClientId> {
        let mut v = Vec::new();
        self.factory.dynamic_config().list_clients(|c| {
            v.push(ClientId(c.client_id.value()));
            CallbackProgression::Continue
        });
        v.sort();
        v
    }

    /// Whether `client` is still registered.
    pub fn is_connected(&self, client: ClientId) -> bool {
        let mut found = false;
        self.factory.dynamic_config().list_clients(|c| {
            found = c.client_id.value() == client.0;
            if found {
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        found
    }

    /// Rung by clients after sending a request.
    pub fn wakeup(&self) -> &Wakeup {
        &self.incoming
    }
}

/// A worker's end of the `work` service.
#[derive(Debug)]
pub struct WorkClient {
    client: Client<ipc::Service, [u8], (), [u8], ()>,
    bell: Bell,
    responses: Wakeup,
    max_payload: usize,
}

impl WorkClient {
    pub(crate) fn new(node: &IpcNode) -> Result<Self> {
        let factory = open(node)?;
        let resp_ev = open_event(node, RESPONSE_EVENTS, true)?;
        let responses = Wakeup::new(&resp_ev, node, RESPONSE_EVENTS)?;
        let client = retry(
            node,
            PORT_RETRY,
            "create client",
            WORK_SERVICE,
            || {
                factory
                    .client_builder()
                    .initial_max_slice_len(REQUEST_SLICE)
                    .allocation_strategy(AllocationStrategy::PowerOfTwo)
                    .set_backpressure_handler(bounded)
                    .create()
            },
            |e| matches!(e, ClientCreateError::ExceedsMaxSupportedClients),
        )?;
        client
            .update_connections()
            .map_err(|e| IpcError::iox("update connections", WORK_SERVICE, e))?;
        let req_ev = open_event(node, REQUEST_EVENTS, false)?;
        let bell = Bell::new(&req_ev, node, REQUEST_EVENTS)?;
        Ok(Self {
            client,
            bell,
            responses,
            max_payload: node.config().max_payload(),
        })
    }

    /// This client's stable id (what the server sees as [`WorkRequest::client`]).
    pub fn id(&self) -> ClientId {
        ClientId(self.client.id().value())
    }

    /// Sends a request and wakes the server. Keep the returned [`PendingWork`] until the
    /// response arrived: dropping it withdraws the request.
    ///
    /// # Errors
    /// [`IpcError::NoServer`] if no server is connected, [`IpcError::PayloadTooLarge`],
    /// [`IpcError::Iceoryx`] (e.g. too many outstanding requests).
    pub fn request(&self, payload: &[u8]) -> Result<PendingWork> {
        if payload.len() > self.max_payload {
            return Err(IpcError::PayloadTooLarge {
                service: WORK_SERVICE,
                len: payload.len(),
                max: self.max_payload,
            });
        }
        let req = self
            .client
            .loan_slice_uninit(payload.len())
            .map_err(|e| IpcError::iox("loan request", WORK_SERVICE, e))?;
        let pending = req
            .write_from_slice(payload)
            .send()
            .map_err(|e| IpcError::iox("send request", WORK_SERVICE, e))?;
        if pending.number_of_server_connections() == 0 {
            return Err(IpcError::NoServer {
                service: WORK_SERVICE,
            });
        }
        self.bell.ring()?;
        Ok(PendingWork {
            pending,
            max_payload: self.max_payload,
        })
    }

    /// Sends a request and waits for its response, at most `timeout`.
    ///
    /// # Errors
    /// As [`WorkClient::request`] and [`PendingWork::try_take`], plus [`IpcError::Timeout`]
    /// (also returned early when termination was requested).
    /// A server that died is only noticed as [`IpcError::ServerGone`] after some process
    /// ran a dead-node cleanup; otherwise the timeout applies.
    pub fn call(&self, payload: &[u8], timeout: Duration) -> Result<Vec<u8>> {
        let pending = self.request(payload)?;
        let start = Instant::now();
        loop {
            if let Some(r) = pending.try_take()? {
                return Ok(r);
            }
            let elapsed = start.elapsed();
            if elapsed >= timeout || crate::node::termination_requested() {
                return Err(IpcError::Timeout {
                    what: "work response",
                    after: elapsed,
                });
            }
            // Bounded slices, so a lost wake-up costs at most 100 ms.
            self.responses
                .wait((timeout - elapsed).min(Duration::from_millis(100)))?;
        }
    }

    /// Rung by the server when it responded to this client (or has new work for everyone).
    pub fn wakeup(&self) -> &Wakeup {
        &self.responses
    }
}

/// An outstanding request of a [`WorkClient`]. Drop it once the response was taken: until
/// then it counts against the client's limit of outstanding requests (2).
#[derive(Debug)]
pub struct PendingWork {
    pending: Pending,
    max_payload: usize,
}

impl PendingWork {
    /// The response, copied out, if it arrived. Never blocks.
    ///
    /// # Errors
    /// [`IpcError::ServerGone`] if the server dropped the request without responding (or
    /// died and a dead-node cleanup ran); [`IpcError::PayloadTooLarge`];
    /// [`IpcError::Iceoryx`].
    pub fn try_take(&self) -> Result<Option<Vec<u8>>> {
        if let Some(r) = self.receive()? {
            return Ok(Some(r));
        }
        if !self.pending.is_connected() {
            // The server may have responded and dropped the request between the receive
            // above and the check: drain once more.
            return match self.receive()? {
                Some(r) => Ok(Some(r)),
                None => Err(IpcError::ServerGone {
                    service: WORK_SERVICE,
                }),
            };
        }
        Ok(None)
    }

    fn receive(&self) -> Result<Option<Vec<u8>>> {
        let Some(resp) = self
            .pending
            .receive()
            .map_err(|e| IpcError::iox("receive response", WORK_SERVICE, e))?
        else {
            return Ok(None);
        };
        let bytes = resp.payload();
        if bytes.len() > self.max_payload {
            return Err(IpcError::PayloadTooLarge {
                service: WORK_SERVICE,
                len: bytes.len(),
                max: self.max_payload,
            });
        }
        Ok(Some(bytes.to_vec()))
    }

    /// Whether the server still holds the request (false once it responded or went away).
    pub fn is_server_holding(&self) -> bool {
        self.pending.is_connected()
    }
}
