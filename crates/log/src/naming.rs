//! File-layout conventions: `DIR/<run-id>/<stage>[-<instance>].mcap` and topics
//! `/<stage>/<stream>`.
//!
//! Rules (checked by [`StageLog::new`] and [`parse_stage_file_name`]):
//!
//! * **run id**: 1 to 128 characters from `A-Z a-z 0-9 - _ . + :`, not starting with `.`
//!   (so it is always a single, visible path component).
//! * **stage**: 1 to 64 characters from `a-z 0-9 _`, starting with a letter. No `-`, because
//!   the first `-` of a file name separates the stage from the instance.
//! * **instance**: 1 to 64 characters from `A-Z a-z 0-9 - _`. No `.`, so names such as
//!   `worker-1.recovered.mcap` never parse as a stage file.
//! * **stream**: 1 to 128 characters, segments separated by single `/`, each segment from
//!   `A-Z a-z 0-9 - _ .`; no leading or trailing `/`. The topic is `/<stage>/<stream>`.

use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// File extension of every log file.
pub const EXTENSION: &str = "mcap";

/// Where one stage process logs: run id, stage name and optional instance.
///
/// ```
/// use pushgrasp_log::StageLog;
///
/// let log = StageLog::new("2026-08-20T10-00-00Z-ab12", "worker", Some("3"))?;
/// assert_eq!(log.file_name(), "worker-3.mcap");
/// assert_eq!(
///     log.path_in("runs"),
///     std::path::Path::new("runs/2026-08-20T10-00-00Z-ab12/worker-3.mcap")
/// );
/// assert_eq!(log.topic("results")?, "/worker/results");
/// # Ok::<(), pushgrasp_log::Error>(())
/// ```
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct StageLog {
    run_id: String,
    stage: String,
    instance: Option<String>,
}

impl StageLog {
    /// Validates the three names (see the [module rules](self)).
    pub fn new(run_id: &str, stage: &str, instance: Option<&str>) -> Result<Self> {
        validate_run_id(run_id)?;
        validate_stage(stage)?;
        if let Some(instance) = instance {
            validate_instance(instance)?;
        }
        Ok(Self {
            run_id: run_id.to_owned(),
            stage: stage.to_owned(),
            instance: instance.map(str::to_owned),
        })
    }

    /// The run id.
    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    /// The stage name.
    pub fn stage(&self) -> &str {
        &self.stage
    }

    /// The instance, if any.
    pub fn instance(&self) -> Option<&str> {
        self.instance.as_deref()
    }

    /// `<stage>[-<instance>].mcap`.
    pub fn file_name(&self) -> String {
        stage_file_name(&self.stage, self.instance.as_deref())
    }

    /// `dir/<run-id>`.
    pub fn run_dir_in(&self, dir: impl AsRef<Path>) -> PathBuf {
        dir.as_ref().join(&self.run_id)
    }

    /// `dir/<run-id>/<stage>[-<instance>].mcap`.
    pub fn path_in(&self, dir: impl AsRef<Path>) -> PathBuf {
        self.run_dir_in(dir).join(self.file_name())
    }

    /// The topic `/<stage>/<stream>` after checking `stream`.
    pub fn topic(&self, stream: &str) -> Result<String> {
        topic(&self.stage, stream)
    }
}

/// Stage and instance parsed from a file name; see [`parse_stage_file_name`].
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct StageName {
    /// The stage, e.g. `worker`.
    pub stage: String,
    /// The instance, e.g. `3` in `worker-3.mcap`.
    pub instance: Option<String>,
}

/// Parses `<stage>[-<instance>].mcap`; `None` for any other name.
///
/// ```
/// use pushgrasp_log::parse_stage_file_name;
///
/// let n = parse_stage_file_name("worker-w-2.mcap").unwrap();
/// assert_eq!((n.stage.as_str(), n.instance.as_deref()), ("worker", Some("w-2")));
/// assert_eq!(parse_stage_file_name("aggregate.mcap").unwrap().instance, None);
/// assert!(parse_stage_file_name("worker-1.recovered.mcap").is_none());
/// assert!(parse_stage_file_name("notes.txt").is_none());
/// ```
pub fn parse_stage_file_name(name: &str) -> Option<StageName> {
    let stem = name.strip_suffix(".mcap")?;
    let (stage, instance) = match stem.split_once('-') {
        Some((stage, instance)) => (stage, Some(instance)),
        None => (stem, None),
    };
    validate_stage(stage).ok()?;
    if let Some(instance) = instance {
        validate_instance(instance).ok()?;
    }
    Some(StageName {
        stage: stage.to_owned(),
        instance: instance.map(str::to_owned),
    })
}

