//! Reading a whole MCAP file into memory, tolerating truncation and corruption.
//!
//! The reader walks the file's top-level records itself (opcode, length, body; every length is
//! checked against the bytes that are really there) and hands each record body to
//! [`mcap::parse_record`] and each chunk to a fresh [`mcap::sans_io::LinearReader`] that
//! decompresses it whole and checks its CRC *before* any of its records is used. So:
//!
//! * a truncated or unfinished file keeps every record before the first incomplete one;
//! * a damaged chunk (CRC mismatch, bad compressed data) is skipped and reading goes on with
//!   the next record, with channels and schemas taken from the summary when there is one;
//! * a complete file is verified end to end: data-section CRC, summary CRC, footer, end magic,
//!   and the summary's message and chunk counts against what was read.
//!
//! Anything short of that is [`ReadStatus::Recovered`], with a list of [`Problem`]s.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::path::Path;
use std::sync::Arc;

use mcap::records::{self, Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{Error, Result, io_err};

const MAGIC: &[u8] = mcap::MAGIC;
/// Opcode (1) + record length (8).
const RECORD_PREFIX: usize = 9;
/// Footer record: prefix + summary_start (8) + summary_offset_start (8) + summary_crc (4).
const FOOTER_RECORD: usize = RECORD_PREFIX + 20;

/// Options of [`read_bytes_with`].
#[derive(Debug, Clone)]
#[non_exhaustive]
pub struct ReadOptions {
    /// Largest record or uncompressed chunk accepted, in bytes (default 256 MiB). Bounds the
    /// memory a corrupted length field can make the reader allocate.
    pub max_record_bytes: usize,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            max_record_bytes: 256 * 1024 * 1024,
        }
    }
}

/// The MCAP header record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The writing library, e.g. `pushgrasp-log/0.1.0 mcap-rust/0.26.0`.
    pub library: String,
    /// The profile (empty for our files).
    pub profile: String,
}

/// A metadata record: a name and a string map.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetadataRecord {
    /// Record name, e.g. `run_info`.
    pub name: String,
    /// The map.
    pub entries: BTreeMap<String, String>,
}

/// A schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaRecord {
    /// MCAP schema id (never 0).
    pub id: u16,
    /// Name, e.g. `pushgrasp.EvalResult`.
    pub name: String,
    /// Schema encoding, e.g. `jsonschema`.
    pub encoding: String,
    /// The schema bytes, exactly as written.
    pub data: Vec<u8>,
}

/// A channel record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelRecord {
    /// MCAP channel id.
    pub id: u16,
    /// Topic, e.g. `/worker/results`.
    pub topic: String,
    /// Schema id, 0 for none.
    pub schema_id: u16,
    /// Message encoding, e.g. `cbor`.
    pub message_encoding: String,
    /// Channel metadata.
    pub metadata: BTreeMap<String, String>,
}

/// One message, in file order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogMessage {
    /// MCAP channel id.
    pub channel_id: u16,
    /// The channel's topic.
    pub topic: Arc<str>,
    /// The channel's schema name, if it has a schema.
    pub schema_name: Option<Arc<str>>,
    /// The channel's message encoding.
    pub message_encoding: Arc<str>,
    /// Sequence number as written.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// The payload bytes.
    pub data: Vec<u8>,
}

/// What kind of damage a [`Problem`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ProblemKind {
    /// The file ends inside a record (truncated file).
    Truncated,
    /// A chunk that was still open when the writer stopped (its length is the writer's
    /// placeholder); everything from it on is lost.
    OpenChunk,
    /// A record length runs past the end of the file or over the size limit: garbage.
    BadLength,
    /// A chunk failed to decompress, failed its CRC or held malformed records; skipped.
    BadChunk,
    /// A record outside chunks failed to parse; skipped.
    BadRecord,
    /// A record with a reserved opcode this reader does not know; skipped.
    UnknownRecord,
    /// A schema or channel record conflicts with an earlier one of the same id; ignored.
    Conflict,
    /// Messages referenced a channel that was never defined (lost in damage); dropped.
    UnknownChannel,
    /// The data section ended without a data-end record.
    MissingDataEnd,
    /// The data-section CRC in the data-end record does not match.
    DataCrc,
    /// The file has no footer and end magic (never finished, or truncated at the end).
    Unfinished,
    /// The summary section, footer or summary CRC is damaged.
    BadSummary,
    /// The summary's statistics disagree with what was read.
    CountMismatch,
}

impl fmt::Display for ProblemKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            ProblemKind::Truncated => "truncated",
            ProblemKind::OpenChunk => "open chunk",
            ProblemKind::BadLength => "bad record length",
            ProblemKind::BadChunk => "bad chunk",
            ProblemKind::BadRecord => "bad record",
            ProblemKind::UnknownRecord => "unknown record",
            ProblemKind::Conflict => "conflicting definition",
            ProblemKind::UnknownChannel => "unknown channel",
            ProblemKind::MissingDataEnd => "missing data end",
            ProblemKind::DataCrc => "data section CRC mismatch",
            ProblemKind::Unfinished => "unfinished file",
            ProblemKind::BadSummary => "bad summary",
            ProblemKind::CountMismatch => "count mismatch",
        };
        f.write_str(s)
    }
}

/// The class of damage a [`ProblemKind`] belongs to, as reported to operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum Damage {
    /// The file ends early: cut, or never finished by its writer.
    Truncated,
    /// A chunk failed its CRC or did not decompress; its messages are lost.
    CorruptedChunk,
    /// A record outside chunks, a record length or the data-section CRC is damaged.
    CorruptedRecord,
    /// The summary, footer or the summary's counts are damaged or disagree with the data.
    BadSummary,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Damage::Truncated => "truncated",
            Damage::CorruptedChunk => "corrupted chunk",
            Damage::CorruptedRecord => "corrupted record",
            Damage::BadSummary => "bad summary",
        })
    }
}

