//! Replay and audit of a recorded run directory.
//!
//! * [`verify`]: feed every stage its logged inputs, in logged order, with
//!   today's code, and compare what it produces with its logged outputs.
//! * [`aggregate_only`]: fold the logged evaluation results again, possibly
//!   with another stop rule or `N`, without re-running any physics.
//! * [`explain_logged`]: re-run one (grasp, perturbation) pair on the logged
//!   perturbed shape and explain it.
//!
//! Damaged or incomplete logs (a process killed mid-run, a corrupted chunk, a
//! bad summary) are read as far as they can be: messages in intact chunks stay
//! usable. The reports name each damaged file, the kind of damage and how many
//! messages were lost, and [`VerifyReport::outcome`] tells an audit that found
//! the code computing something else ([`Outcome::Diverged`]) from one that
//! could not be completed because data were lost ([`Outcome::Damaged`]).

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};

use pushgrasp_core::plan::Aggregator;
use pushgrasp_core::{
    Approach, Explanation, Part, PlanReport, ShapeEvaluation, StopRule, Verdict, explain,
};
use pushgrasp_events::{
    ContentHash, EvalResult, Event, Header, MESSAGE_REF_SCHEMA, Message, MessageRef, ObjectModel,
    REFERENCED_SCHEMAS, RunInfo, Stage, decode, encode,
};

use crate::machine::{Outbox, StageMachine};
use crate::record::Direction;
use crate::stages::Machine;

/// Why a run could not be replayed at all.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    #[error("cannot read the run directory: {0}")]
    Log(#[from] pushgrasp_log::Error),
    #[error("{0} holds no stage logs")]
    Empty(PathBuf),
    #[error("{0}")]
    Missing(String),
    /// What the request needs was lost in damaged or incomplete logs.
    #[error("{0}")]
    Damaged(String),
}

/// One logged message.
#[derive(Debug, Clone)]
pub struct Entry {
    pub direction: Direction,
    pub message: Message,
}

/// What was lost from one stage's log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StageDamage {
    /// The kinds of damage (`truncated`, `corrupted chunk`, `bad summary`, ...).
    pub kinds: Vec<String>,
    /// Messages lost: exact when `lost_is_exact`, otherwise a lower bound.
    pub lost_messages: u64,
    pub lost_is_exact: bool,
    /// Messages the file says it held, when its summary could be read.
    pub expected_messages: Option<u64>,
    /// One line: kinds and loss, e.g. `corrupted chunk, bad summary: 166 of 168 messages lost`.
    pub description: String,
    /// Positions in [`StageRecording::entries`] where messages are missing (an entry index
    /// `i` means "lost just before entry `i`"), in order; a message that does not decode
    /// counts as lost at its place.
    #[serde(skip)]
    pub loss_entries: Vec<usize>,
}

impl StageDamage {
    /// Index of the first entry that comes after lost data (`entries.len()` or more when
    /// only the end is missing): entries before it are an intact prefix of the log.
    pub fn intact_prefix(&self) -> usize {
        self.loss_entries.first().copied().unwrap_or(usize::MAX)
    }
}

/// One stage's log, decoded.
#[derive(Debug, Clone)]
pub struct StageRecording {
    pub path: PathBuf,
    pub stage: Stage,
    pub instance: Option<u32>,
    /// Whether the file was finished properly.
    pub complete: bool,
    /// What the reader had to skip, for a damaged or truncated file.
    pub problems: Vec<String>,
    pub entries: Vec<Entry>,
    /// Logged messages that do not decode (a damaged file or a foreign writer), and
    /// references to a message the run does not hold.
    pub undecodable: usize,
    /// Received bytes the stage itself rejected (the `rejected` channel).
    pub rejected: usize,
    /// What was lost, for a damaged or incomplete log (or one with undecodable messages).
    pub damage: Option<StageDamage>,
}

impl StageRecording {
    /// `worker-1`, `aggregate`, ...
    pub fn label(&self) -> String {
        match self.instance {
            Some(i) => format!("{}-{i}", self.stage.name()),
            None => self.stage.name().to_string(),
        }
    }

    fn run_info(&self) -> Option<&RunInfo> {
        self.entries.iter().find_map(|e| match &e.message.event {
            Event::RunInfo(r) => Some(&**r),
            _ => None,
        })
    }
}

/// A whole run directory, decoded.
#[derive(Debug, Clone)]
pub struct RunRecording {
    pub dir: PathBuf,
    pub stages: Vec<StageRecording>,
}

impl RunRecording {
    /// Whether every file was finished properly.
    pub fn all_complete(&self) -> bool {
        self.stages.iter().all(|s| s.complete)
    }

    /// Every damaged log, one line each: file, kinds of damage, messages lost. Also names
    /// the stage logs the run should have but does not.
    pub fn damage_report(&self) -> Vec<String> {
        let mut out: Vec<String> = self
            .stages
            .iter()
            .filter_map(|s| {
                s.damage
                    .as_ref()
                    .map(|d| format!("{} ({}): {}", s.label(), s.path.display(), d.description))
            })
            .collect();
        out.extend(
            self.absent_stages()
                .into_iter()
                .map(|label| format!("{label}: the run has no {label}.mcap (lost)")),
        );
        out
    }

    /// Whether any log is damaged, incomplete or absent.
    pub fn is_damaged(&self) -> bool {
        !self.damage_report().is_empty()
    }

    /// The run's `RunInfo`, from whichever log still has it (every stage receives it).
    pub fn run_info(&self) -> Option<&RunInfo> {
        self.stages.iter().find_map(StageRecording::run_info)
    }

    /// The first logged message (any stage) that `pick` accepts.
    fn first_message(&self, pick: impl Fn(&Event) -> bool) -> Option<&Message> {
        self.stages
            .iter()
            .flat_map(|s| s.entries.iter())
            .map(|e| &e.message)
            .find(|m| pick(&m.event))
    }

