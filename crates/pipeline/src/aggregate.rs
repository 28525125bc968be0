//! The aggregate stage: evaluation results in, in any order and possibly
//! repeated; folded in `k` order into progress, a stop decision and the plan
//! result. Under an adaptive allocation policy it is also where the policy
//! runs: each round's grasp subset is decided when the fold reaches the
//! round's first perturbation and sent to the perturb stage as an
//! [`Allocation`](pushgrasp_events::Allocation) event.

use std::collections::BTreeMap;
use std::time::Instant;

use pushgrasp_core::allocation::AdaptiveAggregator;
use pushgrasp_core::plan::Aggregator;
use pushgrasp_core::{Outcome, PlanReport, ShapeEvaluation};
use pushgrasp_events::{
    Allocation, EvalResult, Event, Message, PlanResult, Progress, Stage, Stop, StopReason,
};

use crate::machine::{SharedModel, StageError, StageMachine, planner_model};

/// The aggregate stage's state machine.
#[derive(Debug)]
pub struct AggregateStage {
    state: Option<State>,
    /// The planner's model offered for the next `ObjectModel` ([`planner_model`]).
    offered: Option<(String, SharedModel)>,
    /// Emit a progress event every this many folded perturbations.
    progress_every: u64,
    finished: bool,
    /// The plan's deadline passed (possibly before the model came).
    deadline_passed: bool,
}

/// The fold of a `fixed` run (every grasp on every perturbation, exactly as
/// before policies existed) or of an adaptive one.
#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // one per stage, never moved in a loop
enum Fold {
    Fixed(Aggregator),
    Adaptive(AdaptiveAggregator),
}

impl Fold {
    fn next_k(&self) -> u64 {
        match self {
            Fold::Fixed(f) => f.next_k(),
            Fold::Adaptive(f) => f.next_k(),
        }
    }

    fn is_done(&self) -> bool {
        match self {
            Fold::Fixed(f) => f.is_done(),
            Fold::Adaptive(f) => f.is_done(),
        }
    }

    fn best(&self) -> (usize, f64) {
        match self {
            Fold::Fixed(f) => f.quality().best(),
            Fold::Adaptive(f) => {
                let (best, q) = f.best();
                (best.unwrap_or(0), q)
            }
        }
    }

    fn stopped_early(&self) -> bool {
        match self {
            Fold::Fixed(f) => f.stopped_early(),
            Fold::Adaptive(f) => f.next_k() < f.limit(),
        }
    }

    fn finish(&self, nominal: &[Outcome]) -> PlanReport {
        match self {
            Fold::Fixed(f) => f.clone().finish(nominal),
            Fold::Adaptive(f) => f.clone().finish(nominal),
        }
    }
}

#[derive(Debug)]
struct State {
    model_id: String,
    fold: Fold,
    nominal: Vec<Outcome>,
    grasps: usize,
    total: u64,
    pending: BTreeMap<u64, EvalResult>,
    started: Instant,
    last_progress: u64,
}

/// Folds `next`, the result of perturbation `state.fold.next_k()`, appending
/// the allocation events it leads to.
fn fold_next(state: &mut State, next: &EvalResult, out: &mut Vec<Event>) -> Result<(), StageError> {
    let outcomes = next.outcomes().ok_or_else(|| StageError::BadResult {
        stage: "aggregate",
        detail: format!("k={} has an unknown verdict code", next.k),
    })?;
    let evaluation = ShapeEvaluation {
        k: next.k,
        validity: next.validity,
        log_density: next.log_density,
        redraws: next.redraws,
        outcomes,
    };
    match &mut state.fold {
        Fold::Fixed(fold) => {
            fold.add(&evaluation);
        }
        Fold::Adaptive(fold) => {
            if fold.allocation().is_none_or(|a| a.grasps != next.grasps) {
                return Err(StageError::BadResult {
                    stage: "aggregate",
                    detail: format!(
                        "k={} was evaluated on other grasps than its round allocated",
                        next.k
                    ),
                });
            }
            fold.add(&evaluation).map_err(|e| StageError::BadResult {
                stage: "aggregate",
                detail: e.to_string(),
            })?;
            // At a round's end the policy decides the next one, or
            // (with lookahead) the one after it, or to stop.
            let decided = fold.allocations().len();
            fold.allocation();
            out.extend(
                fold.allocations()[decided..]
                    .iter()
                    .map(|a| allocation_event(&state.model_id, a)),
            );
        }
    }
    Ok(())
}

impl AggregateStage {
    /// Takes `offer` (a model id and its planner's model) for the next
    /// `ObjectModel` of that id instead of reassembling it ([`planner_model`]).
    pub(crate) fn offer_model(&mut self, offer: Option<(String, SharedModel)>) {
        self.offered = offer;
    }

    /// `progress_every = 0` picks about one event per 1% of the run.
    pub fn new(progress_every: u64) -> AggregateStage {
        AggregateStage {
            state: None,
            offered: None,
            progress_every,
            finished: false,
            deadline_passed: false,
        }
    }

