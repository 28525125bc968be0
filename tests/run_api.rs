//! The one run API in both modes: the same result, and every stage of either
//! driver receives only what the pipeline's routing table routes to it.
//! The process run uses its own iceoryx2 prefix and must leave nothing behind.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use pushgrasp_core::{PlanParams, Point};
use pushgrasp_events::{Event, PlanRequest, RunInfo, ShapeInput};
use pushgrasp_ipc::{IpcConfig, Prefix};
use pushgrasp_pipeline::Direction;
use pushgrasp_pipeline::replay::load_run;
use pushgrasp_pipeline::routing;
use pushgrasp_run::{Mode, ProcessMode, Run};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushgrasp-run-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn params() -> PlanParams {
    PlanParams {
        perturbations: 60,
        density: 3.0,
        seed: 11,
        ..PlanParams::default()
    }
}

fn request() -> (PlanRequest, pushgrasp_core::ObjectModel) {
    let file = pushgrasp_shapes::builtin("l_bracket").unwrap();
    let vertices: Vec<Point> = file
        .vertices
        .iter()
        .map(|&[x, y]| Point::new(x, y))
        .collect();
    let com = file.center_of_mass.map(|[x, y]| Point::new(x, y));
    let model = pushgrasp_core::ObjectModel::build(&vertices, com, params()).unwrap();
    let request = PlanRequest {
        shape: ShapeInput {
            name: file.name,
            units: file.units,
            vertices: file.vertices,
            center_of_mass: file.center_of_mass,
        },
        image: None,
        params: params(),
    };
    (request, model)
}

fn run_info(run_id: &str, mode: &Mode, workers: u32) -> RunInfo {
    RunInfo {
        run_id: run_id.to_string(),
        pushgrasp_version: "test".into(),
        git_commit: "test".into(),
        command_line: vec!["test".into()],
        mode: mode.name().into(),
        workers,
        seed: params().seed,
        params: params(),
        started_unix_ns: 0,
        batch_size: 4,
        lease_timeout_ms: 10_000,
        progress_every: 0,
        leases_per_worker: 2,
        protocol: RunInfo::CURRENT_PROTOCOL,
        workers_draw: true,
    }
}

