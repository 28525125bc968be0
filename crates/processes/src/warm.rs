//! The warm supervisor: stage processes started once under one prefix that
//! serve one run after another (the station's pipeline).
//!
//! Each run is handed to every process on its standard input
//! ([`crate::commands`]) with the start-up messages the routing table gives
//! its stage; the processes answer `ended` once their log of the run is
//! complete, so a run directory is finished when [`WarmSupervisor::execute`]
//! returns. Messages of an earlier run that are still in flight are refused
//! by the run-id checks every stage makes.
//!
//! Faults: a worker that dies is started again under the same number (after
//! a backoff, within a limit per minute) and its leases are issued again, so
//! the run in flight gets the same result. No run waits for the backoff: the
//! other workers go on meanwhile. A contour, perturb or aggregate
//! process that dies fails the run in flight; the whole set of processes is
//! then started again before the next run.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pushgrasp_events::{
    Event, PlanRequest, PlanResult, Progress, RunInfo, Stage, Stop, StopReason, decode,
};
use pushgrasp_ipc::{IpcConfig, WaitLoop, Wake, cleanup_prefix, leftover_files};
use pushgrasp_log::StageLog;
use pushgrasp_pipeline::{Machine, Recorder, StageHost, log_scene, routing};

use crate::StageKind;
use crate::commands::{self, INVALID};
use crate::common::{ProcessError, SUPERVISOR_PID_ENV, TICK, sleep_before_deadline};
use crate::supervisor::{PlanPorts, describe, plan_ports};

/// How long the processes may take to open their ports.
const STARTUP_LIMIT: Duration = Duration::from_secs(30);

/// Added to twice the lease timeout for the smallest stall limit.
const STALL_MARGIN: Duration = Duration::from_secs(5);

/// When and how often a stage process that died is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    /// Wait before restarting a process after the first death in a minute.
    pub backoff_initial: Duration,
    /// The wait doubles with every further restart within a minute, up to this.
    pub backoff_max: Duration,
    /// At most this many restarts in any minute; beyond that the pipeline
    /// gives up, and every run fails until it is shut down.
    pub max_per_minute: u32,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            backoff_initial: Duration::from_millis(10),
            backoff_max: Duration::from_secs(2),
            max_per_minute: 20,
        }
    }
}

/// How to run the warm processes.
#[derive(Debug, Clone)]
pub struct WarmOptions {
    /// The services of every run, under one prefix.
    pub ipc: IpcConfig,
    /// The `pushgrasp` executable that runs `stage ... --warm`.
    pub exe: PathBuf,
    pub workers: u32,
    /// How long stages get to end a run, or to finish their logs when stopped.
    pub stop_grace: Duration,
    pub restart: RestartPolicy,
    /// A run that gets no message of its own (model, progress, stop, result) for this
    /// long is stalled: it fails, and every process is started again (counted as a
    /// restart). Never less than twice the run's lease timeout plus 5 s, so that a
    /// hung worker is left to its lease timeout first.
    pub stall_limit: Duration,
}

/// One run for the warm processes.
#[derive(Debug, Clone, Copy)]
pub struct WarmRequest<'a> {
    pub run_info: &'a RunInfo,
    pub request: &'a PlanRequest,
    /// Record every stage to `DIR/<run-id>/`.
    pub record_dir: Option<&'a Path>,
    /// Set to cancel this run (the processes stay up).
    pub cancel: &'a AtomicBool,
    /// When the run must end with the result folded so far.
    pub deadline: Option<Instant>,
}

/// What a warm run produced.
#[derive(Debug, Clone)]
pub struct WarmServed {
    pub result: PlanResult,
    pub run_dir: Option<PathBuf>,
    /// Workers that died during the run (started again; their leases were issued again).
    pub lost_workers: Vec<String>,
    /// Why the aggregator stopped sampling (its `Stop`).
    pub stop: Option<StopReason>,
    /// The object model the run planned with, as the contour stage published it (the
    /// supervisor decodes it anyway, for the scene log): a driver that needs it for its
    /// answer need not build it again. `None` if the run ended before it came.
    pub model: Option<pushgrasp_core::ObjectModel>,
}

/// The state of the warm processes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WarmStatus {
    pub alive: usize,
    pub expected: usize,
    pub restarts: u64,
    pub failed: Option<String>,
}

