//! Jaw 2 and the two conservative force-closure conditions.
//!
//! After the zero-slip push, jaw 1 lies flush on the aligned edge `e`. Jaw 2
//! has the same width, sits directly opposite jaw 1 and closes along `-n`
//! (towards jaw 1). In `e`'s frame (`x` along `e`, `y` into the part), it
//! first touches the part at the greatest height `y*` of the part inside jaw
//! 1's span `[lo, hi]`. Force closure is predicted when any jaw-2 contact
//! feature passes one of:
//!
//! 1. **Edge in the friction cone**: jaw 2 touches an edge (with an end, or
//!    lying flush on it) whose inward normal is within `atan(mu)` of the closing
//!    direction, and some jaw-2 contact point lies opposite jaw 1's contact
//!    section `S1` (the "opposite" clause makes the condition sufficient).
//! 2. **Convex vertex opposite the contact section**: jaw 2 touches a vertex
//!    whose `x` lies in `S1`; the squeeze line is then the common jaw normal,
//!    inside both friction cones.
//!
//! All configurations that align the same edge of the same shape share one
//! [`EdgeFrame`]: the shape is transformed into the edge's frame once, and each
//! configuration only scans its span.

use super::index::EdgeIndex;
use super::part::Part;
use super::push::PushGeometry;
use crate::geometry::Point;

/// A part seen from one of its edges: every vertex in that edge's frame.
#[derive(Debug, Clone)]
pub struct EdgeFrame {
    edge: usize,
    origin: Point,
    tangent: crate::geometry::Vector,
    normal: crate::geometry::Vector,
    xy: Vec<(f64, f64)>,
    /// Per edge `f`: the height component of its inward normal in this frame.
    normal_y: Vec<f64>,
}

impl EdgeFrame {
    /// Transforms `part` into the frame of its edge `edge`.
    pub fn new(part: &Part, edge: usize) -> EdgeFrame {
        let e = part.edges()[edge];
        let mut frame = EdgeFrame {
            edge,
            origin: e.start,
            tangent: e.tangent,
            normal: e.inward_normal,
            xy: Vec::with_capacity(part.len()),
            normal_y: Vec::with_capacity(part.len()),
        };
        frame.fill(part);
        frame
    }

    /// Makes this frame the frame of `part`'s edge `edge`, reusing its buffers.
    pub fn rebuild(&mut self, part: &Part, edge: usize) {
        let e = part.edges()[edge];
        self.edge = edge;
        self.origin = e.start;
        self.tangent = e.tangent;
        self.normal = e.inward_normal;
        self.fill(part);
    }

    fn fill(&mut self, part: &Part) {
        let (origin, tangent, normal) = (self.origin, self.tangent, self.normal);
        self.xy.clear();
        self.xy.extend(part.vertices().iter().map(|v| {
            let w = v - origin;
            (w.dot(&tangent), w.dot(&normal))
        }));
        self.normal_y.clear();
        self.normal_y
            .extend(part.edges().iter().map(|f| f.inward_normal.dot(&normal)));
    }

    /// The edge this frame belongs to.
    pub fn edge(&self) -> usize {
        self.edge
    }

    /// A frame point back in world coordinates.
    pub fn to_world(&self, x: f64, y: f64) -> Point {
        self.origin + self.tangent * x + self.normal * y
    }
}

/// One feature that jaw 2 touches.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum JawTwoFeature {
    /// A vertex of the part (necessarily convex: it is the top of the strip).
    Vertex { vertex: usize, x: f64 },
    /// An end of jaw 2 on the interior of an edge.
    JawEnd { edge: usize, x: f64 },
    /// An edge lying flush under jaw 2, over `[lo, hi]`.
    Flush { edge: usize, lo: f64, hi: f64 },
}

/// The evaluation of one jaw-2 feature against the closure conditions.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct FeatureCheck {
    pub feature: JawTwoFeature,
    /// Condition 1 or 2 of the paper, as it applies to this feature.
    pub condition: u8,
    /// Angle between the touched edge's inward normal and the closing direction
    /// (condition 1 only; 0 for a vertex).
    pub cone_angle: f64,
    /// Whether the angle is within the friction cone (always true for a vertex).
    pub in_friction_cone: bool,
    /// Whether the contact lies opposite jaw 1's contact section.
    pub opposite_contact_section: bool,
}

