//! A worker process: pulls leases from the perturb stage, evaluates them and
//! publishes one result per perturbation, with bounded backpressure: a stuck
//! aggregator makes the send fail after a bound, and the worker retries
//! rather than blocking forever.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use pushgrasp_events::{Event, Stage, decode};
use pushgrasp_ipc::{IpcError, IpcNode, PendingWork, Role, WaitLoop, Wake};
use pushgrasp_pipeline::StageHost;
use pushgrasp_pipeline::routing::{self, Channel};

use crate::commands::{RunEnd, check_during_run};
use crate::common::{
    Dependencies, MAX_SLEEP, ProcessError, RETRY_SLEEP, StageOptions, TICK, accept, deliver,
    recorder,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    Model,
    Work,
    Control,
    Commands,
}

/// How long a worker waits for a work server before giving up.
const NO_SERVER_LIMIT: Duration = Duration::from_secs(10);

/// Results sent before the aggregator is woken, at most (well below its buffer, so a
/// sleeping aggregator never holds a send back).
const RING_EVERY: usize = 32;

/// How long a worker keeps retrying results the aggregator does not take.
const GIVE_UP_AFTER: Duration = Duration::from_secs(30);

/// The process's node and ports, open for as long as it lives.
struct Ports {
    node: IpcNode,
    model_sub: pushgrasp_ipc::Subscriber,
    work: pushgrasp_ipc::WorkClient,
    results: pushgrasp_ipc::Publisher,
    control: pushgrasp_ipc::Subscriber,
}

impl Ports {
    fn open(instance: u32, options: &StageOptions) -> Result<Ports, ProcessError> {
        let node = IpcNode::new(&options.ipc, Role::Worker(instance))?;
        Ok(Ports {
            model_sub: node.model_subscriber()?,
            work: node.work_client()?,
            results: node.results_publisher()?,
            control: node.control_subscriber()?,
            node,
        })
    }
}

pub fn run(instance: u32, options: &StageOptions) -> Result<(), ProcessError> {
    if options.warm {
        let ports = Ports::open(instance, options)?;
        let mut deps = Dependencies::new([Role::Plan, Role::Perturb, Role::Aggregate]);
        return crate::commands::serve(
            options,
            || deps.check(&ports.node),
            |options, start, info, commands| {
                one_run(instance, &ports, options, start, info, Some(commands))
            },
        );
    }
    let (start, info) = crate::bootstrap::start()?;
    let ports = Ports::open(instance, options)?;
    one_run(instance, &ports, options, start, &info, None).map(drop)
}

fn one_run(
    instance: u32,
    ports: &Ports,
    options: &StageOptions,
    start: Vec<crate::bootstrap::Received>,
    info: &pushgrasp_events::RunInfo,
    mut commands: Option<&mut crate::commands::Commands>,
) -> Result<RunEnd, ProcessError> {
    let Ports {
        node,
        model_sub,
        work,
        results,
        control,
    } = ports;
    let warm = commands.is_some();
    let input = match commands {
        Some(_) => pushgrasp_ipc::InputFd::stdin(),
        None => None,
    };
    let mut host = StageHost::for_run(
        info,
        Stage::Worker,
        instance,
        recorder(options, info, Stage::Worker, Some(instance))?,
    );
    let (message, bytes) = &start[0];
    host.deliver_message(message, bytes)?;
    let mut deps = Dependencies::new([Role::Plan, Role::Perturb, Role::Aggregate]);
    let wait = WaitLoop::new()?;
    let attached = wait.attach_with_input(
        &[
            (Source::Model, model_sub.wakeup()),
            (Source::Work, work.wakeup()),
            (Source::Control, control.wakeup()),
        ],
        input.as_ref().map(|fd| (Source::Commands, fd)),
        Some(TICK),
    )?;
    let mut lane = Lane::default();
    let mut has_model = false;
    // The plan result is out: every result of ours has been folded.
    let mut decided = false;

    let result = loop {
        // While the work server is not there yet, look again soon rather than at the next tick.
        let sleep = if lane.unrequested.is_empty() {
            MAX_SLEEP
        } else {
            RETRY_SLEEP
        };
        let fired = match attached.wait(sleep)? {
            Wake::Terminate => break Ok(RunEnd::Terminated),
            Wake::Timeout => None,
            Wake::Events(f) => Some(f),
        };
        match check_during_run(commands.as_deref_mut()) {
            Ok(None) => {}
            Ok(Some(end)) => break Ok(end),
            Err(e) => break Err(e),
        }
        if fired.as_ref().is_some_and(|f| f.tick)
            && let Err(e) = deps.check(node)
        {
            break Err(e);
        }
        // Outputs to route: requests to the perturb stage, results to the aggregator.
        let mut outgoing = Vec::new();
        if !has_model {
            while let Some(bytes) = model_sub.recv()? {
                let Some(m) = accept(&mut host, &bytes)? else {
                    continue;
                };
                outgoing.extend(deliver(&mut host, Some(&m), &bytes)?);
                has_model = true;
            }
        }
        while let Some(bytes) = control.recv()? {
            // Progress is for the others; a foreign result must not end this worker.
            if let Ok(m) = decode(&bytes)
                && routing::delivers(&m.event, Stage::Worker, instance)
                && host.admit(&m, &bytes)?
            {
                deliver(&mut host, Some(&m), &bytes)?;
                decided |= matches!(m.event, Event::PlanResult(_));
            }
        }
        // One answer at a time: its results and the next request go out before the
        // next batch is evaluated, so the perturb stage is never left without a request.
        let served = loop {
            let reply = match lane.take_reply() {
                Ok(reply) => reply,
                Err(e) => break Err(e),
            };
            if let Some(bytes) = &reply {
                outgoing.extend(deliver(&mut host, None, bytes)?);
            }
            for o in outgoing.drain(..) {
                match routing::route(&o.event).channel {
                    Channel::Results => lane.unsent.push_back(o.bytes),
                    Channel::Work => lane.unrequested.push_back(o.bytes),
                    _ => {}
                }
            }
            if let Err(e) = lane.request(work).and_then(|()| lane.publish(results)) {
                break Err(e);
            }
            if reply.is_none() {
                break Ok(());
            }
        };
        if let Err(e) = served {
            break Err(e);
        }
        // Published results live in this process's shared memory until the
        // aggregator has read them: stay (idle) until the run is decided.
        // A warm worker stays in the run until the supervisor ends it.
        if decided && lane.unsent.is_empty() && !warm {
            break Ok(RunEnd::Done);
        }
    };
    host.finish()?;
    result
}