struct WarmChild {
    /// Which start this is (answers on standard output carry it).
    id: u64,
    kind: StageKind,
    child: Child,
    stdin: Option<ChildStdin>,
    stderr: Arc<Mutex<String>>,
    exited: Option<ExitStatus>,
    ready: bool,
    /// Handed the current run and not yet answered `ended`.
    in_run: bool,
}

impl WarmChild {
    fn describe_exit(&self) -> String {
        let status = match self.exited {
            Some(s) => describe(s),
            None => "is still running".into(),
        };
        let err = self
            .stderr
            .lock()
            .map(|s| s.trim().to_string())
            .unwrap_or_default();
        match err.lines().last() {
            Some(last) if !last.is_empty() => {
                format!("the {} stage {status}: {last}", self.kind.label())
            }
            _ => format!("the {} stage {status}", self.kind.label()),
        }
    }

    fn send(&mut self, frames: &[u8]) -> bool {
        match &mut self.stdin {
            Some(stdin) => stdin.write_all(frames).and_then(|_| stdin.flush()).is_ok(),
            None => false,
        }
    }

    fn reap(&mut self) -> bool {
        if self.exited.is_none()
            && let Ok(Some(s)) = self.child.try_wait()
        {
            self.exited = Some(s);
            self.in_run = false;
        }
        self.exited.is_some()
    }
}

/// The processes and the supervisor's own ports of one start of the pipeline.
struct Generation {
    children: Vec<WarmChild>,
    ports: Option<PlanPorts>,
}

/// Stage processes that stay up and serve one run after another.
pub struct WarmSupervisor {
    options: WarmOptions,
    generation: Generation,
    lines_tx: Sender<(u64, String)>,
    lines: Receiver<(u64, String)>,
    next_id: u64,
    restarts: u64,
    restart_times: VecDeque<Instant>,
    failed: Option<String>,
    /// Why the last run stalled: every process is started again before the next run.
    stalled: Option<String>,
    /// Dead workers whose restart is counted, and when their backoff ends. A run does
    /// not wait for them: the other workers go on, and each is started when due
    /// (during a run, handed that run).
    replacements: Vec<(Instant, u64)>,
    /// The last run was answered before its processes were told to end it (it was not
    /// recorded, so nothing waits for its logs): [`WarmSupervisor::settle`] ends it.
    unsettled: bool,
}

impl std::fmt::Debug for WarmSupervisor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WarmSupervisor")
            .field("prefix", self.options.ipc.prefix())
            .field("workers", &self.options.workers)
            .field("restarts", &self.restarts)
            .field("failed", &self.failed)
            .finish()
    }
}

impl WarmSupervisor {
    /// Starts every stage process and waits until each has opened its ports.
    pub fn start(options: WarmOptions) -> Result<WarmSupervisor, ProcessError> {
        let (lines_tx, lines) = mpsc::channel();
        let mut supervisor = WarmSupervisor {
            options,
            generation: Generation {
                children: Vec::new(),
                ports: None,
            },
            lines_tx,
            lines,
            next_id: 0,
            restarts: 0,
            restart_times: VecDeque::new(),
            failed: None,
            stalled: None,
            replacements: Vec::new(),
            unsettled: false,
        };
        if let Err(e) = supervisor.start_generation() {
            supervisor.stop_generation();
            return Err(e);
        }
        Ok(supervisor)
    }

    fn kinds(&self) -> Vec<StageKind> {
        // The work server and the results subscriber first, as in a one-shot run.
        let mut kinds = vec![StageKind::Perturb, StageKind::Aggregate];
        kinds.extend((0..self.options.workers.max(1)).map(StageKind::Worker));
        kinds.push(StageKind::Contour);
        kinds
    }

    fn start_generation(&mut self) -> Result<(), ProcessError> {
        let kinds = self.kinds();
        let first = self.spawn(kinds[0])?;
        self.generation.children.push(first);
        self.generation.ports = Some(plan_ports(&self.options.ipc)?);
        for &kind in &kinds[1..] {
            let child = self.spawn(kind)?;
            self.generation.children.push(child);
        }
        let until = Instant::now() + STARTUP_LIMIT;
        while self.generation.children.iter().any(|c| !c.ready) {
            if let Some(dead) = self
                .generation
                .children
                .iter_mut()
                .find_map(|c| c.reap().then_some(c))
            {
                std::thread::sleep(Duration::from_millis(50));
                return Err(ProcessError::Failed(format!(
                    "starting the warm pipeline: {}",
                    dead.describe_exit()
                )));
            }
            if Instant::now() > until {
                return Err(ProcessError::Failed(format!(
                    "the stage processes did not start within {} s",
                    STARTUP_LIMIT.as_secs()
                )));
            }
            self.pump(Duration::from_millis(20));
        }
        Ok(())
    }