/// Input schemas per stage of a recorded run; fails on an input the routing
/// table does not route to the stage that logged it.
fn inputs_by_stage(run_dir: &Path) -> Vec<(String, BTreeSet<&'static str>)> {
    let run = load_run(run_dir).unwrap();
    let mut by_stage: Vec<(String, BTreeSet<&'static str>)> = Vec::new();
    for stage in &run.stages {
        let instance = stage.instance.unwrap_or(0);
        let mut schemas = BTreeSet::new();
        for entry in stage
            .entries
            .iter()
            .filter(|e| e.direction == Direction::In)
        {
            let event = &entry.message.event;
            assert!(
                routing::delivers(event, stage.stage, instance),
                "{}: {} reached {} although the routing table does not route it there",
                run_dir.display(),
                event.schema(),
                stage.label()
            );
            schemas.insert(event.schema());
        }
        match by_stage.iter_mut().find(|(s, _)| s == stage.stage.name()) {
            Some((_, all)) => all.extend(schemas),
            None => by_stage.push((stage.stage.name().to_string(), schemas)),
        }
    }
    by_stage.sort();
    by_stage
}

#[test]
fn both_modes_give_the_same_result_and_route_by_the_one_table() {
    let dir = temp_dir("modes");
    let (request, model) = request();
    let prefix_id = format!("t{}-runapi", std::process::id() % 100_000);
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_pushgrasp"));
    let modes = [
        ("threads", Mode::InProcess),
        (
            "processes",
            Mode::Processes(ProcessMode::new(
                exe,
                Prefix::for_run(&prefix_id).unwrap(),
                2,
                &model,
            )),
        ),
    ];
    let mut results = Vec::new();
    for (run_id, mode) in modes {
        let mut run = Run::new(run_info(run_id, &mode, 2), request.clone(), 2, mode);
        run.record_dir = Some(dir.clone());
        let finished = run.execute(|_| {}).unwrap();
        assert_eq!(
            finished.run_dir.as_deref(),
            Some(dir.join(run_id).as_path())
        );
        assert!(finished.leftovers.is_empty(), "{:?}", finished.leftovers);
        results.push(finished.result);
    }
    assert_eq!(results[0], results[1], "the mode changed the result");
    assert_eq!(results[0].report, pushgrasp_core::plan(&model));

    for run_id in ["threads", "processes"] {
        let inputs = inputs_by_stage(&dir.join(run_id));
        let of = |stage: &str| {
            inputs
                .iter()
                .find(|(s, _)| s == stage)
                .map(|(_, set)| set.clone())
                .unwrap_or_default()
        };
        // What every driver must deliver for the run to get its result.
        for (stage, needed) in [
            (
                "contour",
                &["pushgrasp.RunInfo", "pushgrasp.PlanRequest"][..],
            ),
            (
                "perturb",
                &[
                    "pushgrasp.RunInfo",
                    "pushgrasp.ObjectModel",
                    "pushgrasp.WorkRequest",
                ],
            ),
            (
                "worker",
                &[
                    "pushgrasp.RunInfo",
                    "pushgrasp.ObjectModel",
                    "pushgrasp.PerturbationBatch",
                ],
            ),
            (
                "aggregate",
                &[
                    "pushgrasp.RunInfo",
                    "pushgrasp.ObjectModel",
                    "pushgrasp.EvalResult",
                ],
            ),
            ("plan", &["pushgrasp.Progress", "pushgrasp.PlanResult"]),
        ] {
            for schema in needed {
                assert!(
                    of(stage).contains(schema),
                    "{run_id}: {stage} never received {schema}: {inputs:?}"
                );
            }
        }
    }
    let left = pushgrasp_ipc::leftover_files(&IpcConfig::new(Prefix::for_run(&prefix_id).unwrap()))
        .unwrap();
    assert!(left.is_empty(), "files left behind: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_in_process_runner_ticks_the_perturb_stage_like_the_process_does() {
    // Ticks come every 100 ms of wall time: grow the run until it lasts
    // well beyond that, then its perturb log must hold driver-made ticks.
    let dir = temp_dir("ticks");
    let (request, _) = request();
    let mut perturbations = 500;
    let ticks = loop {
        let run_id = format!("ticks-{perturbations}");
        let mut run = Run::new(
            run_info(&run_id, &Mode::InProcess, 1),
            request.clone(),
            1,
            Mode::InProcess,
        );
        run.request.params.perturbations = perturbations;
        run.run_info.params.perturbations = perturbations;
        run.record_dir = Some(dir.clone());
        let started = std::time::Instant::now();
        run.execute(|_| {}).unwrap();
        let lasted = started.elapsed();
        if lasted < std::time::Duration::from_millis(400) && perturbations < 20_000 {
            perturbations *= 4;
            continue;
        }
        let recording = load_run(&dir.join(&run_id)).unwrap();
        let perturb = recording
            .stages
            .iter()
            .find(|s| s.stage == pushgrasp_events::Stage::Perturb)
            .unwrap();
        let ticks: Vec<u64> = perturb
            .entries
            .iter()
            .filter_map(|e| match &e.message.event {
                Event::Tick(t) => {
                    assert_eq!(
                        e.message.header.instance,
                        pushgrasp_pipeline::DRIVER_INSTANCE
                    );
                    Some(t.now_ms)
                }
                _ => None,
            })
            .collect();
        break ticks;
    };
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!ticks.is_empty(), "no tick in the perturb log");
    assert!(ticks.windows(2).all(|w| w[0] <= w[1]), "{ticks:?}");
}

/// Regression: the in-process runner used to hand the model to the stage
/// inboxes one by one after the stage threads had started, so a worker's
/// result could reach the aggregator before its model. The aggregator failed
/// and the plan then waited for ever (about 1 pair in 100 of short plans run
/// side by side; threads of one process did not show it, so this test runs
/// processes that compete for the cores). Every plan must finish, and finish
/// well; a timeout turns a hang back into a failure.
#[test]
fn short_in_process_plans_side_by_side_always_finish() {
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};
    let plan = |shape: &str| {
        Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
            .args(["plan", "--in-process", "-q", "-n", "5", "--shape", shape])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    for pair in 0..400 {
        let mut children = [plan("plug"), plan("l_bracket")];
        let deadline = Instant::now() + Duration::from_secs(30);
        for child in &mut children {
            let status = loop {
                if let Some(status) = child.try_wait().unwrap() {
                    break status;
                }
                if Instant::now() > deadline {
                    let _ = child.kill();
                    panic!("pair {pair}: a plan did not finish within 30 s");
                }
                std::thread::sleep(Duration::from_millis(1));
            };
            let mut stderr = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut stderr).unwrap();
            assert!(status.success(), "pair {pair}: {status}: {stderr}");
        }
    }
}
