//! The perturb process: the only server of `work`. Workers pull leases;
//! requests that cannot be served yet are held and answered later. On every
//! tick the process feeds the stage a clock reading (lease timeouts) and
//! tells it about workers whose node died, so their leases are requeued.

use std::collections::{BTreeMap, VecDeque};

use pushgrasp_events::{Event, Stage, WorkerLost, decode};
use pushgrasp_ipc::{ClientId, IpcError, IpcNode, Role, WaitLoop, Wake, WorkRequest};
use pushgrasp_pipeline::routing::{self, Channel};
use pushgrasp_pipeline::{DriverInputs, Outgoing, StageHost};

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

/// Each worker's requests waiting for an answer, oldest first.
type Waiting = BTreeMap<u32, VecDeque<WorkRequest>>;

/// The process's node and ports, open for as long as it lives.
struct Ports {
    node: IpcNode,
    model_sub: pushgrasp_ipc::Subscriber,
    server: pushgrasp_ipc::WorkServer,
    control: pushgrasp_ipc::Subscriber,
    results: pushgrasp_ipc::Publisher,
}

impl Ports {
    fn open(options: &StageOptions) -> Result<Ports, ProcessError> {
        let node = IpcNode::new(&options.ipc, Role::Perturb)?;
        Ok(Ports {
            model_sub: node.model_subscriber()?,
            server: node.work_server()?,
            control: node.control_subscriber()?,
            results: node.results_publisher()?,
            node,
        })
    }
}

pub fn run(options: &StageOptions) -> Result<(), ProcessError> {
    if options.warm {
        let ports = Ports::open(options)?;
        let mut deps = Dependencies::new([Role::Plan, Role::Aggregate]);
        return crate::commands::serve(
            options,
            || deps.check(&ports.node),
            |options, start, info, commands| one_run(&ports, options, start, info, Some(commands)),
        );
    }
    let (start, info) = crate::bootstrap::start()?;
    let ports = Ports::open(options)?;
    one_run(&ports, options, start, &info, None).map(drop)
}

