//! The per-stage MCAP writer.

use std::collections::{BTreeMap, HashMap};
use std::fs::{File, OpenOptions};
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mcap::records::{MessageHeader, Metadata};

use crate::error::{Error, Result, io_err};
use crate::naming::{self, StageLog};

/// Name of the metadata record every file starts with.
pub const RUN_INFO: &str = "run_info";

/// Schema encoding of every schema this writer registers.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Compression {
    /// zstd at its default level, single-threaded (the default).
    #[default]
    Zstd,
    /// lz4: faster, compresses less.
    Lz4,
    /// No compression.
    None,
}

/// Message encoding of a channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum MessageEncoding {
    /// CBOR documents (`cbor`): every pipeline event.
    Cbor,
    /// UTF-8 JSON documents (`json`): e.g. a Foxglove visualisation channel.
    Json,
}

impl MessageEncoding {
    /// The MCAP message-encoding string (`"cbor"` or `"json"`).
    pub fn as_str(self) -> &'static str {
        match self {
            MessageEncoding::Cbor => "cbor",
            MessageEncoding::Json => "json",
        }
    }
}

/// Options of a [`LogWriter`]. Start from [`WriterOptions::default`] and change fields.
///
/// ```
/// use std::time::Duration;
/// use pushgrasp_log::{Compression, WriterOptions};
///
/// let mut options = WriterOptions::default();
/// options.compression = Compression::Lz4;
/// options.sync_interval = None; // no fsync
/// assert_eq!(options.flush_interval, Duration::from_secs(1));
/// ```
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct WriterOptions {
    /// Chunk compression (default zstd; always with `compression_threads(0)`).
    pub compression: Compression,
    /// Compression level; 0 (the default) is the codec's default (zstd 3). zstd level 1 is
    /// markedly cheaper per message for a little less compression.
    pub compression_level: u32,
    /// Target uncompressed chunk size in bytes (default 256 KiB). A chunk closes when a
    /// message is written after the chunk has passed this size, or on a flush.
    pub chunk_size: u64,
    /// A write or [`LogWriter::maybe_flush`] flushes when at least this long has passed since
    /// the last flush (default 1 s).
    pub flush_interval: Duration,
    /// After a flush, `sync_data()` the file when at least this long has passed since the last
    /// sync (default `Some(1 s)`; `None` never syncs before `finish`). Costs one fsync (a few
    /// ms) per interval at most; protects flushed data against power loss, not just crashes.
    pub sync_interval: Option<Duration>,
    /// Hand the file's bytes to the process's write-behind thread instead of
    /// writing them on the caller's thread (default `false`). A flush, and a
    /// chunk a write closes, then only queue the bytes, and
    /// [`LogWriter::finish`] waits until the file holds all of them; a failed
    /// write is reported by the next flush or by `finish`. What is queued is
    /// lost if the process dies, so stage processes, whose logs must survive
    /// their own crash, write directly. Without the thread (it could not be
    /// started) the writer writes directly.
    pub write_behind: bool,
    /// Header `library` string; default `pushgrasp-log/<version> mcap-rust/<version>`.
    pub library: Option<String>,
    /// Header `profile` string (default empty: no well-known profile).
    pub profile: String,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            compression_level: 0,
            chunk_size: 256 * 1024,
            flush_interval: Duration::from_secs(1),
            sync_interval: Some(Duration::from_secs(1)),
            write_behind: false,
            library: None,
            profile: String::new(),
        }
    }
}

/// The default header `library` string of files written by this crate.
pub fn default_library() -> String {
    format!(
        "pushgrasp-log/{} {}",
        env!("CARGO_PKG_VERSION"),
        mcap::LIBRARY_IDENTIFIER
    )
}