    /// Stage logs a run with the logged `RunInfo` writes that this directory lacks.
    pub fn absent_stages(&self) -> Vec<String> {
        let Some(info) = self.run_info() else {
            return Vec::new();
        };
        let mut expected: Vec<String> = ["aggregate", "contour", "perturb", "plan"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let idle = self.idle_workers();
        expected.extend(
            (0..info.workers)
                .filter(|i| !idle.contains(i))
                .map(|i| format!("worker-{i}")),
        );
        let present: std::collections::BTreeSet<String> =
            self.stages.iter().map(StageRecording::label).collect();
        expected
            .into_iter()
            .filter(|label| !present.contains(label))
            .collect()
    }

    /// Workers without a log that provably took no part in the run: the
    /// perturb and aggregate logs are complete and undamaged and hold no
    /// message from them (every worker's first message is a work request
    /// to the perturb stage). A worker process that was still starting when
    /// the run ended is stopped before it writes anything; nothing of the run
    /// depends on it, so its missing log is no damage.
    pub fn idle_workers(&self) -> Vec<u32> {
        let Some(info) = self.run_info() else {
            return Vec::new();
        };
        let witnesses: Vec<&StageRecording> = self
            .stages
            .iter()
            .filter(|s| matches!(s.stage, Stage::Perturb | Stage::Aggregate))
            .collect();
        let witnessed = witnesses.len() == 2
            && witnesses
                .iter()
                .all(|s| s.complete && s.damage.is_none() && s.undecodable == 0);
        if !witnessed {
            return Vec::new();
        }
        let heard: std::collections::BTreeSet<u32> = witnesses
            .iter()
            .flat_map(|s| s.entries.iter().map(|e| &e.message.header))
            .filter(|h| h.stage == Stage::Worker)
            .map(|h| h.instance)
            .collect();
        let logged: std::collections::BTreeSet<u32> = self
            .stages
            .iter()
            .filter(|s| s.stage == Stage::Worker)
            .filter_map(|s| s.instance)
            .collect();
        (0..info.workers)
            .filter(|i| !logged.contains(i) && !heard.contains(i))
            .collect()
    }

    /// The run's object model, from whichever log has it.
    pub fn object_model(&self) -> Option<&ObjectModel> {
        self.events().find_map(|e| match e {
            Event::ObjectModel(m) => Some(&**m),
            _ => None,
        })
    }

    fn events(&self) -> impl Iterator<Item = &Event> {
        self.stages
            .iter()
            .flat_map(|s| s.entries.iter().map(|e| &e.message.event))
    }

    /// The logged plan result, if the run got that far.
    pub fn plan_result(&self) -> Option<&pushgrasp_events::PlanResult> {
        self.events().find_map(|e| match e {
            Event::PlanResult(r) => Some(&**r),
            _ => None,
        })
    }

    /// Every logged evaluation result, first copy per `k`.
    pub fn eval_results(&self) -> BTreeMap<u64, &EvalResult> {
        let mut by_k = BTreeMap::new();
        for e in self.events() {
            if let Event::EvalResult(r) = e {
                by_k.entry(r.k).or_insert(r);
            }
        }
        by_k
    }
}

/// Reads every stage log of `dir`. Messages logged by reference (protocol 3 on: a received
/// object model or plan result, a [`MessageRef`]) are resolved by their content hash to
/// the full copy their sender logged; a reference whose message is not in the run's
/// readable logs, or does not match it, counts as a message lost from the referring log.
pub fn load_run(dir: &Path) -> Result<RunRecording, ReplayError> {
    let listing = pushgrasp_log::list_run(dir)?;
    let mut files = Vec::new();
    for file in &listing.files {
        let Some(stage) = Stage::from_name(&file.name.stage) else {
            continue;
        };
        let instance = file.name.instance.as_deref().and_then(|i| i.parse().ok());
        files.push(match pushgrasp_log::read(&file.path) {
            Ok(log) => Ok(DecodedLog::of(file.path.clone(), stage, instance, &log)),
            Err(e @ (pushgrasp_log::Error::Empty | pushgrasp_log::Error::NotMcap)) => {
                Err(unreadable_stage(file.path.clone(), stage, instance, &e))
            }
            Err(e) => return Err(e.into()),
        });
    }
    let full_copies = FullCopies::of(files.iter().flatten());
    let stages: Vec<StageRecording> = files
        .into_iter()
        .map(|file| file.map_or_else(|unreadable| unreadable, |log| log.resolve(&full_copies)))
        .collect();
    if stages.is_empty() {
        return Err(ReplayError::Empty(dir.to_path_buf()));
    }
    Ok(RunRecording {
        dir: dir.to_path_buf(),
        stages,
    })
}

/// A stage log that is not an MCAP file at all (empty, or garbage from the start).
fn unreadable_stage(
    path: PathBuf,
    stage: Stage,
    instance: Option<u32>,
    error: &pushgrasp_log::Error,
) -> StageRecording {
    let kind = if matches!(error, pushgrasp_log::Error::Empty) {
        "truncated"
    } else {
        "corrupted record"
    };
    StageRecording {
        path,
        stage,
        instance,
        complete: false,
        problems: vec![error.to_string()],
        entries: Vec::new(),
        undecodable: 0,
        rejected: 0,
        damage: Some(StageDamage {
            kinds: vec![kind.to_string()],
            lost_messages: 0,
            lost_is_exact: false,
            expected_messages: None,
            description: format!("{kind}: {error}; every message lost"),
            loss_entries: vec![0],
        }),
    }
}

/// One record of a message channel, decoded. (Most are messages: boxing them to shrink
/// the few references would cost an allocation per message.)
#[allow(clippy::large_enum_variant)]
enum Slot {
    Message(Entry),
    Reference(Direction, MessageRef),
    /// Bytes that do not decode.
    Undecodable,
}

/// A stage log read and decoded, its references not yet resolved.
struct DecodedLog {
    path: PathBuf,
    stage: Stage,
    instance: Option<u32>,
    complete: bool,
    recovery: Option<pushgrasp_log::Recovery>,
    messages: usize,
    /// The records of the message channels, each with its position among the file's
    /// messages.
    slots: Vec<(usize, Slot)>,
    /// The content hashes of the messages a reference may name, by slot.
    referable: Vec<(usize, ContentHash)>,
    rejected: usize,
}

impl DecodedLog {
    fn of(
        path: PathBuf,
        stage: Stage,
        instance: Option<u32>,
        log: &pushgrasp_log::LogFile,
    ) -> Self {
        let mut slots = Vec::with_capacity(log.messages.len());
        let mut referable = Vec::new();
        let mut rejected = 0;
        for (index, m) in log.messages.iter().enumerate() {
            let direction = if m.topic.contains("/in/") {
                Direction::In
            } else if m.topic.contains("/out/") {
                Direction::Out
            } else {
                if m.topic.ends_with("/rejected") {
                    rejected += 1;
                }
                continue;
            };
            let slot = if m.schema_name.as_deref() == Some(MESSAGE_REF_SCHEMA) {
                MessageRef::decode(&m.data)
                    .map_or(Slot::Undecodable, |r| Slot::Reference(direction, r))
            } else {
                match decode(&m.data) {
                    Ok(message) => {
                        if REFERENCED_SCHEMAS.contains(&message.header.schema.as_str()) {
                            referable.push((slots.len(), ContentHash::of(&m.data)));
                        }
                        Slot::Message(Entry { direction, message })
                    }
                    Err(_) => Slot::Undecodable,
                }
            };
            slots.push((index, slot));
        }
        DecodedLog {
            path,
            stage,
            instance,
            complete: log.is_complete(),
            recovery: log.status.recovery().cloned(),
            messages: log.messages.len(),
            slots,
            referable,
            rejected,
        }
    }

