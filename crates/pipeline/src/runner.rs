//! The in-process runner: the stages on threads, connected by channels,
//! exchanging exactly the messages that the stage processes exchange over
//! shared memory. Each stage has a thread (under an adaptive policy the
//! perturb and aggregate stages and the first worker share one, see
//! `Layout`); the plan loop runs on the caller's.
//!
//! ```text
//!  plan --PlanRequest--> contour --ObjectModel--> perturb, workers, aggregate
//!  worker --WorkRequest--> perturb --PerturbationBatch | WorkIdle--> worker
//!  worker --EvalResult--> aggregate --Stop--> perturb
//!  perturb --LeaseRequeued--> aggregate --Progress, PlanResult--> plan
//! ```

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread;
use std::time::{Duration, Instant};

use pushgrasp_events::{
    Event, Message, ObjectModel, PlanRequest, PlanResult, Progress, RunInfo, Stage, StopReason,
};

use crate::host::{HostError, Outgoing, StageHost};
use crate::machine::StageMachine;
use crate::record::Recorder;
use crate::routing;
use crate::stages::{DriverInputs, Machine, TICK};

/// How to run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// Identity and settings of the run (logged by every stage).
    pub run_info: RunInfo,
    /// Number of worker threads (at least 1).
    pub workers: u32,
    /// Record every stage to `DIR/<run-id>/`.
    pub record_dir: Option<PathBuf>,
    /// Set to cancel the run; every stage then finishes its log and stops.
    pub cancel: Arc<AtomicBool>,
    /// When it passes, the plan loop sends a logged `Deadline` and the
    /// aggregator ends the run with what it has folded.
    pub deadline: Option<Instant>,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunOutput {
    pub model: ObjectModel,
    pub result: PlanResult,
    /// The run directory, when recording.
    pub run_dir: Option<PathBuf>,
    /// Why the aggregator stopped sampling (its `Stop`), as the plan saw it.
    pub stop: Option<pushgrasp_events::StopReason>,
}

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    #[error("the run was cancelled")]
    Cancelled,
    #[error("{stage} stage failed: {source}")]
    Stage {
        stage: &'static str,
        source: HostError,
    },
    #[error("could not create the {stage} log: {source}")]
    Record {
        stage: &'static str,
        source: pushgrasp_log::Error,
    },
    #[error("the {0} stage stopped without a result")]
    Lost(&'static str),
}

/// One message as it travels: the encoded bytes (what is logged and what
/// would cross shared memory) with their decoded form, so that a broadcast is
/// decoded once, not once per receiver. The bytes stay in the sender's `Vec`:
/// turning them into an `Arc<[u8]>` copied every recorded message once more
/// (the model and the plan result are 100-200 KB each).
type Shared = Arc<(Message, Vec<u8>)>;

/// What travels on a stage's inbox.
enum Mail {
    /// Messages for this receiver, in the order they were sent: everything
    /// one stage produced for it in one turn of its loop. One send per
    /// receiver and turn, not per message, because every send to a sleeping
    /// thread is a wake-up (a futex call and a context switch), and those,
    /// not the stages' work, were most of an adaptive run's time.
    Messages(Vec<Shared>),
    /// The run is over: finish the log and exit now.
    Shutdown,
}

fn recorder(
    config: &RunConfig,
    stage: Stage,
    instance: Option<u32>,
) -> Result<Option<Recorder>, RunError> {
    let Some(dir) = &config.record_dir else {
        return Ok(None);
    };
    // A worker's thread is the run's critical path: its log is written behind it.
    let created = match stage {
        Stage::Worker => Recorder::create_behind(dir, &config.run_info, stage, instance),
        _ => Recorder::create(dir, &config.run_info, stage, instance),
    };
    created.map(Some).map_err(|source| RunError::Record {
        stage: stage.name(),
        source,
    })
}

/// The plan loop's inbox. Every message a stage sends the plan is queued in
/// order, but only those other than `Progress` wake the loop: it takes the
/// queued progress whenever it wakes, at the latest every 100 ms. A wake-up
/// per 1% of the run (a futex call on the sending stage's thread) was about
/// 8% of a short adaptive run.
#[derive(Default)]
struct PlanInbox {
    queue: Mutex<PlanQueue>,
    wake: Condvar,
}

