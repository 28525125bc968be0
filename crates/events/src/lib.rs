//! # pushgrasp-events
//!
//! Every message that crosses a pipeline boundary (a channel, shared memory,
//! an MCAP log) is one [`Message`]: a [`Header`] and a typed body, encoded as
//! CBOR. The bytes sent are exactly the bytes logged.
//!
//! * [`encode`] / [`decode`]: decoding is total. Oversized, truncated,
//!   garbage or wrong-version bytes give a [`DecodeError`], never a panic.
//! * [`schema_json`]: the JSON Schema of each event type. The committed files
//!   in the repository's `schemas/` directory are these, byte for byte (a test
//!   checks it), and [`embedded_schema`] returns them for MCAP files.
//!
//! ```
//! use pushgrasp_events::{decode, encode, Event, Header, Stage, Tick};
//! let header = Header::new("run-1", Stage::Perturb, 0, 7, "tick=1500");
//! let bytes = encode(&header, &Event::Tick(Tick { now_ms: 1500 }));
//! let message = decode(&bytes).unwrap();
//! assert_eq!(message.header.schema, "pushgrasp.Tick");
//! assert_eq!(message.event, Event::Tick(Tick { now_ms: 1500 }));
//! assert!(decode(&bytes[..bytes.len() - 1]).is_err());
//! ```

mod body;
pub mod cbor;
mod cbor_encode;
mod reference;

pub use body::*;
pub use reference::{
    ContentHash, FIRST_REFERENCE_PROTOCOL, FIRST_RESULT_REFERENCE_PROTOCOL, MESSAGE_REF_SCHEMA,
    MessageRef, REFERENCED_SCHEMAS, message_ref_schema_json, received_by_reference,
};

use std::sync::atomic::{AtomicUsize, Ordering};

use serde::{Deserialize, Serialize};

/// Version of every schema in this crate; bumped on any incompatible change.
pub const SCHEMA_VERSION: u32 = 1;

/// Largest message accepted by [`decode`].
pub const MAX_MESSAGE_BYTES: usize = 64 << 20;

/// Nesting limit for hostile CBOR (for [`to_value`]; [`decode`] has [`cbor`]'s).
const RECURSION_LIMIT: usize = 64;

/// The pipeline stage that produced a message.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The `plan` process (or the in-process runner) itself.
    Plan,
    Contour,
    Perturb,
    Worker,
    Aggregate,
}

impl Stage {
    /// The lower-case name used in file and channel names.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Plan => "plan",
            Stage::Contour => "contour",
            Stage::Perturb => "perturb",
            Stage::Worker => "worker",
            Stage::Aggregate => "aggregate",
        }
    }

    /// The stage named `name`.
    pub fn from_name(name: &str) -> Option<Stage> {
        [
            Stage::Plan,
            Stage::Contour,
            Stage::Perturb,
            Stage::Worker,
            Stage::Aggregate,
        ]
        .into_iter()
        .find(|s| s.name() == name)
    }
}

/// The common header of every message.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Schema name of the body, e.g. `pushgrasp.EvalResult`.
    pub schema: String,
    /// Schema version ([`SCHEMA_VERSION`]).
    pub version: u32,
    /// The run this message belongs to.
    pub run_id: String,
    /// Producing stage and its instance number.
    pub stage: Stage,
    pub instance: u32,
    /// Per (stage, instance) sequence number of produced messages.
    pub sequence: u64,
    /// What makes the message idempotent: receivers drop a second message
    /// with the same schema and key (e.g. `k=17` for an evaluation result).
    pub key: String,
}

impl Header {
    /// A header; `schema` and `version` are filled in by [`encode`].
    pub fn new(
        run_id: &str,
        stage: Stage,
        instance: u32,
        sequence: u64,
        key: impl Into<String>,
    ) -> Header {
        Header {
            schema: String::new(),
            version: SCHEMA_VERSION,
            run_id: run_id.to_string(),
            stage,
            instance,
            sequence,
            key: key.into(),
        }
    }
}

/// A decoded message.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    pub header: Header,
    pub event: Event,
}

/// Why bytes are not a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    #[error("message of {len} bytes exceeds the limit of {max} bytes")]
    TooLarge { len: usize, max: usize },
    #[error("not a CBOR message envelope: {0}")]
    Malformed(String),
    #[error("unknown schema `{0}`")]
    UnknownSchema(String),
    #[error(
        "schema {schema} version {found} is not supported (this build reads version {expected})"
    )]
    WrongVersion {
        schema: String,
        found: u32,
        expected: u32,
    },
    #[error("body does not match schema {schema}: {detail}")]
    Body { schema: String, detail: String },
}

#[derive(Serialize)]
pub(crate) struct WireRef<'a, T> {
    pub(crate) header: &'a Header,
    pub(crate) body: &'a T,
}

