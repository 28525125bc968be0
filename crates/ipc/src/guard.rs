//! What keeps other local accounts and other runs out of a run: the guard of iceoryx2's
//! global management segment and the lock that makes a run id live at most once.
//!
//! # The global management segment
//!
//! iceoryx2 0.10 keeps one small POSIX shared-memory object per prefix,
//! `/dev/shm/<prefix><hash>_node.<version>.global_mgmt` (a node counter). It is created by
//! `GlobalManagementSegment::open_or_create` (`iceoryx2/src/node/global_management_segment.rs`)
//! with `enable_global_access(true)`, which makes the posix dynamic storage of `iceoryx2-cal`
//! set its final mode to 0666 instead of 0600, and it is opened, never created, when it
//! exists. POSIX shared memory always lives in `/dev/shm`, so iceoryx2's root path does not
//! move it. Whoever creates that name first therefore decides what every node of the prefix
//! opens: a file of another account makes node creation fail, and an empty one makes iceoryx2
//! retry forever (`MappingSizeIsZero` is retried without a timeout).
//!
//! So pushgrasp makes it itself: [`create_private_global_segment`] writes the segment iceoryx2
//! would write, owner-only from its first moment, right before each node is created, and
//! iceoryx2 opens it. [`guard_global_segment`] runs before that and refuses a segment of
//! another account (and removes an empty one of our own, a crashed start);
//! [`restrict_global_segment`] runs after and sets any of ours that is still open to others
//! (one made by a build that did not create it itself) to 0600. What the guard cannot see, a
//! segment planted after it looked, the bounded node creation of
//! [`IpcNode::new`](crate::IpcNode::new) catches: it gives up after
//! [`NODE_CREATION_LIMIT`](crate::NODE_CREATION_LIMIT) or on SIGINT/SIGTERM.

use std::ffi::OsStr;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use crate::cleanup::cleanup_prefix;
use crate::config::{IpcConfig, Prefix, default_root, ensure_private_dir, shm_dir};
use crate::error::{IpcError, Result};

const GLOBAL_SEGMENT_SUFFIX: &[u8] = b".global_mgmt";

/// The global management segments of the prefix present in `/dev/shm` (one per iceoryx2
/// version that used the prefix).
pub fn global_segments(cfg: &IpcConfig) -> Result<Vec<PathBuf>> {
    let head = cfg.prefix().as_str();
    let dir = shm_dir();
    let rd = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(IpcError::Io {
                op: "read directory",
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .filter(|e| {
            let name = e.file_name();
            let b = OsStr::as_bytes(&name);
            b.starts_with(head.as_bytes()) && b.ends_with(GLOBAL_SEGMENT_SUFFIX)
        })
        .map(|e| e.path())
        .collect();
    out.sort();
    Ok(out)
}

/// Refuses to let a node of the prefix start on a global management segment that is not
/// this user's: one owned by another account, one that is not a regular file, or one that
/// is empty (iceoryx2 waits forever on an empty one). An empty segment of our own is the
/// remains of a crashed start and is removed.
///
/// # Errors
/// [`IpcError::ForeignFile`] naming the file and its owner; [`IpcError::Io`].
pub fn guard_global_segment(cfg: &IpcConfig) -> Result<()> {
    let me = nix::unistd::geteuid().as_raw();
    for path in global_segments(cfg)? {
        let meta = match std::fs::symlink_metadata(&path) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(source) => {
                return Err(IpcError::Io {
                    op: "inspect",
                    path,
                    source,
                });
            }
        };
        let foreign = |reason: String| IpcError::ForeignFile {
            path: path.clone(),
            reason,
        };
        if !meta.file_type().is_file() {
            return Err(foreign("is not a regular file".into()));
        }
        if meta.uid() != me {
            return Err(foreign(format!(
                "belongs to uid {} (this user is uid {me}): another account created it \
                 before this run; it must be removed by its owner or root",
                meta.uid()
            )));
        }
        if meta.len() == 0 {
            match std::fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(source) => {
                    return Err(IpcError::Io {
                        op: "remove the empty segment",
                        path,
                        source,
                    });
                }
            }
        }
    }
    Ok(())
}

