//! The explanation picture: one approach on one shape, step by step.

use pushgrasp_core::mechanics::closure::JawTwoFeature;
use pushgrasp_core::mechanics::contact::{ContactFailure, ContactKind};
use pushgrasp_core::{Explanation, Part, Point, Vector};

use crate::color::{Rgb, fixed};
use crate::common::{diameter, face_normal, jaw_body, jaw_one_initial, rotated, unit};
use crate::legend::{scale_bar, swatch_line, swatch_rect, text_width};
use crate::plan::com_marker;
use crate::svg::{Bounds, SvgWriter, Value, View, decimals_for, num};

/// Options of [`explanation_svg`].
#[derive(Debug, Clone, PartialEq)]
pub struct ExplanationPicture {
    /// The title line (e.g. `l_bracket, grasp 8, nominal shape`).
    pub title: String,
    /// Picture width in pixels.
    pub width: f64,
    /// Include the text block with every number and condition below the drawing.
    pub details: bool,
    /// The part's length unit (`px`, `mm`, ...), printed after every length
    /// of the text block and on the scale bar.
    pub units: String,
}

impl Default for ExplanationPicture {
    fn default() -> Self {
        ExplanationPicture {
            title: "explanation".to_string(),
            width: 900.0,
            details: true,
            units: "px".to_string(),
        }
    }
}

const SIDE: f64 = 24.0;
const HEADER: f64 = 92.0;
const LINE: f64 = 17.0;

/// A world-space label to place in pixels once the view is known.
struct Label {
    at: Point,
    /// Offset in pixels (y down).
    dx: f64,
    dy: f64,
    text: String,
    colour: Rgb,
    id: Option<&'static str>,
}

