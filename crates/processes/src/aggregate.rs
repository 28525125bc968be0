//! The aggregate process: folds the results the workers publish and
//! publishes progress, the stop decision, the plan result and (adaptive
//! runs) the allocation decisions on `control`.
//!
//! `control` keeps only a few samples per subscriber, which is enough for
//! allocations: after a decision the fold cannot move (nor publish more than
//! one progress event) until the perturb stage has read it and issued the
//! round's leases.

use pushgrasp_events::{Stage, decode};
use pushgrasp_ipc::{IpcError, IpcNode, Role, WaitLoop, Wake};
use pushgrasp_pipeline::routing::{self, Channel};
use pushgrasp_pipeline::{StageHost, StageMachine};

use crate::commands::{RunEnd, check_during_run};
use crate::common::{
    Dependencies, MAX_SLEEP, ProcessError, RETRY_SLEEP, StageOptions, TICK, accept, deliver,
    recorder,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Source {
    Model,
    Results,
    Control,
    Commands,
}

/// The process's node and ports, open for as long as it lives.
struct Ports {
    node: IpcNode,
    model_sub: pushgrasp_ipc::Subscriber,
    results: pushgrasp_ipc::Subscriber,
    control_in: pushgrasp_ipc::Subscriber,
    control: pushgrasp_ipc::Publisher,
}

impl Ports {
    fn open(options: &StageOptions) -> Result<Ports, ProcessError> {
        let node = IpcNode::new(&options.ipc, Role::Aggregate)?;
        Ok(Ports {
            model_sub: node.model_subscriber()?,
            results: node.results_subscriber()?,
            control_in: node.control_subscriber()?,
            control: node.control_publisher()?,
            node,
        })
    }
}

pub fn run(options: &StageOptions) -> Result<(), ProcessError> {
    if options.warm {
        let ports = Ports::open(options)?;
        let mut deps = Dependencies::new([Role::Plan, Role::Perturb]);
        return crate::commands::serve(
            options,
            || {
                ports.control.refresh()?;
                deps.check(&ports.node)
            },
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
        results,
        control_in,
        control,
    } = ports;
    let input = match commands {
        Some(_) => pushgrasp_ipc::InputFd::stdin(),
        None => None,
    };
    let mut host = StageHost::for_run(
        info,
        Stage::Aggregate,
        0,
        recorder(options, info, Stage::Aggregate, None)?,
    );
    let (message, bytes) = &start[0];
    host.deliver_message(message, bytes)?;
    let mut deps = Dependencies::new([Role::Plan, Role::Perturb]);
    let wait = WaitLoop::new()?;
    let attached = wait.attach_with_input(
        &[
            (Source::Model, model_sub.wakeup()),
            (Source::Results, results.wakeup()),
            (Source::Control, control_in.wakeup()),
        ],
        input.as_ref().map(|fd| (Source::Commands, fd)),
        Some(TICK),
    )?;
    let mut has_model = false;
    // Every control message wakes every stage and the plan process: the messages of
    // one pass (progress, stop and result at the end) wake them once.
    let publish = |out: Vec<pushgrasp_pipeline::Outgoing>| -> Result<(), ProcessError> {
        let mut unrung = false;
        for out in out {
            if routing::route(&out.event).channel != Channel::Control {
                continue;
            }
            match control.send_unrung(&out.bytes) {
                Ok(_) => unrung = true,
                Err(IpcError::NoSubscriber { .. }) => {}
                Err(e) => return Err(e.into()),
            }
        }
        if unrung {
            control.ring()?;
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
            control.refresh()?;
            // Once the result is out, the perturb stage may go: only the plan matters then
            // (and it is still watched: an orphaned aggregator must not linger).
            let check = if host.machine().is_finished() {
                deps.check_supervisor()
            } else {
                deps.check(node)
            };
            if let Err(e) = check {
                break Err(e);
            }
        }
        if !has_model {
            // The model first: results that come before it cannot be folded.
            while let Some(bytes) = model_sub.recv()? {
                let Some(message) = accept(&mut host, &bytes)? else {
                    continue;
                };
                // An adaptive run's first decision comes with the model.
                publish(deliver(&mut host, Some(&message), &bytes)?)?;
                has_model = true;
            }
            if !has_model {
                continue;
            }
        }
        // The plan's deadline (the only control input routed here), then the results.
        let mut inputs = Vec::new();
        while let Some(bytes) = control_in.recv()? {
            if let Ok(m) = decode(&bytes)
                && routing::delivers(&m.event, Stage::Aggregate, 0)
            {
                inputs.push(bytes);
            }
        }
        inputs.extend(results.recv_all()?);
        let mut out = Vec::new();
        for bytes in inputs {
            out.extend(deliver(&mut host, None, &bytes)?);
        }
        publish(without_superseded_progress(out))?;
    };
    host.finish()?;
    result
}

/// The outputs to publish of one pass over the inputs: a progress event followed by a
/// later one of the same pass is left out (it is logged all the same). Every control
/// message wakes every stage and the plan process; a subscriber keeps only the newest
/// samples anyway, and each progress says everything the earlier ones did.
fn without_superseded_progress(
    out: Vec<pushgrasp_pipeline::Outgoing>,
) -> Vec<pushgrasp_pipeline::Outgoing> {
    let last_progress = out
        .iter()
        .rposition(|o| matches!(o.event, pushgrasp_events::Event::Progress(_)));
    out.into_iter()
        .enumerate()
        .filter(|(i, o)| {
            !matches!(o.event, pushgrasp_events::Event::Progress(_)) || Some(*i) == last_progress
        })
        .map(|(_, o)| o)
        .collect()
}
