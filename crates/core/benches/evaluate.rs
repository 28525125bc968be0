//! Inner-loop cost: every candidate of a built-in part on one perturbation,
//! at the benchmark setting (rho 20, |Phi| 9). Whole-planner
//! throughput over all parts and thread counts is `pushgrasp bench`.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use pushgrasp_core::mechanics::Scratch;
use pushgrasp_core::{ObjectModel, PlanParams, Point};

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
        ..PlanParams::default()
    };
    ObjectModel::build(
        &vertices,
        file.center_of_mass.map(|[x, y]| Point::new(x, y)),
        params,
    )
    .expect("valid model")
}

fn evaluate_one_perturbation(c: &mut Criterion) {
    let mut group = c.benchmark_group("evaluate_perturbation");
    for name in ["l_bracket", "plug", "long_strip"] {
        let model = model(name);
        let perturbations: Vec<_> = (0..16).map(|k| model.perturbation(k)).collect();
        let mut scratch = Scratch::default();
        group.throughput(Throughput::Elements(model.candidates.len() as u64));
        let mut k = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % perturbations.len();
                model.evaluate(&perturbations[k], &mut scratch)
            })
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(if cfg!(debug_assertions) { 10 } else { 50 });
    targets = evaluate_one_perturbation
}
criterion_main!(benches);
