//! Cost of the `/plan/viz` Foxglove scene of a recorded run: built-in part
//! `l_bracket` at the benchmark setting (rho 20, |Phi| 9: 2590 candidates),
//! planned with 30 perturbations, all 30 drawn.
//!
//! `cargo bench -p pushgrasp-scene --bench scene`. A recorded run writes
//! `json_no_report` at its start (the part and its perturbations) and
//! `plan_update_json` at its end (what the plan adds:
//! [`foxglove_plan_update_json`]); `json` is the whole scene in one message
//! ([`foxglove_scene_update_json`]) and `value_to_string` the same through the
//! `serde_json::Value` API followed by `.to_string()`.
#![allow(missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use pushgrasp_core::{ObjectModel, PlanParams, Point, plan};
use pushgrasp_scene::{
    foxglove_plan_update_json, foxglove_scene_update, foxglove_scene_update_json,
};
use std::hint::black_box;

fn model(name: &str) -> ObjectModel {
    let file = pushgrasp_shapes::builtin(name).expect("built-in shape");
    let vertices: Vec<Point> = file
        .vertices
        .iter()
        .map(|&[x, y]| Point::new(x, y))
        .collect();
    let params = PlanParams {
        density: 20.0,
        angle_count: 9,
        perturbations: 30,
        ..PlanParams::default()
    };
    ObjectModel::build(
        &vertices,
        file.center_of_mass.map(|[x, y]| Point::new(x, y)),
        params,
    )
    .expect("valid model")
}

fn scene(c: &mut Criterion) {
    let model = model("l_bracket");
    let report = plan(&model);
    let perturbations: Vec<_> = (0..30).map(|k| model.perturbation(k)).collect();
    let ts = 1_700_000_000_000_000_000;
    let mut group = c.benchmark_group("foxglove_scene_update");
    eprintln!(
        "l_bracket: {} candidates, {} perturbations drawn, {} bytes of JSON",
        model.candidates.len(),
        perturbations.len(),
        foxglove_scene_update_json(&model, Some(&report), &perturbations, ts, 1.0).len()
    );
    group.bench_function("json", |b| {
        b.iter(|| {
            foxglove_scene_update_json(black_box(&model), Some(&report), &perturbations, ts, 1.0)
        })
    });
    // What a recorded run writes at its end: the entities its plan adds.
    group.bench_function("plan_update_json", |b| {
        b.iter(|| foxglove_plan_update_json(black_box(&model), &report, ts, 1.0))
    });
    group.bench_function("json_no_report", |b| {
        b.iter(|| foxglove_scene_update_json(black_box(&model), None, &perturbations, ts, 1.0))
    });
    group.bench_function("value_to_string", |b| {
        b.iter(|| {
            foxglove_scene_update(black_box(&model), Some(&report), &perturbations, ts, 1.0)
                .to_string()
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(if cfg!(debug_assertions) { 10 } else { 50 });
    targets = scene
}
criterion_main!(benches);
