//! Test inputs: built-in parts, planned with few perturbations, and SVG checks.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test
#![allow(dead_code)]

use pushgrasp_core::{ObjectModel, PlanParams, PlanReport, Point, plan};
use resvg::tiny_skia;
use resvg::usvg;

/// The model of built-in part `name` with `n` perturbations.
pub fn model(name: &str, n: usize) -> ObjectModel {
    let shape = pushgrasp_shapes::builtin(name).expect("built-in part");
    let vertices: Vec<Point> = shape
        .vertices
        .iter()
        .map(|v| Point::new(v[0], v[1]))
        .collect();
    let com = shape.center_of_mass.map(|c| Point::new(c[0], c[1]));
    let params = PlanParams {
        perturbations: n,
        ..PlanParams::default()
    };
    ObjectModel::build(&vertices, com, params).expect("valid built-in part")
}

/// The model and plan of built-in part `name` with `n` perturbations.
pub fn planned(name: &str, n: usize) -> (ObjectModel, PlanReport) {
    let m = model(name, n);
    let r = plan(&m);
    (m, r)
}

/// Elements with `class` among their classes.
pub fn count_class(doc: &roxmltree::Document, class: &str) -> usize {
    doc.descendants()
        .filter(|n| {
            n.attribute("class")
                .is_some_and(|c| c.split_whitespace().any(|x| x == class))
        })
        .count()
}

/// The element with `id`, if any.
pub fn by_id<'a>(doc: &'a roxmltree::Document, id: &str) -> Option<roxmltree::Node<'a, 'a>> {
    doc.descendants().find(|n| n.attribute("id") == Some(id))
}

/// Parses `svg` as XML and with usvg, and checks that it holds no non-finite
/// number and that everything drawn lies on the canvas.
pub fn check_svg(svg: &str) {
    roxmltree::Document::parse(svg).expect("well-formed XML");
    for bad in ["NaN", "inf"] {
        assert!(!svg.contains(bad), "SVG contains {bad}");
    }
    let tree = usvg::Tree::from_str(svg, &usvg::Options::default()).expect("usvg parses it");
    let size = tree.size();
    if let Some(bb) = tree.root().abs_stroke_bounding_box() {
        let slack = 1.0;
        assert!(
            bb.left() >= -slack
                && bb.top() >= -slack
                && bb.right() <= size.width() + slack
                && bb.bottom() <= size.height() + slack,
            "drawing {bb:?} leaves the {}x{} canvas",
            size.width(),
            size.height()
        );
    }
}

/// Decodes a PNG and returns (width, height, count of non-white pixels).
pub fn png_stats(png: &[u8]) -> (u32, u32, usize) {
    let pixmap = tiny_skia::Pixmap::decode_png(png).expect("a valid PNG");
    let non_white = pixmap
        .pixels()
        .iter()
        .filter(|p| p.red() < 250 || p.green() < 250 || p.blue() < 250)
        .count();
    (pixmap.width(), pixmap.height(), non_white)
}
