//! Shared helpers for the pipeline tests.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test
#![allow(dead_code)]

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use pushgrasp_core::{PlanParams, Point};
use pushgrasp_events::{PlanRequest, RunInfo, ShapeInput};
use pushgrasp_pipeline::RunConfig;

pub fn request(shape: &str, params: PlanParams) -> PlanRequest {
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

pub fn core_model(request: &PlanRequest) -> pushgrasp_core::ObjectModel {
    let vertices: Vec<Point> = request
        .shape
        .vertices
        .iter()
        .map(|&[x, y]| Point::new(x, y))
        .collect();
    let com = request.shape.center_of_mass.map(|[x, y]| Point::new(x, y));
    pushgrasp_core::ObjectModel::build(&vertices, com, request.params.clone()).unwrap()
}

pub fn config(
    run_id: &str,
    params: &PlanParams,
    workers: u32,
    record: Option<&std::path::Path>,
) -> RunConfig {
    RunConfig {
        run_info: RunInfo {
            run_id: run_id.to_string(),
            pushgrasp_version: "test".into(),
            git_commit: "test".into(),
            command_line: vec!["test".into()],
            mode: "in-process".into(),
            workers,
            seed: params.seed,
            params: params.clone(),
            started_unix_ns: 0,
            batch_size: 3,
            lease_timeout_ms: 10_000,
            progress_every: 0,
            leases_per_worker: 1,
            protocol: RunInfo::CURRENT_PROTOCOL,
            workers_draw: true,
        },
        workers,
        record_dir: record.map(|p| p.to_path_buf()),
        cancel: Arc::new(AtomicBool::new(false)),
        deadline: None,
    }
}
