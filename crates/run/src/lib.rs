//! # pushgrasp-run
//!
//! The one run API: a [`Run`] is a plan request with its `RunInfo`, its
//! workers, its recording and a [`Mode`] saying how the stages are driven.
//! `pushgrasp plan`, `pushgrasp bench`, the station and the tests all call
//! [`Run::execute`]; the result is bit-identical whatever the mode.
//!
//! ```no_run
//! # fn demo(run_info: pushgrasp_events::RunInfo, request: pushgrasp_events::PlanRequest)
//! # -> Result<(), pushgrasp_run::RunFailure> {
//! use pushgrasp_run::{Mode, Run};
//! let run = Run::new(run_info, request, 2, Mode::InProcess);
//! let finished = run.execute(|progress| eprintln!("{} done", progress.done))?;
//! println!("best grasp: {:?}", finished.result.report.best);
//! # Ok(()) }
//! ```

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use pushgrasp_events::{PlanRequest, PlanResult, Progress, RunInfo, StopReason};
use pushgrasp_ipc::{IpcConfig, Prefix};
use pushgrasp_pipeline::{RunConfig, RunError, run_in_process};
use pushgrasp_processes::{ProcessError, SupervisorConfig, supervise};

mod warm;
pub use pushgrasp_processes::RestartPolicy;
pub use warm::{WarmConfig, WarmHandle, WarmHealth, WarmPipeline};

/// How the stages of a run are driven.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Mode {
    /// Every stage on a thread of this process, connected by channels.
    InProcess,
    /// Every stage its own process, over iceoryx2 shared memory.
    Processes(ProcessMode),
    /// On stage processes that stay up between runs (the station's): a warm
    /// pipeline on its owner thread. `Run::workers` is not used: the
    /// pipeline's worker processes serve the run.
    Station(WarmHandle),
}

impl Mode {
    /// The name recorded in `RunInfo.mode`.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::InProcess => "in-process",
            Mode::Processes(_) => "multi-process",
            Mode::Station(_) => "station",
        }
    }
}

/// Settings of the stage processes.
#[derive(Debug, Clone)]
pub struct ProcessMode {
    /// The run's iceoryx2 services.
    pub ipc: IpcConfig,
    /// The `pushgrasp` executable that runs `stage ...`.
    pub exe: PathBuf,
    /// How long stages get to finish their logs after being told to stop.
    pub stop_grace: Duration,
}

impl ProcessMode {
    /// Stage processes started from `exe`, with services under `prefix`
    /// sized for `workers` and for the object model `model`.
    pub fn new(
        exe: PathBuf,
        prefix: Prefix,
        workers: u32,
        model: &pushgrasp_core::ObjectModel,
    ) -> ProcessMode {
        ProcessMode {
            ipc: ipc_config(prefix, workers, model),
            exe,
            stop_grace: Duration::from_secs(5),
        }
    }
}

