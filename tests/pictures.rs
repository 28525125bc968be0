//! Pictures and photos through the command line.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;
use common::ScratchDir;

use std::process::{Command, Output};

fn pushgrasp(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .output()
        .expect("the binary runs");
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn temp_dir(name: &str) -> ScratchDir {
    ScratchDir::new(&format!("pic-{name}"))
}

fn count(svg: &str, needle: &str) -> usize {
    svg.matches(needle).count()
}

#[test]
fn plan_draws_one_approach_line_per_candidate_and_the_best_grasps_jaws() {
    let dir = temp_dir("plan");
    let (svg, png) = (dir.join("plan.svg"), dir.join("plan.png"));
    let o = pushgrasp(&[
        "plan",
        "--shape",
        "l_bracket",
        "-n",
        "20",
        "--json",
        "-q",
        "--svg",
        svg.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
    ]);
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    roxmltree::Document::parse(&text).expect("the SVG parses");
    assert_eq!(
        count(&text, "class=\"approach\""),
        doc["candidates"].as_u64().unwrap() as usize
    );
    assert!(text.contains("id=\"gstar-jaw1\"") && text.contains("id=\"gstar-jaw2\""));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
}

#[test]
fn eval_and_convergence_draw_their_pictures() {
    let dir = temp_dir("eval");
    let svg = dir.join("eval.svg");
    pushgrasp(&[
        "eval",
        "--shape",
        "u_bracket",
        "--grasp",
        "3",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&svg).unwrap();
    roxmltree::Document::parse(&text).unwrap();
    assert!(text.contains("verdict"));
    let conv = dir.join("conv.svg");
    pushgrasp(&[
        "convergence",
        "--shape",
        "rectangle",
        "-n",
        "30",
        "--svg",
        conv.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&conv).unwrap();
    roxmltree::Document::parse(&text).unwrap();
    assert_eq!(count(&text, "class=\"curve\""), 1);
    assert!(text.contains("stable-marker"));
}

#[test]
fn a_photo_of_a_part_is_contoured_and_planned_on() {
    let dir = temp_dir("photo");
    let shape = pushgrasp_shapes::builtin("t_bracket").unwrap();
    let rendered = pushgrasp_vision::synth::render_shape(
        &shape,
        &pushgrasp_vision::synth::RenderOptions::photo_like(5),
    )
    .unwrap();
    let png = dir.join("t.png");
    std::fs::write(
        &png,
        pushgrasp_vision::synth::encode_png(&rendered.image).unwrap(),
    )
    .unwrap();
    let out = dir.join("t.json");
    pushgrasp(&[
        "contour",
        "--image",
        png.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let traced = pushgrasp_shapes::ShapeFile::load(&out).unwrap();
    assert!(traced.vertices.len() >= 8, "{}", traced.vertices.len());
    // Planning on the photo and on the traced file gives the same answer.
    let from_image: serde_json::Value = serde_json::from_slice(
        &pushgrasp(&[
            "plan",
            "--image",
            png.to_str().unwrap(),
            "-n",
            "20",
            "--json",
            "-q",
            "--in-process",
        ])
        .stdout,
    )
    .unwrap();
    let from_file: serde_json::Value = serde_json::from_slice(
        &pushgrasp(&[
            "plan",
            "--polygon",
            out.to_str().unwrap(),
            "-n",
            "20",
            "--json",
            "-q",
            "--in-process",
        ])
        .stdout,
    )
    .unwrap();
    assert_eq!(from_image["best"], from_file["best"]);
    assert!(from_image["best"]["q"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_blank_photo_is_an_input_error() {
    let dir = temp_dir("blank");
    let png = dir.join("blank.png");
    let blank = image::GrayImage::from_pixel(64, 64, image::Luma([230u8]));
    blank.save(&png).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(["plan", "--image", png.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