impl FeatureCheck {
    /// Whether this feature closes the grasp.
    pub fn passes(&self) -> bool {
        self.in_friction_cone && self.opposite_contact_section
    }
}

/// What jaw 2 touches, with each feature checked.
#[derive(Debug, Clone, PartialEq)]
pub struct JawTwoContact {
    /// Height of jaw 2 above jaw 1 at contact (the part's thickness there).
    pub height: f64,
    pub checks: Vec<FeatureCheck>,
}

/// Why jaw 2 does not complete force closure.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ClosureFailure {
    /// Nothing of the part stands between the jaws (degenerate).
    NothingBetweenJaws,
    /// Jaw 2 touches, but no contact satisfies either condition.
    NotClosed,
}

/// Closes jaw 2 on `frame`'s part for the push `push` and checks each contact.
pub fn close_jaw_two(
    frame: &EdgeFrame,
    part: &Part,
    push: &PushGeometry,
    friction: f64,
    tolerance: f64,
) -> JawTwoContact {
    let (lo, hi) = push.jaw_span;
    let xy = &frame.xy;
    let n = xy.len();
    // Pass 1: the top of the part inside the strip.
    let mut top = f64::NEG_INFINITY;
    for i in 0..n {
        let (a, b) = (xy[i], xy[if i + 1 == n { 0 } else { i + 1 }]);
        if a.0 >= lo && a.0 <= hi {
            top = top.max(a.1);
        }
        for side in [lo, hi] {
            if (a.0 - side) * (b.0 - side) < 0.0 {
                top = top.max(height_at(a, b, side));
            }
        }
    }
    // Pass 2: every feature within the tolerance of the top, checked.
    let limit = top - tolerance;
    let cos_cone = 1.0 / (1.0 + friction * friction).sqrt();
    let (s1_lo, s1_hi) = push.contact_section;
    // Inclusive with a tolerance: jaw 2's end straight above jaw 1's end is opposite.
    let opposite = |x: f64| s1_lo - tolerance <= x && x <= s1_hi + tolerance;
    let mut checks = Vec::new();
    let mut on_edges: Vec<(usize, f64)> = Vec::new();
    for i in 0..n {
        let j = if i + 1 == n { 0 } else { i + 1 };
        let (a, b) = (xy[i], xy[j]);
        if a.0 >= lo && a.0 <= hi && a.1 >= limit {
            checks.push(FeatureCheck {
                feature: JawTwoFeature::Vertex { vertex: i, x: a.0 },
                condition: 2,
                cone_angle: 0.0,
                in_friction_cone: true,
                opposite_contact_section: opposite(a.0),
            });
            on_edges.push((part.edge_before(i), a.0));
            on_edges.push((i, a.0));
        }
        for side in [lo, hi] {
            if (a.0 - side) * (b.0 - side) < 0.0 && height_at(a, b, side) >= limit {
                // The closing direction is -n; the edge's inward normal must be within the cone.
                let along = -frame.normal_y[i];
                checks.push(FeatureCheck {
                    feature: JawTwoFeature::JawEnd { edge: i, x: side },
                    condition: 1,
                    cone_angle: along.clamp(-1.0, 1.0).acos(),
                    in_friction_cone: along >= cos_cone,
                    opposite_contact_section: opposite(side),
                });
                on_edges.push((i, side));
            }
        }
    }
    // Two touching points on one edge: that edge lies flush under jaw 2.
    on_edges.sort_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
    for pair in on_edges.windows(2) {
        let ((e1, x1), (e2, x2)) = (pair[0], pair[1]);
        if e1 == e2 && x2 > x1 {
            let along = -frame.normal_y[e1];
            checks.push(FeatureCheck {
                feature: JawTwoFeature::Flush {
                    edge: e1,
                    lo: x1,
                    hi: x2,
                },
                condition: 1,
                cone_angle: along.clamp(-1.0, 1.0).acos(),
                in_friction_cone: along >= cos_cone,
                opposite_contact_section: x1.max(s1_lo) <= x2.min(s1_hi) + tolerance,
            });
        }
    }
    JawTwoContact {
        height: top,
        checks,
    }
}

