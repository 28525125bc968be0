//! Building a stage's machine from the run's `RunInfo`, and the inputs a
//! driver makes itself (clock ticks, lost workers). Every driver (the
//! in-process runner, the stage processes, replay) builds its machines here,
//! so a setting added to `RunInfo` reaches all of them at once.

use std::time::{Duration, Instant};

use pushgrasp_events::{Event, Message, PlanResult, RunInfo, Stage, Tick};

use crate::aggregate::AggregateStage;
use crate::contour::ContourStage;
use crate::host::StageHost;
use crate::machine::{Outbox, StageError, StageMachine};
use crate::perturb::{PerturbConfig, PerturbStage};
use crate::record::Recorder;
use crate::worker::WorkerStage;

/// How often a driver feeds the perturb stage a clock reading.
pub const TICK: Duration = Duration::from_millis(100);

/// Inputs a driver makes for its own stage (ticks, lost workers) carry this
/// instance number in their header.
pub const DRIVER_INSTANCE: u32 = u32::MAX;

/// A machine that only records what the plan process sends and receives.
#[derive(Debug, Default)]
pub struct PlanSink {
    result: Option<PlanResult>,
}

impl StageMachine for PlanSink {
    fn stage(&self) -> Stage {
        Stage::Plan
    }

    fn handle(&mut self, input: &Message) -> Result<Vec<Event>, StageError> {
        if let Event::PlanResult(r) = &input.event {
            self.result = Some(PlanResult::clone(r));
        }
        Ok(Vec::new())
    }

    fn is_finished(&self) -> bool {
        self.result.is_some()
    }
}

impl PlanSink {
    /// The result, once received.
    pub fn result(&self) -> Option<&PlanResult> {
        self.result.as_ref()
    }
}

/// Any stage's machine.
#[derive(Debug)]
pub enum Machine {
    Plan(PlanSink),
    Contour(ContourStage),
    Perturb(PerturbStage),
    Worker(WorkerStage),
    Aggregate(AggregateStage),
}

impl Machine {
    /// The machine of `stage` (instance `instance`, for workers) as the run
    /// described by `info` configures it.
    pub fn for_run(info: &RunInfo, stage: Stage, instance: u32) -> Machine {
        match stage {
            Stage::Plan => Machine::Plan(PlanSink::default()),
            Stage::Contour => Machine::Contour(ContourStage::new()),
            Stage::Perturb => {
                Machine::Perturb(PerturbStage::new(PerturbConfig::from_run_info(info)))
            }
            Stage::Worker => Machine::Worker(
                WorkerStage::new(instance, info.leases_per_worker)
                    .drawing(info.workers_draw)
                    .with_eval_threads(worker_eval_threads(info)),
            ),
            Stage::Aggregate => Machine::Aggregate(AggregateStage::new(info.progress_every)),
        }
    }

    /// Offers the planner's model of the `ObjectModel` event with id
    /// `model_id` to a stage that reassembles one from that event (perturb,
    /// worker, aggregate): it takes this one instead. The in-process runner
    /// offers the contour stage's, the model the event was made from.
    pub fn offer_model(&mut self, model_id: &str, model: &crate::machine::SharedModel) {
        let offer = Some((model_id.to_owned(), model.clone()));
        match self {
            Machine::Perturb(m) => m.offer_model(offer),
            Machine::Worker(m) => m.offer_model(offer),
            Machine::Aggregate(m) => m.offer_model(offer),
            Machine::Plan(_) | Machine::Contour(_) => {}
        }
    }

    /// The contour stage, when this is its machine.
    pub fn contour(&self) -> Option<&ContourStage> {
        match self {
            Machine::Contour(c) => Some(c),
            _ => None,
        }
    }

    /// The plan result, when this is the plan's machine and it has one.
    pub fn plan_result(&self) -> Option<&PlanResult> {
        match self {
            Machine::Plan(sink) => sink.result(),
            _ => None,
        }
    }

    fn inner(&self) -> &dyn StageMachine {
        match self {
            Machine::Plan(m) => m,
            Machine::Contour(m) => m,
            Machine::Perturb(m) => m,
            Machine::Worker(m) => m,
            Machine::Aggregate(m) => m,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn StageMachine {
        match self {
            Machine::Plan(m) => m,
            Machine::Contour(m) => m,
            Machine::Perturb(m) => m,
            Machine::Worker(m) => m,
            Machine::Aggregate(m) => m,
        }
    }
}

/// Threads a worker evaluates each batch on: two when it is the run's only worker process
/// and the host has two cores (its evaluation is the serial part of such a run; perturb and
/// aggregate need little CPU meanwhile), one otherwise (other workers, or the in-process
/// runner's worker threads, use the other cores). The results are the same either way.
fn worker_eval_threads(info: &RunInfo) -> usize {
    if info.workers == 1 && info.mode != "in-process" {
        // Asked only here: it reads the cgroup's CPU quota, about ten system
        // calls, which an in-process run would otherwise pay per worker.
        std::thread::available_parallelism().map_or(1, |n| n.get().min(2))
    } else {
        1
    }
}

impl StageMachine for Machine {
    fn stage(&self) -> Stage {
        self.inner().stage()
    }

    fn handle(&mut self, input: &Message) -> Result<Vec<Event>, StageError> {
        self.inner_mut().handle(input)
    }

    fn is_finished(&self) -> bool {
        self.inner().is_finished()
    }

    fn prepare(&mut self) -> bool {
        self.inner_mut().prepare()
    }
}

impl StageHost<Machine> {
    /// The host of `stage` (instance `instance`) for the run `info`.
    pub fn for_run(
        info: &RunInfo,
        stage: Stage,
        instance: u32,
        recorder: Option<Recorder>,
    ) -> StageHost<Machine> {
        StageHost::new(
            Machine::for_run(info, stage, instance),
            &info.run_id,
            instance,
            recorder,
        )
    }

    /// Starts the run `info` on this host (same stage and instance): a new
    /// machine configured by `info`, a new outbox and `recorder`. Returns the
    /// path of the previous run's finished log, if it was recording.
    pub fn begin_next_run(
        &mut self,
        info: &RunInfo,
        recorder: Option<Recorder>,
    ) -> Result<Option<std::path::PathBuf>, crate::host::HostError> {
        let (stage, instance) = (self.machine().stage(), self.instance());
        self.begin_run(
            Machine::for_run(info, stage, instance),
            &info.run_id,
            recorder,
        )
    }
}

/// Encodes the inputs a driver makes for its own stage, and keeps the
/// stage's lease clock.
#[derive(Debug)]
pub struct DriverInputs {
    outbox: Outbox,
    started: Instant,
}

impl DriverInputs {
    pub fn new(run_id: &str, stage: Stage) -> DriverInputs {
        DriverInputs {
            outbox: Outbox::new(run_id, stage, DRIVER_INSTANCE),
            started: Instant::now(),
        }
    }

    /// Milliseconds since the driver started (the lease clock).
    pub fn now_ms(&self) -> u64 {
        self.started.elapsed().as_millis() as u64
    }

    /// A message for the stage, and its bytes.
    pub fn message(&mut self, event: Event) -> (Message, Vec<u8>) {
        self.outbox.message(event)
    }

    /// A clock reading for the stage.
    pub fn tick(&mut self) -> (Message, Vec<u8>) {
        let now_ms = self.now_ms();
        self.message(Event::Tick(Tick { now_ms }))
    }
}
