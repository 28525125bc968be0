//! Planner agreement: planning on the outline recovered from a photo picks
//! (nearly) the grasp that planning on the true outline picks.
//!
//! For every built-in part, drawn upright (dark on light, linear lighting)
//! and rotated by 17 degrees (light on dark, vignetting) with blur and
//! noise, we plan with `PlanParams { perturbations: 40, seed: 11, .. }` both
//! on the drawn polygon (`S_0` of the source) and on the recovered `S_0`,
//! with the source's centre of mass when the part file sets one (the
//! pipeline cannot see an off-centroid centre of mass; a user would pass it
//! with the `center_of_mass` option) and the silhouette centroid otherwise.
//!
//! The candidate indices differ between the two polygons, so grasps are
//! compared by geometry. The test asserts, for each part and pose, that the
//! image's `g*` is either
//!
//! * **near** the source's `g*`: contact points within `0.15 D_max` and
//!   approach directions within 20 degrees, or
//! * **as good on the true part**: evaluated on the source polygon with 400
//!   fresh perturbations (another seed, so that neither grasp profits from
//!   having been selected on these draws), its quality is at most 10 points
//!   below that of the source's `g*` evaluated the same way.
//!
//! The second form is needed because several grasps of a part can have
//! nearly the same quality, and with 40 perturbations the winner among them
//! is decided by Monte Carlo noise. To keep that noise from hiding the
//! effect of the outline error, the recovered outline is listed from the
//! vertex nearest the source's first vertex: when both have the same number
//! of vertices, perturbation `k` then moves corresponding vertices by the
//! same offsets (common random numbers).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::{agreement_params, angle_deg, qualities_with, render_builtin};
use pushgrasp_core::{ObjectModel, PlanParams, Point, plan};
use pushgrasp_vision::synth::{Lighting, RenderOptions};
use pushgrasp_vision::{ContourOptions, contour_image};

/// The recovered outline, listed from the vertex nearest `first`.
fn aligned(vertices: &[Point], first: Point) -> Vec<Point> {
    let start = (0..vertices.len())
        .min_by(|&a, &b| {
            (vertices[a] - first)
                .norm()
                .total_cmp(&(vertices[b] - first).norm())
        })
        .unwrap_or(0);
    vertices[start..]
        .iter()
        .chain(&vertices[..start])
        .copied()
        .collect()
}

#[test]
fn planning_on_the_photo_picks_a_grasp_as_good_as_planning_on_the_part() {
    let mut near = 0;
    let mut total = 0;
    println!("part             rot  |S_0| src/img   Q* src/img   dp/Dmax  dangle  fresh Q src/img");
    for (i, name) in pushgrasp_shapes::builtin_names().iter().enumerate() {
        let file = pushgrasp_shapes::builtin(name).expect("built in");
        let poses = [
            (RenderOptions::photo_like(i as u64), 0.0),
            (
                RenderOptions {
                    lighting: Lighting::Radial { amplitude: 0.2 },
                    ..RenderOptions::photo_like(100 + i as u64)
                }
                .inverted(),
                17.0,
            ),
        ];
        for (options, rotation) in poses {
            let drawn = render_builtin(name, options, rotation);
            let com = drawn.center_of_mass;
            let contour_options = ContourOptions {
                center_of_mass: file.center_of_mass.map(|_| [com.x, com.y]),
                ..ContourOptions::default()
            };
            let part = contour_image(&drawn.image, &contour_options).expect(name);

            let source = ObjectModel::build(&drawn.polygon, Some(com), agreement_params())
                .expect("source model");
            let outline = aligned(part.nominal.vertices(), source.nominal.vertices()[0]);
            let image_params = PlanParams {
                input_filter: 0.0,
                ..agreement_params()
            };
            let image = ObjectModel::build(&outline, Some(part.center_of_mass), image_params)
                .expect("image model");
            let (rs, ri) = (plan(&source), plan(&image));
            let gs = source.candidates.grasps()[rs.best.expect("a best grasp")];
            let gi = image.candidates.grasps()[ri.best.expect("a best grasp")];

            let d_max = source.nominal.max_diameter();
            let dp = (gs.point - gi.point).norm() / d_max;
            let dangle = angle_deg(gs.direction, gi.direction);
            let fresh = qualities_with(
                &source,
                &[(gs.point, gs.direction), (gi.point, gi.direction)],
                987,
                400,
            );
            let is_near = dp <= 0.15 && dangle <= 20.0;
            println!(
                "{name:16} {rotation:4} {:5}/{:<5} {:5.1}/{:<5.1} {dp:8.3} {dangle:7.1} {:7.1}/{:<5.1}",
                source.nominal.len(),
                image.nominal.len(),
                rs.q_star,
                ri.q_star,
                fresh[0],
                fresh[1]
            );
            assert!(
                is_near || fresh[1] >= fresh[0] - 10.0,
                "{name} at {rotation} deg: the image's g* is {dp:.3} D_max and {dangle:.1} deg \
                 from the source's, and scores {:.1} against {:.1} on the true part",
                fresh[1],
                fresh[0]
            );
            near += usize::from(is_near);
            total += 1;
        }
    }
    println!("g* geometrically near in {near} of {total} cases");
    assert!(near * 4 >= total * 3, "only {near} of {total} near");
}
