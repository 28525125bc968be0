//! What the station runs its requests on.

use pushgrasp_events::Progress;
use pushgrasp_run::{Finished, Mode, Run, RunFailure};

/// Why a backend did not run a request.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BackendError {
    #[error(transparent)]
    Run(#[from] RunFailure),
    /// The backend no longer runs anything (it was shut down, or its stages are gone).
    #[error("{0}")]
    Unavailable(String),
}

/// The stages a station's runs go through. The station calls [`Backend::execute`] for one
/// request at a time.
pub trait Backend: Send + Sync {
    /// A short name for `station status` and the event log (`in-process`, `warm`).
    fn name(&self) -> &'static str;

    /// The mode of each run's [`Run`].
    fn mode(&self) -> Mode;

    /// The mode recorded in each run's `RunInfo.mode`.
    fn mode_name(&self) -> &'static str {
        self.mode().name()
    }

    /// Runs `run` (whose `mode` is [`Backend::mode`]) to its result.
    ///
    /// # Errors
    /// The run's failure ([`RunFailure::Cancelled`] when `run.cancel` was set), or
    /// [`BackendError::Unavailable`].
    fn execute(
        &self,
        run: &Run,
        on_progress: &mut dyn FnMut(&Progress),
    ) -> Result<Finished, BackendError>;

    /// Stage processes restarted so far.
    fn restarts(&self) -> u64 {
        0
    }

    /// The backend's processes (label and pid), for `station status`.
    fn processes(&self) -> Vec<(String, u32)> {
        Vec::new()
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
    ) -> Result<Finished, BackendError> {
        Ok(run.execute(on_progress)?)
    }
}
