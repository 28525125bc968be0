//! # pushgrasp-station
//!
//! The long-running grasp station (`pushgrasp station`): requests come in over iceoryx2
//! request-response ([`ipc`]) or HTTP ([`http`]), wait in a bounded queue and run one at a
//! time on a [`Backend`]; answers are the documents `pushgrasp plan --json` prints plus a
//! station block ([`wire`]). Repeated parts are answered from a cache, `--retain` bounds the
//! recorded run directories, and every request leaves a JSON Lines event on stderr and a count
//! in the metrics.
//!
//! The binary supplies the [`Planner`] (its `plan` code), so a station answer is computed and
//! reported by exactly the code `plan` uses.

pub mod backend;
pub mod http;
pub mod ipc;
pub mod metrics;
pub mod service;
pub mod wire;

pub use backend::{Backend, BackendError, InProcessBackend, WarmBackend};
pub use service::{
    Failure, Interface, Job, MAX_NAME_LEN, Planned, Planner, Station, StationConfig, check_name,
    event,
};
pub use wire::{
    ErrorKind, PhotoInput, PlanCall, PlanParameters, StationBlock, StationRequest, StationResponse,
    StationStatus,
};
