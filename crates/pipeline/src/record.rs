//! Recording: one MCAP file per stage, logging every message it receives and sends.
//!
//! Channels are `/<stage>/in/<event>` and `/<stage>/out/<event>` (CBOR, with
//! the event's JSON Schema from `schemas/`, without its indentation), plus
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

/// An embedded schema as the logs hold it: [`compact_json`] of the committed
/// file, made once per process. The files are indented for reading; without
/// the indentation they are about half the bytes, and every stage log
/// registers several (about 500 KB a run at first), which the MCAP writer
/// hashes twice, copies and repeats in the file's summary.
fn logged_schema(committed: &'static str) -> Arc<str> {
    static COMPACT: OnceLock<Mutex<HashMap<usize, Arc<str>>>> = OnceLock::new();
    // A `&'static str` is never freed, so its address names its content.
    let key = committed.as_ptr() as usize;
    let cache = COMPACT.get_or_init(Default::default);
    if let Some(text) = cache.lock().ok().and_then(|map| map.get(&key).cloned()) {
        return text;
    }
    let text: Arc<str> = compact_json(committed).into();
    if let Ok(mut map) = cache.lock() {
        map.insert(key, text.clone());
    }
    text
}

/// `json` without the whitespace between its tokens (the same JSON document).
/// Byte by byte: whitespace, quotes and backslashes are ASCII, and no byte of a
/// multi-byte UTF-8 character is.
pub fn compact_json(json: &str) -> String {
    let mut out = Vec::with_capacity(json.len());
    let (mut in_string, mut escaped) = (false, false);
    for &b in json.as_bytes() {
        if in_string {
            out.push(b);
            if escaped {
                escaped = false;
            } else if b == b'\\' {
                escaped = true;
            } else if b == b'"' {
                in_string = false;
            }
        } else if !matches!(b, b' ' | b'\t' | b'\n' | b'\r') {
            in_string = b == b'"';
            out.push(b);
        }
    }
    // Only ASCII bytes outside strings were dropped, so this is UTF-8.
    String::from_utf8(out).unwrap_or_else(|_| json.to_owned())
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
    channels: BTreeMap<(Direction, String), ChannelId>,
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
    /// Creates `dir/<run-id>/<stage>[-<instance>].mcap`.
    pub fn create(
        dir: &Path,
        info: &RunInfo,
        stage: Stage,
        instance: Option<u32>,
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
        let writer = LogWriter::create(dir, &log, &run_info_map(info, stage, instance), options)?;
        Ok(Recorder {
            writer,
            schemas: BTreeMap::new(),
            channels: BTreeMap::new(),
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
        let key = (direction, format!("{schema}:{record}"));
        if let Some(&c) = self.channels.get(&key) {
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
        self.channels.insert(key, c);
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
        let key = (Direction::Out, format!("json:{stream}"));
        let channel = match self.channels.get(&key) {
            Some(&c) => c,
            None => {
                let id = self
                    .writer
                    .add_schema(schema_name, logged_schema(schema).as_bytes())?;
                let c =
                    self.writer
                        .add_channel(stream, id, MessageEncoding::Json, &BTreeMap::new())?;
                self.channels.insert(key, c);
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
    fn a_logged_schema_is_the_committed_json_without_its_whitespace() {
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
            let parsed = |text: &str| serde_json::from_str::<serde_json::Value>(text).ok();
            assert!(parsed(committed).is_some(), "{name}");
            assert_eq!(parsed(&logged), parsed(committed), "{name}");
            assert!(logged.len() * 10 < committed.len() * 7, "{name}");
            assert!(!logged.contains('\n'), "{name}");
        }
        let tricky = "{ \"a b\" : [1, \"x\\\" \\\\\", {\"c\":\"\\t \"}] }";
        assert_eq!(
            compact_json(tricky),
            "{\"a b\":[1,\"x\\\" \\\\\",{\"c\":\"\\t \"}]}"
        );
    }
}