/// One plan run.
#[derive(Debug, Clone)]
pub struct Run {
    /// Identity and settings of the run (logged by every stage).
    pub run_info: RunInfo,
    pub request: PlanRequest,
    /// Evaluation workers (threads or processes; at least 1).
    pub workers: u32,
    /// Record every stage to `DIR/<run-id>/`.
    pub record_dir: Option<PathBuf>,
    /// Set (e.g. by a signal) to cancel the run; every stage then finishes its log.
    pub cancel: Arc<AtomicBool>,
    /// When it passes, the run ends with the result folded so far, stopped by
    /// [`StopReason::Deadline`] (in every mode; recorded and replayable: the
    /// stages learn it from a logged `Deadline` event, not from a clock).
    pub deadline: Option<Instant>,
    pub mode: Mode,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct Finished {
    pub result: PlanResult,
    /// The run directory, when recording.
    pub run_dir: Option<PathBuf>,
    /// Stage processes only: from starting the first process to the first progress event.
    pub startup: Option<Duration>,
    /// Workers that died during the run (their leases were issued again).
    pub lost_workers: Vec<String>,
    /// Workers whose process was seen stopped (SIGSTOP): they stopped answering.
    pub stopped_workers: Vec<String>,
    /// Shared-memory files of the run that could not be removed.
    pub leftovers: Vec<PathBuf>,
    /// Why the aggregator stopped sampling: all folded, the stop rule, or the deadline.
    pub stop: Option<StopReason>,
    /// The object model the run planned with, when the driver has it at hand
    /// ([`Mode::Station`]: the warm supervisor decodes the published one). `None`
    /// otherwise: build it from the request.
    pub model: Option<pushgrasp_core::ObjectModel>,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunFailure {
    #[error("the run was cancelled; any recording was finished cleanly")]
    Cancelled,
    #[error(transparent)]
    InProcess(RunError),
    #[error(transparent)]
    Processes(ProcessError),
    /// The request cannot be planned (the message `plan` gives for the same input).
    #[error("{0}")]
    InvalidRequest(String),
    /// The warm pipeline does not take runs (shut down, or its owner thread is gone).
    #[error("{0}")]
    Unavailable(String),
}

impl Run {
    /// A run of `request` with `workers` workers in `mode`, not recorded and
    /// not cancellable until those fields are set.
    pub fn new(run_info: RunInfo, request: PlanRequest, workers: u32, mode: Mode) -> Run {
        Run {
            run_info,
            request,
            workers,
            record_dir: None,
            cancel: Arc::default(),
            deadline: None,
            mode,
        }
    }

    /// Runs to the result; calls `on_progress` for every progress event.
    pub fn execute(&self, on_progress: impl FnMut(&Progress)) -> Result<Finished, RunFailure> {
        let workers = self.workers.max(1);
        let outcome = match &self.mode {
            Mode::InProcess => {
                let config = RunConfig {
                    run_info: self.run_info.clone(),
                    workers,
                    record_dir: self.record_dir.clone(),
                    cancel: self.cancel.clone(),
                    deadline: self.deadline,
                };
                run_in_process(self.request.clone(), &config, on_progress)
                    .map(|o| Finished {
                        result: o.result,
                        run_dir: o.run_dir,
                        startup: None,
                        lost_workers: Vec::new(),
                        stopped_workers: Vec::new(),
                        leftovers: Vec::new(),
                        stop: o.stop,
                        model: None,
                    })
                    .map_err(|e| match e {
                        RunError::Cancelled => RunFailure::Cancelled,
                        e => RunFailure::InProcess(e),
                    })
            }
            Mode::Processes(p) => {
                let config = SupervisorConfig {
                    ipc: p.ipc.clone(),
                    exe: p.exe.clone(),
                    workers,
                    record_dir: self.record_dir.clone(),
                    run_info: self.run_info.clone(),
                    request: self.request.clone(),
                    cancel: self.cancel.clone(),
                    stop_grace: p.stop_grace,
                    deadline: self.deadline,
                };
                supervise(&config, on_progress)
                    .map(|s| Finished {
                        result: s.result,
                        run_dir: s.run_dir,
                        startup: s.startup,
                        lost_workers: s.lost_workers,
                        stopped_workers: s.stopped_workers,
                        leftovers: s.leftovers,
                        stop: s.stop,
                        model: None,
                    })
                    .map_err(|e| match e {
                        ProcessError::Cancelled => RunFailure::Cancelled,
                        e => RunFailure::Processes(e),
                    })
            }
            Mode::Station(warm) => warm.execute(self, on_progress),
        };
        // A failure caused by the cancellation is the cancellation.
        match outcome {
            Err(_) if self.cancel.load(Ordering::Relaxed) => Err(RunFailure::Cancelled),
            other => other,
        }
    }
}

/// The iceoryx2 prefix of one start of a run: a hash of the exact run id plus a random
/// tail ([`Prefix::for_run_id`]), so distinct ids never share shared memory.
pub fn run_prefix(run_id: &str) -> Prefix {
    Prefix::for_run_id(run_id)
}

/// Services sized for the run's workers and its model.
fn ipc_config(prefix: Prefix, workers: u32, model: &pushgrasp_core::ObjectModel) -> IpcConfig {
    let model_bytes = pushgrasp_events::encode(
        &pushgrasp_events::Header::new("", pushgrasp_events::Stage::Contour, 0, 0, ""),
        &pushgrasp_events::Event::ObjectModel(Box::new(pushgrasp_events::ObjectModel::from_model(
            model, "", "",
        ))),
    )
    .len();
    IpcConfig::new(prefix)
        .with_workers(workers as usize)
        .with_model_slice((2 * model_bytes).next_power_of_two())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_that_differ_in_case_or_at_the_front_get_distinct_prefixes() {
        let long = "-and-a-very-long-tail-of-characters-that-is-the-same";
        let ids = [
            "Collide-1".to_string(),
            "collide-1".to_string(),
            format!("A{long}"),
            format!("B{long}"),
        ];
        let hashes: Vec<String> = ids
            .iter()
            .map(|id| run_prefix(id).id()[..16].to_string())
            .collect();
        for (i, a) in hashes.iter().enumerate() {
            assert!(!hashes[i + 1..].contains(a), "{ids:?}");
        }
    }
}
