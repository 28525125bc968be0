//! The station's core: a bounded queue in front of one runner thread, the cache of repeated
//! parts, cancellation by request id, the answers kept for `GET /v1/runs/{id}`, retention of
//! run directories, the event log and the metrics. The interfaces ([`crate::ipc`],
//! [`crate::http`]) only decode, [`Station::submit`] and send back what they are given.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::backend::Backend;
use crate::metrics::Metrics;
use crate::wire::{
    ErrorKind, PlanCall, StationBlock, StationRequest, StationResponse, StationStatus, to_cbor,
};

/// Answers kept for `GET /v1/runs/{id}`.
const ANSWERS_KEPT: usize = 1024;
/// What a busy answer asks the client to wait.
const BUSY_RETRY: Duration = Duration::from_secs(1);

/// How a station is set up.
#[derive(Debug, Clone)]
pub struct StationConfig {
    /// `[a-z0-9-]`, 1 to [`MAX_NAME_LEN`] characters; names its services and run ids.
    pub name: String,
    /// Requests that may wait (`--queue`); one more may be running.
    pub queue: usize,
    /// Answers kept in the cache of repeated parts (0: no cache).
    pub cache_entries: usize,
    /// Record every run to `DIR/<run-id>/`.
    pub record_dir: Option<PathBuf>,
    /// Keep only the last N run directories of this station in `record_dir`.
    pub retain: Option<usize>,
    /// Evaluation workers per run.
    pub workers: u32,
}

/// Longest station name.
pub const MAX_NAME_LEN: usize = 20;

/// Checks a station name: `[a-z0-9-]`, 1 to [`MAX_NAME_LEN`] characters.
///
/// # Errors
/// A message saying what is wrong.
pub fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > MAX_NAME_LEN {
        return Err(format!(
            "station name `{name}` must have 1 to {MAX_NAME_LEN} characters"
        ));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
    {
        return Err(format!(
            "station name `{name}` may only contain lower-case letters, digits and `-`"
        ));
    }
    Ok(())
}

/// One request as the planner sees it.
pub struct Job<'a> {
    /// The run id the planner must use (unique per station).
    pub run_id: String,
    /// Set when the request is cancelled or the station shuts down.
    pub cancel: Arc<AtomicBool>,
    /// When the answer is due (`deadline_ms` after arrival).
    pub deadline: Option<Instant>,
    pub record_dir: Option<PathBuf>,
    pub workers: u32,
    pub backend: &'a dyn Backend,
}

/// A planned request.
#[derive(Debug, Clone)]
pub struct Planned {
    /// The `plan --json` document.
    pub result: serde_json::Value,
    /// The text `plan` prints.
    pub text: String,
    pub run_dir: Option<PathBuf>,
    /// Stopped by the deadline: `result` is the best so far.
    pub deadline_hit: bool,
}

/// A request that was not planned.
#[derive(Debug, Clone)]
pub struct Failure {
    pub kind: ErrorKind,
    pub message: String,
}

/// Turns a request into a result: the binary's `plan` code (shape loading, parameters, the
/// run, the document), so that a station answer is what `plan` prints.
pub trait Planner: Send + Sync {
    /// Plans `call` as `job` says.
    ///
    /// # Errors
    /// A [`Failure`] with the kind and message `plan` would give.
    fn plan(&self, call: &PlanCall, job: &Job<'_>) -> Result<Planned, Failure>;
}

/// Which interface a request came through (a label of events and metrics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interface {
    Ipc,
    Http,
}

impl Interface {
    pub fn label(self) -> &'static str {
        match self {
            Interface::Ipc => "iceoryx2",
            Interface::Http => "http",
        }
    }
}

/// Receives the one answer to a submitted request (from any thread).
/// Shared: the station keeps each answer (for `GET /v1/runs/{id}`) as it is handed on.
pub type Reply = Box<dyn FnOnce(Arc<StationResponse>) + Send>;

struct Queued {
    call: PlanCall,
    interface: Interface,
    arrived: Instant,
    cancel: Arc<AtomicBool>,
    reply: Reply,
}

struct Running {
    request_id: String,
    cancel: Arc<AtomicBool>,
}