impl ProblemKind {
    /// The class of damage this problem is.
    pub fn damage(self) -> Damage {
        match self {
            ProblemKind::Truncated
            | ProblemKind::OpenChunk
            | ProblemKind::MissingDataEnd
            | ProblemKind::Unfinished => Damage::Truncated,
            ProblemKind::BadChunk => Damage::CorruptedChunk,
            ProblemKind::BadLength
            | ProblemKind::BadRecord
            | ProblemKind::UnknownRecord
            | ProblemKind::Conflict
            | ProblemKind::UnknownChannel
            | ProblemKind::DataCrc => Damage::CorruptedRecord,
            ProblemKind::BadSummary | ProblemKind::CountMismatch => Damage::BadSummary,
        }
    }
}

/// A place in the message sequence where messages were lost.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Loss {
    /// How many messages were read before the loss: the lost messages belong between
    /// `messages[before_message - 1]` and `messages[before_message]` of the [`LogFile`].
    pub before_message: usize,
    /// Byte offset of the damage.
    pub offset: u64,
    /// What was lost there.
    pub kind: ProblemKind,
    /// How many messages were lost here, when the file says so (the message indexes that
    /// follow a damaged chunk); `None` when unknown (e.g. everything after a cut).
    pub messages: Option<u64>,
}

/// One piece of damage found while reading.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Byte offset in the file where it was found.
    pub offset: u64,
    /// What it is.
    pub kind: ProblemKind,
    /// Details, e.g. the `mcap` crate's error message.
    pub detail: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "at byte {}: {}: {}", self.offset, self.kind, self.detail)
    }
}

/// How a damaged or unfinished file was read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovery {
    /// Messages recovered.
    pub messages: usize,
    /// Bytes that could not be used (skipped chunks and records, the unreadable tail).
    pub unreadable_bytes: u64,
    /// The problem that ended reading of the data section early, if one did (truncation,
    /// garbage length, open chunk). `None` when the data section was read to its end.
    pub stopped_by: Option<Problem>,
    /// Every problem, in the order found (includes `stopped_by`).
    pub problems: Vec<Problem>,
    /// Where messages were lost, in message order.
    pub losses: Vec<Loss>,
    /// Messages the file says it holds (the summary's statistics), if the summary was read.
    pub expected_messages: Option<u64>,
    /// Messages lost: exact when [`lost_is_exact`](Self::lost_is_exact), otherwise a lower
    /// bound (from the message indexes of damaged chunks and gaps in sequence numbers).
    pub lost_messages: u64,
    /// Whether [`lost_messages`](Self::lost_messages) is exact: the summary's count was
    /// available, or the whole data section was read and its CRC matched.
    pub lost_is_exact: bool,
}

impl Recovery {
    /// The classes of damage found, in a fixed order, without repeats.
    ///
    /// A data-section CRC mismatch and a summary count that disagrees are what any other
    /// damage to the data causes, so they are named only when nothing else explains them.
    pub fn damages(&self) -> Vec<Damage> {
        let consequence =
            |k: ProblemKind| matches!(k, ProblemKind::DataCrc | ProblemKind::CountMismatch);
        let primary: BTreeSet<Damage> = self
            .problems
            .iter()
            .filter(|p| !consequence(p.kind))
            .map(|p| p.kind.damage())
            .collect();
        if !primary.is_empty() {
            return primary.into_iter().collect();
        }
        let set: BTreeSet<Damage> = self.problems.iter().map(|p| p.kind.damage()).collect();
        set.into_iter().collect()
    }

    /// `true` when the file may have lost messages (any loss, or an unknown number).
    pub fn may_have_lost_messages(&self) -> bool {
        self.lost_messages > 0 || !self.lost_is_exact
    }

    /// How many messages were lost, in words: `166 of 168 messages lost`, `no messages
    /// lost`, `at least 3 messages lost (how many more is unknown)`.
    pub fn describe_loss(&self) -> String {
        let lost = self.lost_messages;
        match (self.lost_is_exact, self.expected_messages) {
            (true, Some(expected)) if lost == 0 => {
                format!("no messages lost ({expected} of {expected} read)")
            }
            (true, Some(expected)) => format!("{lost} of {expected} messages lost"),
            (true, None) if lost == 0 => "no messages lost".to_owned(),
            (true, None) => format!("{lost} messages lost"),
            (false, _) if lost == 0 => {
                "an unknown number of messages lost (the file does not say how many it held)"
                    .to_owned()
            }
            (false, _) => format!("at least {lost} messages lost (how many more is unknown)"),
        }
    }

    /// One line for operators: the kinds of damage and the loss, e.g.
    /// `corrupted chunk, bad summary: 166 of 168 messages lost`.
    pub fn describe(&self) -> String {
        let kinds: Vec<String> = self.damages().iter().map(ToString::to_string).collect();
        format!("{}: {}", kinds.join(", "), self.describe_loss())
    }
}

impl fmt::Display for Recovery {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "recovered {} messages, {}, {} bytes unreadable",
            self.messages,
            self.describe_loss(),
            self.unreadable_bytes
        )?;
        match (&self.stopped_by, self.problems.first()) {
            (Some(p), _) => write!(f, "; reading stopped {p}"),
            (None, Some(p)) => write!(f, "; first problem {p}"),
            (None, None) => Ok(()),
        }
    }
}

/// Whether a file was complete or had to be recovered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ReadStatus {
    /// Finished and intact: every CRC and count checked out.
    Complete,
    /// Truncated, unfinished or damaged; what could be read was kept.
    Recovered(Recovery),
}

impl ReadStatus {
    /// `true` for [`ReadStatus::Complete`].
    pub fn is_complete(&self) -> bool {
        matches!(self, ReadStatus::Complete)
    }

    /// The recovery report, for [`ReadStatus::Recovered`].
    pub fn recovery(&self) -> Option<&Recovery> {
        match self {
            ReadStatus::Complete => None,
            ReadStatus::Recovered(r) => Some(r),
        }
    }
}