/// Sets the mode of the prefix's global management segments that this user owns to 0600,
/// so that no other account can open them (iceoryx2 leaves them 0666).
///
/// # Errors
/// [`IpcError::Io`] if a mode cannot be changed.
pub fn restrict_global_segment(cfg: &IpcConfig) -> Result<()> {
    let me = nix::unistd::geteuid().as_raw();
    for path in global_segments(cfg)? {
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        if !meta.file_type().is_file() || meta.uid() != me || meta.mode() & 0o077 == 0 {
            continue;
        }
        match std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(source) => {
                return Err(IpcError::Io {
                    op: "restrict the mode of",
                    path,
                    source,
                });
            }
        }
    }
    Ok(())
}

/// The Rust type name of iceoryx2 0.10's node-counter state; the segment's name contains its
/// SHA-1 (iceoryx2-cal's dynamic storage names every segment after its type).
const NODE_COUNTER_TYPE: &str = "iceoryx2::node::global_management_segment::State";

/// Creates the prefix's global management segment, if it does not exist yet, with the name
/// and the initialised contents iceoryx2 0.10 gives it (a `u64` version stamp, then a `u32`
/// node counter at 0, 16 bytes in all) but owner-only (0600) from the first moment, instead
/// of iceoryx2's world-readable-and-writable 0666. iceoryx2 then only opens it. The file is
/// written under a temporary name and linked into place, so no process ever sees it
/// half-written, and an existing segment is left alone (`link` does not replace). Like
/// iceoryx2's own open, iceoryx2 waits on an empty segment, so the node creation that
/// follows runs bounded.
pub(crate) fn create_private_global_segment(iox: &iceoryx2::config::Config) -> Result<()> {
    let version = iceoryx2_bb_elementary::package_version::PackageVersion::get();
    let name = format!(
        "{}{}_node.{}_{}_{}{}",
        iox.global.prefix,
        sha1_smol::Sha1::from(NODE_COUNTER_TYPE).digest(),
        version.major(),
        version.minor(),
        version.patch(),
        iox.global.node.global_mgmt_suffix,
    );
    let dir = shm_dir();
    let path = dir.join(&name);
    if std::fs::symlink_metadata(&path).is_ok() {
        return Ok(());
    }
    let mut contents = [0u8; 16];
    contents[..8].copy_from_slice(&version.to_u64().to_ne_bytes());
    // Unique per process and call: threads of one process create nodes side by side.
    static CALLS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let temporary = dir.join(format!("{name}.{}-{call}.tmp", std::process::id()));
    let io = |op: &'static str, path: &Path| {
        let path = path.to_path_buf();
        move |source| IpcError::Io { op, path, source }
    };
    let written = OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .custom_flags(nix::fcntl::OFlag::O_NOFOLLOW.bits())
        .open(&temporary)
        .and_then(|mut file| file.write_all(&contents))
        .map_err(io("write the node counter", &temporary));
    let linked = written.and_then(|()| match std::fs::hard_link(&temporary, &path) {
        Err(e) if e.kind() != std::io::ErrorKind::AlreadyExists => {
            Err(io("publish the node counter", &path)(e))
        }
        _ => Ok(()),
    });
    let _ = std::fs::remove_file(&temporary);
    linked
}

/// Proof that this process is the only live run of a run id (for this user): an exclusive
/// lock on `<root>/runs/<sha1 of the id>.lock`, held until dropped. The lock goes with the
/// process, so a killed run frees its id at once; the file it leaves is removed by the
/// next `acquire` of any id, with the shared memory of the prefix it names
/// ([`RunLock::name_prefix`]).
///
/// ```no_run
/// let _live = pushgrasp_ipc::RunLock::acquire("20261215T120000Z-ab12")?;
/// // start the run; a second `acquire` of the same id fails with IpcError::RunLive
/// # Ok::<(), pushgrasp_ipc::IpcError>(())
/// ```
#[derive(Debug)]
pub struct RunLock {
    file: File,
    path: PathBuf,
}

impl RunLock {
    /// Locks `run_id` in the [`default_root`] of this user.
    ///
    /// # Errors
    /// [`IpcError::RunLive`] if a live process holds the id; [`IpcError::UnsafeRoot`] or
    /// [`IpcError::Io`] if the lock directory cannot be used.
    pub fn acquire(run_id: &str) -> Result<RunLock> {
        Self::acquire_in(&default_root(), run_id)
    }

