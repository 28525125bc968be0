//! The plan picture: the part, its uncertainty, every candidate scaled by Q, and g*.

use pushgrasp_core::{ObjectModel, PlanReport, Point, Vector};

use crate::color::{fixed, q_color};
use crate::common::{approach_segment, diameter, face_normal, gstar_explanation, jaw_body, unit};
use crate::legend::{q_colour_bar, scale_bar, swatch_line, swatch_rect, text_width};
use crate::svg::{Bounds, SvgWriter, View, decimals_for, num};

/// Options of [`plan_svg`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlanPicture {
    /// Shown in the title (usually the shape's name).
    pub title: String,
    /// Picture width in pixels; the height follows from the part's shape.
    pub width: f64,
    /// At most how many of the run's perturbations (`k = 0..count`, capped
    /// at the run's `N`) to overlay as faint outlines.
    pub perturbations: usize,
    /// Draw one-sigma circles at the vertices (as in the paper's Fig. 1).
    pub vertex_sigma: bool,
    /// Length of the approach line of a grasp with `Q = Q*`, as a fraction of `D_max`.
    pub max_line_fraction: f64,
    /// The part's length unit (`px`, `mm`, ...), printed after every length
    /// and on the scale bar.
    pub units: String,
}

impl Default for PlanPicture {
    fn default() -> Self {
        PlanPicture {
            title: "part".to_string(),
            width: 900.0,
            perturbations: 50,
            vertex_sigma: true,
            max_line_fraction: 0.25,
            units: "px".to_string(),
        }
    }
}

const HEADER: f64 = 74.0;
const FOOTER: f64 = 96.0;
const SIDE: f64 = 24.0;

