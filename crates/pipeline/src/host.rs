//! The stage host: moves encoded messages into a state machine and out again,
//! recording both directions. The in-process runner and the stage processes
//! use the same host, so what runs is what is logged.

use pushgrasp_events::{Event, Message, decode};

use crate::machine::{Outbox, StageError, StageMachine};
use crate::record::{Direction, Recorder};

/// An outgoing message with its encoding.
#[derive(Debug, Clone)]
pub struct Outgoing {
    pub header: pushgrasp_events::Header,
    pub event: Event,
    /// The encoded message; empty from a host made [`StageHost::in_process`]
    /// that does not record (nothing would read the bytes).
    pub bytes: Vec<u8>,
}

/// Why the host stopped.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum HostError {
    #[error(transparent)]
    Stage(#[from] StageError),
    #[error("recording failed: {0}")]
    Log(#[from] pushgrasp_log::Error),
}

/// A state machine with its outbox and optional recorder.
#[derive(Debug)]
pub struct StageHost<M> {
    machine: M,
    outbox: Outbox,
    recorder: Option<Recorder>,
    rejected: u64,
    /// Whether what this host sends crosses a transport, which needs the bytes
    /// even when nothing is recorded.
    wire: bool,
}

impl<M: StageMachine> StageHost<M> {
    pub fn new(
        machine: M,
        run_id: &str,
        instance: u32,
        recorder: Option<Recorder>,
    ) -> StageHost<M> {
        let stage = machine.stage();
        StageHost {
            machine,
            outbox: Outbox::new(run_id, stage, instance),
            recorder,
            rejected: 0,
            wire: true,
        }
    }

    /// This host's messages stay in the process (the in-process runner hands
    /// on the decoded message): they are encoded only when a recorder logs
    /// them. Encoding was a fifth of an unrecorded in-process adaptive run.
    pub fn in_process(mut self) -> StageHost<M> {
        self.wire = false;
        self
    }

    pub fn machine(&self) -> &M {
        &self.machine
    }

    /// The machine, to hand it what a driver knows before its inputs come
    /// (see [`crate::Machine::offer_model`]); it changes none of its outputs.
    pub fn machine_mut(&mut self) -> &mut M {
        &mut self.machine
    }

    /// Lets the machine work ahead while nothing waits for it
    /// ([`StageMachine::prepare`]); whether more of that work remains.
    pub fn prepare(&mut self) -> bool {
        self.machine.prepare()
    }

    /// The instance number stamped on what this host sends.
    pub fn instance(&self) -> u32 {
        self.outbox.instance()
    }

    /// Received bytes that were not a message, or a message of another run or from a stage
    /// that may not send it (logged on the `rejected` channel and ignored).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Handles one received message; returns what to send.
    pub fn deliver(&mut self, bytes: &[u8]) -> Result<Vec<Outgoing>, HostError> {
        let message = match decode(bytes) {
            Ok(m) => m,
            Err(e) => {
                self.rejected += 1;
                if let Some(r) = &mut self.recorder {
                    r.log_rejected(bytes, &e.to_string())?;
                }
                return Ok(Vec::new());
            }
        };
        self.deliver_message(&message, bytes)
    }

    /// Whether this stage accepts `message` ([`admissible`](crate::admissible) for its run).
    /// A refused message is counted and logged on the `rejected` channel with the reason.
    pub fn admit(&mut self, message: &Message, bytes: &[u8]) -> Result<bool, HostError> {
        match crate::admission::admissible(self.outbox.run_id(), &message.header, &message.event) {
            Ok(()) => Ok(true),
            Err(why) => {
                self.rejected += 1;
                if let Some(r) = &mut self.recorder {
                    r.log_rejected(bytes, &why)?;
                }
                Ok(false)
            }
        }
    }

    /// Handles a decoded message whose encoding is `bytes`. A message the stage does not
    /// admit ([`StageHost::admit`]) is logged as rejected and yields nothing.
    pub fn deliver_message(
        &mut self,
        message: &Message,
        bytes: &[u8],
    ) -> Result<Vec<Outgoing>, HostError> {
        // From an in-process sender that does not record (no message encodes
        // to nothing): the encoding is a function of the message, made here.
        let encoded;
        let bytes = if bytes.is_empty() && self.recorder.is_some() {
            encoded = pushgrasp_events::encode(&message.header, &message.event);
            &encoded[..]
        } else {
            bytes
        };
        if !self.admit(message, bytes)? {
            return Ok(Vec::new());
        }
        if let Some(r) = &mut self.recorder {
            r.log_received(&message.header, bytes)?;
        }
        let events = self.machine.handle(message)?;
        let outgoing = self.send(events)?;
        if let Some(r) = &mut self.recorder {
            // A batch handled or the run decided: end the chunk so a crash loses little
            // (otherwise the writer flushes at least once a second).
            let milestone = matches!(
                message.event,
                Event::ObjectModel(_) | Event::PerturbationBatch(_) | Event::WorkRequest(_)
            ) || outgoing.iter().any(|o| {
                // The model and the result reach the disk before their receivers, whose
                // logs refer to this copy, can log anything about them.
                matches!(
                    o.event,
                    Event::ObjectModel(_) | Event::Stop(_) | Event::PlanResult(_)
                )
            });
            if milestone {
                r.flush()?;
            } else {
                r.maybe_flush()?;
            }
        }
        Ok(outgoing)
    }

    /// Stamps, encodes and records events the host itself originates.
    pub fn send(&mut self, events: Vec<Event>) -> Result<Vec<Outgoing>, HostError> {
        let mut outgoing = Vec::with_capacity(events.len());
        for event in events {
            let (Message { header, event }, bytes) = if self.wire || self.recorder.is_some() {
                self.outbox.message(event)
            } else {
                (self.outbox.stamp(event), Vec::new())
            };
            if let Some(r) = &mut self.recorder {
                r.log(Direction::Out, event.schema(), &bytes)?;
            }
            outgoing.push(Outgoing {
                header,
                event,
                bytes,
            });
        }
        // The opening of a run reaches the disk at once: a run whose driver dies before any
        // stage logged it can still be resumed from its request.
        if let Some(r) = &mut self.recorder
            && outgoing
                .iter()
                .any(|o| matches!(o.event, Event::RunInfo(_) | Event::PlanRequest(_)))
        {
            r.flush()?;
        }
        Ok(outgoing)
    }

    /// Starts the next run on this host: finishes the current log (returning
    /// its path), and continues with `machine`, a fresh outbox for `run_id`
    /// (sequence numbers from 0) and `recorder`. A host that stays up across
    /// runs thus records each run exactly as a host made for it would.
    pub fn begin_run(
        &mut self,
        machine: M,
        run_id: &str,
        recorder: Option<Recorder>,
    ) -> Result<Option<std::path::PathBuf>, HostError> {
        let previous = std::mem::replace(&mut self.recorder, recorder);
        self.machine = machine;
        self.outbox = Outbox::new(run_id, self.machine.stage(), self.outbox.instance());
        self.rejected = 0;
        Ok(match previous {
            Some(r) => Some(r.finish()?),
            None => None,
        })
    }

    /// The recorder, for extra channels.
    pub fn recorder_mut(&mut self) -> Option<&mut Recorder> {
        self.recorder.as_mut()
    }

    /// Finishes the log file and returns the machine.
    pub fn finish(self) -> Result<(M, Option<std::path::PathBuf>), HostError> {
        let path = match self.recorder {
            Some(r) => Some(r.finish()?),
            None => None,
        };
        Ok((self.machine, path))
    }
}
