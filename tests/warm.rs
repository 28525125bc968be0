//! The warm pipeline: stage processes started once that serve many runs.
//! Every test starts its own pipeline under its own prefix and checks that
//! shutting it down leaves no shared memory behind.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;
use common::ScratchDir;

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use pushgrasp_core::{PlanParams, Point};
use pushgrasp_events::{PlanRequest, RunInfo, ShapeInput, StopReason};
use pushgrasp_ipc::Prefix;
use pushgrasp_pipeline::replay::{load_run, verify};
use pushgrasp_run::{Mode, Run, RunFailure, WarmConfig, WarmHandle, WarmPipeline};

fn temp_dir(name: &str) -> ScratchDir {
    ScratchDir::new(&format!("warm-{name}"))
}

fn params(seed: u64, perturbations: usize) -> PlanParams {
    PlanParams {
        perturbations,
        density: 3.0,
        seed,
        ..PlanParams::default()
    }
}

fn request(shape: &str, params: PlanParams) -> PlanRequest {
    let file = pushgrasp_shapes::builtin(shape).unwrap();
    PlanRequest {
        shape: ShapeInput {
            name: file.name,
            units: file.units,
            vertices: file.vertices,
            center_of_mass: file.center_of_mass,
        },
        image: None,
        params,
    }
}

fn direct(request: &PlanRequest) -> pushgrasp_core::PlanReport {
    let vertices: Vec<Point> = request
        .shape
        .vertices
        .iter()
        .map(|&[x, y]| Point::new(x, y))
        .collect();
    let com = request.shape.center_of_mass.map(|[x, y]| Point::new(x, y));
    let model = pushgrasp_core::ObjectModel::build(&vertices, com, request.params.clone()).unwrap();
    pushgrasp_core::plan(&model)
}

fn run(run_id: &str, request: PlanRequest, workers: u32) -> Run {
    let info = RunInfo {
        run_id: run_id.to_string(),
        pushgrasp_version: "test".into(),
        git_commit: "test".into(),
        command_line: vec!["test".into()],
        mode: "warm".into(),
        workers,
        seed: request.params.seed,
        params: request.params.clone(),
        started_unix_ns: 0,
        batch_size: 4,
        lease_timeout_ms: 10_000,
        progress_every: 0,
        leases_per_worker: 2,
        protocol: RunInfo::CURRENT_PROTOCOL,
        workers_draw: true,
    };
    Run::new(info, request, workers, Mode::InProcess)
}

/// The prefix id of the pipeline `start(prefix, ..)` starts.
fn prefix_id(prefix: &str) -> String {
    format!("t{}-{prefix}", std::process::id() % 100_000)
}

/// The warm pipeline's configuration for this test's own prefix.
fn config(prefix: &str, workers: u32) -> WarmConfig {
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_pushgrasp"));
    WarmConfig::new(exe, Prefix::for_run(&prefix_id(prefix)).unwrap(), workers)
}

fn start(prefix: &str, workers: u32) -> WarmPipeline {
    WarmPipeline::start(config(prefix, workers)).unwrap()
}

fn shut_down(pipeline: WarmPipeline) {
    let leftovers = pipeline.shutdown().unwrap();
    assert!(leftovers.is_empty(), "shared memory left: {leftovers:?}");
}

fn assert_replays(run_dir: &Path) {
    let recording = load_run(run_dir).unwrap();
    assert!(
        recording.absent_stages().is_empty(),
        "{}: {:?}",
        run_dir.display(),
        recording.absent_stages()
    );
    let report = verify(&recording).unwrap();
    assert!(report.is_consistent(), "{}: {report:?}", run_dir.display());
}

fn kill(pid: u32) {
    use nix::sys::signal::{Signal, kill};
    kill(nix::unistd::Pid::from_raw(pid as i32), Signal::SIGKILL).unwrap();
}

fn pid_of(pipeline: &WarmPipeline, label: &str) -> u32 {
    pipeline
        .pids()
        .into_iter()
        .find(|(l, _)| l == label)
        .map(|(_, pid)| pid)
        .unwrap()
}