#[derive(Default)]
struct PlanQueue {
    messages: Vec<Shared>,
    /// Whether a message that wakes the loop is queued.
    wanted: bool,
    shutdown: bool,
}

/// Why [`PlanInbox::take`] returned.
enum PlanWake {
    Mail,
    TimedOut,
    /// A stage failed (the plan loop ends the run with its error).
    Shutdown,
}

impl PlanInbox {
    fn queue(&self) -> MutexGuard<'_, PlanQueue> {
        // The queue is only pushed to and drained, so a panicked sender left it whole.
        self.queue.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn put(&self, messages: Vec<Shared>, wake: bool) {
        if messages.is_empty() {
            return;
        }
        let mut queue = self.queue();
        queue.messages.extend(messages);
        if wake {
            queue.wanted = true;
            self.wake.notify_one();
        }
    }

    fn shutdown(&self) {
        self.queue().shutdown = true;
        self.wake.notify_one();
    }

    /// Waits up to `timeout` for a message that wakes the loop; returns
    /// everything queued, in the order it was sent.
    fn take(&self, timeout: Duration) -> (Vec<Shared>, PlanWake) {
        let queue = self.queue();
        let (mut queue, _) = self
            .wake
            .wait_timeout_while(queue, timeout, |q| !q.wanted && !q.shutdown)
            .unwrap_or_else(PoisonError::into_inner);
        let woken = match (queue.shutdown, queue.wanted) {
            (true, _) => PlanWake::Shutdown,
            (false, true) => PlanWake::Mail,
            (false, false) => PlanWake::TimedOut,
        };
        queue.wanted = false;
        (std::mem::take(&mut queue.messages), woken)
    }
}

/// Where each stage's outputs go: the inboxes of the receivers the routing
/// table names. Stages that share a thread (see `Layout`) share its inbox,
/// and a message goes into an inbox once, whichever of its stages receive it.
#[derive(Clone)]
struct Routes {
    /// One inbox per stage thread.
    inboxes: Vec<Sender<Mail>>,
    /// Index into `inboxes` of each stage's inbox.
    perturb: usize,
    aggregate: usize,
    workers: Vec<usize>,
    plan: Arc<PlanInbox>,
}

impl Routes {
    /// Sends `out` to its receivers, one mail per inbox. A receiver that has
    /// already finished is not an error. The contour stage runs before the
    /// threads start and is fed directly.
    fn route(&self, out: Vec<Outgoing>) {
        let mut mail = vec![Vec::new(); self.inboxes.len()];
        let mut plan = Vec::new();
        let mut wake_plan = false;
        let mut targets = Vec::with_capacity(self.inboxes.len());
        for o in out {
            let route = routing::route(&o.event);
            let receives = |stage| route.receivers.contains(&stage);
            targets.clear();
            if receives(Stage::Perturb) {
                targets.push(self.perturb);
            }
            if receives(Stage::Aggregate) {
                targets.push(self.aggregate);
            }
            let to_plan = receives(Stage::Plan);
            wake_plan |= to_plan && !matches!(o.event, Event::Progress(_));
            if receives(Stage::Worker) {
                match routing::addressee(&o.event) {
                    Some(w) => targets.extend(self.workers.get(w as usize)),
                    None => targets.extend(&self.workers),
                }
            }
            targets.sort_unstable();
            targets.dedup();
            let shared: Shared = Arc::new((
                Message {
                    header: o.header,
                    event: o.event,
                },
                o.bytes,
            ));
            for &inbox in &targets {
                mail[inbox].push(shared.clone());
            }
            if to_plan {
                plan.push(shared);
            }
        }
        self.plan.put(plan, wake_plan);
        for (inbox, messages) in self.inboxes.iter().zip(mail) {
            if !messages.is_empty() {
                let _ = inbox.send(Mail::Messages(messages));
            }
        }
    }

    /// Tells every stage thread to finish now.
    fn shutdown(&self) {
        for inbox in &self.inboxes {
            let _ = inbox.send(Mail::Shutdown);
        }
    }
}

