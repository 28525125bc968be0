//! A Foxglove `foxglove.SceneUpdate` message (JSON encoding) of a plan.
//!
//! For an MCAP channel: schema name `foxglove.SceneUpdate`, schema encoding
//! `jsonschema`, schema data [`FOXGLOVE_SCENE_UPDATE_SCHEMA`], message
//! encoding `json`, one [`foxglove_scene_update`] value (serialised) per
//! message. Open it in Foxglove's 3D panel, viewed from above: the polygon's
//! x and y are the scene's x and y (z = 0) in frame `world`.

use pushgrasp_core::{ObjectModel, Perturbation, PlanReport, Point};
use serde_json::{Value, json};

use crate::color::{Rgb, fixed, q_color};
use crate::common::{
    approach_segment, circle_points, diameter, face_normal, gstar_explanation, jaw_body, unit,
};

/// The JSON Schema of `foxglove.SceneUpdate`, vendored verbatim from the
/// Foxglove SDK (`schemas/jsonschema/SceneUpdate.json`, MIT licence; see
/// `foxglove/README.md` in this crate). Self-contained, no `$ref`.
pub const FOXGLOVE_SCENE_UPDATE_SCHEMA: &str = include_str!("../foxglove/SceneUpdate.json");

/// The schema name to register with the schema above.
pub const FOXGLOVE_SCENE_UPDATE_SCHEMA_NAME: &str = "foxglove.SceneUpdate";

/// The frame every entity is in.
pub const FOXGLOVE_FRAME: &str = "world";

/// Foxglove line types.
const LINE_STRIP: u8 = 0;
const LINE_LOOP: u8 = 1;
const LINE_LIST: u8 = 2;

/// A `foxglove.SceneUpdate` showing `model` and, with a `report`, its plan.
///
/// Entities (ids `pushgrasp/...`): `part` (the nominal outline as a
/// `LINE_LOOP`, the centre of mass as a cross with its one-sigma circle),
/// `perturbations` (one faint `LINE_LOOP` per given perturbation),
/// `approaches` (one `LINE_LIST` with a segment per candidate, from the
/// contact point outward, length `Q / Q* * 0.25 D_max` and coloured by `Q`;
/// without a report every segment has half that length and one colour),
/// `gstar` (jaw 1 flush and jaw 2 at contact as `LINE_LOOP`s, its approach
/// line and a `Q*` label; only with a report that has a `g*`) and `labels`
/// (a summary text above the part).
///
/// `timestamp_ns` stamps every entity. `scale` multiplies every polygon
/// coordinate: Foxglove's units are metres, so `scale = 0.001` shows a part
/// drawn in millimetres at its true size (and a pixel-unit part at "1 px =
/// 1 mm"). Line widths and text sizes are in screen pixels
/// (`scale_invariant`), so they do not depend on `scale`. A non-positive or
/// non-finite `scale` is taken as 1.
///
/// Every array field of the schema is present (empty where unused).
pub fn foxglove_scene_update(
    model: &ObjectModel,
    report: Option<&PlanReport>,
    perturbations: &[Perturbation],
    timestamp_ns: u64,
    scale: f64,
) -> Value {
    let scale = if scale.is_finite() && scale > 0.0 {
        scale
    } else {
        1.0
    };
    let ctx = Ctx {
        timestamp: json!({
            "sec": timestamp_ns / 1_000_000_000,
            "nsec": timestamp_ns % 1_000_000_000,
        }),
        scale,
    };
    let nominal = model.nominal.vertices();
    let d_max = diameter(nominal);
    let com = model.center_of_mass;
    let mut entities = Vec::new();

    // The part and its centre of mass.
    let arm = 0.03 * d_max;
    let cross = [
        Point::new(com.x - arm, com.y),
        Point::new(com.x + arm, com.y),
        Point::new(com.x, com.y - arm),
        Point::new(com.x, com.y + arm),
    ];
    let mut part_lines = vec![
        ctx.line(LINE_LOOP, nominal, fixed::PART_STROKE, 1.0, 2.5),
        ctx.line(LINE_LIST, &cross, fixed::COM, 1.0, 2.0),
    ];
    if model.uncertainty.sigma_com > 0.0 {
        part_lines.push(ctx.line(
            LINE_LOOP,
            &circle_points(com, model.uncertainty.sigma_com, 48),
            fixed::COM,
            0.8,
            1.5,
        ));
    }
    entities.push(ctx.entity(
        "pushgrasp/part",
        part_lines,
        vec![],
        &[
            ("vertices", nominal.len().to_string()),
            ("sigma_vertex", model.uncertainty.sigma_vertex.to_string()),
            ("sigma_com", model.uncertainty.sigma_com.to_string()),
            ("gripper_width", model.gripper_width.to_string()),
            ("scale", scale.to_string()),
        ],
    ));

    // Perturbations.
    let faint: Vec<Value> = perturbations
        .iter()
        .map(|p| ctx.line(LINE_LOOP, &p.vertices, fixed::PERTURBATION, 0.2, 1.0))
        .collect();
    entities.push(ctx.entity(
        "pushgrasp/perturbations",
        faint,
        vec![],
        &[("count", perturbations.len().to_string())],
    ));

    // Approach lines.
    let max_len = 0.25 * d_max;
    let tick = 0.012 * d_max;
    let grasps = model.candidates.grasps();
    let mut points = Vec::with_capacity(2 * grasps.len());
    let mut colours = Vec::with_capacity(2 * grasps.len());
    for g in grasps {
        let (q, q_star) = match report {
            Some(r) => (r.grasps.get(g.index).map_or(0.0, |x| x.q), r.q_star),
            None => (50.0, 100.0),
        };
        let (a, b) = approach_segment(g.point, g.direction, q, q_star, max_len, tick);
        let colour = if report.is_some() && q > 0.0 {
            q_color(q)
        } else if report.is_some() {
            Rgb::from_u8(0x8b, 0x95, 0xa1)
        } else {
            fixed::MUTED
        };
        points.extend([a, b]);
        colours.extend([colour, colour]);
    }
    let mut approach = ctx.line(LINE_LIST, &points, fixed::MUTED, 1.0, 2.0);
    approach["colors"] = Value::Array(colours.iter().map(|c| colour(*c, 1.0)).collect());
    entities.push(ctx.entity(
        "pushgrasp/approaches",
        vec![approach],
        vec![],
        &[("candidates", grasps.len().to_string())],
    ));

    // g* with its jaws.
    let mut summary = format!("|G| = {}", grasps.len());
    if let Some(report) = report {
        summary.push_str(&format!(
            ", N = {}, Q* = {:.1}%",
            report.perturbations, report.q_star
        ));
        if let Some((best, e)) = gstar_explanation(model, report)
            && let Some(g) = grasps.get(best)
        {
            let jaw_t = 0.028 * d_max;
            let mut lines = Vec::new();
            let (a, b) = approach_segment(g.point, g.direction, 1.0, 1.0, max_len, tick);
            lines.push(ctx.line(LINE_STRIP, &[a, b], fixed::TEXT, 1.0, 4.0));
            if let Some(push) = &e.push {
                let (a, b) = push.jaw_one_flush;
                if let Some(n) = face_normal(a, b) {
                    lines.push(ctx.line(
                        LINE_LOOP,
                        &jaw_body(a, b, -n, jaw_t),
                        fixed::JAW_ONE,
                        1.0,
                        3.0,
                    ));
                }
            }
            if let Some(c) = &e.closure {
                let (a, b) = c.jaw_two;
                if let Some(n) = face_normal(a, b) {
                    lines.push(ctx.line(
                        LINE_LOOP,
                        &jaw_body(a, b, n, jaw_t),
                        fixed::JAW_TWO,
                        1.0,
                        3.0,
                    ));
                }
            }
            let out = unit(-g.direction).unwrap_or_default();
            let label_at = b + out * (0.06 * d_max);
            let q = report.grasps.get(best).map_or(0.0, |x| x.q);
            let texts = vec![ctx.text(
                label_at,
                &format!("g* = {best}  Q* = {q:.1}%"),
                fixed::TEXT,
                15.0,
            )];
            entities.push(ctx.entity(
                "pushgrasp/gstar",
                lines,
                texts,
                &[
                    ("index", best.to_string()),
                    ("q", q.to_string()),
                    (
                        "verdict_on_nominal",
                        crate::common::verdict_name(e.outcome.verdict),
                    ),
                ],
            ));
        }
    }

    // A summary label above the part.
    let (mut min_x, mut max_y) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in nominal {
        min_x = min_x.min(v.x);
        max_y = max_y.max(v.y);
    }
    let at = Point::new(min_x, max_y + 0.33 * d_max);
    entities.push(ctx.entity(
        "pushgrasp/labels",
        vec![],
        vec![ctx.text(at, &summary, fixed::TEXT, 16.0)],
        &[],
    ));

    json!({ "deletions": [], "entities": entities })
}

