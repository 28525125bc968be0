//! # pushgrasp-processes
//!
//! The pipeline as separate OS processes exchanging the same CBOR events over
//! iceoryx2 shared memory. Each stage process hosts the stage's state machine
//! from `pushgrasp-pipeline` unchanged and records its own MCAP file.
//!
//! | module | process | iceoryx2 services |
//! |---|---|---|
//! | [`contour`] | `pushgrasp stage contour` | publishes `model` (history 1) |
//! | [`perturb`] | `pushgrasp stage perturb` | the only `work` server; publishes requeues on `results` |
//! | [`worker`] | `pushgrasp stage worker --instance N` | `work` client; publishes `results` |
//! | [`aggregate`] | `pushgrasp stage aggregate` | subscribes `results`; publishes `control` (progress, stop, result) |
//! | [`supervisor`] | `pushgrasp plan` | starts the others, reads `control`, stops them, cleans up |
//!
//! A stage process learns its run from its standard input: the supervisor
//! writes the encoded `RunInfo` (and, for contour, the `PlanRequest`) there
//! and closes it ([`bootstrap`]). Every process watches the processes it
//! depends on and exits with an error naming the one that died; the
//! supervisor stops the rest and removes every shared-memory file of the run.

pub mod aggregate;
pub mod bootstrap;
mod common;
pub mod contour;
pub mod perturb;
pub mod supervisor;
pub mod worker;

pub use common::{ProcessError, StageOptions};
pub use supervisor::{Supervised, SupervisorConfig, supervise};

/// Which stage a process runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageKind {
    Contour,
    Perturb,
    Worker(u32),
    Aggregate,
}

impl StageKind {
    /// The process's iceoryx2 role.
    pub fn role(self) -> pushgrasp_ipc::Role {
        match self {
            StageKind::Contour => pushgrasp_ipc::Role::Contour,
            StageKind::Perturb => pushgrasp_ipc::Role::Perturb,
            StageKind::Worker(n) => pushgrasp_ipc::Role::Worker(n),
            StageKind::Aggregate => pushgrasp_ipc::Role::Aggregate,
        }
    }

    /// `worker-2`, `perturb`, ...
    pub fn label(self) -> String {
        match self {
            StageKind::Worker(n) => format!("worker-{n}"),
            StageKind::Contour => "contour".into(),
            StageKind::Perturb => "perturb".into(),
            StageKind::Aggregate => "aggregate".into(),
        }
    }
}

/// Runs one stage process until it is done, told to stop, or a peer dies.
pub fn run_stage(kind: StageKind, options: &StageOptions) -> Result<(), ProcessError> {
    let result = match kind {
        StageKind::Contour => contour::run(options),
        StageKind::Perturb => perturb::run(options),
        StageKind::Worker(n) => worker::run(n, options),
        StageKind::Aggregate => aggregate::run(options),
    };
    // Orphaned (the supervisor was killed): nobody else will remove the run's
    // shared memory. Cleanup refuses while any node of the run lives, so the
    // last stage to go succeeds.
    if matches!(&result, Err(ProcessError::PeerDied(who)) if who == "plan") {
        std::thread::sleep(std::time::Duration::from_millis(200));
        let _ = pushgrasp_ipc::cleanup_prefix(&options.ipc);
    }
    result
}
