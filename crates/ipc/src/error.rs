//! Typed errors of the transport layer.

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::node::{NodeCleanupFailure, NodeCreationFailure, NodeListFailure};
use iceoryx2::port::client::RequestSendError;
use iceoryx2::port::listener::{ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{NotifierCreateError, NotifierNotifyError};
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::port::update_connections::ConnectionFailure;
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::server::ServerCreateError;
use iceoryx2::waitset::{WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

/// Result alias of this crate.
pub type Result<T, E = IpcError> = std::result::Result<T, E>;

/// Everything that can go wrong in the transport layer.
///
/// The variants that a pipeline stage is expected to react to are spelled out
/// ([`IpcError::Backpressure`], [`IpcError::NoSubscriber`], [`IpcError::NoServer`],
/// [`IpcError::ServerGone`], [`IpcError::Timeout`], ...); failures reported by iceoryx2 itself
/// are wrapped in [`IpcError::Iceoryx`] together with the operation and service they belong to.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IpcError {
    /// A prefix, role, node or service name was rejected.
    #[error("invalid {what} {value:?}: {reason}")]
    InvalidName {
        /// What kind of name it was (`prefix`, `role`, ...).
        what: &'static str,
        /// The rejected value.
        value: String,
        /// Why it was rejected.
        reason: &'static str,
    },

    /// An [`IpcConfig`](crate::IpcConfig) setting is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),

    /// A payload is larger than the configured maximum (see
    /// [`IpcConfig::max_payload`](crate::IpcConfig::max_payload)).
    #[error("payload of {len} bytes on {service} exceeds the maximum of {max} bytes")]
    PayloadTooLarge {
        /// Service the payload was meant for or came from.
        service: &'static str,
        /// Length of the payload.
        len: usize,
        /// The configured maximum.
        max: usize,
    },

    /// The subscriber of a no-loss service did not take the sample within the bounded
    /// backpressure time: the sample was **not** delivered to it.
    #[error("{service}: a subscriber did not make room within {waited:?}; sample not delivered")]
    Backpressure {
        /// The service.
        service: &'static str,
        /// The configured bound that elapsed.
        waited: Duration,
    },

    /// A no-loss sample reached no subscriber at all (e.g. the aggregator is not running).
    #[error("{service}: no subscriber is connected, sample not delivered")]
    NoSubscriber {
        /// The service.
        service: &'static str,
    },

    /// A request was sent but no server is connected to the service.
    #[error("{service}: no server is connected")]
    NoServer {
        /// The service.
        service: &'static str,
    },

    /// The server dropped (or lost, after dead-node cleanup) a request without responding.
    #[error("{service}: the server went away before responding")]
    ServerGone {
        /// The service.
        service: &'static str,
    },

    /// A bounded wait elapsed.
    #[error("{what} timed out after {after:?}")]
    Timeout {
        /// What was waited for.
        what: &'static str,
        /// The bound that elapsed.
        after: Duration,
    },

    /// [`cleanup_prefix`](crate::cleanup_prefix) was called while nodes of the prefix are alive.
    #[error("prefix {prefix} is still in use by live nodes: {alive:?}")]
    PrefixInUse {
        /// The prefix.
        prefix: String,
        /// Names of the live nodes.
        alive: Vec<String>,
    },

    /// The iceoryx2 root directory is not private to this user (another account owns it or
    /// may write to it), so the run's files could be planted or removed by others.
    #[error("refusing the shared-memory directory {path}: {reason}", path = path.display())]
    UnsafeRoot {
        /// The directory.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },

    /// A shared-memory object of the prefix exists that this user did not create (or that
    /// is empty and cannot be ours): iceoryx2 would fail or wait forever on it.
    #[error("refusing to start: {path} {reason}", path = path.display())]
    ForeignFile {
        /// The file.
        path: PathBuf,
        /// Who owns it or what is wrong with it.
        reason: String,
    },

    /// iceoryx2 did not finish creating the process's node in time: it retries without
    /// limit on a global management segment that is empty or never initialised, which only
    /// a file planted under the prefix's name produces.
    #[error(
        "creating the shared-memory node {node} did not finish within {limit:?}{segments}; \
         if another process planted the prefix's node counter, remove it and start again"
    )]
    NodeCreationStuck {
        /// The node's name.
        node: String,
        /// The bound that elapsed.
        limit: Duration,
        /// `: <path>, ...` of the prefix's global management segments, or empty.
        segments: String,
    },

    /// SIGINT or SIGTERM arrived while iceoryx2 was still creating the node.
    #[error("interrupted while creating the shared-memory node {node}")]
    NodeCreationInterrupted {
        /// The node's name.
        node: String,
    },

    /// Another live run already uses this run id.
    #[error(
        "run id {run_id:?} is already in use by a live run ({holder}); pick another --run-id or wait for it to end"
    )]
    RunLive {
        /// The run id.
        run_id: String,
        /// What the lock file says about the live run (its pid).
        holder: String,
    },

    /// A file system operation failed.
    #[error("{op} {path}: {source}", path = path.display())]
    Io {
        /// What was attempted.
        op: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },

    /// iceoryx2 reported a failure.
    #[error("{op} ({service}): {source}")]
    Iceoryx {
        /// The operation that failed, e.g. `open service`, `create publisher`.
        op: &'static str,
        /// The service (or node) involved.
        service: String,
        /// The iceoryx2 error.
        #[source]
        source: Iox2Error,
    },
}

