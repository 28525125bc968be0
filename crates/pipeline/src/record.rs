//! Recording: one MCAP file per stage, logging every message it receives and sends.
//!
//! Channels are `/<stage>/in/<event>` and `/<stage>/out/<event>` (CBOR, with
//! the event's JSON Schema from `schemas/`, without its prose and indentation), plus
//! `/<stage>/rejected` (JSON) for bytes that did not decode. The file's
//! `run_info` metadata record holds the run's identity and every parameter.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use pushgrasp_events::{
    Header, MESSAGE_REF_SCHEMA, MessageRef, RunInfo, Stage, embedded_schema, received_by_reference,
};
use pushgrasp_log::{
    ChannelId, Compression, LogWriter, MessageEncoding, SchemaId, StageLog, WriterOptions,
};

/// Which way a logged message went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Direction {
    In,
    Out,
}

impl Direction {
    pub fn name(self) -> &'static str {
        match self {
            Direction::In => "in",
            Direction::Out => "out",
        }
    }
}

/// The stream name of an event schema: `pushgrasp.EvalResult` -> `eval_result`.
pub fn stream_name(schema: &str) -> String {
    let short = schema.strip_prefix("pushgrasp.").unwrap_or(schema);
    let mut out = String::new();
    for (i, c) in short.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

const REJECTED_SCHEMA: &[u8] = br#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "pushgrasp.Rejected",
  "description": "Bytes a stage received that are not a pipeline message; logged and ignored.",
  "type": "object",
  "properties": {
    "error": { "type": "string" },
    "length": { "type": "integer", "minimum": 0 },
    "head_hex": { "type": "string", "description": "The first bytes, hex-encoded." }
  },
  "required": ["error", "length", "head_hex"]
}
"#;

/// An embedded schema as the logs hold it: the committed file without its
/// annotations ([`ANNOTATIONS`]) and without indentation, made once per
/// process. Every stage log registers several schemas, which the MCAP writer
/// hashes twice, copies and repeats in the file's summary: the committed
/// files would be about 500 KB a run, compacted about 225 KB, without their
/// prose about 115 KB. What validates a message is all kept; the prose is in
/// `schemas/`, which each channel's `schema_path` names.
fn logged_schema(committed: &'static str) -> Arc<str> {
    static LOGGED: OnceLock<Mutex<HashMap<usize, Arc<str>>>> = OnceLock::new();
    // A `&'static str` is never freed, so its address names its content.
    let key = committed.as_ptr() as usize;
    let cache = LOGGED.get_or_init(Default::default);
    if let Some(text) = cache.lock().ok().and_then(|map| map.get(&key).cloned()) {
        return text;
    }
    let text: Arc<str> = match serde_json::from_str::<serde_json::Value>(committed) {
        Ok(mut schema) => {
            strip_annotations(&mut schema);
            schema.to_string().into()
        }
        // Not JSON: the log writer refuses it with its own error.
        Err(_) => committed.into(),
    };
    if let Ok(mut map) = cache.lock() {
        map.insert(key, text.clone());
    }
    text
}

/// JSON Schema keywords that only document (annotations: no effect on which
/// instances validate).
const ANNOTATIONS: &[&str] = &["description", "title", "$comment", "examples"];

/// Removes the [`ANNOTATIONS`] from `schema` and every schema inside it. The
/// keys of `properties`, `patternProperties`, `dependentSchemas`, `$defs` and
/// `definitions` are names, not keywords: a property called `description` stays.
pub fn strip_annotations(schema: &mut serde_json::Value) {
    const NAMED: &[&str] = &[
        "properties",
        "patternProperties",
        "dependentSchemas",
        "$defs",
        "definitions",
    ];
    match schema {
        serde_json::Value::Object(map) => {
            map.retain(|key, _| !ANNOTATIONS.contains(&key.as_str()));
            for (key, value) in map.iter_mut() {
                match value {
                    serde_json::Value::Object(named) if NAMED.contains(&key.as_str()) => {
                        named.values_mut().for_each(strip_annotations);
                    }
                    // `enum` and `const` hold instances, which are not schemas.
                    _ if key == "enum" || key == "const" => {}
                    _ => strip_annotations(value),
                }
            }
        }
        serde_json::Value::Array(items) => items.iter_mut().for_each(strip_annotations),
        _ => {}
    }
}

/// The `run_info` metadata map of a run.
pub fn run_info_map(
    info: &RunInfo,
    stage: Stage,
    instance: Option<u32>,
) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    map.insert("run_id".into(), info.run_id.clone());
    map.insert("pushgrasp_version".into(), info.pushgrasp_version.clone());
    map.insert("git_commit".into(), info.git_commit.clone());
    map.insert(
        "command_line".into(),
        serde_json::to_string(&info.command_line).unwrap_or_default(),
    );
    map.insert("mode".into(), info.mode.clone());
    map.insert("workers".into(), info.workers.to_string());
    map.insert("seed".into(), info.seed.to_string());
    map.insert(
        "params".into(),
        serde_json::to_string(&info.params).unwrap_or_default(),
    );
    map.insert("started_unix_ns".into(), info.started_unix_ns.to_string());
    map.insert("stage".into(), stage.name().into());
    if let Some(i) = instance {
        map.insert("instance".into(), i.to_string());
    }
    map
}

