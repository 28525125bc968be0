//! One iceoryx2 node per process, named after the process's role; peers and liveness.

use std::fmt;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::{CallbackProgression, Node, NodeBuilder, NodeName, NodeState, ipc};
use iceoryx2_bb_posix::signal::SignalHandler;

use crate::config::IpcConfig;
use crate::error::{IpcError, Result};

/// Longest custom role name.
pub const MAX_ROLE_LEN: usize = 64;

/// The role of a process; its node is named after it (`contour`, `perturb`, `worker-3`,
/// `aggregate`, `plan`). Several nodes may carry the same name (a restarted worker next to the
/// not yet cleaned-up node of its crashed predecessor).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[non_exhaustive]
pub enum Role {
    /// The contour stage (publishes the object model).
    Contour,
    /// The perturbation stage (the only work server).
    Perturb,
    /// Evaluation worker number `n`.
    Worker(u32),
    /// The aggregation stage (the results subscriber).
    Aggregate,
    /// The planning front end that starts the stages of a run.
    Plan,
    /// Any other name made of `[a-z0-9-]` (tools, tests).
    Custom(String),
}

impl Role {
    /// A custom role; the name must be `[a-z0-9-]`, 1 to [`MAX_ROLE_LEN`] characters.
    ///
    /// # Errors
    /// [`IpcError::InvalidName`] for other names.
    pub fn custom(name: &str) -> Result<Self> {
        match name.parse::<Role>()? {
            Role::Custom(n) => Ok(Role::Custom(n)),
            _ => Err(IpcError::InvalidName {
                what: "role",
                value: name.to_owned(),
                reason: "is the name of a built-in role",
            }),
        }
    }

    /// The node name.
    pub fn node_name(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Role::Contour => f.write_str("contour"),
            Role::Perturb => f.write_str("perturb"),
            Role::Worker(n) => write!(f, "worker-{n}"),
            Role::Aggregate => f.write_str("aggregate"),
            Role::Plan => f.write_str("plan"),
            Role::Custom(s) => f.write_str(s),
        }
    }
}

impl FromStr for Role {
    type Err = IpcError;

    fn from_str(s: &str) -> Result<Self> {
        let invalid = |reason| IpcError::InvalidName {
            what: "role",
            value: s.to_owned(),
            reason,
        };
        if s.is_empty() || s.len() > MAX_ROLE_LEN {
            return Err(invalid("must have 1 to 64 characters"));
        }
        if !s
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        {
            return Err(invalid("may only contain [a-z0-9-]"));
        }
        Ok(match s {
            "contour" => Role::Contour,
            "perturb" => Role::Perturb,
            "aggregate" => Role::Aggregate,
            "plan" => Role::Plan,
            _ => match s.strip_prefix("worker-").map(str::parse::<u32>) {
                Some(Ok(n)) if n.to_string() == s["worker-".len()..] => Role::Worker(n),
                _ => Role::Custom(s.to_owned()),
            },
        })
    }
}

/// Liveness of one node as iceoryx2 sees it (a file lock held by the owning process).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Liveness {
    /// The owning process holds the lock.
    Alive,
    /// The owning process died; its resources wait for a dead-node cleanup.
    Dead,
    /// Not readable (permissions) or inconsistent.
    Unknown,
}

/// One node of the prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Peer {
    /// Node name (a [`Role`] for pipeline processes). Empty if the details are unreadable.
    pub name: String,
    /// iceoryx2's unique node id.
    pub node_id: u128,
    /// Process id of the owner, if readable.
    pub pid: Option<i32>,
    /// Alive or dead.
    pub liveness: Liveness,
}

/// Whether a role is present, taking all nodes of that name together.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerState {
    /// At least one node of that name is alive.
    Alive,
    /// Only dead nodes of that name exist (not yet cleaned up).
    Dead,
    /// No node of that name exists (never started, exited cleanly, or cleaned up after death).
    Absent,
}

/// Counts returned by [`IpcNode::cleanup_dead_nodes`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CleanupStats {
    /// Dead nodes whose resources were removed by this call.
    pub cleaned: u64,
    /// Dead nodes that could not be cleaned up now (e.g. another process is cleaning them).
    pub failed: u64,
}

/// Lists every node of the configuration's prefix.
///
/// # Errors
/// [`IpcError::Iceoryx`] if the node directory cannot be read.
pub fn list_peers(cfg: &IpcConfig) -> Result<Vec<Peer>> {
    let iox = cfg.iceoryx_config()?;
    list_peers_iox(&iox, cfg.prefix().as_str())
}

