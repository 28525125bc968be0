//! Property tests of invariants: the grouped fast path against the reference
//! evaluation, the filter's guarantees, explanations, and thread independence.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use proptest::prelude::*;
use pushgrasp_core::geometry::{first_self_intersection, point_segment_distance};
use pushgrasp_core::mechanics::{Outcome, Scratch, Verdict, evaluate_reference, evaluate_shape};
use pushgrasp_core::{
    Approach, CandidateSet, ObjectModel, Part, PlanParams, Point, Polygon, PushParams, SigmaSpec,
    StopRule, Uncertainty, approach_angles, explain, filter_polygon, generate_candidates, perturb,
    plan,
};

/// A random star-shaped (hence simple) polygon of radius about 200.
fn star_polygon() -> impl Strategy<Value = Polygon> {
    prop::collection::vec((0.0..1.0f64, 0.35..1.0f64), 3..28).prop_filter_map(
        "degenerate polygon",
        |mut spokes| {
            spokes.sort_by(|a, b| a.0.total_cmp(&b.0));
            spokes.dedup_by(|a, b| (a.0 - b.0).abs() < 0.01);
            let vertices: Vec<Point> = spokes
                .iter()
                .map(|&(t, r)| {
                    let angle = t * std::f64::consts::TAU;
                    Point::new(
                        256.0 + 200.0 * r * angle.cos(),
                        256.0 + 200.0 * r * angle.sin(),
                    )
                })
                .collect();
            Polygon::new(&vertices).ok()
        },
    )
}