/// Writes one stage's MCAP file.
pub struct Recorder {
    writer: LogWriter,
    schemas: BTreeMap<String, SchemaId>,
    /// Registered channels: (direction, message schema, record schema). A handful per
    /// stage, looked up for every message, so a list (a `format!`ted map key cost more
    /// than the lookup).
    channels: Vec<(Direction, String, String, ChannelId)>,
    /// Registered JSON channels by stream.
    json_channels: Vec<(String, ChannelId)>,
    rejected: Option<ChannelId>,
    /// The stage and the run's protocol, which say what this log holds by reference
    /// ([`received_by_reference`]).
    stage: Stage,
    protocol: u32,
}

impl std::fmt::Debug for Recorder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.writer.path())
            .finish()
    }
}

impl Recorder {
    /// Creates `dir/<run-id>/<stage>[-<instance>].mcap`, written on the
    /// caller's thread: what a flush writes is in the file even if the
    /// process is killed right after.
    pub fn create(
        dir: &Path,
        info: &RunInfo,
        stage: Stage,
        instance: Option<u32>,
    ) -> Result<Recorder, pushgrasp_log::Error> {
        Self::create_with(dir, info, stage, instance, false)
    }

    /// [`Recorder::create`] for a worker of an in-process run: its log's
    /// bytes are written by the process's write-behind thread
    /// ([`WriterOptions::write_behind`]), so that the thread evaluating
    /// grasps does not also copy its results into the page cache, and
    /// [`Recorder::finish`] returns once they are all in the file. A process
    /// killed mid-run loses what is still queued, as well as the run itself,
    /// whose every stage is in that process.
    pub fn create_behind(
        dir: &Path,
        info: &RunInfo,
        stage: Stage,
        instance: Option<u32>,
    ) -> Result<Recorder, pushgrasp_log::Error> {
        Self::create_with(dir, info, stage, instance, true)
    }

    fn create_with(
        dir: &Path,
        info: &RunInfo,
        stage: Stage,
        instance: Option<u32>,
        write_behind: bool,
    ) -> Result<Recorder, pushgrasp_log::Error> {
        let instance_name = instance.map(|i| i.to_string());
        let log = StageLog::new(&info.run_id, stage.name(), instance_name.as_deref())?;
        let mut options = WriterOptions::default();
        // Uncompressed chunks. A run's logs hold about ten times the bytes of
        // the zstd files, but compressing them (even at zstd level 1) was the
        // largest part of what recording cost an in-process run: at rho 20,
        // |Phi| 9, N = 100 about 43 M of the 79 M extra instructions, and
        // 17 of the 43 points of `bench --pipeline`'s overhead (lz4: 6 points
        // less). Every chunk still carries its CRC, so damage is still found.
        options.compression = Compression::None;
        // Flushed chunks survive a killed process (they are in the page cache);
        // fsync only adds power-loss safety, at several milliseconds per file.
        options.sync_interval = None;
        options.write_behind = write_behind;
        let writer = LogWriter::create(dir, &log, &run_info_map(info, stage, instance), options)?;
        Ok(Recorder {
            writer,
            schemas: BTreeMap::new(),
            channels: Vec::new(),
            json_channels: Vec::new(),
            rejected: None,
            stage,
            protocol: info.protocol,
        })
    }

    /// The file being written.
    pub fn path(&self) -> PathBuf {
        self.writer.path().to_path_buf()
    }

    /// Logs an encoded message of schema `schema`.
    pub fn log(
        &mut self,
        direction: Direction,
        schema: &str,
        bytes: &[u8],
    ) -> Result<(), pushgrasp_log::Error> {
        let channel = self.channel(direction, schema, schema)?;
        self.writer.write(channel, bytes)?;
        Ok(())
    }

    /// Logs a received message whose header is `header` and encoding `bytes`: in full, or
    /// (an object model or a plan result, from protocol 3 on, see [`received_by_reference`])
    /// as a reference to the copy its sender logged, on the same channel name with the
    /// `pushgrasp.MessageRef` schema.
    pub fn log_received(
        &mut self,
        header: &Header,
        bytes: &[u8],
    ) -> Result<(), pushgrasp_log::Error> {
        let schema = header.schema.as_str();
        if !received_by_reference(self.stage, schema, self.protocol) {
            return self.log(Direction::In, schema, bytes);
        }
        let channel = self.channel(Direction::In, schema, MESSAGE_REF_SCHEMA)?;
        let record = MessageRef::to_message(header, bytes).encode();
        self.writer.write(channel, &record)?;
        Ok(())
    }