pub(crate) fn mcap_options(
    compression: Compression,
    compression_level: u32,
    chunk_size: u64,
    library: String,
    profile: String,
) -> mcap::WriteOptions {
    let compression = match compression {
        Compression::Zstd => Some(mcap::Compression::Zstd),
        Compression::Lz4 => Some(mcap::Compression::Lz4),
        Compression::None => None,
    };
    // `WriteOptions::new()` counts the physical CPUs for its default zstd worker count,
    // reading and parsing /proc/cpuinfo: about 30 us of system time and 60 k
    // instructions for every file, six times a run. So it is asked once per process.
    static BASE: std::sync::OnceLock<mcap::WriteOptions> = std::sync::OnceLock::new();
    BASE.get_or_init(mcap::WriteOptions::new)
        .clone()
        // Chunks are built in one buffer reused from chunk to chunk and written
        // whole, instead of being written as they grow and then patched (a seek
        // back to the chunk header and forward again, each a flush and a system
        // call through a `BufWriter`). The bytes of the file are the same.
        // `LogWriter` turns this off: its `FileSink` seeks in memory.
        .disable_seeking(true)
        .compression(compression)
        // The default is one zstd worker per physical CPU: on our 2-core machines that halves
        // throughput on compressible data and competes with the pipeline.
        .compression_threads(0)
        .compression_level(compression_level)
        .chunk_size(Some(chunk_size.max(1)))
        .library(library)
        .profile(profile)
}

/// A file written through one in-memory buffer that the mcap writer can seek
/// in. mcap writes each chunk after a placeholder header and then seeks back
/// to patch it; inside the buffer that is a cursor move, not a system call.
/// Before, mcap built each chunk in a buffer of its own (`disable_seeking`),
/// grown by doubling from empty in every file and then copied into a
/// `BufWriter`: that growth was about a fifth of a recorded run's page
/// faults. The buffer comes from [`BUFFER_POOL`], so a process that writes
/// many runs (the bench, the station) reuses its pages.
///
/// Bytes reach the file on [`flush`](Write::flush) (mcap flushes after every
/// chunk it closes on our flush), when the buffer passes `limit`, and when the
/// sink is dropped (as a `BufWriter` does); a patch of bytes already in the
/// file is written in place (`pwrite`). With a [`write_behind::Target`],
/// each of those writes is queued for the write-behind thread instead, in
/// order.
struct FileSink {
    /// `None` only once [`into_file`](Self::into_file) has taken it.
    file: Option<File>,
    /// Where queued writes go, when the write-behind thread writes this file.
    behind: Option<std::sync::Arc<write_behind::Target>>,
    /// Bytes from file offset `flushed` on, not yet in the file.
    buffer: Vec<u8>,
    flushed: u64,
    /// The position the next write goes to (at most the end of the data).
    cursor: u64,
    limit: usize,
}

/// Buffers of finished [`FileSink`]s, at most [`POOLED_BUFFERS`] of them.
static BUFFER_POOL: std::sync::Mutex<Vec<Vec<u8>>> = std::sync::Mutex::new(Vec::new());
/// Enough for the stage logs of a few runs at once; each buffer is about one chunk.
const POOLED_BUFFERS: usize = 16;

impl FileSink {
    /// A sink writing at `file`'s current position; `chunk_size` sizes the buffer. With
    /// `write_behind` (and a write-behind thread) the bytes are written by that thread.
    fn new(mut file: File, chunk_size: u64, write_behind: bool) -> std::io::Result<FileSink> {
        let flushed = file.stream_position()?;
        // A chunk closes once it passes `chunk_size`, so its last message may take it past.
        // Reserved up front only up to 16 MiB: a larger chunk size grows the buffer as usual.
        let chunk_size = chunk_size.min(16 << 20) as usize;
        let capacity = (chunk_size + chunk_size / 4).max(64 * 1024);
        let mut buffer = BUFFER_POOL
            .lock()
            .ok()
            .and_then(|mut pool| pool.pop())
            .unwrap_or_default();
        buffer.clear();
        buffer.reserve(capacity);
        let behind = match write_behind {
            true => write_behind::Target::new(&file)?,
            false => None,
        };
        Ok(FileSink {
            file: Some(file),
            behind,
            buffer,
            flushed,
            cursor: flushed,
            limit: capacity.saturating_mul(4),
        })
    }

    fn end(&self) -> u64 {
        self.flushed + self.buffer.len() as u64
    }

    /// Writes the buffer to the file (the file's own position is always `flushed`),
    /// or queues a copy of it.
    fn write_buffer(&mut self) -> std::io::Result<()> {
        if !self.buffer.is_empty() {
            match &self.behind {
                Some(target) => target.write(self.flushed, self.buffer.clone())?,
                None => {
                    let file = self.file.as_mut().ok_or_else(closed)?;
                    file.write_all(&self.buffer)?;
                }
            }
            self.flushed += self.buffer.len() as u64;
            self.buffer.clear();
        }
        Ok(())
    }