fn push_params(polygon: &Polygon, width_fraction: f64, friction: f64) -> PushParams {
    PushParams {
        friction,
        half_width: 0.5 * width_fraction * polygon.max_diameter(),
        tolerance: 1e-9 * polygon.max_radius(),
        require_stable_flush: true,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Grouping by aligned edge and sharing projections changes no verdict;
    /// nor do the shortcuts taken for subsets as adaptive rounds leave them
    /// (most approach directions with one grasp, most aligned edges with a
    /// few: scans without stored projections, jaw 2 without an edge frame).
    #[test]
    fn grouped_fast_path_matches_reference(
        polygon in star_polygon(),
        com_offset in (-30.0..30.0f64, -30.0..30.0f64),
        width in 0.05..0.6f64,
        friction in 0.2..1.5f64,
        rho in 1.0..6.0f64,
        sigma in 0.0..12.0f64,
        step in 2usize..12,
        seed in any::<u64>(),
    ) {
        let com = polygon.centroid() + pushgrasp_core::Vector::new(com_offset.0, com_offset.1);
        let candidates = generate_candidates(&polygon, &polygon, rho, &approach_angles(5, 15f64.to_radians()));
        let sparse: Vec<_> = candidates.grasps().iter().copied().skip(seed as usize % step).step_by(step).collect();
        let subset = CandidateSet::from_parts(sparse, candidates.contact_points(), candidates.occluded());
        let params = push_params(&polygon, width, friction);
        let uncertainty = Uncertainty { sigma_vertex: sigma, sigma_com: 2.0 * sigma };
        let mut scratch = Scratch::default();
        for k in 0..4 {
            let shape = perturb(polygon.vertices(), com, &uncertainty, seed, k);
            let part = Part::new(shape.vertices, shape.center_of_mass);
            for set in [&candidates, &subset] {
                let mut fast = vec![Outcome::failed(Verdict::InvalidShape); set.len()];
                evaluate_shape(set, &part, &params, &mut scratch, &mut fast);
                prop_assert_eq!(fast, evaluate_reference(set, &part, &params));
            }
        }
    }

    /// The explanation's verdict is the planner's verdict.
    #[test]
    fn explanations_agree_with_the_evaluation(
        polygon in star_polygon(),
        width in 0.05..0.6f64,
        angle in -0.3..0.3f64,
        pick in 0usize..1000,
    ) {
        let candidates = generate_candidates(&polygon, &polygon, 3.0, &[angle]);
        prop_assume!(!candidates.is_empty());
        let g = candidates.grasps()[pick % candidates.len()];
        let part = Part::new(polygon.vertices().to_vec(), polygon.centroid());
        let params = push_params(&polygon, width, 0.7);
        let approach = Approach { origin: g.point, direction: g.direction };
        let e = explain(&part, &approach, &params);
        prop_assert_eq!(e.outcome, evaluate_reference(&candidates, &part, &params)[g.index]);
    }

    /// The filter keeps a simple polygon, and every removed vertex lies within
    /// the tolerance of the result's boundary.
    #[test]
    fn filtered_polygons_are_simple_and_close(polygon in star_polygon(), d in 0.0..0.2f64) {
        let filtered = filter_polygon(&polygon, d);
        let out = filtered.polygon.vertices();
        prop_assert!(out.len() >= 3 && out.len() <= polygon.len());
        prop_assert!(first_self_intersection(out).is_none());
        prop_assert!(filtered.polygon.area() > 0.0);
        let slack = filtered.tolerance + 1e-6 * polygon.max_radius();
        for (i, v) in polygon.vertices().iter().enumerate() {
            if filtered.kept.contains(&i) {
                continue;
            }
            let distance = (0..out.len())
                .map(|j| point_segment_distance(*v, out[j], out[(j + 1) % out.len()]))
                .fold(f64::INFINITY, f64::min);
            prop_assert!(distance <= slack, "vertex {} at distance {} > {}", i, distance, slack);
        }
    }
}

/// The model of a built-in part with `params`.
fn builtin_model(file: &pushgrasp_shapes::ShapeFile, params: PlanParams) -> ObjectModel {
    let vertices: Vec<Point> = file
        .vertices
        .iter()
        .map(|&[x, y]| Point::new(x, y))
        .collect();
    let com = file.center_of_mass.map(|[x, y]| Point::new(x, y));
    ObjectModel::build(&vertices, com, params).unwrap()
}

#[test]
fn fast_path_matches_reference_on_every_built_in_shape() {
    for file in pushgrasp_shapes::all_builtins() {
        let params = PlanParams {
            density: 6.0,
            angle_count: 9,
            ..PlanParams::default()
        };
        let model = builtin_model(&file, params);
        let mut scratch = Scratch::default();
        for k in 0..25 {
            let p = model.perturbation(k);
            let part = Part::new(p.vertices.clone(), p.center_of_mass);
            let fast = model.evaluate(&p, &mut scratch).outcomes;
            assert_eq!(
                fast,
                evaluate_reference(&model.candidates, &part, &model.push),
                "{} k={k}",
                file.name
            );
        }
    }
}

/// Subsets as adaptive rounds evaluate them: most direction groups keep a
/// single grasp and most aligned edges a few, where the evaluation takes its
/// shortcuts (no stored projections, unsorted edge scans).
#[test]
fn subset_evaluation_matches_reference_on_every_built_in_shape() {
    use pushgrasp_core::allocation::GraspSubset;
    for file in pushgrasp_shapes::all_builtins() {
        let model = builtin_model(&file, PlanParams::default());
        let grasps = model.candidates.len();
        let mut scratch = Scratch::default();
        for k in 0..12u64 {
            let p = model.perturbation(k);
            let part = Part::new(p.vertices.clone(), p.center_of_mass);
            let reference = evaluate_reference(&model.candidates, &part, &model.push);
            for step in [2usize, 5, 11, 29] {
                let indices: Vec<u32> = (k as usize % step..grasps)
                    .step_by(step)
                    .map(|g| g as u32)
                    .collect();
                let subset = GraspSubset::new(&model, &indices);
                let got = subset.evaluate(&model, &p, &mut scratch).outcomes;
                let want: Vec<Outcome> = indices.iter().map(|&g| reference[g as usize]).collect();
                assert_eq!(got, want, "{} k={k} every {step}th grasp", file.name);
            }
        }
    }
}

/// The tabbed bracket at a low density, with `stop_rule`.
fn tabbed_bracket_model(stop_rule: StopRule) -> ObjectModel {
    let file = pushgrasp_shapes::builtin("tabbed_bracket").unwrap();
    let vertices: Vec<Point> = file
        .vertices
        .iter()
        .map(|&[x, y]| Point::new(x, y))
        .collect();
    let params = PlanParams {
        density: 5.0,
        perturbations: 150,
        vertex_sigma: SigmaSpec::RelativeStd(0.03),
        stop_rule,
        ..PlanParams::default()
    };
    ObjectModel::build(
        &vertices,
        file.center_of_mass.map(|[x, y]| Point::new(x, y)),
        params,
    )
    .unwrap()
}

fn plan_on_threads(model: &ObjectModel, threads: usize) -> pushgrasp_core::PlanReport {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| plan(model))
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let model = tabbed_bracket_model(StopRule::Fixed);
    let one = plan_on_threads(&model, 1);
    assert_eq!(one, plan_on_threads(&model, 2));
    assert_eq!(one, plan_on_threads(&model, 3));
    assert!(one.q_star > 0.0);
}