/// A worker's traffic with the perturb and aggregate stages during a run.
#[derive(Default)]
struct Lane {
    /// Requests in flight, oldest first (with their bytes, to ask again if the server
    /// drops one). More than one when the run keeps several leases per worker.
    pending: VecDeque<(PendingWork, Vec<u8>)>,
    /// Requests still to send.
    unrequested: VecDeque<Vec<u8>>,
    server_missing_since: Option<Instant>,
    /// Results not yet accepted by the aggregator, oldest first.
    unsent: VecDeque<Vec<u8>>,
    stuck_since: Option<Instant>,
}

impl Lane {
    /// The first answer that has come to a request in flight, if any. A request the
    /// server dropped (a late or restarted perturb stage) is asked again.
    fn take_reply(&mut self) -> Result<Option<Vec<u8>>, ProcessError> {
        let mut i = 0;
        while i < self.pending.len() {
            match self.pending[i].0.try_take() {
                Ok(Some(reply)) => {
                    self.pending.remove(i);
                    self.server_missing_since = None;
                    return Ok(Some(reply));
                }
                Ok(None) => i += 1,
                Err(IpcError::ServerGone { .. }) => {
                    if let Some((_, request)) = self.pending.remove(i) {
                        self.unrequested.push_back(request);
                    }
                }
                Err(e) => return Err(e.into()),
            }
        }
        Ok(None)
    }

    /// Sends the requests still to send, unless no work server is there (yet).
    fn request(&mut self, work: &pushgrasp_ipc::WorkClient) -> Result<(), ProcessError> {
        while let Some(request) = self.unrequested.pop_front() {
            match work.request(&request) {
                Ok(p) => self.pending.push_back((p, request)),
                // Not (or no longer) served: the perturb stage may still be starting.
                Err(IpcError::NoServer { .. }) => {
                    let since = *self.server_missing_since.get_or_insert_with(Instant::now);
                    if since.elapsed() > NO_SERVER_LIMIT {
                        return Err(ProcessError::PeerDied("perturb".into()));
                    }
                    self.unrequested.push_front(request);
                    return Ok(());
                }
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    /// Publishes the results the aggregator has room for; a batch's results wake it
    /// once, not once per result.
    fn publish(&mut self, results: &pushgrasp_ipc::Publisher) -> Result<(), ProcessError> {
        let mut unrung = 0;
        let sent = loop {
            let Some(bytes) = self.unsent.front() else {
                break Ok(());
            };
            if unrung == RING_EVERY {
                results.ring()?;
                unrung = 0;
            }
            match results.send_unrung(bytes) {
                Ok(_) => {
                    self.unsent.pop_front();
                    self.stuck_since = None;
                    unrung += 1;
                }
                Err(IpcError::Backpressure { .. } | IpcError::NoSubscriber { .. }) => {
                    let since = *self.stuck_since.get_or_insert_with(Instant::now);
                    if since.elapsed() > GIVE_UP_AFTER {
                        break Err(ProcessError::Failed(format!(
                            "the aggregator has not taken results for {} s",
                            GIVE_UP_AFTER.as_secs()
                        )));
                    }
                    break Ok(());
                }
                Err(e) => break Err(e.into()),
            }
        };
        if unrung > 0 {
            results.ring()?;
        }
        sent
    }
}
