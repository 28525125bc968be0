//! Writing a JSON-encoded copy of logs, for viewers that do not decode CBOR
//! (Foxglove reads `json`, `protobuf`, `flatbuffer`, `ros1` and `cdr`).
//!
//! Two pieces, both generic (no event types): [`json_form_schema`] turns the
//! JSON Schema of a CBOR channel into the schema of its JSON form, and
//! [`JsonLogWriter`] writes an MCAP file whose messages keep the times they
//! were logged with. Messages themselves are converted by [`cbor_bytes_to_json`]
//! (bytes become base64 strings).
//!
//! [`cbor_bytes_to_json`]: crate::cbor_bytes_to_json

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use serde_json::Value as Json;

use crate::error::{Error, Result, io_err};
use crate::writer::{Compression, SCHEMA_ENCODING, default_library, mcap_options};

/// The schema of a CBOR channel's messages as they read in JSON: every field
/// marked `contentEncoding: base64` (a byte string in CBOR, which our CBOR
/// schemas leave untyped) gets `type: string`. Schemas that already type it
/// are unchanged. `None` if `schema` is not JSON.
///
/// ```
/// let cbor = br#"{"properties":{"b":{"contentEncoding":"base64"}}}"#;
/// let json: serde_json::Value =
///     serde_json::from_slice(&pushgrasp_log::json_form_schema(cbor).unwrap()).unwrap();
/// assert_eq!(json["properties"]["b"]["type"], "string");
/// ```
pub fn json_form_schema(schema: &[u8]) -> Option<Vec<u8>> {
    let mut value: Json = serde_json::from_slice(schema).ok()?;
    type_byte_fields(&mut value);
    serde_json::to_vec(&value).ok()
}

fn type_byte_fields(value: &mut Json) {
    match value {
        Json::Object(map) => {
            if map.get("contentEncoding").and_then(Json::as_str) == Some("base64")
                && !map.contains_key("type")
            {
                map.insert("type".into(), Json::String("string".into()));
            }
            map.values_mut().for_each(type_byte_fields);
        }
        Json::Array(items) => items.iter_mut().for_each(type_byte_fields),
        _ => {}
    }
}

/// An MCAP file of JSON-encoded channels whose messages are written with the
/// caller's times (a copy of logs keeps their log times). zstd chunks;
/// sequences count per channel from 1. The file is created or truncated.
///
/// ```
/// use std::collections::BTreeMap;
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("view.mcap");
/// let mut w = pushgrasp_log::JsonLogWriter::create(&path)?;
/// let s = w.add_schema("demo.Point", br#"{"type":"object"}"#)?;
/// let c = w.add_channel("/demo/point", s, &BTreeMap::new())?;
/// w.write(c, 1_000, br#"{"x":1}"#)?;
/// w.finish()?;
/// let log = pushgrasp_log::read(&path)?;
/// assert_eq!(log.messages[0].message_encoding.as_ref(), "json");
/// assert_eq!(log.messages[0].log_time, 1_000);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct JsonLogWriter {
    path: PathBuf,
    inner: mcap::Writer<BufWriter<File>>,
    schemas: BTreeMap<(String, Vec<u8>), u16>,
    sequences: BTreeMap<u16, u32>,
}

impl JsonLogWriter {
    /// Creates (or truncates) the file at `path`.
    pub fn create(path: &Path) -> Result<JsonLogWriter> {
        let file = File::create(path).map_err(io_err(path))?;
        let inner = mcap_options(
            Compression::Zstd,
            0,
            1 << 20,
            default_library(),
            String::new(),
        )
        .create(BufWriter::new(file))?;
        Ok(JsonLogWriter {
            path: path.to_path_buf(),
            inner,
            schemas: BTreeMap::new(),
            sequences: BTreeMap::new(),
        })
    }

    /// A metadata record.
    pub fn write_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        self.inner.write_metadata(&Metadata {
            name: name.to_owned(),
            metadata: map.clone(),
        })?;
        Ok(())
    }

    /// Registers a JSON Schema (encoding `jsonschema`); the same name and bytes
    /// again give the same id.
    pub fn add_schema(&mut self, name: &str, schema: &[u8]) -> Result<u16> {
        if name.is_empty() {
            return Err(Error::InvalidSchema {
                name: name.to_owned(),
                reason: "the schema name is empty".into(),
            });
        }
        crate::writer::check_json_schema(name, schema)?;
        let key = (name.to_owned(), schema.to_vec());
        if let Some(&id) = self.schemas.get(&key) {
            return Ok(id);
        }
        let id = self.inner.add_schema(name, SCHEMA_ENCODING, schema)?;
        self.schemas.insert(key, id);
        Ok(id)
    }

    /// Registers a channel with message encoding `json`.
    pub fn add_channel(
        &mut self,
        topic: &str,
        schema: u16,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        Ok(self.inner.add_channel(schema, topic, "json", metadata)?)
    }

    /// Writes one message with log time and publish time `time_ns`.
    pub fn write(&mut self, channel: u16, time_ns: u64, data: &[u8]) -> Result<()> {
        let sequence = self.sequences.entry(channel).or_insert(0);
        *sequence += 1;
        self.inner.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: *sequence,
                log_time: time_ns,
                publish_time: time_ns,
            },
            data,
        )?;
        Ok(())
    }

    /// Writes the summary and flushes the file to disk.
    pub fn finish(mut self) -> Result<PathBuf> {
        self.inner.finish()?;
        let file = self
            .inner
            .into_inner()
            .into_inner()
            .map_err(|e| Error::Io {
                path: self.path.clone(),
                source: e.into_error(),
            })?;
        let mut file = file;
        file.flush().map_err(io_err(&self.path))?;
        file.sync_all().map_err(io_err(&self.path))?;
        Ok(self.path)
    }
}