    /// Locks `run_id` in `root/runs/` (`root` must be private, like an iceoryx2 root).
    ///
    /// # Errors
    /// As [`RunLock::acquire`].
    pub fn acquire_in(root: &Path, run_id: &str) -> Result<RunLock> {
        ensure_private_dir(root)?;
        let dir = root.join("runs");
        ensure_private_dir(&dir)?;
        let name = sha1_smol::Sha1::from(run_id.as_bytes())
            .digest()
            .to_string();
        let path = dir.join(format!("{name}.lock"));
        let io = |op: &'static str, path: &Path| {
            let path = path.to_path_buf();
            move |source| IpcError::Io { op, path, source }
        };
        // Another process's `acquire` may hold a stale file's lock for the moment it takes
        // to remove it (`remove_stale_locks`): a lock found taken is looked at again before
        // the id is called live.
        let mut looks = 0;
        loop {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .mode(0o600)
                .open(&path)
                .map_err(io("open the run lock", &path))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) if looks < 3 => {
                    looks += 1;
                    std::thread::sleep(std::time::Duration::from_millis(5));
                    continue;
                }
                Err(std::fs::TryLockError::WouldBlock) => {
                    let mut holder = String::new();
                    let _ = file.read_to_string(&mut holder);
                    let holder = holder.lines().next().unwrap_or("").trim().to_string();
                    return Err(IpcError::RunLive {
                        run_id: run_id.to_owned(),
                        holder: if holder.is_empty() {
                            "a process that is starting".into()
                        } else {
                            holder
                        },
                    });
                }
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(io("lock", &path)(e));
                }
            }
            // The previous holder may have removed the file between our open and our lock:
            // then we hold a lock on a file nobody else can find. Start over.
            if !still_named(&file, &path) {
                continue;
            }
            file.set_len(0).map_err(io("write", &path))?;
            file.rewind().map_err(io("write", &path))?;
            writeln!(file, "pid {}", std::process::id()).map_err(io("write", &path))?;
            writeln!(file, "{run_id}").map_err(io("write", &path))?;
            remove_stale_locks(&dir, &path);
            return Ok(RunLock { file, path });
        }
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Names the iceoryx2 prefix of the run in its lock file, its services in the lock's
    /// root. Should the process be killed before it removes the run's shared memory itself
    /// (for instance after its stages ended), the next [`RunLock::acquire_in`] of this root
    /// that finds the lock free removes what the prefix left ([`cleanup_prefix`]), unless
    /// a live node still uses it.
    ///
    /// # Errors
    /// [`IpcError::Io`] if the lock file cannot be written.
    pub fn name_prefix(&mut self, prefix: &Prefix) -> Result<()> {
        writeln!(self.file, "{PREFIX_LINE}{prefix}").map_err(|source| IpcError::Io {
            op: "write",
            path: self.path.clone(),
            source,
        })
    }
}

/// The line of a lock file that names its run's prefix ([`RunLock::name_prefix`]).
const PREFIX_LINE: &str = "prefix ";

/// At most this many other lock files are looked at per [`RunLock::acquire_in`].
const STALE_LOCKS_PER_ACQUIRE: usize = 64;

/// Removes lock files in `dir` that no process holds: a run killed with SIGKILL could not
/// remove its own, and a host that runs `plan` for months would collect them. Best effort:
/// a file that cannot be opened or locked is left alone. Removing the name while holding
/// the lock is what [`RunLock`]'s drop does, and `acquire_in` starts over when the file it
/// locked lost its name meanwhile.
fn remove_stale_locks(dir: &Path, own: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten().take(STALE_LOCKS_PER_ACQUIRE) {
        let path = entry.path();
        if path == own || path.extension() != Some(OsStr::new("lock")) {
            continue;
        }
        let Ok(file) = OpenOptions::new()
            .read(true)
            .custom_flags(nix::fcntl::OFlag::O_NOFOLLOW.bits())
            .open(&path)
        else {
            continue;
        };
        if file.try_lock().is_ok() {
            if still_named(&file, &path) && remove_dead_prefix(&file, dir) {
                let _ = std::fs::remove_file(&path);
            }
            let _ = file.unlock();
        }
    }
}