    /// Flushes the buffer and returns the file, once it holds every byte written.
    fn into_file(mut self) -> std::io::Result<File> {
        self.write_buffer()?;
        if let Some(target) = &self.behind {
            target.wait()?;
        }
        self.file.take().ok_or_else(closed)
    }
}

fn closed() -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::NotConnected, "the log file is closed")
}

impl Drop for FileSink {
    fn drop(&mut self) {
        // Best effort, as `BufWriter`'s drop: a writer dropped without `finish` keeps
        // what it wrote (after `into_file` the buffer is empty and nothing is queued).
        // Errors have nowhere to go.
        if self.file.is_some() {
            let _ = self.write_buffer();
            if let Some(target) = &self.behind {
                let _ = target.wait();
            }
        }
        let buffer = std::mem::take(&mut self.buffer);
        if let Ok(mut pool) = BUFFER_POOL.lock()
            && pool.len() < POOLED_BUFFERS
        {
            pool.push(buffer);
        }
    }
}

impl Write for FileSink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let end = self.end();
        if self.cursor == end {
            if self.buffer.len() >= self.limit {
                self.write_buffer()?;
            }
            self.buffer.extend_from_slice(buf);
        } else if self.cursor >= self.flushed {
            // A patch inside the buffer, possibly running past its end.
            let at = (self.cursor - self.flushed) as usize;
            let inside = buf.len().min(self.buffer.len() - at);
            self.buffer[at..at + inside].copy_from_slice(&buf[..inside]);
            self.buffer.extend_from_slice(&buf[inside..]);
        } else {
            // A patch of bytes already in the file (or queued for it): written in place,
            // without moving the file's position. At most up to the buffer's start, so
            // the buffer stays ahead. A queued patch follows the bytes it patches.
            use std::os::unix::fs::FileExt;
            let n = buf.len().min((self.flushed - self.cursor) as usize);
            match &self.behind {
                Some(target) => target.write(self.cursor, buf[..n].to_vec())?,
                None => {
                    let file = self.file.as_ref().ok_or_else(closed)?;
                    file.write_all_at(&buf[..n], self.cursor)?;
                }
            }
            self.cursor += n as u64;
            return Ok(n);
        }
        self.cursor += buf.len() as u64;
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.write_buffer()
    }
}

/// The process's write-behind thread ([`WriterOptions::write_behind`]): one
/// thread, started on first use, writes every queued buffer with `pwrite` at
/// its offset, in the order queued. One queue for every file keeps each file's
/// writes in order (a patch after the bytes it patches), and a wait returns
/// once everything queued before it is written.
mod write_behind {
    use std::fs::File;
    use std::os::unix::fs::FileExt;
    use std::sync::mpsc::{self, Sender};
    use std::sync::{Arc, Mutex, OnceLock};

    enum Job {
        Write {
            target: Arc<Target>,
            at: u64,
            bytes: Vec<u8>,
        },
        /// Answered once every job queued before it is done.
        Wait(Sender<()>),
    }

    /// A file the write-behind thread writes, and the first error it met there.
    pub(super) struct Target {
        file: File,
        error: Mutex<Option<std::io::Error>>,
    }

