//! Domain prefix and the iceoryx2 configuration of one pipeline run.

use std::ffi::OsStr;
use std::fmt;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use iceoryx2::config::Config;
use iceoryx2::prelude::{AllocationStrategy, BackpressureStrategy, FileName, SemanticString};

use crate::error::{IpcError, Result};

/// Longest id accepted in a [`Prefix`]. Keeps every socket path of iceoryx2
/// (`<root>/<prefix><u128>.event`) well below the 108-byte `sun_path` limit.
pub const MAX_PREFIX_ID_LEN: usize = 24;

const PREFIX_HEAD: &str = "pg_";

/// The iceoryx2 domain of one run: every shared-memory object, socket and static file of the
/// run starts with it, so runs and tests are isolated from each other.
///
/// The form is always `pg_<id>_` with `<id>` made of `[a-z0-9-]` (1 to [`MAX_PREFIX_ID_LEN`]
/// characters). Because `<id>` cannot contain `_`, no valid prefix is a string prefix of
/// another one, which makes cleanup by file-name prefix exact.
#[derive(Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Prefix(String);

impl Prefix {
    /// Builds `pg_<id>_` from a run id.
    ///
    /// # Errors
    /// [`IpcError::InvalidName`] if `id` is empty, too long or has characters outside `[a-z0-9-]`.
    pub fn for_run(id: &str) -> Result<Self> {
        let invalid = |reason| IpcError::InvalidName {
            what: "prefix id",
            value: id.to_owned(),
            reason,
        };
        if id.is_empty() {
            return Err(invalid("must not be empty"));
        }
        if id.len() > MAX_PREFIX_ID_LEN {
            return Err(invalid("is too long"));
        }
        if !id
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
        {
            return Err(invalid("may only contain [a-z0-9-]"));
        }
        Ok(Self(format!("{PREFIX_HEAD}{id}_")))
    }

    /// The prefix of one start of the run `run_id` (any string): 16 hex digits of the SHA-1
    /// of the exact id followed by 8 random hex digits, e.g. `pg_3f0c…9a1e5b7c20d_`.
    ///
    /// The hash keeps ids that differ only in case, in characters outside `[a-z0-9-]` or
    /// anywhere in a long id apart (nothing is lower-cased, filtered or truncated); the
    /// random tail makes the names of a run unpredictable, so another local account cannot
    /// create one of its shared-memory objects before the run starts (see
    /// [`guard_global_segment`](crate::guard_global_segment)). Two starts of one id get two
    /// prefixes: use [`RunLock`](crate::RunLock) to refuse an id that is already live.
    pub fn for_run_id(run_id: &str) -> Self {
        let mut nonce = [0u8; 4];
        if getrandom::fill(&mut nonce).is_err() {
            // No entropy source: time and pid still differ per start (but are guessable).
            let nanos = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.subsec_nanos())
                .unwrap_or_default();
            nonce = (nanos ^ std::process::id().rotate_left(16)).to_le_bytes();
        }
        let nonce: String = nonce.iter().map(|b| format!("{b:02x}")).collect();
        Self(format!(
            "{PREFIX_HEAD}{}{nonce}_",
            Self::run_id_hash(run_id)
        ))
    }

    /// The part of [`Prefix::for_run_id`] that depends on the run id: 16 hex digits of the
    /// SHA-1 of its exact bytes. Every prefix of a run starts with `pg_` and this.
    pub fn run_id_hash(run_id: &str) -> String {
        let digest = sha1_smol::Sha1::from(run_id.as_bytes()).digest().bytes();
        digest[..8].iter().map(|b| format!("{b:02x}")).collect()
    }

    /// A fresh prefix that no other process on this machine uses: time, process id and a
    /// per-process counter, in base 36.
    pub fn unique() -> Self {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or_default();
        let count = COUNTER.fetch_add(1, Ordering::Relaxed);
        // 8 + 4 + 4 base-36 digits = 16 characters, within MAX_PREFIX_ID_LEN.
        let id = format!(
            "{}{}{}",
            base36((nanos % 36u128.pow(8)) as u64, 8),
            base36(u64::from(std::process::id()) % 36u64.pow(4), 4),
            base36(count % 36u64.pow(4), 4),
        );
        Self(format!("{PREFIX_HEAD}{id}_"))
    }

    /// The prefix whose full string ([`Prefix::as_str`]) is `full`, if that is one.
    pub(crate) fn from_full(full: &str) -> Option<Prefix> {
        let id = full.strip_prefix(PREFIX_HEAD)?.strip_suffix('_')?;
        Prefix::for_run(id).ok()
    }

    /// The full prefix string, e.g. `pg_run42_`.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The id part between `pg_` and the trailing `_`.
    pub fn id(&self) -> &str {
        &self.0[PREFIX_HEAD.len()..self.0.len() - 1]
    }

    /// Whether a file name (not a path) belongs to this prefix.
    pub(crate) fn owns(&self, file_name: &OsStr) -> bool {
        file_name.as_bytes().starts_with(self.0.as_bytes())
    }
}

