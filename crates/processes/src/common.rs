//! What every stage process shares: options, errors, the wrapper's own
//! inputs, peer watching.

use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use pushgrasp_events::{Message, RunInfo, Stage, decode};
use pushgrasp_ipc::{IpcConfig, IpcError, IpcNode, Role};
use pushgrasp_pipeline::{HostError, Recorder, StageHost, StageMachine};

/// How a stage process was started.
#[derive(Debug, Clone)]
pub struct StageOptions {
    /// The run's transport (from the environment the supervisor set).
    pub ipc: IpcConfig,
    /// Record to `DIR/<run-id>/`.
    pub record_dir: Option<PathBuf>,
    /// Serve one run after another, as commands on standard input say
    /// ([`crate::commands`]), instead of the one run read from it at start.
    pub warm: bool,
}

/// Why a stage process stopped with an error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProcessError {
    #[error("bad start-up input: {0}")]
    Bootstrap(String),
    #[error("shared-memory transport: {0}")]
    Ipc(#[from] pushgrasp_ipc::IpcError),
    #[error(transparent)]
    Host(#[from] HostError),
    #[error("could not create the log: {0}")]
    Record(#[from] pushgrasp_log::Error),
    #[error("the {0} stage died")]
    PeerDied(String),
    #[error("{0}")]
    Failed(String),
    /// A contour, perturb or aggregate process died during a warm run (the
    /// description): the run failed and every stage process was started again.
    #[error("{0}; the run failed and the stages were started again")]
    StageRestarted(String),
    #[error("interrupted: the run was cancelled")]
    Cancelled,
    /// The request cannot be planned (the contour stage's answer); the stages stay up.
    #[error("{0}")]
    InvalidRequest(String),
}

/// The periodic tick of every stage loop (the pipeline's driver clock).
pub use pushgrasp_pipeline::TICK;

/// How soon a stage looks again while it waits for something that arrives
/// without a wake-up (a model's history sample, a work server starting).
pub const RETRY_SLEEP: Duration = Duration::from_millis(5);

/// The longest a stage sleeps without a wake-up.
pub const MAX_SLEEP: Duration = Duration::from_millis(500);

/// How long a driver waiting for its run's events may sleep: until the
/// run's deadline if one is still to be sent (at least 1 ms, so a passed
/// deadline does not spin), otherwise [`MAX_SLEEP`].
pub fn sleep_before_deadline(deadline: Option<std::time::Instant>, sent: bool) -> Duration {
    match deadline {
        Some(d) if !sent => d
            .saturating_duration_since(std::time::Instant::now())
            .min(MAX_SLEEP)
            .max(Duration::from_millis(1)),
        _ => MAX_SLEEP,
    }
}

/// The recorder of a stage, if recording.
pub fn recorder(
    options: &StageOptions,
    info: &RunInfo,
    stage: Stage,
    instance: Option<u32>,
) -> Result<Option<Recorder>, ProcessError> {
    Ok(match &options.record_dir {
        Some(dir) => Some(Recorder::create(dir, info, stage, instance)?),
        None => None,
    })
}

/// The environment variable through which the supervisor tells a stage its pid, so a stage
/// whose supervisor died before the stage even started notices at once.
pub const SUPERVISOR_PID_ENV: &str = "PUSHGRASP_SUPERVISOR_PID";

static SUPERVISOR: OnceLock<u32> = OnceLock::new();

/// Prepares a stage process for the death of its supervisor, before anything else:
/// installs the termination handler (so a SIGTERM is a clean stop from now on), asks the
/// kernel for a SIGTERM when the parent dies (`PR_SET_PDEATHSIG`), and records which
/// process the parent must be. Returns whether the supervisor is already gone.
pub fn watch_supervisor() -> bool {
    pushgrasp_ipc::termination_requested();
    let _ = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM);
    let expected = std::env::var(SUPERVISOR_PID_ENV)
        .ok()
        .and_then(|s| s.parse::<u32>().ok())
        .unwrap_or_else(std::os::unix::process::parent_id);
    let _ = SUPERVISOR.set(expected);
    // Checked after arming the signal: a parent that died before is caught here.
    supervisor_gone()
}

/// Whether this process has been orphaned (its parent is not the supervisor any more).
pub fn supervisor_gone() -> bool {
    let expected = *SUPERVISOR.get_or_init(std::os::unix::process::parent_id);
    std::os::unix::process::parent_id() != expected
}

/// Starts a watchdog thread that ends this process once its supervisor has been gone
/// for `limit`, whatever the stage's own loop is doing (it may be blocked).
pub fn exit_when_orphaned_for(limit: Duration) {
    let spawned = std::thread::Builder::new()
        .name("orphan-watchdog".into())
        .spawn(move || {
            let mut gone_since: Option<Instant> = None;
            loop {
                std::thread::sleep(Duration::from_millis(200));
                if !supervisor_gone() {
                    continue;
                }
                let since = *gone_since.get_or_insert_with(Instant::now);
                if since.elapsed() >= limit {
                    eprintln!(
                        "error: the supervisor is gone and this stage did not stop within {} s; exiting",
                        limit.as_secs()
                    );
                    std::process::exit(1);
                }
            }
        });
    if let Err(e) = spawned {
        eprintln!("warning: no orphan watchdog: {e}");
    }
}

/// Removes the run's shared memory after the supervisor died: nobody else will. Every
/// orphan calls it after dropping its node; [`pushgrasp_ipc::cleanup_prefix`] refuses while
/// another node of the run is alive, so it retries until the last orphan succeeds, for at
/// most `limit`.
pub fn remove_orphaned_run(ipc: &IpcConfig, limit: Duration) {
    let deadline = Instant::now() + limit;
    loop {
        let done = match pushgrasp_ipc::cleanup_prefix(ipc) {
            Ok(_) => pushgrasp_ipc::leftover_files(ipc).is_ok_and(|left| left.is_empty()),
            Err(IpcError::PrefixInUse { .. }) => false,
            Err(_) => false,
        };
        if done || Instant::now() >= deadline {
            return;
        }
        std::thread::sleep(Duration::from_millis(25));
    }
}

/// Watches the processes a stage depends on; `Err` once one of them is gone.
///
/// The supervisor is the parent process: when it is gone (the stage was
/// reparented), the stage stops. Other peers count as gone after they were
/// seen alive and then were missing from iceoryx2's node list for a while
/// (the list can briefly miss a live node while others start or are cleaned
/// up); a dead server or subscriber is also reported by the transport itself.
pub struct Dependencies {
    watched: Vec<(Role, bool, u32)>,
    calls: u32,
}

/// The node list is read on every this many checks (it costs a directory scan).
const LIST_EVERY: u32 = 5;

/// Consecutive node-list reads a peer must be missing from to count as dead.
const MISSES_FOR_DEATH: u32 = 4;

impl Dependencies {
    pub fn new(roles: impl IntoIterator<Item = Role>) -> Dependencies {
        Dependencies {
            watched: roles
                .into_iter()
                .filter(|r| *r != Role::Plan)
                .map(|r| (r, false, 0))
                .collect(),
            calls: 0,
        }
    }

    /// Fails if the supervisor is gone. Cheap: call it on every tick, whatever the stage
    /// is doing (also after its own work is done).
    pub fn check_supervisor(&self) -> Result<(), ProcessError> {
        if supervisor_gone() {
            return Err(ProcessError::PeerDied("plan".into()));
        }
        Ok(())
    }

    /// Runs a dead-node cleanup and fails if the supervisor or a watched peer is gone.
    pub fn check(&mut self, node: &IpcNode) -> Result<(), ProcessError> {
        self.check_supervisor()?;
        self.calls += 1;
        if !self.calls.is_multiple_of(LIST_EVERY) {
            return Ok(());
        }
        node.cleanup_dead_nodes();
        let peers = node.peers()?;
        for (role, seen, misses) in &mut self.watched {
            let name = role.node_name();
            let alive = peers
                .iter()
                .any(|p| p.name == name && p.liveness == pushgrasp_ipc::Liveness::Alive);
            if alive {
                *seen = true;
                *misses = 0;
            } else if *seen {
                *misses += 1;
                if *misses >= MISSES_FOR_DEATH {
                    return Err(ProcessError::PeerDied(name));
                }
            }
        }
        Ok(())
    }
}

/// Decodes received bytes and keeps only a message this stage admits (its run, from the
/// stage that may send it). Garbage and refused messages are logged on the stage's
/// `rejected` channel and give `None`.
pub fn accept<M: StageMachine>(
    host: &mut StageHost<M>,
    bytes: &[u8],
) -> Result<Option<Message>, ProcessError> {
    match decode(bytes) {
        Ok(message) => Ok(host.admit(&message, bytes)?.then_some(message)),
        Err(_) => {
            // Logs it as rejected.
            host.deliver(bytes)?;
            Ok(None)
        }
    }
}

/// Hands one received message to the host. A message the stage cannot use
/// (a stage error) has been logged; it is reported and skipped, so that a
/// foreign or stale publisher cannot take the stage down.
pub fn deliver<M: pushgrasp_pipeline::StageMachine>(
    host: &mut pushgrasp_pipeline::StageHost<M>,
    message: Option<&Message>,
    bytes: &[u8],
) -> Result<Vec<pushgrasp_pipeline::Outgoing>, ProcessError> {
    let result = match message {
        Some(m) => host.deliver_message(m, bytes),
        None => host.deliver(bytes),
    };
    match result {
        Ok(out) => Ok(out),
        Err(HostError::Stage(e)) => {
            eprintln!(
                "warning: {} ignored a message: {e}",
                host.machine().stage().name()
            );
            Ok(Vec::new())
        }
        Err(e) => Err(e.into()),
    }
}
