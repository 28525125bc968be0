//! iceoryx2 shared-memory transport of the pushgrasp pipeline.
//!
//! The stages (contour, perturb, a pool of evaluation workers, aggregate, plan) run as
//! separate processes. This crate moves **opaque byte payloads** between them — the CBOR bytes
//! that are also logged — and knows nothing about the event types.
//!
//! * [`IpcConfig`] / [`Prefix`]: one iceoryx2 domain per run (`pg_<id>_`), the limits raised
//!   for the number of workers, [`cleanup_prefix`] and [`leftover_files`].
//! * [`IpcNode`]: one node per process named after its [`Role`], dead-node cleanup,
//!   [`IpcNode::peer_state`] / [`PeerWatch`] to notice that a peer died.
//! * Services, one builder method per service on [`IpcNode`]:
//!   `model` ([`IpcNode::model_publisher`], history 1), `work` ([`IpcNode::work_server`] /
//!   [`IpcNode::work_client`], pull-based request-response), `results`
//!   ([`IpcNode::results_publisher`], no loss, bounded backpressure) and `control`
//!   ([`IpcNode::control_publisher`], history 1). Every data service is paired with event
//!   services whose [`Wakeup`]s are rung after each send, so nobody busy-polls.
//! * [`WaitLoop`]: sleep on several wake-ups plus a periodic tick; reports
//!   [`Wake::Terminate`] on SIGINT/SIGTERM.
//!
//! Every process of a run must use the same [`IpcConfig`] (pass it with
//! [`IpcConfig::to_env`] / [`IpcConfig::from_env`]).
//!
//! # A worker loop
//!
//! ```no_run
//! use pushgrasp_ipc::*;
//! use std::time::Duration;
//!
//! # fn evaluate(_m: &[u8], _b: &[u8]) -> Vec<u8> { Vec::new() }
//! # fn finished_request(_: Option<&[u8]>) -> Vec<u8> { Vec::new() }
//! fn worker(cfg: &IpcConfig, n: u32) -> Result<()> {
//!     let node = IpcNode::new(cfg, Role::Worker(n))?;
//!     let model_sub = node.model_subscriber()?;
//!     let work = node.work_client()?;
//!     let results = node.results_publisher()?;
//!     let control = node.control_subscriber()?;
//!     let mut watch = PeerWatch::new([Role::Perturb, Role::Aggregate]);
//!
//!     #[derive(Clone, Copy, PartialEq, Eq, Debug)]
//!     enum Src { Model, Work, Control }
//!     let wl = WaitLoop::new()?;
//!     let ws = wl.attach(
//!         &[(Src::Model, model_sub.wakeup()), (Src::Work, work.wakeup()),
//!           (Src::Control, control.wakeup())],
//!         Some(Duration::from_millis(200)),
//!     )?;
//!     let mut model: Option<Vec<u8>> = None;
//!     let mut pending: Option<PendingWork> = None;
//!     loop {
//!         let fired = match ws.wait(Duration::from_secs(1))? {
//!             Wake::Terminate => return Ok(()),
//!             Wake::Timeout => continue,
//!             Wake::Events(f) => f,
//!         };
//!         if fired.tick {
//!             node.cleanup_dead_nodes();
//!             for change in watch.poll(&node)? {
//!                 if let PeerChange::Down(role) = change { eprintln!("{role} died"); }
//!             }
//!         }
//!         while let Some(m) = model_sub.recv()? { model = Some(m); }
//!         while let Some(_state) = control.recv()? { /* decode; maybe stop */ }
//!         let Some(m) = &model else { continue };
//!         if pending.is_none() {
//!             pending = Some(work.request(&finished_request(None))?);
//!         }
//!         if let Some(p) = &pending {
//!             match p.try_take() {
//!                 Ok(Some(batch)) => {
//!                     pending = None;
//!                     let result = evaluate(m, &batch);
//!                     match results.send(&result) {
//!                         Ok(_) => {}
//!                         Err(IpcError::Backpressure { .. } | IpcError::NoSubscriber { .. }) => {
//!                             /* aggregate stuck or gone: keep the result, retry later */
//!                         }
//!                         Err(e) => return Err(e),
//!                     }
//!                     pending = Some(work.request(&finished_request(Some(&batch)))?);
//!                 }
//!                 Ok(None) => {}
//!                 Err(IpcError::ServerGone { .. }) => pending = None, // perturb died
//!                 Err(e) => return Err(e),
//!             }
//!         }
//!     }
//! }
//! ```
//!
//! # The perturb server loop
//!
//! ```no_run
//! use pushgrasp_ipc::*;
//! use std::collections::HashMap;
//! use std::time::Duration;
//!
//! # fn next_batch(_req: &[u8]) -> Option<Vec<u8>> { None }
//! fn perturb(cfg: &IpcConfig) -> Result<()> {
//!     let node = IpcNode::new(cfg, Role::Perturb)?;
//!     let server = node.work_server()?;
//!     let model_sub = node.model_subscriber()?;
//!     let control = node.control_subscriber()?;
//!     let mut leases: HashMap<ClientId, Vec<u8>> = HashMap::new();
//!     let mut parked: Vec<WorkRequest> = Vec::new(); // idle workers, answered when work comes
//!
//!     #[derive(Clone, Copy, PartialEq, Eq, Debug)]
//!     enum Src { Work, Model, Control }
//!     let wl = WaitLoop::new()?;
//!     let ws = wl.attach(
//!         &[(Src::Work, server.wakeup()), (Src::Model, model_sub.wakeup()),
//!           (Src::Control, control.wakeup())],
//!         Some(Duration::from_millis(200)),
//!     )?;
//!     loop {
//!         let fired = match ws.wait(Duration::from_secs(1))? {
//!             Wake::Terminate => return Ok(()),
//!             Wake::Timeout => continue,
//!             Wake::Events(f) => f,
//!         };
//!         if fired.tick {
//!             node.cleanup_dead_nodes();
//!             let alive = server.connected_clients();
//!             leases.retain(|c, _batch| alive.contains(c)); // requeue the others' batches
//!             parked.retain(|r| r.is_client_waiting());
//!         }
//!         while let Some(req) = server.receive()? {
//!             match next_batch(req.payload()) {
//!                 Some(batch) => {
//!                     let client = req.client();
//!                     if server.respond(req, &batch)? == Reply::Delivered {
//!                         leases.insert(client, batch);
//!                     }
//!                 }
//!                 None => parked.push(req), // or respond "no work now"
//!             }
//!         }
//!     }
//! }
//! ```