/// Structure of the file, as read.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FileStats {
    /// File size in bytes.
    pub bytes: u64,
    /// Chunks decoded successfully.
    pub chunks: u32,
    /// Chunks skipped as damaged.
    pub bad_chunks: u32,
    /// Compression strings of the chunks (`""` for uncompressed chunks).
    pub compressions: BTreeSet<String>,
    /// Whether a summary section was present and valid.
    pub has_summary: bool,
}

/// A whole MCAP file read into memory. See [`read`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogFile {
    /// The header record (`None` if it was damaged).
    pub header: Option<Header>,
    /// Metadata records in file order (ours: `run_info` first).
    pub metadata: Vec<MetadataRecord>,
    /// Schemas in order of first appearance.
    pub schemas: Vec<SchemaRecord>,
    /// Channels in order of first appearance.
    pub channels: Vec<ChannelRecord>,
    /// Messages in file order.
    pub messages: Vec<LogMessage>,
    /// Complete or recovered.
    pub status: ReadStatus,
    /// Structure of the file.
    pub stats: FileStats,
}

impl LogFile {
    /// `true` if the file was complete and intact.
    pub fn is_complete(&self) -> bool {
        self.status.is_complete()
    }

    /// The first metadata record named `name`.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|m| m.name == name)
            .map(|m| &m.entries)
    }

    /// The [`run_info`](crate::RUN_INFO) map.
    pub fn run_info(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata(crate::RUN_INFO)
    }

    /// The schema with MCAP id `id`.
    pub fn schema(&self, id: u16) -> Option<&SchemaRecord> {
        self.schemas.iter().find(|s| s.id == id)
    }

    /// The channel with MCAP id `id`.
    pub fn channel(&self, id: u16) -> Option<&ChannelRecord> {
        self.channels.iter().find(|c| c.id == id)
    }

    /// The channel with topic `topic`.
    pub fn channel_by_topic(&self, topic: &str) -> Option<&ChannelRecord> {
        self.channels.iter().find(|c| c.topic == topic)
    }
}

/// Reads a whole MCAP file into memory; see [`read_bytes_with`].
///
/// ```
/// use std::collections::BTreeMap;
/// use pushgrasp_log::{read, LogWriter, MessageEncoding, WriterOptions};
///
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("contour.mcap");
/// let mut w = LogWriter::create_at(&path, "contour", &BTreeMap::new(), WriterOptions::default())?;
/// let s = w.add_schema("pushgrasp.ObjectModel", b"{}")?;
/// let c = w.add_channel("model", s, MessageEncoding::Cbor, &BTreeMap::new())?;
/// w.write(c, &[0xf6])?;
/// w.finish()?;
///
/// let log = read(&path)?;
/// assert!(log.is_complete());
/// assert_eq!(&*log.messages[0].topic, "/contour/model");
/// assert_eq!(log.run_info(), Some(&BTreeMap::new()));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn read(path: impl AsRef<Path>) -> Result<LogFile> {
    read_with(path, &ReadOptions::default())
}

/// [`read`] with options.
pub fn read_with(path: impl AsRef<Path>, options: &ReadOptions) -> Result<LogFile> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    read_bytes_with(&bytes, options)
}

/// Reads an MCAP file held in memory with default options; see [`read_bytes_with`].
pub fn read_bytes(bytes: &[u8]) -> Result<LogFile> {
    read_bytes_with(bytes, &ReadOptions::default())
}

/// Reads an MCAP file held in memory.
///
/// * Errors only for input that is not an MCAP file at all: [`Error::Empty`] for zero bytes,
///   [`Error::NotMcap`] when the magic bytes are wrong.
/// * Everything else gives a [`LogFile`]: [`ReadStatus::Complete`] when the file is finished
///   and intact, [`ReadStatus::Recovered`] otherwise, with every complete record before the
///   damage (and after it, when the damage is a skippable chunk or record).
/// * Never panics (a panic inside the `mcap` crate is caught and reported as a bad record).
///
/// ```
/// use pushgrasp_log::{read_bytes, Error};
///
/// assert!(matches!(read_bytes(b""), Err(Error::Empty)));
/// assert!(matches!(read_bytes(b"hello, world"), Err(Error::NotMcap)));
/// // A writer killed after 5 bytes of magic: an MCAP start, nothing recoverable.
/// let log = read_bytes(&mcap::MAGIC[..5])?;
/// assert!(!log.is_complete());
/// assert!(log.messages.is_empty());
/// # Ok::<(), Error>(())
/// ```
pub fn read_bytes_with(bytes: &[u8], options: &ReadOptions) -> Result<LogFile> {
    if bytes.is_empty() {
        return Err(Error::Empty);
    }
    if !bytes.starts_with(MAGIC) {
        if MAGIC.starts_with(bytes) {
            let mut state = State::new(bytes, options);
            state.stop(
                0,
                ProblemKind::Truncated,
                "the file ends inside the start magic".to_owned(),
            );
            return Ok(state.into_log_file());
        }
        return Err(Error::NotMcap);
    }
    let mut state = State::new(bytes, options);
    let summary = parse_summary(bytes, options);
    if let SummaryOutcome::Present(summary) = &summary {
        state.seed_from_summary(summary);
    }
    let data_end = state.read_data_section();
    state.check_end(data_end, summary);
    Ok(state.into_log_file())
}

/// Runs `f`, turning a panic into an error message. The `mcap` crate is not meant to panic
/// on bad input, but this reader promises never to, whatever the bytes.
fn guarded<T>(f: impl FnOnce() -> T) -> std::result::Result<T, String> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).map_err(|payload| {
        let msg = payload
            .downcast_ref::<&str>()
            .map(|s| (*s).to_owned())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".to_owned());
        format!("mcap crate panicked: {msg}")
    })
}

/// Record opcodes whose bodies are handed to `mcap::parse_record`. Attachments are not parsed
/// (this crate writes none, and their parser can be made to panic by a short body).
fn parseable(opcode: u8) -> bool {
    matches!(
        opcode,
        op::HEADER
            | op::FOOTER
            | op::SCHEMA
            | op::CHANNEL
            | op::MESSAGE
            | op::CHUNK
            | op::CHUNK_INDEX
            | op::STATISTICS
            | op::METADATA
            | op::METADATA_INDEX
            | op::DATA_END
    )
}