    /// The queue, or `None` if the thread could not be started.
    fn queue() -> Option<&'static Mutex<Sender<Job>>> {
        static QUEUE: OnceLock<Option<Mutex<Sender<Job>>>> = OnceLock::new();
        QUEUE
            .get_or_init(|| {
                let (sender, jobs) = mpsc::channel::<Job>();
                std::thread::Builder::new()
                    .name("log-writer".into())
                    .spawn(move || {
                        for job in jobs {
                            match job {
                                Job::Write { target, at, bytes } => target.write_now(at, &bytes),
                                Job::Wait(done) => {
                                    let _ = done.send(());
                                }
                            }
                        }
                    })
                    .ok()
                    .map(|_| Mutex::new(sender))
            })
            .as_ref()
    }

    fn gone() -> std::io::Error {
        std::io::Error::other("the log write-behind thread is gone")
    }

    fn submit(job: Job) -> std::io::Result<()> {
        let sent = queue()
            .and_then(|q| q.lock().ok())
            .is_some_and(|q| q.send(job).is_ok());
        if sent { Ok(()) } else { Err(gone()) }
    }

    impl Target {
        /// A target for `file` (a second handle to it), or `None` without the thread.
        pub(super) fn new(file: &File) -> std::io::Result<Option<Arc<Target>>> {
            if queue().is_none() {
                return Ok(None);
            }
            Ok(Some(Arc::new(Target {
                file: file.try_clone()?,
                error: Mutex::new(None),
            })))
        }

        /// Queues `bytes` for offset `at`; fails if an earlier write failed.
        pub(super) fn write(self: &Arc<Self>, at: u64, bytes: Vec<u8>) -> std::io::Result<()> {
            self.check()?;
            submit(Job::Write {
                target: self.clone(),
                at,
                bytes,
            })
        }

        /// Returns once every write queued for this file is made; fails if one failed.
        pub(super) fn wait(&self) -> std::io::Result<()> {
            let (done, answer) = mpsc::channel();
            submit(Job::Wait(done))?;
            answer.recv().map_err(|_| gone())?;
            self.check()
        }

        /// On the thread: writes unless an earlier write of this file failed.
        fn write_now(&self, at: u64, bytes: &[u8]) {
            let Ok(mut error) = self.error.lock() else {
                return;
            };
            if error.is_none()
                && let Err(e) = self.file.write_all_at(bytes, at)
            {
                *error = Some(e);
            }
        }

        fn check(&self) -> std::io::Result<()> {
            match self.error.lock() {
                Ok(error) => match error.as_ref() {
                    Some(e) => Err(std::io::Error::new(e.kind(), e.to_string())),
                    None => Ok(()),
                },
                Err(_) => Err(std::io::Error::other("a log write-behind write panicked")),
            }
        }
    }
}

impl Seek for FileSink {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        let target = match to {
            SeekFrom::Start(at) => Some(at),
            SeekFrom::End(delta) => self.end().checked_add_signed(delta),
            SeekFrom::Current(delta) => self.cursor.checked_add_signed(delta),
        };
        match target {
            // Writing past the end would leave a gap; mcap never asks for that.
            Some(at) if at <= self.end() => {
                self.cursor = at;
                Ok(at)
            }
            _ => Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "seek outside the written part of a log file",
            )),
        }
    }

    fn stream_position(&mut self) -> std::io::Result<u64> {
        Ok(self.cursor)
    }
}

/// Handle of a schema registered with [`LogWriter::add_schema`]. Never id 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SchemaId(u16);

impl SchemaId {
    /// The MCAP schema id (1 or more).
    pub fn get(self) -> u16 {
        self.0
    }
}

/// Handle of a channel registered with [`LogWriter::add_channel`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ChannelId(u16);

impl ChannelId {
    /// The MCAP channel id.
    pub fn get(self) -> u16 {
        self.0
    }
}

/// What [`LogWriter::write`] stamped on a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    /// Per-channel sequence number: the n-th message of a channel has sequence n (from 1).
    pub sequence: u32,
    /// Wall-clock nanoseconds since the Unix epoch, non-decreasing within the file.
    pub log_time: u64,
    /// The publish time written (the caller's, or `log_time`).
    pub publish_time: u64,
}

/// Returned by [`LogWriter::finish`].
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub struct WriteSummary {
    /// The file written.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Chunks written.
    pub chunks: u32,
    /// Final file size in bytes.
    pub bytes: u64,
}

struct ChannelState {
    topic: String,
    next_sequence: u32,
}