fn list_peers_iox(iox: &Config, what: &str) -> Result<Vec<Peer>> {
    let mut out = Vec::new();
    Node::<ipc::Service>::list(iox, |state| {
        let (liveness, details, id) = match &state {
            NodeState::Alive(v) => (Liveness::Alive, v.details().clone(), v.id().value()),
            NodeState::Dead(v) => (Liveness::Dead, v.details().clone(), v.id().value()),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => {
                (Liveness::Unknown, None, id.value())
            }
        };
        out.push(Peer {
            name: details
                .as_ref()
                .map(|d| d.name().as_str().to_owned())
                .unwrap_or_default(),
            node_id: id,
            pid: details.as_ref().map(|d| d.process_id().value()),
            liveness,
        });
        CallbackProgression::Continue
    })
    .map_err(|e| IpcError::iox("list nodes", what, e))?;
    Ok(out)
}

fn state_of(peers: &[Peer], name: &str) -> PeerState {
    let mut state = PeerState::Absent;
    for p in peers.iter().filter(|p| p.name == name) {
        match p.liveness {
            Liveness::Alive => return PeerState::Alive,
            Liveness::Dead | Liveness::Unknown => state = PeerState::Dead,
        }
    }
    state
}

/// How long node creation may take. iceoryx2 creates a node in milliseconds, or in a second
/// or two on a loaded machine while it cleans up the nodes of crashed processes; past this it
/// is stuck on a planted global management segment and retries forever (see [`crate::guard`]).
pub const NODE_CREATION_LIMIT: Duration = Duration::from_secs(10);

/// Creates an iceoryx2 node of the prefix the way every pushgrasp process must: it refuses a
/// global management segment of the prefix that another account created
/// ([`guard_global_segment`](crate::guard_global_segment)), makes that segment owner-only
/// before iceoryx2 opens it, creates the node within [`NODE_CREATION_LIMIT`] or until SIGINT or
/// SIGTERM (whose handlers it installs first), and then sets any segment of the prefix still
/// open to others to 0600 ([`restrict_global_segment`](crate::restrict_global_segment)).
///
/// # Errors
/// [`IpcError::InvalidName`], [`IpcError::UnsafeRoot`], [`IpcError::ForeignFile`],
/// [`IpcError::NodeCreationStuck`] (naming the prefix's segments),
/// [`IpcError::NodeCreationInterrupted`] or [`IpcError::Iceoryx`].
pub fn create_node(cfg: &IpcConfig, iox: &Config, node_name: &str) -> Result<Node<ipc::Service>> {
    crate::guard::guard_global_segment(cfg)?;
    let name = NodeName::new(node_name).map_err(|_| IpcError::InvalidName {
        what: "node name",
        value: node_name.to_owned(),
        reason: "rejected by iceoryx2",
    })?;
    termination_requested();
    let node = match create_node_bounded(name, iox, NODE_CREATION_LIMIT, termination_requested) {
        Err(IpcError::NodeCreationStuck { node, limit, .. }) => {
            let segments = crate::guard::global_segments(cfg).unwrap_or_default();
            return Err(IpcError::NodeCreationStuck {
                node,
                limit,
                segments: segments
                    .iter()
                    .map(|p| format!(": {}", p.display()))
                    .collect(),
            });
        }
        created => created?,
    };
    crate::guard::restrict_global_segment(cfg)?;
    Ok(node)
}