fn parse(opcode: u8, body: &[u8]) -> std::result::Result<Record<'_>, String> {
    guarded(|| mcap::parse_record(opcode, body))?.map_err(|e| e.to_string())
}

/// One top-level record located in the file.
struct Framed<'a> {
    opcode: u8,
    body: &'a [u8],
    /// Offset of the opcode byte.
    start: usize,
    /// Offset just past the body.
    end: usize,
}

enum FrameError {
    /// Fewer than 9 bytes left, or the body runs past the end.
    Truncated { declared: u64 },
    /// Declared length exceeds the limit.
    TooLong { declared: u64 },
}

fn frame(bytes: &[u8], pos: usize, limit: usize) -> std::result::Result<Framed<'_>, FrameError> {
    let rest = bytes.get(pos..).unwrap_or_default();
    let Some((prefix, after)) = rest.split_first_chunk::<RECORD_PREFIX>() else {
        return Err(FrameError::Truncated { declared: 0 });
    };
    let opcode = prefix[0];
    let mut len_bytes = [0u8; 8];
    len_bytes.copy_from_slice(&prefix[1..]);
    let declared = u64::from_le_bytes(len_bytes);
    let len = usize::try_from(declared).unwrap_or(usize::MAX);
    if len > after.len() {
        return Err(FrameError::Truncated { declared });
    }
    if len > limit {
        return Err(FrameError::TooLong { declared });
    }
    let body = &after[..len];
    let start = pos;
    let end = pos + RECORD_PREFIX + len;
    Ok(Framed {
        opcode,
        body,
        start,
        end,
    })
}

/// Whether `bytes[start..]` frames as a chunk record whose inner lengths agree with its
/// record length (a cheap test before a CRC check, when looking for a chunk in garbage).
fn plausible_chunk(bytes: &[u8], start: usize, limit: usize) -> bool {
    // Chunk body: start time, end time, uncompressed size (8 each), CRC (4), compression
    // string (4 + n), records (8 + m).
    const FIXED: usize = 8 + 8 + 8 + 4;
    let Ok(f) = frame(bytes, start, limit) else {
        return false;
    };
    let body = f.body;
    let read_u32 = |at: usize| {
        body.get(at..at + 4)
            .and_then(|b| <[u8; 4]>::try_from(b).ok())
            .map(u32::from_le_bytes)
    };
    let read_u64 = |at: usize| {
        body.get(at..at + 8)
            .and_then(|b| <[u8; 8]>::try_from(b).ok())
            .map(u64::from_le_bytes)
    };
    let Some(compression_len) = read_u32(FIXED).map(|n| n as usize) else {
        return false;
    };
    if compression_len > 16 {
        return false;
    }
    let records_at = FIXED + 4 + compression_len;
    match read_u64(records_at) {
        Some(records_len) => {
            records_len == (body.len() as u64).saturating_sub(records_at as u64 + 8)
        }
        None => false,
    }
}

/// The body length a chunk record with `header` has: its fixed fields, the compression
/// name and the records.
fn chunk_body_len(header: &records::ChunkHeader) -> Option<u64> {
    // start and end time, uncompressed size, CRC, the name's length prefix, the records'.
    let fixed: u64 = 8 + 8 + 8 + 4 + 4 + 8;
    fixed
        .checked_add(header.compression.len() as u64)?
        .checked_add(header.compressed_size)
}

/// Decompresses and CRC-checks one chunk record (prefix included) and returns its records.
fn decode_chunk(record: &[u8], limit: usize) -> std::result::Result<Vec<Record<'static>>, String> {
    guarded(|| decode_chunk_inner(record, limit))?.map_err(|e| e.to_string())
}

fn decode_chunk_inner(record: &[u8], limit: usize) -> mcap::McapResult<Vec<Record<'static>>> {
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(limit),
    );
    let mut remaining = record;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event? {
            LinearReadEvent::ReadRequest(n) => {
                let n = n.min(remaining.len());
                reader.insert(n).copy_from_slice(&remaining[..n]);
                reader.notify_read(n);
                remaining = &remaining[n..];
            }
            LinearReadEvent::Record { opcode, data } => {
                if matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                    out.push(mcap::parse_record(opcode, data)?.into_owned());
                }
                // Anything else inside a chunk is not allowed by the spec; ignore it.
            }
        }
    }
    Ok(out)
}

/// What the summary section looked like.
enum SummaryOutcome {
    /// No footer and end magic.
    Unfinished,
    /// Footer says there is no summary section.
    None,
    /// A valid summary.
    Present(Box<SummaryInfo>),
    /// Footer or summary damaged.
    Damaged(Problem),
}

#[derive(Default)]
struct SummaryInfo {
    start: usize,
    schemas: Vec<SchemaRecord>,
    channels: Vec<ChannelRecord>,
    stats: Option<records::Statistics>,
    /// Offsets of the chunks, from the chunk indexes (sorted).
    chunk_starts: Vec<usize>,
    /// Whether the footer had a summary CRC (and so the summary was checked).
    crc_checked: bool,
}