#[derive(Default)]
struct State {
    queue: VecDeque<Queued>,
    running: Option<Running>,
    closing: bool,
    /// Answers by run id, oldest first in `answer_order`.
    answers: HashMap<String, Arc<StationResponse>>,
    answer_order: VecDeque<String>,
    /// Request id -> run id of its answer.
    by_request: HashMap<String, String>,
    cache: Cache,
    /// This station's run directories, oldest first (for `--retain`).
    run_dirs: VecDeque<PathBuf>,
}

/// The cache of repeated parts: the answer by the request's bytes without its id and
/// deadline, least recently used out first.
#[derive(Default)]
struct Cache {
    capacity: usize,
    entries: HashMap<Vec<u8>, (u64, Planned, String)>,
    clock: u64,
}

impl Cache {
    fn get(&mut self, key: &[u8]) -> Option<(Planned, String)> {
        self.clock += 1;
        let clock = self.clock;
        self.entries.get_mut(key).map(|(used, planned, run_id)| {
            *used = clock;
            (planned.clone(), run_id.clone())
        })
    }

    fn put(&mut self, key: Vec<u8>, planned: Planned, run_id: String) {
        if self.capacity == 0 {
            return;
        }
        self.clock += 1;
        self.entries.insert(key, (self.clock, planned, run_id));
        while self.entries.len() > self.capacity {
            let oldest = self
                .entries
                .iter()
                .min_by_key(|(_, (used, _, _))| *used)
                .map(|(k, _)| k.clone());
            match oldest {
                Some(k) => self.entries.remove(&k),
                None => break,
            };
        }
    }
}

/// The key of a request in the cache: everything but its id, deadline and output options
/// that do not change the result.
fn cache_key(call: &PlanCall) -> Vec<u8> {
    let mut keyed = call.clone();
    keyed.request_id.clear();
    keyed.deadline_ms = None;
    to_cbor(&keyed)
}

struct Shared {
    config: StationConfig,
    planner: Box<dyn Planner>,
    backend: Box<dyn Backend>,
    state: Mutex<State>,
    wake: Condvar,
    metrics: Metrics,
    started: Instant,
    sequence: AtomicU64,
    answered: AtomicU64,
    failed: AtomicU64,
    busy: AtomicU64,
    cache_hits: AtomicU64,
    http: Mutex<Option<String>>,
    journal: Option<Mutex<std::fs::File>>,
}

/// A running station core. Cloning gives another handle to the same station.
#[derive(Clone)]
pub struct Station {
    shared: Arc<Shared>,
    runner: Arc<Mutex<Option<std::thread::JoinHandle<()>>>>,
}

