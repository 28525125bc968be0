//! Runs that survive faults (issue 9, item 2): `pushgrasp resume` finishes a recorded run
//! whose aggregator, perturb stage or supervisor was killed, with the result of an
//! uninterrupted run; a worker killed while the run starts does not fail the run; a
//! stopped worker is reported. `scripts/soak-resume.sh` runs the random version 100 times.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::{Running, supervisor_env};
use pushgrasp_ipc::Prefix;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
}

fn pushgrasp(args: &[&str]) -> Output {
    bin().args(args).output().expect("the binary runs")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushgrasp-res-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn unique(test: &str) -> String {
    format!("r{}-{test}", std::process::id() % 100_000)
}

/// The run the tests record, interrupt and resume.
const RUN: [&str; 9] = common::plug_run("1500");

/// `resume --json` of a run directory: the whole document.
fn resume(run: &Path) -> serde_json::Value {
    let o = pushgrasp(&["resume", run.to_str().unwrap(), "--json"]);
    assert!(
        o.status.success(),
        "resume failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// The plan report of an uninterrupted recorded run into `dir`. Its run id names the
/// directory: two tests computing their references at once must not share a live run id.
fn reference(dir: &Path) -> serde_json::Value {
    let id = format!("reference-{}", dir.file_name().unwrap().to_string_lossy());
    let o = pushgrasp(
        &[
            &RUN[..],
            &[
                "--json",
                "-q",
                "--record",
                dir.to_str().unwrap(),
                "--run-id",
                &id,
            ],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc = resume(&dir.join(&id));
    assert_eq!(doc["already_complete"], true);
    doc["report"].clone()
}

fn stages_of(supervisor: u32, needle: &str) -> Vec<i32> {
    common::stage_pids(&supervisor_env(supervisor), needle)
}

fn kill(pid: i32, signal: nix::sys::signal::Signal) {
    common::signal(pid, signal);
}

/// `plan` of `RUN` recorded into `dir/<id>`, quiet.
fn start(dir: &Path, id: &str) -> Child {
    bin()
        .args(RUN)
        .args([
            "--json",
            "-q",
            "--record",
            dir.to_str().unwrap(),
            "--run-id",
            id,
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// `plan` of `RUN` recorded into `dir/<id>` with `extra` options, reporting progress.
fn start_with_progress(dir: &Path, id: &str, extra: &[&str]) -> Running {
    let mut command = bin();
    command.args(RUN).args(extra).args([
        "--json",
        "--record",
        dir.to_str().unwrap(),
        "--run-id",
        id,
    ]);
    Running::spawn(command)
}

#[test]
fn a_run_whose_aggregator_perturb_stage_or_supervisor_died_resumes_to_the_same_result() {
    let dir = temp_dir("killed");
    let reference = reference(&dir);
    for victim in ["stage aggregate", "stage perturb", "plan"] {
        let id = unique(&victim.replace(' ', "-"));
        let mut plan = start_with_progress(&dir, &id, &[]);
        let run = dir.join(&id);
        plan.wait_for_progress(150);
        let supervisor = plan.child.id();
        // Killed while the run is live: its workers are frozen around the kill.
        let frozen = plan.freeze_workers(&supervisor_env(supervisor), 2);
        if victim == "plan" {
            plan.child.kill().unwrap();
        } else {
            let pids = stages_of(supervisor, victim);
            assert_eq!(pids.len(), 1, "{victim}: {pids:?}");
            kill(pids[0], nix::sys::signal::Signal::SIGKILL);
        }
        frozen.thaw();
        let (status, _, stderr) = plan.finish(Duration::from_secs(120));
        assert!(
            !status.success(),
            "{victim}: the run finished anyway: {stderr}"
        );
        // Orphans of a killed plan finish their logs, remove the run's files and go.
        common::wait_until_gone(
            &supervisor_env(supervisor),
            &format!("pg_{}", Prefix::run_id_hash(&id)),
            Duration::from_secs(30),
        );
        let doc = resume(&run);
        assert_eq!(doc["already_complete"], false, "{victim}");
        assert!(doc["reused"].as_u64().unwrap() > 0, "{victim}: {doc}");
        assert_eq!(doc["report"], reference, "{victim}");
        for log in doc["logs"].as_array().unwrap() {
            assert!(Path::new(log.as_str().unwrap()).starts_with(&run), "{log}");
        }
        // The continuation's logs replay like any stage's (the killed stage's log is
        // truncated, which verify reports on its own).
        let verify = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
        let text = String::from_utf8_lossy(&verify.stdout);
        assert!(text.contains("aggregate-1  identical"), "{victim}: {text}");
        // A second resume finds the continuation's result.
        let again = resume(&run);
        assert_eq!(again["already_complete"], true);
        assert_eq!(again["report"], reference);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resume_refuses_a_directory_without_a_run() {
    let dir = temp_dir("empty");
    let o = pushgrasp(&["resume", dir.to_str().unwrap()]);
    // A directory without stage logs is invalid input (3), as for `replay --verify`.
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_worker_killed_while_the_run_starts_does_not_fail_the_run() {
    let dir = temp_dir("early");
    let reference = reference(&dir);
    for trial in 0..5 {
        let id = unique(&format!("early{trial}"));
        let mut plan = start(&dir, &id);
        let started = Instant::now();
        // As soon as worker-1 exists: before it can have read its start-up input.
        let victim = loop {
            if let Some(&pid) = stages_of(plan.id(), "worker --instance 1").first() {
                break pid;
            }
            assert!(started.elapsed() < Duration::from_secs(20), "no worker-1");
            std::thread::sleep(Duration::from_micros(200));
        };
        kill(victim, nix::sys::signal::Signal::SIGKILL);
        let status = plan.wait().unwrap();
        let mut stderr = String::new();
        std::io::Read::read_to_string(&mut plan.stderr.take().unwrap(), &mut stderr).unwrap();
        assert!(status.success(), "trial {trial}: {stderr}");
        assert_eq!(resume(&dir.join(&id))["report"], reference, "trial {trial}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stopped_worker_is_reported() {
    let dir = temp_dir("stopped");
    let id = unique("stopped");
    let mut plan = start_with_progress(&dir, &id, &["--lease-timeout", "1"]);
    plan.wait_for_progress(150);
    plan.wait_for_every_worker(&dir.join(&id), 2, 150);
    // Both workers are frozen first, so worker-1 is stopped while the run is live; then
    // only worker-0 goes on, and worker-1 stays stopped until the run is over.
    let supervisor = supervisor_env(plan.child.id());
    let mut frozen = plan.freeze_workers(&supervisor, 2);
    let survivors = stages_of(plan.child.id(), "worker --instance 0");
    assert_eq!(survivors.len(), 1, "{survivors:?}");
    frozen.release(survivors[0]);
    let (status, _, stderr) = plan.finish(Duration::from_secs(120));
    drop(frozen);
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains("worker-1 stopped answering"),
        "not reported: {stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