/// The plan picture of `report` (a run on `model`) as an SVG document.
///
/// It shows the nominal part `S_0` (filled), up to `options.perturbations` of the run's
/// perturbations as faint outlines, the nominal centre of mass with its
/// one-sigma circle (and optional one-sigma circles at the vertices), one
/// approach line per candidate (from the contact point outward, length
/// `Q / Q* * max_line_fraction * D_max`, coloured by `Q`; a short grey tick
/// for `Q = 0`), and `g*` with both jaws where [`pushgrasp_core::explain`]
/// puts them on the nominal shape, labelled with `Q*`.
///
/// Element ids and classes (stable, for tests and styling): `part-fill`,
/// `part`, `perturbations` (group) with one `perturbation` per outline,
/// `vertex-sigma`, `com-sigma`, `com`, `approaches` (group) with one
/// `approach` per candidate (`data-index`, `data-q`), `gstar` (group),
/// `gstar-approach`, `gstar-jaw1`, `gstar-jaw2`, `gstar-contact`,
/// `gstar-label`, `title`, `subtitle`, `legend`.
///
/// World coordinates are y-up; they are drawn inside a group whose transform
/// flips them into the y-down SVG frame (see `svg::View`).
pub fn plan_svg(model: &ObjectModel, report: &PlanReport, options: &PlanPicture) -> String {
    let nominal = model.nominal.vertices();
    let d_max = diameter(nominal);
    let max_len = options.max_line_fraction.max(0.0) * d_max;
    let tick = 0.012 * d_max;
    let jaw_t = 0.028 * d_max;
    let grasps = model.candidates.grasps();
    let q_of = |i: usize| report.grasps.get(i).map_or(0.0, |g| g.q);
    let q_star = report.q_star;

    // Only perturbations the run folded in: the legend says "k of N".
    let drawn = (options.perturbations as u64).min(report.perturbations);
    let perturbations: Vec<Vec<Point>> =
        (0..drawn).map(|k| model.perturbation(k).vertices).collect();
    let segments: Vec<(Point, Point)> = grasps
        .iter()
        .map(|g| approach_segment(g.point, g.direction, q_of(g.index), q_star, max_len, tick))
        .collect();
    let gstar = gstar_explanation(model, report);

    // Jaws of g* (world polygons).
    let mut jaw_one: Option<[Point; 4]> = None;
    let mut jaw_two: Option<[Point; 4]> = None;
    let mut contacts: Vec<(Point, bool)> = Vec::new();
    if let Some((_, e)) = &gstar {
        if let Some(push) = &e.push {
            let (a, b) = push.jaw_one_flush;
            if let Some(n) = face_normal(a, b) {
                jaw_one = Some(jaw_body(a, b, -n, jaw_t));
            }
        } else if let Ok(c) = &e.first_contact
            && let Some((a, b)) = crate::common::jaw_one_initial(
                e.approach_origin,
                e.approach_direction,
                c.travel,
                e.gripper_width,
            )
            && let Some(u) = unit(e.approach_direction)
        {
            jaw_one = Some(jaw_body(a, b, -u, jaw_t));
        }
        if let Some(c) = &e.closure {
            let (a, b) = c.jaw_two;
            if let Some(n) = face_normal(a, b) {
                jaw_two = Some(jaw_body(a, b, n, jaw_t));
            }
            for (p, check) in c.contact_points.iter().zip(&c.checks) {
                contacts.push((*p, check.passes()));
            }
        }
    }

    let mut bounds = Bounds::empty();
    bounds.include_all(nominal);
    for p in &perturbations {
        bounds.include_all(p);
    }
    bounds.include_circle(model.center_of_mass, model.uncertainty.sigma_com);
    for (a, b) in &segments {
        bounds.include(*a);
        bounds.include(*b);
    }
    for jaw in jaw_one.iter().chain(jaw_two.iter()) {
        bounds.include_all(jaw);
    }
    let world = bounds.padded(0.05 * d_max);
    let width = options.width.max(200.0);
    // When g* fails on the nominal shape (possible: Q is over perturbations), say so.
    let note = gstar
        .as_ref()
        .filter(|(_, e)| !e.outcome.verdict.is_success())
        .map(|(_, e)| format!("g* on the nominal shape itself: {}", e.reason));
    let header = HEADER + if note.is_some() { 20.0 } else { 0.0 };
    let fit = |world: Bounds| View::fit(world, SIDE, header, width - 2.0 * SIDE, 0.9 * width);
    let mut view = fit(world);

    // The g* label: beyond the outer end of its approach line, with the
    // world box grown until the label (measured in pixels) fits too.
    let label = gstar.as_ref().and_then(|(best, _)| {
        let g = grasps.get(*best)?;
        let (_, end) = segments.get(*best)?;
        let out = unit(-g.direction)?;
        Some(GstarLabel::new(
            *end + out * (0.035 * d_max),
            out,
            format!("g* = {best}, Q* = {q_star:.1}%"),
        ))
    });
    if let Some(l) = &label {
        let mut grown = world;
        for _ in 0..3 {
            for corner in l.world_corners(view.scale) {
                grown.include(corner);
            }
            let grown_padded = grown.padded(0.02 * d_max);
            view = fit(grown_padded);
        }
    }
    let height = header + view.height_px() + FOOTER;
    let px_per_unit = view.scale;
    let unit = if options.units.trim().is_empty() {
        "units"
    } else {
        options.units.trim()
    };
    let mut svg = SvgWriter::new(width, height);
    svg.decimals = decimals_for(d_max);
    let sw = |f: f64| f * d_max;

    svg.open_world(&view);
    // The part's fill first, then the perturbations over it, then its outline on top.
    let part_points = svg.points(nominal);
    svg.leaf(
        "polygon",
        &[
            ("id", "part-fill".into()),
            ("points", part_points.clone().into()),
            ("fill", fixed::PART_FILL.hex().into()),
            ("stroke", "none".into()),
        ],
    );
    svg.open(
        "g",
        &[
            ("id", "perturbations".into()),
            ("fill", "none".into()),
            ("stroke", fixed::PERTURBATION.hex().into()),
            ("stroke-opacity", "0.2".into()),
            ("stroke-width", sw(0.0022).into()),
        ],
    );
    for (k, p) in perturbations.iter().enumerate() {
        let pts = svg.points(p);
        svg.leaf(
            "polygon",
            &[
                ("class", "perturbation".into()),
                ("data-k", k.to_string().into()),
                ("points", pts.into()),
            ],
        );
    }
    svg.close();
    svg.leaf(
        "polygon",
        &[
            ("id", "part".into()),
            ("class", "part".into()),
            ("points", part_points.into()),
            ("fill", "none".into()),
            ("stroke", fixed::PART_STROKE.hex().into()),
            ("stroke-width", sw(0.0045).into()),
        ],
    );
    if options.vertex_sigma && model.uncertainty.sigma_vertex > 0.0 {
        svg.open(
            "g",
            &[
                ("id", "vertex-sigmas".into()),
                ("fill", "none".into()),
                ("stroke", fixed::PERTURBATION.hex().into()),
                ("stroke-opacity", "0.55".into()),
                ("stroke-width", sw(0.0018).into()),
            ],
        );
        for v in nominal {
            svg.leaf(
                "circle",
                &[
                    ("class", "vertex-sigma".into()),
                    ("cx", v.x.into()),
                    ("cy", v.y.into()),
                    ("r", model.uncertainty.sigma_vertex.into()),
                ],
            );
        }
        svg.close();
    }
    let com = model.center_of_mass;
    svg.leaf_with_title(
        "circle",
        &[
            ("id", "com-sigma".into()),
            ("cx", com.x.into()),
            ("cy", com.y.into()),
            ("r", model.uncertainty.sigma_com.into()),
            ("fill", fixed::COM.hex().into()),
            ("fill-opacity", "0.08".into()),
            ("stroke", fixed::COM.hex().into()),
            ("stroke-width", sw(0.0025).into()),
            (
                "stroke-dasharray",
                format!("{} {}", num(sw(0.012), 3), num(sw(0.008), 3)).into(),
            ),
        ],
        &format!(
            "centre of mass one-sigma circle (sigma = {} {unit})",
            num(model.uncertainty.sigma_com, 3)
        ),
    );
    com_marker(&mut svg, com, sw(0.013), sw(0.003));

    // Approach lines, lowest Q first so the best are drawn on top.
    let mut order: Vec<usize> = (0..grasps.len()).collect();
    order.sort_by(|&a, &b| q_of(a).total_cmp(&q_of(b)).then(a.cmp(&b)));
    svg.open(
        "g",
        &[
            ("id", "approaches".into()),
            ("stroke-width", sw(0.0065).into()),
        ],
    );
    for i in order {
        let (g, (a, b)) = (&grasps[i], segments[i]);
        let q = q_of(g.index);
        let colour = if q > 0.0 {
            q_color(q).hex()
        } else {
            "#8b95a1".to_string()
        };
        svg.leaf_with_title(
            "line",
            &[
                ("class", "approach".into()),
                ("data-index", g.index.to_string().into()),
                ("data-q", num(q, 2).into()),
                ("x1", a.x.into()),
                ("y1", a.y.into()),
                ("x2", b.x.into()),
                ("y2", b.y.into()),
                ("stroke", colour.into()),
            ],
            &format!(
                "grasp {}: Q = {:.1}% at ({:.1}, {:.1}), edge {}, approach {:+.1} deg",
                g.index,
                q,
                g.point.x,
                g.point.y,
                g.edge,
                g.approach_angle.to_degrees()
            ),
        );
    }
    svg.close();

    // g*: its approach line emphasised, both jaws, jaw-2 contacts.
    if let Some((best, _)) = &gstar
        && let Some(&(a, b)) = segments.get(*best)
    {
        svg.open("g", &[("id", "gstar".into())]);
        svg.line(
            a,
            b,
            &[
                ("class", "gstar-approach-halo".into()),
                ("stroke", "#ffffff".into()),
                ("stroke-width", sw(0.02).into()),
            ],
        );
        svg.line(
            a,
            b,
            &[
                ("id", "gstar-approach".into()),
                ("stroke", fixed::TEXT.hex().into()),
                ("stroke-width", sw(0.011).into()),
            ],
        );
        if let Some(jaw) = jaw_one {
            let pts = svg.points(&jaw);
            svg.leaf_with_title(
                "polygon",
                &[
                    ("id", "gstar-jaw1".into()),
                    ("class", "jaw".into()),
                    ("points", pts.into()),
                    ("fill", fixed::JAW_ONE.hex().into()),
                    ("fill-opacity", "0.85".into()),
                    ("stroke", "#1b5e2a".into()),
                    ("stroke-width", sw(0.002).into()),
                ],
                "g*: jaw 1 (flush on the aligned edge after the push)",
            );
        }
        if let Some(jaw) = jaw_two {
            let pts = svg.points(&jaw);
            svg.leaf_with_title(
                "polygon",
                &[
                    ("id", "gstar-jaw2".into()),
                    ("class", "jaw".into()),
                    ("points", pts.into()),
                    ("fill", fixed::JAW_TWO.hex().into()),
                    ("fill-opacity", "0.85".into()),
                    ("stroke", "#8f1d1d".into()),
                    ("stroke-width", sw(0.002).into()),
                ],
                "g*: jaw 2 at contact",
            );
        }
        for (p, ok) in &contacts {
            svg.leaf(
                "circle",
                &[
                    ("class", "gstar-contact".into()),
                    ("cx", p.x.into()),
                    ("cy", p.y.into()),
                    ("r", sw(0.008).into()),
                    (
                        "fill",
                        if *ok {
                            fixed::OK.hex()
                        } else {
                            "#ffffff".to_string()
                        }
                        .into(),
                    ),
                    ("stroke", fixed::JAW_TWO.hex().into()),
                    ("stroke-width", sw(0.0025).into()),
                ],
            );
        }
        svg.close();
    }
    svg.close(); // world

    if let Some(l) = &label {
        let (x, y) = view.to_px(l.at);
        svg.text(
            x,
            y + l.dy,
            &[
                ("id", "gstar-label".into()),
                ("font-size", num(LABEL_FONT, 1).into()),
                ("font-weight", "bold".into()),
                ("text-anchor", l.anchor.into()),
                ("fill", fixed::TEXT.hex().into()),
                ("stroke", "#ffffff".into()),
                ("stroke-width", "3".into()),
                ("paint-order", "stroke".into()),
            ],
            &l.text,
        );
    }

    // Title and subtitle.
    svg.text(
        SIDE,
        30.0,
        &[
            ("id", "title".into()),
            ("font-size", "20".into()),
            ("font-weight", "bold".into()),
            ("fill", fixed::TEXT.hex().into()),
        ],
        &format!("{}: push-grasp plan", options.title),
    );
    let best_text = match (report.best, report.best.and_then(|b| report.grasps.get(b))) {
        (Some(b), Some(g)) => format!(
            "Q* = {:.1}% (95% CI {:.1}-{:.1}) at g* = {b}",
            q_star, g.ci95.0, g.ci95.1
        ),
        _ => "no candidate grasp".to_string(),
    };
    svg.text(
        SIDE,
        54.0,
        &[
            ("id", "subtitle".into()),
            ("font-size", "13.5".into()),
            ("fill", fixed::MUTED.hex().into()),
        ],
        &format!(
            "|G| = {} candidates, N = {} perturbations, mu = {}, jaw width {} {unit}   |   {best_text}",
            grasps.len(),
            report.perturbations,
            model.push.friction,
            num(model.gripper_width, 1),
        ),
    );

    if let Some(note) = &note {
        svg.text(
            SIDE,
            76.0,
            &[
                ("id", "gstar-note".into()),
                ("font-size", "13.5".into()),
                ("fill", fixed::FAIL.hex().into()),
            ],
            note,
        );
    }

    // Legend: Q colour bar and the key.
    let top = header + view.height_px() + 14.0;
    svg.open("g", &[("id", "legend".into()), ("font-size", "12".into())]);
    q_colour_bar(&mut svg, SIDE, top, 240.0, Some(q_star));
    let mut x = SIDE + 300.0;
    let row1 = top + 10.0;
    let row2 = top + 34.0;
    if jaw_one.is_some() {
        let flush = gstar.as_ref().is_some_and(|(_, e)| e.push.is_some());
        let label = if flush {
            "jaw 1 (g*, flush)"
        } else {
            "jaw 1 (g*, first contact)"
        };
        x = swatch_rect(&mut svg, x, row1, &fixed::JAW_ONE.hex(), 0.85, label) + 16.0;
    }
    if jaw_two.is_some() {
        swatch_rect(&mut svg, x, row1, &fixed::JAW_TWO.hex(), 0.85, "jaw 2 (g*)");
    }
    let mut x2 = SIDE + 300.0;
    x2 = swatch_line(
        &mut svg,
        x2,
        row2,
        &fixed::PERTURBATION.hex(),
        0.6,
        false,
        &format!(
            "{} of {} perturbations",
            perturbations.len(),
            report.perturbations
        ),
    );
    swatch_line(
        &mut svg,
        x2 + 16.0,
        row2,
        &fixed::COM.hex(),
        1.0,
        true,
        &format!(
            "centre of mass, 1 sigma = {} {unit}",
            num(model.uncertainty.sigma_com, 1)
        ),
    );
    if !contacts.is_empty() {
        // The jaw-2 contact dots of g*, as drawn on the part.
        let mut cx = SIDE + 300.0 + 1.0;
        let row3 = top + 54.0;
        for (ok, label) in [
            (true, "jaw-2 contact, check passes"),
            (false, "jaw-2 contact, fails"),
        ] {
            svg.leaf(
                "circle",
                &[
                    ("class", "legend-contact".into()),
                    ("cx", num(cx + 5.0, 2).into()),
                    ("cy", num(row3 - 1.0, 2).into()),
                    ("r", "4.5".into()),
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
                    ("stroke-width", "1.5".into()),
                ],
            );
            cx += 14.0 + text_width(label, 12.0) + 18.0;
            svg.text(
                cx - text_width(label, 12.0) - 18.0,
                row3 + 3.0,
                &[("fill", fixed::TEXT.hex().into())],
                label,
            );
        }
    }
    svg.text(
        SIDE,
        top + 74.0,
        &[("fill", fixed::MUTED.hex().into()), ("font-size", "11".into())],
        &format!(
            "line length = Q / Q* x {} D_max, from the contact point against the approach direction; vertex 1 sigma = {} {unit}; {} picture px per {unit}",
            num(options.max_line_fraction, 2),
            num(model.uncertainty.sigma_vertex, 2),
            num(px_per_unit, 3)
        ),
    );
    scale_bar(&mut svg, width - SIDE, top + 10.0, d_max, px_per_unit, unit);
    svg.close();
    svg.finish()
}