struct Ctx {
    timestamp: Value,
    scale: f64,
}

fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

fn colour(c: Rgb, alpha: f64) -> Value {
    json!({ "r": c.r, "g": c.g, "b": c.b, "a": alpha.clamp(0.0, 1.0) })
}

fn identity_pose() -> Value {
    json!({
        "position": { "x": 0.0, "y": 0.0, "z": 0.0 },
        "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 },
    })
}

impl Ctx {
    fn point(&self, p: Point) -> Value {
        json!({ "x": finite(p.x * self.scale), "y": finite(p.y * self.scale), "z": 0.0 })
    }

    /// A `foxglove.LinePrimitive`; `thickness` in screen pixels.
    fn line(&self, kind: u8, points: &[Point], c: Rgb, alpha: f64, thickness: f64) -> Value {
        json!({
            "type": kind,
            "pose": identity_pose(),
            "thickness": thickness,
            "scale_invariant": true,
            "points": points.iter().map(|p| self.point(*p)).collect::<Vec<_>>(),
            "color": colour(c, alpha),
            "colors": [],
            "indices": [],
        })
    }

    /// A `foxglove.TextPrimitive` facing the camera; `size` in screen pixels.
    fn text(&self, at: Point, text: &str, c: Rgb, size: f64) -> Value {
        json!({
            "pose": {
                "position": self.point(at),
                "orientation": { "x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0 },
            },
            "billboard": true,
            "font_size": size,
            "scale_invariant": true,
            "color": colour(c, 1.0),
            "text": text,
        })
    }

    /// A `foxglove.SceneEntity` with every array present.
    fn entity(
        &self,
        id: &str,
        lines: Vec<Value>,
        texts: Vec<Value>,
        metadata: &[(&str, String)],
    ) -> Value {
        json!({
            "timestamp": self.timestamp.clone(),
            "frame_id": FOXGLOVE_FRAME,
            "id": id,
            "lifetime": { "sec": 0, "nsec": 0 },
            "frame_locked": false,
            "metadata": metadata
                .iter()
                .map(|(k, v)| json!({ "key": k, "value": v }))
                .collect::<Vec<_>>(),
            "arrows": [],
            "cubes": [],
            "spheres": [],
            "cylinders": [],
            "lines": lines,
            "triangles": [],
            "texts": texts,
            "models": [],
        })
    }
}
