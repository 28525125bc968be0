//! Shared helpers of the integration tests: rendering built-in parts and
//! comparing outlines and grasps.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test
#![allow(dead_code)]

use pushgrasp_core::geometry::point_segment_distance;
use pushgrasp_core::{CandidateGrasp, CandidateSet, ObjectModel, PlanParams, Point, Vector};
use pushgrasp_vision::synth::{self, Placement, RenderOptions, Rendered};

/// A built-in part rendered with `options`, rotated by `rotation_deg`.
pub fn render_builtin(name: &str, options: RenderOptions, rotation_deg: f64) -> Rendered {
    let shape = pushgrasp_shapes::builtin(name).expect("built-in part");
    let options = options.placed(Placement {
        rotation_deg,
        ..options.placement
    });
    synth::render_shape(&shape, &options).expect("renders")
}

/// The nearest point of the closed boundary `polygon` to `p`, and the edge
/// it lies on.
pub fn project(p: Point, polygon: &[Point]) -> (Point, usize) {
    let n = polygon.len();
    let mut best = (f64::INFINITY, polygon[0], 0);
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        if point_segment_distance(p, a, b) < best.0 {
            let ab = b - a;
            let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
            best = (point_segment_distance(p, a, b), a + ab * t, i);
        }
    }
    (best.1, best.2)
}

/// The best grasp of a planned model: its point and unit direction.
pub fn best_grasp(model: &ObjectModel, best: usize) -> CandidateGrasp {
    model.candidates.grasps()[best]
}

/// Angle between two unit vectors, in degrees.
pub fn angle_deg(a: Vector, b: Vector) -> f64 {
    a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The qualities of `grasps` (given by point and direction, in the source
/// model's frame) on the source model, with the model's own perturbations.
/// Each point is first moved to the nearest point of the source outline.
pub fn qualities_on(model: &ObjectModel, grasps: &[(Point, Vector)]) -> Vec<f64> {
    qualities_with(model, grasps, model.params.seed, model.params.perturbations)
}

/// Like [`qualities_on`], with other perturbations: `n` of them from `seed`.
pub fn qualities_with(
    model: &ObjectModel,
    grasps: &[(Point, Vector)],
    seed: u64,
    n: usize,
) -> Vec<f64> {
    let s0 = model.nominal.vertices();
    let set: Vec<CandidateGrasp> = grasps
        .iter()
        .enumerate()
        .map(|(i, &(p, u))| {
            let (point, edge) = project(p, s0);
            let (a, b) = (s0[edge], s0[(edge + 1) % s0.len()]);
            let t = (b - a).normalize();
            let inward = Vector::new(-t.y, t.x);
            let approach_angle = (inward.x * u.y - inward.y * u.x).atan2(inward.dot(&u));
            CandidateGrasp {
                index: i,
                point,
                edge,
                contact_index: i,
                // Distinct keys keep every grasp in its own direction group.
                angle_index: i,
                approach_angle,
                direction: u,
            }
        })
        .collect();
    let mut model = model.clone();
    model.params.seed = seed;
    model.params.perturbations = n;
    let count = set.len();
    model.candidates = CandidateSet::from_parts(set, count, 0);
    let report = pushgrasp_core::plan(&model);
    report.grasps.iter().map(|g| g.q).collect()
}

/// Planner parameters of the agreement tests.
pub fn agreement_params() -> PlanParams {
    PlanParams {
        perturbations: 40,
        seed: 11,
        ..PlanParams::default()
    }
}