impl FromStr for Prefix {
    type Err = IpcError;

    /// Parses the full form `pg_<id>_`.
    fn from_str(s: &str) -> Result<Self> {
        match s
            .strip_prefix(PREFIX_HEAD)
            .and_then(|r| r.strip_suffix('_'))
        {
            Some(id) => Self::for_run(id),
            None => Err(IpcError::InvalidName {
                what: "prefix",
                value: s.to_owned(),
                reason: "must have the form pg_<id>_",
            }),
        }
    }
}

impl fmt::Display for Prefix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl fmt::Debug for Prefix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Prefix({})", self.0)
    }
}

fn base36(mut v: u64, width: usize) -> String {
    const DIGITS: &[u8; 36] = b"0123456789abcdefghijklmnopqrstuvwxyz";
    let mut out = vec![b'0'; width];
    for slot in out.iter_mut().rev() {
        *slot = DIGITS[(v % 36) as usize];
        v /= 36;
    }
    String::from_utf8(out).unwrap_or_default()
}

/// Environment variable names used by [`IpcConfig::to_env`] / [`IpcConfig::from_env`].
pub mod env {
    /// The prefix, `pg_<id>_`.
    pub const PREFIX: &str = "PUSHGRASP_IPC_PREFIX";
    /// Optional custom iceoryx2 root directory.
    pub const ROOT: &str = "PUSHGRASP_IPC_ROOT";
    /// Number of evaluation workers the services are dimensioned for.
    pub const WORKERS: &str = "PUSHGRASP_IPC_WORKERS";
    /// Results subscriber buffer (samples).
    pub const RESULTS_BUFFER: &str = "PUSHGRASP_IPC_RESULTS_BUFFER";
    /// Results backpressure bound in milliseconds.
    pub const BACKPRESSURE_MS: &str = "PUSHGRASP_IPC_BACKPRESSURE_MS";
    /// Initial model slice length in bytes.
    pub const MODEL_SLICE: &str = "PUSHGRASP_IPC_MODEL_SLICE";
    /// Largest payload in bytes.
    pub const MAX_PAYLOAD: &str = "PUSHGRASP_IPC_MAX_PAYLOAD";
}

/// Everything the transport of one run needs to know. **Every process of a run must use the
/// same values** (pass them with [`IpcConfig::to_env`] / [`IpcConfig::from_env`]): the service
/// limits derive from them, and iceoryx2 refuses to open a service that was created with
/// smaller limits than the opener asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcConfig {
    prefix: Prefix,
    root: Option<PathBuf>,
    workers: usize,
    results_buffer: usize,
    backpressure: Duration,
    model_slice: usize,
    max_payload: usize,
}

/// Service limits derived from an [`IpcConfig`]; exposed for diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Nodes that may use one service at the same time.
    pub max_nodes: usize,
    /// Work clients (workers, with room for restarted ones whose dead node is not yet cleaned).
    pub max_clients: usize,
    /// Results publishers.
    pub results_publishers: usize,
    /// Results subscribers (aggregate, a restarted aggregate, a recorder).
    pub results_subscribers: usize,
    /// Model publishers (contour and a restarted contour).
    pub model_publishers: usize,
    /// Control publishers (plan, aggregate, perturb, one spare).
    pub control_publishers: usize,
    /// Subscribers of model and control, listeners and notifiers of every event service.
    pub max_ports_per_service: usize,
}