/// Runs the loop of one thread's stages (each message goes to those of them
/// the routing table names) until all have finished, the run is cancelled,
/// or one fails. With `clock`, the stages get a `Tick` every [`TICK`] once
/// they have the model, as the perturb process does, so lease timeouts mean
/// the same in both modes.
///
/// A stage that fails wakes the plan loop at once, so the run ends with that
/// error instead of waiting for stages that would never finish.
fn stage_loop(
    hosts: Vec<StageHost<Machine>>,
    inbox: Receiver<Mail>,
    routes: Routes,
    cancel: Arc<AtomicBool>,
    clock: Option<DriverInputs>,
    spin: Option<Duration>,
) -> Result<(), RunError> {
    let plan = routes.plan.clone();
    let outcome = run_stages(hosts, inbox, routes, &cancel, clock, spin);
    if outcome.is_err() {
        // Not the cancel flag: that one means the user cancelled.
        plan.shutdown();
    }
    outcome
}

/// Hands `message` to every host of `hosts` that receives it and has not
/// finished; appends what they send to `out`.
fn deliver(
    hosts: &mut [StageHost<Machine>],
    message: &Message,
    bytes: &[u8],
    out: &mut Vec<Outgoing>,
) -> Result<(), RunError> {
    for host in hosts.iter_mut() {
        let machine = host.machine();
        if machine.is_finished()
            || !routing::delivers(&message.event, machine.stage(), host.instance())
        {
            continue;
        }
        let stage = machine.stage().name();
        let sent = host
            .deliver_message(message, bytes)
            .map_err(|source| RunError::Stage { stage, source })?;
        // Most turns deliver one message to one stage: take its buffer
        // instead of copying every message into a new one.
        if out.is_empty() {
            *out = sent;
        } else {
            out.extend(sent);
        }
    }
    Ok(())
}

fn run_stages(
    mut hosts: Vec<StageHost<Machine>>,
    inbox: Receiver<Mail>,
    routes: Routes,
    cancel: &AtomicBool,
    mut clock: Option<DriverInputs>,
    spin: Option<Duration>,
) -> Result<(), RunError> {
    let mut has_model = false;
    let mut next_tick = Instant::now() + TICK;
    // Whether a stage may have work to do ahead ([`StageHost::prepare`]): then
    // the inbox is only looked at, not waited on.
    let mut ahead = false;
    let all_finished =
        |hosts: &[StageHost<Machine>]| hosts.iter().all(|h| h.machine().is_finished());
    loop {
        let wait = match clock {
            Some(_) => next_tick.saturating_duration_since(Instant::now()),
            None => Duration::from_millis(100),
        };
        let received = if ahead {
            match inbox.try_recv() {
                Ok(mail) => Some(mail),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => break,
            }
        } else if let Some(mail) = spin.and_then(|limit| poll_for(&inbox, limit)) {
            Some(mail)
        } else {
            match inbox.recv_timeout(wait) {
                Ok(mail) => Some(mail),
                Err(RecvTimeoutError::Timeout) => None,
                Err(RecvTimeoutError::Disconnected) => break,
            }
        };
        match received {
            Some(first) => {
                // Everything already waiting is handled in this turn and what
                // it produced is sent together (see `Mail`).
                let mut out = Vec::new();
                let mut end = false;
                for mail in std::iter::once(first).chain(inbox.try_iter()) {
                    let Mail::Messages(messages) = mail else {
                        end = true;
                        break;
                    };
                    for shared in messages {
                        let (message, bytes) = &*shared;
                        has_model |= matches!(message.event, Event::ObjectModel(_));
                        deliver(&mut hosts, message, bytes, &mut out)?;
                    }
                    if all_finished(&hosts) {
                        end = true;
                        break;
                    }
                }
                routes.route(out);
                if end {
                    break;
                }
                ahead = true;
            }
            None if ahead => {
                ahead = false;
                for host in hosts.iter_mut() {
                    ahead |= host.prepare();
                }
            }
            None => {}
        }
        if let Some(clock) = clock.as_mut()
            && Instant::now() >= next_tick
        {
            next_tick = Instant::now() + TICK;
            if has_model {
                let (message, bytes) = clock.tick();
                let mut out = Vec::new();
                deliver(&mut hosts, &message, &bytes, &mut out)?;
                routes.route(out);
            }
        }
        if cancel.load(Ordering::Relaxed) {
            break;
        }
    }
    for host in hosts {
        let stage = host.machine().stage().name();
        host.finish()
            .map_err(|source| RunError::Stage { stage, source })?;
    }
    Ok(())
}

