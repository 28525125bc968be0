//! # pushgrasp-pipeline
//!
//! The planner as an event-sourced pipeline. Each stage is a deterministic
//! state machine ([`StageMachine`]) that consumes and produces
//! [`pushgrasp_events`] messages and knows nothing of transports or logs:
//!
//! | stage | consumes | produces |
//! |---|---|---|
//! | [`ContourStage`] | `PlanRequest` | `ObjectModel` |
//! | [`PerturbStage`] | `ObjectModel`, `WorkRequest`, `Stop`, `Tick`, `WorkerLost` | `PerturbationBatch`, `WorkIdle`, `LeaseRequeued` |
//! | [`WorkerStage`] | `ObjectModel`, `PerturbationBatch`, `WorkIdle` | `EvalResult`, `WorkRequest` |
//! | [`AggregateStage`] | `ObjectModel`, `EvalResult` | `Progress`, `Stop`, `PlanResult` |
//!
//! A [`StageHost`] moves encoded messages in and out of a machine and records
//! both directions to the stage's MCAP file ([`Recorder`]). The in-process
//! runner ([`run_in_process`]) drives the stages on threads; the stage
//! processes drive the same hosts over shared memory. [`replay`] re-runs the
//! recorded inputs and compares.
//!
//! The result equals `pushgrasp_core::plan` for the same parameters and seed,
//! whatever the number of workers, because the aggregate folds in `k` order.

mod admission;
mod aggregate;
mod contour;
mod host;
mod machine;
mod perturb;
mod record;
pub mod replay;
pub mod resume;
pub mod routing;
mod runner;
mod stages;
mod worker;

pub use admission::{admissible, senders_of};
pub use aggregate::AggregateStage;
pub use contour::{ContourStage, ModelMemo};
pub use host::{HostError, Outgoing, StageHost};
pub use machine::{Outbox, StageError, StageMachine, idempotency_key};
pub use perturb::{PerturbConfig, PerturbStage};
pub use record::{Direction, Recorder, run_info_map, stream_name, strip_annotations};
pub use runner::{RunConfig, RunError, RunOutput, log_scene, run_in_process};
pub use stages::{DRIVER_INSTANCE, DriverInputs, Machine, PlanSink, TICK};
pub use worker::WorkerStage;
