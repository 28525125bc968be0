//! The contract every stage follows, and the outbox that stamps headers.

use pushgrasp_events::{Event, Header, Message, Stage, encode};

/// Why a stage could not handle an input. The input is logged either way.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StageError {
    #[error("{stage} received {schema} before the object model")]
    NoModel {
        stage: &'static str,
        schema: &'static str,
    },
    #[error("the object model is invalid: {0}")]
    InvalidModel(String),
    #[error("the plan request is invalid: {0}")]
    InvalidRequest(String),
    #[error("{stage} got an evaluation result it cannot fold: {detail}")]
    BadResult { stage: &'static str, detail: String },
}

/// A pipeline stage as a deterministic state machine: the same inputs in the
/// same order give the same outputs. It knows nothing of transports or logs.
pub trait StageMachine {
    /// Which stage this is.
    fn stage(&self) -> Stage;

    /// Handles one input and returns the bodies to send.
    ///
    /// Inputs the stage has no use for are ignored (an empty output).
    fn handle(&mut self, input: &Message) -> Result<Vec<Event>, StageError>;

    /// Whether the stage has nothing left to do.
    fn is_finished(&self) -> bool;

    /// Does a little work ahead of the inputs that will need it (the perturb
    /// stage draws the perturbations of leases not yet asked for), when the
    /// driver has nothing else for the stage. It changes no output: a
    /// prepared value equals what `handle` would compute. Returns whether
    /// more such work remains; a driver may call it again, or never.
    fn prepare(&mut self) -> bool {
        false
    }
}

/// The planner's model of an `ObjectModel` event, built once and shared:
/// the in-process runner offers every stage the model the contour stage
/// built ([`crate::Machine::offer_model`]), so that each does not reassemble
/// and validate its own copy from the event (`to_model`) in every run.
pub type SharedModel = std::sync::Arc<pushgrasp_core::ObjectModel>;

/// The planner's model for `event`: the one offered for its `model_id` if
/// there is one (taken), otherwise the event's own, reassembled. The offer is
/// the model the event was made from, so either way the stage plans with the
/// same polygons, candidates and parameters (only `input_report`, what
/// validation changed in the user's outline, is not in the event, and no
/// stage reads it).
pub(crate) fn planner_model(
    offered: &mut Option<(String, SharedModel)>,
    event: &pushgrasp_events::ObjectModel,
) -> Result<SharedModel, StageError> {
    match offered.take() {
        Some((id, model)) if id == event.model_id => Ok(model),
        _ => event
            .to_model()
            .map(std::sync::Arc::new)
            .map_err(|e| StageError::InvalidModel(e.to_string())),
    }
}

/// Stamps outgoing bodies with the producing stage's headers.
#[derive(Debug, Clone)]
pub struct Outbox {
    run_id: String,
    stage: Stage,
    instance: u32,
    sequence: u64,
}

impl Outbox {
    pub fn new(run_id: &str, stage: Stage, instance: u32) -> Outbox {
        Outbox {
            run_id: run_id.to_string(),
            stage,
            instance,
            sequence: 0,
        }
    }

    /// The header for the next outgoing `event`, complete with the event's
    /// schema name, so that the header a sender keeps equals the one a
    /// receiver decodes.
    pub fn header_for(&mut self, event: &Event) -> Header {
        let sequence = self.sequence;
        self.sequence += 1;
        Header {
            schema: event.schema().to_string(),
            ..Header::new(
                &self.run_id,
                self.stage,
                self.instance,
                sequence,
                idempotency_key(event, sequence),
            )
        }
    }

    /// Stamps `event` and encodes it: the message and its bytes.
    pub fn message(&mut self, event: Event) -> (Message, Vec<u8>) {
        let message = self.stamp(event);
        let bytes = encode(&message.header, &message.event);
        (message, bytes)
    }

    /// Stamps `event` without encoding it.
    pub fn stamp(&mut self, event: Event) -> Message {
        let header = self.header_for(&event);
        Message { header, event }
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    pub fn instance(&self) -> u32 {
        self.instance
    }
}

/// The key under which a receiver may drop a repeated message.
///
/// ```
/// use pushgrasp_events::{Event, Tick};
/// let tick = Event::Tick(Tick { now_ms: 5 });
/// assert_eq!(pushgrasp_pipeline::idempotency_key(&tick, 1234567890), "seq=1234567890");
/// ```
pub fn idempotency_key(event: &Event, sequence: u64) -> String {
    // Every message of a run gets one (a worker's every result), so the
    // numbers are written with `itoa` into one allocation: `format!` cost
    // more than the rest of stamping the header.
    match event {
        Event::ObjectModel(m) => ["model=", &m.model_id].concat(),
        Event::PerturbationBatch(b) => {
            numbered(&[("lease=", b.lease), ("/attempt=", b.attempt.into())])
        }
        Event::EvalResult(r) => numbered(&[("k=", r.k)]),
        Event::Progress(p) => numbered(&[("done=", p.done)]),
        Event::Stop(s) => numbered(&[("stop=", s.perturbations)]),
        Event::PlanResult(r) => ["result=", &r.model_id].concat(),
        Event::LeaseRequeued(l) => {
            numbered(&[("requeue=", l.lease), ("/worker=", l.worker.into())])
        }
        Event::Allocation(a) => numbered(&[("round=", a.round)]),
        _ => numbered(&[("seq=", sequence)]),
    }
}

/// Each text followed by its number in decimal, as `format!` writes them,
/// into one string allocated once.
fn numbered(parts: &[(&str, u64)]) -> String {
    let mut text = String::with_capacity(parts.iter().map(|(prefix, _)| prefix.len() + 20).sum());
    let mut digits = itoa::Buffer::new();
    for &(prefix, n) in parts {
        text.push_str(prefix);
        text.push_str(digits.format(n));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::numbered;

    #[test]
    fn numbers_are_written_as_format_writes_them() {
        for n in [
            0,
            1,
            9,
            10,
            99,
            100,
            12_345,
            u64::from(u32::MAX),
            u64::MAX - 1,
            u64::MAX,
        ] {
            assert_eq!(numbered(&[("k=", n)]), format!("k={n}"));
            assert_eq!(numbered(&[("a=", n), ("/b=", 7)]), format!("a={n}/b=7"));
        }
    }
}