impl Station {
    /// Starts the runner thread.
    ///
    /// # Errors
    /// The station journal (in `record_dir`) cannot be opened.
    pub fn start(
        config: StationConfig,
        planner: Box<dyn Planner>,
        backend: Box<dyn Backend>,
    ) -> std::io::Result<Station> {
        let mut state = State {
            cache: Cache {
                capacity: config.cache_entries,
                ..Cache::default()
            },
            ..State::default()
        };
        let journal = match &config.record_dir {
            Some(dir) => {
                std::fs::create_dir_all(dir)?;
                state.run_dirs = existing_run_dirs(dir, &config.name);
                let file = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(dir.join(format!("station-{}.jsonl", config.name)))?;
                Some(Mutex::new(file))
            }
            None => None,
        };
        let shared = Arc::new(Shared {
            metrics: Metrics::new(),
            config,
            planner,
            backend,
            state: Mutex::new(state),
            wake: Condvar::new(),
            started: Instant::now(),
            sequence: AtomicU64::new(0),
            answered: AtomicU64::new(0),
            failed: AtomicU64::new(0),
            busy: AtomicU64::new(0),
            cache_hits: AtomicU64::new(0),
            http: Mutex::new(None),
            journal,
        });
        shared.enforce_retention();
        let runner = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("station-runner".into())
                .spawn(move || shared.run_requests())?
        };
        event(
            "started",
            serde_json::json!({
                "name": shared.config.name,
                "backend": shared.backend.name(),
                "workers": shared.config.workers,
                "queue": shared.config.queue,
            }),
        );
        Ok(Station {
            shared,
            runner: Arc::new(Mutex::new(Some(runner))),
        })
    }

    /// The station's configuration.
    pub fn config(&self) -> &StationConfig {
        &self.shared.config
    }

    /// Handles one request; `reply` gets its answer exactly once (at once for a cancel, a
    /// status, a cached part, a full queue; after the run otherwise).
    pub fn submit(&self, request: StationRequest, interface: Interface, reply: Reply) {
        match request {
            StationRequest::Plan(call) => self.shared.submit_plan(*call, interface, reply),
            StationRequest::Cancel { request_id } => {
                let found = self.shared.cancel(&request_id);
                reply(Arc::new(StationResponse::Cancelled { request_id, found }));
            }
            StationRequest::Status => reply(Arc::new(StationResponse::Status(self.status()))),
        }
    }

    /// Answers a request that could not be decoded (and counts it).
    pub fn bad_request(&self, interface: Interface, message: String) -> StationResponse {
        self.shared
            .metrics
            .count(interface.label(), "bad_request", None);
        event(
            "rejected",
            serde_json::json!({ "interface": interface.label(), "message": message }),
        );
        StationResponse::Error {
            request_id: String::new(),
            kind: ErrorKind::BadRequest,
            code: ErrorKind::BadRequest.exit_code(),
            message,
            retry_after_ms: None,
        }
    }

    /// The answer recorded for a run id or a request id.
    pub fn answer(&self, id: &str) -> Option<StationResponse> {
        let state = self.shared.lock();
        let run_id = state.by_request.get(id).map_or(id, String::as_str);
        state.answers.get(run_id).map(|a| StationResponse::clone(a))
    }

    /// What `station status` shows.
    pub fn status(&self) -> StationStatus {
        let s = &self.shared;
        let state = s.lock();
        StationStatus {
            name: s.config.name.clone(),
            pid: std::process::id(),
            backend: s.backend.name().to_string(),
            workers: s.config.workers,
            uptime_s: s.started.elapsed().as_secs_f64(),
            queued: state.queue.len(),
            queue_capacity: s.config.queue,
            running: state.running.as_ref().map(|r| r.request_id.clone()),
            answered: s.answered.load(Ordering::Relaxed),
            failed: s.failed.load(Ordering::Relaxed),
            rejected_busy: s.busy.load(Ordering::Relaxed),
            cache_hits: s.cache_hits.load(Ordering::Relaxed),
            cache_entries: state.cache.entries.len(),
            restarts: s.backend.restarts(),
            processes: s
                .backend
                .processes()
                .into_iter()
                .map(|(name, pid)| crate::wire::StageProcess { name, pid })
                .collect(),
            http: s.http.lock().ok().and_then(|h| h.clone()),
            problem: s.backend.problem(),
        }
    }

    /// Why the station cannot serve requests (shutting down, or its backend gave up), if it
    /// cannot.
    pub fn problem(&self) -> Option<String> {
        if self.shared.lock().closing {
            return Some("the station is shutting down".into());
        }
        self.shared.backend.problem()
    }

    /// The metrics in the Prometheus text format.
    pub fn metrics_text(&self) -> String {
        let queued = self.shared.lock().queue.len();
        self.shared
            .metrics
            .encode(queued, self.shared.backend.restarts())
    }

    /// Notes the HTTP address for `status`.
    pub fn set_http_address(&self, address: String) {
        if let Ok(mut h) = self.shared.http.lock() {
            *h = Some(address);
        }
    }

    /// Stops intake, cancels every queued request and the running one (which finishes its
    /// recording), waits for the runner and shuts the backend down.
    pub fn shutdown(&self) {
        let queued: Vec<Queued> = {
            let mut state = self.shared.lock();
            if state.closing {
                Vec::new()
            } else {
                state.closing = true;
                if let Some(r) = &state.running {
                    r.cancel.store(true, Ordering::Relaxed);
                }
                state.queue.drain(..).collect()
            }
        };
        self.shared.wake.notify_all();
        for q in queued {
            let request_id = q.call.request_id.clone();
            self.shared.finish_failed(
                q,
                Failure {
                    kind: ErrorKind::ShuttingDown,
                    message: "the station is shutting down; the request was not run".into(),
                },
                &request_id,
            );
        }
        let runner = self.runner.lock().ok().and_then(|mut r| r.take());
        if let Some(runner) = runner {
            let _ = runner.join();
            self.shared.backend.shutdown();
            event(
                "stopped",
                serde_json::json!({
                    "name": self.shared.config.name,
                    "answered": self.shared.answered.load(Ordering::Relaxed),
                }),
            );
        }
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock leaves consistent data (every update is one step).
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn submit_plan(&self, mut call: PlanCall, interface: Interface, reply: Reply) {
        let arrived = Instant::now();
        if call.request_id.is_empty() {
            call.request_id = format!(
                "{}-req-{}",
                self.config.name,
                self.sequence.fetch_add(1, Ordering::Relaxed)
            );
        }
        event(
            "received",
            serde_json::json!({ "request_id": call.request_id, "interface": interface.label() }),
        );
        let key = (self.config.cache_entries > 0).then(|| cache_key(&call));
        let mut state = self.lock();
        if state.closing {
            drop(state);
            let request_id = call.request_id.clone();
            return self.reject(
                interface,
                reply,
                request_id,
                ErrorKind::ShuttingDown,
                "the station is shutting down".into(),
            );
        }
        if let Some((planned, run_id)) = key.and_then(|key| state.cache.get(&key)) {
            drop(state);
            self.cache_hits.fetch_add(1, Ordering::Relaxed);
            let queued = Queued {
                call,
                interface,
                arrived,
                cancel: Arc::default(),
                reply,
            };
            return self.finish_planned(queued, planned, run_id, 0.0, true);
        }
        if state.queue.len() >= self.config.queue {
            drop(state);
            self.busy.fetch_add(1, Ordering::Relaxed);
            let request_id = call.request_id.clone();
            return self.reject(
                interface,
                reply,
                request_id,
                ErrorKind::Busy,
                format!(
                    "the station is busy: {} requests are waiting; try again later",
                    self.config.queue
                ),
            );
        }
        state.queue.push_back(Queued {
            call,
            interface,
            arrived,
            cancel: Arc::default(),
            reply,
        });
        drop(state);
        self.wake.notify_one();
    }

    fn reject(
        &self,
        interface: Interface,
        reply: Reply,
        request_id: String,
        kind: ErrorKind,
        message: String,
    ) {
        let outcome = kind_label(kind);
        self.metrics.count(interface.label(), outcome, None);
        event(
            "answered",
            serde_json::json!({
                "request_id": request_id, "interface": interface.label(),
                "outcome": outcome, "message": message,
            }),
        );
        reply(Arc::new(StationResponse::Error {
            request_id,
            kind,
            code: kind.exit_code(),
            retry_after_ms: (kind == ErrorKind::Busy).then(|| BUSY_RETRY.as_millis() as u64),
            message,
        }));
    }

    fn cancel(&self, request_id: &str) -> bool {
        let mut state = self.lock();
        if let Some(running) = &state.running
            && running.request_id == request_id
        {
            running.cancel.store(true, Ordering::Relaxed);
            event(
                "cancel",
                serde_json::json!({ "request_id": request_id, "state": "running" }),
            );
            return true;
        }
        let position = state
            .queue
            .iter()
            .position(|q| q.call.request_id == request_id);
        let Some(queued) = position.and_then(|i| state.queue.remove(i)) else {
            return false;
        };
        drop(state);
        event(
            "cancel",
            serde_json::json!({ "request_id": request_id, "state": "queued" }),
        );
        self.finish_failed(
            queued,
            Failure {
                kind: ErrorKind::Cancelled,
                message: "the request was cancelled by the client before it ran".into(),
            },
            request_id,
        );
        true
    }

    /// The runner thread: one request at a time, in arrival order.
    fn run_requests(&self) {
        loop {
            let queued = {
                let mut state = self.lock();
                loop {
                    if let Some(q) = state.queue.pop_front() {
                        state.running = Some(Running {
                            request_id: q.call.request_id.clone(),
                            cancel: q.cancel.clone(),
                        });
                        break q;
                    }
                    if state.closing {
                        return;
                    }
                    state = self
                        .wake
                        .wait_timeout(state, Duration::from_millis(500))
                        .map(|(s, _)| s)
                        .unwrap_or_else(|p| p.into_inner().0);
                }
            };
            self.run_one(queued);
            self.lock().running = None;
        }
    }

    fn run_one(&self, queued: Queued) {
        let run_id = self.next_run_id();
        let started = Instant::now();
        let queue_wait_ms = ms(started - queued.arrived);
        let job = Job {
            run_id: run_id.clone(),
            cancel: queued.cancel.clone(),
            deadline: queued
                .call
                .deadline_ms
                .map(|d| queued.arrived + Duration::from_millis(d)),
            record_dir: self.config.record_dir.clone(),
            workers: self.config.workers,
            backend: self.backend.as_ref(),
        };
        let restarts_before = self.backend.restarts();
        let outcome = self.planner.plan(&queued.call, &job);
        let restarts = self.backend.restarts();
        if restarts > restarts_before {
            event(
                "restart",
                serde_json::json!({
                    "request_id": queued.call.request_id, "run_id": run_id,
                    "restarted": restarts - restarts_before, "restarts": restarts,
                }),
            );
        }
        if self.config.record_dir.is_some() {
            let dir = match &outcome {
                Ok(p) => p.run_dir.clone(),
                Err(_) => None,
            };
            self.note_run_dir(dir, &run_id);
        }
        match outcome {
            Ok(planned) => {
                // The document is large: copied only for a cache that keeps it.
                if !planned.deadline_hit && self.config.cache_entries > 0 {
                    let key = cache_key(&queued.call);
                    self.lock().cache.put(key, planned.clone(), run_id.clone());
                }
                self.finish_planned(queued, planned, run_id, queue_wait_ms, false);
            }
            Err(failure) => {
                let request_id = queued.call.request_id.clone();
                self.finish_failed(queued, failure, &request_id);
            }
        }
    }

    fn next_run_id(&self) -> String {
        let now = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default();
        format!(
            "{}-{}-{:06}",
            self.config.name,
            now.as_secs(),
            self.sequence.fetch_add(1, Ordering::Relaxed)
        )
    }

    fn finish_planned(
        &self,
        queued: Queued,
        planned: Planned,
        run_id: String,
        queue_wait_ms: f64,
        cached: bool,
    ) {
        let latency = queued.arrived.elapsed();
        let request_id = queued.call.request_id.clone();
        let block = StationBlock {
            run_id: run_id.clone(),
            queue_wait_ms,
            latency_ms: ms(latency),
            cached,
            deadline_hit: planned.deadline_hit,
            run_dir: planned.run_dir.as_ref().map(|d| d.display().to_string()),
        };
        let outcome = match (cached, planned.deadline_hit) {
            (true, _) => "cached",
            (false, true) => "deadline",
            (false, false) => "planned",
        };
        self.answered.fetch_add(1, Ordering::Relaxed);
        self.metrics
            .count(queued.interface.label(), outcome, Some(latency));
        let line = serde_json::json!({
            "request_id": request_id, "run_id": run_id, "interface": queued.interface.label(),
            "outcome": outcome, "latency_ms": block.latency_ms,
            "queue_wait_ms": block.queue_wait_ms, "cached": cached,
            "deadline_hit": planned.deadline_hit,
        });
        self.journal(&line);
        event("answered", line);
        let response = Arc::new(StationResponse::Planned {
            request_id: request_id.clone(),
            result: planned.result,
            text: planned.text,
            station: block,
        });
        let answer_id = if cached {
            format!("{run_id}+{request_id}")
        } else {
            run_id
        };
        self.keep_answer(answer_id, request_id, response.clone());
        (queued.reply)(response);
    }

    fn finish_failed(&self, queued: Queued, failure: Failure, request_id: &str) {
        let latency = queued.arrived.elapsed();
        let outcome = kind_label(failure.kind);
        self.failed.fetch_add(1, Ordering::Relaxed);
        self.metrics
            .count(queued.interface.label(), outcome, Some(latency));
        let line = serde_json::json!({
            "request_id": request_id, "interface": queued.interface.label(),
            "outcome": outcome, "latency_ms": ms(latency), "message": failure.message,
        });
        self.journal(&line);
        event("answered", line);
        let response = Arc::new(StationResponse::Error {
            request_id: request_id.to_string(),
            kind: failure.kind,
            code: failure.kind.exit_code(),
            message: failure.message,
            retry_after_ms: None,
        });
        self.keep_answer(
            format!("failed+{request_id}"),
            request_id.to_string(),
            response.clone(),
        );
        (queued.reply)(response);
    }

    fn keep_answer(&self, id: String, request_id: String, response: Arc<StationResponse>) {
        let mut state = self.lock();
        state.by_request.insert(request_id, id.clone());
        if state.answers.insert(id.clone(), response).is_none() {
            state.answer_order.push_back(id);
        }
        while state.answer_order.len() > ANSWERS_KEPT {
            if let Some(old) = state.answer_order.pop_front() {
                state.answers.remove(&old);
            }
        }
        if state.by_request.len() > 2 * ANSWERS_KEPT {
            let State {
                by_request,
                answers,
                ..
            } = &mut *state;
            by_request.retain(|_, run| answers.contains_key(run));
        }
    }

    fn journal(&self, line: &serde_json::Value) {
        use std::io::Write as _;
        if let Some(journal) = &self.journal
            && let Ok(mut file) = journal.lock()
            && let Err(e) = writeln!(file, "{line}")
        {
            event(
                "journal_error",
                serde_json::json!({ "message": e.to_string() }),
            );
        }
    }

    /// Notes a new run directory (a failed run may have left one too) and enforces `--retain`.
    fn note_run_dir(&self, dir: Option<PathBuf>, run_id: &str) {
        let dir = dir.or_else(|| {
            let dir = self.config.record_dir.as_ref()?.join(run_id);
            dir.is_dir().then_some(dir)
        });
        if let Some(dir) = dir {
            self.lock().run_dirs.push_back(dir);
        }
        self.enforce_retention();
    }

    fn enforce_retention(&self) {
        let Some(retain) = self.config.retain else {
            return;
        };
        let doomed: Vec<PathBuf> = {
            let mut state = self.lock();
            let excess = state.run_dirs.len().saturating_sub(retain);
            state.run_dirs.drain(..excess).collect()
        };
        for dir in doomed {
            match std::fs::remove_dir_all(&dir) {
                Ok(()) => event(
                    "retention",
                    serde_json::json!({ "removed": dir.display().to_string() }),
                ),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => event(
                    "retention_error",
                    serde_json::json!({ "dir": dir.display().to_string(), "message": e.to_string() }),
                ),
            }
        }
    }
}

