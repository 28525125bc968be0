//! The worker stage: perturbation batches in, one evaluation result per
//! perturbation out, then a request for more work. A batch with a grasp
//! subset (an adaptive round) is evaluated on that subset only.
//!
//! With the run's `leases_per_worker` at 2 the worker asks twice when the model
//! comes, so one request stays open while it evaluates: its next lease is on the
//! way (or already there) when a batch is done.
//!
//! In a run whose workers draw (`RunInfo::workers_draw`), a batch is only a `k`
//! range and a subset: the worker draws each perturbation itself, a pure
//! function of the seed and `k`, so the drawing is spread over the workers
//! instead of serialised in the perturb stage.

use std::time::Instant;

use pushgrasp_core::allocation::GraspSubset;
use pushgrasp_core::mechanics::Scratch;
use pushgrasp_events::{EvalResult, Event, Message, Stage, WorkRequest};

use crate::machine::{SharedModel, StageError, StageMachine, planner_model};

/// Evaluates the candidate grasps of each batch (all, or the batch's subset)
/// on each perturbation it is given.
#[derive(Debug)]
pub struct WorkerStage {
    instance: u32,
    /// Work requests kept open (the run's `leases_per_worker`, at least 1).
    requests_open: u32,
    model: Option<(String, SharedModel)>,
    /// The planner's model offered for the next `ObjectModel` ([`planner_model`]).
    offered: Option<(String, SharedModel)>,
    scratch: Scratch,
    /// Threads a batch is evaluated on (1: this thread only).
    eval_threads: usize,
    /// Scratch space of the helper threads, kept between batches.
    helper_scratch: Vec<Scratch>,
    /// The last subset prepared: a round's leases share it.
    subset: Option<Box<GraspSubset>>,
    /// Whether batches come without perturbations, to be drawn here.
    draws: bool,
    finished: bool,
}

impl WorkerStage {
    /// Takes `offer` (a model id and its planner's model) for the next
    /// `ObjectModel` of that id instead of reassembling it ([`planner_model`]).
    pub(crate) fn offer_model(&mut self, offer: Option<(String, SharedModel)>) {
        self.offered = offer;
    }

    /// A worker that keeps `requests_open` work requests open (1: asks again
    /// only after each batch).
    pub fn new(instance: u32, requests_open: u32) -> WorkerStage {
        WorkerStage {
            instance,
            requests_open: requests_open.max(1),
            model: None,
            offered: None,
            scratch: Scratch::default(),
            eval_threads: 1,
            helper_scratch: Vec::new(),
            subset: None,
            draws: false,
            finished: false,
        }
    }

    /// The same worker drawing the perturbations of its batches itself (the run's
    /// `RunInfo::workers_draw`), instead of taking those the batch carries.
    pub fn drawing(mut self, draws: bool) -> WorkerStage {
        self.draws = draws;
        self
    }

    /// The same worker evaluating each batch on `threads` threads (the perturbations split
    /// into contiguous runs, the results in `k` order as on one thread: the same events).
    pub fn with_eval_threads(mut self, threads: usize) -> WorkerStage {
        self.eval_threads = threads.max(1);
        self
    }
}

/// Batches smaller than this are evaluated on one thread: a thread's start costs more.
const MIN_PERTURBATIONS_PER_THREAD: usize = 4;

/// What one batch is evaluated against.
struct BatchContext<'a> {
    instance: u32,
    model_id: &'a str,
    model: &'a pushgrasp_core::ObjectModel,
    batch: &'a pushgrasp_events::PerturbationBatch,
    subset: Option<&'a GraspSubset>,
    /// The perturb stage's validities, when it sent one per perturbation.
    known: Option<&'a [pushgrasp_core::mechanics::part::ShapeValidity]>,
    /// Draw perturbation `k_start + j` here instead of taking the batch's `j`-th.
    draws: bool,
}