/// First pass: the header only; the body is skipped without building anything.
#[derive(Deserialize)]
struct WireHead {
    header: Header,
    #[serde(rename = "body")]
    _body: serde::de::IgnoredAny,
}

/// Second pass: header and body with the body's concrete type.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WireTyped<T> {
    #[serde(rename = "header")]
    _header: Header,
    body: T,
}

pub(crate) fn decode_typed<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    cbor::from_slice::<WireTyped<T>>(bytes).map(|w| w.body)
}

/// `header` with the `schema` and `version` of `event`'s encoding.
fn stamped(header: &Header, event: &Event) -> Header {
    Header {
        schema: event.schema().to_string(),
        version: SCHEMA_VERSION,
        ..header.clone()
    }
}

/// Encodes `event` with `header` (whose `schema` and `version` are set here).
pub fn encode(header: &Header, event: &Event) -> Vec<u8> {
    let header = stamped(header, event);
    let hint = encoded_size_hint(event.schema());
    let mut out = Vec::with_capacity(hint.map_or(0, |h| h.load(Ordering::Relaxed)));
    let result = event.with_body(|body| body.write_cbor(&header, &mut out));
    // Writing to a Vec cannot fail and every body serialises (no maps with non-string keys).
    debug_assert!(result.is_ok(), "{result:?}");
    if let Some(h) = hint {
        // Capped: one large photo in a request should not make every later one reserve it.
        h.store(out.len().min(1 << 20), Ordering::Relaxed);
    }
    out
}

/// The CBOR bytes of any serialisable `value`, as `ciborium` writes them (by
/// the crate's own encoder where it can); `None` if `value` does not
/// serialise.
pub(crate) fn encode_value<T: serde::Serialize>(value: &T) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    if cbor_encode::write(value, &mut out).is_ok() {
        return Some(out);
    }
    out.clear();
    ciborium::into_writer(value, &mut out).ok().map(|()| out)
}

/// [`encode`] as `ciborium` writes it, for the tests that hold the fast encoder to the same
/// bytes.
#[doc(hidden)]
pub fn encode_with_ciborium(header: &Header, event: &Event) -> Vec<u8> {
    let header = stamped(header, event);
    let mut out = Vec::new();
    let result = event.with_body(|body| body.write_cbor_with_ciborium(&header, &mut out));
    debug_assert!(result.is_ok(), "{result:?}");
    out
}

/// The size of the last message of `schema` this process encoded, as the
/// capacity of the next one. Messages of one schema in one run have much the
/// same size, and growing the buffer by doubling copied a 200 KB plan result
/// or a 100 KB model about twice over. Only a capacity: the bytes are the same.
fn encoded_size_hint(schema: &str) -> Option<&'static AtomicUsize> {
    static LAST: [AtomicUsize; EVENT_SCHEMAS.len()] =
        [const { AtomicUsize::new(0) }; EVENT_SCHEMAS.len()];
    EVENT_SCHEMAS
        .iter()
        .position(|s| *s == schema)
        .and_then(|i| LAST.get(i))
}

/// Decodes one message. Total: never panics, whatever the bytes.
pub fn decode(bytes: &[u8]) -> Result<Message, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    // Every message this crate encodes reads in one pass; anything else (garbage, an
    // unknown schema, another layout) takes the two passes that name what is wrong.
    match cbor::from_slice::<OnePass>(bytes) {
        Ok(OnePass(message)) => Ok(message),
        Err(_) => decode_in_two_passes(bytes),
    }
}

/// A message read in one pass: the header first, then the body with the type its schema
/// names. Fails (for [`decode_in_two_passes`] to explain) on anything but exactly a header
/// of this version and a known schema followed by a body.
struct OnePass(Message);

impl<'de> Deserialize<'de> for OnePass {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_map(OnePassVisitor)
    }
}

struct OnePassVisitor;

impl<'de> serde::de::Visitor<'de> for OnePassVisitor {
    type Value = OnePass;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a message: its header, then its body")
    }

    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<OnePass, A::Error> {
        use serde::de::Error as _;
        if map.next_key::<String>()?.as_deref() != Some("header") {
            return Err(A::Error::custom("the header is not first"));
        }
        let header: Header = map.next_value()?;
        if header.version != SCHEMA_VERSION {
            return Err(A::Error::custom("another schema version"));
        }
        if map.next_key::<String>()?.as_deref() != Some("body") {
            return Err(A::Error::custom("no body after the header"));
        }
        let event = Event::next_body(&header.schema, &mut map)?
            .ok_or_else(|| A::Error::custom("unknown schema"))?;
        if map.next_key::<serde::de::IgnoredAny>()?.is_some() {
            return Err(A::Error::custom("more than a header and a body"));
        }
        Ok(OnePass(Message { header, event }))
    }
}

