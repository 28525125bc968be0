//! What the station runs its requests on: a [`Mode`] of the one run API plus what
//! `station status` and `/healthz` show about it.

use pushgrasp_events::Progress;
use pushgrasp_run::{Finished, Mode, Run, RunFailure, WarmHandle};

/// Why a backend did not run a request.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BackendError {
    #[error(transparent)]
    Run(#[from] RunFailure),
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
    /// The run's failure ([`RunFailure::Cancelled`] when `run.cancel` was set).
    fn execute(
        &self,
        run: &Run,
        on_progress: &mut dyn FnMut(&Progress),
    ) -> Result<Finished, BackendError> {
        Ok(run.execute(on_progress)?)
    }

    /// Stage processes restarted so far.
    fn restarts(&self) -> u64 {
        0
    }

    /// The backend's processes (label and pid), for `station status`.
    fn processes(&self) -> Vec<(String, u32)> {
        Vec::new()
    }

    /// Why the backend cannot take the next run, if it cannot.
    fn problem(&self) -> Option<String> {
        None
    }

    /// Stops whatever the backend keeps running between requests.
    fn shutdown(&self) {}
}

/// Every run on threads of the station's own process ([`Mode::InProcess`]): nothing stays up
/// between requests, so there is nothing to restart. For debugging.
#[derive(Debug, Default)]
pub struct InProcessBackend;

impl Backend for InProcessBackend {
    fn name(&self) -> &'static str {
        "in-process"
    }

    fn mode(&self) -> Mode {
        Mode::InProcess
    }
}

/// Every run on stage processes started once ([`Mode::Station`]): a dead worker is
/// restarted during the run, a dead contour, perturb or aggregate process fails the run in
/// flight and is restarted for the next one.
#[derive(Debug)]
pub struct WarmBackend {
    warm: WarmHandle,
}

impl WarmBackend {
    /// The backend of a started warm pipeline.
    pub fn new(warm: WarmHandle) -> WarmBackend {
        WarmBackend { warm }
    }
}

impl Backend for WarmBackend {
    fn name(&self) -> &'static str {
        "warm"
    }

    fn mode(&self) -> Mode {
        Mode::Station(self.warm.clone())
    }

    fn restarts(&self) -> u64 {
        self.warm.health().restarts
    }

    fn processes(&self) -> Vec<(String, u32)> {
        self.warm.pids()
    }

    fn problem(&self) -> Option<String> {
        self.warm.health().failed
    }

    fn shutdown(&self) {
        match self.warm.shutdown() {
            Ok(left) if left.is_empty() => {}
            Ok(left) => crate::event(
                "leftovers",
                serde_json::json!({
                    "shared_memory_files": left.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
                }),
            ),
            Err(e) => crate::event(
                "shutdown_error",
                serde_json::json!({ "message": e.to_string() }),
            ),
        }
    }
}
