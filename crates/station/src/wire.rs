//! The station's request and response documents: one schema for both interfaces.
//!
//! Over iceoryx2 a request is one CBOR document ([`StationRequest`]) and its answer one CBOR
//! document ([`StationResponse`]); over HTTP the same documents are JSON (a [`PlanCall`] is the
//! body of `POST /v1/plan`). Byte strings (a photo) are CBOR byte strings, and base64 text in
//! JSON. `schemas/pushgrasp.StationRequest.json` and `schemas/pushgrasp.StationResponse.json`
//! are generated from these types ([`schema_json`]) and a test keeps them equal.

use serde::{Deserialize, Serialize};

/// Largest request or response accepted (a photo fits; anything bigger is refused before it is
/// decoded).
pub const MAX_DOCUMENT_BYTES: usize = 32 << 20;

/// The schema names, as in `schemas/`.
pub const REQUEST_SCHEMA: &str = "pushgrasp.StationRequest";
pub const RESPONSE_SCHEMA: &str = "pushgrasp.StationResponse";

/// What a client asks the station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum StationRequest {
    /// Plan grasps for one part; answered with [`StationResponse::Planned`] or an error.
    Plan(Box<PlanCall>),
    /// Cancel a queued or running request; answered with [`StationResponse::Cancelled`]
    /// (the cancelled request itself gets an error of kind `cancelled`).
    Cancel { request_id: String },
    /// The station's state; answered with [`StationResponse::Status`].
    Status,
}

/// One plan request: the part, every `plan` parameter, the seed and an optional deadline.
///
/// Exactly one of `shape`, `builtin` and `image` gives the part (none: the built-in
/// l_bracket, as `plan` without shape flags).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanCall {
    /// Chosen by the client to match answers and to cancel; empty: the station picks one.
    #[serde(default)]
    pub request_id: String,
    /// A shape file document (see the README, "Shape files"): `vertices` and optionally
    /// `name`, `description`, `units`, `center_of_mass`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shape: Option<serde_json::Value>,
    /// A built-in part by name (`pushgrasp shapes`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub builtin: Option<String>,
    /// A photo of the part and how to trace it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<PhotoInput>,
    /// Nominal centre of mass `[x, y]`, as `--com`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub com: Option<[f64; 2]>,
    /// The planner parameters; every one left out takes `plan`'s default.
    #[serde(default)]
    pub params: PlanParameters,
    /// Answer within this many milliseconds of arrival: when it passes, the run stops and
    /// the answer is the best result so far, marked as stopped by the deadline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub deadline_ms: Option<u64>,
    /// Grasps in the ranked table of the text answer (`plan --top`; default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top: Option<usize>,
}

/// A photo (PNG or JPEG) and the contouring options of `plan --image`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PhotoInput {
    /// The image file's bytes: a CBOR byte string, base64 text in JSON.
    #[serde(with = "bytes")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub bytes: Vec<u8>,
    /// The part's name in the answer (default `image`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// `--threshold`: `otsu` or a grey level 0-255.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threshold: Option<String>,
    /// `--polarity`: `auto`, `dark` or `light`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polarity: Option<String>,
    /// `--pick`: `unique` or `largest`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pick: Option<String>,
    /// `--scale`: millimetres per pixel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// `--image-di`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_di: Option<f64>,
    /// `--min-blob`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_blob: Option<f64>,
}

/// The parameters of `pushgrasp plan`, named after its flags (without the dashes, `-` as
/// `_`), in the same forms: `vertex_sigma: "rel:0.03"` is `--vertex-sigma rel:0.03`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlanParameters {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturbations: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rho: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angles: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_range: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dc: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub di: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper_width: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vertex_sigma: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub com_sigma: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weighting: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub invalid_shapes: Option<String>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub no_stable_flush: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<String>,
    /// `--policy`: the allocation policy (`fixed`, `prune`, ... as `plan --policy` takes it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub policy: Option<String>,
}

impl PlanParameters {
    /// The parameters as `plan` flags (`--rho 1.5 ...`), in a fixed order.
    pub fn to_flags(&self) -> Vec<String> {
        let mut flags = Vec::new();
        let mut push = |name: &str, value: Option<String>| {
            if let Some(v) = value {
                flags.push(format!("--{name}"));
                flags.push(v);
            }
        };
        push("perturbations", self.perturbations.map(|v| v.to_string()));
        push("rho", self.rho.map(|v| v.to_string()));
        push("angles", self.angles.map(|v| v.to_string()));
        push("angle-range", self.angle_range.map(|v| v.to_string()));
        push("dc", self.dc.map(|v| v.to_string()));
        push("di", self.di.map(|v| v.to_string()));
        push("mu", self.mu.map(|v| v.to_string()));
        push("gripper-width", self.gripper_width.clone());
        push("vertex-sigma", self.vertex_sigma.clone());
        push("com-sigma", self.com_sigma.clone());
        push("weighting", self.weighting.clone());
        push("seed", self.seed.map(|v| v.to_string()));
        push("invalid-shapes", self.invalid_shapes.clone());
        push("stop", self.stop.clone());
        push("policy", self.policy.clone());
        if self.no_stable_flush {
            flags.push("--no-stable-flush".to_string());
        }
        flags
    }
}

