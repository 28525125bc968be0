//! The station over iceoryx2 request-response, for clients on the same host.
//!
//! A station named `NAME` lives in the iceoryx2 domain `pg_st-NAME_` (the `prefix` of the
//! iceoryx2 config) under the per-user root `/tmp/pushgrasp-<uid>/`, and serves one
//! request-response service, `pushgrasp/station/NAME/plan`, whose request and response
//! payloads are slices of `u8` (user headers `()`): one CBOR [`StationRequest`] in, one CBOR
//! [`StationResponse`] out. Two event services carry wake-ups so that neither side waits on
//! a poll: a client notifies `pushgrasp/station/NAME/plan/requests` after sending a request,
//! and the station notifies `pushgrasp/station/NAME/plan/answers` after each response. Both
//! are optional for a client: the station also looks for requests about every millisecond
//! (every 20 ms once it has been idle for a second), and a client may poll its pending
//! response instead. See the README's "Station wire
//! format" for writing a client in another language.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::{AllocationStrategy, Node, ServiceName, ipc};
use pushgrasp_ipc::{IpcConfig, Prefix};

use crate::service::{Interface, Station};
use crate::wire::{StationRequest, StationResponse, WireError, from_cbor, to_cbor};

/// How often the server looks for new requests without a wake-up (clients that do not
/// notify) while requests come.
const POLL: Duration = Duration::from_millis(1);
/// How often once no request came for [`IDLE_AFTER`]: an idle station sleeps (a client that
/// notifies wakes it at once).
const IDLE_POLL: Duration = Duration::from_millis(20);
const IDLE_AFTER: Duration = Duration::from_secs(1);
/// How often the server looks for new requests (a cancel, or one to answer "busy") while one
/// is in flight; its answer wakes the server at once.
const BUSY_POLL: Duration = Duration::from_millis(5);
/// The longest a client waits on the answers event before looking at its request again (a
/// station that does not notify; a notification missed while the client was busy).
const CLIENT_PAUSE_MAX: Duration = Duration::from_millis(2);
/// Requests one client may have outstanding.
const ACTIVE_REQUESTS_PER_CLIENT: usize = 4;
/// Clients at the same time.
const MAX_CLIENTS: usize = 64;
/// Initial capacity of a response (a plan document and its text); grows on demand.
const RESPONSE_SLICE: usize = 64 << 10;
/// Initial capacity of a request; grows on demand (photos).
const REQUEST_SLICE: usize = 4 << 10;