    /// The stage's recording, its references resolved in `copies`.
    fn resolve(self, copies: &FullCopies) -> StageRecording {
        let recovery = self.recovery.as_ref();
        // Losses, as positions among the file's messages; an unknown position counts as
        // the start.
        let mut loss_at: Vec<usize> = recovery
            .map(|r| r.losses.iter().map(|l| l.before_message).collect())
            .unwrap_or_default();
        if let Some(r) = recovery {
            let placed: u64 = r.losses.iter().filter_map(|l| l.messages).sum();
            let unplaced_count = r.losses.iter().any(|l| l.messages.is_none());
            if r.lost_messages > placed && !unplaced_count {
                loss_at.push(0);
            }
        }
        loss_at.sort_unstable();
        let mut loss_entries = Vec::new();
        let mut next_loss = loss_at.iter().copied().peekable();
        let mut entries = Vec::with_capacity(self.slots.len());
        let mut undecodable = 0;
        let mut unresolved = Vec::new();
        for (index, slot) in self.slots {
            while next_loss.next_if(|&at| at <= index).is_some() {
                loss_entries.push(entries.len());
            }
            let entry = match slot {
                Slot::Message(entry) => Some(entry),
                Slot::Reference(direction, reference) => match copies.find(&reference) {
                    Ok(message) => Some(Entry { direction, message }),
                    Err(why) => {
                        unresolved.push(why);
                        None
                    }
                },
                Slot::Undecodable => {
                    undecodable += 1;
                    None
                }
            };
            match entry {
                Some(entry) => entries.push(entry),
                None => loss_entries.push(entries.len()),
            }
        }
        loss_entries.extend(next_loss.map(|_| entries.len()));
        let mut problems: Vec<String> = match recovery {
            Some(r) => r.problems.iter().map(ToString::to_string).collect(),
            None => Vec::new(),
        };
        problems.extend(unresolved.iter().cloned());
        let lost_here = undecodable + unresolved.len();
        let mut kinds = Vec::new();
        let mut notes = Vec::new();
        if undecodable > 0 {
            kinds.push("undecodable message".to_string());
            notes.push(format!(
                "{undecodable} of {} messages do not decode",
                self.messages
            ));
        }
        if !unresolved.is_empty() {
            kinds.push("unresolved reference".to_string());
            notes.push(format!(
                "{} messages logged by reference are not in the run: {}",
                unresolved.len(),
                unresolved.join("; ")
            ));
        }
        let damage = match recovery {
            Some(r) => {
                let mut all_kinds: Vec<String> =
                    r.damages().iter().map(ToString::to_string).collect();
                all_kinds.extend(kinds);
                let mut description = r.describe();
                for note in &notes {
                    description.push_str("; ");
                    description.push_str(note);
                }
                Some(StageDamage {
                    kinds: all_kinds,
                    lost_messages: r.lost_messages + lost_here as u64,
                    lost_is_exact: r.lost_is_exact,
                    expected_messages: r.expected_messages,
                    description,
                    loss_entries,
                })
            }
            None if lost_here > 0 => Some(StageDamage {
                description: format!("{}: {}", kinds.join(", "), notes.join("; ")),
                kinds,
                lost_messages: lost_here as u64,
                lost_is_exact: true,
                expected_messages: Some(self.messages as u64),
                loss_entries,
            }),
            None => None,
        };
        StageRecording {
            path: self.path,
            stage: self.stage,
            instance: self.instance,
            complete: self.complete,
            problems,
            entries,
            undecodable: lost_here,
            rejected: self.rejected,
            damage,
        }
    }
}

/// The run's full copies of the messages a reference may name, by their content hashes
/// (from protocol 4 on every evaluation result is one: a lookup, not a scan, per reference).
struct FullCopies(HashMap<ContentHash, Vec<Message>>);

impl FullCopies {
    fn of<'a>(logs: impl Iterator<Item = &'a DecodedLog>) -> FullCopies {
        let mut copies: HashMap<ContentHash, Vec<Message>> = HashMap::new();
        for log in logs {
            for &(slot, hash) in &log.referable {
                if let Some((_, Slot::Message(entry))) = log.slots.get(slot) {
                    copies.entry(hash).or_default().push(entry.message.clone());
                }
            }
        }
        FullCopies(copies)
    }