const LABEL_FONT: f64 = 14.0;

/// Where the g* label goes: a world anchor point and its text alignment.
struct GstarLabel {
    at: Point,
    anchor: &'static str,
    /// Baseline offset in pixels (y down).
    dy: f64,
    text: String,
}

impl GstarLabel {
    fn new(at: Point, out: Vector, text: String) -> GstarLabel {
        let anchor = if out.x > 0.35 {
            "start"
        } else if out.x < -0.35 {
            "end"
        } else {
            "middle"
        };
        // World "up" (out.y > 0) is up on the page.
        let dy = if out.y > 0.35 {
            -3.0
        } else if out.y < -0.35 {
            LABEL_FONT
        } else {
            0.35 * LABEL_FONT
        };
        GstarLabel {
            at,
            anchor,
            dy,
            text,
        }
    }

    /// The label's box corners in world units at `scale` pixels per unit.
    fn world_corners(&self, scale: f64) -> [Point; 2] {
        let w = (text_width(&self.text, LABEL_FONT) * 1.1 + 6.0) / scale;
        let h = (LABEL_FONT + 4.0) / scale;
        let (x0, x1) = match self.anchor {
            "start" => (self.at.x, self.at.x + w),
            "end" => (self.at.x - w, self.at.x),
            _ => (self.at.x - 0.5 * w, self.at.x + 0.5 * w),
        };
        // dy > 0 moves the baseline down the page: the text then hangs below the anchor.
        let (y_top, y_bottom) = if self.dy >= LABEL_FONT {
            (self.at.y, self.at.y - h)
        } else if self.dy < 0.0 {
            (self.at.y + h, self.at.y)
        } else {
            (self.at.y + 0.5 * h, self.at.y - 0.5 * h)
        };
        [Point::new(x0, y_bottom), Point::new(x1, y_top)]
    }
}