/// The explanation picture of `explanation`, an evaluation on `part`, as SVG.
///
/// It draws whatever the evaluation reached, so it works for every verdict:
/// the part and its centre of mass; jaw 1's approach strip; jaw 1 at first
/// contact (`jaw1-initial`, dashed; at the start of the approach when it
/// misses); the friction cone at the contact about the jaw normal
/// (`friction-cone`) with the line to the centre of mass; then, once an edge
/// is chosen, the aligned edge (`aligned-edge`) and its line, the inverse
/// friction cone from the centre of mass to that line with `b1` and `b2`
/// (`inverse-cone`), the foot `g` of the centre of mass, the contact section
/// `S1` (`contact-section`), jaw 1 flush (`jaw1-flush`), an obstructing edge
/// (`obstruction`); then jaw 2 (`jaw2`) and its contact points
/// (`jaw2-contact`, filled when the feature passes). The verdict (`verdict`)
/// and reason (`reason`) head the picture; `details` adds a text block
/// (`details`, one `detail` or `condition` line each).
///
/// `part` must be the shape the explanation was computed on; features that
/// do not fit it (an edge index out of range) are left out rather than drawn
/// wrongly.
pub fn explanation_svg(
    part: &Part,
    explanation: &Explanation,
    options: &ExplanationPicture,
) -> String {
    let e = explanation;
    let vertices = part.vertices();
    let d_max = diameter(vertices);
    let sw = |f: f64| f * d_max;
    let jaw_t = 0.028 * d_max;
    let u = unit(e.approach_direction).unwrap_or_else(|| Vector::new(0.0, 1.0));
    let lateral = Vector::new(-u.y, u.x);
    let half = 0.5 * e.gripper_width;
    let com = e.center_of_mass;
    let lead = 0.2 * d_max;

    // Where jaw 1 is at first contact. An ambiguous contact has no contact
    // point but a travel (where several features touch at once); a miss has
    // neither, and the strip is drawn through the whole part.
    let contact = e.first_contact.as_ref().ok();
    let touch = match contact {
        Some(c) => Some(c.travel),
        None => strip_travel(vertices, e.approach_origin, u, half),
    };
    let travel_end = touch.unwrap_or_else(|| {
        let far = vertices
            .iter()
            .map(|v| (v - e.approach_origin).dot(&u))
            .fold(0.0f64, f64::max);
        far + 0.1 * d_max
    });
    let travel_start = touch.map_or(0.0, |t| t.min(0.0)) - lead;
    let start = e.approach_origin + u * travel_start;
    let end = e.approach_origin + u * travel_end;
    let strip = [
        start - lateral * half,
        end - lateral * half,
        end + lateral * half,
        start + lateral * half,
    ];
    let jaw_initial = jaw_one_initial(
        e.approach_origin,
        u,
        touch.unwrap_or(travel_start),
        e.gripper_width,
    )
    .map(|(a, b)| jaw_body(a, b, -u, jaw_t));

    // The friction cone at the contact, about the jaw normal u.
    let mu_angle = e.friction.max(0.0).atan();
    let cone = contact.map(|c| {
        let p = c.point;
        let length = ((com - p).norm() * 1.15).max(0.2 * d_max);
        let mut pts = vec![p];
        for i in 0..=16 {
            let a = -mu_angle + 2.0 * mu_angle * i as f64 / 16.0;
            pts.push(p + rotated(u, a) * length);
        }
        pts
    });

    // The aligned edge's frame, if the push got that far and it fits `part`.
    let push = e
        .push
        .as_ref()
        .and_then(|p| part.edges().get(p.aligned_edge).map(|edge| (p, *edge)));
    let mut bounds = Bounds::empty();
    bounds.include_all(vertices);
    bounds.include_all(&strip);
    bounds.include(com);
    if let Some(j) = &jaw_initial {
        bounds.include_all(j);
    }
    if let Some(c) = &cone {
        bounds.include_all(c);
    }
    let mut labels: Vec<Label> = Vec::new();
    let mut jaw_flush: Option<[Point; 4]> = None;
    let mut jaw_two: Option<[Point; 4]> = None;
    if let Some((p, edge)) = &push {
        let at = |x: f64| edge.start + edge.tangent * x;
        let (a, b) = p.jaw_one_flush;
        if let Some(n) = face_normal(a, b) {
            let body = jaw_body(a, b, -n, jaw_t);
            bounds.include_all(&body);
            jaw_flush = Some(body);
        }
        for x in [p.b1, p.b2, 0.0, p.edge_length, p.g] {
            bounds.include(at(x));
        }
    }
    if let Some(c) = &e.closure
        && let Some(n) = face_normal(c.jaw_two.0, c.jaw_two.1)
    {
        let body = jaw_body(c.jaw_two.0, c.jaw_two.1, n, jaw_t);
        bounds.include_all(&body);
        jaw_two = Some(body);
    }
    let world = bounds.padded(0.06 * d_max);

    let unit = match options.units.trim() {
        "" => "units",
        u => u,
    };
    let width = options.width.max(320.0);
    let view = View::fit(world, SIDE, HEADER, width - 2.0 * SIDE, 0.8 * width);
    let details = if options.details {
        detail_lines(e, unit)
    } else {
        Vec::new()
    };
    let legend_h = 46.0;
    let height = HEADER + view.height_px() + legend_h + LINE * details.len() as f64 + 14.0;
    let mut svg = SvgWriter::new(width, height);
    svg.decimals = decimals_for(d_max);

    svg.open_world(&view);
    let pts = svg.points(&strip);
    svg.leaf(
        "polygon",
        &[
            ("id", "jaw-strip".into()),
            ("points", pts.into()),
            ("fill", fixed::JAW_ONE.hex().into()),
            ("fill-opacity", "0.06".into()),
            ("stroke", fixed::JAW_ONE.hex().into()),
            ("stroke-opacity", "0.35".into()),
            ("stroke-width", sw(0.0018).into()),
            (
                "stroke-dasharray",
                format!("{} {}", num(sw(0.01), 3), num(sw(0.008), 3)).into(),
            ),
        ],
    );
    let pts = svg.points(vertices);
    svg.leaf(
        "polygon",
        &[
            ("id", "part".into()),
            ("class", "part".into()),
            ("points", pts.into()),
            ("fill", fixed::PART_FILL.hex().into()),
            ("stroke", fixed::PART_STROKE.hex().into()),
            ("stroke-width", sw(0.0045).into()),
        ],
    );
    svg.line(
        start,
        end,
        &[
            ("id", "approach-line".into()),
            ("stroke", fixed::MUTED.hex().into()),
            ("stroke-width", sw(0.003).into()),
            (
                "stroke-dasharray",
                format!("{} {}", num(sw(0.015), 3), num(sw(0.01), 3)).into(),
            ),
        ],
    );

    if let Some(cone) = &cone {
        let pts = svg.points(cone);
        svg.leaf_with_title(
            "polygon",
            &[
                ("id", "friction-cone".into()),
                ("points", pts.into()),
                ("fill", fixed::FRICTION_CONE.hex().into()),
                ("fill-opacity", "0.12".into()),
                ("stroke", fixed::FRICTION_CONE.hex().into()),
                ("stroke-opacity", "0.7".into()),
                ("stroke-width", sw(0.0022).into()),
            ],
            &format!(
                "friction cone at the contact about the jaw normal, half-angle atan(mu) = {:.1} deg",
                mu_angle.to_degrees()
            ),
        );
    }

    if let Some((p, edge)) = &push {
        let at = |x: f64| edge.start + edge.tangent * x;
        let n = edge.inward_normal;
        // The edge's line, far enough to hold b1 and b2.
        let lo = p.b1.min(p.b2).min(0.0).min(p.jaw_span.0) - 0.05 * d_max;
        let hi = p.b1.max(p.b2).max(p.edge_length).max(p.jaw_span.1) + 0.05 * d_max;
        let (l0, l1) = (at(lo), at(hi));
        svg.line(
            l0,
            l1,
            &[
                ("id", "edge-line".into()),
                ("stroke", fixed::ALIGNED_EDGE.hex().into()),
                ("stroke-width", sw(0.0022).into()),
                (
                    "stroke-dasharray",
                    format!("{} {}", num(sw(0.01), 3), num(sw(0.007), 3)).into(),
                ),
            ],
        );
        let cone_pts = [com, at(p.b1), at(p.b2)];
        let pts = svg.points(&cone_pts);
        svg.leaf_with_title(
            "polygon",
            &[
                ("id", "inverse-cone".into()),
                ("points", pts.into()),
                ("fill", fixed::INVERSE_CONE.hex().into()),
                ("fill-opacity", "0.13".into()),
                ("stroke", fixed::INVERSE_CONE.hex().into()),
                ("stroke-width", sw(0.0025).into()),
            ],
            &format!(
                "inverse friction cone from the centre of mass: b1 = {:.2} {unit}, b2 = {:.2} {unit}",
                p.b1, p.b2
            ),
        );
        let foot = at(p.g);
        svg.line(
            com,
            foot,
            &[
                ("id", "com-foot".into()),
                ("stroke", fixed::INVERSE_CONE.hex().into()),
                ("stroke-width", sw(0.002).into()),
                (
                    "stroke-dasharray",
                    format!("{} {}", num(sw(0.006), 3), num(sw(0.005), 3)).into(),
                ),
            ],
        );
        // S1, drawn just inside the edge so it shows beside jaw 1.
        let inset = n * (0.014 * d_max);
        let (s0, s1) = (
            at(p.contact_section.0) + inset,
            at(p.contact_section.1) + inset,
        );
        svg.leaf_with_title(
            "line",
            &[
                ("id", "contact-section".into()),
                ("x1", s0.x.into()),
                ("y1", s0.y.into()),
                ("x2", s1.x.into()),
                ("y2", s1.y.into()),
                ("stroke", fixed::CONTACT_SECTION.hex().into()),
                ("stroke-width", sw(0.009).into()),
                ("stroke-linecap", "butt".into()),
            ],
            &format!(
                "contact section S1 = [{:.2}, {:.2}] {unit}",
                p.contact_section.0, p.contact_section.1
            ),
        );
        for (x, name, id) in [(p.b1, "b1", "label-b1"), (p.b2, "b2", "label-b2")] {
            let q = at(x);
            let tick = n * (0.02 * d_max);
            svg.line(
                q - tick,
                q + tick,
                &[
                    ("class", "cone-bound".into()),
                    ("stroke", fixed::INVERSE_CONE.hex().into()),
                    ("stroke-width", sw(0.004).into()),
                ],
            );
            labels.push(Label {
                at: q - n * (0.05 * d_max),
                dx: 0.0,
                dy: 4.0,
                text: name.to_string(),
                colour: fixed::INVERSE_CONE,
                id: Some(id),
            });
        }
        labels.push(Label {
            at: foot - n * (0.05 * d_max),
            dx: 0.0,
            dy: 4.0,
            text: "g".to_string(),
            colour: fixed::INVERSE_CONE,
            id: Some("label-g"),
        });
        labels.push(Label {
            at: at(0.5 * (p.contact_section.0 + p.contact_section.1)) + n * (0.05 * d_max),
            dx: 0.0,
            dy: 4.0,
            text: "S1".to_string(),
            colour: fixed::CONTACT_SECTION,
            id: Some("label-s1"),
        });
    }

    if let Some(j) = &jaw_initial {
        let pts = svg.points(j);
        svg.leaf_with_title(
            "polygon",
            &[
                ("id", "jaw1-initial".into()),
                ("class", "jaw".into()),
                ("points", pts.into()),
                ("fill", fixed::JAW_ONE.hex().into()),
                ("fill-opacity", "0.18".into()),
                ("stroke", fixed::JAW_ONE.hex().into()),
                ("stroke-width", sw(0.003).into()),
                (
                    "stroke-dasharray",
                    format!("{} {}", num(sw(0.008), 3), num(sw(0.005), 3)).into(),
                ),
            ],
            match (contact, touch) {
                (Some(_), _) => "jaw 1 at first contact",
                (None, Some(_)) => "jaw 1 at first contact (several features at once)",
                (None, None) => "jaw 1 on its approach (no contact)",
            },
        );
    }
    if let Some(j) = &jaw_flush {
        let pts = svg.points(j);
        svg.leaf_with_title(
            "polygon",
            &[
                ("id", "jaw1-flush".into()),
                ("class", "jaw".into()),
                ("points", pts.into()),
                ("fill", fixed::JAW_ONE.hex().into()),
                ("fill-opacity", "0.85".into()),
                ("stroke", "#1b5e2a".into()),
                ("stroke-width", sw(0.002).into()),
            ],
            "jaw 1 flush on the aligned edge",
        );
    }
    if let Some(j) = &jaw_two {
        let pts = svg.points(j);
        svg.leaf_with_title(
            "polygon",
            &[
                ("id", "jaw2".into()),
                ("class", "jaw".into()),
                ("points", pts.into()),
                ("fill", fixed::JAW_TWO.hex().into()),
                ("fill-opacity", "0.85".into()),
                ("stroke", "#8f1d1d".into()),
                ("stroke-width", sw(0.002).into()),
            ],
            "jaw 2 at contact",
        );
    }
    // The aligned edge (and an obstructing edge) over the jaws, so the flush face stays visible.
    if let Some((p, edge)) = &push {
        let at = |x: f64| edge.start + edge.tangent * x;
        let (a0, a1) = (at(0.0), at(p.edge_length));
        svg.leaf_with_title(
            "line",
            &[
                ("id", "aligned-edge".into()),
                ("x1", a0.x.into()),
                ("y1", a0.y.into()),
                ("x2", a1.x.into()),
                ("y2", a1.y.into()),
                ("stroke", fixed::ALIGNED_EDGE.hex().into()),
                ("stroke-width", sw(0.011).into()),
            ],
            &format!("aligned edge {}", p.aligned_edge),
        );
        if let Some(by) = p.obstructed_by
            && let Some(o) = part.edges().get(by)
        {
            let o1 = o.start + o.tangent * o.length;
            svg.leaf_with_title(
                "line",
                &[
                    ("id", "obstruction".into()),
                    ("x1", o.start.x.into()),
                    ("y1", o.start.y.into()),
                    ("x2", o1.x.into()),
                    ("y2", o1.y.into()),
                    ("stroke", fixed::FAIL.hex().into()),
                    ("stroke-width", sw(0.011).into()),
                ],
                &format!("edge {by} obstructs the turning jaw (Z5)"),
            );
        }
    }
    if let Some(c) = contact {
        let p = c.point;
        svg.line(
            p,
            com,
            &[
                ("id", "contact-com-line".into()),
                ("stroke", fixed::TEXT.hex().into()),
                ("stroke-width", sw(0.0022).into()),
                (
                    "stroke-dasharray",
                    format!("{} {}", num(sw(0.006), 3), num(sw(0.005), 3)).into(),
                ),
            ],
        );
        svg.leaf_with_title(
            "circle",
            &[
                ("id", "first-contact".into()),
                ("cx", p.x.into()),
                ("cy", p.y.into()),
                ("r", sw(0.009).into()),
                ("fill", fixed::JAW_ONE.hex().into()),
                ("stroke", "#ffffff".into()),
                ("stroke-width", sw(0.002).into()),
            ],
            "jaw 1's first contact p",
        );
        // Inside the part, on the side of the push line away from the centre of mass.
        let side = if (com - p).dot(&lateral) > 0.0 {
            -1.0
        } else {
            1.0
        };
        labels.push(Label {
            at: p + u * (0.045 * d_max) + lateral * (side * 0.035 * d_max),
            dx: 0.0,
            dy: 4.0,
            text: "p".to_string(),
            colour: fixed::JAW_ONE,
            id: Some("label-p"),
        });
    }
    if let Some(c) = &e.closure {
        for (p, check) in c.contact_points.iter().zip(&c.checks) {
            let ok = check.passes();
            svg.leaf_with_title(
                "circle",
                &[
                    ("class", "jaw2-contact".into()),
                    ("cx", p.x.into()),
                    ("cy", p.y.into()),
                    ("r", sw(0.009).into()),
                    (
                        "fill",
                        if ok {
                            fixed::OK.hex()
                        } else {
                            "#ffffff".to_string()
                        }
                        .into(),
                    ),
                    ("stroke", fixed::JAW_TWO.hex().into()),
                    ("stroke-width", sw(0.003).into()),
                ],
                &format!(
                    "jaw 2 contact, condition {}: {}",
                    check.condition,
                    if ok { "passes" } else { "fails" }
                ),
            );
        }
    }
    com_marker(&mut svg, com, sw(0.013), sw(0.003));
    svg.close(); // world

    for l in &labels {
        let (x, y) = view.to_px(l.at);
        let mut attrs: Vec<(&str, Value)> = vec![
            ("class", "label".into()),
            ("text-anchor", "middle".into()),
            ("font-size", "13".into()),
            ("font-weight", "bold".into()),
            ("fill", l.colour.hex().into()),
            ("stroke", "#ffffff".into()),
            ("stroke-width", "3".into()),
            ("paint-order", "stroke".into()),
        ];
        if let Some(id) = l.id {
            attrs.insert(0, ("id", id.into()));
        }
        svg.text(x + l.dx, y + l.dy, &attrs, &l.text);
    }

    // Header: title, verdict, reason.
    svg.text(
        SIDE,
        28.0,
        &[
            ("id", "title".into()),
            ("font-size", "19".into()),
            ("font-weight", "bold".into()),
            ("fill", fixed::TEXT.hex().into()),
        ],
        &options.title,
    );
    let success = e.outcome.verdict.is_success();
    // The headline in words (`describe`), not the verdict's internal name.
    let verdict_text = if success {
        "SUCCEEDS: zero-slip push, then force closure".to_string()
    } else {
        format!("FAILS: {}", e.outcome.verdict.describe())
    };
    svg.text(
        SIDE,
        54.0,
        &[
            ("id", "verdict".into()),
            ("font-size", "16".into()),
            ("font-weight", "bold".into()),
            (
                "fill",
                if success { fixed::OK } else { fixed::FAIL }.hex().into(),
            ),
        ],
        &verdict_text,
    );
    svg.text(
        SIDE,
        75.0,
        &[
            ("id", "reason".into()),
            ("font-size", "13.5".into()),
            ("fill", fixed::TEXT.hex().into()),
        ],
        &e.reason,
    );

    scale_bar(
        &mut svg,
        width - SIDE,
        HEADER + 14.0,
        d_max,
        view.scale,
        unit,
    );

    // Legend row: an entry for each kind of element drawn.
    let y = HEADER + view.height_px() + 18.0;
    svg.open("g", &[("id", "legend".into())]);
    let mut x = SIDE;
    let first = if touch.is_some() {
        "jaw 1 at first contact"
    } else {
        "jaw 1 (misses)"
    };
    x = swatch_line(&mut svg, x, y, &fixed::JAW_ONE.hex(), 1.0, true, first) + 14.0;
    let rects = [
        (jaw_flush.is_some(), fixed::JAW_ONE, 0.85, "jaw 1 flush"),
        (jaw_two.is_some(), fixed::JAW_TWO, 0.85, "jaw 2"),
        (cone.is_some(), fixed::FRICTION_CONE, 0.25, "friction cone"),
        (
            push.is_some(),
            fixed::INVERSE_CONE,
            0.3,
            "inverse cone (b1, b2)",
        ),
    ];
    for (shown, colour, opacity, label) in rects {
        if shown {
            x = swatch_rect(&mut svg, x, y, &colour.hex(), opacity, label) + 14.0;
        }
    }
    if push.is_some() {
        x = swatch_line(
            &mut svg,
            x,
            y,
            &fixed::ALIGNED_EDGE.hex(),
            1.0,
            false,
            "aligned edge",
        ) + 14.0;
        if x + text_width("S1", 12.0) + 30.0 < width {
            swatch_line(
                &mut svg,
                x,
                y,
                &fixed::CONTACT_SECTION.hex(),
                1.0,
                false,
                "contact section S1",
            );
        }
    }
    svg.close();

    if !details.is_empty() {
        svg.open(
            "g",
            &[("id", "details".into()), ("font-size", "12.5".into())],
        );
        let mut y = HEADER + view.height_px() + legend_h + 4.0;
        for d in &details {
            let colour = match d.status {
                Some(true) => fixed::OK,
                Some(false) => fixed::FAIL,
                None => fixed::TEXT,
            };
            let class = if d.status.is_some() {
                "condition"
            } else {
                "detail"
            };
            svg.text(
                SIDE + 18.0 * f64::from(d.indent),
                y,
                &[("class", class.into()), ("fill", colour.hex().into())],
                &d.text,
            );
            y += LINE;
        }
        svg.close();
    }
    svg.finish()
}