    /// The message `reference` names: the copy with its content hash and its header.
    fn find(&self, reference: &MessageRef) -> Result<Message, String> {
        let same_header = |m: &Message| m.header == reference.header;
        if let Some(m) = self
            .0
            .get(&reference.reference)
            .and_then(|copies| copies.iter().find(|m| same_header(m)))
        {
            return Ok(m.clone());
        }
        let header = &reference.header;
        let sender = match header.stage {
            Stage::Worker => format!("worker-{}", header.instance),
            stage => stage.name().to_string(),
        };
        let what = format!(
            "the {} sent by {sender} (sequence {})",
            header.schema, header.sequence
        );
        Err(if self.0.values().flatten().any(same_header) {
            format!(
                "{what}: the run's copy does not match the reference's content hash \
                 ({} bytes, CRC-32 {:08x})",
                reference.reference.length, reference.reference.crc32
            )
        } else {
            format!("{what}: no readable log of the run holds it")
        })
    }
}

/// Where a replayed stage first differs from its log.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Divergence {
    pub stage: String,
    pub schema: String,
    /// Output sequence number of the message.
    pub sequence: u64,
    /// The perturbation index, for messages about one.
    pub k: Option<u64>,
    /// The candidate grasp, when the difference is in a per-grasp value.
    pub grasp: Option<usize>,
    /// JSON pointer of the first differing value.
    pub path: String,
    pub logged: String,
    pub replayed: String,
}

/// The outcome of verifying one stage.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum StageStatus {
    /// Every logged output was reproduced exactly.
    Identical { inputs: usize, outputs: usize },
    /// The first difference.
    Diverged(Divergence),
    /// The log is damaged or incomplete: every logged output that could be checked
    /// matches; what came after lost data could not all be checked.
    Damaged {
        /// Logged inputs replayed.
        inputs: usize,
        /// Logged outputs reproduced exactly.
        outputs: usize,
        /// Logged outputs after lost data that the replay did not reproduce: with inputs
        /// missing, no verdict is possible on them.
        unverified_outputs: usize,
        /// Replayed outputs the log does not hold (lost with the damage, or never written).
        unlogged_outputs: usize,
        /// Messages lost from the log (a lower bound unless `lost_is_exact`).
        lost_messages: u64,
        lost_is_exact: bool,
        /// Kinds of damage and the loss, in words.
        damage: String,
    },
    /// Not replayed (the plan process originates its messages).
    Origin { outputs: usize },
}

/// Verification of one stage.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StageVerification {
    pub stage: String,
    pub file: PathBuf,
    pub complete: bool,
    pub problems: Vec<String>,
    pub undecodable: usize,
    pub rejected: usize,
    pub status: StageStatus,
}

/// What an audit ([`verify`], [`aggregate_only`], [`explain_logged`]) concluded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Every log needed was complete and intact, and the code reproduced it.
    Complete,
    /// Logs are damaged or incomplete: what could be read was checked and matches, but
    /// the audit could not be completed.
    Damaged,
    /// Today's code computes something else from complete inputs.
    Diverged,
}

/// The result of [`verify`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VerifyReport {
    pub run_dir: PathBuf,
    /// `complete` only when every stage's log is complete, undamaged and reproduced.
    pub outcome: Outcome,
    pub stages: Vec<StageVerification>,
    /// Each damaged, incomplete or absent log: file, kinds of damage, messages lost.
    pub damaged: Vec<String>,
    /// What the run is missing (damaged logs, no plan result, ...).
    pub missing: Vec<String>,
    /// Workers that took no part in the run and left no log
    /// ([`RunRecording::idle_workers`]); not damage.
    pub idle_workers: Vec<u32>,
}

impl VerifyReport {
    /// Whether no stage diverged.
    pub fn is_consistent(&self) -> bool {
        !self
            .stages
            .iter()
            .any(|s| matches!(s.status, StageStatus::Diverged(_)))
    }

    /// The first divergence, if any.
    pub fn first_divergence(&self) -> Option<&Divergence> {
        self.stages.iter().find_map(|s| match &s.status {
            StageStatus::Diverged(d) => Some(d),
            _ => None,
        })
    }
}

/// The event without its measurement fields (timings are not replayed).
fn normalized(event: &Event) -> Event {
    let mut e = event.clone();
    match &mut e {
        Event::EvalResult(r) => r.eval_ns = 0,
        Event::Progress(p) => p.evaluations_per_second = 0.0,
        _ => {}
    }
    e
}

fn json_of(header: &Header, event: &Event) -> serde_json::Value {
    let bytes = encode(header, event);
    pushgrasp_log::cbor_bytes_to_json(&bytes).unwrap_or(serde_json::Value::Null)
}