fn one_run(
    ports: &Ports,
    options: &StageOptions,
    start: Vec<crate::bootstrap::Received>,
    info: &pushgrasp_events::RunInfo,
    mut commands: Option<&mut crate::commands::Commands>,
) -> Result<RunEnd, ProcessError> {
    let Ports {
        node,
        model_sub,
        server,
        control,
        results,
    } = ports;
    let input = match commands {
        Some(_) => pushgrasp_ipc::InputFd::stdin(),
        None => None,
    };
    let mut host = StageHost::for_run(
        info,
        Stage::Perturb,
        0,
        recorder(options, info, Stage::Perturb, None)?,
    );
    let (message, bytes) = &start[0];
    host.deliver_message(message, bytes)?;
    let mut local = DriverInputs::new(&info.run_id, Stage::Perturb);
    let mut deps = Dependencies::new([Role::Plan, Role::Aggregate]);
    // Which worker each client is, and each worker's requests waiting for an answer,
    // oldest first (a worker may keep more than one open: the run's leases_per_worker).
    let mut workers: BTreeMap<ClientId, u32> = BTreeMap::new();
    let mut waiting: Waiting = BTreeMap::new();
    let mut has_model = false;

    let wait = WaitLoop::new()?;
    let attached = wait.attach_with_input(
        &[
            (Source::Model, model_sub.wakeup()),
            (Source::Work, server.wakeup()),
            (Source::Control, control.wakeup()),
        ],
        input.as_ref().map(|fd| (Source::Commands, fd)),
        Some(TICK),
    )?;
    // Answers the waiting request of each batch's or idle reply's worker; publishes requeues.
    let dispatch = |out: Vec<Outgoing>, waiting: &mut Waiting| -> Result<(), ProcessError> {
        for o in out {
            match routing::route(&o.event).channel {
                Channel::Results => {
                    match results.send(&o.bytes) {
                        Ok(_)
                        | Err(IpcError::NoSubscriber { .. })
                        | Err(IpcError::Backpressure { .. }) => {}
                        Err(e) => return Err(e.into()),
                    }
                    continue;
                }
                Channel::Reply => {}
                _ => continue,
            }
            let Some(worker) = routing::addressee(&o.event) else {
                continue;
            };
            if let Some(request) = waiting.get_mut(&worker).and_then(VecDeque::pop_front) {
                // A worker that went away meanwhile is noticed on the next tick.
                server.respond(request, &o.bytes)?;
            }
        }
        Ok(())
    };
    let result = loop {
        // The model's history sample may arrive without a wake-up: look often until it is here.
        let sleep = if has_model { MAX_SLEEP } else { RETRY_SLEEP };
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
        if fired.as_ref().is_some_and(|f| f.tick) {
            if let Err(e) = deps.check(node) {
                break Err(e);
            }
            // Every tick: a dead worker's client disappears only after a cleanup.
            node.cleanup_dead_nodes();
            let alive = server.connected_clients();
            let lost: Vec<(ClientId, u32)> = workers
                .iter()
                .filter(|(c, _)| !alive.contains(c))
                .map(|(&c, &w)| (c, w))
                .collect();
            for (client, worker) in lost {
                workers.remove(&client);
                if let Some(queue) = waiting.get_mut(&worker) {
                    queue.retain(|r| r.client() != client);
                }
                let (m, b) = local.message(Event::WorkerLost(WorkerLost { worker }));
                let out = deliver(&mut host, Some(&m), &b)?;
                dispatch(out, &mut waiting)?;
                // A worker started again under the same number may already be waiting: the
                // loss made the stage forget it, so its requests are handed over once more.
                let again: Vec<Vec<u8>> = waiting
                    .get(&worker)
                    .map(|queue| queue.iter().map(|r| r.payload().to_vec()).collect())
                    .unwrap_or_default();
                for bytes in again {
                    if let Some(m) = accept(&mut host, &bytes)? {
                        let out = deliver(&mut host, Some(&m), &bytes)?;
                        dispatch(out, &mut waiting)?;
                    }
                }
            }
            if has_model {
                let (m, b) = local.tick();
                let out = deliver(&mut host, Some(&m), &b)?;
                dispatch(out, &mut waiting)?;
            }
        }
        while let Some(bytes) = model_sub.recv()? {
            let Some(m) = accept(&mut host, &bytes)? else {
                continue;
            };
            let out = deliver(&mut host, Some(&m), &bytes)?;
            has_model = true;
            dispatch(out, &mut waiting)?;
        }
        while let Some(bytes) = control.recv()? {
            // Progress confirms folded leases; stop and result end the sampling.
            if let Ok(m) = decode(&bytes)
                && routing::delivers(&m.event, Stage::Perturb, 0)
            {
                let out = deliver(&mut host, Some(&m), &bytes)?;
                dispatch(out, &mut waiting)?;
            }
        }
        while let Some(request) = server.receive()? {
            let bytes = request.payload().to_vec();
            // Garbage, another run's request or a forged sender: logged as rejected; the
            // request is dropped, not answered, and cannot displace a worker's request.
            let Some(m) = accept(&mut host, &bytes)? else {
                continue;
            };
            let Event::WorkRequest(w) = &m.event else {
                deliver(&mut host, Some(&m), &bytes)?;
                continue;
            };
            workers.insert(request.client(), w.worker);
            let queue = waiting.entry(w.worker).or_default();
            // A request of another process under the same number (a worker started
            // again) displaces its predecessor's: that one will not read the answer.
            queue.retain(|r| r.client() == request.client());
            queue.push_back(request);
            let out = deliver(&mut host, Some(&m), &bytes)?;
            dispatch(out, &mut waiting)?;
        }
    };
    host.finish()?;
    result
}