/// Creates an iceoryx2 node on a helper thread and waits at most `limit` for it, giving up at
/// once when `stop()` becomes true. iceoryx2's own wait on an empty global management segment
/// has no bound and looks at no signal; a thread stuck there is left behind (it only sleeps
/// in 1 ms steps) and ends with the process, which the caller's error then ends.
fn create_node_bounded(
    name: NodeName,
    iox: &Config,
    limit: Duration,
    stop: impl Fn() -> bool,
) -> Result<Node<ipc::Service>> {
    const POLL: Duration = Duration::from_millis(20);
    let node_name = name.as_str().to_owned();
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let iox = iox.clone();
    std::thread::Builder::new()
        .name("iceoryx2-node".into())
        .spawn(move || {
            let created = crate::guard::create_private_global_segment(&iox).and_then(|()| {
                NodeBuilder::new()
                    .name(&name)
                    .config(&iox)
                    .create::<ipc::Service>()
                    .map_err(|e| IpcError::iox("create node", name.as_str(), e))
            });
            // The receiver is gone when the caller gave up: the node is dropped here.
            let _ = tx.send(created);
        })
        .map_err(|source| IpcError::Io {
            op: "start the node-creation thread for",
            path: node_name.clone().into(),
            source,
        })?;
    let started = std::time::Instant::now();
    loop {
        match rx.recv_timeout(POLL) {
            Ok(created) => return created,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                return Err(IpcError::Iceoryx {
                    op: "create node",
                    service: node_name,
                    source: crate::error::Iox2Error::Other("the creating thread panicked".into()),
                });
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
        if stop() {
            return Err(IpcError::NodeCreationInterrupted { node: node_name });
        }
        if started.elapsed() >= limit {
            return Err(IpcError::NodeCreationStuck {
                node: node_name,
                limit,
                segments: String::new(),
            });
        }
    }
}

/// The iceoryx2 node of this process. Create one per process (or per thread in tests),
/// named after its [`Role`]; every service handle is built from it.
///
/// Creating it installs iceoryx2's SIGINT/SIGTERM handler right away (instead of lazily at
/// the first wait), so a termination request during start-up is not a dirty exit, and ends
/// a creation that iceoryx2 cannot finish ([`NODE_CREATION_LIMIT`] bounds it otherwise). From then on those signals no longer kill the process: poll
/// [`termination_requested`] or use a [`WaitLoop`](crate::WaitLoop).
#[derive(Debug)]
pub struct IpcNode {
    node: Node<ipc::Service>,
    cfg: IpcConfig,
    iox: Config,
    role: Role,
}

impl IpcNode {
    /// Creates the node with [`create_node`]. iceoryx2 cleans up dead nodes of the prefix on
    /// creation.
    ///
    /// # Errors
    /// [`IpcError::InvalidConfig`], and those of [`create_node`].
    pub fn new(cfg: &IpcConfig, role: Role) -> Result<Self> {
        let iox = cfg.iceoryx_config()?;
        let node = create_node(cfg, &iox, &role.node_name())?;
        Ok(Self {
            node,
            cfg: cfg.clone(),
            iox,
            role,
        })
    }

    /// The role this node was created for.
    pub fn role(&self) -> &Role {
        &self.role
    }

    /// The configuration.
    pub fn config(&self) -> &IpcConfig {
        &self.cfg
    }

    /// iceoryx2's unique id of this node.
    pub fn node_id(&self) -> u128 {
        self.node.id().value()
    }

    /// Removes the resources of dead nodes of the prefix (never blocks). Run it on every tick
    /// of the main loop: until someone does, a crashed peer's ports stay registered (a server
    /// still lists the dead client, a client's pending request still looks connected).
    ///
    /// A dead node counts as `failed` (and is retried on the next call) when another process
    /// is cleaning it up, or when another *thread of this process* is cleaning up any dead
    /// node: iceoryx2 serialises cleanups per process, across all prefixes.
    pub fn cleanup_dead_nodes(&self) -> CleanupStats {
        let s = self.node.try_cleanup_dead_nodes();
        CleanupStats {
            cleaned: s.cleanups,
            failed: s.failed_cleanups,
        }
    }

    /// Like [`IpcNode::cleanup_dead_nodes`] but waits up to `timeout` per dead node that
    /// another process is cleaning up.
    pub fn blocking_cleanup_dead_nodes(&self, timeout: Duration) -> CleanupStats {
        let s = self.node.blocking_cleanup_dead_nodes(timeout);
        CleanupStats {
            cleaned: s.cleanups,
            failed: s.failed_cleanups,
        }
    }

    /// Every node of the prefix, this one included.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the node directory cannot be read.
    pub fn peers(&self) -> Result<Vec<Peer>> {
        list_peers_iox(&self.iox, self.cfg.prefix().as_str())
    }

    /// Whether a node of that role is alive, only dead, or absent. A node is reported `Dead`
    /// as soon as its process is gone (even by SIGKILL); it becomes `Absent` once a dead-node
    /// cleanup ran. Use [`PeerWatch`] to turn this into "has died" transitions.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the node directory cannot be read.
    pub fn peer_state(&self, role: &Role) -> Result<PeerState> {
        Ok(state_of(&self.peers()?, &role.node_name()))
    }

    pub(crate) fn iox(&self) -> &Node<ipc::Service> {
        &self.node
    }
}

/// A change reported by [`PeerWatch::poll`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PeerChange {
    /// The role was not alive at the previous poll and is alive now (started or restarted).
    Up(Role),
    /// The role was alive at the previous poll and is not any more (died, or exited).
    Down(Role),
}