/// The first JSON pointer where `a` and `b` differ.
fn first_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
    path: &mut String,
) -> Option<(String, String)> {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let len = path.len();
                path.push('/');
                path.push_str(k);
                let (va, vb) = (
                    x.get(k).unwrap_or(&Value::Null),
                    y.get(k).unwrap_or(&Value::Null),
                );
                if let Some(d) = first_difference(va, vb, path) {
                    return Some(d);
                }
                path.truncate(len);
            }
            None
        }
        (Value::Array(x), Value::Array(y)) => {
            for i in 0..x.len().max(y.len()) {
                let len = path.len();
                path.push_str(&format!("/{i}"));
                let (va, vb) = (
                    x.get(i).unwrap_or(&Value::Null),
                    y.get(i).unwrap_or(&Value::Null),
                );
                if let Some(d) = first_difference(va, vb, path) {
                    return Some(d);
                }
                path.truncate(len);
            }
            None
        }
        _ if a == b => None,
        _ => Some((a.to_string(), b.to_string())),
    }
}

fn divergence(stage: &str, logged: &Message, replayed: Option<(&Header, &Event)>) -> Divergence {
    let k = match &logged.event {
        Event::EvalResult(r) => Some(r.k),
        Event::PerturbationBatch(b) => Some(b.k_start),
        _ => None,
    };
    let logged_json = json_of(&logged.header, &normalized(&logged.event));
    let (path, logged_value, replayed_value) = match replayed {
        None => (
            String::new(),
            logged_json.to_string(),
            "nothing: replay produced no further output".to_string(),
        ),
        Some((h, e)) => {
            let mut path = String::new();
            match first_difference(&logged_json, &json_of(h, &normalized(e)), &mut path) {
                Some((l, r)) => (path, l, r),
                None => (String::new(), "?".into(), "?".into()),
            }
        }
    };
    // Per-grasp arrays are byte strings: find the grasp and show the verdicts by name.
    let mut grasp = None;
    let (mut path, mut logged_value, mut replayed_value) = (path, logged_value, replayed_value);
    if let (Event::EvalResult(a), Some((_, Event::EvalResult(b)))) = (&logged.event, replayed) {
        let describe = |r: &EvalResult, i: usize| {
            let verdict = r.verdicts.get(i).and_then(|&c| Verdict::from_code(c));
            format!("{verdict:?} (aligned edge {:?})", r.aligned_edge(i))
        };
        let n = a.verdicts.len().max(b.verdicts.len());
        if let Some(i) = (0..n).find(|&i| {
            a.verdicts.get(i) != b.verdicts.get(i) || a.aligned_edge(i) != b.aligned_edge(i)
        }) {
            grasp = Some(i);
            path = format!("/body/verdicts/{i}");
            logged_value = describe(a, i);
            replayed_value = describe(b, i);
        }
    }
    Divergence {
        stage: stage.to_string(),
        schema: logged.header.schema.clone(),
        sequence: logged.header.sequence,
        k,
        grasp,
        path,
        logged: logged_value,
        replayed: replayed_value,
    }
}

fn damaged_status(
    damage: &StageDamage,
    inputs: usize,
    outputs: usize,
    unverified_outputs: usize,
    unlogged_outputs: usize,
) -> StageStatus {
    StageStatus::Damaged {
        inputs,
        outputs,
        unverified_outputs,
        unlogged_outputs,
        lost_messages: damage.lost_messages,
        lost_is_exact: damage.lost_is_exact,
        damage: damage.description.clone(),
    }
}

/// Messages every stage but contour receives the same copy of (contour: the run info
/// only), kept from whichever log still has them, to stand in for a copy lost in damage.
#[derive(Default)]
struct Broadcast<'a> {
    run_info: Option<&'a Message>,
    model: Option<&'a Message>,
}

impl<'a> Broadcast<'a> {
    fn of(run: &'a RunRecording) -> Self {
        Self {
            run_info: run.first_message(|e| matches!(e, Event::RunInfo(_))),
            model: run.first_message(|e| matches!(e, Event::ObjectModel(_))),
        }
    }

    /// The copies `stage` receives, run info first.
    fn for_stage(&self, stage: Stage) -> Vec<&'a Message> {
        let model = match stage {
            Stage::Perturb | Stage::Worker | Stage::Aggregate => self.model,
            Stage::Plan | Stage::Contour => None,
        };
        self.run_info.into_iter().chain(model).collect()
    }
}

