//! A Foxglove `foxglove.SceneUpdate` message (JSON encoding) of a plan.
//!
//! For an MCAP channel: schema name `foxglove.SceneUpdate`, schema encoding
//! `jsonschema`, schema data [`FOXGLOVE_SCENE_UPDATE_SCHEMA`], message
//! encoding `json`, one [`foxglove_scene_update_json`] buffer per message
//! ([`foxglove_scene_update`] is the same message as a `serde_json::Value`).
//! Open it in Foxglove's 3D panel, viewed from above: the polygon's x and y
//! are the scene's x and y (z = 0) in frame `world`.

use std::collections::BTreeMap;

use pushgrasp_core::{ObjectModel, Perturbation, PlanReport, Point};
use serde::Serialize;
use serde::ser::{SerializeSeq, Serializer};
use serde_json::Value;

use crate::color::{Rgb, fixed, q_color};
use crate::geometry::{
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

/// A `foxglove.SceneUpdate` showing `model` and, with a `report`, its plan,
/// as a `serde_json::Value`: the message [`foxglove_scene_update_json`]
/// writes, parsed. Prefer [`foxglove_scene_update_json`] for recording; this
/// builds the whole `Value` tree (several times slower).
///
/// Entities (ids `pushgrasp/...`): `part` (the nominal outline as a
/// `LINE_LOOP`, the centre of mass as a cross with its one-sigma circle),
/// `perturbations` (one faint `LINE_LOOP` per given perturbation),
/// `approaches` (a segment per candidate, from the contact point outward,
/// length `Q / Q* * 0.25 D_max`, in one `LINE_LIST` per distinct `Q`, lowest
/// first, coloured by that `Q` through its `color`; only with a report: with
/// `report = None` the approach lines, and this entity, are omitted
/// entirely, so a start-of-run scene holds just the part and its
/// perturbations), `gstar` (jaw 1 flush
/// and jaw 2 at contact as `LINE_LOOP`s, its approach line and a `Q*` label;
/// only with a report that has a `g*`) and `labels` (a summary text above
/// the part).
///
/// `timestamp_ns` stamps every entity. `scale` multiplies every polygon
/// coordinate: Foxglove's units are metres, so `scale = 0.001` shows a part
/// drawn in millimetres at its true size (and a pixel-unit part at "1 px =
/// 1 mm"). Line widths and text sizes are in screen pixels
/// (`scale_invariant`), so they do not depend on `scale`. A non-positive or
/// non-finite `scale` is taken as 1. Colour components are rounded to four
/// decimals (exact for 8-bit colours).
///
/// Every array field of the schema is present (empty where unused).
pub fn foxglove_scene_update(
    model: &ObjectModel,
    report: Option<&PlanReport>,
    perturbations: &[Perturbation],
    timestamp_ns: u64,
    scale: f64,
) -> Value {
    let scene = scene_update(model, report, perturbations, timestamp_ns, scale);
    // Infallible: every map in the scene has string keys.
    serde_json::to_value(&scene).unwrap_or(Value::Null)
}

/// The message of [`foxglove_scene_update`] (same arguments, same content),
/// serialised straight to JSON bytes without building a `serde_json::Value`:
/// the payload of one `foxglove.SceneUpdate` MCAP message (encoding `json`).
///
/// With `report = None` the scene has no approach lines (no
/// `pushgrasp/approaches` entity): only the part, its centre of mass and
/// the perturbations, and the summary label.
pub fn foxglove_scene_update_json(
    model: &ObjectModel,
    report: Option<&PlanReport>,
    perturbations: &[Perturbation],
    timestamp_ns: u64,
    scale: f64,
) -> Vec<u8> {
    json_bytes(scene_update(
        model,
        report,
        perturbations,
        timestamp_ns,
        scale,
    ))
}

/// The entities that drawing `model`'s plan adds to its scene, `approaches`, `gstar` and
/// `labels` of [`foxglove_scene_update`], as a `foxglove.SceneUpdate` of those alone (JSON
/// bytes). After a scene of the model without a report it completes that scene: Foxglove
/// adds or replaces entities by id, so the part and its perturbations stay, and the
/// update is not written, or sent, a second time (they were about a seventh of a plan's
/// scene, written at the end of a run, when nothing else runs).
pub fn foxglove_plan_update_json(
    model: &ObjectModel,
    report: &PlanReport,
    timestamp_ns: u64,
    scale: f64,
) -> Vec<u8> {
    let mut scene = scene_update(model, Some(report), &[], timestamp_ns, scale);
    scene.entities.retain(|e| !MODEL_ENTITIES.contains(&e.id));
    json_bytes(scene)
}

/// The entities that show the model itself, not its plan.
const MODEL_ENTITIES: &[&str] = &["pushgrasp/part", "pushgrasp/perturbations"];

/// `scene` as JSON bytes, its points written by hand (see below).
fn json_bytes(mut scene: SceneUpdate) -> Vec<u8> {
    // The points are most of a scene (an approach segment per candidate), and
    // serde's field-by-field path cost about 1,200 instructions per point, most
    // of a recorded run's scene time: the rest of the scene goes through serde,
    // every line with its points taken out, and the points are written by hand
    // into the empty lists it leaves, in the order serde wrote those.
    let points: Vec<Vec<Point3>> = scene
        .entities
        .iter_mut()
        .flat_map(|e| e.lines.iter_mut())
        .map(|line| std::mem::take(&mut line.points))
        .collect();
    let skeleton = serialize(&scene);
    let point_count: usize = points.iter().map(Vec::len).sum();
    let mut out = Vec::with_capacity(skeleton.len() + 48 * point_count);
    // `"points":[]` is only ever a key and its empty list: in a JSON string the
    // quotes would be escaped.
    const EMPTY: &[u8] = br#""points":[]"#;
    let mut rest = &skeleton[..];
    for list in &points {
        let Some(at) = rest.windows(EMPTY.len()).position(|w| w == EMPTY) else {
            // Cannot happen (serde wrote every line); the slow path stays right.
            return slow_path(scene, points);
        };
        let (head, tail) = rest.split_at(at + EMPTY.len() - 1);
        out.extend_from_slice(head);
        write_points(&mut out, list);
        rest = tail;
    }
    out.extend_from_slice(rest);
    out
}

/// `scene` through serde_json with [`ShortNumbers`].
fn serialize(scene: &SceneUpdate) -> Vec<u8> {
    let mut out = Vec::with_capacity(scene.size_hint());
    let mut serializer = serde_json::Serializer::with_formatter(&mut out, ShortNumbers);
    // Writing into a Vec cannot fail, and every map has string keys.
    if scene.serialize(&mut serializer).is_err() {
        out.clear();
    }
    out
}

/// The whole scene through serde, its points given back to its lines in order.
fn slow_path(mut scene: SceneUpdate, points: Vec<Vec<Point3>>) -> Vec<u8> {
    let lines = scene.entities.iter_mut().flat_map(|e| e.lines.iter_mut());
    for (line, list) in lines.zip(points) {
        line.points = list;
    }
    serialize(&scene)
}

/// The elements of a JSON list of `foxglove.Point3`, byte for byte as serde_json
/// with [`ShortNumbers`] writes them (`{"x":1.5,"y":-2.0,"z":0.0}`, comma-separated).
fn write_points(out: &mut Vec<u8>, points: &[Point3]) {
    use serde_json::ser::Formatter;
    let number = |out: &mut Vec<u8>, v: f64| {
        // serde_json writes a non-finite number as null (our points are finite).
        if !v.is_finite() || ShortNumbers.write_f64(out, v).is_err() {
            out.extend_from_slice(b"null");
        }
    };
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            out.push(b',');
        }
        out.extend_from_slice(b"{\"x\":");
        number(out, p.x);
        out.extend_from_slice(b",\"y\":");
        number(out, p.y);
        out.extend_from_slice(b",\"z\":");
        number(out, p.z);
        out.push(b'}');
    }
}

