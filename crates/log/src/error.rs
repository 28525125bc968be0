//! The error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong in `pushgrasp-log`.
///
/// Damage found while *reading* a file is usually not an error: a file that has an MCAP
/// start but is truncated or corrupted further on reads as
/// [`ReadStatus::Recovered`](crate::ReadStatus::Recovered). Errors are kept for inputs that
/// cannot be read at all (empty, not MCAP, I/O failure) and for misuse of the writer.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An operating-system I/O error on `path`.
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// The file or directory the operation was about.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The `mcap` crate refused an operation while writing.
    #[error("MCAP writer error: {0}")]
    Mcap(#[from] mcap::McapError),
    /// The input has zero bytes (typically a stage killed before its first flush).
    #[error("the file is empty (0 bytes): the writer never flushed")]
    Empty,
    /// The input does not start with the MCAP magic bytes.
    #[error("not an MCAP file: it does not start with the MCAP magic bytes")]
    NotMcap,
    /// A run id, stage, instance or stream name is not allowed.
    #[error("invalid {what} {name:?}: {reason}")]
    InvalidName {
        /// Which kind of name (`"run id"`, `"stage"`, `"instance"`, `"stream"`, ...).
        what: &'static str,
        /// The rejected name.
        name: String,
        /// Why it was rejected.
        reason: &'static str,
    },
    /// Schema bytes passed to [`LogWriter::add_schema`](crate::LogWriter::add_schema) are
    /// not a JSON document, or the schema name is empty.
    #[error("invalid schema {name:?}: {reason}")]
    InvalidSchema {
        /// The schema name given by the caller.
        name: String,
        /// Why it was rejected.
        reason: String,
    },
    /// A [`ChannelId`](crate::ChannelId) or [`SchemaId`](crate::SchemaId) that this writer
    /// did not hand out.
    #[error("unknown {what} id {id} for this writer")]
    UnknownId {
        /// `"channel"` or `"schema"`.
        what: &'static str,
        /// The raw id.
        id: u16,
    },
    /// The writer was already finished, or an earlier write failed and left it unusable.
    #[error("the log writer is finished or failed earlier; no more writes are possible")]
    WriterClosed,
    /// The system clock reads a time before the Unix epoch or after the year 2554.
    #[error("the system clock is outside the range of u64 nanoseconds since the Unix epoch")]
    Clock,
    /// `recover()` was asked to write its output over its input.
    #[error("recovery output {} is the input file", path.display())]
    OutputIsInput {
        /// The offending path.
        path: PathBuf,
    },
    /// A file written by `recover()` did not read back as complete with the same messages.
    #[error("recovered file {} failed verification: {reason}", path.display())]
    RecoveryVerification {
        /// The output file.
        path: PathBuf,
        /// What did not match.
        reason: String,
    },
    /// Message bytes declared as CBOR could not be decoded.
    #[error("invalid CBOR: {0}")]
    Cbor(String),
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Attaches a path to an I/O error.
pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Error {
    let path = path.into();
    move |source| Error::Io { path, source }
}