/// `<stage>[-<instance>].mcap`, without validation (use [`StageLog`] for that).
pub fn stage_file_name(stage: &str, instance: Option<&str>) -> String {
    match instance {
        Some(instance) => format!("{stage}-{instance}.{EXTENSION}"),
        None => format!("{stage}.{EXTENSION}"),
    }
}

/// `/<stage>/<stream>` after validating both parts.
pub fn topic(stage: &str, stream: &str) -> Result<String> {
    validate_stage(stage)?;
    validate_stream(stream)?;
    Ok(format!("/{stage}/{stream}"))
}

fn invalid(what: &'static str, name: &str, reason: &'static str) -> Error {
    Error::InvalidName {
        what,
        name: name.to_owned(),
        reason,
    }
}

fn check_len(what: &'static str, name: &str, max: usize) -> Result<()> {
    if name.is_empty() {
        return Err(invalid(what, name, "must not be empty"));
    }
    if name.len() > max {
        return Err(invalid(what, name, "is too long"));
    }
    Ok(())
}

pub(crate) fn validate_run_id(run_id: &str) -> Result<()> {
    const WHAT: &str = "run id";
    check_len(WHAT, run_id, 128)?;
    if run_id.starts_with('.') {
        return Err(invalid(WHAT, run_id, "must not start with '.'"));
    }
    if !run_id
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b"-_.+:".contains(&b))
    {
        return Err(invalid(
            WHAT,
            run_id,
            "allowed characters: A-Z a-z 0-9 - _ . + :",
        ));
    }
    Ok(())
}

pub(crate) fn validate_stage(stage: &str) -> Result<()> {
    const WHAT: &str = "stage";
    check_len(WHAT, stage, 64)?;
    if !stage.starts_with(|c: char| c.is_ascii_lowercase()) {
        return Err(invalid(WHAT, stage, "must start with a lowercase letter"));
    }
    if !stage
        .bytes()
        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
    {
        return Err(invalid(WHAT, stage, "allowed characters: a-z 0-9 _"));
    }
    Ok(())
}

pub(crate) fn validate_instance(instance: &str) -> Result<()> {
    const WHAT: &str = "instance";
    check_len(WHAT, instance, 64)?;
    if !instance
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
    {
        return Err(invalid(
            WHAT,
            instance,
            "allowed characters: A-Z a-z 0-9 - _",
        ));
    }
    Ok(())
}

pub(crate) fn validate_stream(stream: &str) -> Result<()> {
    const WHAT: &str = "stream";
    check_len(WHAT, stream, 128)?;
    for segment in stream.split('/') {
        if segment.is_empty() {
            return Err(invalid(
                WHAT,
                stream,
                "empty segment (leading, trailing or double '/')",
            ));
        }
        if !segment
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
        {
            return Err(invalid(
                WHAT,
                stream,
                "allowed characters: A-Z a-z 0-9 - _ . /",
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_validated() {
        assert!(StageLog::new("r1", "worker", Some("0")).is_ok());
        assert!(StageLog::new("", "worker", None).is_err());
        assert!(StageLog::new("..", "worker", None).is_err());
        assert!(StageLog::new("a/b", "worker", None).is_err());
        assert!(StageLog::new("r", "Worker", None).is_err());
        assert!(StageLog::new("r", "work-er", None).is_err());
        assert!(StageLog::new("r", "1worker", None).is_err());
        assert!(StageLog::new("r", "worker", Some("")).is_err());
        assert!(StageLog::new("r", "worker", Some("a.b")).is_err());
        assert!(topic("worker", "in/model").is_ok());
        assert!(topic("worker", "/in").is_err());
        assert!(topic("worker", "in//x").is_err());
        assert!(topic("worker", "in/").is_err());
        assert!(topic("worker", "a b").is_err());
    }

    #[test]
    fn file_names_round_trip() {
        for (stage, instance) in [
            ("contour", None),
            ("worker", Some("12")),
            ("w", Some("a-b")),
        ] {
            let name = stage_file_name(stage, instance);
            let parsed = parse_stage_file_name(&name);
            assert_eq!(
                parsed,
                Some(StageName {
                    stage: stage.to_owned(),
                    instance: instance.map(str::to_owned)
                })
            );
        }
        assert_eq!(parse_stage_file_name("worker-.mcap"), None);
        assert_eq!(parse_stage_file_name(".mcap"), None);
        assert_eq!(parse_stage_file_name("worker.MCAP"), None);
    }
}