/// serde_json's compact formatter, with a fast path for the two kinds of
/// numbers most of a scene is made of: integral values (`z`, alphas,
/// orientations) and colour components, which [`Color::new`] rounds to four
/// decimals. Both are written exactly (parsing gives back the same `f64`)
/// and as serde_json writes them, without the general shortest-round-trip
/// algorithm; every other number goes through serde_json's own.
struct ShortNumbers;

impl serde_json::ser::Formatter for ShortNumbers {
    #[inline]
    fn write_f64<W: ?Sized + std::io::Write>(&mut self, w: &mut W, v: f64) -> std::io::Result<()> {
        if v > 0.0 && v < 1.0 {
            // k / 10^4 is the double nearest that decimal, so "0.dddd" reads back as v.
            let k = (v * 1e4).round();
            if k / 1e4 == v {
                let mut digits = k as u32;
                let mut buf = *b"0.0000";
                for slot in buf[2..].iter_mut().rev() {
                    *slot = b'0' + (digits % 10) as u8;
                    digits /= 10;
                }
                let mut len = buf.len();
                while buf[len - 1] == b'0' {
                    len -= 1;
                }
                return w.write_all(&buf[..len]);
            }
        } else if v.abs() < 1e15 && (v as i64) as f64 == v && !(v == 0.0 && v.is_sign_negative()) {
            // An integer below 10^15 reads back exactly; serde_json writes it as "N.0".
            // (Tested through an `i64`, not `trunc`, which is a libm call on x86-64's base
            // instruction set, one per coordinate of a scene.)
            let mut buf = [0u8; 20];
            let mut at = buf.len() - 2;
            buf[at..].copy_from_slice(b".0");
            let mut n = v.abs() as u64;
            loop {
                at -= 1;
                buf[at] = b'0' + (n % 10) as u8;
                n /= 10;
                if n == 0 {
                    break;
                }
            }
            if v < 0.0 {
                at -= 1;
                buf[at] = b'-';
            }
            return w.write_all(&buf[at..]);
        }
        serde_json::ser::CompactFormatter.write_f64(w, v)
    }
}