/// Removes what the run of the free lock `file` (in `dir`, `<root>/runs`) left under the
/// prefix it names, if any; whether the lock file may go. It stays while a live node uses
/// the prefix (an orphaned stage still ending), for a later sweep.
fn remove_dead_prefix(mut file: &File, dir: &Path) -> bool {
    let mut text = String::new();
    if file.read_to_string(&mut text).is_err() {
        return true;
    }
    let Some(prefix) = text
        .lines()
        .find_map(|line| line.strip_prefix(PREFIX_LINE))
        .and_then(Prefix::from_full)
    else {
        return true;
    };
    let mut cfg = IpcConfig::new(prefix);
    if let Some(root) = dir.parent()
        && root != default_root()
    {
        cfg = cfg.with_root(root);
    }
    !matches!(cleanup_prefix(&cfg), Err(IpcError::PrefixInUse { .. }))
}

/// Whether `path` still names the open `file` (and not a newer file, or nothing).
fn still_named(file: &File, path: &Path) -> bool {
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(held), Ok(named)) => held.ino() == named.ino() && held.dev() == named.dev(),
        _ => false,
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Remove the name while still holding the lock, then unlock (on close). A process
        // that opened the old file meanwhile notices the rename check in `acquire_in`.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn private_tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("pg-guard-{name}-{}", std::process::id()))
    }

    #[test]
    fn a_lock_file_nobody_holds_is_removed_by_the_next_acquire_and_a_held_one_is_kept() {
        let root = private_tmp("stale");
        let held = RunLock::acquire_in(&root, "Held-1").unwrap();
        // What a run killed with SIGKILL leaves: its file, with no lock on it.
        let stale = root.join("runs").join("0123456789abcdef.lock");
        std::fs::write(&stale, "pid 999999\nKilled-1\n").unwrap();
        let other = root.join("runs").join("notes.txt");
        std::fs::write(&other, "not a lock").unwrap();
        let next = RunLock::acquire_in(&root, "Next-1").unwrap();
        assert!(!stale.exists(), "the stale lock file is still there");
        assert!(held.path().exists(), "a held lock's file was removed");
        assert!(other.exists(), "a file that is no lock was removed");
        let err = RunLock::acquire_in(&root, "Held-1").unwrap_err();
        assert!(matches!(err, IpcError::RunLive { .. }), "{err}");
        drop((held, next));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_run_id_is_live_once() {
        let root = private_tmp("lock");
        let first = RunLock::acquire_in(&root, "Collide-1").unwrap();
        let err = RunLock::acquire_in(&root, "Collide-1").unwrap_err();
        assert!(matches!(err, IpcError::RunLive { .. }), "{err}");
        let text = err.to_string();
        assert!(text.contains("Collide-1"), "{text}");
        assert!(
            text.contains(&format!("pid {}", std::process::id())),
            "{text}"
        );
        // Ids that differ only in case are different runs.
        let other = RunLock::acquire_in(&root, "collide-1").unwrap();
        drop(first);
        let again = RunLock::acquire_in(&root, "Collide-1").unwrap();
        drop((other, again));
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_foreign_or_empty_global_segment_is_handled_before_iceoryx2_sees_it() {
        let cfg = IpcConfig::unique();
        let path = shm_dir().join(format!(
            "{}9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt",
            cfg.prefix()
        ));
        // An empty segment of our own (a crashed start) is removed.
        std::fs::write(&path, b"").unwrap();
        guard_global_segment(&cfg).unwrap();
        assert!(!path.exists());
        // One of another account is refused with its owner named.
        std::fs::write(&path, b"").unwrap();
        if nix::unistd::chown(&path, Some(nix::unistd::Uid::from_raw(65534)), None).is_ok() {
            let err = guard_global_segment(&cfg).unwrap_err();
            assert!(matches!(err, IpcError::ForeignFile { .. }), "{err}");
            assert!(err.to_string().contains("uid 65534"), "{err}");
        } else {
            eprintln!("not root: the foreign-owner case is covered by tests/multiprocess.rs only");
        }
        std::fs::remove_file(&path).unwrap();
    }
}