/// The fold stops at the same perturbation on any number of threads, however
/// far the evaluations ran ahead of it, and also when several plans share the
/// pool (as `sweep` runs them).
#[test]
fn a_stop_rule_stops_at_the_same_perturbation_on_any_number_of_threads() {
    let model = tabbed_bracket_model(StopRule::MovingWindow {
        window: 10,
        tolerance: 0.05,
        min_perturbations: 20,
    });
    let one = plan_on_threads(&model, 1);
    assert!(
        one.stopped_early,
        "the rule must fire for this test to mean anything"
    );
    assert!(one.perturbations < 150);
    for threads in [2, 4] {
        assert_eq!(one, plan_on_threads(&model, threads), "{threads} threads");
    }
    let nested: Vec<_> = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| {
            use rayon::prelude::*;
            (0..4).into_par_iter().map(|_| plan(&model)).collect()
        });
    assert!(nested.iter().all(|report| *report == one));
}

/// A closed outline of `n` vertices on a wobbly circle; `wobble` large enough
/// makes it self-intersect, and `spike` folds one vertex back onto its edge.
fn wobbly_outline(n: usize, wobble: f64, seed: u64, spike: bool) -> Vec<pushgrasp_core::Point> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut v: Vec<pushgrasp_core::Point> = (0..n)
        .map(|i| {
            let t = std::f64::consts::TAU * i as f64 / n as f64;
            let r = 100.0 + wobble * (rng.random::<f64>() - 0.5);
            pushgrasp_core::Point::new(r * t.cos(), r * t.sin())
        })
        .collect();
    if spike && n > 3 {
        // Vertex 2 goes back to the middle of edge (0, 1): a fold-back spike.
        v[2] = pushgrasp_core::Point::new(0.5 * (v[0].x + v[1].x), 0.5 * (v[0].y + v[1].y));
    }
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// The box-pruned search of small outlines and the grid search of larger
    /// ones report exactly the pair the pairwise reference reports.
    #[test]
    fn grid_self_intersection_matches_the_pairwise_reference(
        n in prop_oneof![3usize..=64, 65usize..400],
        wobble in prop_oneof![Just(0.0), 0.0..5.0f64, 5.0..80.0f64],
        seed in any::<u64>(),
        spike in proptest::bool::weighted(0.1),
    ) {
        let outline = wobbly_outline(n, wobble, seed, spike);
        prop_assert_eq!(
            first_self_intersection(&outline),
            pushgrasp_core::geometry::first_self_intersection_quadratic(&outline)
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    /// The quick local pass of `is_self_intersecting` never changes the answer.
    #[test]
    fn self_intersection_verdict_matches_the_pairwise_reference(
        n in 3usize..400,
        wobble in prop_oneof![Just(0.0), 0.0..5.0f64, 5.0..80.0f64],
        seed in any::<u64>(),
        spike in proptest::bool::weighted(0.1),
    ) {
        let outline = wobbly_outline(n, wobble, seed, spike);
        prop_assert_eq!(
            pushgrasp_core::geometry::is_self_intersecting(&outline),
            pushgrasp_core::geometry::first_self_intersection_quadratic(&outline).is_some()
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// A perturbation's simplicity test limited to the edge pairs it moved
    /// near enough to meet gives the full test's verdict: for noise from none
    /// to far beyond the outline's features, on wobbly and axis-aligned
    /// outlines, also when a vertex is moved exactly onto another edge.
    #[test]
    fn near_edge_pairs_give_the_full_simplicity_verdict(
        n in 3usize..=64,
        wobble in prop_oneof![Just(0.0), 0.0..5.0f64, 5.0..80.0f64],
        seed in any::<u64>(),
        spike in proptest::bool::weighted(0.1),
        staircase in proptest::bool::weighted(0.3),
        noise in prop_oneof![Just(0.0), 0.0..1.0f64, 1.0..30.0f64, 30.0..300.0f64],
        onto_an_edge in proptest::bool::weighted(0.3),
    ) {
        use pushgrasp_core::geometry::{NearEdgePairs, is_self_intersecting};
        use rand::{RngExt, SeedableRng};
        let mut nominal = wobbly_outline(n, wobble, seed, spike);
        if staircase {
            // Axis-aligned steps, like the brackets: many exactly equal gaps.
            for p in &mut nominal {
                *p = Point::new((p.x / 8.0).round() * 8.0, (p.y / 8.0).round() * 8.0);
            }
        }
        let near = NearEdgePairs::new(&nominal);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed.rotate_left(17));
        let mut perturbed: Vec<Point> = nominal
            .iter()
            .map(|p| {
                let (dx, dy) = (rng.random::<f64>() - 0.5, rng.random::<f64>() - 0.5);
                Point::new(p.x + noise * dx, p.y + noise * dy)
            })
            .collect();
        if onto_an_edge && n > 3 {
            // The vertex after edge 1 lands on the middle of an edge it is no neighbour of.
            let j = 3 + rng.random_range(0..n - 3);
            let (c, d) = (perturbed[j % n], perturbed[(j + 1) % n]);
            if (j + 1) % n != 1 {
                perturbed[1] = Point::new(0.5 * (c.x + d.x), 0.5 * (c.y + d.y));
            }
        }
        prop_assert_eq!(
            near.is_self_intersecting(&nominal, &perturbed),
            is_self_intersecting(&perturbed)
        );
    }
}

#[test]
fn arms_pushed_together_until_they_touch_are_found() {
    use pushgrasp_core::geometry::{NearEdgePairs, is_self_intersecting};
    // A U whose arms' inner edges are 20 apart (x = 40 and x = 60).
    let u = [
        (0.0, 0.0),
        (100.0, 0.0),
        (100.0, 100.0),
        (60.0, 100.0),
        (60.0, 20.0),
        (40.0, 20.0),
        (40.0, 100.0),
        (0.0, 100.0),
    ]
    .map(|(x, y)| Point::new(x, y));
    let near = NearEdgePairs::new(&u);
    for (shift, touches) in [(9.0, false), (10.0, true), (11.0, true)] {
        // Each inner edge moves `shift` towards the other: they touch at 10.
        let mut moved = u;
        for i in [3, 4] {
            moved[i].x -= shift;
        }
        for i in [5, 6] {
            moved[i].x += shift;
        }
        assert_eq!(is_self_intersecting(&moved), touches, "{shift}");
        assert_eq!(near.is_self_intersecting(&u, &moved), touches, "{shift}");
    }
    // A vertex that is not a number leaves the answer to the full test.
    let mut broken = u;
    broken[2].x = f64::NAN;
    assert_eq!(
        near.is_self_intersecting(&u, &broken),
        is_self_intersecting(&broken)
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// The edge-index searches (used for dense outlines) change no verdict:
    /// here forced on small star-shaped parts, against the reference.
    #[test]
    fn indexed_evaluation_matches_reference(
        polygon in star_polygon(),
        com_offset in (-30.0..30.0f64, -30.0..30.0f64),
        width in 0.05..0.6f64,
        friction in 0.2..1.5f64,
        rho in 1.0..6.0f64,
        sigma in 0.0..12.0f64,
        seed in any::<u64>(),
    ) {
        let com = polygon.centroid() + pushgrasp_core::Vector::new(com_offset.0, com_offset.1);
        let candidates = generate_candidates(&polygon, &polygon, rho, &approach_angles(5, 15f64.to_radians()));
        let params = push_params(&polygon, width, friction);
        let uncertainty = Uncertainty { sigma_vertex: sigma, sigma_com: 2.0 * sigma };
        let mut scratch = Scratch::default();
        for k in 0..4 {
            let shape = perturb(polygon.vertices(), com, &uncertainty, seed, k);
            let part = Part::with_index(shape.vertices, shape.center_of_mass);
            let mut fast = vec![Outcome::failed(Verdict::InvalidShape); candidates.len()];
            evaluate_shape(&candidates, &part, &params, &mut scratch, &mut fast);
            let reference = evaluate_reference(&candidates, &part, &params);
            prop_assert_eq!(fast, reference);
        }
    }
}

/// `polygon` with every edge cut into `pieces` nearly collinear pieces (each
/// new vertex moved by up to `jitter`): a dense outline that keeps the
/// polygon's corners, so every mechanics condition still comes up.
fn subdivided(polygon: &Polygon, pieces: usize, jitter: f64, seed: u64) -> Vec<Point> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let v = polygon.vertices();
    let mut out = Vec::with_capacity(v.len() * pieces);
    for i in 0..v.len() {
        let (a, b) = (v[i], v[(i + 1) % v.len()]);
        for p in 0..pieces {
            let t = p as f64 / pieces as f64;
            let wobble = if p == 0 {
                0.0
            } else {
                jitter * (rng.random::<f64>() - 0.5)
            };
            out.push(a + (b - a) * t + pushgrasp_core::Vector::new(wobble, -wobble));
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    /// Dense outlines (hundreds of vertices, indexed by `Part::new` itself):
    /// the indexed fast path gives the reference's verdicts, on the outline
    /// itself and on perturbations small enough to stay simple.
    #[test]
    fn dense_outlines_match_reference(
        polygon in star_polygon(),
        pieces in 20usize..60,
        jitter in prop_oneof![Just(0.0), 0.0..0.05f64],
        com_offset in (-30.0..30.0f64, -30.0..30.0f64),
        width in 0.05..0.6f64,
        seed in any::<u64>(),
    ) {
        let outline = subdivided(&polygon, pieces, jitter, seed);
        prop_assume!(outline.len() >= pushgrasp_core::mechanics::part::INDEXED_FROM_VERTICES);
        let com = polygon.centroid() + pushgrasp_core::Vector::new(com_offset.0, com_offset.1);
        let candidates = generate_candidates(&polygon, &polygon, 2.0, &approach_angles(5, 15f64.to_radians()));
        let params = push_params(&polygon, width, 0.7);
        let mut scratch = Scratch::default();
        let uncertainty = Uncertainty { sigma_vertex: 1e-4, sigma_com: 5.0 };
        for k in 0..3 {
            let (vertices, com) = if k == 0 {
                (outline.clone(), com)
            } else {
                let shape = perturb(&outline, com, &uncertainty, seed, k);
                (shape.vertices, shape.center_of_mass)
            };
            let part = Part::new(vertices, com);
            prop_assert!(part.index().is_some());
            let mut fast = vec![Outcome::failed(Verdict::InvalidShape); candidates.len()];
            evaluate_shape(&candidates, &part, &params, &mut scratch, &mut fast);
            let reference = evaluate_reference(&candidates, &part, &params);
            prop_assert_eq!(fast, reference);
        }
    }
}

/// An abandoned draw changes nothing: the dense planner's perturbations are
/// those of drawing every attempt in full and keeping the first simple one.
#[test]
fn abandoned_draws_give_the_same_perturbations() {
    use pushgrasp_core::perturb_attempt;
    let outline = wobbly_outline(300, 0.5, 7, false);
    for sigma in [
        SigmaSpec::Absolute(0.05),
        SigmaSpec::Absolute(0.4),
        SigmaSpec::Absolute(3.0),
    ] {
        let params = PlanParams {
            density: 0.5,
            angle_count: 1,
            vertex_sigma: sigma,
            ..PlanParams::default()
        };
        let model = ObjectModel::build(&outline, None, params).unwrap();
        for k in 0..12 {
            let expected = (0..10)
                .map(|a| {
                    perturb_attempt(
                        model.nominal.vertices(),
                        model.center_of_mass,
                        &model.uncertainty,
                        model.params.seed,
                        k,
                        a,
                    )
                })
                .find(|p| {
                    pushgrasp_core::plan::shape_validity(&p.vertices)
                        == pushgrasp_core::ShapeValidity::Simple
                })
                .unwrap_or_else(|| {
                    perturb_attempt(
                        model.nominal.vertices(),
                        model.center_of_mass,
                        &model.uncertainty,
                        model.params.seed,
                        k,
                        9,
                    )
                });
            assert_eq!(model.perturbation(k), expected, "{sigma} k={k}");
        }
    }
}