fn scene_update(
    model: &ObjectModel,
    report: Option<&PlanReport>,
    perturbations: &[Perturbation],
    timestamp_ns: u64,
    scale: f64,
) -> SceneUpdate {
    let scale = if scale.is_finite() && scale > 0.0 {
        scale
    } else {
        1.0
    };
    let ctx = Ctx {
        timestamp: Time {
            sec: timestamp_ns / 1_000_000_000,
            nsec: (timestamp_ns % 1_000_000_000) as u32,
        },
        scale,
    };
    let nominal = model.nominal.vertices();
    let d_max = diameter(nominal);
    let com = model.center_of_mass;
    let mut entities = Vec::with_capacity(5);

    // The part and its centre of mass.
    let arm = 0.03 * d_max;
    let cross = [
        Point::new(com.x - arm, com.y),
        Point::new(com.x + arm, com.y),
        Point::new(com.x, com.y - arm),
        Point::new(com.x, com.y + arm),
    ];
    let mut part_lines = Vec::with_capacity(3);
    part_lines.push(ctx.line(LINE_LOOP, nominal, fixed::PART_STROKE, 1.0, 2.5));
    part_lines.push(ctx.line(LINE_LIST, &cross, fixed::COM, 1.0, 2.0));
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
        vec![
            kv("vertices", nominal.len().to_string()),
            kv("sigma_vertex", model.uncertainty.sigma_vertex.to_string()),
            kv("sigma_com", model.uncertainty.sigma_com.to_string()),
            kv("gripper_width", model.gripper_width.to_string()),
            kv("scale", scale.to_string()),
        ],
    ));

    // Perturbations.
    let faint = perturbations
        .iter()
        .map(|p| ctx.line(LINE_LOOP, &p.vertices, fixed::PERTURBATION, 0.2, 1.0))
        .collect();
    entities.push(ctx.entity(
        "pushgrasp/perturbations",
        faint,
        vec![],
        vec![kv("count", perturbations.len().to_string())],
    ));

    let max_len = 0.25 * d_max;
    let tick = 0.012 * d_max;
    let grasps = model.candidates.grasps();
    let mut summary = format!("|G| = {}", grasps.len());
    if let Some(report) = report {
        // Approach lines: a LINE_LIST per value of Q (at most N + 1 of them),
        // a segment per candidate, each list in the colour of its Q. Per-point
        // colours would repeat one colour for both ends of every segment:
        // they were half the bytes of a scene and of the time to write it.
        let mut by_q: BTreeMap<u64, LinePrimitive> = BTreeMap::new();
        for g in grasps {
            let q = report.grasps.get(g.index).map_or(0.0, |x| x.q);
            let (a, b) = approach_segment(g.point, g.direction, q, report.q_star, max_len, tick);
            // Q is never negative, so the order of the bits is the order of the values.
            let key = if q > 0.0 { q.to_bits() } else { 0 };
            let line = by_q.entry(key).or_insert_with(|| {
                let c = if q > 0.0 {
                    q_color(q)
                } else {
                    Rgb::from_u8(0x8b, 0x95, 0xa1)
                };
                ctx.line(LINE_LIST, &[], c, 1.0, 2.0)
            });
            line.points.extend([ctx.point(a), ctx.point(b)]);
        }
        entities.push(ctx.entity(
            "pushgrasp/approaches",
            by_q.into_values().collect(),
            vec![],
            vec![kv("candidates", grasps.len().to_string())],
        ));

        // g* with its jaws.
        summary.push_str(&format!(
            ", N = {}, Q* = {:.1}%",
            report.perturbations, report.q_star
        ));
        if let Some((best, e)) = gstar_explanation(model, report)
            && let Some(g) = grasps.get(best)
        {
            let jaw_t = 0.028 * d_max;
            let mut lines = Vec::with_capacity(3);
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
                format!("g* = {best}  Q* = {q:.1}%"),
                fixed::TEXT,
                15.0,
            )];
            entities.push(ctx.entity(
                "pushgrasp/gstar",
                lines,
                texts,
                vec![
                    kv("index", best.to_string()),
                    kv("q", q.to_string()),
                    kv(
                        "verdict_on_nominal",
                        crate::geometry::verdict_name(e.outcome.verdict),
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
        vec![ctx.text(at, summary, fixed::TEXT, 16.0)],
        vec![],
    ));

    SceneUpdate {
        deletions: Empty,
        entities,
    }
}

// The message, field for field as in the vendored schema (every required
// field, in the schema's order).

/// `foxglove.SceneUpdate`.
#[derive(Serialize)]
struct SceneUpdate {
    /// `foxglove.SceneEntityDeletion`s: none.
    deletions: Empty,
    entities: Vec<SceneEntity>,
}

/// `foxglove.SceneEntity`.
#[derive(Serialize)]
struct SceneEntity {
    timestamp: Time,
    frame_id: &'static str,
    id: &'static str,
    /// A `duration`; zero: until replaced.
    lifetime: Time,
    frame_locked: bool,
    metadata: Vec<KeyValuePair>,
    arrows: Empty,
    cubes: Empty,
    spheres: Empty,
    cylinders: Empty,
    lines: Vec<LinePrimitive>,
    triangles: Empty,
    texts: Vec<TextPrimitive>,
    models: Empty,
}

/// `time` (and `duration`, which is never negative here).
#[derive(Serialize, Clone, Copy)]
struct Time {
    sec: u64,
    nsec: u32,
}

/// `foxglove.KeyValuePair`.
#[derive(Serialize)]
struct KeyValuePair {
    key: &'static str,
    value: String,
}

fn kv(key: &'static str, value: String) -> KeyValuePair {
    KeyValuePair { key, value }
}

/// `foxglove.LinePrimitive`.
#[derive(Serialize)]
struct LinePrimitive {
    #[serde(rename = "type")]
    kind: u8,
    pose: Pose,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<Point3>,
    color: Color,
    colors: Vec<Color>,
    indices: Empty,
}

/// `foxglove.TextPrimitive`.
#[derive(Serialize)]
struct TextPrimitive {
    pose: Pose,
    billboard: bool,
    font_size: f64,
    scale_invariant: bool,
    color: Color,
    text: String,
}

/// `foxglove.Pose`.
#[derive(Serialize)]
struct Pose {
    position: Vector3,
    orientation: Quaternion,
}

/// `foxglove.Vector3`.
#[derive(Serialize)]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Serialize)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

/// `foxglove.Point3`.
#[derive(Serialize, Clone, Copy)]
struct Point3 {
    x: f64,
    y: f64,
    z: f64,
}

/// `foxglove.Color`.
#[derive(Serialize, Clone, Copy, PartialEq)]
struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}