fn parse_summary(bytes: &[u8], options: &ReadOptions) -> SummaryOutcome {
    let len = bytes.len();
    if len < MAGIC.len() + FOOTER_RECORD + MAGIC.len() || !bytes.ends_with(MAGIC) {
        return SummaryOutcome::Unfinished;
    }
    let footer_pos = len - MAGIC.len() - FOOTER_RECORD;
    let damaged = |offset: usize, detail: String| {
        SummaryOutcome::Damaged(Problem {
            offset: offset as u64,
            kind: ProblemKind::BadSummary,
            detail,
        })
    };
    let footer = match frame(bytes, footer_pos, FOOTER_RECORD) {
        Ok(f) if f.opcode == op::FOOTER && f.end == len - MAGIC.len() => {
            match parse(op::FOOTER, f.body) {
                Ok(Record::Footer(footer)) => footer,
                Ok(_) => return damaged(footer_pos, "footer did not parse as a footer".into()),
                Err(e) => return damaged(footer_pos, format!("footer: {e}")),
            }
        }
        _ => return damaged(footer_pos, "no footer record before the end magic".into()),
    };
    if footer.summary_start == 0 {
        // A file without a summary has nothing for its other footer fields to point at;
        // if they are set, the summary start itself was damaged (to zero).
        if footer.summary_offset_start != 0 || footer.summary_crc != 0 {
            return damaged(
                footer_pos,
                "the footer says there is no summary but has summary offsets or a CRC".into(),
            );
        }
        return SummaryOutcome::None;
    }
    let start = match usize::try_from(footer.summary_start) {
        Ok(s) if s >= MAGIC.len() && s <= footer_pos => s,
        _ => {
            return damaged(
                footer_pos,
                format!("summary start {} is out of range", footer.summary_start),
            );
        }
    };
    let summary_crc_checked = footer.summary_crc != 0;
    if summary_crc_checked {
        // CRC of everything from the summary start through the footer's
        // summary_offset_start field.
        let covered = &bytes[start..footer_pos + RECORD_PREFIX + 16];
        let calculated = crc32fast::hash(covered);
        if calculated != footer.summary_crc {
            return damaged(
                start,
                format!(
                    "summary CRC mismatch (saved {:08x}, calculated {calculated:08x})",
                    footer.summary_crc
                ),
            );
        }
    }
    let mut info = SummaryInfo {
        start,
        crc_checked: summary_crc_checked,
        ..SummaryInfo::default()
    };
    let mut pos = start;
    while pos < footer_pos {
        let f = match frame(&bytes[..footer_pos], pos, options.max_record_bytes) {
            Ok(f) => f,
            Err(_) => return damaged(pos, "summary record runs past the footer".into()),
        };
        if parseable(f.opcode) {
            match parse(f.opcode, f.body) {
                Ok(Record::Schema { header, data }) => info.schemas.push(SchemaRecord {
                    id: header.id,
                    name: header.name,
                    encoding: header.encoding,
                    data: data.into_owned(),
                }),
                Ok(Record::Channel(c)) => info.channels.push(channel_record(c)),
                Ok(Record::Statistics(s)) => info.stats = Some(s),
                Ok(Record::ChunkIndex(c)) => {
                    if let Ok(offset) = usize::try_from(c.chunk_start_offset) {
                        info.chunk_starts.push(offset);
                    }
                }
                Ok(_) => {}
                Err(e) => return damaged(pos, format!("summary record {:#04x}: {e}", f.opcode)),
            }
        }
        pos = f.end;
    }
    info.chunk_starts.sort_unstable();
    SummaryOutcome::Present(Box::new(info))
}

fn channel_record(c: records::Channel) -> ChannelRecord {
    ChannelRecord {
        id: c.id,
        topic: c.topic,
        schema_id: c.schema_id,
        message_encoding: c.message_encoding,
        metadata: c.metadata,
    }
}

/// Interned per-channel strings shared by its messages.
struct ChannelNames {
    topic: Arc<str>,
    schema_name: Option<Arc<str>>,
    message_encoding: Arc<str>,
}

struct State<'a> {
    bytes: &'a [u8],
    limit: usize,
    header: Option<Header>,
    metadata: Vec<MetadataRecord>,
    schemas: Vec<SchemaRecord>,
    channels: Vec<ChannelRecord>,
    names: HashMap<u16, ChannelNames>,
    messages: Vec<LogMessage>,
    per_channel: BTreeMap<u16, u64>,
    unknown_channel: BTreeMap<u16, (u64, u64)>,
    problems: Vec<Problem>,
    stopped_by: Option<Problem>,
    unreadable: u64,
    stats: FileStats,
    losses: Vec<Loss>,
    /// The loss of the last skipped chunk or record: message indexes that follow it say how
    /// many messages it held.
    pending_loss: Option<usize>,
    /// Message count of the summary's statistics.
    expected: Option<u64>,
    /// Chunk offsets from the summary's chunk indexes, to resume reading after damage.
    chunk_starts: Vec<usize>,
    /// The data-end record was reached and its CRC of the data section matched.
    data_crc_verified: bool,
}

impl<'a> State<'a> {
    fn new(bytes: &'a [u8], options: &ReadOptions) -> Self {
        Self {
            bytes,
            limit: options.max_record_bytes,
            header: None,
            metadata: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            names: HashMap::new(),
            messages: Vec::new(),
            per_channel: BTreeMap::new(),
            unknown_channel: BTreeMap::new(),
            problems: Vec::new(),
            stopped_by: None,
            unreadable: 0,
            stats: FileStats {
                bytes: bytes.len() as u64,
                ..FileStats::default()
            },
            losses: Vec::new(),
            pending_loss: None,
            expected: None,
            chunk_starts: Vec::new(),
            data_crc_verified: false,
        }
    }

    fn problem(&mut self, offset: usize, kind: ProblemKind, detail: String) {
        self.problems.push(Problem {
            offset: offset as u64,
            kind,
            detail,
        });
    }

    /// Whether the file says it was written by this crate's writer, which always writes
    /// chunk, data and summary CRCs: in such a file a CRC of 0 ("none") is damage.
    fn written_here(&self) -> bool {
        self.header
            .as_ref()
            .is_some_and(|h| h.library.starts_with("pushgrasp-log/"))
    }

    /// Records the problem that ends reading; the rest of the file is unreadable.
    fn stop(&mut self, offset: usize, kind: ProblemKind, detail: String) {
        let p = Problem {
            offset: offset as u64,
            kind,
            detail,
        };
        self.unreadable += self.bytes.len().saturating_sub(offset) as u64;
        self.problems.push(p.clone());
        self.stopped_by = Some(p);
        self.loss(offset, kind, None);
    }

