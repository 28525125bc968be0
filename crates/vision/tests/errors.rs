//! Clean-up and error cases: blank images, parts at the border, several
//! parts, specks, holes, options, and bytes that are not (whole) images.
#![allow(clippy::unwrap_used)]

mod common;

use common::render_builtin;
use image::{GrayImage, Luma, Rgba, RgbaImage};
use proptest::prelude::*;
use pushgrasp_vision::metrics::hausdorff;
use pushgrasp_vision::synth::{self, Lighting, Placement, RenderOptions, Rendered};
use pushgrasp_vision::{
    Border, CenterOfMassSource, ContourOptions, Pick, Polarity, Threshold, VisionError,
    contour_bytes, contour_file, contour_image, decode_gray,
};

fn defaults() -> ContourOptions {
    ContourOptions::default()
}

/// The rectangle part, at `scale`, with its centre at `position` (y up).
fn rectangle_at(position: [f64; 2], scale: f64, options: RenderOptions) -> Rendered {
    let shape = pushgrasp_shapes::builtin("rectangle").expect("built in");
    let options = options.placed(Placement {
        scale,
        position: Some(position),
        ..Placement::default()
    });
    synth::render_shape(&shape, &options).expect("renders")
}

/// Pixel-wise darker of two images (two dark parts on one light board).
fn darker(a: &GrayImage, b: &GrayImage) -> GrayImage {
    GrayImage::from_fn(a.width(), a.height(), |x, y| {
        Luma([a.get_pixel(x, y).0[0].min(b.get_pixel(x, y).0[0])])
    })
}

/// A regular polygon approximating a circle.
fn circle(centre: [f64; 2], radius: f64) -> Vec<[f64; 2]> {
    (0..64)
        .map(|k| {
            let t = k as f64 * std::f64::consts::TAU / 64.0;
            [centre[0] + radius * t.cos(), centre[1] + radius * t.sin()]
        })
        .collect()
}

#[test]
fn uniform_images_are_reported_as_such() {
    let white = GrayImage::from_pixel(64, 48, Luma([230]));
    assert!(matches!(
        contour_image(&white, &defaults()),
        Err(VisionError::UniformImage { value: 230 })
    ));
    let black = GrayImage::new(64, 48);
    let err = contour_image(&black, &defaults()).unwrap_err();
    assert!(
        matches!(err, VisionError::UniformImage { value: 0 }),
        "{err}"
    );
    assert!(err.to_string().contains("uniform"), "{err}");
}

#[test]
fn a_blank_noisy_board_has_too_little_contrast() {
    // The part is drawn far outside the picture: only the noisy board shows.
    let options = RenderOptions {
        width: 128,
        height: 128,
        lighting: Lighting::Uniform,
        ..RenderOptions::photo_like(3)
    };
    let blank = rectangle_at([-5000.0, -5000.0], 1.0, options);
    let err = contour_image(&blank.image, &defaults()).unwrap_err();
    assert!(matches!(err, VisionError::LowContrast { .. }), "{err}");
    assert!(err.to_string().contains("contrast"), "{err}");

    // With a lighting ramp, Otsu splits the board into a brighter and a
    // darker half, and the darker one reaches the border.
    let ramp = rectangle_at(
        [-5000.0, -5000.0],
        1.0,
        RenderOptions {
            lighting: Lighting::Linear {
                angle_deg: 0.0,
                amplitude: 0.3,
            },
            ..options
        },
    );
    let err = contour_image(&ramp.image, &defaults()).unwrap_err();
    assert!(matches!(err, VisionError::TouchesBorder { .. }), "{err}");
}

#[test]
fn an_empty_image_is_an_error() {
    let err = contour_image(&GrayImage::new(0, 0), &defaults()).unwrap_err();
    assert!(
        matches!(
            err,
            VisionError::EmptyImage {
                width: 0,
                height: 0
            }
        ),
        "{err}"
    );
}

