//! A pipeline whose stage processes stay up and serve many runs: [`WarmPipeline`].
//!
//! The contour, perturb and aggregate processes and the workers start once
//! under one iceoryx2 prefix; every [`WarmPipeline::execute`] is a run with its
//! own run id through the same processes, with the same result and the same
//! recording as a one-shot multi-process run of the same request.
//!
//! ```no_run
//! # fn demo(run: pushgrasp_run::Run) -> Result<(), pushgrasp_run::RunFailure> {
//! use pushgrasp_run::{WarmConfig, WarmPipeline};
//! let exe = std::path::PathBuf::from("pushgrasp");
//! let prefix = pushgrasp_ipc::Prefix::for_run("station-a").expect("a valid prefix");
//! let mut pipeline = WarmPipeline::start(WarmConfig::new(exe, prefix, 2))?;
//! let finished = pipeline.execute(&run, |_| {})?;
//! println!("best grasp: {:?}", finished.result.report.best);
//! assert!(pipeline.shutdown()?.is_empty());
//! # Ok(()) }
//! ```
//!
//! The kernel's parent-death signal of the stage processes follows the thread
//! that started them: keep the pipeline on one thread that lives as long as it.

use std::path::PathBuf;
use std::time::Duration;

use pushgrasp_events::Progress;
use pushgrasp_ipc::{IpcConfig, Prefix};
use pushgrasp_processes::{ProcessError, WarmOptions, WarmRequest, WarmSupervisor};

use crate::{Finished, RestartPolicy, Run, RunFailure};

/// How to start a warm pipeline.
#[derive(Debug, Clone)]
pub struct WarmConfig {
    /// The `pushgrasp` executable that runs `stage ... --warm`.
    pub exe: PathBuf,
    /// Every service of the pipeline lives under this prefix, for all its runs.
    pub prefix: Prefix,
    /// Evaluation worker processes (at least 1).
    pub workers: u32,
    pub restart: RestartPolicy,
    /// How long stages get to end a run, or to finish their logs when stopped.
    pub stop_grace: Duration,
    /// The largest encoded message accepted (bytes; the object model and a
    /// request with a photo are the largest). The services are created once;
    /// their samples grow on demand up to this.
    pub max_message_bytes: usize,
}

impl WarmConfig {
    /// Defaults: [`RestartPolicy::default`], 5 s stop grace, messages up to
    /// [`IpcConfig::DEFAULT_MAX_PAYLOAD`].
    pub fn new(exe: PathBuf, prefix: Prefix, workers: u32) -> WarmConfig {
        WarmConfig {
            exe,
            prefix,
            workers: workers.max(1),
            restart: RestartPolicy::default(),
            stop_grace: Duration::from_secs(5),
            max_message_bytes: IpcConfig::DEFAULT_MAX_PAYLOAD,
        }
    }

    fn ipc(&self) -> IpcConfig {
        IpcConfig::new(self.prefix.clone())
            .with_workers(self.workers.max(1) as usize)
            .with_max_payload(self.max_message_bytes.max(1 << 20))
    }
}

/// What a warm pipeline looks like right now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WarmHealth {
    /// Stage processes that are up (contour, perturb, aggregate and the workers).
    pub processes_alive: usize,
    /// Stage processes the pipeline runs when it is whole.
    pub processes_expected: usize,
    /// Stage processes started again after they died, since the start.
    pub restarts: u64,
    /// Runs executed (successful or not).
    pub runs: u64,
    /// Why the pipeline stopped serving runs (the restart limit was hit), if it did.
    pub failed: Option<String>,
}

/// Stage processes that serve one run after another.
#[derive(Debug)]
pub struct WarmPipeline {
    supervisor: WarmSupervisor,
    workers: u32,
    runs: u64,
}

fn failure(e: ProcessError) -> RunFailure {
    match e {
        ProcessError::Cancelled => RunFailure::Cancelled,
        ProcessError::InvalidRequest(why) => RunFailure::InvalidRequest(why),
        e => RunFailure::Processes(e),
    }
}

impl WarmPipeline {
    /// Starts every stage process and waits until each has opened its ports.
    pub fn start(config: WarmConfig) -> Result<WarmPipeline, RunFailure> {
        let options = WarmOptions {
            ipc: config.ipc(),
            exe: config.exe.clone(),
            workers: config.workers.max(1),
            stop_grace: config.stop_grace,
            restart: config.restart,
        };
        Ok(WarmPipeline {
            supervisor: WarmSupervisor::start(options).map_err(failure)?,
            workers: config.workers.max(1),
            runs: 0,
        })
    }

    /// Executes `run` on the pipeline's processes (its `mode` and `workers`
    /// are not used: the pipeline's processes serve it; record `run_info.workers`
    /// as [`WarmPipeline::workers`] for a recording that says so). Honours
    /// `run.cancel` and `run.deadline` for this run only; the processes stay up.
    /// Calls `on_progress` for every progress event.
    pub fn execute(
        &mut self,
        run: &Run,
        on_progress: impl FnMut(&Progress),
    ) -> Result<Finished, RunFailure> {
        self.runs += 1;
        let request = WarmRequest {
            run_info: &run.run_info,
            request: &run.request,
            record_dir: run.record_dir.as_deref(),
            cancel: &run.cancel,
            deadline: run.deadline,
        };
        let served = self
            .supervisor
            .execute(&request, on_progress)
            .map_err(failure)?;
        Ok(Finished {
            result: served.result,
            run_dir: served.run_dir,
            startup: None,
            lost_workers: served.lost_workers,
            stopped_workers: Vec::new(),
            leftovers: Vec::new(),
            stop: served.stop,
        })
    }

    /// The number of worker processes.
    pub fn workers(&self) -> u32 {
        self.workers
    }

    /// The pipeline's state.
    pub fn health(&self) -> WarmHealth {
        let status = self.supervisor.status();
        WarmHealth {
            processes_alive: status.alive,
            processes_expected: status.expected,
            restarts: status.restarts,
            runs: self.runs,
            failed: status.failed,
        }
    }

    /// The stage processes' ids, labelled (`contour`, `worker-1`, ...): for
    /// status displays and fault-injection tests.
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.supervisor.pids()
    }

    /// Stops every process (each finishes its log) and removes every
    /// shared-memory file of the prefix; returns the files that remain.
    pub fn shutdown(self) -> Result<Vec<PathBuf>, RunFailure> {
        Ok(self.supervisor.shutdown())
    }
}