/// Why the iceoryx2 interface failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StationIpcError {
    #[error(transparent)]
    Ipc(#[from] pushgrasp_ipc::IpcError),
    #[error("iceoryx2: {what}: {message}")]
    Iceoryx { what: &'static str, message: String },
    #[error("no station `{0}` is running (no iceoryx2 service pushgrasp/station/{0}/plan)")]
    NoStation(String),
    #[error("the station did not answer within {0:?}")]
    Timeout(Duration),
    #[error("the station went away before answering")]
    StationGone,
    #[error("the station's answer is not a station response: {0}")]
    BadAnswer(WireError),
}

fn iox(what: &'static str) -> impl FnOnce(&dyn std::fmt::Debug) -> StationIpcError {
    move |e| StationIpcError::Iceoryx {
        what,
        message: format!("{e:?}"),
    }
}

/// The iceoryx2 domain of station `name` (`pg_st-<name>_` in the per-user root).
///
/// # Errors
/// A name that does not make a valid prefix (see [`crate::check_name`]).
pub fn station_ipc_config(name: &str) -> Result<IpcConfig, StationIpcError> {
    Ok(IpcConfig::new(Prefix::for_run(&format!("st-{name}"))?))
}

/// The iceoryx2 prefix of station `name`'s warm stage processes, `pg_sw-NAME_`: a domain
/// of their own, so that restarting them (which clears their domain) never touches the
/// station's request service.
///
/// # Errors
/// A name that does not make a valid prefix (see [`crate::check_name`]).
pub fn warm_prefix(name: &str) -> Result<Prefix, StationIpcError> {
    Ok(Prefix::for_run(&format!("sw-{name}"))?)
}

/// The request-response service of station `name`.
pub fn service_name(name: &str) -> String {
    format!("pushgrasp/station/{name}/plan")
}

/// The event service a client notifies after sending a request to station `name`.
pub fn requests_event_name(name: &str) -> String {
    format!("pushgrasp/station/{name}/plan/requests")
}

/// The event service station `name` notifies after each response.
pub fn answers_event_name(name: &str) -> String {
    format!("pushgrasp/station/{name}/plan/answers")
}

type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// Opens (or, for the station, creates) the wake-up event service `service`.
fn event_service(
    node: &Node<ipc::Service>,
    service: &str,
    create: bool,
) -> Result<EventFactory, StationIpcError> {
    let svc = ServiceName::new(service).map_err(|e| iox("event service name")(&e))?;
    let builder = node.service_builder(&svc).event();
    if create {
        builder
            .max_listeners(MAX_CLIENTS + 1)
            .max_notifiers(MAX_CLIENTS + 1)
            .max_nodes(MAX_CLIENTS + 2)
            .disable_notifier_created_event()
            .disable_notifier_dropped_event()
            .disable_notifier_dead_event()
            .disable_deadline()
            .open_or_create()
            .map_err(|e| iox("create the station's event service")(&e))
    } else {
        builder
            .open()
            .map_err(|e| iox("open the station's event service")(&e))
    }
}

/// The station's wake-up ports: it listens for requests and rings after answers.
struct ServerWakeups {
    requests: Listener<ipc::Service>,
    answers: Notifier<ipc::Service>,
    _factories: (EventFactory, EventFactory),
}

impl ServerWakeups {
    fn create(node: &Node<ipc::Service>, name: &str) -> Result<ServerWakeups, StationIpcError> {
        let requests = event_service(node, &requests_event_name(name), true)?;
        let answers = event_service(node, &answers_event_name(name), true)?;
        Ok(ServerWakeups {
            requests: requests
                .listener_builder()
                .create()
                .map_err(|e| iox("create the requests listener")(&e))?,
            answers: answers
                .notifier_builder()
                .create()
                .map_err(|e| iox("create the answers notifier")(&e))?,
            _factories: (requests, answers),
        })
    }
}

/// A client's wake-up ports: it rings after a request and listens for answers.
struct ClientWakeups {
    requests: Notifier<ipc::Service>,
    answers: Listener<ipc::Service>,
    _factories: (EventFactory, EventFactory),
}

impl ClientWakeups {
    /// `None` when the station has no event services (then the client polls).
    fn open(node: &Node<ipc::Service>, name: &str) -> Option<ClientWakeups> {
        let requests = event_service(node, &requests_event_name(name), false).ok()?;
        let answers = event_service(node, &answers_event_name(name), false).ok()?;
        Some(ClientWakeups {
            requests: requests.notifier_builder().create().ok()?,
            answers: answers.listener_builder().create().ok()?,
            _factories: (requests, answers),
        })
    }
}

type Factory = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    [u8],
    (),
    [u8],
    (),
>;

fn node(cfg: &IpcConfig, role: &str) -> Result<Node<ipc::Service>, StationIpcError> {
    Ok(pushgrasp_ipc::create_node(
        cfg,
        &cfg.iceoryx_config()?,
        role,
    )?)
}

fn service(
    node: &Node<ipc::Service>,
    name: &str,
    create: bool,
) -> Result<Factory, StationIpcError> {
    let svc = ServiceName::new(&service_name(name)).map_err(|e| iox("service name")(&e))?;
    let builder = node.service_builder(&svc).request_response::<[u8], [u8]>();
    if create {
        builder
            .enable_fire_and_forget_requests(false)
            .max_active_requests_per_client(ACTIVE_REQUESTS_PER_CLIENT)
            .max_clients(MAX_CLIENTS)
            .max_servers(1)
            .max_nodes(MAX_CLIENTS + 2)
            .max_response_buffer_size(2)
            .create()
            .map_err(|e| iox("create the station service (is a station of that name running?)")(&e))
    } else {
        builder
            .open()
            .map_err(|_| StationIpcError::NoStation(name.to_string()))
    }
}

/// The serving side: a thread that owns the iceoryx2 node and server port.
pub struct IpcServer {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    config: IpcConfig,
}

impl IpcServer {
    /// Creates the service of `station` and starts serving it.
    ///
    /// # Errors
    /// The node or service cannot be created (a station of that name already runs).
    pub fn start(station: Station) -> Result<IpcServer, StationIpcError> {
        let name = station.config().name.clone();
        let config = station_ipc_config(&name)?;
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let thread = {
            let stop = stop.clone();
            let config = config.clone();
            std::thread::Builder::new()
                .name("station-ipc".into())
                .spawn(move || {
                    let ports = node(&config, "station").and_then(|node| {
                        let factory = service(&node, &name, true)?;
                        let server = factory
                            .server_builder()
                            .initial_max_slice_len(RESPONSE_SLICE)
                            .allocation_strategy(AllocationStrategy::PowerOfTwo)
                            .create()
                            .map_err(|e| iox("create server")(&e))?;
                        let wakeups = ServerWakeups::create(&node, &name)?;
                        Ok((node, factory, server, wakeups))
                    });
                    match ports {
                        Ok((node, factory, server, wakeups)) => {
                            let _ = ready_tx.send(Ok(()));
                            serve(&station, &node, &server, &wakeups, &stop);
                            drop(wakeups);
                            drop(server);
                            drop(factory);
                            drop(node);
                        }
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                        }
                    }
                })
                .map_err(|e| StationIpcError::Iceoryx {
                    what: "start the server thread",
                    message: e.to_string(),
                })?
        };
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(IpcServer {
                stop,
                thread: Some(thread),
                config,
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                let _ = thread.join();
                Err(StationIpcError::StationGone)
            }
        }
    }

    /// Answers what is still pending (call after [`Station::shutdown`], which answers every
    /// request), closes the service and removes every shared-memory file of the station.
    /// Returns the files that could not be removed.
    pub fn stop(mut self) -> Vec<std::path::PathBuf> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        // Clients that are still connected keep their own nodes; everything of ours goes.
        let _ = pushgrasp_ipc::cleanup_prefix(&self.config);
        pushgrasp_ipc::leftover_files(&self.config).unwrap_or_default()
    }
}

