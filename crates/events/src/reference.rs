//! References: how a stage log records a large message it received without
//! holding a second copy of it.
//!
//! From protocol 3 on ([`RunInfo::CURRENT_PROTOCOL`](crate::RunInfo)) the
//! object model and the plan result are logged in full by the stage that sent
//! them (on its `out` channel), the plan result also by the plan, whose log is
//! the run's answer (and its second copy when the aggregator's log is damaged);
//! every other stage that receives one logs a [`MessageRef`] in its place: the
//! header of the message as it arrived and the length and CRC-32 of its bytes
//! ([`received_by_reference`]). From protocol 4 on the evaluation results are
//! logged that way too: in full by the worker that sent them, by reference by
//! the aggregator (they were half of a run's logged bytes). A worker's log
//! holds each result before the result is sent (its chunk ends after every
//! batch), so a killed worker leaves every result it sent readable. A reader
//! resolves a reference by that content hash among the run's full messages and
//! checks the header, so replay feeds each stage exactly the message it received.

use serde::{Deserialize, Serialize};

use crate::{DecodeError, Header, Stage};

/// The schema name of a reference record.
pub const MESSAGE_REF_SCHEMA: &str = "pushgrasp.MessageRef";

/// Messages that stages receiving them may log as a [`MessageRef`]: a reader resolves
/// references among the full copies of these (see [`received_by_reference`] for which
/// protocol references which).
pub const REFERENCED_SCHEMAS: &[&str] = &[
    "pushgrasp.ObjectModel",
    "pushgrasp.PlanResult",
    "pushgrasp.EvalResult",
];

/// The first protocol whose receivers log the object model and the plan result by
/// reference.
pub const FIRST_REFERENCE_PROTOCOL: u32 = 3;

/// The first protocol whose receivers log evaluation results by reference.
pub const FIRST_RESULT_REFERENCE_PROTOCOL: u32 = 4;

/// Whether `stage`, in a run of `protocol`, logs a received message of `schema` as a
/// [`MessageRef`] rather than in full. The plan keeps its own full copy of the plan
/// result: its log is the run's answer.
pub fn received_by_reference(stage: Stage, schema: &str, protocol: u32) -> bool {
    match schema {
        "pushgrasp.ObjectModel" => protocol >= FIRST_REFERENCE_PROTOCOL,
        "pushgrasp.PlanResult" => protocol >= FIRST_REFERENCE_PROTOCOL && stage != Stage::Plan,
        "pushgrasp.EvalResult" => protocol >= FIRST_RESULT_REFERENCE_PROTOCOL,
        _ => false,
    }
}

/// A received message, logged by reference to the full copy its sender logged.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MessageRef {
    /// The header of the message received, exactly as it arrived (its `schema` names the
    /// referenced message's type, its `stage` and `instance` the sender whose log holds it).
    pub header: Header,
    /// The content hash by which the full message is found.
    pub reference: ContentHash,
}

/// Length and CRC-32 of a message's encoded bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ContentHash {
    /// Length of the referenced message's CBOR bytes.
    pub length: u64,
    /// CRC-32 (ISO-HDLC, the one of zlib and MCAP) of those bytes.
    pub crc32: u32,
}

impl ContentHash {
    /// The hash of `bytes`.
    pub fn of(bytes: &[u8]) -> ContentHash {
        ContentHash {
            length: bytes.len() as u64,
            crc32: crc32fast::hash(bytes),
        }
    }
}

impl MessageRef {
    /// The reference to the message `header` whose encoding is `bytes`.
    pub fn to_message(header: &Header, bytes: &[u8]) -> MessageRef {
        MessageRef {
            header: header.clone(),
            reference: ContentHash::of(bytes),
        }
    }

    /// The CBOR record.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(160);
        let result = ciborium::into_writer(self, &mut out);
        // Writing to a Vec cannot fail, and the record has only string keys.
        debug_assert!(result.is_ok(), "{result:?}");
        out
    }

    /// Decodes a record. Total: never panics, whatever the bytes.
    pub fn decode(bytes: &[u8]) -> Result<MessageRef, DecodeError> {
        crate::decode_bounded(bytes)
    }

    /// Whether `bytes` are the referenced message's (its content hash matches).
    pub fn refers_to(&self, bytes: &[u8]) -> bool {
        self.reference == ContentHash::of(bytes)
    }
}

/// The JSON Schema of a reference record (`schemas/pushgrasp.MessageRef.json`).
pub fn message_ref_schema_json() -> String {
    let mut schema = crate::schema_generator().into_root_schema_for::<MessageRef>();
    crate::name_schema(
        &mut schema,
        MESSAGE_REF_SCHEMA,
        "A message a stage received, logged by reference (CBOR): the message's header as \
         it arrived and the length and CRC-32 of its bytes. The full message is in the log \
         of its sender (the header's stage and instance), on its `out` channel."
            .into(),
    );
    let mut text = serde_json::to_string_pretty(&schema.to_value()).unwrap_or_default();
    text.push('\n');
    text
}
