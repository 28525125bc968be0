//! A run directory `DIR/<run-id>/`: its stage files, read and merged by log time.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result, io_err};
use crate::naming::{StageName, parse_stage_file_name};
use crate::reader::{LogFile, LogMessage, read};

/// One stage file of a run directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFile {
    /// Full path.
    pub path: PathBuf,
    /// File name, e.g. `worker-2.mcap`.
    pub file_name: String,
    /// Stage and instance parsed from the file name.
    pub name: StageName,
}

/// The `.mcap` files of a run directory.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RunListing {
    /// Stage files, sorted by file name.
    pub files: Vec<RunFile>,
    /// Other `.mcap` files, whose names are not `<stage>[-<instance>].mcap` (for example
    /// `worker-1.recovered.mcap`), sorted.
    pub ignored: Vec<PathBuf>,
}

/// Lists the stage files of a run directory (not recursive).
///
/// ```
/// let dir = tempfile::tempdir()?;
/// for name in ["worker-1.mcap", "contour.mcap", "worker-1.recovered.mcap", "notes.txt"] {
///     std::fs::write(dir.path().join(name), b"")?;
/// }
/// let listing = pushgrasp_log::list_run(dir.path())?;
/// let names: Vec<_> = listing.files.iter().map(|f| f.file_name.as_str()).collect();
/// assert_eq!(names, ["contour.mcap", "worker-1.mcap"]);
/// assert_eq!(listing.files[1].name.instance.as_deref(), Some("1"));
/// assert_eq!(listing.ignored.len(), 1);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn list_run(dir: impl AsRef<Path>) -> Result<RunListing> {
    let dir = dir.as_ref();
    let mut listing = RunListing::default();
    for entry in std::fs::read_dir(dir).map_err(io_err(dir))? {
        let entry = entry.map_err(io_err(dir))?;
        let path = entry.path();
        let Some(file_name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        if !file_name.ends_with(".mcap") {
            continue;
        }
        if !entry.file_type().map_err(io_err(&path))?.is_file() {
            continue;
        }
        match parse_stage_file_name(file_name) {
            Some(name) => listing.files.push(RunFile {
                file_name: file_name.to_owned(),
                path,
                name,
            }),
            None => listing.ignored.push(path),
        }
    }
    listing.files.sort_by(|a, b| a.file_name.cmp(&b.file_name));
    listing.ignored.sort();
    Ok(listing)
}

/// A stage file and its contents.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFileLog {
    /// The file.
    pub file: RunFile,
    /// What was read (check [`LogFile::status`]).
    pub log: LogFile,
}

/// A message of a run, with the file it came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunMessage<'a> {
    /// The stage file.
    pub file: &'a RunFile,
    /// The message.
    pub message: &'a LogMessage,
}

/// Every stage file of a run, read, with all messages merged by log time.
#[derive(Debug)]
#[non_exhaustive]
pub struct RunLog {
    /// The run directory.
    pub dir: PathBuf,
    /// The files that read (complete or recovered), sorted by file name.
    pub files: Vec<RunFileLog>,
    /// Stage files that could not be read at all (empty, not MCAP, I/O error).
    pub unreadable: Vec<(RunFile, Error)>,
    /// `.mcap` files that are not stage files.
    pub ignored: Vec<PathBuf>,
    /// `(file index, message index)` in merged order.
    order: Vec<(u32, u32)>,
}

impl RunLog {
    /// All messages of all files in merged order: by `log_time`; ties by file name, then by
    /// position in the file (which, within a channel, is sequence order).
    pub fn merged(&self) -> impl Iterator<Item = RunMessage<'_>> + '_ {
        self.order.iter().filter_map(|&(f, m)| {
            let f = self.files.get(f as usize)?;
            Some(RunMessage {
                file: &f.file,
                message: f.log.messages.get(m as usize)?,
            })
        })
    }

    /// Number of messages in all files.
    pub fn message_count(&self) -> usize {
        self.order.len()
    }

    /// `true` if every stage file was read and complete.
    pub fn all_complete(&self) -> bool {
        self.unreadable.is_empty() && self.files.iter().all(|f| f.log.is_complete())
    }
}

/// Reads every stage file of a run directory and merges their messages by log time.
///
/// A file that cannot be read at all (say a 0-byte file of a stage killed before its first
/// flush) goes to [`RunLog::unreadable`] instead of failing the whole run.
///
/// ```
/// use std::collections::BTreeMap;
/// use pushgrasp_log::{read_run, LogWriter, MessageEncoding, StageLog, WriterOptions};
///
/// let root = tempfile::tempdir()?;
/// for (stage, instance) in [("perturb", None), ("worker", Some("0"))] {
///     let log = StageLog::new("r1", stage, instance)?;
///     let mut w = LogWriter::create(root.path(), &log, &BTreeMap::new(), WriterOptions::default())?;
///     let s = w.add_schema("pushgrasp.Event", b"{}")?;
///     let c = w.add_channel("out", s, MessageEncoding::Cbor, &BTreeMap::new())?;
///     w.write(c, &[0xf6])?;
///     w.finish()?;
/// }
/// let run = read_run(root.path().join("r1"))?;
/// assert!(run.all_complete());
/// let topics: Vec<_> = run.merged().map(|m| m.message.topic.to_string()).collect();
/// assert_eq!(topics, ["/perturb/out", "/worker/out"]);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn read_run(dir: impl AsRef<Path>) -> Result<RunLog> {
    let dir = dir.as_ref();
    let listing = list_run(dir)?;
    let mut files = Vec::new();
    let mut unreadable = Vec::new();
    for file in listing.files {
        match read(&file.path) {
            Ok(log) => files.push(RunFileLog { file, log }),
            Err(e) => unreadable.push((file, e)),
        }
    }
    let order = merge_order(&files);
    Ok(RunLog {
        dir: dir.to_path_buf(),
        files,
        unreadable,
        ignored: listing.ignored,
        order,
    })
}

fn merge_order(files: &[RunFileLog]) -> Vec<(u32, u32)> {
    let mut keyed: Vec<(u64, u32, u32)> = Vec::new();
    for (fi, f) in files.iter().enumerate() {
        for (mi, m) in f.log.messages.iter().enumerate() {
            // Indexes fit: a file cannot hold 2^32 messages in memory in practice, and
            // saturating keeps the order total even if one did.
            let fi = u32::try_from(fi).unwrap_or(u32::MAX);
            let mi = u32::try_from(mi).unwrap_or(u32::MAX);
            keyed.push((m.log_time, fi, mi));
        }
    }
    // Files are sorted by name, so (log_time, file index, position) is the documented order.
    keyed.sort_unstable();
    keyed.into_iter().map(|(_, f, m)| (f, m)).collect()
}