    /// The channel of `direction` for messages of schema `schema`, logged as records of
    /// schema `record` (the message's own, or the reference's); registered on first use.
    fn channel(
        &mut self,
        direction: Direction,
        schema: &str,
        record: &str,
    ) -> Result<ChannelId, pushgrasp_log::Error> {
        let known = self
            .channels
            .iter()
            .find(|(d, s, r, _)| *d == direction && s == schema && r == record);
        if let Some(&(.., c)) = known {
            return Ok(c);
        }
        let schema_id = match self.schemas.get(record) {
            Some(&s) => s,
            None => {
                let text = logged_schema(embedded_schema(record).unwrap_or("{}"));
                let id = self.writer.add_schema(record, text.as_bytes())?;
                self.schemas.insert(record.to_string(), id);
                id
            }
        };
        let stream = format!("{}/{}", direction.name(), stream_name(schema));
        let mut metadata = BTreeMap::from([
            ("schema_path".to_string(), format!("schemas/{record}.json")),
            ("direction".to_string(), direction.name().to_string()),
        ]);
        if record != schema {
            metadata.insert("refers_to".to_string(), schema.to_string());
        }
        let c = self
            .writer
            .add_channel(&stream, schema_id, MessageEncoding::Cbor, &metadata)?;
        self.channels
            .push((direction, schema.to_string(), record.to_string(), c));
        Ok(c)
    }

    /// Logs bytes that did not decode.
    pub fn log_rejected(&mut self, bytes: &[u8], error: &str) -> Result<(), pushgrasp_log::Error> {
        let channel = match self.rejected {
            Some(c) => c,
            None => {
                let schema = self
                    .writer
                    .add_schema("pushgrasp.Rejected", REJECTED_SCHEMA)?;
                let c = self.writer.add_channel(
                    "rejected",
                    schema,
                    MessageEncoding::Json,
                    &BTreeMap::new(),
                )?;
                self.rejected = Some(c);
                c
            }
        };
        let head: String = bytes.iter().take(32).map(|b| format!("{b:02x}")).collect();
        let json = serde_json::json!({ "error": error, "length": bytes.len(), "head_hex": head });
        self.writer.write(channel, json.to_string().as_bytes())?;
        Ok(())
    }

    /// Writes an extra JSON channel (e.g. a Foxglove scene) with its JSON Schema.
    pub fn log_json(
        &mut self,
        stream: &str,
        schema_name: &str,
        schema: &'static str,
        json: &[u8],
    ) -> Result<(), pushgrasp_log::Error> {
        let known = self.json_channels.iter().find(|(s, _)| s == stream);
        let channel = match known {
            Some(&(_, c)) => c,
            None => {
                let id = self
                    .writer
                    .add_schema(schema_name, logged_schema(schema).as_bytes())?;
                let c =
                    self.writer
                        .add_channel(stream, id, MessageEncoding::Json, &BTreeMap::new())?;
                self.json_channels.push((stream.to_string(), c));
                c
            }
        };
        self.writer.write(channel, json)?;
        Ok(())
    }

    /// Ends the current chunk (at the end of a batch).
    pub fn flush(&mut self) -> Result<(), pushgrasp_log::Error> {
        self.writer.flush()
    }

    /// Flushes if the flush interval has passed.
    pub fn maybe_flush(&mut self) -> Result<(), pushgrasp_log::Error> {
        self.writer.maybe_flush().map(|_| ())
    }

    /// Finishes the file (summary, index, end magic).
    pub fn finish(self) -> Result<PathBuf, pushgrasp_log::Error> {
        self.writer.finish().map(|s| s.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_logged_schema_is_the_committed_one_without_prose_or_whitespace() {
        let mut names: Vec<&str> = crate::routing::TABLE
            .iter()
            .map(|(name, _)| *name)
            .collect();
        names.sort_unstable();
        names.dedup();
        assert!(names.len() > 10, "{names:?}");
        for name in names {
            let committed = embedded_schema(name).unwrap_or_default();
            let logged = logged_schema(committed);
            let mut expected: serde_json::Value = serde_json::from_str(committed).unwrap();
            strip_annotations(&mut expected);
            let parsed: serde_json::Value = serde_json::from_str(&logged).unwrap();
            assert_eq!(parsed, expected, "{name}");
            assert!(logged.len() * 2 < committed.len(), "{name}");
            assert!(!logged.contains('\n'), "{name}");
            assert!(!logged.contains("\"description\""), "{name}");
        }
    }

    #[test]
    fn annotations_go_and_properties_named_like_them_stay() {
        let mut schema = serde_json::json!({
            "title": "T", "description": "d", "$comment": "c",
            "type": "object",
            "properties": {
                "description": { "type": "string", "description": "a field called description" },
                "title": { "enum": [{ "description": "an instance, not a schema" }] }
            },
            "$defs": { "examples": { "type": "integer", "examples": [1, 2] } },
            "items": [{ "description": "x", "minimum": 0 }]
        });
        strip_annotations(&mut schema);
        assert_eq!(
            schema,
            serde_json::json!({
                "type": "object",
                "properties": {
                    "description": { "type": "string" },
                    "title": { "enum": [{ "description": "an instance, not a schema" }] }
                },
                "$defs": { "examples": { "type": "integer" } },
                "items": [{ "minimum": 0 }]
            })
        );
    }
}