/// Tracks a set of roles across polls and reports when they come up or go down, e.g. a worker
/// noticing that `perturb` or `aggregate` died. Poll it on the main-loop tick after
/// [`IpcNode::cleanup_dead_nodes`]; a SIGKILLed peer is reported at the first poll after its
/// death (its node is `Dead` immediately).
#[derive(Debug, Clone)]
pub struct PeerWatch {
    watched: Vec<(Role, bool)>,
}

impl PeerWatch {
    /// Watches the given roles; none counts as alive before the first poll.
    pub fn new(roles: impl IntoIterator<Item = Role>) -> Self {
        Self {
            watched: roles.into_iter().map(|r| (r, false)).collect(),
        }
    }

    /// Whether the role was alive at the last poll.
    pub fn is_alive(&self, role: &Role) -> bool {
        self.watched.iter().any(|(r, a)| r == role && *a)
    }

    /// Reads the node list once and reports transitions since the previous poll.
    ///
    /// # Errors
    /// [`IpcError::Iceoryx`] if the node directory cannot be read.
    pub fn poll(&mut self, node: &IpcNode) -> Result<Vec<PeerChange>> {
        let peers = node.peers()?;
        let mut changes = Vec::new();
        for (role, was_alive) in &mut self.watched {
            let alive = state_of(&peers, &role.node_name()) == PeerState::Alive;
            match (*was_alive, alive) {
                (false, true) => changes.push(PeerChange::Up(role.clone())),
                (true, false) => changes.push(PeerChange::Down(role.clone())),
                _ => {}
            }
            *was_alive = alive;
        }
        Ok(changes)
    }
}

static TERMINATION: AtomicBool = AtomicBool::new(false);

/// Set by our own SIGINT/SIGTERM handler (see [`termination_requested`]).
static SIGNALLED: std::sync::OnceLock<std::sync::Arc<AtomicBool>> = std::sync::OnceLock::new();

/// Whether SIGINT or SIGTERM was received. Latched: once true it stays true for the rest of
/// the process, whoever consumed the signal first (iceoryx2 resets its own flag when read).
///
/// The first call installs iceoryx2's signal handler, after which SIGINT/SIGTERM no longer
/// terminate the process by themselves, and then a handler of ours that runs after it.
/// iceoryx2 remembers only the last signal of any kind: a SIGCONT that follows a SIGTERM
/// (a supervisor stopping a possibly stopped stage sends both) would hide it, and the stage
/// would go on until it is killed. Our flag keeps the SIGTERM.
pub fn termination_requested() -> bool {
    let flag = SIGNALLED.get_or_init(|| {
        // iceoryx2's handler first: installed later, it would replace ours.
        if SignalHandler::termination_requested() {
            TERMINATION.store(true, Ordering::Relaxed);
        }
        let flag = std::sync::Arc::new(AtomicBool::new(false));
        for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            // Without it the process still stops on the signal, through iceoryx2's flag.
            let _ = signal_hook::flag::register(signal, flag.clone());
        }
        flag
    });
    if TERMINATION.load(Ordering::Relaxed) {
        return true;
    }
    if flag.load(Ordering::Relaxed) || SignalHandler::termination_requested() {
        TERMINATION.store(true, Ordering::Relaxed);
        return true;
    }
    false
}