#[test]
fn a_part_touching_the_border_is_named_by_side() {
    let options = RenderOptions::photo_like(1);
    // The rectangle is about 300 px wide: centred at x = 100 it leaves the image on the left.
    let left = rectangle_at([100.0, 256.0], 1.0, options);
    let err = contour_image(&left.image, &defaults()).unwrap_err();
    match &err {
        VisionError::TouchesBorder { sides, part } => {
            assert_eq!(sides, &[Border::Left]);
            assert_eq!(part.bbox.left, 0);
        }
        other => panic!("expected TouchesBorder, got {other}"),
    }
    assert!(err.to_string().contains("left border"), "{err}");

    // In the top-left corner (y up: the top is y = 512).
    let corner = rectangle_at([60.0, 480.0], 1.0, options);
    match contour_image(&corner.image, &defaults()) {
        Err(VisionError::TouchesBorder { sides, .. }) => {
            assert_eq!(sides, vec![Border::Left, Border::Top]);
        }
        other => panic!("expected TouchesBorder, got {other:?}"),
    }
}

#[test]
fn two_equal_parts_are_an_error_unless_the_largest_is_picked() {
    let options = RenderOptions::photo_like(4);
    let a = rectangle_at([128.0, 256.0], 0.5, options);
    let b = rectangle_at([384.0, 300.0], 0.5, RenderOptions { seed: 5, ..options });
    let both = darker(&a.image, &b.image);
    let err = contour_image(&both, &defaults()).unwrap_err();
    match &err {
        VisionError::SeveralParts { count, parts } => {
            assert_eq!(*count, 2);
            assert_eq!(parts.len(), 2);
            assert!(parts[0].area_px >= parts[1].area_px);
            let ratio = parts[1].area_px as f64 / parts[0].area_px as f64;
            assert!(ratio > 0.95, "{ratio}");
        }
        other => panic!("expected SeveralParts, got {other}"),
    }
    let message = err.to_string();
    assert!(
        message.contains("2 parts") && message.contains("columns"),
        "{message}"
    );

    let largest = ContourOptions {
        pick: Pick::Largest,
        ..defaults()
    };
    let part = contour_image(&both, &largest).expect("the largest is taken");
    assert_eq!(part.blobs_removed, 1);
    let c = part.center_of_mass;
    let near = |p: pushgrasp_core::Point| (c - p).norm() < 1.0;
    assert!(near(a.center_of_mass) || near(b.center_of_mass), "{c:?}");
}

#[test]
fn specks_and_small_objects_are_removed() {
    let drawn = render_builtin("l_bracket", RenderOptions::photo_like(6), 0.0);
    let mut image = drawn.image.clone();
    // 30 dark specks of 2 x 2 pixels along the top of the board.
    for k in 0..30u32 {
        let (x, y) = (10 + 16 * k, 8 + (k % 3) * 6);
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            image.put_pixel(x + dx, y + dy, Luma([30]));
        }
    }
    // A 12 x 12 washer (about 1.5% of the bracket) near the bottom.
    for x in 30..42 {
        for y in 470..482 {
            image.put_pixel(x, y, Luma([35]));
        }
    }
    let clean = contour_image(&drawn.image, &defaults()).expect("clean");
    let part = contour_image(&image, &defaults()).expect("specked");
    assert_eq!(part.blobs_removed, clean.blobs_removed + 31);
    assert_eq!(part.removed_pixels, clean.removed_pixels + 30 * 4 + 144);
    assert_eq!(part.nominal, clean.nominal);
    assert!(hausdorff(part.nominal.vertices(), &drawn.polygon, 0.05) <= 2.0);
}