#[test]
fn many_runs_on_one_warm_pipeline_equal_the_planner_and_replay() {
    for workers in [1, 2] {
        let dir = temp_dir(&format!("many-{workers}"));
        let mut pipeline = start(&format!("many{workers}"), workers);
        let cases = [
            ("l_bracket", params(1, 40)),
            ("t_bracket", params(2, 25)),
            ("l_bracket", params(3, 33)),
            ("l_bracket", params(1, 40)),
        ];
        for (i, (shape, params)) in cases.into_iter().enumerate() {
            let request = request(shape, params);
            let mut one = run(&format!("many-{workers}-{i}"), request.clone(), workers);
            one.record_dir = Some(dir.to_path_buf());
            let finished = pipeline.execute(&one, |_| {}).unwrap();
            assert_eq!(finished.result.report, direct(&request), "run {i}");
            assert_eq!(finished.stop, Some(StopReason::Completed));
            assert_replays(finished.run_dir.as_deref().unwrap());
        }
        let health = pipeline.health();
        assert_eq!(health.runs, 4);
        assert_eq!(health.restarts, 0);
        assert_eq!(health.processes_alive, health.processes_expected);
        shut_down(pipeline);
    }
}

#[test]
fn a_worker_killed_during_a_run_is_restarted_and_the_result_is_unchanged() {
    let dir = temp_dir("worker-kill");
    let mut pipeline = start("wkill", 2);
    let request = request("l_bracket", params(5, 4000));
    let victim = pid_of(&pipeline, "worker-0");
    let other = pid_of(&pipeline, "worker-1");
    let stages = common::prefix_env(&prefix_id("wkill"));
    let mut one = run("worker-kill", request.clone(), 2);
    one.record_dir = Some(dir.to_path_buf());
    let mut killed = false;
    // worker-1 is stopped around the kill and until a replacement worker-0 runs: the run
    // cannot end before the pipeline has noticed the death (it would otherwise notice it
    // only after the run if worker-1 did the rest first).
    let mut other_stopped = None;
    let finished = pipeline
        .execute(&one, |p| {
            if !killed && p.done > 0 {
                other_stopped = Some(common::Frozen::stop(vec![other as i32]));
                kill(victim);
                killed = true;
            } else if other_stopped.is_some()
                && common::stage_pids(&stages, "worker --instance 0")
                    .iter()
                    .any(|&pid| pid != victim as i32)
            {
                other_stopped = None;
            }
        })
        .unwrap();
    drop(other_stopped);
    assert!(killed, "the run ended before a progress event");
    assert_eq!(finished.result.report, direct(&request));
    assert_replays(finished.run_dir.as_deref().unwrap());
    assert_eq!(
        finished.lost_workers.len(),
        1,
        "{:?}",
        finished.lost_workers
    );
    assert!(pipeline.health().restarts >= 1);
    // The replacement serves the next run like the others.
    let next = request_run("after-worker-kill", 2);
    let finished = pipeline.execute(&next.0, |_| {}).unwrap();
    assert_eq!(finished.result.report, direct(&next.1));
    assert_ne!(pid_of(&pipeline, "worker-0"), victim);
    shut_down(pipeline);
}

fn request_run(run_id: &str, workers: u32) -> (Run, PlanRequest) {
    let request = request("l_bracket", params(9, 30));
    (run(run_id, request.clone(), workers), request)
}