impl IpcConfig {
    /// Default number of workers the services are dimensioned for.
    pub const DEFAULT_WORKERS: usize = 4;
    /// Default results subscriber buffer.
    pub const DEFAULT_RESULTS_BUFFER: usize = 256;
    /// Default results backpressure bound.
    pub const DEFAULT_BACKPRESSURE: Duration = Duration::from_millis(500);
    /// Default initial model slice length (1 MiB; larger models grow the segment).
    pub const DEFAULT_MODEL_SLICE: usize = 1 << 20;
    /// Default largest payload (64 MiB).
    pub const DEFAULT_MAX_PAYLOAD: usize = 64 << 20;

    /// A configuration with defaults for the given prefix and the private per-user root
    /// [`default_root`] (`/tmp/pushgrasp-<uid>/`).
    pub fn new(prefix: Prefix) -> Self {
        Self {
            prefix,
            root: None,
            workers: Self::DEFAULT_WORKERS,
            results_buffer: Self::DEFAULT_RESULTS_BUFFER,
            backpressure: Self::DEFAULT_BACKPRESSURE,
            model_slice: Self::DEFAULT_MODEL_SLICE,
            max_payload: Self::DEFAULT_MAX_PAYLOAD,
        }
    }

    /// Shorthand for `IpcConfig::new(Prefix::unique())`, e.g. for tests.
    pub fn unique() -> Self {
        Self::new(Prefix::unique())
    }

    /// Uses a custom iceoryx2 root directory (static service files, node files, event sockets)
    /// instead of [`default_root`]. Keep it short: socket paths are limited to 107 bytes. Like
    /// the default, it must be private: [`IpcConfig::iceoryx_config`] creates it with mode
    /// 0700 if missing and refuses one that another account owns or may write to.
    #[must_use]
    pub fn with_root(mut self, root: impl Into<PathBuf>) -> Self {
        self.root = Some(root.into());
        self
    }

    /// Number of evaluation workers to dimension the services for (at least 1). Headroom for
    /// restarted workers is added automatically.
    #[must_use]
    pub fn with_workers(mut self, workers: usize) -> Self {
        self.workers = workers.max(1);
        self
    }

    /// Results subscriber buffer in samples (at least 1).
    #[must_use]
    pub fn with_results_buffer(mut self, samples: usize) -> Self {
        self.results_buffer = samples.max(1);
        self
    }

    /// How long a results publisher retries a full subscriber before it fails with
    /// [`IpcError::Backpressure`].
    #[must_use]
    pub fn with_backpressure(mut self, bound: Duration) -> Self {
        self.backpressure = bound;
        self
    }

    /// Initial per-sample capacity of the model publisher (bytes). Larger models still work
    /// (the segment grows), but growth preallocates all samples at the new size.
    #[must_use]
    pub fn with_model_slice(mut self, bytes: usize) -> Self {
        self.model_slice = bytes.max(1);
        self
    }

    /// Largest payload accepted for sending and receiving.
    #[must_use]
    pub fn with_max_payload(mut self, bytes: usize) -> Self {
        self.max_payload = bytes.max(1);
        self
    }

    /// The prefix.
    pub fn prefix(&self) -> &Prefix {
        &self.prefix
    }

    /// Number of workers the services are dimensioned for.
    pub fn workers(&self) -> usize {
        self.workers
    }

    /// Results subscriber buffer in samples.
    pub fn results_buffer(&self) -> usize {
        self.results_buffer
    }

    /// Results backpressure bound.
    pub fn backpressure(&self) -> Duration {
        self.backpressure
    }

    /// Initial model slice length.
    pub fn model_slice(&self) -> usize {
        self.model_slice
    }

    /// Largest payload accepted.
    pub fn max_payload(&self) -> usize {
        self.max_payload
    }