impl IpcError {
    pub(crate) fn iox(
        op: &'static str,
        service: impl Into<String>,
        source: impl Into<Iox2Error>,
    ) -> Self {
        Self::Iceoryx {
            op,
            service: service.into(),
            source: source.into(),
        }
    }
}

macro_rules! iox2_error {
    ($($(#[$doc:meta])* $variant:ident($ty:ty),)*) => {
        /// The iceoryx2 error types this crate can surface, unchanged.
        #[derive(Debug, thiserror::Error)]
        #[non_exhaustive]
        pub enum Iox2Error {
            $(
                $(#[$doc])*
                #[error(transparent)]
                $variant(#[from] $ty),
            )*
            /// Any other iceoryx2 failure, by its debug rendering.
            #[error("{0}")]
            Other(String),
        }
    };
}

iox2_error! {
    /// Node creation.
    NodeCreation(NodeCreationFailure),
    /// Listing nodes.
    NodeList(NodeListFailure),
    /// Removing a dead node's resources.
    NodeCleanup(NodeCleanupFailure),
    /// Opening or creating a publish-subscribe service.
    PubSubOpen(PublishSubscribeOpenOrCreateError),
    /// Opening or creating a request-response service.
    ReqRespOpen(RequestResponseOpenOrCreateError),
    /// Opening or creating an event service.
    EventOpen(EventOpenOrCreateError),
    /// Creating a publisher.
    PublisherCreate(PublisherCreateError),
    /// Creating a subscriber.
    SubscriberCreate(SubscriberCreateError),
    /// Creating a client.
    ClientCreate(ClientCreateError),
    /// Creating a server.
    ServerCreate(ServerCreateError),
    /// Creating a notifier.
    NotifierCreate(NotifierCreateError),
    /// Creating a listener.
    ListenerCreate(ListenerCreateError),
    /// Loaning memory for a sample, request or response.
    Loan(LoanError),
    /// Sending a sample or response.
    Send(SendError),
    /// Sending a request.
    RequestSend(RequestSendError),
    /// Receiving.
    Receive(ReceiveError),
    /// Updating connections.
    Connection(ConnectionFailure),
    /// Notifying listeners.
    Notify(NotifierNotifyError),
    /// Waiting on a listener.
    ListenerWait(ListenerWaitError),
    /// Creating a WaitSet.
    WaitSetCreate(WaitSetCreateError),
    /// Attaching to a WaitSet.
    WaitSetAttach(WaitSetAttachmentError),
    /// Running a WaitSet.
    WaitSetRun(WaitSetRunError),
}