/// Writes one stage's MCAP log. One writer per stage process.
///
/// * The file is created with `create_new`: an existing file is never overwritten.
/// * A [`RUN_INFO`] metadata record (the caller's map, verbatim) is written first, before any
///   schema, and flushed to the file at once.
/// * Schemas are JSON Schema bytes (encoding `jsonschema`), channels are `/<stage>/<stream>`
///   with message encoding `cbor` or `json`.
/// * `log_time` is `SystemTime` in ns since the Unix epoch, clamped to be non-decreasing
///   within the file; `publish_time` is the caller's or `log_time`; sequence numbers count
///   per channel from 1.
/// * The open chunk is closed and flushed by [`flush`](Self::flush), by
///   [`maybe_flush`](Self::maybe_flush) and by `write` once
///   [`flush_interval`](WriterOptions::flush_interval) has passed. Only closed chunks survive a
///   crash.
/// * [`finish`](Self::finish) writes the summary and footer. Dropping an unfinished writer
///   finishes it too (errors ignored, never panics); a killed process does not, and its file
///   must be read with [`read`](crate::read) (which recovers it) or [`recover`](crate::recover).
///
/// ```
/// use std::collections::BTreeMap;
/// use pushgrasp_log::{LogWriter, MessageEncoding, StageLog, WriterOptions};
///
/// let dir = tempfile::tempdir()?;
/// let log = StageLog::new("run-1", "worker", Some("0"))?;
/// let run_info = BTreeMap::from([("run_id".to_string(), "run-1".to_string())]);
/// let mut w = LogWriter::create(dir.path(), &log, &run_info, WriterOptions::default())?;
/// let schema = w.add_schema("pushgrasp.EvalResult", br#"{"type":"object"}"#)?;
/// let ch = w.add_channel("results", schema, MessageEncoding::Cbor, &BTreeMap::new())?;
/// let stamp = w.write(ch, &[0xa0])?; // an empty CBOR map
/// assert_eq!(stamp.sequence, 1);
/// w.flush()?;
/// let summary = w.finish()?;
/// assert_eq!(summary.messages, 1);
/// assert!(summary.path.ends_with("run-1/worker-0.mcap"));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct LogWriter {
    inner: Option<mcap::Writer<FileSink>>,
    path: PathBuf,
    stage: String,
    sync_file: Option<File>,
    options: WriterOptions,
    schemas: Vec<u16>,
    channels: HashMap<u16, ChannelState>,
    last_log_time: u64,
    last_flush: Instant,
    last_sync: Instant,
    /// Messages or metadata written since the last flush.
    dirty: bool,
    messages: u64,
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("path", &self.path)
            .field("stage", &self.stage)
            .field("messages", &self.messages)
            .field("open", &self.inner.is_some())
            .finish_non_exhaustive()
    }
}

impl LogWriter {
    /// Creates `dir/<run-id>/<stage>[-<instance>].mcap` (and the run directory).
    pub fn create(
        dir: impl AsRef<Path>,
        log: &StageLog,
        run_info: &BTreeMap<String, String>,
        options: WriterOptions,
    ) -> Result<Self> {
        let run_dir = log.run_dir_in(dir);
        std::fs::create_dir_all(&run_dir).map_err(io_err(&run_dir))?;
        Self::create_at(
            run_dir.join(log.file_name()),
            log.stage(),
            run_info,
            options,
        )
    }

