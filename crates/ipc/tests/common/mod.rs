//! Shared helpers of the integration tests: per-test domains that clean up after themselves,
//! bounded polling, and child processes started by re-executing the test binary.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use pushgrasp_ipc::{IpcConfig, cleanup_prefix, leftover_files};

/// Environment variable selecting the role of a re-executed test binary.
pub const CHILD_ROLE: &str = "PG_IPC_TEST_CHILD";
/// Lines of the child protocol on stdout start with this (libtest prints its own lines too).
pub const TAG: &str = "@@ ";

/// A test's own iceoryx2 domain. Dropping it removes everything of the prefix even when the
/// test failed; [`Domain::finish`] asserts that nothing was left.
pub struct Domain {
    pub cfg: IpcConfig,
}

impl Domain {
    pub fn new(cfg: IpcConfig) -> Self {
        Self { cfg }
    }

    /// Every node of the test must be dropped (and every child gone) before this.
    pub fn finish(self) {
        let report = cleanup_prefix(&self.cfg).expect("cleanup");
        let left = leftover_files(&self.cfg).expect("list leftovers");
        assert!(
            left.is_empty(),
            "leftovers after cleanup: {left:#?} (report {report:?})"
        );
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        let _ = cleanup_prefix(&self.cfg);
    }
}

/// Polls `f` every `step` until it returns `Some`, for at most `limit`.
pub fn eventually<T>(
    limit: Duration,
    step: Duration,
    mut f: impl FnMut() -> Option<T>,
) -> Option<T> {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(step);
    }
}

/// A child process running one role of `child_entry`; killed (SIGKILL) on drop.
pub struct ChildProc {
    pub child: Child,
    lines: mpsc::Receiver<String>,
}

impl ChildProc {
    /// Re-executes this test binary, running only `child_entry` with the given role and the
    /// domain's configuration in the environment.
    pub fn spawn(role: &str, cfg: &IpcConfig, extra: &[(&str, String)]) -> Self {
        let exe = std::env::current_exe().expect("current exe");
        let mut child = Command::new(exe)
            .args(["child_entry", "--exact", "--nocapture", "--test-threads=1"])
            .env(CHILD_ROLE, role)
            .envs(cfg.to_env())
            .envs(extra.iter().map(|(k, v)| (*k, v.clone())))
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn child");
        let stdout = child.stdout.take().expect("child stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                // libtest may print "test child_entry ... " in front of the first line.
                if let Some(at) = line.find(TAG)
                    && tx.send(line[at + TAG.len()..].to_owned()).is_err()
                {
                    break;
                }
            }
        });
        Self { child, lines: rx }
    }

    /// The next protocol line, waiting at most `limit`.
    pub fn line(&self, limit: Duration) -> String {
        self.lines
            .recv_timeout(limit)
            .unwrap_or_else(|e| panic!("no line from child within {limit:?}: {e}"))
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends SIGTERM (through kill(1): the crate forbids unsafe code, so no libc here).
    pub fn terminate(&self) {
        self.signal("TERM");
    }

    /// Sends the signal named `name` (`TERM`, `STOP`, `CONT`, ...).
    pub fn signal(&self, name: &str) {
        let status = Command::new("kill")
            .args([&format!("-{name}"), &self.child.id().to_string()])
            .status()
            .expect("run kill");
        assert!(status.success());
    }

    /// Waits for the exit, at most `limit`.
    pub fn wait_exit(&mut self, limit: Duration) -> std::process::ExitStatus {
        let status = eventually(limit, Duration::from_millis(20), || {
            self.child.try_wait().ok().flatten()
        });
        status.unwrap_or_else(|| panic!("child did not exit within {limit:?}"))
    }
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.kill();
        }
    }
}

/// Prints a child protocol line.
pub fn say(msg: impl std::fmt::Display) {
    println!("{TAG}{msg}");
}

/// Percentile of a sorted sample, in microseconds.
pub fn pct(sorted: &[Duration], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i].as_secs_f64() * 1e6
}