/// Mail that arrives within `limit`, watched for without sleeping; `None`
/// if none came (or every sender is gone), for the caller to wait as usual.
///
/// A sleeping receiver costs its sender a futex wake and itself the
/// scheduler's wake-up latency, tens of microseconds on this 2-core machine,
/// twice per adaptive round and worker; polling costs neither.
fn poll_for(inbox: &Receiver<Mail>, limit: Duration) -> Option<Mail> {
    let until = Instant::now() + limit;
    loop {
        // The clock is read once per batch of polls: it costs more than one.
        for _ in 0..64 {
            match inbox.try_recv() {
                Ok(mail) => return Some(mail),
                Err(TryRecvError::Empty) => std::hint::spin_loop(),
                Err(TryRecvError::Disconnected) => return None,
            }
        }
        if Instant::now() >= until {
            return None;
        }
    }
}

/// Perturbations drawn in the Foxglove scene of a recording.
const SCENE_PERTURBATIONS: u64 = 30;

/// Writes a `/plan/viz` Foxglove scene update: without a report the part and its
/// perturbations, with one the entities the plan adds to that (the ranked approach lines,
/// `g*`, the summary label).
pub fn log_scene<M: StageMachine>(
    plan: &mut StageHost<M>,
    model: Option<&pushgrasp_core::ObjectModel>,
    report: Option<&pushgrasp_core::PlanReport>,
) -> Result<(), HostError> {
    let Some(model) = model.filter(|_| plan.recorder_mut().is_some()) else {
        return Ok(());
    };
    let scene = match report {
        Some(_) => scene_json(model, report, &[]),
        None => scene_json(model, None, &scene_perturbations(model)),
    };
    write_scene(plan, &scene)
}

/// The perturbations a scene draws (the first [`SCENE_PERTURBATIONS`]).
fn scene_perturbations(model: &pushgrasp_core::ObjectModel) -> Vec<pushgrasp_core::Perturbation> {
    let shown = SCENE_PERTURBATIONS.min(model.params.perturbations as u64);
    (0..shown).map(|k| model.perturbation(k)).collect()
}

/// The `foxglove.SceneUpdate` JSON, stamped now, of `model` and `perturbations`, or (with a
/// report) of what its plan adds to that scene: the part and the perturbations are
/// written once, at the start.
fn scene_json(
    model: &pushgrasp_core::ObjectModel,
    report: Option<&pushgrasp_core::PlanReport>,
    perturbations: &[pushgrasp_core::Perturbation],
) -> Vec<u8> {
    let now = pushgrasp_log::now_ns().unwrap_or(0);
    match report {
        Some(report) => pushgrasp_scene::foxglove_plan_update_json(model, report, now, 1.0),
        None => pushgrasp_scene::foxglove_scene_update_json(model, None, perturbations, now, 1.0),
    }
}

/// Logs a scene from [`scene_json`] on `/plan/viz`, when the plan stage records.
fn write_scene<M: StageMachine>(plan: &mut StageHost<M>, scene: &[u8]) -> Result<(), HostError> {
    if let Some(recorder) = plan.recorder_mut() {
        recorder.log_json(
            "viz",
            pushgrasp_scene::FOXGLOVE_SCENE_UPDATE_SCHEMA_NAME,
            pushgrasp_scene::FOXGLOVE_SCENE_UPDATE_SCHEMA,
            scene,
        )?;
    }
    Ok(())
}

/// Hands `messages` to the plan's host, in order, until the plan result
/// comes (returned). Progress also goes to `on_progress`, and the
/// aggregate's `Stop` to `stop`.
fn take_plan_mail(
    plan: &mut StageHost<Machine>,
    messages: Vec<Shared>,
    on_progress: &mut impl FnMut(&Progress),
    stop: &mut Option<StopReason>,
) -> Result<Option<PlanResult>, HostError> {
    for shared in messages {
        let (message, bytes) = &*shared;
        match &message.event {
            Event::Progress(p) => on_progress(p),
            Event::Stop(s) if message.header.stage == Stage::Aggregate => *stop = Some(s.reason),
            _ => {}
        }
        plan.deliver_message(message, bytes)?;
        if let Some(r) = plan.machine().plan_result() {
            return Ok(Some(r.clone()));
        }
    }
    Ok(None)
}

