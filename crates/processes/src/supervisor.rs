//! The supervisor (`pushgrasp plan`): starts the stage processes of one run
//! under one iceoryx2 prefix, follows the aggregator's progress, waits for
//! the plan result, stops the stages and removes every shared-memory file of
//! the prefix.

use std::io::Read;
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pushgrasp_events::{
    Event, PlanRequest, PlanResult, Progress, RunInfo, Stage, Stop, StopReason, decode,
};
use pushgrasp_ipc::{IpcConfig, IpcNode, Role, WaitLoop, Wake, cleanup_prefix, leftover_files};
use pushgrasp_pipeline::routing;
use pushgrasp_pipeline::{Machine, Recorder, StageHost, log_scene};

use crate::common::{ProcessError, TICK, sleep_before_deadline};
use crate::{StageKind, bootstrap};

/// How long the stages may take to publish the object model before the run is given up.
const STARTUP_LIMIT: Duration = Duration::from_secs(30);

/// How to run the processes of one plan.
#[derive(Debug, Clone)]
pub struct SupervisorConfig {
    pub ipc: IpcConfig,
    /// The `pushgrasp` executable that runs `stage ...`.
    pub exe: PathBuf,
    pub workers: u32,
    pub record_dir: Option<PathBuf>,
    pub run_info: RunInfo,
    pub request: PlanRequest,
    /// Set (e.g. by SIGINT) to cancel the run.
    pub cancel: Arc<AtomicBool>,
    /// How long stages get to finish their logs after being told to stop.
    pub stop_grace: Duration,
    /// When it passes, the aggregator is told (a logged `Deadline`) to end the run.
    pub deadline: Option<Instant>,
}

/// What a supervised run produced.
#[derive(Debug, Clone)]
pub struct Supervised {
    pub result: PlanResult,
    pub run_dir: Option<PathBuf>,
    /// From starting the first process to the first progress event.
    pub startup: Option<Duration>,
    /// Workers that died during the run (their leases were requeued).
    pub lost_workers: Vec<String>,
    /// Workers whose process was seen stopped (SIGSTOP, a debugger): they stopped
    /// answering, and their leases went to the others after the lease timeout.
    pub stopped_workers: Vec<String>,
    /// Shared-memory or socket files of the prefix still present after cleanup.
    pub leftovers: Vec<PathBuf>,
    /// Why the aggregator stopped sampling (its `Stop`).
    pub stop: Option<StopReason>,
}

struct StageChild {
    kind: StageKind,
    child: Child,
    stderr: Arc<Mutex<String>>,
    exited: Option<ExitStatus>,
    /// Whether it ended before it was told to stop.
    ended_early: bool,
    /// Whether its process was seen stopped (state `T` in `/proc`).
    seen_stopped: bool,
}

impl StageChild {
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
        let last = err.lines().last().unwrap_or("").to_string();
        if last.is_empty() {
            format!("the {} stage {status}", self.kind.label())
        } else {
            format!("the {} stage {status}: {last}", self.kind.label())
        }
    }
}

pub(crate) fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(0), _) => "exited".into(),
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!("was killed by signal {s}"),
        (None, None) => "ended".into(),
    }
}

fn spawn(
    config: &SupervisorConfig,
    kind: StageKind,
    boot: &[&[u8]],
) -> Result<StageChild, ProcessError> {
    let mut cmd = Command::new(&config.exe);
    cmd.arg("stage");
    match kind {
        StageKind::Worker(n) => cmd.args(["worker", "--instance", &n.to_string()]),
        other => cmd.arg(other.label()),
    };
    if let Some(dir) = &config.record_dir {
        cmd.arg("--record").arg(dir);
    }
    cmd.envs(config.ipc.to_env())
        .env(
            crate::common::SUPERVISOR_PID_ENV,
            std::process::id().to_string(),
        )
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().map_err(|e| {
        ProcessError::Failed(format!(
            "could not start the {} stage ({}): {e}",
            kind.label(),
            config.exe.display()
        ))
    })?;
    if let Some(mut stdin) = child.stdin.take()
        && let Err(e) = bootstrap::write(&mut stdin, boot)
    {
        // A worker that died before reading its start-up input is a lost worker like one
        // that dies later: the run goes on with the others (noticed on the next tick).
        if !matches!(kind, StageKind::Worker(_)) {
            let _ = child.kill();
            let _ = child.wait();
            return Err(ProcessError::Failed(format!(
                "could not hand the run to the {} stage: {e}",
                kind.label()
            )));
        }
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
                }
            }
        });
    }
    Ok(StageChild {
        kind,
        child,
        stderr,
        exited: None,
        ended_early: false,
        seen_stopped: false,
    })
}