#[test]
fn perturb_killed_between_runs_the_next_run_is_served() {
    let mut pipeline = start("pkill", 2);
    let (first, request) = request_run("before-perturb-kill", 2);
    assert_eq!(
        pipeline.execute(&first, |_| {}).unwrap().result.report,
        direct(&request)
    );
    let victim = pid_of(&pipeline, "perturb");
    kill(victim);
    let until = Instant::now() + Duration::from_secs(10);
    while pipeline.health().processes_alive == pipeline.health().processes_expected {
        assert!(
            Instant::now() < until,
            "the killed perturb stage still counts as alive"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let (second, request) = request_run("after-perturb-kill", 2);
    let finished = pipeline.execute(&second, |_| {}).unwrap();
    assert_eq!(finished.result.report, direct(&request));
    assert_ne!(pid_of(&pipeline, "perturb"), victim);
    assert!(pipeline.health().restarts >= 1);
    shut_down(pipeline);
}

#[test]
fn a_worker_killed_between_runs_is_one_restart_and_the_runs_go_on() {
    let mut pipeline = start("wkill-idle", 2);
    let victim = pid_of(&pipeline, "worker-1");
    kill(victim);
    for n in 0..3 {
        let (next, request) = request_run(&format!("after-worker-kill-{n}"), 2);
        assert_eq!(
            pipeline.execute(&next, |_| {}).unwrap().result.report,
            direct(&request)
        );
    }
    // Counted once, whether it was started during a run or before one.
    assert_eq!(pipeline.health().restarts, 1);
    shut_down(pipeline);
}

#[test]
fn a_recorded_run_waits_for_a_dead_workers_backoff_so_every_worker_logs_it() {
    let mut config = config("wkill-rec", 2);
    // Far longer than the run: a recorded run that did not wait for the replacement
    // would have no log of worker-1.
    config.restart.backoff_initial = Duration::from_millis(1_500);
    let mut pipeline = WarmPipeline::start(config).unwrap();
    kill(pid_of(&pipeline, "worker-1"));
    // Noticed while idle, as a station's owner thread does between requests.
    let until = Instant::now() + Duration::from_secs(10);
    while pipeline.health().restarts == 0 {
        assert!(Instant::now() < until, "the killed worker was not noticed");
        pipeline.heal().unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    let dir = temp_dir("wkill-rec");
    let (mut recorded, request) = request_run("recorded-after-worker-kill", 2);
    recorded.record_dir = Some(dir.to_path_buf());
    let finished = pipeline.execute(&recorded, |_| {}).unwrap();
    assert_eq!(finished.result.report, direct(&request));
    // Every stage's log is there and the run replays.
    assert_replays(finished.run_dir.as_deref().unwrap());
    assert_eq!(pipeline.health().restarts, 1);
    shut_down(pipeline);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn perturb_killed_during_a_run_is_retried_once_with_the_same_result() {
    let dir = temp_dir("perturb-kill-run");
    let mut pipeline = start("pkill-run", 1);
    let request = request("l_bracket", params(4, 3000));
    let victim = pid_of(&pipeline, "perturb");
    let mut doomed = run("perturb-dies", request.clone(), 1);
    doomed.record_dir = Some(dir.to_path_buf());
    let mut killed = false;
    let finished = pipeline
        .execute(&doomed, |_| {
            if !killed {
                kill(victim);
                killed = true;
            }
        })
        .unwrap();
    assert!(killed);
    assert_eq!(finished.result.report, direct(&request));
    // The retry's recording, complete, replaced the failed attempt's.
    assert_replays(finished.run_dir.as_deref().unwrap());
    assert_ne!(pid_of(&pipeline, "perturb"), victim);
    assert!(pipeline.health().restarts >= 1);
    let (next, request) = request_run("after-perturb-died", 1);
    assert_eq!(
        pipeline.execute(&next, |_| {}).unwrap().result.report,
        direct(&request)
    );
    shut_down(pipeline);
}

#[test]
fn a_stalled_aggregator_is_noticed_and_the_run_is_retried_with_the_same_result() {
    let mut config = config("stall", 1);
    // Below the floor: the limit becomes twice the lease timeout plus 5 s.
    config.stall_limit = Duration::from_millis(1);
    let mut pipeline = WarmPipeline::start(config).unwrap();
    let request = request("l_bracket", params(4, 3000));
    let mut stalling = run("aggregate-stalls", request.clone(), 1);
    // The stall limit becomes 11 s: room for the retry on a fresh set of processes on a
    // loaded machine, which must not look stalled itself.
    stalling.run_info.lease_timeout_ms = 3_000;
    let victim = pid_of(&pipeline, "aggregate");
    let mut stopped = false;
    let finished = pipeline
        .execute(&stalling, |_| {
            if !stopped {
                use nix::sys::signal::{Signal, kill};
                kill(nix::unistd::Pid::from_raw(victim as i32), Signal::SIGSTOP).unwrap();
                stopped = true;
            }
        })
        .unwrap();
    assert!(stopped);
    assert_eq!(finished.result.report, direct(&request));
    assert_ne!(
        pid_of(&pipeline, "aggregate"),
        victim,
        "the stalled stage was replaced"
    );
    assert!(pipeline.health().restarts >= 1);
    shut_down(pipeline);
}

#[test]
fn a_bad_request_fails_its_run_with_the_planners_message_and_the_pipeline_goes_on() {
    let mut pipeline = start("bad", 1);
    let pids = pipeline.pids();
    let (good, request) = request_run("good-1", 1);
    assert_eq!(
        pipeline.execute(&good, |_| {}).unwrap().result.report,
        direct(&request)
    );
    let mut bad_request = request.clone();
    bad_request.shape.vertices = vec![[0.0, 0.0], [1.0, 0.0]];
    let expected = pushgrasp_core::ObjectModel::build(
        &[Point::new(0.0, 0.0), Point::new(1.0, 0.0)],
        bad_request
            .shape
            .center_of_mass
            .map(|[x, y]| Point::new(x, y)),
        bad_request.params.clone(),
    )
    .unwrap_err()
    .to_string();
    let bad = run("bad", bad_request, 1);
    match pipeline.execute(&bad, |_| {}) {
        Err(RunFailure::InvalidRequest(why)) => assert!(why.contains(&expected), "{why}"),
        other => panic!("expected an invalid request, got {other:?}"),
    }
    let (good, request) = request_run("good-2", 1);
    assert_eq!(
        pipeline.execute(&good, |_| {}).unwrap().result.report,
        direct(&request)
    );
    assert_eq!(pipeline.pids(), pids, "a process was started again");
    assert_eq!(pipeline.health().restarts, 0);
    shut_down(pipeline);
}

#[test]
fn a_cancelled_run_leaves_the_pipeline_serving() {
    let mut pipeline = start("cancel", 2);
    let long = run("cancelled", request("l_bracket", params(6, 20_000)), 2);
    let cancel = long.cancel.clone();
    let outcome = pipeline.execute(&long, |_| cancel.store(true, Ordering::Relaxed));
    assert!(matches!(outcome, Err(RunFailure::Cancelled)), "{outcome:?}");
    let (good, request) = request_run("after-cancel", 2);
    assert_eq!(
        pipeline.execute(&good, |_| {}).unwrap().result.report,
        direct(&request)
    );
    assert_eq!(pipeline.health().restarts, 0);
    shut_down(pipeline);
}

/// A run far longer than its deadline ends at the deadline with what was
/// folded, and the recording replays exactly.
fn check_deadline_run(finished: &pushgrasp_run::Finished, total: u64) {
    assert_eq!(finished.stop, Some(StopReason::Deadline));
    assert!(
        finished.result.report.perturbations < total,
        "{} of {total} folded",
        finished.result.report.perturbations
    );
    assert_replays(finished.run_dir.as_deref().unwrap());
}

#[test]
fn a_deadline_ends_the_run_with_the_result_so_far_in_process_and_warm() {
    let dir = temp_dir("deadline");
    let total = 50_000;
    let long = request("l_bracket", params(7, total));

    let mut in_process = run("deadline-threads", long.clone(), 2);
    in_process.record_dir = Some(dir.to_path_buf());
    in_process.deadline = Some(Instant::now() + Duration::from_millis(150));
    let finished = in_process.execute(|_| {}).unwrap();
    check_deadline_run(&finished, total as u64);

    let mut pipeline = start("deadline", 2);
    let mut warm = run("deadline-warm", long, 2);
    warm.record_dir = Some(dir.to_path_buf());
    warm.deadline = Some(Instant::now() + Duration::from_millis(150));
    let finished = pipeline.execute(&warm, |_| {}).unwrap();
    check_deadline_run(&finished, total as u64);
    // The deadline was this run's: the next one completes.
    let (good, request) = request_run("after-deadline", 2);
    let finished = pipeline.execute(&good, |_| {}).unwrap();
    assert_eq!(finished.result.report, direct(&request));
    assert_eq!(finished.stop, Some(StopReason::Completed));
    shut_down(pipeline);
}

#[test]
fn runs_in_station_mode_go_through_the_owner_thread_of_a_warm_handle() {
    let warm = WarmHandle::start(config("handle", 2)).unwrap();
    assert_eq!(warm.workers(), 2);
    let labels: Vec<String> = warm.pids().into_iter().map(|(l, _)| l).collect();
    for label in ["contour", "perturb", "aggregate", "worker-0", "worker-1"] {
        assert!(labels.iter().any(|l| l == label), "{labels:?}");
    }
    // Called from other threads than the owner, one after another.
    for i in 0..2 {
        let warm = warm.clone();
        let (finished, request, progress) = std::thread::spawn(move || {
            let request = request("t_bracket", params(10 + i, 30));
            let mut one = run(&format!("handle-{i}"), request.clone(), 2);
            one.mode = Mode::Station(warm);
            let mut progress = 0;
            let finished = one.execute(|_| progress += 1).unwrap();
            (finished, request, progress)
        })
        .join()
        .unwrap();
        assert_eq!(finished.result.report, direct(&request));
        assert!(progress > 0);
    }
    let health = warm.health();
    assert_eq!((health.runs, health.restarts), (2, 0));
    assert!(warm.shutdown().unwrap().is_empty());
    // A shut-down pipeline refuses runs instead of hanging.
    let mut late = run("handle-late", request("l_bracket", params(1, 5)), 2);
    late.mode = Mode::Station(warm.clone());
    assert!(matches!(
        late.execute(|_| {}),
        Err(RunFailure::Unavailable(_))
    ));
    assert!(warm.shutdown().unwrap().is_empty());
}