    /// Notes that messages were lost here (`count` when known); returns the loss's index.
    fn loss(&mut self, offset: usize, kind: ProblemKind, count: Option<u64>) -> usize {
        self.losses.push(Loss {
            before_message: self.messages.len(),
            offset: offset as u64,
            kind,
            messages: count,
        });
        self.losses.len() - 1
    }

    /// A skipped chunk or record: the message indexes that follow it count its messages.
    fn skipped(&mut self, offset: usize, kind: ProblemKind) {
        let index = self.loss(offset, kind, None);
        self.pending_loss = Some(index);
    }

    /// Counts the entries of a message index that follows a skipped chunk as lost messages.
    fn message_index(&mut self, f: &Framed<'_>) {
        let Some(index) = self.pending_loss else {
            return;
        };
        if let Ok(Record::MessageIndex(mi)) = parse(op::MESSAGE_INDEX, f.body)
            && let Some(loss) = self.losses.get_mut(index)
        {
            loss.messages = Some(loss.messages.unwrap_or(0) + mi.records.len() as u64);
        }
    }

    /// Where reading can resume after damage at `pos`: the next chunk that frames (from the
    /// summary's chunk indexes), or, without a summary, the next offset that holds a chunk
    /// whose framing is consistent and whose CRC checks out.
    fn resume_after(&self, pos: usize) -> Option<usize> {
        if !self.chunk_starts.is_empty() {
            return self.chunk_starts.iter().copied().find(|&start| {
                start > pos
                    && matches!(frame(self.bytes, start, self.limit), Ok(f) if f.opcode == op::CHUNK)
            });
        }
        (pos + 1..self.bytes.len()).find(|&start| {
            self.bytes[start] == op::CHUNK
                && plausible_chunk(self.bytes, start, self.limit)
                && frame(self.bytes, start, self.limit)
                    .is_ok_and(|f| decode_chunk(&self.bytes[f.start..f.end], self.limit).is_ok())
        })
    }

    /// Ends reading at damage found at `pos`, unless a later chunk can be found: then the
    /// bytes in between are skipped as lost and reading goes on there.
    fn stop_or_resume(&mut self, pos: usize, kind: ProblemKind, detail: String) -> Option<usize> {
        let Some(next) = self.resume_after(pos) else {
            self.stop(pos, kind, detail);
            return None;
        };
        self.unreadable += (next - pos) as u64;
        // Valid data after it: not the end of the file, but a damaged record length.
        let kind = ProblemKind::BadLength;
        self.problem(
            pos,
            kind,
            format!("{detail}; bytes {pos}..{next} skipped, reading resumed at the next chunk"),
        );
        self.skipped(pos, kind);
        Some(next)
    }

    fn seed_from_summary(&mut self, summary: &SummaryInfo) {
        self.expected = summary.stats.as_ref().map(|s| s.message_count);
        self.chunk_starts = summary.chunk_starts.clone();
        for s in &summary.schemas {
            self.add_schema(0, s.clone());
        }
        for c in &summary.channels {
            self.add_channel(0, c.clone());
        }
    }

    fn add_schema(&mut self, offset: usize, schema: SchemaRecord) {
        if schema.id == 0 {
            self.problem(offset, ProblemKind::BadRecord, "schema with id 0".into());
            return;
        }
        match self.schemas.iter().find(|s| s.id == schema.id) {
            Some(existing) if *existing == schema => {}
            Some(_) => self.problem(
                offset,
                ProblemKind::Conflict,
                format!("schema {} redefined differently", schema.id),
            ),
            None => self.schemas.push(schema),
        }
    }

    fn add_channel(&mut self, offset: usize, channel: ChannelRecord) {
        match self.channels.iter().find(|c| c.id == channel.id) {
            Some(existing) if *existing == channel => return,
            Some(_) => {
                self.problem(
                    offset,
                    ProblemKind::Conflict,
                    format!("channel {} redefined differently", channel.id),
                );
                return;
            }
            None => {}
        }
        let schema_name = if channel.schema_id == 0 {
            None
        } else {
            match self.schemas.iter().find(|s| s.id == channel.schema_id) {
                Some(s) => Some(Arc::from(s.name.as_str())),
                None => {
                    self.problem(
                        offset,
                        ProblemKind::BadRecord,
                        format!(
                            "channel {} ({}) references unknown schema {}",
                            channel.id, channel.topic, channel.schema_id
                        ),
                    );
                    None
                }
            }
        };
        self.names.insert(
            channel.id,
            ChannelNames {
                topic: Arc::from(channel.topic.as_str()),
                schema_name,
                message_encoding: Arc::from(channel.message_encoding.as_str()),
            },
        );
        self.channels.push(channel);
    }

    fn add_message(&mut self, offset: usize, header: records::MessageHeader, data: Vec<u8>) {
        let Some(names) = self.names.get(&header.channel_id) else {
            let entry = self
                .unknown_channel
                .entry(header.channel_id)
                .or_insert((offset as u64, 0));
            entry.1 += 1;
            let before = self.messages.len();
            match self.losses.last_mut() {
                Some(l)
                    if l.kind == ProblemKind::UnknownChannel
                        && l.before_message == before
                        && l.offset == offset as u64 =>
                {
                    l.messages = Some(l.messages.unwrap_or(0) + 1);
                }
                _ => {
                    self.loss(offset, ProblemKind::UnknownChannel, Some(1));
                }
            }
            return;
        };
        *self.per_channel.entry(header.channel_id).or_insert(0) += 1;
        self.messages.push(LogMessage {
            channel_id: header.channel_id,
            topic: names.topic.clone(),
            schema_name: names.schema_name.clone(),
            message_encoding: names.message_encoding.clone(),
            sequence: header.sequence,
            log_time: header.log_time,
            publish_time: header.publish_time,
            data,
        });
    }

    /// Handles a schema, channel or message record (inside a chunk or not).
    fn content_record(&mut self, offset: usize, record: Record<'_>) {
        match record {
            Record::Schema { header, data } => self.add_schema(
                offset,
                SchemaRecord {
                    id: header.id,
                    name: header.name,
                    encoding: header.encoding,
                    data: data.into_owned(),
                },
            ),
            Record::Channel(c) => self.add_channel(offset, channel_record(c)),
            Record::Message { header, data } => self.add_message(offset, header, data.into_owned()),
            _ => {}
        }
    }