pub(crate) fn latch_termination() {
    TERMINATION.store(true, Ordering::Relaxed);
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn role_names_roundtrip() {
        for r in [
            Role::Contour,
            Role::Perturb,
            Role::Worker(0),
            Role::Worker(17),
            Role::Aggregate,
            Role::Plan,
            Role::Custom("probe-1".into()),
        ] {
            assert_eq!(r.node_name().parse::<Role>().unwrap(), r);
        }
        assert_eq!(
            "worker-07".parse::<Role>().unwrap(),
            Role::Custom("worker-07".into())
        );
        assert!("Worker".parse::<Role>().is_err());
        assert!(Role::custom("perturb").is_err());
        assert!(Role::custom("").is_err());
    }

    #[test]
    fn state_of_prefers_alive() {
        let p = |name: &str, liveness| Peer {
            name: name.into(),
            node_id: 1,
            pid: None,
            liveness,
        };
        let peers = vec![
            p("worker-1", Liveness::Dead),
            p("worker-1", Liveness::Alive),
        ];
        assert_eq!(state_of(&peers, "worker-1"), PeerState::Alive);
        assert_eq!(state_of(&peers[..1], "worker-1"), PeerState::Dead);
        assert_eq!(state_of(&peers, "perturb"), PeerState::Absent);
    }

    /// An empty global management segment, planted after the guard looked (the guard itself
    /// removes one it sees): iceoryx2 would retry for ever; the bounded creation gives up at
    /// its limit, or at once when asked to stop, and names the node.
    #[test]
    fn a_node_creation_stuck_on_a_planted_segment_ends_at_its_limit_or_on_a_stop() {
        let cfg = IpcConfig::unique();
        let iox = cfg.iceoryx_config().unwrap();
        let planted = crate::config::shm_dir().join(format!(
            "{}9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
            cfg.prefix()
        ));
        std::fs::write(&planted, b"").unwrap();
        let name = || NodeName::new("stuck").unwrap();

        let limit = Duration::from_millis(300);
        let err = create_node_bounded(name(), &iox, limit, || false).unwrap_err();
        assert!(
            matches!(&err, IpcError::NodeCreationStuck { node, limit: l, .. } if node == "stuck" && *l == limit),
            "{err}"
        );

        let asked = std::time::Instant::now();
        let stop_after = Duration::from_millis(100);
        let err = create_node_bounded(name(), &iox, Duration::from_secs(600), || {
            asked.elapsed() >= stop_after
        })
        .unwrap_err();
        assert!(
            matches!(&err, IpcError::NodeCreationInterrupted { node } if node == "stuck"),
            "{err}"
        );

        // Without the planted file the same creation succeeds.
        std::fs::remove_file(&planted).unwrap();
        let node = create_node_bounded(name(), &iox, NODE_CREATION_LIMIT, || false).unwrap();
        drop(node);
        // The two helper threads the callers gave up on may now create their "stuck" nodes
        // too, and drop them as soon as they find no receiver: until then the prefix is in
        // use (a CI run saw both alive, and another one of them still nameless, `""`, in the
        // middle of its creation). Wait for them, within the creation limit.
        let waited = std::time::Instant::now();
        loop {
            match crate::cleanup_prefix(&cfg) {
                Err(IpcError::PrefixInUse { alive, .. })
                    if alive.iter().all(|node| node == "stuck" || node.is_empty())
                        && waited.elapsed() < NODE_CREATION_LIMIT =>
                {
                    std::thread::sleep(Duration::from_millis(20));
                }
                other => {
                    other.unwrap();
                    break;
                }
            }
        }
    }

    /// The node counter is born owner-only: iceoryx2 opens the segment pushgrasp made instead
    /// of creating its own with mode 0666 (no chmod afterwards is needed, none is done here),
    /// and counts nodes in it as its own (two nodes get different ids).
    #[test]
    fn the_node_counter_is_private_from_its_creation_and_iceoryx2_uses_it() {
        use std::os::unix::fs::PermissionsExt;
        let cfg = IpcConfig::unique();
        let iox = cfg.iceoryx_config().unwrap();
        assert!(crate::guard::global_segments(&cfg).unwrap().is_empty());
        crate::guard::create_private_global_segment(&iox).unwrap();
        let segments = crate::guard::global_segments(&cfg).unwrap();
        assert_eq!(segments.len(), 1, "{segments:?}");
        let mode = || {
            std::fs::metadata(&segments[0])
                .unwrap()
                .permissions()
                .mode()
                & 0o777
        };
        assert_eq!(mode(), 0o600);
        let create = |n: &str| {
            create_node_bounded(NodeName::new(n).unwrap(), &iox, NODE_CREATION_LIMIT, || {
                false
            })
            .unwrap()
        };
        let (first, second) = (create("first"), create("second"));
        assert_ne!(first.id().value(), second.id().value());
        assert_eq!(crate::guard::global_segments(&cfg).unwrap(), segments);
        assert_eq!(mode(), 0o600);
        drop((first, second));
        crate::cleanup_prefix(&cfg).unwrap();
    }
}