fn verify_stage(
    recording: &StageRecording,
    run_info: Option<&RunInfo>,
    broadcast: &Broadcast<'_>,
) -> Result<StageStatus, ReplayError> {
    let outputs = recording
        .entries
        .iter()
        .filter(|e| e.direction == Direction::Out)
        .count();
    if recording.stage == Stage::Plan {
        return Ok(StageStatus::Origin { outputs });
    }
    // The stage's own copy of the run info, or (lost in damage) another stage's: every
    // stage of a run receives the same one.
    let Some(info) = recording.run_info().or(run_info) else {
        if let Some(damage) = &recording.damage {
            // Nothing says how the stage was configured: nothing can be replayed.
            return Ok(damaged_status(damage, 0, 0, outputs, 0));
        }
        return Err(ReplayError::Missing(format!(
            "{}: the log has no run_info message",
            recording.label()
        )));
    };
    let intact_prefix = recording
        .damage
        .as_ref()
        .map_or(usize::MAX, StageDamage::intact_prefix);
    let mut machine = Machine::for_run(info, recording.stage, recording.instance.unwrap_or(0));
    let mut outbox = Outbox::new(
        &info.run_id,
        recording.stage,
        recording.instance.unwrap_or(0),
    );
    let mut pending: VecDeque<(Header, Event)> = VecDeque::new();
    let (mut inputs, mut compared) = (0, 0);
    let mut unverified = 0;
    let label = recording.label();
    let mut fed_schemas: Vec<&str> = Vec::new();
    for (index, entry) in recording.entries.iter().enumerate() {
        if index == intact_prefix {
            // Lost data ends the intact prefix. If the run info or the object model were
            // among the losses (and do not come later), feed the copy another stage logged,
            // so that the rest of the log can still be replayed and checked.
            let later: Vec<&str> = recording.entries[index..]
                .iter()
                .filter(|e| e.direction == Direction::In)
                .map(|e| e.message.header.schema.as_str())
                .collect();
            for m in broadcast.for_stage(recording.stage) {
                let schema = m.event.schema();
                if fed_schemas.contains(&schema) || later.contains(&schema) {
                    continue;
                }
                for event in machine.handle(m).unwrap_or_default() {
                    pending.push_back((outbox.header_for(&event), event));
                }
            }
        }
        match entry.direction {
            Direction::In => {
                inputs += 1;
                fed_schemas.push(entry.message.event.schema());
                // A stage error stopped the original too; the replay just stops producing.
                for event in machine.handle(&entry.message).unwrap_or_default() {
                    pending.push_back((outbox.header_for(&event), event));
                }
            }
            Direction::Out if index >= intact_prefix => {
                // After lost data the replay may lack inputs (and so number its outputs
                // differently), or the log may lack outputs: a logged output counts as
                // reproduced when the replay produced the same message, whatever its
                // sequence number; otherwise it is unverifiable, not a divergence.
                let logged = &entry.message;
                let wanted = normalized(&logged.event);
                let same = |(h, e): &(Header, Event)| {
                    h.schema == logged.header.schema
                        && h.key == logged.header.key
                        && h.run_id == logged.header.run_id
                        && normalized(e) == wanted
                };
                match pending.iter().position(same) {
                    Some(i) => {
                        pending.remove(i);
                        compared += 1;
                    }
                    None => unverified += 1,
                }
            }
            Direction::Out => {
                let logged = &entry.message;
                let Some((header, event)) = pending.pop_front() else {
                    return Ok(StageStatus::Diverged(divergence(&label, logged, None)));
                };
                if header != logged.header || normalized(&event) != normalized(&logged.event) {
                    return Ok(StageStatus::Diverged(divergence(
                        &label,
                        logged,
                        Some((&header, &event)),
                    )));
                }
                compared += 1;
            }
        }
    }
    if let Some(damage) = &recording.damage {
        Ok(damaged_status(
            damage,
            inputs,
            compared,
            unverified,
            pending.len(),
        ))
    } else if pending.is_empty() {
        Ok(StageStatus::Identical {
            inputs,
            outputs: compared,
        })
    } else {
        let (h, e) = &pending[0];
        Ok(StageStatus::Diverged(Divergence {
            stage: label,
            schema: h.schema.clone(),
            sequence: h.sequence,
            k: match e {
                Event::EvalResult(r) => Some(r.k),
                _ => None,
            },
            grasp: None,
            path: String::new(),
            logged: "nothing: the complete log ends here".into(),
            replayed: json_of(h, &normalized(e)).to_string(),
        }))
    }
}

/// Re-runs every stage on its logged inputs and compares with its logged outputs.
///
/// The [`outcome`](VerifyReport::outcome) is [`Outcome::Complete`] only when every
/// stage's log is complete, undamaged and reproduced; [`Outcome::Diverged`] when a stage
/// computes something else on inputs that were logged completely up to that point;
/// [`Outcome::Damaged`] otherwise (with every readable output checked).
pub fn verify(run: &RunRecording) -> Result<VerifyReport, ReplayError> {
    let run_info = run.run_info();
    let broadcast = Broadcast::of(run);
    let mut stages = Vec::new();
    for s in &run.stages {
        stages.push(StageVerification {
            stage: s.label(),
            file: s.path.clone(),
            complete: s.complete,
            problems: s.problems.clone(),
            undecodable: s.undecodable,
            rejected: s.rejected,
            status: verify_stage(s, run_info, &broadcast)?,
        });
    }
    let damaged = run.damage_report();
    let diverged = stages
        .iter()
        .any(|s| matches!(s.status, StageStatus::Diverged(_)));
    let outcome = if diverged {
        Outcome::Diverged
    } else if !damaged.is_empty()
        || stages
            .iter()
            .any(|s| matches!(s.status, StageStatus::Damaged { .. }))
    {
        Outcome::Damaged
    } else {
        Outcome::Complete
    };
    Ok(VerifyReport {
        run_dir: run.dir.clone(),
        outcome,
        stages,
        damaged,
        missing: missing(run),
        idle_workers: run.idle_workers(),
    })
}

/// What a (possibly damaged) run lacks.
pub fn missing(run: &RunRecording) -> Vec<String> {
    let mut out = Vec::new();
    for s in &run.stages {
        if let Some(d) = &s.damage {
            out.push(format!(
                "{}: the log is damaged ({}); {} messages were recovered",
                s.label(),
                d.description,
                s.entries.len()
            ));
        }
    }
    for label in run.absent_stages() {
        out.push(format!("{label}: the log is absent"));
    }
    if run.object_model().is_none() {
        out.push("no object model was logged".into());
    }
    if run.plan_result().is_none() {
        let folded = run.eval_results().len();
        let total = run
            .object_model()
            .map(|m| m.params.perturbations)
            .unwrap_or(0);
        out.push(format!(
            "no plan result was logged; {folded} of {total} perturbation results are present"
        ));
    }
    out
}

/// The result of [`aggregate_only`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Reaggregation {
    pub report: PlanReport,
    /// Perturbations the new fold asked for.
    pub requested: u64,
    /// The first `k` it needed that the logs do not have (a truncated or early-stopped run).
    pub missing_from: Option<u64>,
    /// Whether the logged plan result equals this one (same rule and `N` only).
    pub matches_logged: Option<bool>,
    /// `complete`; `damaged` when a result the fold needed, or the logged plan result to
    /// compare with, was lost in damaged logs; `diverged` when the fold differs from the
    /// logged plan result.
    pub outcome: Outcome,
    /// Each damaged, incomplete or absent log of the run.
    pub damaged: Vec<String>,
}