#[test]
fn a_hole_is_filled_or_kept_but_the_outline_is_the_same() {
    let options = RenderOptions::photo_like(8);
    let drawn = rectangle_at([256.0, 256.0], 1.0, options);
    // A light disk of radius 20 drawn off-centre inside the dark rectangle.
    let disk = synth::render_polygon(
        &circle([300.0, 256.0], 20.0),
        None,
        &RenderOptions {
            placement: Placement {
                pivot: Some([0.0, 0.0]),
                position: Some([0.0, 0.0]),
                ..Placement::default()
            },
            ..options.inverted()
        },
    )
    .expect("renders");
    let holed = GrayImage::from_fn(512, 512, |x, y| {
        // Where the disk is (its own background is dark), show the board.
        let d = disk.image.get_pixel(x, y).0[0];
        let p = drawn.image.get_pixel(x, y).0[0];
        Luma([p.max(d)])
    });
    let filled = contour_image(&holed, &defaults()).expect("filled");
    assert_eq!(filled.holes, 1);
    assert!(filled.holes_filled);
    let disk_area = std::f64::consts::PI * 400.0;
    assert!((filled.hole_pixels as f64 - disk_area).abs() < 0.05 * disk_area);
    let plain = contour_image(&drawn.image, &defaults()).expect("plain");
    assert_eq!(filled.nominal, plain.nominal);
    assert!(filled.area_px.abs_diff(plain.area_px) < 40);

    let kept = contour_image(
        &holed,
        &ContourOptions {
            fill_holes: false,
            ..defaults()
        },
    )
    .expect("kept");
    assert_eq!(kept.holes, 1);
    assert_eq!(kept.area_px + kept.hole_pixels, filled.area_px);
    assert_eq!(kept.nominal, filled.nominal);
    // The hole is right of centre, so the material's centroid moves left.
    assert!(kept.center_of_mass.x < filled.center_of_mass.x - 0.5);
}

#[test]
fn polarity_auto_and_forced() {
    let drawn = render_builtin("t_bracket", RenderOptions::photo_like(2), 0.0);
    let auto = contour_image(&drawn.image, &defaults()).expect("auto");
    assert_eq!(auto.polarity, Polarity::DarkOnLight);
    let forced = ContourOptions {
        polarity: Polarity::DarkOnLight,
        ..defaults()
    };
    assert_eq!(contour_image(&drawn.image, &forced).expect("forced"), auto);
    // Forcing the wrong polarity makes the board the part.
    let wrong = ContourOptions {
        polarity: Polarity::LightOnDark,
        ..defaults()
    };
    match contour_image(&drawn.image, &wrong) {
        Err(VisionError::TouchesBorder { sides, .. }) => assert_eq!(sides.len(), 4),
        other => panic!("expected TouchesBorder, got {other:?}"),
    }
}

#[test]
fn a_fixed_threshold_is_used_as_given() {
    let drawn = render_builtin("plug", RenderOptions::photo_like(3), 0.0);
    let fixed = ContourOptions {
        threshold: Threshold::Fixed(100),
        ..defaults()
    };
    let part = contour_image(&drawn.image, &fixed).expect("contours");
    assert_eq!(part.threshold, 100);
    assert_eq!(part.threshold_mode, Threshold::Fixed(100));
    let all_dark = ContourOptions {
        threshold: Threshold::Fixed(255),
        ..defaults()
    };
    assert!(matches!(
        contour_image(&drawn.image, &all_dark),
        Err(VisionError::NoPart { .. })
    ));
}

#[test]
fn a_part_below_the_minimum_area_is_not_a_part() {
    let mut image = GrayImage::from_pixel(64, 64, Luma([220]));
    for x in 30..33 {
        for y in 30..33 {
            image.put_pixel(x, y, Luma([20]));
        }
    }
    let err = contour_image(&image, &defaults()).unwrap_err();
    assert!(matches!(err, VisionError::NoPart { .. }), "{err}");
    assert!(err.to_string().contains("9 pixels"), "{err}");
}