    fn fold(&mut self, result: &EvalResult) -> Result<Vec<Event>, StageError> {
        let Some(state) = self.state.as_mut() else {
            return Err(StageError::NoModel {
                stage: "aggregate",
                schema: "pushgrasp.EvalResult",
            });
        };
        // Not this model's, already folded, or already waiting: ignore (idempotent by k).
        if result.model_id != state.model_id
            || result.k < state.fold.next_k()
            || state.pending.contains_key(&result.k)
            || self.finished
        {
            return Ok(Vec::new());
        }
        if matches!(state.fold, Fold::Fixed(_))
            && (result.grasps.is_some() || result.verdicts.len() != state.grasps)
        {
            return Err(StageError::BadResult {
                stage: "aggregate",
                detail: format!(
                    "k={} carries {} verdicts for {} candidates",
                    result.k,
                    result.verdicts.len(),
                    state.grasps
                ),
            });
        }
        let mut out = Vec::new();
        // In k order (the usual case) the result is folded where it lies;
        // only one that arrives early is copied to wait for its turn.
        let in_order = result.k == state.fold.next_k();
        if in_order {
            fold_next(state, result, &mut out)?;
        } else {
            state.pending.insert(result.k, result.clone());
        }
        if !(in_order && state.fold.is_done()) {
            while let Some(next) = state.pending.remove(&state.fold.next_k()) {
                fold_next(state, &next, &mut out)?;
                if state.fold.is_done() {
                    break;
                }
            }
        }
        let done = state.fold.next_k();
        let every = if self.progress_every == 0 {
            (state.total / 100).max(1)
        } else {
            self.progress_every
        };
        if state.fold.is_done() || done >= state.last_progress + every {
            state.last_progress = done;
            let (best, q_star) = state.fold.best();
            let elapsed = state.started.elapsed().as_secs_f64();
            let evaluations = match &state.fold {
                Fold::Fixed(_) => done * state.grasps as u64,
                Fold::Adaptive(f) => f.evaluations(),
            };
            out.push(Event::Progress(Progress {
                done,
                total: state.total,
                best: (state.grasps > 0).then_some(best as u64),
                q_star,
                evaluations_per_second: if elapsed > 0.0 {
                    evaluations as f64 / elapsed
                } else {
                    0.0
                },
            }));
        }
        if state.fold.is_done() {
            self.finished = true;
            out.extend(state.conclude());
        }
        Ok(out)
    }
}

impl AggregateStage {
    /// The deadline passed: the run ends with what is folded (nothing, when the
    /// model has not come yet: then it ends as soon as the model comes).
    fn conclude_at_deadline(&mut self) -> Vec<Event> {
        self.deadline_passed = true;
        let Some(state) = self.state.as_mut() else {
            return Vec::new();
        };
        if self.finished {
            return Vec::new();
        }
        self.finished = true;
        state.pending.clear();
        let done = state.fold.next_k();
        vec![
            Event::Stop(Stop {
                reason: StopReason::Deadline,
                perturbations: done,
            }),
            Event::PlanResult(Box::new(PlanResult {
                model_id: state.model_id.clone(),
                report: state.fold.finish(&state.nominal),
            })),
        ]
    }
}

impl State {
    /// The stop and the result, once the fold is done.
    fn conclude(&mut self) -> Vec<Event> {
        let reason = if self.fold.stopped_early() {
            StopReason::RuleFired
        } else {
            StopReason::Completed
        };
        let report = self.fold.finish(&self.nominal);
        self.pending.clear();
        vec![
            Event::Stop(Stop {
                reason,
                perturbations: self.fold.next_k(),
            }),
            Event::PlanResult(Box::new(PlanResult {
                model_id: self.model_id.clone(),
                report,
            })),
        ]
    }
}

/// The event for a policy's decision.
fn allocation_event(model_id: &str, a: &pushgrasp_core::allocation::Allocation) -> Event {
    Event::Allocation(Allocation {
        model_id: model_id.to_string(),
        round: a.round,
        k_start: a.k_start,
        k_end: a.k_end,
        grasps: a.grasps.clone(),
    })
}

impl StageMachine for AggregateStage {
    fn stage(&self) -> Stage {
        Stage::Aggregate
    }

    fn handle(&mut self, input: &Message) -> Result<Vec<Event>, StageError> {
        match &input.event {
            // The same model again (a history sample after the live one): nothing new.
            Event::ObjectModel(m)
                if self
                    .state
                    .as_ref()
                    .is_some_and(|s| s.model_id == m.model_id) =>
            {
                Ok(Vec::new())
            }
            Event::ObjectModel(m) => {
                let model = planner_model(&mut self.offered, m)?;
                let fold = if model.params.policy.is_fixed() {
                    Fold::Fixed(Aggregator::new(&model))
                } else {
                    Fold::Adaptive(
                        AdaptiveAggregator::new(&model)
                            .map_err(|e| StageError::InvalidModel(e.to_string()))?,
                    )
                };
                let mut state = State {
                    model_id: m.model_id.clone(),
                    fold,
                    nominal: model.evaluate_nominal(),
                    grasps: model.candidates.len(),
                    total: model.params.perturbations as u64,
                    pending: BTreeMap::new(),
                    started: Instant::now(),
                    last_progress: 0,
                };
                self.finished = false;
                // An adaptive run's first decisions (the first round and
                // those decided ahead with it), or (no candidates) its end.
                let mut out = Vec::new();
                if let Fold::Adaptive(fold) = &mut state.fold {
                    match fold.allocation() {
                        Some(_) => out.extend(
                            fold.allocations()
                                .iter()
                                .map(|a| allocation_event(&state.model_id, a)),
                        ),
                        None => {
                            self.finished = true;
                            out = state.conclude();
                        }
                    }
                }
                self.state = Some(state);
                if self.deadline_passed && !self.finished {
                    return Ok(self.conclude_at_deadline());
                }
                Ok(out)
            }
            Event::Deadline(_) => Ok(self.conclude_at_deadline()),
            Event::EvalResult(result) => self.fold(result),
            _ => Ok(Vec::new()),
        }
    }

    fn is_finished(&self) -> bool {
        self.finished
    }
}