/// Folds the logged evaluation results again, with `stop_rule` and
/// `perturbations` replacing the run's own when given.
pub fn aggregate_only(
    run: &RunRecording,
    stop_rule: Option<StopRule>,
    perturbations: Option<usize>,
) -> Result<Reaggregation, ReplayError> {
    let event = run
        .object_model()
        .ok_or_else(|| lost_or_missing(run, "the logged object model"))?;
    let same_settings = stop_rule.is_none_or(|r| r == event.params.stop_rule)
        && perturbations.is_none_or(|n| n == event.params.perturbations);
    let mut model = event
        .to_model()
        .map_err(|e| ReplayError::Missing(format!("the logged model is invalid: {e}")))?;
    if let Some(rule) = stop_rule {
        model.params.stop_rule = rule;
    }
    if let Some(n) = perturbations {
        model.params.perturbations = n;
    }
    let results = run.eval_results();
    let nominal = model.evaluate_nominal();
    let (report, missing_from) = if model.params.policy.is_fixed() {
        fold_fixed(&model, &results, &nominal)?
    } else {
        fold_adaptive(&model, &results, &nominal)?
    };
    let matches_logged = (same_settings && missing_from.is_none())
        .then(|| run.plan_result().map(|p| p.report == report))
        .flatten();
    let damaged = run.damage_report();
    let outcome = if matches_logged == Some(false) {
        Outcome::Diverged
    } else if !damaged.is_empty()
        && (missing_from.is_some() || (same_settings && matches_logged.is_none()))
    {
        Outcome::Damaged
    } else {
        Outcome::Complete
    };
    Ok(Reaggregation {
        report,
        requested: model.params.perturbations as u64,
        missing_from,
        matches_logged,
        outcome,
        damaged,
    })
}

/// The verdicts of `grasps` (`None`: all, in order) in a logged result, or
/// `None` when the result lacks one of them.
fn logged_outcomes(
    r: &EvalResult,
    grasps: Option<&[u32]>,
    candidates: usize,
) -> Result<Option<Vec<pushgrasp_core::Outcome>>, ReplayError> {
    let all = r.outcomes().ok_or_else(|| {
        ReplayError::Missing(format!(
            "the logged result for k={} has unknown verdict codes",
            r.k
        ))
    })?;
    let picked = match (grasps, &r.grasps) {
        (None, None) => (all.len() == candidates).then_some(all),
        (Some(wanted), None) => wanted
            .iter()
            .map(|&g| all.get(g as usize).copied())
            .collect(),
        (wanted, Some(recorded)) => {
            let everything: Vec<u32> = (0..candidates as u32).collect();
            wanted
                .unwrap_or(&everything)
                .iter()
                .map(|g| {
                    recorded
                        .binary_search(g)
                        .ok()
                        .and_then(|i| all.get(i).copied())
                })
                .collect()
        }
    };
    Ok(picked)
}

/// The fold of a `fixed` run over the logged results: the report, and the
/// first `k` the logs lack.
fn fold_fixed(
    model: &pushgrasp_core::ObjectModel,
    results: &BTreeMap<u64, &EvalResult>,
    nominal: &[pushgrasp_core::Outcome],
) -> Result<(PlanReport, Option<u64>), ReplayError> {
    let candidates = model.candidates.len();
    let mut fold = Aggregator::new(model);
    let mut missing_from = None;
    while !fold.is_done() {
        let k = fold.next_k();
        let Some(outcomes) = results
            .get(&k)
            .map(|r| logged_outcomes(r, None, candidates))
            .transpose()?
            .flatten()
        else {
            missing_from = Some(k);
            break;
        };
        let r = results[&k];
        fold.add(&ShapeEvaluation {
            k,
            validity: r.validity,
            log_density: r.log_density,
            redraws: r.redraws,
            outcomes,
        });
    }
    Ok((fold.finish(nominal), missing_from))
}

/// The fold of an adaptive run over the logged results, deciding each round
/// as the aggregate stage does: the report, and the first `k` whose
/// allocated verdicts the logs lack.
fn fold_adaptive(
    model: &pushgrasp_core::ObjectModel,
    results: &BTreeMap<u64, &EvalResult>,
    nominal: &[pushgrasp_core::Outcome],
) -> Result<(PlanReport, Option<u64>), ReplayError> {
    let candidates = model.candidates.len();
    let mut fold = pushgrasp_core::allocation::AdaptiveAggregator::new(model)
        .map_err(|e| ReplayError::Missing(format!("the logged policy cannot run: {e}")))?;
    let mut missing_from = None;
    while let Some(allocation) = fold.allocation().cloned() {
        let k = fold.next_k();
        let Some(outcomes) = results
            .get(&k)
            .map(|r| logged_outcomes(r, allocation.grasps.as_deref(), candidates))
            .transpose()?
            .flatten()
        else {
            missing_from = Some(k);
            break;
        };
        let r = results[&k];
        fold.add(&ShapeEvaluation {
            k,
            validity: r.validity,
            log_density: r.log_density,
            redraws: r.redraws,
            outcomes,
        })
        .map_err(|e| ReplayError::Missing(e.to_string()))?;
    }
    Ok((fold.finish(nominal), missing_from))
}

/// The error for something the logs do not hold: [`ReplayError::Damaged`] when the run's
/// logs are damaged (it may have been lost), [`ReplayError::Missing`] otherwise.
fn lost_or_missing(run: &RunRecording, what: &str) -> ReplayError {
    let damaged = run.damage_report();
    if damaged.is_empty() {
        ReplayError::Missing(format!("the run has no {what}"))
    } else {
        ReplayError::Damaged(format!(
            "{what} is not in the readable logs; damaged: {}",
            damaged.join("; ")
        ))
    }
}

