//! The accuracy figures of the README, over many renders (ignored by
//! default; about 10 s in release):
//!
//! ```sh
//! cargo test --release -p pushgrasp-vision --test sweep -- --ignored --nocapture
//! ```
//!
//! Every built-in part at four poses (0, 17, 33 and -8 degrees, alternately
//! dark on light with a linear ramp and light on dark with vignetting) and
//! eight noise seeds: 448 photos of 512 x 512 pixels.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::render_builtin;
use pushgrasp_core::Polygon;
use pushgrasp_vision::metrics::hausdorff;
use pushgrasp_vision::synth::{Lighting, RenderOptions};
use pushgrasp_vision::{ContourOptions, contour_image, synth};

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

#[test]
#[ignore = "slow; prints the README's accuracy figures"]
fn accuracy_over_many_renders() {
    let staircase: Option<f64> = std::env::var("STAIRCASE_PX")
        .ok()
        .and_then(|s| s.parse().ok());
    let options = ContourOptions {
        staircase_px: staircase,
        ..ContourOptions::default()
    };
    let (mut distances, mut centroids) = (Vec::new(), Vec::new());
    let mut vertex_count_matches = 0;
    for seed in 0..8u64 {
        for name in pushgrasp_shapes::builtin_names() {
            for (rotation, light) in [(0.0, false), (17.0, true), (33.0, false), (-8.0, true)] {
                let mut render = RenderOptions::photo_like(seed * 31 + 7);
                if light {
                    render = RenderOptions {
                        lighting: Lighting::Radial { amplitude: 0.2 },
                        ..render
                    }
                    .inverted();
                }
                let drawn = render_builtin(name, render, rotation);
                let part = contour_image(&drawn.image, &options).expect(name);
                let h = hausdorff(part.nominal.vertices(), &drawn.polygon, 0.05);
                let truth = Polygon::new(&drawn.polygon).expect("valid");
                let dc = (part.silhouette_centroid - truth.centroid()).norm();
                if h > 1.5 {
                    println!(
                        "{name} seed {seed} at {rotation} deg: Hausdorff {h:.2} px, \
                         {} vertices for {}",
                        part.nominal.len(),
                        drawn.polygon.len()
                    );
                }
                vertex_count_matches += usize::from(part.nominal.len() == drawn.polygon.len());
                distances.push(h);
                centroids.push(dc);
            }
        }
    }
    distances.sort_by(f64::total_cmp);
    centroids.sort_by(f64::total_cmp);
    let n = distances.len();
    println!(
        "{n} photos: Hausdorff median {:.2}, 95% {:.2}, max {:.2} px; centroid median {:.2}, \
         max {:.2} px; vertex count exact in {vertex_count_matches}",
        quantile(&distances, 0.5),
        quantile(&distances, 0.95),
        quantile(&distances, 1.0),
        quantile(&centroids, 0.5),
        quantile(&centroids, 1.0),
    );
}

#[test]
#[ignore = "timing; run in release"]
fn time_a_512_image() {
    let drawn = render_builtin("l_bracket", RenderOptions::photo_like(1), 17.0);
    let png = synth::encode_png(&drawn.image).expect("png");
    let median = |f: &dyn Fn()| {
        let mut times: Vec<f64> = (0..31)
            .map(|_| {
                let t = std::time::Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        times[15]
    };
    let decode = median(&|| {
        pushgrasp_vision::decode_gray(&png).expect("decodes");
    });
    let contour = median(&|| {
        contour_image(&drawn.image, &ContourOptions::default()).expect("contours");
    });
    let render = median(&|| {
        render_builtin("l_bracket", RenderOptions::photo_like(1), 17.0);
    });
    println!(
        "512 x 512: decode PNG {decode:.1} ms, contour {contour:.1} ms, render {render:.1} ms (medians of 31)"
    );
}