/// What the station answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum StationResponse {
    /// The plan: `result` is exactly the document `pushgrasp plan --json` prints.
    Planned {
        request_id: String,
        /// The `plan --json` document (see the README, "`plan --json`").
        result: serde_json::Value,
        /// The text `pushgrasp plan` prints for the same result.
        text: String,
        station: StationBlock,
    },
    /// The request was not planned. `code` is the exit code `plan` gives for the same
    /// failure (3 invalid input, 1 runtime failure, ...).
    Error {
        request_id: String,
        kind: ErrorKind,
        code: i32,
        message: String,
        /// For `busy`: when to try again.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        retry_after_ms: Option<u64>,
    },
    /// Answer to a cancel: whether the request was found (queued or running).
    Cancelled { request_id: String, found: bool },
    /// Answer to a status request.
    Status(StationStatus),
}

/// Why a request was not planned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// Not a request document (garbage bytes, unknown fields, wrong types).
    BadRequest,
    /// A bad part or parameter value: what `plan` rejects with exit code 3.
    InvalidInput,
    /// The queue is full: try again after `retry_after_ms`.
    Busy,
    /// Cancelled by the client, or by the station shutting down.
    Cancelled,
    /// The run failed (a stage died, a log could not be written).
    Failed,
    /// The station is shutting down and takes no more requests.
    ShuttingDown,
}

impl ErrorKind {
    /// The exit code of `plan` (and of `pushgrasp request`) for this kind.
    pub fn exit_code(self) -> i32 {
        match self {
            ErrorKind::BadRequest | ErrorKind::InvalidInput => 3,
            ErrorKind::Busy | ErrorKind::Failed | ErrorKind::ShuttingDown => 1,
            ErrorKind::Cancelled => 130,
        }
    }
}

/// The station's part of an answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StationBlock {
    /// The run that computed the result (for a cached answer: the run it was cached from).
    pub run_id: String,
    /// Milliseconds from arrival to the start of the run.
    pub queue_wait_ms: f64,
    /// Milliseconds from arrival to the answer.
    pub latency_ms: f64,
    /// Answered from the cache of repeated parts.
    pub cached: bool,
    /// Stopped by `deadline_ms`: `result` is the best so far, not the full run.
    pub deadline_hit: bool,
    /// The run directory, when the station records.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub run_dir: Option<String>,
}

/// What `pushgrasp station status` shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StationStatus {
    pub name: String,
    pub pid: u32,
    pub backend: String,
    pub workers: u32,
    pub uptime_s: f64,
    pub queued: usize,
    pub queue_capacity: usize,
    pub running: Option<String>,
    pub answered: u64,
    pub failed: u64,
    pub rejected_busy: u64,
    pub cache_hits: u64,
    pub cache_entries: usize,
    pub restarts: u64,
    /// The backend's stage processes: label (`contour`, `worker-1`, ...) and pid.
    #[serde(default)]
    pub processes: Vec<StageProcess>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub http: Option<String>,
    /// Why the station cannot serve requests (its stage processes hit their restart limit),
    /// if it cannot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
}

/// One stage process of the station.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StageProcess {
    pub name: String,
    pub pid: u32,
}

/// Why bytes are not a document of the station's schema.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum WireError {
    #[error("the document has {len} bytes, more than the {max} accepted")]
    TooLarge { len: usize, max: usize },
    #[error("not a station request: {0}")]
    Malformed(String),
}

/// A `plan --json` document (or a station answer's `result`) without what differs between
/// runs of the same request: timings, run id and directory, the thread count and the
/// station block. Two runs of one request, in any mode, give equal values.
pub fn comparable_result(mut document: serde_json::Value) -> serde_json::Value {
    if let Some(object) = document.as_object_mut() {
        for key in [
            "elapsed_s",
            "evaluations_per_second",
            "run_id",
            "run_dir",
            "station",
        ] {
            object.remove(key);
        }
        if let Some(params) = object.get_mut("params").and_then(|p| p.as_object_mut()) {
            params.remove("threads");
        }
    }
    document
}

/// Encodes a document as CBOR.
pub fn to_cbor<T: Serialize>(value: &T) -> Vec<u8> {
    let mut out = Vec::new();
    // Writing to a Vec cannot fail, and no document has maps with non-string keys.
    let result = ciborium::ser::into_writer(value, &mut out);
    debug_assert!(result.is_ok(), "{result:?}");
    out
}