/// The first verdict a policy asked for that a recording does not hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct MissingVerdict {
    pub k: u64,
    /// `None`: the recording has no result for `k` at all.
    pub grasp: Option<u32>,
}

/// The result of [`aggregate_with_policy`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PolicyReaggregation {
    pub report: pushgrasp_core::allocation::AllocationReport,
    /// Where the policy ran out of recorded verdicts (the fold stops there).
    pub missing: Option<MissingVerdict>,
}

/// Runs allocation `policy` over the logged evaluation results in `k` order:
/// the counterfactual run of that policy on this recording. `perturbations`
/// and `stop_rule` replace the run's own when given.
pub fn aggregate_with_policy(
    run: &RunRecording,
    policy: pushgrasp_core::allocation::Policy,
    stop_rule: Option<StopRule>,
    perturbations: Option<usize>,
) -> Result<PolicyReaggregation, ReplayError> {
    use pushgrasp_core::allocation::Allocator;
    let event = run
        .object_model()
        .ok_or_else(|| ReplayError::Missing("the run has no logged object model".into()))?;
    let grasps = event.candidates.points.len();
    let limit = perturbations.unwrap_or(event.params.perturbations) as u64;
    let rule = stop_rule.unwrap_or(event.params.stop_rule);
    let mut fold = Allocator::new(policy, grasps, limit, event.params.seed, rule)
        .map_err(|e| ReplayError::Missing(e.to_string()))?;
    let results = run.eval_results();
    let mut missing = None;
    let mut flags = Vec::with_capacity(grasps);
    'fold: while !fold.is_done() {
        let k = fold.next_k();
        let Some(allocation) = fold.allocation().cloned() else {
            break;
        };
        let Some(r) = results.get(&k) else {
            missing = Some(MissingVerdict { k, grasp: None });
            break;
        };
        let recorded: Vec<u32> = r
            .grasps
            .clone()
            .unwrap_or_else(|| (0..grasps as u32).collect());
        let wanted: Vec<u32> = allocation
            .grasps
            .unwrap_or_else(|| (0..grasps as u32).collect());
        flags.clear();
        for g in wanted {
            let Ok(i) = recorded.binary_search(&g) else {
                missing = Some(MissingVerdict { k, grasp: Some(g) });
                break 'fold;
            };
            let code = r.verdicts.get(i).copied().unwrap_or(u8::MAX);
            let verdict = Verdict::from_code(code).ok_or_else(|| {
                ReplayError::Missing(format!(
                    "the logged result for k={k} has unknown verdict codes"
                ))
            })?;
            flags.push(verdict.is_success());
        }
        fold.add(&flags)
            .map_err(|e| ReplayError::Missing(e.to_string()))?;
    }
    Ok(PolicyReaggregation {
        report: fold.finish(),
        missing,
    })
}

/// One logged pair, explained with today's code.
#[derive(Debug, Clone)]
pub struct LoggedExplanation {
    pub model: pushgrasp_core::ObjectModel,
    pub part: Part,
    pub explanation: Explanation,
    /// The verdict the run logged for this pair, if its result was logged.
    pub logged_verdict: Option<Verdict>,
    /// `complete` when the logged verdict was found and agrees; `diverged` when it
    /// differs; `damaged` when it is not in the readable logs of a damaged run.
    pub outcome: Outcome,
    /// Each damaged, incomplete or absent log of the run.
    pub damaged: Vec<String>,
}

/// Explains grasp `grasp` on logged perturbation `k`.
pub fn explain_logged(
    run: &RunRecording,
    grasp: usize,
    k: u64,
) -> Result<LoggedExplanation, ReplayError> {
    let event = run
        .object_model()
        .ok_or_else(|| lost_or_missing(run, "the logged object model"))?;
    let model = event
        .to_model()
        .map_err(|e| ReplayError::Missing(format!("the logged model is invalid: {e}")))?;
    let candidate = model
        .candidates
        .grasps()
        .get(grasp)
        .copied()
        .ok_or_else(|| {
            ReplayError::Missing(format!(
                "grasp {grasp} does not exist: the run has {} candidates",
                model.candidates.len()
            ))
        })?;
    let perturbation = run
        .events()
        .find_map(|e| match e {
            // A run whose workers draw sends only the range: draw it as they did.
            Event::PerturbationBatch(b) if b.perturbations.is_empty() => (b.k_start..b.k_end)
                .contains(&k)
                .then(|| model.perturbation(k)),
            Event::PerturbationBatch(b) => b.perturbations.iter().find(|p| p.index == k).cloned(),
            _ => None,
        })
        .ok_or_else(|| {
            if run.is_damaged() {
                lost_or_missing(run, &format!("perturbation {k}"))
            } else {
                ReplayError::Missing(format!("perturbation {k} is not in the logs (not sampled)"))
            }
        })?;
    let part = Part::new(perturbation.vertices, perturbation.center_of_mass);
    let approach = Approach {
        origin: candidate.point,
        direction: candidate.direction,
    };
    let explanation = explain(&part, &approach, &model.push);
    let logged_verdict = run
        .eval_results()
        .get(&k)
        .and_then(|r| r.verdicts.get(grasp).copied())
        .and_then(Verdict::from_code);
    let damaged = run.damage_report();
    let outcome = match logged_verdict {
        Some(v) if v != explanation.outcome.verdict => Outcome::Diverged,
        Some(_) => Outcome::Complete,
        None if !damaged.is_empty() => Outcome::Damaged,
        None => Outcome::Complete,
    };
    Ok(LoggedExplanation {
        model,
        part,
        explanation,
        logged_verdict,
        outcome,
        damaged,
    })
}