/// Which thread runs which stage; threads start in index order.
///
/// A `fixed` run gives every stage its own thread, so that drawing, folding
/// and evaluating overlap (one thread for perturb and aggregate made large
/// fixed runs slower: a worker's request waited behind the fold of the
/// results before it). Its aggregate thread starts first: started after the
/// perturb thread, fixed runs with two workers took 4-19% longer.
///
/// An adaptive run synchronises at every round. Its perturb and aggregate
/// stages and worker 0 share thread 0, so that a round's last result, the
/// decision and the next round's lease pass no thread hand-off when that
/// worker has them; every other worker has a thread of its own. With one
/// worker the whole run is one thread: on `bench --adaptive in-process` it
/// went from 3.2x to 3.7x faster than `fixed`. Perturb and aggregate alone
/// on thread 0, with every worker on a thread of its own, was slower with
/// two workers as well.
///
/// Thread 0 takes the model in the order perturb, worker 0, aggregate: the
/// aggregate decides round 0 as the model arrives, and its decision must
/// find worker 0's requests already parked, or every lease of round 0 goes
/// to the workers of other threads while worker 0 idles.
///
/// With several threads, none more than the cores, an adaptive run's
/// threads poll their inboxes for [`ROUND_POLL`] before they sleep (see
/// [`poll_for`]): each round ends with every thread waiting for another.
/// A `fixed` run has no rounds (its stages wait for whole batches): it never
/// polls.
struct Layout {
    threads: usize,
    perturb: usize,
    aggregate: usize,
    workers: Vec<usize>,
    poll: Option<Duration>,
}

/// How long a thread of an adaptive run polls before it sleeps: longer than
/// a round's hand-offs and the aggregate's decision, short enough that a
/// run that waits for something else (a lease timeout) does not burn a core.
/// On `bench --adaptive in-process` 2 workers went from 1.19x to 1.38x
/// faster than 1; 1,000 us gained nothing more.
const ROUND_POLL: Duration = Duration::from_micros(200);

impl Layout {
    fn new(adaptive: bool, workers: u32, cores: usize) -> Layout {
        let workers = workers.max(1) as usize;
        if adaptive {
            Layout {
                threads: workers,
                perturb: 0,
                aggregate: 0,
                workers: (0..workers).collect(),
                poll: (workers > 1 && workers <= cores).then_some(ROUND_POLL),
            }
        } else {
            Layout {
                threads: 2 + workers,
                perturb: 1,
                aggregate: 0,
                workers: (2..2 + workers).collect(),
                poll: None,
            }
        }
    }
}