/// A centre-of-mass marker: a circle quartered black and white, with `id="com"`.
pub(crate) fn com_marker(svg: &mut SvgWriter, c: Point, r: f64, stroke: f64) {
    svg.open("g", &[("id", "com".into())]);
    svg.text_element("title", &[], "centre of mass");
    svg.leaf(
        "circle",
        &[
            ("cx", c.x.into()),
            ("cy", c.y.into()),
            ("r", r.into()),
            ("fill", "#ffffff".into()),
            ("stroke", "#000000".into()),
            ("stroke-width", stroke.into()),
        ],
    );
    let d = |x0: f64, y0: f64, x1: f64, y1: f64| {
        format!(
            "M{} {} L{} {} A{} {} 0 0 0 {} {} Z",
            num(c.x, 4),
            num(c.y, 4),
            num(x0, 4),
            num(y0, 4),
            num(r, 4),
            num(r, 4),
            num(x1, 4),
            num(y1, 4)
        )
    };
    // Two opposite black quarters (the usual centre-of-gravity symbol).
    for path in [d(c.x + r, c.y, c.x, c.y - r), d(c.x - r, c.y, c.x, c.y + r)] {
        svg.leaf("path", &[("d", path.into()), ("fill", "#000000".into())]);
    }
    svg.close();
}