    /// Walks the data section. Returns `(offset, end, data_section_crc)` of the data-end
    /// record if it was reached.
    fn read_data_section(&mut self) -> Option<(usize, usize, u32)> {
        let bytes = self.bytes;
        let mut pos = MAGIC.len();
        let mut first = true;
        while pos < bytes.len() {
            let f = match frame(bytes, pos, self.limit) {
                Ok(f) => f,
                Err(FrameError::Truncated { declared }) => {
                    let open_chunk = bytes.get(pos) == Some(&op::CHUNK) && declared == u64::MAX;
                    let resumed = if open_chunk {
                        self.stop_or_resume(
                            pos,
                            ProblemKind::OpenChunk,
                            "a chunk the writer never closed (no flush before it stopped)".into(),
                        )
                    } else {
                        self.stop_or_resume(
                            pos,
                            ProblemKind::Truncated,
                            format!(
                                "record needs {} bytes, {} left",
                                (RECORD_PREFIX as u64).saturating_add(declared),
                                bytes.len() - pos
                            ),
                        )
                    };
                    match resumed {
                        Some(next) => {
                            first = false;
                            pos = next;
                            continue;
                        }
                        None => return None,
                    }
                }
                Err(FrameError::TooLong { declared }) => {
                    match self.stop_or_resume(
                        pos,
                        ProblemKind::BadLength,
                        format!("record length {declared} exceeds the limit {}", self.limit),
                    ) {
                        Some(next) => {
                            first = false;
                            pos = next;
                            continue;
                        }
                        None => return None,
                    }
                }
            };
            let was_first = std::mem::replace(&mut first, false);
            match f.opcode {
                op::CHUNK => self.chunk(&f),
                op::DATA_END => {
                    return match parse(op::DATA_END, f.body) {
                        Ok(Record::DataEnd(d)) => Some((f.start, f.end, d.data_section_crc)),
                        Ok(_) | Err(_) => {
                            self.stop(f.start, ProblemKind::BadRecord, "bad data end".into());
                            None
                        }
                    };
                }
                op::FOOTER => {
                    // A footer without a data end: treat as the end of the data section.
                    self.problem(f.start, ProblemKind::MissingDataEnd, "footer first".into());
                    return None;
                }
                op::HEADER | op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA => {
                    match parse(f.opcode, f.body) {
                        Ok(Record::Header(h)) => {
                            if was_first {
                                self.header = Some(Header {
                                    library: h.library,
                                    profile: h.profile,
                                });
                            } else {
                                self.problem(
                                    f.start,
                                    ProblemKind::BadRecord,
                                    "second header".into(),
                                );
                            }
                        }
                        Ok(Record::Metadata(m)) => self.metadata.push(MetadataRecord {
                            name: m.name,
                            entries: m.metadata,
                        }),
                        Ok(record) => self.content_record(f.start, record),
                        Err(e) => {
                            self.unreadable += (f.end - f.start) as u64;
                            self.problem(
                                f.start,
                                ProblemKind::BadRecord,
                                format!("record {:#04x}: {e}", f.opcode),
                            );
                            self.skipped(f.start, ProblemKind::BadRecord);
                        }
                    }
                }
                op::MESSAGE_INDEX => self.message_index(&f),
                op::ATTACHMENT => {}
                opcode if opcode >= 0x80 => {} // private records
                opcode => {
                    // Perhaps a chunk whose opcode byte was damaged: its message indexes
                    // (if they follow) count what it held.
                    self.unreadable += (f.end - f.start) as u64;
                    self.problem(
                        f.start,
                        ProblemKind::UnknownRecord,
                        format!("opcode {opcode:#04x} in the data section"),
                    );
                    self.skipped(f.start, ProblemKind::UnknownRecord);
                }
            }
            if was_first && self.header.is_none() {
                self.problem(f.start, ProblemKind::BadRecord, "no header record".into());
            }
            pos = f.end;
        }
        self.problem(
            pos,
            ProblemKind::MissingDataEnd,
            "the file ends at a record boundary without a data end record".into(),
        );
        self.loss(pos, ProblemKind::MissingDataEnd, None);
        None
    }

    fn chunk(&mut self, f: &Framed<'_>) {
        let header = match parse(op::CHUNK, f.body) {
            Ok(Record::Chunk { header, .. }) => Some(header),
            Ok(_) | Err(_) => None,
        };
        let compression = header
            .as_ref()
            .map_or_else(|| String::from("?"), |h| h.compression.clone());
        // A chunk's fields must fill its record exactly, and our writer always sets its CRC.
        // A damaged header can otherwise describe an empty chunk without a CRC, and its
        // messages would be lost without a word.
        let decoded = match &header {
            Some(h) if chunk_body_len(h) != Some(f.body.len() as u64) => Err(format!(
                "its header does not fit its record ({} bytes of records in a {}-byte record)",
                h.compressed_size,
                f.body.len()
            )),
            Some(h) if h.uncompressed_crc == 0 && self.written_here() => Err(
                "it has no CRC, which pushgrasp-log always writes: its header was damaged".into(),
            ),
            _ => decode_chunk(&self.bytes[f.start..f.end], self.limit),
        };
        match decoded {
            Ok(records) => {
                self.pending_loss = None;
                self.stats.chunks += 1;
                self.stats.compressions.insert(compression);
                for record in records {
                    self.content_record(f.start, record);
                }
            }
            Err(e) => {
                self.stats.bad_chunks += 1;
                self.unreadable += (f.end - f.start) as u64;
                self.problem(f.start, ProblemKind::BadChunk, format!("skipped: {e}"));
                self.skipped(f.start, ProblemKind::BadChunk);
            }
        }
    }