/// Decodes a CBOR document; never panics on hostile bytes (nesting is bounded).
///
/// # Errors
/// [`WireError::TooLarge`] above [`MAX_DOCUMENT_BYTES`], [`WireError::Malformed`] otherwise.
pub fn from_cbor<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, WireError> {
    if bytes.len() > MAX_DOCUMENT_BYTES {
        return Err(WireError::TooLarge {
            len: bytes.len(),
            max: MAX_DOCUMENT_BYTES,
        });
    }
    pushgrasp_events::cbor::from_slice(bytes).map_err(WireError::Malformed)
}

/// The JSON Schema of [`REQUEST_SCHEMA`] or [`RESPONSE_SCHEMA`], as in `schemas/`.
pub fn schema_json(name: &str) -> Option<String> {
    let generator = schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    let (mut value, description) = match name {
        REQUEST_SCHEMA => (
            generator.into_root_schema_for::<StationRequest>(),
            "A request to a pushgrasp station (CBOR over iceoryx2, JSON over HTTP).",
        ),
        RESPONSE_SCHEMA => (
            generator.into_root_schema_for::<StationResponse>(),
            "A pushgrasp station's answer (CBOR over iceoryx2, JSON over HTTP).",
        ),
        _ => return None,
    };
    let object = value.as_object_mut()?;
    object.insert("title".into(), name.into());
    object.insert(
        "$id".into(),
        format!("https://pushgrasp.invalid/schemas/{name}.json").into(),
    );
    object.insert("description".into(), description.into());
    // A photo's bytes are a CBOR byte string over iceoryx2 and base64 text over
    // HTTP: the CBOR schemas' mapping (`contentEncoding`, no `type`) fits both.
    object
        .values_mut()
        .for_each(pushgrasp_events::untype_byte_fields);
    serde_json::to_string_pretty(&value).ok().map(|s| s + "\n")
}

/// Byte strings in CBOR, base64 text in JSON (and any other human-readable format).
mod bytes {
    use base64::Engine as _;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(bytes))
        } else {
            s.serialize_bytes(bytes)
        }
    }

    /// Accepts both forms in any self-describing format: serde buffers the fields of an
    /// internally tagged enum and then reports every format as human-readable, so the
    /// bytes of a CBOR request may arrive here either way.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string or base64 text")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Vec<u8>, E> {
                base64::engine::general_purpose::STANDARD
                    .decode(v.as_bytes())
                    .map_err(E::custom)
            }
            fn visit_bytes<E>(self, v: &[u8]) -> Result<Vec<u8>, E> {
                Ok(v.to_vec())
            }
            fn visit_byte_buf<E>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(v)
            }
        }
        d.deserialize_any(Visitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_call_survives_cbor_and_json_with_its_photo_bytes() {
        let call = StationRequest::Plan(Box::new(PlanCall {
            request_id: "r-1".into(),
            image: Some(PhotoInput {
                bytes: vec![0, 1, 2, 255],
                scale: Some(0.2),
                ..PhotoInput::default()
            }),
            params: PlanParameters {
                rho: Some(2.5),
                seed: Some(7),
                ..PlanParameters::default()
            },
            deadline_ms: Some(50),
            ..PlanCall::default()
        }));
        let bytes = to_cbor(&call);
        let back: StationRequest = from_cbor(&bytes).unwrap();
        assert_eq!(back, call);
        let raw: ciborium::Value = ciborium::de::from_reader(&bytes[..]).unwrap();
        let image = raw
            .as_map()
            .unwrap()
            .iter()
            .find(|(k, _)| k.as_text() == Some("image"));
        let photo = image.unwrap().1.as_map().unwrap();
        let (_, data) = photo
            .iter()
            .find(|(k, _)| k.as_text() == Some("bytes"))
            .unwrap();
        assert_eq!(
            data.as_bytes(),
            Some(&vec![0, 1, 2, 255]),
            "a CBOR byte string"
        );
        let json = serde_json::to_string(&call).unwrap();
        assert!(json.contains("\"bytes\":\"AAEC/w==\""), "{json}");
        let back: StationRequest = serde_json::from_str(&json).unwrap();
        assert_eq!(back, call);
    }

    #[test]
    fn garbage_and_unknown_fields_are_errors_not_panics() {
        for bytes in [&b""[..], b"\xff\xff\xff", b"hello", &[0xbf; 200][..]] {
            assert!(from_cbor::<StationRequest>(bytes).is_err(), "{bytes:?}");
        }
        let json = r#"{"type": "plan", "rho": 2}"#;
        let value: serde_json::Value = serde_json::from_str(json).unwrap();
        assert!(from_cbor::<StationRequest>(&to_cbor(&value)).is_err());
    }

    #[test]
    fn parameters_become_plan_flags() {
        let p = PlanParameters {
            rho: Some(0.1 + 0.2),
            stop: Some("window:20".into()),
            policy: Some("prune:delta=0.1".into()),
            no_stable_flush: true,
            ..PlanParameters::default()
        };
        assert_eq!(
            p.to_flags(),
            [
                "--rho",
                "0.30000000000000004",
                "--stop",
                "window:20",
                "--policy",
                "prune:delta=0.1",
                "--no-stable-flush"
            ]
        );
    }
}