    fn spawn(&mut self, kind: StageKind) -> Result<WarmChild, ProcessError> {
        let mut cmd = Command::new(&self.options.exe);
        cmd.arg("stage");
        match kind {
            StageKind::Worker(n) => cmd.args(["worker", "--instance", &n.to_string()]),
            other => cmd.arg(other.label()),
        };
        cmd.arg("--warm")
            .envs(self.options.ipc.to_env())
            .env(SUPERVISOR_PID_ENV, std::process::id().to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = cmd.spawn().map_err(|e| {
            ProcessError::Failed(format!(
                "could not start the {} stage ({}): {e}",
                kind.label(),
                self.options.exe.display()
            ))
        })?;
        let id = self.next_id;
        self.next_id += 1;
        if let Some(out) = child.stdout.take() {
            let tx = self.lines_tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines() {
                    let Ok(line) = line else { break };
                    if tx.send((id, line)).is_err() {
                        break;
                    }
                }
            });
        }
        let stderr = Arc::new(Mutex::new(String::new()));
        if let Some(mut pipe) = child.stderr.take() {
            let sink = stderr.clone();
            std::thread::spawn(move || {
                let mut buf = [0u8; 4096];
                while let Ok(n) = pipe.read(&mut buf) {
                    if n == 0 {
                        break;
                    }
                    if let Ok(mut s) = sink.lock() {
                        s.push_str(&String::from_utf8_lossy(&buf[..n]));
                        // Only the last lines matter (the cause of a death).
                        if s.len() > 64 << 10 {
                            let cut = s.len() - (16 << 10);
                            let cut = (cut..s.len()).find(|&i| s.is_char_boundary(i)).unwrap_or(0);
                            s.drain(..cut);
                        }
                    }
                }
            });
        }
        Ok(WarmChild {
            id,
            kind,
            stdin: child.stdin.take(),
            child,
            stderr,
            exited: None,
            ready: false,
            in_run: false,
        })
    }

    /// Waits up to `timeout` for an answer of a stage and applies it; returns an
    /// `invalid` answer's reason.
    fn pump(&mut self, timeout: Duration) -> Option<String> {
        let first = match self.lines.recv_timeout(timeout) {
            Ok(l) => l,
            Err(RecvTimeoutError::Timeout | RecvTimeoutError::Disconnected) => return None,
        };
        let mut invalid = None;
        let mut next = Some(first);
        while let Some((id, line)) = next {
            if let Some(c) = self.generation.children.iter_mut().find(|c| c.id == id) {
                match line.as_str() {
                    "ready" => c.ready = true,
                    "ended" => c.in_run = false,
                    other => {
                        if let Some(why) = other.strip_prefix(INVALID) {
                            invalid = Some(commands::unescape(why));
                        }
                    }
                }
            }
            next = self.lines.try_recv().ok();
        }
        invalid
    }

    /// Stops every process (SIGTERM, then SIGKILL after the grace), drops the
    /// supervisor's ports and removes the prefix's shared memory.
    fn stop_generation(&mut self) {
        use nix::sys::signal::{Signal, kill};
        use nix::unistd::Pid;
        let children = &mut self.generation.children;
        for c in children.iter_mut() {
            if c.reap() {
                continue;
            }
            let pid = Pid::from_raw(c.child.id() as i32);
            let _ = kill(pid, Signal::SIGTERM);
            let _ = kill(pid, Signal::SIGCONT);
        }
        let until = Instant::now() + self.options.stop_grace;
        while Instant::now() < until && children.iter_mut().any(|c| !c.reap()) {
            std::thread::sleep(Duration::from_millis(5));
        }
        for c in children.iter_mut() {
            if c.reap() {
                continue;
            }
            let _ = c.child.kill();
            c.exited = c.child.wait().ok();
        }
        children.clear();
        self.replacements.clear();
        self.generation.ports = None;
        let _ = cleanup_prefix(&self.options.ipc);
    }

    /// Counts a restart against the policy; the wait before it, or `Err` if the
    /// limit per minute is reached (the pipeline then stops serving).
    fn allow_restart(&mut self, what: &str) -> Result<Duration, ProcessError> {
        let now = Instant::now();
        while self
            .restart_times
            .front()
            .is_some_and(|t| now.duration_since(*t) > Duration::from_secs(60))
        {
            self.restart_times.pop_front();
        }
        let policy = self.options.restart;
        if self.restart_times.len() >= policy.max_per_minute as usize {
            let why = format!(
                "{what}: more than {} restarts within a minute; the pipeline gave up",
                policy.max_per_minute
            );
            self.failed = Some(why.clone());
            return Err(ProcessError::Failed(why));
        }
        let doublings = self.restart_times.len().min(16) as u32;
        self.restart_times.push_back(now);
        self.restarts += 1;
        Ok(policy
            .backoff_initial
            .saturating_mul(1 << doublings)
            .min(policy.backoff_max))
    }

    /// Replaces dead workers; starts everything again if another stage died.
    /// Done before every run; a caller may also do it while idle, so that the
    /// next run does not wait for the restart.
    ///
    /// # Errors
    /// The restart limit was reached (the pipeline then refuses every run), or
    /// a process could not be started again.
    pub fn heal(&mut self) -> Result<(), ProcessError> {
        self.settle();
        let mut dead_workers = Vec::new();
        let mut dead_other = None;
        for c in &mut self.generation.children {
            if c.reap() {
                match c.kind {
                    StageKind::Worker(_) => dead_workers.push(c.id),
                    _ => dead_other = Some(c.describe_exit()),
                }
            }
        }
        if self.generation.ports.is_none() {
            dead_other.get_or_insert_with(|| "the pipeline is stopped".into());
        }
        if let Some(why) = self.stalled.take() {
            dead_other.get_or_insert(why);
        }
        if let Some(why) = dead_other {
            let wait = self.allow_restart(&why)?;
            self.stop_generation();
            std::thread::sleep(wait);
            if let Err(e) = self.start_generation() {
                self.stop_generation();
                return Err(e);
            }
            return Ok(());
        }
        for id in dead_workers {
            self.schedule_replacement(id)?;
        }
        self.replace_due(&|_| None)?;
        Ok(())
    }

    /// Counts the restart of dead worker `id` (once) and schedules it after the backoff.
    fn schedule_replacement(&mut self, id: u64) -> Result<(), ProcessError> {
        if self.replacements.iter().any(|(_, r)| *r == id) {
            return Ok(());
        }
        let why = self
            .generation
            .children
            .iter()
            .find(|c| c.id == id)
            .map(WarmChild::describe_exit)
            .unwrap_or_default();
        let wait = self.allow_restart(&why)?;
        self.replacements.push((Instant::now() + wait, id));
        Ok(())
    }

    /// Starts the workers whose backoff has ended, handing each what `begin_for` gives
    /// (the run in flight, if any).
    fn replace_due<'b>(
        &mut self,
        begin_for: &impl Fn(StageKind) -> Option<&'b [u8]>,
    ) -> Result<(), ProcessError> {
        let now = Instant::now();
        let due: Vec<u64> = self
            .replacements
            .iter()
            .filter(|(t, _)| *t <= now)
            .map(|(_, id)| *id)
            .collect();
        self.replacements.retain(|(t, _)| *t > now);
        for id in due {
            let kind = self
                .generation
                .children
                .iter()
                .find(|c| c.id == id)
                .map(|c| c.kind);
            let begin = kind.and_then(begin_for);
            self.replace(id, begin)?;
        }
        Ok(())
    }

    /// Starts the process `id` again under the same stage and number; hands it
    /// `begin` (the run in flight) if there is one.
    fn replace(&mut self, id: u64, begin: Option<&[u8]>) -> Result<(), ProcessError> {
        let Some(slot) = self.generation.children.iter().position(|c| c.id == id) else {
            return Ok(());
        };
        let kind = self.generation.children[slot].kind;
        let mut child = self.spawn(kind)?;
        if let Some(frames) = begin {
            child.in_run = child.send(frames);
        }
        self.generation.children[slot] = child;
        Ok(())
    }

    /// Processes up, expected, restarts so far and why the pipeline gave up.
    pub fn status(&self) -> WarmStatus {
        WarmStatus {
            alive: self
                .generation
                .children
                .iter()
                .filter(|c| c.exited.is_none() && crate::procinfo::child_running(c.child.id()))
                .count(),
            expected: self.kinds().len(),
            restarts: self.restarts,
            failed: self.failed.clone(),
        }
    }

    /// The process ids of the stage processes, labelled (`perturb`, `worker-1`, ...).
    pub fn pids(&self) -> Vec<(String, u32)> {
        self.generation
            .children
            .iter()
            .filter(|c| c.exited.is_none())
            .map(|c| (c.kind.label(), c.child.id()))
            .collect()
    }

    /// Runs one plan through the warm processes; calls `on_progress` for every
    /// progress event.
    pub fn execute(
        &mut self,
        run: &WarmRequest<'_>,
        mut on_progress: impl FnMut(&Progress),
    ) -> Result<WarmServed, ProcessError> {
        self.settle();
        if let Some(why) = &self.failed {
            return Err(ProcessError::Failed(why.clone()));
        }
        self.heal()?;
        if run.record_dir.is_some() {
            // A recorded run has a log of every worker: wait for the backoff of the dead.
            if let Some(last) = self.replacements.iter().map(|(t, _)| *t).max() {
                std::thread::sleep(last.saturating_duration_since(Instant::now()));
            }
            self.replace_due(&|_| None)?;
        }
        let info = run.run_info;
        let run_dir = run.record_dir.map(|d| d.join(&info.run_id));
        let recorder = match run.record_dir {
            Some(dir) => Some(Recorder::create(dir, info, Stage::Plan, None)?),
            None => None,
        };
        let mut plan = StageHost::for_run(info, Stage::Plan, 0, recorder);
        let opening = plan.send(vec![
            Event::RunInfo(Box::new(info.clone())),
            Event::PlanRequest(Box::new(run.request.clone())),
        ])?;
        let begin_of = |kind: StageKind, record_dir: Option<&Path>| -> Vec<u8> {
            let messages: Vec<&[u8]> = opening
                .iter()
                .filter(|o| routing::delivers(&o.event, kind.stage(), kind.instance()))
                .map(|o| o.bytes.as_slice())
                .collect();
            commands::encode_begin(&messages, record_dir)
        };
        let begins: Vec<(StageKind, Vec<u8>)> = self
            .kinds()
            .into_iter()
            .map(|k| (k, begin_of(k, run.record_dir)))
            .collect();
        // A worker started again during the run records it only when no log of the run
        // bears its name: otherwise its predecessor's log keeps the name (the results the
        // replacement sends are in the aggregator's log). The predecessor is dead by then,
        // so whether it made its log is settled (it may have died before it could).
        let replacement_begins: Vec<(StageKind, Vec<u8>)> = self
            .kinds()
            .into_iter()
            .map(|k| (k, begin_of(k, None)))
            .collect();
        // The contour stage first: the model it builds is what every other stage waits
        // for; then the work server, the workers and the aggregator (the last to need it).
        let mut order: Vec<usize> = (0..self.generation.children.len()).collect();
        order.sort_by_key(|&i| match self.generation.children[i].kind {
            StageKind::Contour => 0,
            StageKind::Perturb => 1,
            StageKind::Worker(_) => 2,
            StageKind::Aggregate => 3,
        });
        for i in order {
            let c = &mut self.generation.children[i];
            if let Some((_, frames)) = begins.iter().find(|(k, _)| *k == c.kind) {
                // A process that cannot take it is dead: noticed on the first tick.
                c.in_run = c.send(frames);
            }
        }
        let logged = |kind: StageKind| {
            let Some(dir) = run.record_dir else {
                return true;
            };
            let instance = match kind {
                StageKind::Worker(n) => Some(n.to_string()),
                _ => None,
            };
            StageLog::new(&info.run_id, kind.stage().name(), instance.as_deref())
                .is_ok_and(|log| log.path_in(dir).exists())
        };
        let begin_for = |kind: StageKind| {
            let of = if logged(kind) {
                &replacement_begins
            } else {
                &begins
            };
            of.iter()
                .find(|(k, _)| *k == kind)
                .map(|(_, b)| b.as_slice())
        };
        let mut lost_workers = Vec::new();
        let mut stop = None;
        let mut model = None;
        let outcome = self.follow(
            run,
            &mut plan,
            &begin_for,
            (&mut lost_workers, &mut stop, &mut model),
            &mut on_progress,
        );
        let stage_died = matches!(outcome, Err(ProcessError::PeerDied(_)));
        // A result nobody records is answered at once; the processes end the run
        // meanwhile, before the next one ([`WarmSupervisor::settle`]).
        let answer_first = outcome.is_ok() && run.record_dir.is_none();
        // A worker that died after the last tick of the run is reported too (it is
        // replaced before the next run); `end_run` reaps it, so look before.
        let running: Vec<u64> = self
            .generation
            .children
            .iter()
            .filter(|c| matches!(c.kind, StageKind::Worker(_)) && c.exited.is_none())
            .map(|c| c.id)
            .collect();
        if answer_first {
            self.unsettled = true;
        } else {
            self.end_run();
        }
        for c in &mut self.generation.children {
            if running.contains(&c.id) && c.reap() {
                lost_workers.push(c.describe_exit());
            }
        }
        plan.finish()?;
        if stage_died {
            // Started again now, so the next run finds the pipeline whole.
            if let Err(e) = self.heal() {
                self.failed.get_or_insert_with(|| e.to_string());
            }
        }
        let result = match outcome {
            Ok(r) => r,
            Err(ProcessError::PeerDied(why)) => {
                return Err(match &self.failed {
                    Some(gave_up) => {
                        ProcessError::Failed(format!("{why}; the run failed and {gave_up}"))
                    }
                    None => ProcessError::StageRestarted(why),
                });
            }
            Err(e) => return Err(e),
        };
        Ok(WarmServed {
            result,
            run_dir,
            lost_workers,
            stop,
            model,
        })
    }

    /// Follows the run to its result. A stage other than a worker that dies
    /// ends it with [`ProcessError::PeerDied`] (carrying the description).
    fn follow<'b>(
        &mut self,
        run: &WarmRequest<'_>,
        plan: &mut StageHost<Machine>,
        begin_for: &impl Fn(StageKind) -> Option<&'b [u8]>,
        (lost_workers, stop, model): (
            &mut Vec<String>,
            &mut Option<StopReason>,
            &mut Option<pushgrasp_core::ObjectModel>,
        ),
        on_progress: &mut impl FnMut(&Progress),
    ) -> Result<PlanResult, ProcessError> {
        let started = Instant::now();
        let ports = self
            .generation
            .ports
            .take()
            .ok_or_else(|| ProcessError::Failed("the pipeline is stopped".into()))?;
        let outcome: Result<PlanResult, ProcessError> = (|| {
            let (node, model_in, control_in, control_out) = &ports;
            let wait = WaitLoop::new()?;
            let attached = wait.attach(
                &[((), control_in.wakeup()), ((), model_in.wakeup())],
                Some(TICK),
            )?;
            let mut deadline_sent = false;
            let mut last_check = Instant::now();
            let stall_limit = self
                .options
                .stall_limit
                .max(Duration::from_millis(run.run_info.lease_timeout_ms) * 2 + STALL_MARGIN);
            let mut last_news = Instant::now();
            loop {
                let sleep = sleep_before_deadline(run.deadline, deadline_sent);
                let fired = match attached.wait(sleep)? {
                    Wake::Terminate => {
                        run.cancel.store(true, Ordering::Relaxed);
                        None
                    }
                    Wake::Timeout => None,
                    Wake::Events(f) => Some(f),
                };
                while let Some(bytes) = model_in.recv()? {
                    if model.is_none()
                        && let Ok(message) = decode(&bytes)
                        && let Event::ObjectModel(m) = &message.event
                        && message.header.run_id == run.run_info.run_id
                        && plan.admit(&message, &bytes)?
                    {
                        *model = m.to_model().ok();
                        last_news = Instant::now();
                        log_scene(plan, model.as_ref(), None)?;
                    }
                }
                while let Some(bytes) = control_in.recv()? {
                    let Ok(message) = decode(&bytes) else {
                        plan.deliver(&bytes)?;
                        continue;
                    };
                    // Another run's messages (an earlier run's last progress) are refused.
                    if !plan.admit(&message, &bytes)? {
                        continue;
                    }
                    last_news = Instant::now();
                    match &message.event {
                        Event::Progress(p) => {
                            on_progress(p);
                            plan.deliver_message(&message, &bytes)?;
                        }
                        Event::PlanResult(r) => {
                            plan.deliver_message(&message, &bytes)?;
                            log_scene(plan, model.as_ref(), Some(&r.report))?;
                            return Ok(PlanResult::clone(r));
                        }
                        Event::Stop(s) => {
                            if message.header.stage == Stage::Aggregate {
                                *stop = Some(s.reason);
                            }
                            plan.deliver_message(&message, &bytes)?;
                        }
                        _ => {}
                    }
                }
                if let Some(why) = self.pump(Duration::ZERO) {
                    return Err(ProcessError::InvalidRequest(why));
                }
                if run.cancel.load(Ordering::Relaxed) {
                    let stop = plan.send(vec![Event::Stop(Stop {
                        reason: StopReason::Cancelled,
                        perturbations: 0,
                    })])?;
                    let _ = control_out.send(&stop[0].bytes);
                    return Err(ProcessError::Cancelled);
                }
                if let Some(deadline) = run.deadline
                    && Instant::now() >= deadline
                    && (!deadline_sent || fired.as_ref().is_none_or(|f| f.tick))
                {
                    // Sent again on every tick until the result: a control subscriber
                    // keeps only its newest samples.
                    let message = plan.send(vec![Event::Deadline(pushgrasp_events::Deadline {
                        after_ms: started.elapsed().as_millis() as u64,
                    })])?;
                    let _ = control_out.send(&message[0].bytes);
                    deadline_sent = true;
                }
                if last_news.elapsed() > stall_limit {
                    let why = format!(
                        "the run stalled: no model, progress or result for {} s",
                        stall_limit.as_secs()
                    );
                    self.stalled = Some(why.clone());
                    return Err(ProcessError::PeerDied(why));
                }
                self.replace_due(begin_for)?;
                // On the tick, and at least as often when messages keep the loop busy.
                if fired.is_none_or(|f| f.tick) || last_check.elapsed() >= TICK {
                    last_check = Instant::now();
                    node.cleanup_dead_nodes();
                    let _ = control_out.refresh();
                    let mut died = Vec::new();
                    for c in &mut self.generation.children {
                        let was_running = c.exited.is_none();
                        if c.reap() && was_running {
                            died.push((c.id, c.kind, c.describe_exit()));
                        }
                    }
                    for (id, kind, why) in died {
                        if !matches!(kind, StageKind::Worker(_)) {
                            // Give the stage's stderr reader a moment to catch the last line.
                            std::thread::sleep(Duration::from_millis(50));
                            let why = self
                                .generation
                                .children
                                .iter()
                                .find(|c| c.id == id)
                                .map_or(why, WarmChild::describe_exit);
                            return Err(ProcessError::PeerDied(why));
                        }
                        lost_workers.push(why);
                        self.schedule_replacement(id)?;
                    }
                }
            }
        })();
        self.generation.ports = Some(ports);
        outcome
    }

    /// Ends a run that was answered before its processes ended it, and waits until they
    /// did (see [`WarmSupervisor::end_run`]). Every run and [`WarmSupervisor::heal`]
    /// does it first; the owner of the supervisor calls it right after handing the
    /// answer on, so that the next run rarely waits for it.
    pub fn settle(&mut self) {
        if std::mem::take(&mut self.unsettled) {
            self.end_run();
        }
    }

    /// Ends the run in every process that has it and waits (up to the stop
    /// grace) until each answered that its log is complete; a process that
    /// does not answer is stopped (and replaced before the next run).
    fn end_run(&mut self) {
        let end = commands::encode_end();
        for c in &mut self.generation.children {
            if c.in_run && !c.reap() && !c.send(&end) {
                c.in_run = false;
            }
        }
        let until = Instant::now() + self.options.stop_grace;
        loop {
            let waiting = self
                .generation
                .children
                .iter_mut()
                .any(|c| c.in_run && !c.reap());
            if !waiting {
                return;
            }
            if Instant::now() >= until {
                break;
            }
            self.pump(Duration::from_millis(5));
        }
        for c in &mut self.generation.children {
            if c.in_run && !c.reap() {
                let _ = c.child.kill();
                c.exited = c.child.wait().ok();
                c.in_run = false;
            }
        }
    }

    /// Stops every process (their logs are finished) and removes every
    /// shared-memory file of the prefix; returns the files that remain.
    pub fn shutdown(mut self) -> Vec<PathBuf> {
        self.stop_generation();
        leftover_files(&self.options.ipc).unwrap_or_default()
    }
}

impl Drop for WarmSupervisor {
    fn drop(&mut self) {
        if !self.generation.children.is_empty() || self.generation.ports.is_some() {
            self.stop_generation();
        }
    }
}
