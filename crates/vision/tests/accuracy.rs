//! Accuracy of the recovered outline on synthetic photos of the built-in
//! parts.
//!
//! Every built-in part (pixel units, R_max about 200) is drawn on a 512 x 512
//! image twice, with anti-aliasing, a 1 px optical blur, noise of 6 grey
//! levels and uneven lighting:
//!
//! * upright, dark on a light board, lit by a 15% linear ramp;
//! * rotated by 17 degrees, light on a dark board, with 20% vignetting.
//!
//! Asserted for each, with the default options:
//!
//! * the symmetric Hausdorff distance between the boundaries of the
//!   recovered `S_0` and of the drawn polygon is at most [`HAUSDORFF_PX`]
//!   (sampled every 0.05 px with exact point-to-segment distances, so the
//!   figure is exact to 0.025 px). Measured: at most 1.4 px for every part
//!   but `long_strip` (2.1 px upright): its rounded ends are facets of
//!   12-20 px turning by 15-20 degrees, and the staircase reduction (2 px
//!   at this size) merges some of them. Over 448 renders (`tests/sweep.rs`)
//!   the median is 0.47 px, the 95th percentile 1.24 px and the maximum
//!   2.37 px;
//! * the silhouette's area centroid is within [`CENTROID_PX`] of the drawn
//!   polygon's area centroid;
//! * the polarity is detected.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::render_builtin;
use pushgrasp_core::Polygon;
use pushgrasp_vision::metrics::hausdorff;
use pushgrasp_vision::synth::{Lighting, RenderOptions};
use pushgrasp_vision::{Boundary, ContourOptions, Polarity, contour_bytes, contour_image, synth};

/// Bound on the Hausdorff distance, in pixels at scale 1.
const HAUSDORFF_PX: f64 = 2.5;
/// Bound on the centroid error, in pixels.
const CENTROID_PX: f64 = 1.0;

fn variants(seed: u64) -> [(RenderOptions, f64, Polarity); 2] {
    let upright = RenderOptions::photo_like(seed);
    let turned = RenderOptions {
        lighting: Lighting::Radial { amplitude: 0.2 },
        ..RenderOptions::photo_like(seed + 100)
    }
    .inverted();
    [
        (upright, 0.0, Polarity::DarkOnLight),
        (turned, 17.0, Polarity::LightOnDark),
    ]
}

#[test]
fn every_builtin_part_is_recovered_within_the_bound() {
    let mut worst: f64 = 0.0;
    println!("part              rot  |S|  |S_0|  Hausdorff px  centroid px");
    for (i, name) in pushgrasp_shapes::builtin_names().iter().enumerate() {
        for (options, rotation, polarity) in variants(i as u64) {
            let drawn = render_builtin(name, options, rotation);
            let part = contour_image(&drawn.image, &ContourOptions::default())
                .unwrap_or_else(|e| panic!("{name} at {rotation} deg: {e}"));
            let h = hausdorff(part.nominal.vertices(), &drawn.polygon, 0.05);
            let truth = Polygon::new(&drawn.polygon).expect("a valid part");
            let dc = (part.silhouette_centroid - truth.centroid()).norm();
            println!(
                "{name:16} {rotation:4} {:4} {:6}  {h:12.2}  {dc:11.2}",
                drawn.polygon.len(),
                part.nominal.len()
            );
            assert!(
                h <= HAUSDORFF_PX,
                "{name} at {rotation} deg: Hausdorff {h:.2} px"
            );
            assert!(
                dc <= CENTROID_PX,
                "{name} at {rotation} deg: centroid off by {dc:.2} px"
            );
            assert_eq!(part.polarity, polarity, "{name}");
            assert_eq!(part.boundary, Boundary::PixelEdges, "{name}");
            assert_eq!(part.blobs_removed, 0, "{name}");
            worst = worst.max(h);
        }
    }
    println!("worst Hausdorff distance: {worst:.2} px");
}

/// At half scale (256 x 256, R_max about 100) the same bound holds in pixels.
#[test]
fn half_scale_images_meet_the_same_pixel_bound() {
    for name in ["l_bracket", "plug", "u_bracket", "trapezoid"] {
        let options = RenderOptions {
            width: 256,
            height: 256,
            ..RenderOptions::photo_like(5)
        }
        .placed(synth::Placement {
            scale: 0.5,
            ..Default::default()
        });
        let drawn = render_builtin(name, options, 17.0);
        let part = contour_image(&drawn.image, &ContourOptions::default()).expect(name);
        let h = hausdorff(part.nominal.vertices(), &drawn.polygon, 0.05);
        println!("{name:16} half scale: Hausdorff {h:.2} px");
        assert!(h <= HAUSDORFF_PX, "{name}: {h:.2} px");
        // The automatic staircase tolerance follows the part's size.
        assert!(
            (part.staircase_px - 1.0).abs() < 0.05,
            "{}",
            part.staircase_px
        );
    }
}

/// The pixel-centre contour lies inside the pixel-edge one, by about half a
/// pixel: its area is smaller by roughly half the perimeter, while the
/// pixel-edge outline's area is close to the pixel count.
#[test]
fn pixel_centre_outline_is_half_a_pixel_inside() {
    let drawn = render_builtin("l_bracket", RenderOptions::photo_like(2), 17.0);
    let edges = contour_image(&drawn.image, &ContourOptions::default()).expect("edges");
    let centres = contour_image(
        &drawn.image,
        &ContourOptions {
            boundary: Boundary::PixelCentres,
            ..ContourOptions::default()
        },
    )
    .expect("centres");
    assert_eq!(centres.boundary, Boundary::PixelCentres);
    let perimeter = edges.nominal.perimeter();
    let shrink = edges.polygon_area - centres.polygon_area;
    assert!(
        (shrink / perimeter - 0.5).abs() < 0.1,
        "area difference {shrink:.1} for perimeter {perimeter:.1}"
    );
    let relative = (edges.polygon_area - edges.area).abs() / edges.area;
    assert!(
        relative < 0.005,
        "pixel-edge area off by {:.3}%",
        100.0 * relative
    );
}

/// A JPEG photo works as well as the exact pixels.
#[test]
fn jpeg_photos_are_contoured() {
    let drawn = render_builtin("t_bracket", RenderOptions::photo_like(9), 17.0);
    let jpeg = synth::encode_jpeg(&drawn.image, 85).expect("encodes");
    let part = contour_bytes(&jpeg, &ContourOptions::default()).expect("contours");
    let h = hausdorff(part.nominal.vertices(), &drawn.polygon, 0.05);
    assert!(h <= HAUSDORFF_PX, "{h:.2} px");
    let png = synth::encode_png(&drawn.image).expect("encodes");
    let exact = contour_bytes(&png, &ContourOptions::default()).expect("contours");
    assert_eq!(
        exact,
        contour_image(&drawn.image, &ContourOptions::default()).expect("same")
    );
}