    /// The iceoryx2 root directory in effect (custom or [`default_root`]).
    pub fn root_dir(&self) -> PathBuf {
        match &self.root {
            Some(r) => r.clone(),
            None => default_root(),
        }
    }

    /// Whether a custom root directory is used.
    pub fn has_custom_root(&self) -> bool {
        self.root.is_some()
    }

    /// The derived service limits.
    pub fn limits(&self) -> Limits {
        let w = self.workers;
        let max_nodes = 2 * w + 8;
        Limits {
            max_nodes,
            max_clients: 2 * w + 2,
            results_publishers: 2 * w + 2,
            results_subscribers: 4,
            model_publishers: 2,
            control_publishers: 4,
            max_ports_per_service: max_nodes,
        }
    }

    /// Builds the iceoryx2 [`Config`]: the prefix, the root path and raised default limits.
    /// It starts from `Config::default()`, so no config file is looked up (and no "no config
    /// file" warning is printed). The root directory is created (mode 0700) if missing.
    ///
    /// # Errors
    /// [`IpcError::InvalidConfig`] if the root path is not representable for iceoryx2,
    /// [`IpcError::UnsafeRoot`] if it is not a directory private to this user.
    pub fn iceoryx_config(&self) -> Result<Config> {
        let root = self.root_dir();
        ensure_private_dir(&root)?;
        let mut cfg = Config::default();
        cfg.global.prefix = FileName::new(self.prefix.as_str().as_bytes()).map_err(|e| {
            IpcError::InvalidConfig(format!(
                "prefix {} rejected by iceoryx2: {e:?}",
                self.prefix
            ))
        })?;
        {
            let mut bytes = root.as_os_str().as_bytes().to_vec();
            if !bytes.ends_with(b"/") {
                bytes.push(b'/');
            }
            let path = iceoryx2::prelude::Path::new(&bytes).map_err(|e| {
                IpcError::InvalidConfig(format!(
                    "root {} rejected by iceoryx2: {e:?}",
                    root.display()
                ))
            })?;
            cfg.global.set_root_path(&path);
        }
        let l = self.limits();
        let ps = &mut cfg.defaults.publish_subscribe;
        ps.max_nodes = l.max_nodes;
        ps.max_publishers = l.results_publishers.max(l.control_publishers);
        ps.max_subscribers = l.max_ports_per_service;
        ps.enable_safe_overflow = false;
        ps.subscriber_max_buffer_size = self.results_buffer;
        ps.backpressure_strategy = BackpressureStrategy::DiscardData;
        ps.publisher_allocation_strategy = AllocationStrategy::PowerOfTwo;
        let rr = &mut cfg.defaults.request_response;
        rr.max_nodes = l.max_nodes;
        rr.max_clients = l.max_clients;
        rr.max_servers = 1;
        rr.enable_fire_and_forget_requests = false;
        rr.client_allocation_strategy = AllocationStrategy::PowerOfTwo;
        rr.server_allocation_strategy = AllocationStrategy::PowerOfTwo;
        let ev = &mut cfg.defaults.event;
        ev.max_nodes = l.max_nodes;
        ev.max_listeners = l.max_ports_per_service;
        ev.max_notifiers = l.max_ports_per_service;
        Ok(cfg)
    }

    /// The environment variables that reproduce this configuration in a child process.
    pub fn to_env(&self) -> Vec<(&'static str, String)> {
        let mut v = vec![
            (env::PREFIX, self.prefix.to_string()),
            (env::WORKERS, self.workers.to_string()),
            (env::RESULTS_BUFFER, self.results_buffer.to_string()),
            (
                env::BACKPRESSURE_MS,
                self.backpressure.as_millis().to_string(),
            ),
            (env::MODEL_SLICE, self.model_slice.to_string()),
            (env::MAX_PAYLOAD, self.max_payload.to_string()),
        ];
        if let Some(r) = &self.root {
            v.push((env::ROOT, r.display().to_string()));
        }
        v
    }