fn serve(
    station: &Station,
    node: &Node<ipc::Service>,
    server: &Server<ipc::Service, [u8], (), [u8], ()>,
    wakeups: &ServerWakeups,
    stop: &AtomicBool,
) {
    type Active = ActiveRequest<ipc::Service, [u8], (), [u8], ()>;
    let (answers_tx, answers_rx) = mpsc::channel::<(u64, Arc<StationResponse>)>();
    let mut pending: HashMap<u64, Active> = HashMap::new();
    let mut next_token = 0u64;
    let mut last_cleanup = Instant::now();
    let mut last_request = Instant::now();
    loop {
        let stopping = stop.load(Ordering::Relaxed);
        if stopping && pending.is_empty() {
            return;
        }
        // New requests, also while stopping: the station answers them "shutting down".
        loop {
            let active = match server.receive() {
                Ok(Some(active)) => active,
                Ok(None) => break,
                Err(e) => {
                    crate::service::event(
                        "ipc_error",
                        serde_json::json!({ "message": format!("receive: {e:?}") }),
                    );
                    break;
                }
            };
            last_request = Instant::now();
            match from_cbor::<StationRequest>(active.payload()) {
                Ok(request) => {
                    let token = next_token;
                    next_token += 1;
                    pending.insert(token, active);
                    let tx = answers_tx.clone();
                    station.submit(
                        request,
                        Interface::Ipc,
                        Box::new(move |response| {
                            let _ = tx.send((token, response));
                        }),
                    );
                }
                Err(e) => {
                    let response = station.bad_request(Interface::Ipc, e.to_string());
                    respond(active, &response, wakeups);
                }
            }
        }
        if pending.is_empty() {
            // Idle: sleep until a client rings (or the poll for clients that do not, slower
            // once the station has been idle for a while).
            let poll = if last_request.elapsed() < IDLE_AFTER {
                POLL
            } else {
                IDLE_POLL
            };
            let _ = wakeups.requests.timed_wait(|_| {}, poll);
            continue;
        }
        // A request is in flight: its answer comes on the channel. Later requests wait at
        // most a poll (the station runs one request at a time anyway).
        match answers_rx.recv_timeout(BUSY_POLL) {
            Ok((token, response)) => {
                if let Some(active) = pending.remove(&token) {
                    respond(active, &response, wakeups);
                }
                while let Ok((token, response)) = answers_rx.try_recv() {
                    if let Some(active) = pending.remove(&token) {
                        respond(active, &response, wakeups);
                    }
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout | mpsc::RecvTimeoutError::Disconnected) => {}
        }
        // Consumed here so that the next idle wait does not return at once for them.
        let _ = wakeups.requests.try_wait(|_| {});
        if last_cleanup.elapsed() > Duration::from_secs(1) {
            // Clients that died leave their ports registered until someone cleans up.
            let _ = node.try_cleanup_dead_nodes();
            last_cleanup = Instant::now();
        }
    }
}

fn respond(
    active: ActiveRequest<ipc::Service, [u8], (), [u8], ()>,
    response: &StationResponse,
    wakeups: &ServerWakeups,
) {
    let bytes = to_cbor(response);
    if !active.is_connected() {
        return;
    }
    let sent = active
        .loan_slice_uninit(bytes.len())
        .map_err(|e| format!("{e:?}"))
        .and_then(|r| {
            r.write_from_slice(&bytes)
                .send()
                .map_err(|e| format!("{e:?}"))
        });
    match sent {
        Ok(()) => {
            // Every waiting client wakes and looks at its own request.
            let _ = wakeups.answers.notify();
        }
        Err(message) => crate::service::event(
            "ipc_error",
            serde_json::json!({ "message": format!("respond: {message}") }),
        ),
    }
}

/// A client of station `name` (what `pushgrasp request --station` uses).
pub struct StationClient {
    // Field order: the ports go before the node.
    client: Client<ipc::Service, [u8], (), [u8], ()>,
    // Boxed: the ports are large, and a client is often held in an enum.
    wakeups: Option<Box<ClientWakeups>>,
    _factory: Factory,
    _node: Node<ipc::Service>,
}

impl StationClient {
    /// Connects to the running station `name`.
    ///
    /// # Errors
    /// [`StationIpcError::NoStation`] if none runs.
    pub fn connect(name: &str) -> Result<StationClient, StationIpcError> {
        let config = station_ipc_config(name)?;
        let node = node(&config, "station-client")?;
        let factory = match service(&node, name, false) {
            Ok(factory) => factory,
            Err(no_station) => {
                // Leave no trace of the domain this client made: without a station, nothing
                // else lives in it (the cleanup refuses if a station started meanwhile).
                drop(node);
                let _ = pushgrasp_ipc::cleanup_prefix(&config);
                return Err(no_station);
            }
        };
        let client = factory
            .client_builder()
            .initial_max_slice_len(REQUEST_SLICE)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(|e| iox("create client")(&e))?;
        Ok(StationClient {
            client,
            wakeups: ClientWakeups::open(&node, name).map(Box::new),
            _factory: factory,
            _node: node,
        })
    }

    /// Sends `request` and waits at most `timeout` for its answer.
    ///
    /// # Errors
    /// [`StationIpcError::Timeout`], [`StationIpcError::StationGone`],
    /// [`StationIpcError::BadAnswer`] or a transport error.
    pub fn call(
        &self,
        request: &StationRequest,
        timeout: Duration,
    ) -> Result<StationResponse, StationIpcError> {
        self.call_bytes(&to_cbor(request), timeout)
            .and_then(|bytes| from_cbor(&bytes).map_err(StationIpcError::BadAnswer))
    }

    /// Sends raw request bytes (tests send garbage this way) and returns the raw answer.
    ///
    /// # Errors
    /// As [`StationClient::call`].
    pub fn call_bytes(&self, bytes: &[u8], timeout: Duration) -> Result<Vec<u8>, StationIpcError> {
        let pending = self
            .client
            .loan_slice_uninit(bytes.len())
            .map_err(|e| iox("loan request")(&e))?
            .write_from_slice(bytes)
            .send()
            .map_err(|e| iox("send request")(&e))?;
        if let Some(w) = &self.wakeups {
            let _ = w.requests.notify();
        }
        let start = Instant::now();
        // Without the station's wake-ups: poll often at first (most answers take a few
        // milliseconds), then less: many waiting clients must not take the cores the
        // station plans on.
        let mut pause = Duration::from_micros(100);
        loop {
            if let Some(response) = pending.receive().map_err(|e| iox("receive")(&e))? {
                return Ok(response.payload().to_vec());
            }
            if !pending.is_connected() {
                return match pending.receive().map_err(|e| iox("receive")(&e))? {
                    Some(response) => Ok(response.payload().to_vec()),
                    None => Err(StationIpcError::StationGone),
                };
            }
            if start.elapsed() > timeout {
                return Err(StationIpcError::Timeout(timeout));
            }
            match &self.wakeups {
                // Woken by every answer the station sends; ours is looked at then.
                Some(w) => {
                    let _ = w.answers.timed_wait(|_| {}, CLIENT_PAUSE_MAX);
                }
                None => {
                    std::thread::sleep(pause);
                    pause = (pause * 3 / 2).min(CLIENT_PAUSE_MAX);
                }
            }
        }
    }
}
