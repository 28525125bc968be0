//! What the station runs its requests on.

use pushgrasp_events::Progress;
use pushgrasp_run::{Finished, Mode, Run, RunFailure};

/// The stages a station's runs go through. The station calls [`Backend::execute`] for one
/// request at a time.
pub trait Backend: Send + Sync {
    /// A short name for `station status` and the event log (`in-process`, `warm`).
    fn name(&self) -> &'static str;

    /// The mode recorded in each run's `RunInfo.mode`.
    fn mode(&self) -> Mode;

    /// Runs `run` (whose `mode` is [`Backend::mode`]) to its result.
    ///
    /// # Errors
    /// The run's failure; [`RunFailure::Cancelled`] when `run.cancel` was set.
    fn execute(
        &self,
        run: &Run,
        on_progress: &mut dyn FnMut(&Progress),
    ) -> Result<Finished, RunFailure>;

    /// Stage processes restarted so far.
    fn restarts(&self) -> u64 {
        0
    }

    /// Whether the backend can take the next run.
    fn healthy(&self) -> bool {
        true
    }

    /// Stops whatever the backend keeps running between requests.
    fn shutdown(&self) {}
}

/// Every run on threads of the station's own process ([`Mode::InProcess`]): nothing stays up
/// between requests, so there is nothing to restart.
#[derive(Debug, Default)]
pub struct InProcessBackend;

impl Backend for InProcessBackend {
    fn name(&self) -> &'static str {
        "in-process"
    }

    fn mode(&self) -> Mode {
        Mode::InProcess
    }

    fn execute(
        &self,
        run: &Run,
        on_progress: &mut dyn FnMut(&Progress),
    ) -> Result<Finished, RunFailure> {
        run.execute(on_progress)
    }
}