/// An always-empty JSON array.
#[derive(Clone, Copy)]
struct Empty;

impl Serialize for Empty {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_seq(Some(0))?.end()
    }
}

impl Color {
    /// `c` with `alpha`, components rounded to four decimals: exact for 8-bit
    /// colours, and shorter (and faster to write) than full precision.
    fn new(c: Rgb, alpha: f64) -> Color {
        let q = |v: f64| {
            let v = if v.is_finite() {
                v.clamp(0.0, 1.0)
            } else {
                0.0
            };
            (v * 1e4).round() / 1e4
        };
        Color {
            r: q(c.r),
            g: q(c.g),
            b: q(c.b),
            a: q(alpha),
        }
    }
}

impl Pose {
    fn at(position: Point3) -> Pose {
        Pose {
            position: Vector3 {
                x: position.x,
                y: position.y,
                z: position.z,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        }
    }
}

impl SceneUpdate {
    /// About the serialised length in bytes (for the output buffer).
    fn size_hint(&self) -> usize {
        let mut n = 64;
        for e in &self.entities {
            n += 320 + 48 * e.metadata.len() + 240 * e.texts.len();
            for l in &e.lines {
                n += 240 + 60 * l.points.len() + 48 * l.colors.len();
            }
        }
        n
    }
}

struct Ctx {
    timestamp: Time,
    scale: f64,
}

fn finite(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

impl Ctx {
    fn point(&self, p: Point) -> Point3 {
        Point3 {
            x: finite(p.x * self.scale),
            y: finite(p.y * self.scale),
            z: 0.0,
        }
    }

    /// A `foxglove.LinePrimitive`; `thickness` in screen pixels.
    fn line(
        &self,
        kind: u8,
        points: &[Point],
        c: Rgb,
        alpha: f64,
        thickness: f64,
    ) -> LinePrimitive {
        LinePrimitive {
            kind,
            pose: Pose::at(Point3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            }),
            thickness,
            scale_invariant: true,
            points: points.iter().map(|p| self.point(*p)).collect(),
            color: Color::new(c, alpha),
            colors: Vec::new(),
            indices: Empty,
        }
    }

    /// A `foxglove.TextPrimitive` facing the camera; `size` in screen pixels.
    fn text(&self, at: Point, text: String, c: Rgb, size: f64) -> TextPrimitive {
        TextPrimitive {
            pose: Pose::at(self.point(at)),
            billboard: true,
            font_size: size,
            scale_invariant: true,
            color: Color::new(c, 1.0),
            text,
        }
    }

    /// A `foxglove.SceneEntity` with every array present.
    fn entity(
        &self,
        id: &'static str,
        lines: Vec<LinePrimitive>,
        texts: Vec<TextPrimitive>,
        metadata: Vec<KeyValuePair>,
    ) -> SceneEntity {
        SceneEntity {
            timestamp: self.timestamp,
            frame_id: FOXGLOVE_FRAME,
            id,
            lifetime: Time { sec: 0, nsec: 0 },
            frame_locked: false,
            metadata,
            arrows: Empty,
            cubes: Empty,
            spheres: Empty,
            cylinders: Empty,
            lines,
            triangles: Empty,
            texts,
            models: Empty,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn short(v: f64) -> String {
        let mut out = Vec::new();
        let mut ser = serde_json::Serializer::with_formatter(&mut out, ShortNumbers);
        v.serialize(&mut ser)
            .map_or_else(|e| e.to_string(), |()| String::from_utf8_lossy(&out).into())
    }

    #[test]
    fn short_numbers_read_back_exactly_and_match_serde_json() {
        let mut values = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.5,
            0.1,
            0.0001,
            0.9999,
            1e-4,
            300.0,
            -42.0,
            1e14,
            1e15,
            1e16,
            123.456,
            0.123456,
            2.5e-7,
            1e300,
            -1e-300,
            f64::MIN_POSITIVE,
        ];
        values.extend((0..=10_000).map(|k| k as f64 / 1e4));
        values.extend((-2000..2000).map(|k| k as f64 * 0.37));
        for c in [fixed::PART_STROKE, fixed::COM, fixed::TEXT, q_color(37.5)] {
            let c = Color::new(c, 0.2);
            values.extend([c.r, c.g, c.b, c.a]);
        }
        for v in values {
            let s = short(v);
            let back: f64 = s.parse().unwrap_or(f64::NAN);
            assert_eq!(back.to_bits(), v.to_bits(), "{v} written as {s}");
            let theirs = serde_json::to_string(&v).unwrap_or_default();
            let theirs_back: f64 = theirs.parse().unwrap_or(f64::NAN);
            assert_eq!(back.to_bits(), theirs_back.to_bits(), "{s} vs {theirs}");
            assert_eq!(s, theirs, "{v}");
        }
        assert_eq!(short(0.0), "0.0");
        assert_eq!(short(-3.0), "-3.0");
        assert_eq!(short(0.25), "0.25");
        assert_eq!(short(0.0001), "0.0001");
        assert_eq!(short(f64::NAN), "null");
    }

    #[test]
    fn the_fast_formatter_writes_the_bytes_serde_json_writes() {
        let shape = pushgrasp_shapes::builtin("l_bracket").expect("built-in part");
        let vertices: Vec<Point> = shape
            .vertices
            .iter()
            .map(|&[x, y]| Point::new(x, y))
            .collect();
        let params = pushgrasp_core::PlanParams {
            perturbations: 10,
            ..pushgrasp_core::PlanParams::default()
        };
        let com = shape.center_of_mass.map(|[x, y]| Point::new(x, y));
        let model = ObjectModel::build(&vertices, com, params).expect("valid part");
        let report = pushgrasp_core::plan(&model);
        let perturbations: Vec<_> = (0..5).map(|k| model.perturbation(k)).collect();
        for (report, scale) in [(Some(&report), 1.0), (Some(&report), 0.001), (None, 1.0)] {
            let fast = foxglove_scene_update_json(&model, report, &perturbations, 12345, scale);
            let scene = scene_update(&model, report, &perturbations, 12345, scale);
            let plain = serde_json::to_vec(&scene).expect("serialisable");
            assert!(fast == plain, "the fast formatter changed the bytes");
        }
    }
}
