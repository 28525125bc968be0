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
pub fn idempotency_key(event: &Event, sequence: u64) -> String {
    match event {
        Event::ObjectModel(m) => format!("model={}", m.model_id),
        Event::PerturbationBatch(b) => format!("lease={}/attempt={}", b.lease, b.attempt),
        Event::EvalResult(r) => format!("k={}", r.k),
        Event::Progress(p) => format!("done={}", p.done),
        Event::Stop(s) => format!("stop={}", s.perturbations),
        Event::PlanResult(r) => format!("result={}", r.model_id),
        Event::LeaseRequeued(l) => format!("requeue={}/worker={}", l.lease, l.worker),
        Event::Allocation(a) => format!("round={}", a.round),
        _ => format!("seq={sequence}"),
    }
}
