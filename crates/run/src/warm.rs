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
use std::sync::atomic::Ordering;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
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
    /// A run with no news (model, progress, result) for this long fails and every
    /// process is started again; see [`WarmOptions::stall_limit`].
    pub stall_limit: Duration,
}

impl WarmConfig {
    /// Defaults: [`RestartPolicy::default`], 5 s stop grace, messages up to
    /// [`IpcConfig::DEFAULT_MAX_PAYLOAD`], a 60 s stall limit.
    pub fn new(exe: PathBuf, prefix: Prefix, workers: u32) -> WarmConfig {
        WarmConfig {
            exe,
            prefix,
            workers: workers.max(1),
            restart: RestartPolicy::default(),
            stop_grace: Duration::from_secs(5),
            max_message_bytes: IpcConfig::DEFAULT_MAX_PAYLOAD,
            stall_limit: Duration::from_secs(60),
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
            stall_limit: config.stall_limit,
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
    ///
    /// A worker that dies is replaced during the run. A contour, perturb or
    /// aggregate process that dies fails the attempt; every process is started
    /// again and the run is retried once (its progress then starts over, and
    /// the retry's recording replaces the failed attempt's).
    pub fn execute(
        &mut self,
        run: &Run,
        mut on_progress: impl FnMut(&Progress),
    ) -> Result<Finished, RunFailure> {
        self.runs += 1;
        let request = WarmRequest {
            run_info: &run.run_info,
            request: &run.request,
            record_dir: run.record_dir.as_deref(),
            cancel: &run.cancel,
            deadline: run.deadline,
        };
        let mut retried = false;
        let served = loop {
            match self.supervisor.execute(&request, &mut on_progress) {
                Err(ProcessError::StageRestarted(_))
                    if !retried && !run.cancel.load(Ordering::Relaxed) =>
                {
                    retried = true;
                    if let Some(dir) = &run.record_dir {
                        // Only this run's directory: the failed attempt's partial logs.
                        let _ = std::fs::remove_dir_all(dir.join(&run.run_info.run_id));
                    }
                }
                Err(ProcessError::StageRestarted(why)) if retried => {
                    return Err(RunFailure::Processes(ProcessError::Failed(format!(
                        "{why}; the run failed after one retry (the stages were started again)"
                    ))));
                }
                other => break other.map_err(failure)?,
            }
        };
        Ok(Finished {
            result: served.result,
            run_dir: served.run_dir,
            startup: None,
            lost_workers: served.lost_workers,
            stopped_workers: Vec::new(),
            leftovers: Vec::new(),
            stop: served.stop,
            model: served.model,
        })
    }

    /// The number of worker processes.
    pub fn workers(&self) -> u32 {
        self.workers
    }

    /// Lets the processes finish the last run if it was answered before they ended it
    /// (an unrecorded run is); the next run does it otherwise. Call it once the answer is
    /// handed on.
    pub fn settle(&mut self) {
        self.supervisor.settle();
    }

    /// Starts again whatever stage process died since the last run (every run
    /// does this first; calling it while idle keeps the restart off the next
    /// run's latency).
    ///
    /// # Errors
    /// The restart limit was reached, or a process could not be started.
    pub fn heal(&mut self) -> Result<(), RunFailure> {
        self.supervisor.heal().map_err(failure)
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

/// How often an idle owner thread looks at its processes (and restarts dead ones).
const IDLE_CHECK: Duration = Duration::from_millis(100);

/// What the owner thread of a [`WarmHandle`] is asked to do.
enum Command {
    Execute {
        run: Box<Run>,
        updates: Sender<Update>,
    },
    Shutdown {
        reply: Sender<Result<Vec<PathBuf>, RunFailure>>,
    },
}

/// What the owner thread reports about one run.
enum Update {
    Progress(Progress),
    Done(Box<Result<Finished, RunFailure>>),
}

/// The pipeline's state as last seen by its owner thread.
#[derive(Debug, Clone)]
struct Snapshot {
    health: WarmHealth,
    pids: Vec<(String, u32)>,
}

impl Snapshot {
    fn of(pipeline: &WarmPipeline) -> Snapshot {
        Snapshot {
            health: pipeline.health(),
            pids: pipeline.pids(),
        }
    }
}

#[derive(Debug)]
struct Owner {
    /// `None` once shut down.
    commands: Mutex<Option<Sender<Command>>>,
    snapshot: Arc<Mutex<Snapshot>>,
    thread: Mutex<Option<JoinHandle<()>>>,
    workers: u32,
}

/// A [`WarmPipeline`] on a thread of its own (its owner, on which the
/// processes were started and which outlives them), reached through cloneable
/// handles: the driver of [`Mode::Station`](crate::Mode::Station). Runs given
/// to [`Run::execute`] in that mode go to the owner thread one at a time; their
/// progress comes back to the calling thread. While idle, the owner thread
/// starts again any stage process that died.
///
/// ```no_run
/// # fn demo(mut run: pushgrasp_run::Run) -> Result<(), pushgrasp_run::RunFailure> {
/// use pushgrasp_run::{Mode, WarmConfig, WarmHandle};
/// let prefix = pushgrasp_ipc::Prefix::for_run("station-a").expect("a valid prefix");
/// let warm = WarmHandle::start(WarmConfig::new("pushgrasp".into(), prefix, 2))?;
/// run.mode = Mode::Station(warm.clone());
/// let finished = run.execute(|_| {})?;
/// println!("best grasp: {:?}", finished.result.report.best);
/// assert!(warm.shutdown()?.is_empty());
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct WarmHandle {
    owner: Arc<Owner>,
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    // Every update under these locks is one assignment: a panic leaves them consistent.
    mutex.lock().unwrap_or_else(|p| p.into_inner())
}

fn owner_gone() -> RunFailure {
    RunFailure::Unavailable("the warm pipeline was shut down or its owner thread is gone".into())
}

impl WarmHandle {
    /// Starts the owner thread, which starts every stage process; returns once
    /// they are up (or with the reason they are not).
    ///
    /// # Errors
    /// The processes (or the thread) could not be started.
    pub fn start(config: WarmConfig) -> Result<WarmHandle, RunFailure> {
        let workers = config.workers.max(1);
        let (started_tx, started) = mpsc::channel::<Result<(), RunFailure>>();
        let (commands_tx, commands) = mpsc::channel();
        let snapshot = Arc::new(Mutex::new(Snapshot {
            health: WarmHealth {
                processes_alive: 0,
                processes_expected: 0,
                restarts: 0,
                runs: 0,
                failed: None,
            },
            pids: Vec::new(),
        }));
        let shared = snapshot.clone();
        let thread = std::thread::Builder::new()
            .name("warm-pipeline".into())
            .spawn(move || match WarmPipeline::start(config) {
                Ok(pipeline) => {
                    *lock(&shared) = Snapshot::of(&pipeline);
                    let _ = started_tx.send(Ok(()));
                    serve(pipeline, &commands, &shared);
                }
                Err(e) => {
                    let _ = started_tx.send(Err(e));
                }
            })
            .map_err(|e| RunFailure::Unavailable(format!("starting the owner thread: {e}")))?;
        match started.recv() {
            Ok(Ok(())) => Ok(WarmHandle {
                owner: Arc::new(Owner {
                    commands: Mutex::new(Some(commands_tx)),
                    snapshot,
                    thread: Mutex::new(Some(thread)),
                    workers,
                }),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                let _ = thread.join();
                Err(RunFailure::Unavailable(
                    "the warm pipeline's owner thread ended while starting".into(),
                ))
            }
        }
    }

    /// Runs `run` on the owner thread's pipeline ([`WarmPipeline::execute`]);
    /// calls `on_progress` here for every progress event.
    pub(crate) fn execute(
        &self,
        run: &Run,
        mut on_progress: impl FnMut(&Progress),
    ) -> Result<Finished, RunFailure> {
        let (updates, received) = mpsc::channel();
        let mut run = run.clone();
        // The owner does not need the mode, and a handle inside the queued run
        // would keep the owner's command channel open.
        run.mode = crate::Mode::InProcess;
        {
            let commands = lock(&self.owner.commands);
            let sent = commands.as_ref().is_some_and(|c| {
                c.send(Command::Execute {
                    run: Box::new(run),
                    updates,
                })
                .is_ok()
            });
            if !sent {
                return Err(owner_gone());
            }
        }
        for update in received {
            match update {
                Update::Progress(p) => on_progress(&p),
                Update::Done(outcome) => return *outcome,
            }
        }
        Err(owner_gone())
    }

    /// The number of worker processes.
    pub fn workers(&self) -> u32 {
        self.owner.workers
    }

    /// The pipeline's state, as of the end of the last run or the owner
    /// thread's last idle check (a tenth of a second ago at most).
    pub fn health(&self) -> WarmHealth {
        lock(&self.owner.snapshot).health.clone()
    }

    /// The stage processes' ids, labelled (`contour`, `worker-1`, ...), as
    /// [`WarmHandle::health`] sees them.
    pub fn pids(&self) -> Vec<(String, u32)> {
        lock(&self.owner.snapshot).pids.clone()
    }

    /// Stops every process once the run in flight (if any) is over, removes
    /// the prefix's shared memory and ends the owner thread; returns the files
    /// that remain. Every handle then refuses runs; a second call returns no
    /// files.
    ///
    /// # Errors
    /// The pipeline's own shutdown failed.
    pub fn shutdown(&self) -> Result<Vec<PathBuf>, RunFailure> {
        let Some(commands) = lock(&self.owner.commands).take() else {
            return Ok(Vec::new());
        };
        let (reply, answer) = mpsc::channel();
        let outcome = match commands.send(Command::Shutdown { reply }) {
            Ok(()) => answer.recv().unwrap_or_else(|_| Err(owner_gone())),
            Err(_) => Err(owner_gone()),
        };
        if let Some(thread) = lock(&self.owner.thread).take() {
            let _ = thread.join();
        }
        outcome
    }
}

/// The owner thread: runs one command at a time; between them, keeps the
/// snapshot fresh and the pipeline whole.
fn serve(mut pipeline: WarmPipeline, commands: &Receiver<Command>, snapshot: &Mutex<Snapshot>) {
    loop {
        match commands.recv_timeout(IDLE_CHECK) {
            Ok(Command::Execute { run, updates }) => {
                let outcome = pipeline.execute(&run, |p| {
                    let _ = updates.send(Update::Progress(p.clone()));
                });
                // The restart count first (the station reports the restarts of the run
                // with its answer); the rest once the processes have ended the run.
                let health = pipeline.health();
                lock(snapshot).health = health;
                let _ = updates.send(Update::Done(Box::new(outcome)));
                pipeline.settle();
                *lock(snapshot) = Snapshot::of(&pipeline);
            }
            Ok(Command::Shutdown { reply }) => {
                let _ = reply.send(pipeline.shutdown());
                lock(snapshot).pids.clear();
                return;
            }
            Err(RecvTimeoutError::Timeout) => {
                let now = Snapshot::of(&pipeline);
                let broken = now.health.processes_alive < now.health.processes_expected;
                if broken && now.health.failed.is_none() {
                    // A failure to restart is kept in the health (and refuses runs).
                    let _ = pipeline.heal();
                    *lock(snapshot) = Snapshot::of(&pipeline);
                } else {
                    *lock(snapshot) = now;
                }
            }
            Err(RecvTimeoutError::Disconnected) => {
                // Every handle is gone without a shutdown: still stop the processes.
                let _ = pipeline.shutdown();
                return;
            }
        }
    }
}