    /// Creates a log at an explicit `path` for `stage` (topics `/<stage>/<stream>`). The
    /// parent directory must exist.
    pub fn create_at(
        path: impl AsRef<Path>,
        stage: &str,
        run_info: &BTreeMap<String, String>,
        options: WriterOptions,
    ) -> Result<Self> {
        naming::validate_stage(stage)?;
        let path = path.as_ref().to_path_buf();
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(io_err(&path))?;
        let sync_file = match options.sync_interval {
            Some(_) => Some(file.try_clone().map_err(io_err(&path))?),
            None => None,
        };
        let library = options.library.clone().unwrap_or_else(default_library);
        let mut inner = mcap_options(
            options.compression,
            options.compression_level,
            options.chunk_size,
            library,
            options.profile.clone(),
        )
        // Chunks are written in place and patched inside the sink's buffer (see `FileSink`).
        .disable_seeking(false)
        .create(
            FileSink::new(file, options.chunk_size, options.write_behind).map_err(io_err(&path))?,
        )?;
        // Metadata closes the open chunk, so it goes first: before any schema or channel.
        inner.write_metadata(&Metadata {
            name: RUN_INFO.to_owned(),
            metadata: run_info.clone(),
        })?;
        // No chunk is open yet: this only pushes header and run_info to the file, so even a
        // stage killed before its first flush leaves a file that says which run it was.
        inner.flush()?;
        let now = Instant::now();
        Ok(Self {
            inner: Some(inner),
            path,
            stage: stage.to_owned(),
            sync_file,
            options,
            schemas: Vec::new(),
            channels: HashMap::new(),
            last_log_time: 0,
            last_flush: now,
            last_sync: now,
            dirty: false,
            messages: 0,
        })
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The stage name (first topic segment).
    pub fn stage(&self) -> &str {
        &self.stage
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn inner(&mut self) -> Result<&mut mcap::Writer<FileSink>> {
        self.inner.as_mut().ok_or(Error::WriterClosed)
    }

    /// Registers a JSON Schema (`schema` = the exact file bytes, stored byte-exact) under
    /// `name`, e.g. `pushgrasp.EvalResult`. The bytes must parse as JSON. Registering the same
    /// name and bytes again returns the same id.
    pub fn add_schema(&mut self, name: &str, schema: &[u8]) -> Result<SchemaId> {
        if name.is_empty() {
            return Err(Error::InvalidSchema {
                name: name.to_owned(),
                reason: "the schema name is empty".to_owned(),
            });
        }
        check_json_schema(name, schema)?;
        let id = self.inner()?.add_schema(name, SCHEMA_ENCODING, schema)?;
        if !self.schemas.contains(&id) {
            self.schemas.push(id);
        }
        Ok(SchemaId(id))
    }

    /// Registers the channel `/<stage>/<stream>` with a schema from
    /// [`add_schema`](Self::add_schema). The same arguments again return the same id.
    pub fn add_channel(
        &mut self,
        stream: &str,
        schema: SchemaId,
        encoding: MessageEncoding,
        metadata: &BTreeMap<String, String>,
    ) -> Result<ChannelId> {
        let topic = naming::topic(&self.stage, stream)?;
        if !self.schemas.contains(&schema.0) {
            return Err(Error::UnknownId {
                what: "schema",
                id: schema.0,
            });
        }
        let id = self
            .inner()?
            .add_channel(schema.0, &topic, encoding.as_str(), metadata)?;
        self.channels.entry(id).or_insert(ChannelState {
            topic,
            next_sequence: 1,
        });
        Ok(ChannelId(id))
    }

    /// The topic of a channel of this writer.
    pub fn topic(&self, channel: ChannelId) -> Option<&str> {
        self.channels.get(&channel.0).map(|c| c.topic.as_str())
    }

    /// Writes one message with `publish_time = log_time`. See [`Stamp`].
    pub fn write(&mut self, channel: ChannelId, data: &[u8]) -> Result<Stamp> {
        self.write_message(channel, None, data)
    }

    /// Writes one message with the caller's `publish_time` (ns; e.g. the producer's send time).
    pub fn write_with_publish_time(
        &mut self,
        channel: ChannelId,
        publish_time: u64,
        data: &[u8],
    ) -> Result<Stamp> {
        self.write_message(channel, Some(publish_time), data)
    }

    fn write_message(
        &mut self,
        channel: ChannelId,
        publish_time: Option<u64>,
        data: &[u8],
    ) -> Result<Stamp> {
        if self.inner.is_none() {
            return Err(Error::WriterClosed);
        }
        let log_time = now_ns()?.max(self.last_log_time);
        let state = self.channels.get_mut(&channel.0).ok_or(Error::UnknownId {
            what: "channel",
            id: channel.0,
        })?;
        let stamp = Stamp {
            sequence: state.next_sequence,
            log_time,
            publish_time: publish_time.unwrap_or(log_time),
        };
        let header = MessageHeader {
            channel_id: channel.0,
            sequence: stamp.sequence,
            log_time: stamp.log_time,
            publish_time: stamp.publish_time,
        };
        self.inner()?.write_to_known_channel(&header, data)?;
        if let Some(state) = self.channels.get_mut(&channel.0) {
            // Wraps after 2^32 - 1 messages, skipping 0 (which means "not numbered").
            state.next_sequence = state.next_sequence.wrapping_add(1).max(1);
        }
        self.last_log_time = log_time;
        self.dirty = true;
        self.messages += 1;
        self.maybe_flush()?;
        Ok(stamp)
    }

    /// Writes another metadata record (e.g. final statistics). It closes the open chunk.
    pub fn write_metadata(&mut self, name: &str, map: &BTreeMap<String, String>) -> Result<()> {
        self.inner()?.write_metadata(&Metadata {
            name: name.to_owned(),
            metadata: map.clone(),
        })?;
        self.dirty = true;
        Ok(())
    }

    /// Flushes if messages (or metadata) are pending and [`flush_interval`](WriterOptions::flush_interval)
    /// has passed since the last flush. Cheap; call it often (e.g. on every loop wake-up).
    /// Returns whether it flushed.
    pub fn maybe_flush(&mut self) -> Result<bool> {
        if self.dirty && self.last_flush.elapsed() >= self.options.flush_interval {
            self.flush()?;
            return Ok(true);
        }
        Ok(false)
    }

    /// Closes the open chunk and flushes it (and any metadata written since) to the file, then
    /// `sync_data()`s if the sync interval has passed. Call it at the end of every batch.
    pub fn flush(&mut self) -> Result<()> {
        if !self.dirty {
            // Nothing to make durable. (Schema and channel records alone stay in the open
            // chunk until its first message: no chunks without messages.)
            return Ok(());
        }
        self.inner()?.flush()?;
        self.dirty = false;
        self.last_flush = Instant::now();
        if let (Some(file), Some(interval)) = (&self.sync_file, self.options.sync_interval)
            && self.last_sync.elapsed() >= interval
        {
            file.sync_data().map_err(io_err(&self.path))?;
            self.last_sync = Instant::now();
        }
        Ok(())
    }

    /// Writes the summary, footer and end magic, flushes and (if syncing is on) syncs.
    pub fn finish(mut self) -> Result<WriteSummary> {
        let mut inner = self.inner.take().ok_or(Error::WriterClosed)?;
        let summary = inner.finish()?;
        let file = inner.into_inner().into_file().map_err(io_err(&self.path))?;
        if self.options.sync_interval.is_some() {
            file.sync_all().map_err(io_err(&self.path))?;
        }
        let bytes = file.metadata().map_err(io_err(&self.path))?.len();
        let stats = summary.stats.unwrap_or_default();
        Ok(WriteSummary {
            path: self.path.clone(),
            messages: stats.message_count,
            chunks: stats.chunk_count,
            bytes,
        })
    }
}

impl Drop for LogWriter {
    fn drop(&mut self) {
        if let Some(mut inner) = self.inner.take() {
            // Safety net only: errors cannot be reported from Drop, and a panic here could
            // abort a process that is already unwinding.
            let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
                let _ = inner.finish();
                drop(inner);
            }));
        }
    }
}