/// The run directories a station of this name left in `dir` before, oldest first (their
/// names, `<name>-<unix seconds>-<sequence>`, sort by time).
fn existing_run_dirs(dir: &Path, name: &str) -> VecDeque<PathBuf> {
    let head = format!("{name}-");
    let mut found = BTreeMap::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for entry in entries.flatten() {
            let file_name = entry.file_name().to_string_lossy().to_string();
            let Some(rest) = file_name.strip_prefix(&head) else {
                continue;
            };
            let mut parts = rest.split('-');
            let (Some(secs), Some(seq), None) = (parts.next(), parts.next(), parts.next()) else {
                continue;
            };
            let (Ok(secs), Ok(seq)) = (secs.parse::<u64>(), seq.parse::<u64>()) else {
                continue;
            };
            if entry.path().is_dir() {
                found.insert((secs, seq), entry.path());
            }
        }
    }
    found.into_values().collect()
}

fn kind_label(kind: ErrorKind) -> &'static str {
    match kind {
        ErrorKind::BadRequest => "bad_request",
        ErrorKind::InvalidInput => "invalid_input",
        ErrorKind::Busy => "busy",
        ErrorKind::Cancelled => "cancelled",
        ErrorKind::Failed => "failed",
        ErrorKind::ShuttingDown => "shutting_down",
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1000.0
}

/// One line of the station's event log on stderr: `{"type": ..., "time_unix_ms": ..., "data": ...}`.
pub fn event(kind: &str, data: serde_json::Value) {
    let time = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0);
    let line = serde_json::json!({ "type": kind, "time_unix_ms": time, "data": data });
    eprintln!("{line}");
}