impl JawTwoContact {
    /// The verdict: `Ok` with the index of the first passing check.
    pub fn verdict(&self, tolerance: f64) -> Result<usize, ClosureFailure> {
        // Written so that a NaN height also fails.
        if self.height.is_nan() || self.height <= tolerance {
            return Err(ClosureFailure::NothingBetweenJaws);
        }
        self.checks
            .iter()
            .position(FeatureCheck::passes)
            .ok_or(ClosureFailure::NotClosed)
    }
}

/// The features of edge `i` (from `a` to `b` in the frame) jaw 2 can touch,
/// into `seen` with their heights, raising `top` to the greatest: the edge's
/// first vertex if it lies in the span `(lo, hi)`, and where the edge crosses
/// a side of it.
#[inline(always)]
fn jaw_two_features(
    i: usize,
    a: (f64, f64),
    b: (f64, f64),
    (lo, hi): (f64, f64),
    top: &mut f64,
    seen: &mut Vec<(f64, JawTwoFeature)>,
) {
    if a.0 >= lo && a.0 <= hi {
        *top = top.max(a.1);
        seen.push((a.1, JawTwoFeature::Vertex { vertex: i, x: a.0 }));
    }
    for side in [lo, hi] {
        if (a.0 - side) * (b.0 - side) < 0.0 {
            let h = height_at(a, b, side);
            *top = top.max(h);
            seen.push((h, JawTwoFeature::JawEnd { edge: i, x: side }));
        }
    }
}

#[inline(always)]
fn height_at(a: (f64, f64), b: (f64, f64), x: f64) -> f64 {
    a.1 + (b.1 - a.1) * (x - a.0) / (b.0 - a.0)
}

/// Reusable buffers for [`closure_verdict`], tied to one [`EdgeFrame`].
#[derive(Debug, Default)]
pub struct ClosureScratch {
    /// Edges with their key `max(y[i], y[i + 1])`, by descending key.
    order: Vec<(f64, u32)>,
    /// Allowance for the rounding of a crossing's height (see [`closure_verdict`]).
    margin: f64,
    seen: Vec<(f64, JawTwoFeature)>,
    on_edges: Vec<(usize, f64)>,
}

impl ClosureScratch {
    /// Prepares the edge order of `frame` for calls of [`closure_verdict`];
    /// call once per frame, before them.
    pub fn prepare(&mut self, frame: &EdgeFrame) {
        let xy = &frame.xy;
        let n = xy.len();
        self.order.clear();
        self.order.extend((0..n).map(|i| {
            let j = if i + 1 == n { 0 } else { i + 1 };
            (xy[i].1.max(xy[j].1), i as u32)
        }));
        // Ties may come in any order: the search only relies on the keys descending.
        self.order.sort_unstable_by(|a, b| b.0.total_cmp(&a.0));
        let scale = xy.iter().fold(0.0f64, |m, p| m.max(p.1.abs()));
        // A crossing's height is within a few units in the last place of its
        // end points' heights; this is many orders of magnitude more.
        self.margin = 1e-12 * scale;
    }
}

/// The verdict of [`close_jaw_two`] followed by [`JawTwoContact::verdict`],
/// without building the explanation: exactly the same answer, faster.
///
/// Edges are visited by descending height of their higher end (as prepared in
/// `scratch` for `frame`); once an edge's higher end lies more than the
/// tolerance (plus a rounding allowance) below the top found so far, no later
/// edge can hold a feature jaw 2 touches, and the scan stops.
pub fn closure_verdict(
    frame: &EdgeFrame,
    part: &Part,
    push: &PushGeometry,
    friction: f64,
    tolerance: f64,
    scratch: &mut ClosureScratch,
) -> Result<(), ClosureFailure> {
    let (lo, hi) = push.jaw_span;
    let xy = &frame.xy;
    let n = xy.len();
    let ClosureScratch {
        order,
        margin,
        seen,
        on_edges,
    } = scratch;
    seen.clear();
    let mut top = f64::NEG_INFINITY;
    for &(key, edge) in order.iter() {
        if key < top - tolerance - *margin {
            break;
        }
        let i = edge as usize;
        let (a, b) = (xy[i], xy[if i + 1 == n { 0 } else { i + 1 }]);
        jaw_two_features(i, a, b, (lo, hi), &mut top, seen);
    }
    judge_features(
        seen,
        top,
        part,
        push,
        friction,
        tolerance,
        on_edges,
        |edge| frame.normal_y[edge],
    )
}