/// Wall-clock nanoseconds since the Unix epoch (the one clock of all stage processes).
pub fn now_ns() -> Result<u64> {
    let since = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_err(|_| Error::Clock)?;
    u64::try_from(since.as_nanos()).map_err(|_| Error::Clock)
}

/// Checks that `schema` parses as JSON, once per distinct schema in a process: every stage
/// log of every run registers the same embedded schemas, and parsing them again for each
/// file was a sixth of the instructions of a short recorded run.
pub(crate) fn check_json_schema(name: &str, schema: &[u8]) -> Result<()> {
    use std::collections::HashSet;
    use std::hash::BuildHasherDefault;
    use std::sync::{Mutex, OnceLock};
    static CHECKED: OnceLock<Mutex<HashSet<Vec<u8>, BuildHasherDefault<CrcHasher>>>> =
        OnceLock::new();
    let checked = CHECKED.get_or_init(Default::default);
    if checked.lock().is_ok_and(|set| set.contains(schema)) {
        return Ok(());
    }
    serde_json::from_slice::<serde::de::IgnoredAny>(schema).map_err(|e| Error::InvalidSchema {
        name: name.to_owned(),
        reason: format!("not a JSON document: {e}"),
    })?;
    if let Ok(mut set) = checked.lock() {
        set.insert(schema.to_vec());
    }
    Ok(())
}

/// A CRC-32 [`Hasher`](std::hash::Hasher) for the set of checked schemas: every
/// `add_schema` looks a whole schema file up in it (20-30 KB for some), and
/// SipHash over those bytes cost more than everything else the lookup does.
/// The keys are the writer's own schemas, not adversarial input.
#[derive(Default)]
struct CrcHasher(crc32fast::Hasher);