impl BatchContext<'_> {
    /// The results of perturbations `range` of the batch, in order.
    fn evaluate(&self, range: std::ops::Range<usize>, scratch: &mut Scratch) -> Vec<Event> {
        let batch = self.batch;
        // Room for the work request the batch's last share ends with, so
        // that push does not copy every result into a larger buffer.
        let mut events = Vec::with_capacity(range.len() + 1);
        events.extend(range.map(|j| {
            // The time of what the worker does for `k`: its draw, when it draws.
            let start = Instant::now();
            let drawn;
            let (perturbation, validity) = if self.draws {
                drawn = self
                    .model
                    .perturbation_with_validity(batch.k_start + j as u64);
                (&drawn.0, drawn.1)
            } else {
                let perturbation = &batch.perturbations[j];
                let validity = self
                    .known
                    .and_then(|v| v.get(j).copied())
                    .unwrap_or_else(|| self.model.validity_of(&perturbation.vertices));
                (perturbation, validity)
            };
            let evaluation = match (&batch.grasps, self.subset) {
                (Some(_), Some(subset)) => {
                    subset.evaluate_known(self.model, perturbation, validity, scratch)
                }
                _ => self.model.evaluate_known(perturbation, validity, scratch),
            };
            let eval_ns = start.elapsed().as_nanos() as u64;
            let (verdicts, aligned_edges) = EvalResult::encode_outcomes(&evaluation.outcomes);
            Event::EvalResult(EvalResult {
                model_id: self.model_id.to_string(),
                lease: batch.lease,
                attempt: batch.attempt,
                worker: self.instance,
                k: evaluation.k,
                validity: evaluation.validity,
                log_density: evaluation.log_density,
                redraws: evaluation.redraws,
                grasps: batch
                    .grasps
                    .as_ref()
                    .and(self.subset)
                    .map(|s| s.indices().to_vec()),
                verdicts,
                aligned_edges,
                eval_ns,
            })
        }));
        events
    }
}

impl StageMachine for WorkerStage {
    fn stage(&self) -> Stage {
        Stage::Worker
    }

    fn handle(&mut self, input: &Message) -> Result<Vec<Event>, StageError> {
        match &input.event {
            // The same model again (a history sample after the live one): nothing new.
            Event::ObjectModel(m)
                if self.model.as_ref().is_some_and(|(id, _)| *id == m.model_id) =>
            {
                Ok(Vec::new())
            }
            Event::ObjectModel(m) => {
                let model = planner_model(&mut self.offered, m)?;
                self.model = Some((m.model_id.clone(), model));
                // Ready: ask for the first batch (and the next, when prefetching).
                let ask = WorkRequest {
                    worker: self.instance,
                    finished: Vec::new(),
                };
                Ok((0..self.requests_open)
                    .map(|_| Event::WorkRequest(ask.clone()))
                    .collect())
            }
            Event::PerturbationBatch(batch) if batch.worker == self.instance => {
                let Some((model_id, model)) = &self.model else {
                    return Err(StageError::NoModel {
                        stage: "worker",
                        schema: "pushgrasp.PerturbationBatch",
                    });
                };
                if &batch.model_id != model_id {
                    return Ok(Vec::new());
                }
                if let Some(wanted) = &batch.grasps
                    && self
                        .subset
                        .as_ref()
                        .is_none_or(|s| s.indices() != wanted.as_slice())
                {
                    self.subset = Some(Box::new(GraspSubset::new(model, wanted)));
                }
                let context = BatchContext {
                    instance: self.instance,
                    model_id,
                    model,
                    batch,
                    subset: self.subset.as_deref(),
                    known: batch
                        .validity
                        .as_deref()
                        .filter(|v| v.len() == batch.perturbations.len()),
                    draws: self.draws,
                };
                // Drawn here: the batch's range, never past the run's last perturbation.
                let n = match self.draws {
                    true => {
                        let end = batch.k_end.min(model.params.perturbations as u64);
                        end.saturating_sub(batch.k_start) as usize
                    }
                    false => batch.perturbations.len(),
                };
                let threads = self
                    .eval_threads
                    .min(n / MIN_PERTURBATIONS_PER_THREAD)
                    .max(1);
                let mut out = if threads == 1 {
                    context.evaluate(0..n, &mut self.scratch)
                } else {
                    self.helper_scratch
                        .resize_with(threads - 1, Scratch::default);
                    let share = n.div_ceil(threads);
                    let context = &context;
                    std::thread::scope(|scope| {
                        let helpers: Vec<_> = self
                            .helper_scratch
                            .iter_mut()
                            .enumerate()
                            .map(|(t, scratch)| {
                                let range = ((t + 1) * share).min(n)..((t + 2) * share).min(n);
                                scope.spawn(move || context.evaluate(range, scratch))
                            })
                            .collect();
                        let mut out = context.evaluate(0..share, &mut self.scratch);
                        for helper in helpers {
                            match helper.join() {
                                Ok(events) => out.extend(events),
                                Err(panic) => std::panic::resume_unwind(panic),
                            }
                        }
                        out
                    })
                };
                out.push(Event::WorkRequest(WorkRequest {
                    worker: self.instance,
                    finished: vec![batch.lease],
                }));
                Ok(out)
            }
            Event::WorkIdle(idle) if idle.worker == self.instance && idle.done => {
                self.finished = true;
                Ok(Vec::new())
            }
            Event::Stop(_) => {
                self.finished = true;
                Ok(Vec::new())
            }
            _ => Ok(Vec::new()),
        }
    }

    fn is_finished(&self) -> bool {
        self.finished
    }
}
