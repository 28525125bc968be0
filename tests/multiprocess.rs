//! The stages as separate processes over iceoryx2: same results as the
//! in-process runner, and a run that survives or reports dying stages.
//! Every test uses its own iceoryx2 prefix and checks that nothing is left.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::{Running, prefix_env};
use nix::sys::signal::Signal;
use pushgrasp_ipc::{IpcConfig, Prefix};

fn pushgrasp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushgrasp-mp-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A prefix id unique to this test process and test.
fn prefix_id(test: &str) -> String {
    format!("t{}-{test}", std::process::id() % 100_000)
}

/// The plan document without its timings, as comparable text.
fn result_of(o: &Output) -> String {
    assert!(
        o.status.success(),
        "plan failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let mut doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let obj = doc.as_object_mut().unwrap();
    for key in ["elapsed_s", "evaluations_per_second", "run_id", "run_dir"] {
        obj.remove(key);
    }
    obj["params"].as_object_mut().unwrap().remove("threads");
    serde_json::to_string(&doc).unwrap()
}

fn assert_no_leftovers(id: &str) {
    let cfg = IpcConfig::new(Prefix::for_run(id).unwrap());
    let left = pushgrasp_ipc::leftover_files(&cfg).unwrap();
    assert!(left.is_empty(), "files left behind: {left:?}");
    let prefix = format!("pg_{id}_");
    let shm: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .collect();
    assert!(
        shm.is_empty(),
        "/dev/shm still has {} files of {prefix}",
        shm.len()
    );
    assert!(
        common::stage_pids(&prefix_env(id), "").is_empty(),
        "stage processes of {id} still running"
    );
}

/// A long recorded plan of `perturbations` on 2 worker processes, running in the
/// background, with JSON progress lines.
fn start_long_run(id: &str, dir: &Path, perturbations: &str, extra: &[&str]) -> Running {
    let mut command = Command::new(env!("CARGO_BIN_EXE_pushgrasp"));
    command
        .args(common::plug_run(perturbations))
        .args(["--json", "--ipc-prefix", id])
        .args(["--run-id", id, "--record"])
        .arg(dir)
        .args(extra);
    Running::spawn(command)
}

/// Waits for the run's end (at most two minutes, a hang guard); the exit status and
/// stdout as an `Output`, and the stderr lines.
fn finish(run: Running) -> (Output, String) {
    let (status, stdout, stderr) = run.finish(Duration::from_secs(120));
    let output = Output {
        status,
        stdout,
        stderr: stderr.clone().into_bytes(),
    };
    (output, stderr)
}

#[test]
fn results_equal_the_in_process_runner_with_1_2_and_4_workers() {
    let common = [
        "plan",
        "--shape",
        "tabbed_bracket",
        "--rho",
        "4",
        "-n",
        "60",
        "--seed",
        "3",
        "--json",
        "-q",
    ];
    let reference = result_of(&pushgrasp(&[&common[..], &["--in-process"]].concat()));
    for workers in ["1", "2", "4"] {
        let id = prefix_id(&format!("same{workers}"));
        let o = pushgrasp(&[&common[..], &["--workers", workers, "--ipc-prefix", &id]].concat());
        assert_eq!(result_of(&o), reference, "{workers} workers");
        assert_no_leftovers(&id);
    }
}

#[test]
fn a_stop_rule_in_the_aggregator_stops_the_run_like_in_process() {
    let common = [
        "plan",
        "--shape",
        "rectangle",
        "-n",
        "400",
        "--stop",
        "window",
        "--json",
        "-q",
    ];
    let reference = result_of(&pushgrasp(&[&common[..], &["--in-process"]].concat()));
    let id = prefix_id("stop");
    let o = pushgrasp(&[&common[..], &["--ipc-prefix", &id]].concat());
    assert_eq!(result_of(&o), reference);
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(doc["stopped_early"].as_bool().unwrap());
    assert_no_leftovers(&id);
}

/// Names of the logged requeues in the aggregator's log.
fn requeues(run: &Path) -> Vec<String> {
    let log = pushgrasp(&[
        "log",
        "cat",
        run.join("aggregate.mcap").to_str().unwrap(),
        "--topic",
        "lease_requeued",
    ]);
    String::from_utf8_lossy(&log.stdout)
        .lines()
        .map(str::to_string)
        .collect()
}

/// The same run in one process: results do not depend on workers, threads or processes.
fn in_process_reference(perturbations: &str) -> String {
    let run = common::plug_run(perturbations);
    result_of(&pushgrasp(
        &[&run[..], &["--json", "-q", "--in-process"]].concat(),
    ))
}

#[test]
fn a_killed_worker_has_its_leases_requeued_and_the_result_is_unchanged() {
    let dir = temp_dir("kill-worker");
    let id = prefix_id("killw");
    // Long enough that a worker starting a second late still finds work to hold.
    let mut run = start_long_run(&id, &dir, "4000", &[]);
    run.wait_for_progress(150);
    run.wait_for_every_worker(&dir.join(&id), 2, 150);
    // Killed while the run is live: every worker is frozen around the kill.
    let mut frozen = run.freeze_workers(&prefix_env(&id), 2);
    let victims = common::stage_pids(&prefix_env(&id), "worker --instance 0");
    assert_eq!(victims.len(), 1, "{victims:?}");
    frozen.kill(victims[0]);
    frozen.thaw();
    let (o, _) = finish(run);
    assert_eq!(result_of(&o), in_process_reference("4000"));
    let requeued = requeues(&dir.join(&id));
    assert!(
        requeued.iter().any(|l| l.contains("worker_gone")),
        "{requeued:?}"
    );
    assert_no_leftovers(&id);
    // The dead worker's log is truncated: verify checks what it can and exits 5, not 0
    // (the audit is incomplete) and not 4 (nothing computes differently).
    let verify = pushgrasp(&["replay", dir.join(&id).to_str().unwrap(), "--verify"]);
    assert_eq!(
        verify.status.code(),
        Some(5),
        "{}",
        String::from_utf8_lossy(&verify.stdout)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_hung_worker_loses_its_lease_to_the_timeout() {
    let dir = temp_dir("hang-worker");
    let id = prefix_id("hangw");
    // The stopped worker always holds a lease: one it is evaluating, or one whose results
    // are folded but that it never reported finished. Either times out after 0.2 s while
    // the other worker evaluates the thousands of perturbations still to come alone.
    let mut run = start_long_run(&id, &dir, "6000", &["--lease-timeout", "0.2"]);
    run.wait_for_progress(150);
    run.wait_for_every_worker(&dir.join(&id), 2, 150);
    // Both workers are frozen first, so worker-1 is stopped while the run is live;
    // then only worker-0 goes on.
    let mut frozen = run.freeze_workers(&prefix_env(&id), 2);
    let survivors = common::stage_pids(&prefix_env(&id), "worker --instance 0");
    assert_eq!(survivors.len(), 1, "{survivors:?}");
    frozen.release(survivors[0]);
    let (o, stderr) = finish(run);
    drop(frozen);
    assert_eq!(result_of(&o), in_process_reference("6000"));
    let requeued = requeues(&dir.join(&id));
    assert!(
        requeued.iter().any(|l| l.contains("timeout")),
        "{requeued:?}"
    );
    // The operator is told which worker stopped answering.
    assert!(stderr.contains("worker-1 stopped answering"), "{stderr}");
    assert_no_leftovers(&id);
    let _ = std::fs::remove_dir_all(&dir);
}

fn a_dead_stage_is_reported(stage: &str) {
    let dir = temp_dir(&format!("kill-{stage}"));
    let id = prefix_id(&format!("kill{stage}"));
    let mut run = start_long_run(&id, &dir, "1500", &[]);
    run.wait_for_progress(100);
    // Killed while the run is live: the workers are frozen around the kill.
    let frozen = run.freeze_workers(&prefix_env(&id), 2);
    let victims = common::stage_pids(&prefix_env(&id), &format!("stage {stage}"));
    assert_eq!(victims.len(), 1);
    common::signal(victims[0], Signal::SIGKILL);
    frozen.thaw();
    // Noticed at all: `finish` fails the test if the run is still going after two minutes.
    let (o, stderr) = finish(run);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert_no_leftovers(&id);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_aggregator_fails_the_run_cleanly() {
    a_dead_stage_is_reported("aggregate");
}

#[test]
fn a_killed_perturb_stage_fails_the_run_cleanly() {
    a_dead_stage_is_reported("perturb");
}

#[test]
fn garbage_on_the_results_topic_is_logged_and_ignored() {
    let dir = temp_dir("garbage");
    let id = prefix_id("garbage");
    // The frozen workers hold their leases for as long as the test needs.
    let mut run = start_long_run(&id, &dir, "1500", &["--lease-timeout", "60"]);
    run.wait_for_progress(50);
    // Sent while the run cannot end: the aggregator reads every sample before its result.
    let frozen = run.freeze_workers(&prefix_env(&id), 2);
    let cfg = IpcConfig::new(Prefix::for_run(&id).unwrap()).with_workers(2);
    {
        let node =
            pushgrasp_ipc::IpcNode::new(&cfg, pushgrasp_ipc::Role::Custom("intruder".into()))
                .unwrap();
        let publisher = node.results_publisher().unwrap();
        let mut sent = 0;
        let start = Instant::now();
        // A full queue is retried; the time limit only guards against a hang.
        while sent < 5 && start.elapsed() < Duration::from_secs(30) {
            if publisher
                .send(b"\xff\x00 definitely not CBOR")
                .is_ok_and(|n| n > 0)
            {
                sent += 1;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        assert_eq!(sent, 5);
    }
    assert!(run.is_live(), "the run ended while its workers were frozen");
    frozen.thaw();
    let (o, _) = finish(run);
    assert_eq!(result_of(&o), in_process_reference("1500"));
    let rejected = pushgrasp(&[
        "log",
        "cat",
        dir.join(&id).join("aggregate.mcap").to_str().unwrap(),
        "--topic",
        "rejected",
    ]);
    let rejected = String::from_utf8_lossy(&rejected.stdout).to_string();
    assert!(rejected.lines().count() >= 5, "{rejected}");
    assert_no_leftovers(&id);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_adaptive_run_is_the_same_in_process_and_with_1_2_and_4_worker_processes_and_verifies() {
    let dir = temp_dir("adaptive");
    let record = dir.to_str().unwrap();
    let common = [
        "plan",
        "--shape",
        "plug",
        "-n",
        "150",
        "--seed",
        "4",
        "--policy",
        "thompson:arms=4",
        "--json",
        "-q",
        "--record",
        record,
    ];
    let in_process = |workers: &str| {
        let id = prefix_id(&format!("adaptive-threads{workers}"));
        let o = pushgrasp(
            &[
                &common[..],
                &["--in-process", "--workers", workers, "--run-id", &id],
            ]
            .concat(),
        );
        (id, result_of(&o))
    };
    let (first, reference) = in_process("1");
    let mut runs = vec![first];
    for workers in ["2", "4"] {
        let (id, result) = in_process(workers);
        assert_eq!(result, reference, "{workers} threads");
        runs.push(id);
    }
    for workers in ["1", "2", "4"] {
        let id = prefix_id(&format!("adaptive{workers}"));
        let o = pushgrasp(
            &[
                &common[..],
                &["--workers", workers, "--ipc-prefix", &id, "--run-id", &id],
            ]
            .concat(),
        );
        assert_eq!(result_of(&o), reference, "{workers} worker processes");
        assert_no_leftovers(&id);
        runs.push(id);
    }
    let doc: serde_json::Value = serde_json::from_str(&reference).unwrap();
    let summary = &doc["allocation"];
    assert!(
        summary["evaluations"].as_u64().unwrap() < summary["fixed_evaluations"].as_u64().unwrap(),
        "{summary}"
    );
    for id in runs {
        let run = dir.join(&id);
        let verify = pushgrasp(&["replay", run.to_str().unwrap(), "--verify"]);
        assert_eq!(
            verify.status.code(),
            Some(0),
            "{id}: {}",
            String::from_utf8_lossy(&verify.stdout)
        );
        let again = pushgrasp(&[
            "replay",
            run.to_str().unwrap(),
            "--aggregate-only",
            "--json",
        ]);
        let again: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
        assert_eq!(again["matches_logged"], true, "{id}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
