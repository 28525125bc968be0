//! Shared helpers of the binary's integration tests: the stage processes of a run, freezing
//! them (SIGSTOP) around a fault injection so that the run cannot end meanwhile, the files a
//! run leaves, and a `plan` in the background whose JSON progress lines can be awaited.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test
#![allow(dead_code)] // each test file uses a part

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::Signal;

/// `plan` of the built-in plug at `--rho 10` with two worker processes and
/// `perturbations` perturbations: the run the multi-process tests fault.
pub const fn plug_run(perturbations: &str) -> [&str; 9] {
    [
        "plan",
        "--shape",
        "plug",
        "--rho",
        "10",
        "-n",
        perturbations,
        "--workers",
        "2",
    ]
}

/// A test's scratch directory under the system's temporary directory, named after the
/// test and this test process. It is removed when the test passes and kept when it fails
/// (its path is printed then), so that a failure can be examined afterwards.
pub struct ScratchDir {
    path: PathBuf,
}

impl ScratchDir {
    /// `<tmp>/pushgrasp-<name>-<pid>`, emptied and created.
    pub fn new(name: &str) -> Self {
        let path = std::env::temp_dir().join(format!("pushgrasp-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).unwrap();
        ScratchDir { path }
    }
}

impl std::ops::Deref for ScratchDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for ScratchDir {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<std::ffi::OsStr> for ScratchDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.path.as_os_str()
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("test files kept in {}", self.path.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// The environment entry that marks the stages of the run with prefix id `id`.
pub fn prefix_env(id: &str) -> String {
    format!("PUSHGRASP_IPC_PREFIX=pg_{id}_")
}

/// The environment entry that marks the stages started by the `plan` process `pid`.
pub fn supervisor_env(pid: u32) -> String {
    format!("PUSHGRASP_SUPERVISOR_PID={pid}")
}

/// The state letter of `/proc/<pid>/stat` (`R`, `S`, `T`, `Z`, ...), if the process exists.
fn state_of(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The state follows the command name, which is in parentheses and may hold spaces.
    stat.rsplit_once(')')?.1.trim_start().chars().next()
}

/// Live (not zombie) processes whose environment has the entry `var` (`NAME=value`),
/// with their command lines.
pub fn processes_with_env(var: &str) -> Vec<(i32, String)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().filter_map(|e| e.ok()) {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(environ) = std::fs::read(entry.path().join("environ")) else {
            continue;
        };
        if !environ.split(|&b| b == 0).any(|v| v == var.as_bytes()) {
            continue;
        }
        if state_of(pid).is_none_or(|s| s == 'Z') {
            continue;
        }
        let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        found.push((pid, String::from_utf8_lossy(&cmdline).replace('\0', " ")));
    }
    found
}

/// Pids of the live processes whose environment has the entry `var`.
pub fn pids_with_env(var: &str) -> Vec<i32> {
    processes_with_env(var)
        .into_iter()
        .map(|(pid, _)| pid)
        .collect()
}

/// Pids of the stage processes marked by `var` whose command line contains `needle`
/// (`"stage worker"` for every worker, `"worker --instance 1"` for one).
pub fn stage_pids(var: &str, needle: &str) -> Vec<i32> {
    processes_with_env(var)
        .into_iter()
        .filter(|(_, cmdline)| cmdline.contains(" stage ") && cmdline.contains(needle))
        .map(|(pid, _)| pid)
        .collect()
}

pub fn signal(pid: i32, sig: Signal) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), sig).unwrap();
}

/// Processes stopped with SIGSTOP, continued when this is dropped (also when a test
/// fails, so that nothing stays stopped behind it). A run whose workers are all frozen
/// cannot end: what a test does meanwhile happens while the run is live.
pub struct Frozen {
    pids: Vec<i32>,
}

impl Frozen {
    /// Stops every process of `pids` and waits until each one is stopped (or gone).
    pub fn stop(pids: Vec<i32>) -> Self {
        assert!(!pids.is_empty(), "nothing to freeze");
        for &pid in &pids {
            signal(pid, Signal::SIGSTOP);
        }
        // SIGSTOP takes effect when the process next runs; a hang guard, not a timing.
        let deadline = Instant::now() + Duration::from_secs(30);
        for &pid in &pids {
            while state_of(pid).is_some_and(|s| s != 'T' && s != 't' && s != 'Z') {
                assert!(Instant::now() < deadline, "process {pid} did not stop");
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Self { pids }
    }

    /// Kills one of the frozen processes; the others stay stopped.
    pub fn kill(&mut self, pid: i32) {
        assert!(self.pids.contains(&pid), "{pid} is not frozen");
        signal(pid, Signal::SIGKILL);
        self.pids.retain(|&p| p != pid);
    }

    /// Continues one of the frozen processes; the others stay stopped.
    pub fn release(&mut self, pid: i32) {
        assert!(self.pids.contains(&pid), "{pid} is not frozen");
        signal(pid, Signal::SIGCONT);
        self.pids.retain(|&p| p != pid);
    }

    /// Continues every process still frozen.
    pub fn thaw(self) {}
}

impl Drop for Frozen {
    fn drop(&mut self) {
        for &pid in &self.pids {
            // It may be gone by now (the run was ended around it).
            let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), Signal::SIGCONT);
        }
    }
}