#![warn(missing_docs)]

mod cleanup;
mod config;
mod error;
mod event;
mod guard;
mod input;
mod node;
mod pubsub;
mod waitloop;
mod work;

pub use cleanup::{CleanupReport, cleanup_prefix, leftover_files};
pub use config::{IpcConfig, Limits, MAX_PREFIX_ID_LEN, Prefix, default_root, env};
pub use error::{Iox2Error, IpcError, Result};
pub use event::{Drained, Wakeup};
pub use guard::{RunLock, global_segments, guard_global_segment, restrict_global_segment};
pub use input::InputFd;
pub use node::{
    CleanupStats, IpcNode, Liveness, MAX_ROLE_LEN, NODE_CREATION_LIMIT, Peer, PeerChange,
    PeerState, PeerWatch, Role, create_node, list_peers, termination_requested,
};
pub use pubsub::{Publisher, Subscriber, Topic};
pub use waitloop::{Attached, Exit, Fired, Flow, WaitLoop, Wake};
pub use work::{ClientId, PendingWork, Reply, WORK_SERVICE, WorkClient, WorkRequest, WorkServer};

impl IpcNode {
    /// Publisher of the object model (contour). History 1: keep this publisher alive while
    /// the model is in use and call [`Publisher::refresh`] on every tick.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] (e.g. incompatible limits of an existing service).
    pub fn model_publisher(&self) -> Result<Publisher> {
        Publisher::new(self, Topic::Model)
    }

    /// Subscriber of the object model; requests the history, so a late or restarted worker
    /// gets the current model as soon as the publisher refreshes (it is woken up for it).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`].
    pub fn model_subscriber(&self) -> Result<Subscriber> {
        Subscriber::new(self, Topic::Model)
    }

    /// Publisher of evaluation results (a worker). No overflow: a full subscriber is retried
    /// for [`IpcConfig::backpressure`], then [`IpcError::Backpressure`];
    /// [`IpcError::NoSubscriber`] if nobody was reached.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`].
    pub fn results_publisher(&self) -> Result<Publisher> {
        Publisher::new(self, Topic::Results)
    }

    /// Subscriber of evaluation results (aggregate), buffer [`IpcConfig::results_buffer`].
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`].
    pub fn results_subscriber(&self) -> Result<Subscriber> {
        Subscriber::new(self, Topic::Results)
    }

    /// Publisher of the authoritative control state (e.g. a Stop/Cancel event). History 1
    /// per publisher: a late joiner receives the last sample of every live control publisher.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`].
    pub fn control_publisher(&self) -> Result<Publisher> {
        Publisher::new(self, Topic::Control)
    }

    /// Subscriber of the control state; its [`Wakeup`] is the control wake-up event.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`].
    pub fn control_subscriber(&self) -> Result<Subscriber> {
        Subscriber::new(self, Topic::Control)
    }

    /// The single server of the `work` service (perturb).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`], e.g. `ExceedsMaxSupportedServers` if another server is alive.
    pub fn work_server(&self) -> Result<WorkServer> {
        WorkServer::new(self)
    }

    /// A client of the `work` service (a worker).
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`].
    pub fn work_client(&self) -> Result<WorkClient> {
        WorkClient::new(self)
    }
}
