//! The contour process: builds the object model from the request and
//! publishes it (history 1, so late or restarted workers get it at once).
//! It stays up while the run needs the model: the published sample lives in
//! this process's shared memory.

use pushgrasp_events::Stage;
use pushgrasp_ipc::{IpcNode, Role, WaitLoop, Wake};
use pushgrasp_pipeline::routing::{self, Channel};
use pushgrasp_pipeline::{HostError, Machine, ModelMemo, StageHost};

use crate::commands::{RunEnd, check_during_run};
use crate::common::{Dependencies, MAX_SLEEP, ProcessError, StageOptions, TICK, recorder};

/// The process's node and ports, open for as long as it lives.
struct Ports {
    node: IpcNode,
    model_pub: pushgrasp_ipc::Publisher,
}

impl Ports {
    fn open(options: &StageOptions) -> Result<Ports, ProcessError> {
        let node = IpcNode::new(&options.ipc, Role::Contour)?;
        Ok(Ports {
            model_pub: node.model_publisher()?,
            node,
        })
    }
}

pub fn run(options: &StageOptions) -> Result<(), ProcessError> {
    if options.warm {
        let ports = Ports::open(options)?;
        let mut deps = Dependencies::new([Role::Plan]);
        // The last model built, for the next run that asks for the same part.
        let mut memo = None;
        return crate::commands::serve(
            options,
            || {
                ports.model_pub.refresh()?;
                deps.check(&ports.node)
            },
            |options, start, info, commands| {
                one_run(&ports, options, start, info, Some(commands), &mut memo)
            },
        );
    }
    let (start, info) = crate::bootstrap::start()?;
    let ports = Ports::open(options)?;
    one_run(&ports, options, start, &info, None, &mut None).map(drop)
}

fn one_run(
    ports: &Ports,
    options: &StageOptions,
    start: Vec<crate::bootstrap::Received>,
    info: &pushgrasp_events::RunInfo,
    mut commands: Option<&mut crate::commands::Commands>,
    memo: &mut Option<ModelMemo>,
) -> Result<RunEnd, ProcessError> {
    let Ports { node, model_pub } = ports;
    let input = match commands {
        Some(_) => pushgrasp_ipc::InputFd::stdin(),
        None => None,
    };
    let machine = match Machine::for_run(info, Stage::Contour, 0) {
        Machine::Contour(stage) => Machine::Contour(stage.with_memo(memo.take())),
        other => other,
    };
    let mut host = StageHost::new(
        machine,
        &info.run_id,
        0,
        recorder(options, info, Stage::Contour, None)?,
    );
    let mut published = false;
    // A warm contour answers a request it cannot build a model from and stays up.
    let mut invalid = None;
    for (message, bytes) in &start {
        let out = match host.deliver_message(message, bytes) {
            Ok(out) => out,
            Err(HostError::Stage(e)) if commands.is_some() => {
                invalid = Some(e.to_string());
                Vec::new()
            }
            Err(e) => return Err(e.into()),
        };
        if let Machine::Contour(stage) = host.machine() {
            *memo = stage.memo().cloned();
        }
        for out in out {
            if routing::route(&out.event).channel == Channel::Model {
                model_pub.send(&out.bytes)?;
                published = true;
            }
        }
    }
    match invalid {
        Some(why) => crate::commands::answer(&format!(
            "{}{}",
            crate::commands::INVALID,
            crate::commands::escape(&why)
        ))?,
        None if !published => {
            return Err(ProcessError::Bootstrap(
                "no PlanRequest on standard input".into(),
            ));
        }
        None => {}
    }
    let mut deps = Dependencies::new([Role::Plan]);
    let wait = WaitLoop::new()?;
    let join = model_pub
        .join_wakeup()
        .into_iter()
        .map(|w| ((), w))
        .collect::<Vec<_>>();
    let attached = wait.attach_with_input(&join, input.as_ref().map(|fd| ((), fd)), Some(TICK))?;
    let result = loop {
        let wake = attached.wait(MAX_SLEEP)?;
        match check_during_run(commands.as_deref_mut()) {
            Ok(None) => {}
            Ok(Some(end)) => break Ok(end),
            Err(e) => break Err(e),
        }
        match wake {
            Wake::Terminate => break Ok(RunEnd::Terminated),
            Wake::Timeout => {}
            Wake::Events(fired) => {
                // Deliver the history to subscribers that joined.
                model_pub.refresh()?;
                if fired.tick
                    && let Err(e) = deps.check(node)
                {
                    break Err(e);
                }
            }
        }
    };
    host.finish()?;
    result
}