    /// Checks the data-end CRC, the summary and the counts.
    fn check_end(&mut self, data_end: Option<(usize, usize, u32)>, summary: SummaryOutcome) {
        let data_end_found = data_end.is_some();
        if let Some((offset, end, crc)) = data_end {
            if crc == 0 && self.written_here() {
                self.problem(
                    offset,
                    ProblemKind::BadRecord,
                    "the data end has no CRC, which pushgrasp-log always writes: the record was \
                     damaged and the data section could not be checked"
                        .into(),
                );
            }
            if crc != 0 {
                let calculated = crc32fast::hash(&self.bytes[..offset]);
                self.data_crc_verified = calculated == crc;
                if calculated != crc {
                    self.problem(
                        offset,
                        ProblemKind::DataCrc,
                        format!("saved {crc:08x}, calculated {calculated:08x}"),
                    );
                }
            }
            if let SummaryOutcome::Present(s) = &summary
                && !s.crc_checked
                && self.written_here()
            {
                self.problem(
                    s.start,
                    ProblemKind::BadSummary,
                    "the footer has no summary CRC, which pushgrasp-log always writes: the footer \
                     was damaged and the summary could not be checked"
                        .into(),
                );
            }
            if let SummaryOutcome::Present(s) = &summary
                && s.start != end
            {
                self.problem(
                    end,
                    ProblemKind::BadSummary,
                    format!("summary starts at {}, not after the data end", s.start),
                );
            }
            if let SummaryOutcome::Unfinished = summary {
                // The file was cut inside the summary (or the footer is missing).
                self.unreadable += (self.bytes.len() - end) as u64;
            }
        }
        match summary {
            SummaryOutcome::Unfinished => {
                if self.stopped_by.is_none() || data_end_found {
                    self.problems.push(Problem {
                        offset: self.bytes.len() as u64,
                        kind: ProblemKind::Unfinished,
                        detail: "no footer and end magic: the writer never finished".into(),
                    });
                }
            }
            SummaryOutcome::None => {
                // Without a summary the footer follows the data end directly.
                let footer_pos = self.bytes.len().saturating_sub(MAGIC.len() + FOOTER_RECORD);
                if let Some((_, end, _)) = data_end
                    && end != footer_pos
                {
                    self.unreadable += footer_pos.saturating_sub(end) as u64;
                    self.problems.push(Problem {
                        offset: end as u64,
                        kind: ProblemKind::BadSummary,
                        detail: format!(
                            "the footer says there is no summary, but bytes {end}..{footer_pos} lie between the data end and the footer"
                        ),
                    });
                }
            }
            SummaryOutcome::Damaged(p) => {
                if let Some((_, end, _)) = data_end {
                    self.unreadable += (self.bytes.len() - end) as u64;
                }
                self.problems.push(p);
            }
            SummaryOutcome::Present(s) => {
                self.stats.has_summary = true;
                if let Some(stats) = &s.stats {
                    self.check_counts(stats);
                }
            }
        }
        for (channel, (offset, count)) in std::mem::take(&mut self.unknown_channel) {
            self.problems.push(Problem {
                offset,
                kind: ProblemKind::UnknownChannel,
                detail: format!("{count} messages on undefined channel {channel} dropped"),
            });
        }
    }

    fn check_counts(&mut self, stats: &records::Statistics) {
        let read = self.messages.len() as u64;
        if stats.message_count != read {
            self.problem(
                self.bytes.len(),
                ProblemKind::CountMismatch,
                format!(
                    "summary counts {} messages, read {read}",
                    stats.message_count
                ),
            );
        } else if stats.channel_message_counts != self.per_channel
            && !(stats.channel_message_counts.is_empty() && read == 0)
        {
            self.problem(
                self.bytes.len(),
                ProblemKind::CountMismatch,
                "per-channel message counts differ from the summary".into(),
            );
        }
        let chunks = self.stats.chunks + self.stats.bad_chunks;
        if stats.chunk_count != chunks {
            self.problem(
                self.bytes.len(),
                ProblemKind::CountMismatch,
                format!(
                    "summary counts {} chunks, found {chunks}",
                    stats.chunk_count
                ),
            );
        }
    }

    /// Messages missing from the per-channel sequence numbers (which count from 1 in
    /// every channel): a lower bound on what was lost before the last message read.
    fn sequence_gaps(&self) -> u64 {
        let mut by_channel: BTreeMap<u16, BTreeSet<u32>> = BTreeMap::new();
        for m in &self.messages {
            by_channel
                .entry(m.channel_id)
                .or_default()
                .insert(m.sequence);
        }
        by_channel
            .values()
            .filter(|seqs| !seqs.contains(&0))
            .map(|seqs| {
                let last = seqs.last().copied().unwrap_or(0);
                u64::from(last).saturating_sub(seqs.len() as u64)
            })
            .sum()
    }

    fn into_log_file(self) -> LogFile {
        let status = if self.problems.is_empty() && self.stopped_by.is_none() {
            ReadStatus::Complete
        } else {
            let read = self.messages.len() as u64;
            let counted: u64 = self.losses.iter().filter_map(|l| l.messages).sum();
            let gaps = self.sequence_gaps();
            let every_loss_counted = self.losses.iter().all(|l| l.messages.is_some());
            let (lost_messages, lost_is_exact) = match self.expected {
                Some(expected) => {
                    let lost = expected.saturating_sub(read);
                    // A summary that claims fewer than the damage shows is not believed.
                    (lost.max(counted).max(gaps), lost >= counted && lost >= gaps)
                }
                None => (
                    counted.max(gaps),
                    self.data_crc_verified && every_loss_counted && gaps <= counted,
                ),
            };
            ReadStatus::Recovered(Recovery {
                messages: self.messages.len(),
                unreadable_bytes: self.unreadable.min(self.bytes.len() as u64),
                stopped_by: self.stopped_by,
                problems: self.problems,
                losses: self.losses,
                expected_messages: self.expected,
                lost_messages,
                lost_is_exact,
            })
        };
        LogFile {
            header: self.header,
            metadata: self.metadata,
            schemas: self.schemas,
            channels: self.channels,
            messages: self.messages,
            status,
            stats: self.stats,
        }
    }
}
