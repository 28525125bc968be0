//! Which messages a stage accepts: only those of its own run, sent by the stage that
//! produces that kind of event. Anything else (another run's result published into this
//! run, a forged header, a stray tool) is logged on the stage's `rejected` channel and
//! ignored; it never reaches the state machine, so replay sees exactly what the stage saw.

use pushgrasp_events::{Event, Header, Stage};

/// The stages that may produce `event`.
pub fn senders_of(event: &Event) -> &'static [Stage] {
    match event {
        // The plan process owns the run's identity, request and clock (its deadline).
        Event::RunInfo(_) | Event::PlanRequest(_) | Event::Deadline(_) => &[Stage::Plan],
        Event::ObjectModel(_) => &[Stage::Contour],
        Event::WorkRequest(_) | Event::EvalResult(_) => &[Stage::Worker],
        // Tick and WorkerLost are the perturb process's own inputs (its wrapper stamps them).
        Event::PerturbationBatch(_)
        | Event::WorkIdle(_)
        | Event::LeaseRequeued(_)
        | Event::Tick(_)
        | Event::WorkerLost(_) => &[Stage::Perturb],
        Event::Progress(_) | Event::PlanResult(_) | Event::Allocation(_) => &[Stage::Aggregate],
        // The aggregator decides to stop; the plan process cancels.
        Event::Stop(_) => &[Stage::Aggregate, Stage::Plan],
    }
}

/// `Ok` if a stage of run `run_id` may accept this message, otherwise why not.
///
/// ```
/// use pushgrasp_events::{Event, Header, Stage, Tick};
/// let tick = Event::Tick(Tick { now_ms: 5 });
/// let from = |run: &str, stage| Header::new(run, stage, 0, 0, "");
/// assert!(pushgrasp_pipeline::admissible("r1", &from("r1", Stage::Perturb), &tick).is_ok());
/// assert!(pushgrasp_pipeline::admissible("r1", &from("r2", Stage::Perturb), &tick).is_err());
/// assert!(pushgrasp_pipeline::admissible("r1", &from("r1", Stage::Worker), &tick).is_err());
/// ```
pub fn admissible(run_id: &str, header: &Header, event: &Event) -> Result<(), String> {
    if header.run_id != run_id {
        return Err(format!(
            "{} of run {:?}, not of this run {run_id:?}",
            event.schema(),
            header.run_id
        ));
    }
    let senders = senders_of(event);
    if !senders.contains(&header.stage) {
        let allowed: Vec<&str> = senders.iter().map(|s| s.name()).collect();
        return Err(format!(
            "{} claims to come from the {} stage; only {} may send it",
            event.schema(),
            header.stage.name(),
            allowed.join(" or ")
        ));
    }
    Ok(())
}