/// Aligned edges that serve at most this many verdicts are judged by
/// [`closure_verdict_frameless`] instead of through an [`EdgeFrame`]:
/// transforming every vertex and sorting the edges for a frame costs more
/// than a few scans that transform only what they need. (An adaptive round
/// evaluates a few grasps per aligned edge; a fixed run usually many.)
pub const FRAMELESS_UP_TO_VERDICTS: usize = 3;

/// [`closure_verdict`] without an [`EdgeFrame`], for an aligned edge that
/// serves a few verdicts only: each vertex's position along edge `edge` is
/// computed as the scan reaches it, and its height only for edges that reach
/// into jaw 1's span, both with exactly the arithmetic of [`EdgeFrame::new`].
/// An edge whose two ends lie beyond the same end of the span has no vertex in
/// it and crosses neither of its sides (the tests of the full scan on those
/// very positions all fail), so skipping it changes neither `top` nor the
/// features judged. Every other edge is visited: the features the sorted
/// scan of [`closure_verdict`] stops before lie below `top - tolerance` (its
/// margin covers the rounding of a crossing), so the two find the same top
/// and judge the same features, and the verdict does not depend on the order
/// in which they were seen.
pub fn closure_verdict_frameless(
    part: &Part,
    edge: usize,
    push: &PushGeometry,
    friction: f64,
    tolerance: f64,
    scratch: &mut ClosureScratch,
) -> Result<(), ClosureFailure> {
    let (lo, hi) = push.jaw_span;
    let (span_min, span_max) = (lo.min(hi), lo.max(hi));
    let e = part.edges()[edge];
    let (origin, tangent, normal) = (e.start, e.tangent, e.inward_normal);
    let verts = part.vertices();
    let n = verts.len();
    let x_of = |i: usize| (verts[i] - origin).dot(&tangent);
    let y_of = |i: usize| (verts[i] - origin).dot(&normal);
    let ClosureScratch { seen, on_edges, .. } = scratch;
    seen.clear();
    let mut top = f64::NEG_INFINITY;
    if n > 0 {
        let first_x = x_of(0);
        let mut xa = first_x;
        for i in 0..n {
            let j = if i + 1 == n { 0 } else { i + 1 };
            let xb = if j == 0 { first_x } else { x_of(j) };
            let beside = (xa < span_min && xb < span_min) || (xa > span_max && xb > span_max);
            if !beside {
                let (a, b) = ((xa, y_of(i)), (xb, y_of(j)));
                jaw_two_features(i, a, b, (lo, hi), &mut top, seen);
            }
            xa = xb;
        }
    }
    judge_features(seen, top, part, push, friction, tolerance, on_edges, |f| {
        part.edges()[f].inward_normal.dot(&normal)
    })
}