    /// Reads a configuration written by [`IpcConfig::to_env`]. Returns `Ok(None)` when
    /// [`env::PREFIX`] is not set; unset optional variables take their defaults.
    ///
    /// # Errors
    /// [`IpcError::InvalidName`] / [`IpcError::InvalidConfig`] for malformed values.
    pub fn from_env() -> Result<Option<Self>> {
        let Ok(prefix) = std::env::var(env::PREFIX) else {
            return Ok(None);
        };
        let mut cfg = Self::new(prefix.parse()?);
        if let Some(root) = std::env::var_os(env::ROOT) {
            cfg = cfg.with_root(root);
        }
        fn num(name: &str) -> Result<Option<u64>> {
            match std::env::var(name) {
                Ok(s) => s
                    .parse()
                    .map(Some)
                    .map_err(|_| IpcError::InvalidConfig(format!("{name}={s:?} is not a number"))),
                Err(_) => Ok(None),
            }
        }
        let to_usize = |v: u64| usize::try_from(v).unwrap_or(usize::MAX);
        if let Some(v) = num(env::WORKERS)? {
            cfg = cfg.with_workers(to_usize(v));
        }
        if let Some(v) = num(env::RESULTS_BUFFER)? {
            cfg = cfg.with_results_buffer(to_usize(v));
        }
        if let Some(v) = num(env::BACKPRESSURE_MS)? {
            cfg = cfg.with_backpressure(Duration::from_millis(v));
        }
        if let Some(v) = num(env::MODEL_SLICE)? {
            cfg = cfg.with_model_slice(to_usize(v));
        }
        if let Some(v) = num(env::MAX_PAYLOAD)? {
            cfg = cfg.with_max_payload(to_usize(v));
        }
        Ok(Some(cfg))
    }
}

/// The default iceoryx2 root directory of this user: `/tmp/pushgrasp-<euid>/`.
///
/// iceoryx2's own default, `/tmp/iceoryx2/`, is shared by every account: whoever creates it
/// first decides who may plant or delete static service files, node files and sockets in it.
/// A per-user directory with mode 0700 (checked on every use) keeps other accounts out.
pub fn default_root() -> PathBuf {
    PathBuf::from(format!("/tmp/pushgrasp-{}/", nix::unistd::geteuid()))
}

/// Creates `dir` (mode 0700, parents too) if missing, and checks that it is a real directory
/// owned by this user that nobody else may write to.
pub(crate) fn ensure_private_dir(dir: &Path) -> Result<()> {
    use std::os::unix::fs::{DirBuilderExt, MetadataExt};
    let unsafe_root = |reason: String| IpcError::UnsafeRoot {
        path: dir.to_path_buf(),
        reason,
    };
    match std::fs::DirBuilder::new()
        .mode(0o700)
        .recursive(true)
        .create(dir)
    {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(unsafe_root(format!("cannot create it: {e}"))),
    }
    let meta = std::fs::symlink_metadata(dir)
        .map_err(|e| unsafe_root(format!("cannot inspect it: {e}")))?;
    if !meta.file_type().is_dir() {
        return Err(unsafe_root(
            "it is not a directory (a symbolic link or a file)".into(),
        ));
    }
    let me = nix::unistd::geteuid().as_raw();
    if meta.uid() != me {
        return Err(unsafe_root(format!(
            "it belongs to uid {}, not to this user (uid {me}); remove it or choose another root",
            meta.uid()
        )));
    }
    if meta.mode() & 0o022 != 0 {
        return Err(unsafe_root(format!(
            "its mode {:o} lets other accounts write to it; run `chmod 700` on it",
            meta.mode() & 0o777
        )));
    }
    Ok(())
}