#[test]
fn invalid_options_are_rejected() {
    let image = GrayImage::from_pixel(8, 8, Luma([1]));
    for (options, name) in [
        (
            ContourOptions {
                scale: Some(f64::NAN),
                ..defaults()
            },
            "scale",
        ),
        (
            ContourOptions {
                staircase_px: Some(-1.0),
                ..defaults()
            },
            "staircase_px",
        ),
        (
            ContourOptions {
                center_of_mass: Some([0.0, f64::INFINITY]),
                ..defaults()
            },
            "center_of_mass",
        ),
        (
            ContourOptions {
                similar_fraction: 0.0,
                ..defaults()
            },
            "similar_fraction",
        ),
    ] {
        match contour_image(&image, &options) {
            Err(VisionError::InvalidOption { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn scale_reports_millimetres_and_a_user_centre_of_mass_is_kept() {
    let drawn = render_builtin("u_bracket", RenderOptions::photo_like(1), 0.0);
    let px = contour_image(&drawn.image, &defaults()).expect("px");
    let mm = contour_image(
        &drawn.image,
        &ContourOptions {
            scale: Some(0.25),
            center_of_mass: Some([60.0, 70.0]),
            ..defaults()
        },
    )
    .expect("mm");
    assert_eq!(mm.units, "mm");
    assert_eq!(px.units, "px");
    assert_eq!(mm.nominal.len(), px.nominal.len());
    for (a, b) in mm.nominal.vertices().iter().zip(px.nominal.vertices()) {
        assert!((a - b * 0.25).norm() < 1e-9);
    }
    assert_eq!(mm.area, px.area_px as f64 / 16.0);
    assert_eq!(mm.bbox.map(|v| v * 4.0), px.bbox);
    assert_eq!(mm.center_of_mass, pushgrasp_core::Point::new(60.0, 70.0));
    assert_eq!(mm.center_of_mass_source, CenterOfMassSource::User);
    assert!((mm.silhouette_centroid - px.silhouette_centroid * 0.25).norm() < 1e-9);
    let file = mm.shape_file("u_mm");
    assert_eq!(file.units, "mm");
    assert_eq!(file.center_of_mass, Some([60.0, 70.0]));
}

#[test]
fn the_shape_file_plans_as_the_outline() {
    let drawn = render_builtin("z_bracket", RenderOptions::photo_like(2), 17.0);
    let part = contour_image(&drawn.image, &defaults()).expect("contours");
    let json = part.shape_file("z_photo").to_json_pretty();
    let file = pushgrasp_shapes::ShapeFile::from_json_str(&json).expect("parses");
    assert_eq!(file.name, "z_photo");
    let vertices: Vec<_> = file
        .vertices
        .iter()
        .map(|&[x, y]| pushgrasp_core::Point::new(x, y))
        .collect();
    let com = file
        .center_of_mass
        .map(|[x, y]| pushgrasp_core::Point::new(x, y));
    let model = pushgrasp_core::ObjectModel::build(&vertices, com, Default::default())
        .expect("a valid model");
    assert_eq!(&model.nominal, &part.nominal);
    assert_eq!(model.center_of_mass, part.center_of_mass);
    // The result also serialises as a whole (for `--json` output).
    let value = serde_json::to_value(&part).expect("serialises");
    assert_eq!(
        value["nominal"].as_array().map(Vec::len),
        Some(part.nominal.len())
    );
    assert_eq!(value["center_of_mass"].as_array().map(Vec::len), Some(2));
    assert_eq!(value["polarity"], "dark_on_light");
    assert_eq!(value["threshold_mode"]["mode"], "otsu");
    assert_eq!(value["bbox_px"]["left"], part.bbox_px.left);
}

#[test]
fn files_are_read_and_a_missing_file_is_named() {
    let drawn = render_builtin("trapezoid", RenderOptions::photo_like(2), 0.0);
    let dir = std::env::temp_dir().join(format!("pushgrasp-vision-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("trapezoid.png");
    std::fs::write(&path, synth::encode_png(&drawn.image).expect("png")).expect("writes");
    let part = contour_file(&path, &defaults()).expect("contours");
    assert_eq!(part.nominal.len(), 4);
    let missing = dir.join("missing.png");
    let err = contour_file(&missing, &defaults()).unwrap_err();
    assert!(matches!(err, VisionError::Io { .. }), "{err}");
    assert!(err.to_string().contains("missing.png"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn transparency_reads_as_a_light_background() {
    // An opaque dark square on a fully transparent (and black) background.
    let rgba = RgbaImage::from_fn(64, 64, |x, y| {
        if (16..48).contains(&x) && (20..44).contains(&y) {
            Rgba([40, 40, 40, 255])
        } else {
            Rgba([0, 0, 0, 0])
        }
    });
    let mut png = std::io::Cursor::new(Vec::new());
    rgba.write_to(&mut png, image::ImageFormat::Png)
        .expect("encodes");
    let gray = decode_gray(png.get_ref()).expect("decodes");
    assert_eq!(gray.get_pixel(0, 0).0[0], 255);
    let part = contour_bytes(png.get_ref(), &defaults()).expect("contours");
    assert_eq!(part.area_px, 32 * 24);
    assert_eq!(part.nominal.len(), 4);
    assert!((part.polygon_area - 768.0).abs() < 1e-9);
}

/// A small real photo, encoded both ways.
fn small_photo() -> (Vec<u8>, Vec<u8>) {
    let options = RenderOptions {
        width: 96,
        height: 96,
        ..RenderOptions::photo_like(12)
    }
    .placed(Placement {
        scale: 0.2,
        rotation_deg: 17.0,
        ..Placement::default()
    });
    let shape = pushgrasp_shapes::builtin("hook_bracket").expect("built in");
    let drawn = synth::render_shape(&shape, &options).expect("renders");
    (
        synth::encode_png(&drawn.image).expect("png"),
        synth::encode_jpeg(&drawn.image, 80).expect("jpeg"),
    )
}

#[test]
fn truncated_files_give_errors_or_results_but_never_panic() {
    let (png, jpeg) = small_photo();
    for bytes in [&png, &jpeg] {
        assert!(contour_bytes(bytes, &defaults()).is_ok());
        let mut outcomes = (0, 0);
        for len in 0..bytes.len() {
            match contour_bytes(&bytes[..len], &defaults()) {
                Ok(_) => outcomes.0 += 1,
                Err(_) => outcomes.1 += 1,
            }
        }
        // Most prefixes are not decodable images.
        assert!(outcomes.1 > bytes.len() / 2, "{outcomes:?}");
    }
    assert!(matches!(
        contour_bytes(&png[..png.len() / 2], &defaults()),
        Err(VisionError::Decode(_))
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        let _ = contour_bytes(&bytes, &ContourOptions::default());
    }

    #[test]
    fn random_bytes_after_an_image_signature_never_panic(
        jpeg in any::<bool>(),
        tail in proptest::collection::vec(any::<u8>(), 0..2048),
    ) {
        let mut bytes = if jpeg {
            vec![0xFF, 0xD8, 0xFF, 0xE0]
        } else {
            vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]
        };
        bytes.extend(tail);
        let _ = contour_bytes(&bytes, &ContourOptions::default());
    }

    #[test]
    fn corrupted_files_never_panic(
        jpeg in any::<bool>(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..12),
    ) {
        let (png, jpg) = small_photo();
        let mut bytes = if jpeg { jpg } else { png };
        for (at, value) in edits {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        let _ = contour_bytes(&bytes, &ContourOptions::default());
    }

    #[test]
    fn random_grey_images_never_panic(
        width in 1u32..24,
        height in 1u32..24,
        seed in any::<u64>(),
        levels in 1u8..4,
    ) {
        let mut state = seed | 1;
        let image = GrayImage::from_fn(width, height, |_, _| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            Luma([((state % u64::from(levels)) * 255 / u64::from(levels.max(2) - 1).max(1)) as u8])
        });
        let options = ContourOptions { min_part_area_px: 1, pick: Pick::Largest, ..ContourOptions::default() };
        let _ = contour_image(&image, &options);
    }
}
