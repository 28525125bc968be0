//! A worker process: pulls leases from the perturb stage, evaluates them and
//! publishes one result per perturbation, with bounded backpressure: a stuck
//! aggregator makes the send fail after a bound, and the worker retries
//! rather than blocking forever.

use std::collections::VecDeque;
use std::time::Duration;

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
    // The request in flight (with its bytes, to ask again if the server drops it).
    let mut pending: Option<(PendingWork, Vec<u8>)> = None;
    let mut unrequested: Option<Vec<u8>> = None;
    let mut server_missing_since: Option<std::time::Instant> = None;
    // Results not yet accepted by the aggregator, oldest first.
    let mut unsent: VecDeque<Vec<u8>> = VecDeque::new();
    let mut stuck_since: Option<std::time::Instant> = None;
    let mut has_model = false;
    // The plan result is out: every result of ours has been folded.
    let mut decided = false;

    let result = loop {
        // While the work server is not there yet, look again soon rather than at the next tick.
        let sleep = if unrequested.is_some() {
            RETRY_SLEEP
        } else {
            MAX_SLEEP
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
        if let Some((p, _)) = &pending {
            match p.try_take() {
                Ok(Some(reply)) => {
                    pending = None;
                    server_missing_since = None;
                    outgoing.extend(deliver(&mut host, None, &reply)?);
                }
                Ok(None) => {}
                // The server went away with our request: ask again (a late or
                // restarted perturb stage) unless it stays away.
                Err(IpcError::ServerGone { .. }) => {
                    if let Some((_, request)) = pending.take() {
                        unrequested = Some(request);
                    }
                }
                Err(e) => break Err(e.into()),
            }
        }
        for o in outgoing {
            match routing::route(&o.event).channel {
                Channel::Results => unsent.push_back(o.bytes),
                // At most one request in flight: the stage asks again after each batch.
                Channel::Work => unrequested = Some(o.bytes),
                _ => {}
            }
        }
        if let Some(request) = unrequested.take() {
            match work.request(&request) {
                Ok(p) => pending = Some((p, request)),
                // Not (or no longer) served: the perturb stage may still be starting.
                Err(IpcError::NoServer { .. }) => {
                    let since = *server_missing_since.get_or_insert_with(std::time::Instant::now);
                    if since.elapsed() > NO_SERVER_LIMIT {
                        break Err(ProcessError::PeerDied("perturb".into()));
                    }
                    unrequested = Some(request);
                }
                Err(e) => break Err(e.into()),
            }
        }
        // A batch's results wake the aggregator once, not once per result.
        let mut unrung = 0;
        let sent = loop {
            let Some(bytes) = unsent.front() else {
                break Ok(());
            };
            if unrung == RING_EVERY {
                results.ring()?;
                unrung = 0;
            }
            match results.send_unrung(bytes) {
                Ok(_) => {
                    unsent.pop_front();
                    stuck_since = None;
                    unrung += 1;
                }
                Err(IpcError::Backpressure { .. } | IpcError::NoSubscriber { .. }) => {
                    let since = *stuck_since.get_or_insert_with(std::time::Instant::now);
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
        if let Err(e) = sent {
            break Err(e);
        }
        // Published results live in this process's shared memory until the
        // aggregator has read them: stay (idle) until the run is decided.
        // A warm worker stays in the run until the supervisor ends it.
        if decided && unsent.is_empty() && !warm {
            break Ok(RunEnd::Done);
        }
    };
    host.finish()?;
    result
}