/// The directory holding POSIX shared-memory objects on Linux.
pub(crate) fn shm_dir() -> &'static Path {
    Path::new("/dev/shm")
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn prefix_grammar() {
        assert_eq!(Prefix::for_run("run-42").unwrap().as_str(), "pg_run-42_");
        assert!(Prefix::for_run("").is_err());
        assert!(Prefix::for_run("a_b").is_err());
        assert!(Prefix::for_run("ABC").is_err());
        assert!(Prefix::for_run(&"x".repeat(MAX_PREFIX_ID_LEN + 1)).is_err());
        let p: Prefix = "pg_abc_".parse().unwrap();
        assert_eq!(p.id(), "abc");
        assert!("pg_abc".parse::<Prefix>().is_err());
        assert!("xx_abc_".parse::<Prefix>().is_err());
        assert!("pg__".parse::<Prefix>().is_err());
    }

    #[test]
    fn unique_prefixes_differ_and_parse() {
        let a = Prefix::unique();
        let b = Prefix::unique();
        assert_ne!(a, b);
        assert_eq!(a.as_str().parse::<Prefix>().unwrap(), a);
        assert!(!a.owns(OsStr::new(b.as_str())));
        assert!(a.owns(OsStr::new(&format!("{a}0123.data"))));
    }

    #[test]
    fn run_id_prefixes_are_distinct_for_ids_a_filter_would_merge() {
        let long = "x".repeat(40);
        let ids = [
            "Collide-1".to_string(),
            "collide-1".to_string(),
            "collide_1".to_string(),
            format!("a{long}"),
            format!("b{long}"),
            String::new(),
        ];
        let hashes: Vec<String> = ids
            .iter()
            .map(|id| Prefix::for_run_id(id).id()[..16].to_string())
            .collect();
        for (i, a) in hashes.iter().enumerate() {
            for b in &hashes[i + 1..] {
                assert_ne!(a, b);
            }
        }
        for id in &ids {
            let p = Prefix::for_run_id(id);
            assert_eq!(p.id().len(), MAX_PREFIX_ID_LEN);
            // Valid in the strict grammar, so stages can parse it back from the environment.
            assert_eq!(p.as_str().parse::<Prefix>().unwrap(), p);
            // The same id hashes the same; the random tail differs per start.
            let again = Prefix::for_run_id(id);
            assert_eq!(p.id()[..16], again.id()[..16]);
            assert_ne!(p, again);
        }
    }

    #[test]
    fn a_root_others_may_write_to_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("pg-open-root-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let cfg = IpcConfig::unique().with_root(&dir);
        let err = cfg.iceoryx_config().unwrap_err();
        assert!(matches!(err, IpcError::UnsafeRoot { .. }), "{err}");
        assert!(err.to_string().contains("chmod 700"), "{err}");
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
        cfg.iceoryx_config().unwrap();
        let link = dir.with_extension("link");
        let _ = std::fs::remove_file(&link);
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        let err = IpcConfig::unique()
            .with_root(&link)
            .iceoryx_config()
            .unwrap_err();
        assert!(matches!(err, IpcError::UnsafeRoot { .. }), "{err}");
        std::fs::remove_file(&link).unwrap();
        std::fs::remove_dir(&dir).unwrap();
    }

    #[test]
    fn config_roundtrip_through_env_vars() {
        // Its own root, removed at the end: the config creates it.
        let root = std::env::temp_dir().join(format!("pgroot-{}", std::process::id()));
        let cfg = IpcConfig::unique()
            .with_workers(7)
            .with_root(&root)
            .with_backpressure(Duration::from_millis(123));
        let vars = cfg.to_env();
        assert!(vars.iter().any(|(k, v)| *k == env::WORKERS && v == "7"));
        let ic = cfg.iceoryx_config().unwrap();
        assert_eq!(
            ic.global.prefix.as_bytes(),
            cfg.prefix().as_str().as_bytes()
        );
        assert_eq!(
            ic.global.root_path().as_bytes(),
            format!("{}/", root.display()).as_bytes()
        );
        std::fs::remove_dir(&root).unwrap();
        assert_eq!(ic.defaults.request_response.max_clients, 16);
        let uid = nix::unistd::geteuid();
        assert_eq!(
            default_root(),
            PathBuf::from(format!("/tmp/pushgrasp-{uid}/"))
        );
        let ic = IpcConfig::unique().iceoryx_config().unwrap();
        assert_eq!(
            ic.global.root_path().as_bytes(),
            default_root().as_os_str().as_bytes()
        );
    }
}
