//! Shared helpers of the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use ciborium::Value;
use pushgrasp_log::{ChannelId, LogMessage, LogWriter, MessageEncoding, Stamp, WriterOptions};

pub const RESULT_SCHEMA: &[u8] = br#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "pushgrasp.EvalResult",
  "type": "object",
  "description":	"bytes kept exactly: tab before, escapes \u00e9 \\ \""
}
"#;
pub const MODEL_SCHEMA: &[u8] = br#"{"title":"pushgrasp.ObjectModel","type":"object"}"#;
pub const VIZ_SCHEMA: &[u8] = br#"{"title":"foxglove.SceneUpdate","type":"object"}"#;

pub fn run_info() -> BTreeMap<String, String> {
    [
        ("run_id", "run-test"),
        ("pushgrasp_version", "0.1.0"),
        ("git_commit", "0123abcd"),
        ("param.n_perturbations", "500"),
        ("seed", "42"),
        ("command_line", "pushgrasp plan --seed 42 object.json"),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_owned(), v.to_owned()))
    .collect()
}

/// A deterministic CBOR document of about `size` bytes, unique per (channel, index).
/// Half the bulk is pseudo-random floats (incompressible), half repeated structure.
pub fn payload(channel: usize, index: usize, size: usize) -> Vec<u8> {
    let mut state = (channel as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ index as u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let floats = (size / 2) / 9;
    let bits = size / 2;
    let value = Value::Map(vec![
        (Value::Text("k".into()), Value::Integer(index.into())),
        (
            Value::Text("channel".into()),
            Value::Integer(channel.into()),
        ),
        (
            Value::Text("success".into()),
            Value::Bytes((0..bits).map(|i| (i % 7 == 0) as u8).collect()),
        ),
        (
            Value::Text("contacts".into()),
            Value::Array(
                (0..floats)
                    .map(|_| Value::Float((next() >> 11) as f64 / (1u64 << 53) as f64))
                    .collect(),
            ),
        ),
    ]);
    let mut out = Vec::new();
    ciborium::into_writer(&value, &mut out).unwrap();
    out
}

/// What a test wrote: the message as it should read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Written {
    pub topic: String,
    pub stamp: Stamp,
    pub data: Vec<u8>,
}

pub fn assert_same(read: &[LogMessage], written: &[Written]) {
    assert_eq!(read.len(), written.len(), "message count");
    for (i, (r, w)) in read.iter().zip(written).enumerate() {
        assert_eq!(&*r.topic, w.topic, "topic of message {i}");
        assert_eq!(r.sequence, w.stamp.sequence, "sequence of message {i}");
        assert_eq!(r.log_time, w.stamp.log_time, "log_time of message {i}");
        assert_eq!(
            r.publish_time, w.stamp.publish_time,
            "publish_time of message {i}"
        );
        assert_eq!(r.data, w.data, "data of message {i}");
    }
}

/// Options for tests that control flushing themselves.
pub fn manual_flush_options(chunk_size: u64) -> WriterOptions {
    let mut o = WriterOptions::default();
    o.chunk_size = chunk_size;
    o.flush_interval = Duration::from_secs(3600);
    o.sync_interval = None;
    o
}

/// A worker-like writer with three channels: results (cbor), in/model (cbor), viz (json).
pub struct Fixture {
    pub writer: LogWriter,
    pub channels: Vec<(ChannelId, String)>,
    pub written: Vec<Written>,
}

impl Fixture {
    pub fn new(path: &Path, options: WriterOptions) -> Self {
        let mut writer = LogWriter::create_at(path, "worker", &run_info(), options).unwrap();
        let result = writer
            .add_schema("pushgrasp.EvalResult", RESULT_SCHEMA)
            .unwrap();
        let model = writer
            .add_schema("pushgrasp.ObjectModel", MODEL_SCHEMA)
            .unwrap();
        let viz = writer
            .add_schema("foxglove.SceneUpdate", VIZ_SCHEMA)
            .unwrap();
        let md = BTreeMap::from([(
            "schema_path".to_owned(),
            "schemas/eval_result.json".to_owned(),
        )]);
        let c_result = writer
            .add_channel("results", result, MessageEncoding::Cbor, &md)
            .unwrap();
        let c_model = writer
            .add_channel("in/model", model, MessageEncoding::Cbor, &BTreeMap::new())
            .unwrap();
        let c_viz = writer
            .add_channel("viz", viz, MessageEncoding::Json, &BTreeMap::new())
            .unwrap();
        Self {
            writer,
            channels: vec![
                (c_result, "/worker/results".into()),
                (c_model, "/worker/in/model".into()),
                (c_viz, "/worker/viz".into()),
            ],
            written: Vec::new(),
        }
    }

    /// Writes message number `i`: channel `i % 3`, CBOR or JSON of about `size` bytes.
    pub fn write(&mut self, i: usize, size: usize) {
        let ch = i % 3;
        let (id, topic) = self.channels[ch].clone();
        let data = if ch == 2 {
            format!(
                r#"{{"entities":[],"i":{i},"pad":"{}"}}"#,
                "x".repeat(size / 4)
            )
            .into_bytes()
        } else {
            payload(ch, i, size)
        };
        let stamp = if i % 5 == 4 {
            self.writer
                .write_with_publish_time(id, 1_000 + i as u64, &data)
                .unwrap()
        } else {
            self.writer.write(id, &data).unwrap()
        };
        self.written.push(Written { topic, stamp, data });
    }
}
