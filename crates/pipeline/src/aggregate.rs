//! The aggregate stage: evaluation results in, in any order and possibly
//! repeated; folded in `k` order into progress, a stop decision and the plan
//! result.

use std::collections::BTreeMap;
use std::time::Instant;

use pushgrasp_core::plan::Aggregator;
use pushgrasp_core::{Outcome, ShapeEvaluation};
use pushgrasp_events::{EvalResult, Event, Message, PlanResult, Progress, Stage, Stop, StopReason};

use crate::machine::{StageError, StageMachine};

/// The aggregate stage's state machine.
#[derive(Debug)]
pub struct AggregateStage {
    state: Option<State>,
    /// Emit a progress event every this many folded perturbations.
    progress_every: u64,
    finished: bool,
    /// The plan's deadline passed (possibly before the model came).
    deadline_passed: bool,
}

#[derive(Debug)]
struct State {
    model_id: String,
    fold: Aggregator,
    nominal: Vec<Outcome>,
    grasps: usize,
    total: u64,
    pending: BTreeMap<u64, EvalResult>,
    started: Instant,
    last_progress: u64,
}

impl AggregateStage {
    /// `progress_every = 0` picks about one event per 1% of the run.
    pub fn new(progress_every: u64) -> AggregateStage {
        AggregateStage {
            state: None,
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
        if result.grasps.is_some() || result.verdicts.len() != state.grasps {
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
        state.pending.insert(result.k, result.clone());
        let mut out = Vec::new();
        while let Some(next) = state.pending.remove(&state.fold.next_k()) {
            let outcomes = next.outcomes().ok_or_else(|| StageError::BadResult {
                stage: "aggregate",
                detail: format!("k={} has an unknown verdict code", next.k),
            })?;
            state.fold.add(&ShapeEvaluation {
                k: next.k,
                validity: next.validity,
                log_density: next.log_density,
                redraws: next.redraws,
                outcomes,
            });
            if state.fold.is_done() {
                break;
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
            let (best, q_star) = state.fold.quality().best();
            let elapsed = state.started.elapsed().as_secs_f64();
            out.push(Event::Progress(Progress {
                done,
                total: state.total,
                best: (state.grasps > 0).then_some(best as u64),
                q_star,
                evaluations_per_second: if elapsed > 0.0 {
                    (done * state.grasps as u64) as f64 / elapsed
                } else {
                    0.0
                },
            }));
        }
        if state.fold.is_done() {
            self.finished = true;
            let reason = if state.fold.stopped_early() {
                StopReason::RuleFired
            } else {
                StopReason::Completed
            };
            out.push(Event::Stop(Stop {
                reason,
                perturbations: done,
            }));
            let report = state.fold.clone().finish(&state.nominal);
            out.push(Event::PlanResult(PlanResult {
                model_id: state.model_id.clone(),
                report,
            }));
            state.pending.clear();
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
            Event::PlanResult(PlanResult {
                model_id: state.model_id.clone(),
                report: state.fold.clone().finish(&state.nominal),
            }),
        ]
    }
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
                let model = m
                    .to_model()
                    .map_err(|e| StageError::InvalidModel(e.to_string()))?;
                self.state = Some(State {
                    model_id: m.model_id.clone(),
                    fold: Aggregator::new(&model),
                    nominal: model.evaluate_nominal(),
                    grasps: model.candidates.len(),
                    total: model.params.perturbations as u64,
                    pending: BTreeMap::new(),
                    started: Instant::now(),
                    last_progress: 0,
                });
                self.finished = false;
                if self.deadline_passed {
                    return Ok(self.conclude_at_deadline());
                }
                Ok(Vec::new())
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