/// The verdict from jaw 2's features `seen` and their top height `top`
/// (shared by [`closure_verdict`] and [`closure_verdict_indexed`]).
/// `normal_y(f)` is edge `f`'s inward normal dotted with the frame's normal.
#[allow(clippy::too_many_arguments)]
#[inline]
fn judge_features(
    seen: &[(f64, JawTwoFeature)],
    top: f64,
    part: &Part,
    push: &PushGeometry,
    friction: f64,
    tolerance: f64,
    on_edges: &mut Vec<(usize, f64)>,
    normal_y: impl Fn(usize) -> f64,
) -> Result<(), ClosureFailure> {
    if top.is_nan() || top <= tolerance {
        return Err(ClosureFailure::NothingBetweenJaws);
    }
    let limit = top - tolerance;
    let cos_cone = 1.0 / (1.0 + friction * friction).sqrt();
    let (s1_lo, s1_hi) = push.contact_section;
    let opposite = |x: f64| s1_lo - tolerance <= x && x <= s1_hi + tolerance;
    on_edges.clear();
    // Written so that a NaN height is skipped, as in `close_jaw_two`.
    for &(_, feature) in seen.iter().filter(|(height, _)| *height >= limit) {
        match feature {
            JawTwoFeature::Vertex { vertex, x } => {
                if opposite(x) {
                    return Ok(());
                }
                on_edges.push((part.edge_before(vertex), x));
                on_edges.push((vertex, x));
            }
            JawTwoFeature::JawEnd { edge, x } => {
                if -normal_y(edge) >= cos_cone && opposite(x) {
                    return Ok(());
                }
                on_edges.push((edge, x));
            }
            JawTwoFeature::Flush { .. } => {}
        }
    }
    on_edges.sort_by(|p, q| p.0.cmp(&q.0).then(p.1.total_cmp(&q.1)));
    for pair in on_edges.windows(2) {
        let ((e1, x1), (e2, x2)) = (pair[0], pair[1]);
        if e1 == e2
            && x2 > x1
            && -normal_y(e1) >= cos_cone
            && x1.max(s1_lo) <= x2.min(s1_hi) + tolerance
        {
            return Ok(());
        }
    }
    Err(ClosureFailure::NotClosed)
}

/// [`closure_verdict`] for a part with an [`EdgeIndex`], without building an
/// [`EdgeFrame`]: heights and positions in the frame of edge `edge` are
/// computed for the vertices of visited edges only, with exactly the
/// arithmetic of [`EdgeFrame::new`]. Higher boxes are opened first
/// (along the frame normal), and boxes that lie wholly outside the
/// span are not opened; a box is skipped only when its bound, beyond the index's allowance,
/// proves it holds nothing jaw 2 can touch, so the verdict is that of the full scan.
#[allow(clippy::too_many_arguments)]
pub fn closure_verdict_indexed(
    index: &EdgeIndex,
    part: &Part,
    edge: usize,
    push: &PushGeometry,
    friction: f64,
    tolerance: f64,
    scratch: &mut ClosureScratch,
) -> Result<(), ClosureFailure> {
    let (lo, hi) = push.jaw_span;
    let e = part.edges()[edge];
    let (origin, tangent, normal) = (e.start, e.tangent, e.inward_normal);
    let verts = part.vertices();
    let n = verts.len();
    let xy = |i: usize| {
        let w = verts[i] - origin;
        (w.dot(&tangent), w.dot(&normal))
    };
    let slack = index.allowance(origin);
    // At least `1e-12` of the largest height, as `ClosureScratch::prepare` uses.
    let margin = 1e-12 * (index.extent() + origin.x.abs() + origin.y.abs()) * (1.0 + 1e-9);
    let (o_t, o_n) = (origin.coords.dot(&tangent), origin.coords.dot(&normal));
    let ClosureScratch { seen, on_edges, .. } = scratch;
    seen.clear();
    let mut top = f64::NEG_INFINITY;
    index.ascending(
        |b| {
            if b.max_along(tangent) - o_t < lo - slack || b.min_along(tangent) - o_t > hi + slack {
                None
            } else {
                // Descending height is ascending negated height.
                Some(-(b.max_along(normal) - o_n + slack))
            }
        },
        |edges| {
            for i in edges {
                let (a, b) = (xy(i), xy(if i + 1 == n { 0 } else { i + 1 }));
                if a.1.max(b.1) < top - tolerance - margin {
                    continue;
                }
                jaw_two_features(i, a, b, (lo, hi), &mut top, seen);
            }
            -(top - tolerance - margin - slack)
        },
    );
    judge_features(seen, top, part, push, friction, tolerance, on_edges, |f| {
        part.edges()[f].inward_normal.dot(&normal)
    })
}