/// Every file whose name starts with `head`, in /dev/shm and the private iceoryx2 root.
pub fn files_starting_with(head: &str) -> Vec<PathBuf> {
    let root = pushgrasp_ipc::default_root();
    let mut out = Vec::new();
    let dirs = [
        PathBuf::from("/dev/shm"),
        root.clone(),
        root.join("services"),
        root.join("nodes"),
    ];
    for dir in dirs {
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in rd.filter_map(|e| e.ok()) {
            if e.file_name().to_string_lossy().starts_with(head) {
                out.push(e.path());
            }
        }
    }
    out
}

/// Waits until no process marked by `var` lives and no file starting with `head` is
/// left; panics with what is still there after `limit` (a hang guard).
pub fn wait_until_gone(var: &str, head: &str, limit: Duration) {
    let deadline = Instant::now() + limit;
    loop {
        let (processes, files) = (processes_with_env(var), files_starting_with(head));
        if processes.is_empty() && files.is_empty() {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "after {limit:?}: processes {processes:?} and files {files:?} still there"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A `plan` in the background: its stdout collected, its stderr lines collected and the
/// `done` counts of its JSON progress lines (`--json`) passed on as they come.
pub struct Running {
    pub child: Child,
    stdout: std::thread::JoinHandle<Vec<u8>>,
    stderr: std::thread::JoinHandle<Vec<String>>,
    progress: std::sync::mpsc::Receiver<u64>,
}

impl Running {
    pub fn spawn(mut command: Command) -> Self {
        let mut child = command
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, progress) = std::sync::mpsc::channel();
        let err = child.stderr.take().unwrap();
        let stderr = std::thread::spawn(move || {
            let mut lines = Vec::new();
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if let Ok(v) = serde_json::from_str::<serde_json::Value>(&line)
                    && let Some(done) = v["data"]["done"].as_u64()
                {
                    let _ = tx.send(done);
                }
                lines.push(line);
            }
            lines
        });
        let mut out = child.stdout.take().unwrap();
        let stdout = std::thread::spawn(move || {
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut out, &mut bytes).unwrap();
            bytes
        });
        Running {
            child,
            stdout,
            stderr,
            progress,
        }
    }

    /// Returns once a progress line says `done` perturbations or more are folded.
    pub fn wait_for_progress(&self, done: u64) {
        let deadline = Instant::now() + Duration::from_secs(120);
        while Instant::now() < deadline {
            match self.progress.recv_timeout(Duration::from_secs(1)) {
                Ok(d) if d >= done => return,
                Ok(_) | Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
            }
        }
        panic!("the run did not reach {done} perturbations");
    }

    /// Returns once `more` perturbations beyond the latest progress line seen so far are
    /// folded (or the run has ended, which a test notices when it freezes the workers).
    pub fn wait_for_more_progress(&self, more: u64) {
        let latest = self.progress.try_iter().max().unwrap_or(0);
        self.wait_for_progress(latest + more);
    }

    /// Waits until every one of `workers` workers of the run recording into `run_dir` has
    /// opened its log, then for `more` perturbations folded after that. A worker that
    /// starts late (under load the other may fold hundreds of perturbations first) has then
    /// asked for work and holds a lease, which a fault injected into it must act on.
    pub fn wait_for_every_worker(&self, run_dir: &Path, workers: u32, more: u64) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while (0..workers).any(|w| !run_dir.join(format!("worker-{w}.mcap")).exists()) {
            assert!(
                Instant::now() < deadline,
                "not every worker of {} started within 60 s",
                run_dir.display()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        self.wait_for_more_progress(more);
    }

    /// Whether the `plan` process has not exited yet.
    pub fn is_live(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// Freezes the `workers` worker processes of this run (marked by `var`) and checks
    /// that the run is still live: until the result is dropped, the run cannot end.
    pub fn freeze_workers(&mut self, var: &str, workers: usize) -> Frozen {
        let pids = stage_pids(var, "stage worker");
        assert_eq!(pids.len(), workers, "worker processes {pids:?}");
        let frozen = Frozen::stop(pids);
        assert!(
            self.is_live(),
            "the run ended before its workers were frozen"
        );
        frozen
    }

    /// Waits at most `limit`; kills the run if it takes longer (a hang is a failure).
    /// The exit status, stdout and the stderr lines joined.
    pub fn finish(mut self, limit: Duration) -> (ExitStatus, Vec<u8>, String) {
        let deadline = Instant::now() + limit;
        let status = loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                break s;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!("the run hung for more than {limit:?}");
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        (
            status,
            self.stdout.join().unwrap(),
            self.stderr.join().unwrap().join("\n"),
        )
    }
}