/// [`decode`] of bytes that do not read in one pass: the header (which names the schema),
/// then the whole message again with the body's type, each failure named.
fn decode_in_two_passes(bytes: &[u8]) -> Result<Message, DecodeError> {
    let raw: WireHead = cbor::from_slice(bytes).map_err(DecodeError::Malformed)?;
    let schema = raw.header.schema.clone();
    if !EVENT_SCHEMAS.contains(&schema.as_str()) {
        return Err(DecodeError::UnknownSchema(schema));
    }
    if raw.header.version != SCHEMA_VERSION {
        return Err(DecodeError::WrongVersion {
            schema,
            found: raw.header.version,
            expected: SCHEMA_VERSION,
        });
    }
    let event = Event::from_message_bytes(&schema, bytes)
        .map_err(|detail| DecodeError::Body { schema, detail })?;
    Ok(Message {
        header: raw.header,
        event,
    })
}

/// Decodes CBOR bytes into a generic value (for `log cat` and schema checks).
pub fn to_value(bytes: &[u8]) -> Result<ciborium::Value, DecodeError> {
    decode_bounded(bytes)
}

/// CBOR bytes as a `T`, within the size and nesting limits. Total: never panics.
pub(crate) fn decode_bounded<T: serde::de::DeserializeOwned>(
    bytes: &[u8],
) -> Result<T, DecodeError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(DecodeError::TooLarge {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    ciborium::de::from_reader_with_recursion_limit(bytes, RECURSION_LIMIT)
        .map_err(|e| DecodeError::Malformed(e.to_string()))
}

/// The JSON Schema of event type `schema` (for the whole message: header and
/// body), generated from the Rust types. `None` for an unknown name.
pub fn schema_json(schema: &str) -> Option<String> {
    let mut value = Event::json_schema(schema, schema_generator())?;
    name_schema(
        &mut value,
        schema,
        format!(
            "pushgrasp pipeline message `{schema}` (CBOR), version {SCHEMA_VERSION}: a header and the body"
        ),
    );
    if let Some(header) = value.pointer_mut("/properties/header/properties/schema") {
        *header = serde_json::json!({ "const": schema });
    }
    let mut value = value.to_value();
    untype_byte_fields(&mut value);
    let mut text = serde_json::to_string_pretty(&value).unwrap_or_default();
    text.push('\n');
    Some(text)
}

/// The generator of every committed schema: draft 2020-12, self-contained.
pub(crate) fn schema_generator() -> schemars::SchemaGenerator {
    schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
}

/// Gives a generated schema its title (`name`), `$id` and `description`.
pub(crate) fn name_schema(schema: &mut schemars::Schema, name: &str, description: String) {
    if let Some(object) = schema.as_object_mut() {
        object.insert("title".into(), name.into());
        object.insert(
            "$id".into(),
            format!("https://pushgrasp.invalid/schemas/{name}.json").into(),
        );
        object.insert("description".into(), description.into());
    }
}

/// Byte fields are declared in the Rust types as base64 strings
/// (`contentEncoding: base64`), which is what they are in JSON. In CBOR they
/// are byte strings, which no JSON Schema `type` describes, so the CBOR
/// channels' schemas keep `contentEncoding` and drop `type` there: a
/// generic reader validates the decoded CBOR (a byte string) and its JSON
/// form (RFC 8949 section 6.1 conversion, here standard padded base64 as the
/// keyword says) alike. `pushgrasp log export` puts `type: string` back for
/// its JSON copy. The station's schemas (CBOR over iceoryx2, JSON over HTTP)
/// apply the same mapping.
pub fn untype_byte_fields(value: &mut serde_json::Value) {
    match value {
        serde_json::Value::Object(map) => {
            if map.get("contentEncoding").and_then(|v| v.as_str()) == Some("base64") {
                map.remove("type");
            }
            for v in map.values_mut() {
                untype_byte_fields(v);
            }
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(untype_byte_fields),
        _ => {}
    }
}

macro_rules! embedded {
    ($($name:literal),* $(,)?) => {
        /// The committed schema file for `schema` (from `schemas/`), as embedded in MCAP files.
        pub fn embedded_schema(schema: &str) -> Option<&'static str> {
            match schema {
                $($name => Some(include_str!(concat!("../../../schemas/", $name, ".json"))),)*
                _ => None,
            }
        }
    };
}

embedded!(
    "pushgrasp.RunInfo",
    "pushgrasp.PlanRequest",
    "pushgrasp.ObjectModel",
    "pushgrasp.WorkRequest",
    "pushgrasp.PerturbationBatch",
    "pushgrasp.WorkIdle",
    "pushgrasp.EvalResult",
    "pushgrasp.Progress",
    "pushgrasp.Stop",
    "pushgrasp.PlanResult",
    "pushgrasp.Tick",
    "pushgrasp.LeaseRequeued",
    "pushgrasp.WorkerLost",
    "pushgrasp.Deadline",
    "pushgrasp.Allocation",
    "pushgrasp.MessageRef",
);
