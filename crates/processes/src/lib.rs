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
pub mod commands;
mod common;
pub mod contour;
pub mod perturb;
pub mod procinfo;
pub mod supervisor;
pub mod warm;
pub mod worker;

pub use common::{ProcessError, StageOptions};
use pushgrasp_pipeline::routing::Channel;
pub use supervisor::{Supervised, SupervisorConfig, supervise};
pub use warm::{RestartPolicy, WarmOptions, WarmRequest, WarmServed, WarmStatus, WarmSupervisor};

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

    /// The pipeline stage the process hosts.
    pub fn stage(self) -> pushgrasp_events::Stage {
        use pushgrasp_events::Stage;
        match self {
            StageKind::Contour => Stage::Contour,
            StageKind::Perturb => Stage::Perturb,
            StageKind::Worker(_) => Stage::Worker,
            StageKind::Aggregate => Stage::Aggregate,
        }
    }

    /// The instance number (workers; 0 for the others).
    pub fn instance(self) -> u32 {
        match self {
            StageKind::Worker(n) => n,
            _ => 0,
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

/// The channels a stage's process reads: what its wrapper is handed at
/// start-up, subscribes to, serves, or makes itself. Together with the
/// pipeline's routing table this decides what reaches each machine; the
/// test below checks that every receiver the table names can hear the event.
pub fn listens(stage: pushgrasp_events::Stage) -> &'static [Channel] {
    use pushgrasp_events::Stage;
    match stage {
        // The supervisor: the model (for the recording's scene) and control.
        Stage::Plan => &[Channel::Model, Channel::Control],
        Stage::Contour => &[Channel::Start],
        Stage::Perturb => &[
            Channel::Start,
            Channel::Model,
            Channel::Work,
            Channel::Control,
            Channel::Local,
        ],
        Stage::Worker => &[
            Channel::Start,
            Channel::Model,
            Channel::Reply,
            Channel::Control,
        ],
        Stage::Aggregate => &[
            Channel::Start,
            Channel::Model,
            Channel::Results,
            Channel::Control,
        ],
    }
}

/// How long an orphaned stage may take to remove the run's shared memory.
const ORPHAN_CLEANUP_LIMIT: std::time::Duration = std::time::Duration::from_millis(1500);

/// How much longer than its cleanup an orphaned stage may live before it is made to
/// exit: a stage stuck inside the transport (iceoryx2 retries opening a file that a
/// killed peer left half made without a timeout) never gets to its own check.
const ORPHAN_EXIT_MARGIN: std::time::Duration = std::time::Duration::from_secs(5);

/// Runs one stage process until it is done, told to stop, or a peer dies.
///
/// A stage whose supervisor dies (even by SIGKILL, even before the stage started) stops
/// within a tick (the kernel's parent-death signal, and a check of the parent on every
/// tick) and then, with the other orphans, removes the run's shared memory.
pub fn run_stage(kind: StageKind, options: &StageOptions) -> Result<(), ProcessError> {
    let orphaned_at_start = common::watch_supervisor();
    common::exit_when_orphaned_for(ORPHAN_CLEANUP_LIMIT + ORPHAN_EXIT_MARGIN);
    let result = if orphaned_at_start {
        Err(ProcessError::PeerDied("plan".into()))
    } else {
        match kind {
            StageKind::Contour => contour::run(options),
            StageKind::Perturb => perturb::run(options),
            StageKind::Worker(n) => worker::run(n, options),
            StageKind::Aggregate => aggregate::run(options),
        }
    };
    // Orphaned: nobody else will remove the run's shared memory.
    if common::supervisor_gone() {
        common::remove_orphaned_run(&options.ipc, ORPHAN_CLEANUP_LIMIT);
        return Err(ProcessError::PeerDied("plan".into()));
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushgrasp_events::Stage;
    use pushgrasp_pipeline::routing::TABLE;

    const STAGES: [Stage; 5] = [
        Stage::Plan,
        Stage::Contour,
        Stage::Perturb,
        Stage::Worker,
        Stage::Aggregate,
    ];

    #[test]
    fn every_receiver_in_the_routing_table_listens_on_the_events_channel() {
        for (schema, route) in TABLE {
            for stage in route.receivers {
                assert!(
                    listens(*stage).contains(&route.channel),
                    "{schema} is routed to {} over {:?}, which its process does not read",
                    stage.name(),
                    route.channel
                );
            }
        }
    }

    #[test]
    fn every_channel_a_process_reads_carries_something_for_it() {
        for stage in STAGES {
            for channel in listens(stage) {
                // The supervisor reads the model only for its scene, not for its machine.
                if (stage, *channel) == (Stage::Plan, Channel::Model) {
                    continue;
                }
                assert!(
                    TABLE
                        .iter()
                        .any(|(_, r)| r.channel == *channel && r.receivers.contains(&stage)),
                    "{} reads {channel:?} but nothing on it is routed to it",
                    stage.name()
                );
            }
        }
    }

    #[test]
    fn a_process_is_started_with_the_events_the_table_gives_its_stage() {
        let kinds = [
            StageKind::Contour,
            StageKind::Perturb,
            StageKind::Worker(3),
            StageKind::Aggregate,
        ];
        for kind in kinds {
            let boot: Vec<&str> = TABLE
                .iter()
                .filter(|(_, r)| r.channel == Channel::Start && r.receivers.contains(&kind.stage()))
                .map(|(s, _)| *s)
                .collect();
            let expected: &[&str] = match kind {
                StageKind::Contour => &["pushgrasp.RunInfo", "pushgrasp.PlanRequest"],
                _ => &["pushgrasp.RunInfo"],
            };
            assert_eq!(boot, expected, "{}", kind.label());
        }
    }
}