/// The travel at which a jaw strip of half-width `half` moving along `u`
/// from `origin` first touches the closed outline `vertices` (the smallest
/// `s` of the outline inside the strip), or `None` if it misses.
fn strip_travel(vertices: &[Point], origin: Point, u: Vector, half: f64) -> Option<f64> {
    let l = Vector::new(-u.y, u.x);
    let project = |v: &Point| ((v - origin).dot(&u), (v - origin).dot(&l));
    let mut best: Option<f64> = None;
    let mut keep = |s: f64| {
        if s.is_finite() {
            best = Some(best.map_or(s, |b: f64| b.min(s)));
        }
    };
    let n = vertices.len();
    for i in 0..n {
        let (sa, la) = project(&vertices[i]);
        let (sb, lb) = project(&vertices[(i + 1) % n]);
        if la.abs() <= half {
            keep(sa);
        }
        for side in [-half, half] {
            if (la - side) * (lb - side) < 0.0 {
                keep(sa + (sb - sa) * (side - la) / (lb - la));
            }
        }
    }
    best
}

struct DetailLine {
    text: String,
    /// Indentation level (each level is 18 px).
    indent: u8,
    /// `Some(passed)` for a condition line.
    status: Option<bool>,
}

fn detail_lines(e: &Explanation, unit: &str) -> Vec<DetailLine> {
    let plain = |text: String| DetailLine {
        text,
        indent: 0,
        status: None,
    };
    let mut out = vec![plain(format!(
        "approach through ({:.2}, {:.2}) {unit} along ({:.3}, {:.3}); jaw width {:.2} {unit}; mu = {}; shape {:?}",
        e.approach_origin.x,
        e.approach_origin.y,
        e.approach_direction.x,
        e.approach_direction.y,
        e.gripper_width,
        e.friction,
        e.shape
    ))];
    out.push(plain(match &e.first_contact {
        Err(ContactFailure::Missed) => "1. first contact: none, jaw 1 misses the part".to_string(),
        Err(ContactFailure::Ambiguous { features }) => {
            format!("1. first contact: ambiguous, {features} features touch at once")
        }
        Ok(c) => {
            let kind = match c.kind {
                ContactKind::Vertex { vertex } => format!("vertex {vertex}"),
                ContactKind::JawEnd { edge, end } => format!("jaw end ({end:?}) on edge {edge}"),
                ContactKind::Flush { edge } => format!("edge {edge} flush"),
            };
            format!(
                "1. first contact: {kind} at p = ({:.2}, {:.2}) {unit}, travel {:.2} {unit}, jaw offset {:+.2} {unit}",
                c.point.x, c.point.y, c.travel, c.jaw_offset
            )
        }
    }));
    if let Some(p) = &e.push {
        out.push(plain(format!(
            "2. push: aligned edge {} (length {:.2} {unit}), contact angle {:+.2} deg; d = {:.2} {unit}, g = {:.2} {unit}, r = {:.2} {unit}",
            p.aligned_edge, p.edge_length, p.contact_angle_deg, p.d, p.g, p.r
        )));
        out.push(DetailLine {
            indent: 1,
            ..plain(format!(
            "b1 = {:.2} {unit}, b2 = {:.2} {unit}, g + r tan(phi) = {:.2} {unit}; jaw span [{:.2}, {:.2}] {unit}, S1 = [{:.2}, {:.2}] {unit}",
            p.b1,
            p.b2,
            p.rotation_bound,
            p.jaw_span.0,
            p.jaw_span.1,
            p.contact_section.0,
            p.contact_section.1
        ))
        });
        for c in &p.conditions {
            out.push(DetailLine {
                text: format!(
                    "{} {}: {} ({})",
                    c.id,
                    if c.passed { "pass" } else { "FAIL" },
                    c.name,
                    c.detail.describe(unit)
                ),
                indent: 1,
                status: Some(c.passed),
            });
        }
    } else if let Some(f) = &e.push_failure {
        out.push(plain(format!("2. push: {f:?}")));
    }
    if let Some(c) = &e.closure {
        out.push(plain(format!(
            "3. jaw 2: opening {:.2} {unit}, {} contact feature(s)",
            c.opening,
            c.checks.len()
        )));
        for check in &c.checks {
            let feature = match check.feature {
                JawTwoFeature::Vertex { vertex, x } => {
                    format!("vertex {vertex} at x = {x:.2} {unit}")
                }
                JawTwoFeature::JawEnd { edge, x } => {
                    format!("jaw end on edge {edge} at x = {x:.2} {unit}")
                }
                JawTwoFeature::Flush { edge, lo, hi } => {
                    format!("edge {edge} flush over [{lo:.2}, {hi:.2}] {unit}")
                }
            };
            out.push(DetailLine {
                text: format!(
                    "{feature}: condition {}, cone angle {:.1} deg, in cone {}, opposite S1 {}",
                    check.condition,
                    check.cone_angle.to_degrees(),
                    yes(check.in_friction_cone),
                    yes(check.opposite_contact_section)
                ),
                indent: 1,
                status: Some(check.passes()),
            });
        }
    }
    out
}

fn yes(b: bool) -> &'static str {
    if b { "yes" } else { "no" }
}