impl std::hash::Hasher for CrcHasher {
    fn write(&mut self, bytes: &[u8]) {
        self.0.update(bytes);
    }

    fn finish(&self) -> u64 {
        u64::from(self.0.clone().finalize())
    }
}

#[cfg(test)]
mod tests {
    use super::FileSink;
    use proptest::prelude::*;
    use std::io::{Cursor, Seek, SeekFrom, Write};

    #[derive(Debug, Clone)]
    enum Op {
        Write(Vec<u8>),
        SeekBack(usize),
        SeekEnd,
        Flush,
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            4 => proptest::collection::vec(any::<u8>(), 0..40_000).prop_map(Op::Write),
            2 => (0usize..50_000).prop_map(Op::SeekBack),
            1 => Just(Op::SeekEnd),
            1 => Just(Op::Flush),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Whatever mcap asks of it (appends, patches inside and before the buffer, seeks
        /// back and to the end, flushes), the sink leaves the file an in-memory cursor holds.
        #[test]
        fn the_sink_writes_what_a_cursor_holds(
            prefix in proptest::collection::vec(any::<u8>(), 0..100),
            ops in proptest::collection::vec(op(), 0..40),
            write_behind in any::<bool>(),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("sink.bin");
            let mut file = std::fs::File::create(&path).unwrap();
            file.write_all(&prefix).unwrap();
            // A small chunk size, so the buffer's limit is passed and patches reach the file.
            let mut sink = FileSink::new(file, 16 * 1024, write_behind).unwrap();
            prop_assert_eq!(sink.behind.is_some(), write_behind);
            let mut model = Cursor::new(prefix.clone());
            model.seek(SeekFrom::End(0)).unwrap();
            for op in ops {
                match op {
                    Op::Write(bytes) => {
                        sink.write_all(&bytes).unwrap();
                        model.write_all(&bytes).unwrap();
                    }
                    Op::SeekBack(back) => {
                        let at = model.position().saturating_sub(back as u64);
                        prop_assert_eq!(sink.seek(SeekFrom::Start(at)).unwrap(), at);
                        model.seek(SeekFrom::Start(at)).unwrap();
                    }
                    Op::SeekEnd => {
                        let end = model.seek(SeekFrom::End(0)).unwrap();
                        prop_assert_eq!(sink.seek(SeekFrom::End(0)).unwrap(), end);
                    }
                    Op::Flush => sink.flush().unwrap(),
                }
                prop_assert_eq!(sink.stream_position().unwrap(), model.position());
            }
            drop(sink.into_file().unwrap());
            prop_assert_eq!(std::fs::read(&path).unwrap(), model.into_inner());
        }
    }

    #[test]
    fn a_sink_dropped_without_into_file_keeps_what_was_written() {
        for write_behind in [false, true] {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("sink.bin");
            let file = std::fs::File::create(&path).unwrap();
            let mut sink = FileSink::new(file, 1024, write_behind).unwrap();
            sink.write_all(b"header").unwrap();
            sink.flush().unwrap();
            // A patch of bytes already handed on (to the file or its queue).
            sink.seek(SeekFrom::Start(0)).unwrap();
            sink.write_all(b"H").unwrap();
            drop(sink);
            assert_eq!(std::fs::read(&path).unwrap(), b"Header", "{write_behind}");
        }
    }

    #[test]
    fn a_failed_queued_write_is_reported_by_into_file() {
        // A file opened read-only: `pwrite` fails on the write-behind thread.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sink.bin");
        std::fs::write(&path, b"").unwrap();
        let file = std::fs::File::open(&path).unwrap();
        let mut sink = FileSink::new(file, 1024, true).unwrap();
        sink.write_all(b"bytes").unwrap();
        sink.flush().unwrap();
        assert!(sink.into_file().is_err());
    }

    #[test]
    fn a_seek_past_the_end_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let file = std::fs::File::create(dir.path().join("sink.bin")).unwrap();
        let mut sink = FileSink::new(file, 1024, false).unwrap();
        sink.write_all(b"abc").unwrap();
        assert!(sink.seek(SeekFrom::Start(4)).is_err());
        assert!(sink.seek(SeekFrom::Current(-4)).is_err());
        assert_eq!(sink.seek(SeekFrom::End(-1)).unwrap(), 2);
    }
}
