//! Resuming a recorded run whose aggregator, perturb stage or supervisor died: the
//! evaluation results the workers logged are folded again, only the perturbations no log
//! holds are evaluated, and the continuation is recorded in the same run directory.
//!
//! The aggregator folds results in `k` order and every result is a pure function of the
//! model and `k`, so the resumed result is bit-identical to that of an uninterrupted run.
//! The continuation is logged as a new aggregate instance (`aggregate-<n>.mcap`) and, when
//! something had to be evaluated, a new worker instance (`worker-<m>.mcap`), both with
//! inputs and outputs like any other stage, so `replay --verify` checks them too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use pushgrasp_events::{Event, Message, PerturbationBatch, PlanResult, Stage, encode};

use crate::aggregate::AggregateStage;
use crate::contour::ContourStage;
use crate::host::{HostError, Outgoing, StageHost};
use crate::machine::{Outbox, StageMachine};
use crate::record::Recorder;
use crate::replay::RunRecording;
use crate::worker::WorkerStage;

/// Why a run cannot be resumed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ResumeError {
    /// The logs lack what a continuation needs (the run's identity or its model).
    #[error("cannot resume {dir}: {what}", dir = dir.display())]
    Incomplete { dir: PathBuf, what: String },
    #[error(transparent)]
    Host(#[from] HostError),
    #[error("could not record the continuation: {0}")]
    Log(#[from] pushgrasp_log::Error),
}

/// What [`resume`] did.
#[derive(Debug, Clone)]
pub struct Resumed {
    pub result: PlanResult,
    /// The run had a plan result already; nothing was evaluated or recorded.
    pub already_complete: bool,
    /// Distinct logged perturbation results the continuation folded.
    pub reused: usize,
    /// Perturbations evaluated now because no log held their result.
    pub evaluated: usize,
    /// The log files the continuation wrote.
    pub logs: Vec<PathBuf>,
}

/// Instance number of the batches the continuation issues (it plays the perturb stage).
const RESUME_INSTANCE: u32 = u32::MAX - 1;

/// Resumes `run` (a run directory loaded with [`crate::replay::load_run`]); see the module
/// documentation.
///
/// # Errors
/// [`ResumeError::Incomplete`] without a logged `RunInfo` and object model, or when the
/// directory is not named after its run id; [`ResumeError::Host`] / [`ResumeError::Log`]
/// if the continuation cannot be recorded.
pub fn resume(run: &RunRecording) -> Result<Resumed, ResumeError> {
    let incomplete = |what: &str| ResumeError::Incomplete {
        dir: run.dir.clone(),
        what: what.to_string(),
    };
    let messages = || {
        run.stages
            .iter()
            .flat_map(|s| &s.entries)
            .map(|e| &e.message)
    };
    let info_message = messages()
        .find(|m| matches!(m.event, Event::RunInfo(_)) && m.header.stage == Stage::Plan)
        .cloned()
        .ok_or_else(|| incomplete("no log holds the run's RunInfo"))?;
    let Event::RunInfo(info) = &info_message.event else {
        return Err(incomplete("no log holds the run's RunInfo"));
    };
    if let Some(result) = run.plan_result() {
        return Ok(Resumed {
            result: result.clone(),
            already_complete: true,
            reused: run.eval_results().len(),
            evaluated: 0,
            logs: Vec::new(),
        });
    }
    let record_dir = match (run.dir.parent(), run.dir.file_name()) {
        (Some(parent), Some(name)) if name == info.run_id.as_str() => parent.to_path_buf(),
        _ => {
            return Err(incomplete(&format!(
                "the directory must be named after its run id {:?}",
                info.run_id
            )));
        }
    };
    let mut logs = Vec::new();
    let logged_model = messages()
        .find(|m| {
            matches!(m.event, Event::ObjectModel(_))
                && m.header.stage == Stage::Contour
                && m.header.run_id == info.run_id
        })
        .cloned();
    let model_message = match logged_model {
        Some(m) => m,
        // The contour stage died before its model reached a log: build it again from the
        // logged request (the contour stage is a pure function of it), recorded as well.
        None => {
            let request = messages()
                .find(|m| {
                    matches!(m.event, Event::PlanRequest(_))
                        && m.header.stage == Stage::Plan
                        && m.header.run_id == info.run_id
                })
                .cloned()
                .ok_or_else(|| {
                    incomplete(
                        "no log holds the object model or the plan request: start the run again",
                    )
                })?;
            let instance = free_instance(run, Stage::Contour, 1);
            let recorder = Recorder::create(&record_dir, info, Stage::Contour, Some(instance))?;
            let mut contour =
                StageHost::new(ContourStage::new(), &info.run_id, instance, Some(recorder));
            let mut model = None;
            for m in [&info_message, &request] {
                for out in contour.deliver_message(m, &encode(&m.header, &m.event))? {
                    if matches!(out.event, Event::ObjectModel(_)) {
                        model = Some(Message {
                            header: out.header,
                            event: out.event,
                        });
                    }
                }
            }
            let (_, path) = contour.finish()?;
            logs.extend(path);
            model.ok_or_else(|| incomplete("the logged plan request gives no object model"))?
        }
    };
    let Event::ObjectModel(model_event) = &model_message.event else {
        return Err(incomplete("no log holds the object model"));
    };
    let model = model_event
        .to_model()
        .map_err(|e| incomplete(&format!("the logged object model is invalid: {e}")))?;

    // Every logged result of this run and model, once per k, as a worker sent it.
    let mut logged: BTreeMap<u64, Message> = BTreeMap::new();
    for m in messages() {
        if let Event::EvalResult(r) = &m.event
            && m.header.stage == Stage::Worker
            && m.header.run_id == info.run_id
            && r.model_id == model_event.model_id
            && r.grasps.is_none()
        {
            logged.entry(r.k).or_insert_with(|| m.clone());
        }
    }

    let aggregate_instance = free_instance(run, Stage::Aggregate, 1);
    let mut aggregate = StageHost::new(
        AggregateStage::new(info.progress_every),
        &info.run_id,
        // Replay stamps a logged instance's outputs with its instance number.
        aggregate_instance,
        Some(Recorder::create(
            &record_dir,
            info,
            Stage::Aggregate,
            Some(aggregate_instance),
        )?),
    );
    let mut result = None;
    let mut fold = |aggregate: &mut StageHost<AggregateStage>,
                    message: &Message,
                    bytes: &[u8]|
     -> Result<(), ResumeError> {
        for out in aggregate.deliver_message(message, bytes)? {
            if let Event::PlanResult(r) = out.event {
                result = Some(r);
            }
        }
        Ok(())
    };
    for m in [&info_message, &model_message] {
        fold(&mut aggregate, m, &encode(&m.header, &m.event))?;
    }
    for m in logged.values() {
        if aggregate.machine().is_finished() {
            break;
        }
        fold(&mut aggregate, m, &encode(&m.header, &m.event))?;
    }

    let mut evaluated = 0;
    let mut worker_log = None;
    if !aggregate.machine().is_finished() {
        let instance = free_instance(run, Stage::Worker, info.workers);
        let recorder = Recorder::create(&record_dir, info, Stage::Worker, Some(instance))?;
        let mut worker = StageHost::new(
            WorkerStage::new(instance, info.leases_per_worker).drawing(info.workers_draw),
            &info.run_id,
            instance,
            Some(recorder),
        );
        for m in [&info_message, &model_message] {
            worker.deliver_message(m, &encode(&m.header, &m.event))?;
        }
        let mut batches = Outbox::new(&info.run_id, Stage::Perturb, RESUME_INSTANCE);
        let missing: Vec<u64> = (0..model.params.perturbations as u64)
            .filter(|k| !logged.contains_key(k))
            .collect();
        let batch_size = info.batch_size.max(1) as usize;
        for (lease, range) in contiguous_chunks(&missing, batch_size).enumerate() {
            if aggregate.machine().is_finished() {
                break;
            }
            let event = Event::PerturbationBatch(PerturbationBatch {
                lease: lease as u64,
                attempt: 0,
                worker: instance,
                model_id: model_event.model_id.clone(),
                k_start: range.start,
                k_end: range.end,
                grasps: None,
                perturbations: match info.workers_draw {
                    true => Vec::new(),
                    false => range.clone().map(|k| model.perturbation(k)).collect(),
                },
                validity: None,
            });
            let mut header = batches.header_for(&event);
            let bytes = encode(&header, &event);
            header.schema = event.schema().to_string();
            let batch = Message { header, event };
            for out in worker.deliver_message(&batch, &bytes)? {
                let Outgoing {
                    header,
                    event,
                    bytes,
                } = out;
                if matches!(event, Event::EvalResult(_)) {
                    evaluated += 1;
                    fold(&mut aggregate, &Message { header, event }, &bytes)?;
                }
            }
        }
        let (_, path) = worker.finish()?;
        worker_log = path;
    }
    let (_, aggregate_log) = aggregate.finish()?;
    let result = result.ok_or_else(|| {
        incomplete("the continuation ended without a plan result (the logged results do not belong to the logged model)")
    })?;
    Ok(Resumed {
        result: *result,
        already_complete: false,
        reused: logged.len(),
        evaluated,
        logs: logs
            .into_iter()
            .chain(aggregate_log)
            .chain(worker_log)
            .collect(),
    })
}

/// The smallest instance number `>= from` with no log of `stage` in the run.
fn free_instance(run: &RunRecording, stage: Stage, from: u32) -> u32 {
    let used: Vec<u32> = run
        .stages
        .iter()
        .filter(|s| s.stage == stage)
        .filter_map(|s| s.instance)
        .collect();
    let mut n = from;
    while used.contains(&n) || exists(&run.dir, stage, n) {
        n += 1;
    }
    n
}

fn exists(dir: &Path, stage: Stage, instance: u32) -> bool {
    dir.join(pushgrasp_log::naming::stage_file_name(
        stage.name(),
        Some(&instance.to_string()),
    ))
    .exists()
}

/// `ks` (ascending) as ranges of consecutive values, each at most `max` long.
fn contiguous_chunks(ks: &[u64], max: usize) -> impl Iterator<Item = std::ops::Range<u64>> + '_ {
    let mut i = 0;
    std::iter::from_fn(move || {
        let start = *ks.get(i)?;
        let mut end = start + 1;
        i += 1;
        while i < ks.len() && ks[i] == end && (end - start) < max as u64 {
            end += 1;
            i += 1;
        }
        Some(start..end)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_are_contiguous_and_bounded() {
        let ks = [0, 1, 2, 3, 4, 7, 8, 10];
        let chunks: Vec<_> = contiguous_chunks(&ks, 3).collect();
        assert_eq!(chunks, vec![0..3, 3..5, 7..9, 10..11]);
        assert_eq!(contiguous_chunks(&[], 4).count(), 0);
    }
}