/// Runs `request` through the four stages on threads; calls `on_progress`
/// for every progress event.
pub fn run_in_process(
    request: PlanRequest,
    config: &RunConfig,
    mut on_progress: impl FnMut(&Progress),
) -> Result<RunOutput, RunError> {
    let run_id = config.run_info.run_id.clone();
    let workers = config.workers.max(1);
    let run_dir = config.record_dir.as_ref().map(|d| d.join(&run_id));

    // Asked once a process: it reads the cgroup's CPU quota (eight system calls).
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    let cores = *CORES.get_or_init(|| thread::available_parallelism().map_or(1, |n| n.get()));
    let layout = Layout::new(!request.params.policy.is_fixed(), workers, cores);
    let mut inboxes = Vec::new();
    let mut receivers = Vec::new();
    for _ in 0..layout.threads {
        let (tx, rx) = mpsc::channel();
        inboxes.push(tx);
        receivers.push(rx);
    }
    let plan_inbox = Arc::new(PlanInbox::default());
    let routes = Routes {
        inboxes,
        perturb: layout.perturb,
        aggregate: layout.aggregate,
        workers: layout.workers.clone(),
        plan: plan_inbox.clone(),
    };

    // Create every log before any thread starts, so a failure leaves nothing running.
    let info = &config.run_info;
    let host = |stage: Stage, instance: Option<u32>| -> Result<StageHost<Machine>, RunError> {
        Ok(StageHost::for_run(
            info,
            stage,
            instance.unwrap_or(0),
            recorder(config, stage, instance)?,
        )
        .in_process())
    };
    let mut plan = host(Stage::Plan, None)?;
    let mut contour = host(Stage::Contour, None)?;
    let mut thread_hosts: Vec<Vec<StageHost<Machine>>> =
        (0..layout.threads).map(|_| Vec::new()).collect();
    // In this order on a shared thread (see `Layout`).
    thread_hosts[layout.perturb].push(host(Stage::Perturb, None)?);
    for (w, &thread) in (0..workers).zip(&layout.workers) {
        thread_hosts[thread].push(host(Stage::Worker, Some(w))?);
    }
    thread_hosts[layout.aggregate].push(host(Stage::Aggregate, None)?);

    let plan_fail = |source: HostError| RunError::Stage {
        stage: "plan",
        source,
    };
    // The run's identity goes to every stage first, then the request to contour.
    let opening = plan
        .send(vec![
            Event::RunInfo(Box::new(config.run_info.clone())),
            Event::PlanRequest(Box::new(request)),
        ])
        .map_err(plan_fail)?;
    let contour_fail = |source: HostError| RunError::Stage {
        stage: "contour",
        source,
    };
    // The contour stage runs here, before the threads: its start-up inputs
    // directly, the rest by the routing table.
    let mut model_out = Vec::new();
    for o in &opening {
        if routing::delivers(&o.event, Stage::Contour, 0) {
            let message = Message {
                header: o.header.clone(),
                event: o.event.clone(),
            };
            model_out.extend(
                contour
                    .deliver_message(&message, &o.bytes)
                    .map_err(contour_fail)?,
            );
        }
    }
    routes.route(opening);
    let model = model_out
        .iter()
        .find_map(|o| match &o.event {
            Event::ObjectModel(m) => Some(m.clone()),
            _ => None,
        })
        .ok_or(RunError::Lost("contour"))?;
    // The planner's model the contour stage built: every stage takes it
    // instead of reassembling its own from the event (and so do the scenes).
    let planner = contour
        .machine()
        .contour()
        .and_then(|c| c.planner_model())
        .map(|(id, m)| (id.to_owned(), m.clone()));
    if let Some((id, planner)) = &planner {
        for host in thread_hosts.iter_mut().flatten() {
            host.machine_mut().offer_model(id, planner);
        }
    }
    contour.finish().map_err(contour_fail)?;
    // The scene's perturbations are drawn once, for the opening scene and the final one.
    let scene_model = match (&planner, config.record_dir.is_some()) {
        (Some((_, m)), true) => Some((&**m, scene_perturbations(m))),
        _ => None,
    };

    // The model goes into every inbox before any stage thread runs. Sent
    // later, one receiver could react to it (a worker's results) before the
    // main thread had handed it to the next (the aggregator, which cannot
    // fold a result without its model): the run failed or, before stage
    // errors ended the plan loop, hung.
    routes.route(model_out);

    let result = thread::scope(
        |scope| -> Result<(PlanResult, Option<StopReason>), RunError> {
            let mut handles = Vec::new();
            for (thread, (hosts, rx)) in thread_hosts.into_iter().zip(receivers).enumerate() {
                let (r, s, poll) = (routes.clone(), config.cancel.clone(), layout.poll);
                // The perturb stage's thread keeps the lease clock.
                let clock =
                    (thread == layout.perturb).then(|| DriverInputs::new(&run_id, Stage::Perturb));
                // Named after its stages, for profilers and debuggers ("perturb+aggregate").
                let name = hosts
                    .iter()
                    .map(|h| match h.machine().stage() {
                        Stage::Worker => format!("worker{}", h.instance()),
                        stage => stage.name().to_owned(),
                    })
                    .collect::<Vec<_>>()
                    .join("+");
                match thread::Builder::new()
                    .name(name)
                    .spawn_scoped(scope, move || stage_loop(hosts, rx, r, s, clock, poll))
                {
                    Ok(handle) => handles.push(handle),
                    Err(_) => {
                        // The threads already started finish their logs and exit.
                        routes.shutdown();
                        return Err(RunError::Lost("a stage thread could not start"));
                    }
                }
            }
            // The plan process's own loop: progress and the result.
            let mut outcome = Err(RunError::Lost("aggregate"));
            let mut stop = None;
            let started = Instant::now();
            let mut deadline = config.deadline;
            // The opening scene while the stages start on the model, not before they get it.
            // A failure ends the run like any plan-stage error: the stages are shut down below.
            let opening = match &scene_model {
                Some((m, perturbations)) => {
                    write_scene(&mut plan, &scene_json(m, None, perturbations))
                }
                None => Ok(()),
            };
            let opened = opening.is_ok();
            if let Err(e) = opening {
                outcome = Err(plan_fail(e));
            }
            loop {
                if !opened {
                    break;
                }
                let wait = match deadline {
                    Some(d) => d
                        .saturating_duration_since(Instant::now())
                        .min(Duration::from_millis(100)),
                    None => Duration::from_millis(100),
                };
                let (mail, woken) = plan_inbox.take(wait);
                match take_plan_mail(&mut plan, mail, &mut on_progress, &mut stop) {
                    Ok(None) => {}
                    Ok(Some(r)) => {
                        outcome = Ok(r);
                        break;
                    }
                    // A plan-stage error must still shut the stages down below:
                    // the scope waits for every thread.
                    Err(e) => {
                        outcome = Err(plan_fail(e));
                        break;
                    }
                }
                match woken {
                    PlanWake::Shutdown => break,
                    PlanWake::TimedOut if handles.iter().all(|h| h.is_finished()) => break,
                    PlanWake::Mail | PlanWake::TimedOut => {}
                }
                if config.cancel.load(Ordering::Relaxed) {
                    outcome = Err(RunError::Cancelled);
                    break;
                }
                // The clock is read here, by the driver; the stages see a logged event.
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    deadline = None;
                    let event = Event::Deadline(pushgrasp_events::Deadline {
                        after_ms: started.elapsed().as_millis() as u64,
                    });
                    match plan.send(vec![event]) {
                        Ok(out) => routes.route(out),
                        Err(e) => {
                            outcome = Err(plan_fail(e));
                            break;
                        }
                    }
                }
            }
            // The result is in (or the run failed): the perturb stage and any worker
            // still busy with a lease past the stop point finish their logs and exit.
            routes.shutdown();
            // Built while the stage threads finish their logs: the final scene is a pure
            // function of the model and the report, and the run's last serial step otherwise.
            let final_scene = match (&outcome, &scene_model) {
                (Ok(r), Some((m, perturbations))) => {
                    Some(scene_json(m, Some(&r.report), perturbations))
                }
                _ => None,
            };
            // The first stage error wins.
            let mut first_error = None;
            for h in handles {
                match h.join() {
                    Ok(Ok(())) => {}
                    Ok(Err(e)) => {
                        first_error.get_or_insert(e);
                    }
                    Err(_) => {
                        first_error.get_or_insert(RunError::Lost("a stage thread panicked"));
                    }
                }
            }
            if let Some(scene) = &final_scene {
                write_scene(&mut plan, scene).map_err(plan_fail)?;
            }
            plan.finish().map_err(plan_fail)?;
            match first_error {
                Some(e) => Err(e),
                None => outcome.map(|r| (r, stop)),
            }
        },
    )?;
    let (result, stop) = result;
    Ok(RunOutput {
        model: *model,
        result,
        run_dir,
        stop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polling_takes_mail_already_queued_and_gives_up_on_an_empty_or_closed_inbox() {
        let (tx, rx) = mpsc::channel();
        tx.send(Mail::Shutdown).expect("the receiver is alive");
        assert!(matches!(
            poll_for(&rx, Duration::ZERO),
            Some(Mail::Shutdown)
        ));
        assert!(poll_for(&rx, Duration::from_micros(50)).is_none());
        drop(tx);
        assert!(poll_for(&rx, Duration::from_secs(60)).is_none());
    }

    #[test]
    fn polling_sees_mail_sent_while_it_polls() {
        let (tx, rx) = mpsc::channel();
        let sender = thread::spawn(move || {
            thread::sleep(Duration::from_millis(5));
            tx.send(Mail::Shutdown).expect("the receiver is alive");
            tx
        });
        // Far longer than the sender needs, so the test cannot time out on a busy host;
        // it returns as soon as the mail is in.
        assert!(matches!(
            poll_for(&rx, Duration::from_secs(60)),
            Some(Mail::Shutdown)
        ));
        drop(sender.join().expect("the sender does not panic"));
    }

    #[test]
    fn only_an_adaptive_run_with_a_core_per_thread_polls() {
        assert_eq!(Layout::new(true, 2, 2).poll, Some(ROUND_POLL));
        assert_eq!(Layout::new(true, 1, 2).poll, None);
        assert_eq!(Layout::new(true, 4, 2).poll, None);
        assert_eq!(Layout::new(false, 2, 8).poll, None);
    }
}