fn terminate(children: &mut [StageChild], grace: Duration) {
    use nix::sys::signal::{Signal, kill};
    use nix::unistd::Pid;
    for c in children.iter_mut().filter(|c| c.exited.is_none()) {
        let pid = Pid::from_raw(c.child.id() as i32);
        let _ = kill(pid, Signal::SIGTERM);
        // A stopped (hung) process handles the SIGTERM once continued.
        let _ = kill(pid, Signal::SIGCONT);
    }
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline && children.iter().any(|c| c.exited.is_none()) {
        for c in children.iter_mut().filter(|c| c.exited.is_none()) {
            if let Ok(Some(s)) = c.child.try_wait() {
                c.exited = Some(s);
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    for c in children.iter_mut().filter(|c| c.exited.is_none()) {
        let _ = c.child.kill();
        c.exited = c.child.wait().ok();
    }
}

/// Runs the plan as separate processes; calls `on_progress` for each progress event.
pub fn supervise(
    config: &SupervisorConfig,
    mut on_progress: impl FnMut(&Progress),
) -> Result<Supervised, ProcessError> {
    let info = &config.run_info;
    let run_dir = config.record_dir.as_ref().map(|d| d.join(&info.run_id));
    let recorder = match &config.record_dir {
        Some(dir) => Some(Recorder::create(dir, info, Stage::Plan, None)?),
        None => None,
    };
    let mut plan = StageHost::for_run(info, Stage::Plan, 0, recorder);
    let opening = plan.send(vec![
        Event::RunInfo(Box::new(info.clone())),
        Event::PlanRequest(Box::new(config.request.clone())),
    ])?;

    let outcome = {
        let started = Instant::now();
        let mut children = Vec::new();
        // The work server and the results subscriber first: workers ask as soon as they have the model.
        let mut kinds = vec![StageKind::Perturb, StageKind::Aggregate];
        kinds.extend((0..config.workers.max(1)).map(StageKind::Worker));
        kinds.push(StageKind::Contour);
        // Each process gets the opening messages the routing table gives its stage.
        let boot_of = |kind: StageKind| -> Vec<&[u8]> {
            opening
                .iter()
                .filter(|o| routing::delivers(&o.event, kind.stage(), kind.instance()))
                .map(|o| o.bytes.as_slice())
                .collect()
        };
        // One stage before anything of the run exists in shared memory: if this process is
        // killed from here on, an orphan is there to remove what it left.
        let mut spawn_error = match spawn(config, kinds[0], &boot_of(kinds[0])) {
            Ok(c) => {
                children.push(c);
                None
            }
            Err(e) => Some(e),
        };
        let ports = match spawn_error.take() {
            Some(e) => Err(e),
            None => plan_ports(&config.ipc),
        };
        // The ports stay open until the stages are stopped (a cancel's Stop lives in them).
        let (outcome, _held_ports) = match ports {
            Err(e) => (Err(e), None),
            Ok(held) => {
                let (node, model_in, control_in, control_out) = &held;
                for &kind in &kinds[1..] {
                    match spawn(config, kind, &boot_of(kind)) {
                        Ok(c) => children.push(c),
                        Err(e) => {
                            spawn_error = Some(e);
                            break;
                        }
                    }
                }
                let outcome = match spawn_error {
                    Some(e) => Err(e),
                    None => follow(
                        config,
                        &mut plan,
                        node,
                        [model_in, control_in],
                        control_out,
                        &mut children,
                        started,
                        &mut on_progress,
                    ),
                };
                (outcome, Some(held))
            }
        };
        terminate(&mut children, config.stop_grace);
        if std::env::var_os("PUSHGRASP_DEBUG_STAGES").is_some() {
            for c in &children {
                eprintln!("[{}] {}", c.kind.label(), c.describe_exit());
            }
        }
        let stopped_workers = children
            .iter()
            .filter(|c| c.seen_stopped)
            .map(|c| {
                format!(
                    "{} stopped answering (its process was stopped)",
                    c.kind.label()
                )
            })
            .collect::<Vec<_>>();
        let lost_workers = children
            .iter()
            .filter(|c| matches!(c.kind, StageKind::Worker(_)) && c.ended_early)
            .filter(|c| c.exited.is_some_and(|s| !s.success()))
            .map(|c| c.describe_exit())
            .collect::<Vec<_>>();
        outcome
            .map(|(result, startup, stop)| (result, startup, stop, lost_workers, stopped_workers))
    };
    plan.finish()?;
    // Every node of the prefix is gone now: remove what iceoryx2 left behind.
    let cleanup = cleanup_prefix(&config.ipc);
    let leftovers = leftover_files(&config.ipc).unwrap_or_default();
    let (result, startup, stop, lost_workers, stopped_workers) = outcome?;
    cleanup?;
    Ok(Supervised {
        result,
        run_dir,
        startup,
        lost_workers,
        stopped_workers,
        leftovers,
        stop,
    })
}

pub(crate) type PlanPorts = (
    IpcNode,
    pushgrasp_ipc::Subscriber,
    pushgrasp_ipc::Subscriber,
    pushgrasp_ipc::Publisher,
);

/// The supervisor's node and ports: the model (for the scene), control in and out.
pub(crate) fn plan_ports(ipc: &IpcConfig) -> Result<PlanPorts, ProcessError> {
    let node = IpcNode::new(ipc, Role::Plan)?;
    let model_in = node.model_subscriber()?;
    let control_in = node.control_subscriber()?;
    let control_out = node.control_publisher()?;
    Ok((node, model_in, control_in, control_out))
}

#[allow(clippy::too_many_arguments)]
fn follow(
    config: &SupervisorConfig,
    plan: &mut StageHost<Machine>,
    node: &IpcNode,
    [model_in, control_in]: [&pushgrasp_ipc::Subscriber; 2],
    control_out: &pushgrasp_ipc::Publisher,
    children: &mut [StageChild],
    started: Instant,
    on_progress: &mut impl FnMut(&Progress),
) -> Result<(PlanResult, Option<Duration>, Option<StopReason>), ProcessError> {
    let wait = WaitLoop::new()?;
    let attached = wait.attach(
        &[((), control_in.wakeup()), ((), model_in.wakeup())],
        Some(TICK),
    )?;
    let mut startup = None;
    // The model, for the recording's Foxglove scene.
    let mut model: Option<pushgrasp_core::ObjectModel> = None;
    let mut deadline_sent = false;
    let mut stop = None;
    loop {
        let sleep = sleep_before_deadline(config.deadline, deadline_sent);
        let fired = match attached.wait(sleep)? {
            Wake::Terminate => {
                config.cancel.store(true, Ordering::Relaxed);
                None
            }
            Wake::Timeout => None,
            Wake::Events(f) => Some(f),
        };
        while let Some(bytes) = model_in.recv()? {
            if model.is_none()
                && let Ok(message) = decode(&bytes)
                && let Event::ObjectModel(m) = &message.event
                && plan.admit(&message, &bytes)?
            {
                model = m.to_model().ok();
                log_scene(plan, model.as_ref(), None)?;
            }
        }
        if model.is_none() && started.elapsed() > STARTUP_LIMIT {
            return Err(ProcessError::Failed(format!(
                "the stages did not start: no object model after {} s",
                STARTUP_LIMIT.as_secs()
            )));
        }
        while let Some(bytes) = control_in.recv()? {
            // Only this run's progress, stop and result, from the aggregator (or our own
            // cancel): anything else is logged on plan's `rejected` channel and ignored.
            let Ok(message) = decode(&bytes) else {
                plan.deliver(&bytes)?;
                continue;
            };
            if !plan.admit(&message, &bytes)? {
                continue;
            }
            match &message.event {
                Event::Progress(p) => {
                    startup.get_or_insert_with(|| started.elapsed());
                    on_progress(p);
                    plan.deliver_message(&message, &bytes)?;
                }
                Event::PlanResult(r) => {
                    plan.deliver_message(&message, &bytes)?;
                    log_scene(plan, model.as_ref(), Some(&r.report))?;
                    return Ok((PlanResult::clone(r), startup, stop));
                }
                Event::Stop(s) => {
                    if message.header.stage == Stage::Aggregate {
                        stop = Some(s.reason);
                    }
                    plan.deliver_message(&message, &bytes)?;
                }
                _ => {}
            }
        }
        if config.cancel.load(Ordering::Relaxed) {
            let stop = plan.send(vec![Event::Stop(Stop {
                reason: StopReason::Cancelled,
                perturbations: 0,
            })])?;
            let _ = control_out.send(&stop[0].bytes);
            return Err(ProcessError::Cancelled);
        }
        if let Some(deadline) = config.deadline
            && Instant::now() >= deadline
            && (!deadline_sent || fired.as_ref().is_none_or(|f| f.tick))
        {
            // Sent again on every tick until the result: a control subscriber keeps only
            // its newest samples.
            let message = plan.send(vec![Event::Deadline(pushgrasp_events::Deadline {
                after_ms: started.elapsed().as_millis() as u64,
            })])?;
            let _ = control_out.send(&message[0].bytes);
            deadline_sent = true;
        }
        if fired.is_none_or(|f| f.tick) {
            node.cleanup_dead_nodes();
            let _ = control_out.refresh();
            for c in children.iter_mut().filter(|c| c.exited.is_none()) {
                if !c.seen_stopped && crate::procinfo::is_stopped(c.child.id()) {
                    c.seen_stopped = true;
                }
                if let Ok(Some(s)) = c.child.try_wait() {
                    c.exited = Some(s);
                    c.ended_early = true;
                    if !matches!(c.kind, StageKind::Worker(_)) {
                        // Give the stage's stderr reader a moment to catch the last line.
                        std::thread::sleep(Duration::from_millis(50));
                        return Err(ProcessError::Failed(c.describe_exit()));
                    }
                }
            }
            // Workers exit by themselves once no work is left: only when all of them
            // are gone and none finished normally is the run lost.
            let workers = || {
                children
                    .iter()
                    .filter(|c| matches!(c.kind, StageKind::Worker(_)))
            };
            let working = workers().any(|c| c.exited.is_none());
            let finished = workers().any(|c| c.exited.is_some_and(|s| s.success()));
            if !working && !finished {
                let why = children
                    .iter()
                    .filter(|c| matches!(c.kind, StageKind::Worker(_)))
                    .map(StageChild::describe_exit)
                    .collect::<Vec<_>>()
                    .join("; ");
                return Err(ProcessError::Failed(format!(
                    "every worker is gone before the result: {why}"
                )));
            }
        }
    }
}
