//! Jaw 1's first contact with the part.
//!
//! Jaw 1 is a segment of the gripper width, perpendicular to the approach
//! direction `u` and centred on the approach line through the nominal contact
//! point. It comes from far outside and translates along `u` until it first
//! touches the part. With `s` the coordinate along `u` and `lat` the lateral
//! coordinate along `l = perp(u)`, both measured from the nominal contact
//! point, the first contact is the smallest `s` of the part inside the strip
//! `|lat| <= w/2`. The boundary is piecewise linear, so that minimum is at a
//! vertex inside the strip or where an edge crosses one of the strip's sides
//! (a jaw end touching an edge).

use super::index::EdgeIndex;
use super::part::Part;
use crate::geometry::{Point, Vector, perp};

/// A straight approach of jaw 1: the line through `origin` along `direction`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// A point on the approach line (the nominal contact point).
    pub origin: Point,
    /// Unit direction of motion, pointing into the part.
    pub direction: Vector,
}

impl Approach {
    /// The lateral axis `l`, the direction turned +90 degrees.
    pub fn lateral(&self) -> Vector {
        perp(self.direction)
    }
}

/// Which end of a jaw touches (the jaw spans lateral offsets `[-w/2, +w/2]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum JawEnd {
    /// The end at lateral offset `-w/2`.
    Minus,
    /// The end at lateral offset `+w/2`.
    Plus,
}

/// How jaw 1 touches the part first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ContactKind {
    /// A single vertex strictly touches the jaw face.
    Vertex { vertex: usize },
    /// An end of the jaw touches the interior of an edge.
    JawEnd { edge: usize, end: JawEnd },
    /// An edge lies flush on the jaw face.
    Flush { edge: usize },
}

/// The first contact of jaw 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstContact {
    pub kind: ContactKind,
    /// Jaw travel along the approach direction from the approach origin.
    pub travel: f64,
    /// The contact point (for a flush contact, the middle of the overlap).
    pub point: Point,
    /// Lateral position of `point` on the jaw, in `[-w/2, w/2]`.
    pub jaw_offset: f64,
}

/// Why there is no usable first contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ContactFailure {
    /// The jaw's strip does not meet the part.
    Missed,
    /// Several features touch at once and do not form one flush edge.
    Ambiguous { features: usize },
}

/// A feature of the part that jaw 1 can touch first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feature {
    /// A vertex inside the strip.
    Vertex(usize),
    /// Where an edge crosses one side of the strip (the jaw end on that side).
    Crossing(usize, JawEnd),
}

/// Finds jaw 1's first contact on `part` for `approach` and half-width `half_width`.
///
/// `tolerance` (a length) decides which features touch "at the same time".
pub fn first_contact(
    part: &Part,
    approach: &Approach,
    half_width: f64,
    tolerance: f64,
) -> Result<FirstContact, ContactFailure> {
    let u = approach.direction;
    let l = approach.lateral();
    let (s, lat): (Vec<f64>, Vec<f64>) = part
        .vertices()
        .iter()
        .map(|v| {
            let d = v - approach.origin;
            (d.dot(&u), d.dot(&l))
        })
        .unzip();
    first_contact_projected(part, approach, &s, &lat, 0.0, 0.0, half_width, tolerance)
}

/// The first contact from vertex projections `s[i] - s0` and `lat[i] - lat0`.
///
/// This is the inner-loop form: the planner projects a perturbed part once
/// per approach direction and reuses the projections for every candidate
/// sharing that direction, passing each candidate's own offsets.
#[allow(clippy::too_many_arguments)]
pub fn first_contact_projected(
    part: &Part,
    approach: &Approach,
    s: &[f64],
    lat: &[f64],
    s0: f64,
    lat0: f64,
    half_width: f64,
    tolerance: f64,
) -> Result<FirstContact, ContactFailure> {
    let n = s.len();
    let hw = half_width;
    // Pass 1: the smallest travel over all features in the strip.
    let mut best = f64::INFINITY;
    for i in 0..n {
        let j = if i + 1 == n { 0 } else { i + 1 };
        let (sa, la, lb) = (s[i] - s0, lat[i] - lat0, lat[j] - lat0);
        if la.abs() <= hw {
            best = best.min(sa);
        }
        if crosses(la, lb, hw) {
            best = best.min(crossing_travel(sa, s[j] - s0, la, lb, hw));
        }
        if crosses(la, lb, -hw) {
            best = best.min(crossing_travel(sa, s[j] - s0, la, lb, -hw));
        }
    }
    if !best.is_finite() {
        return Err(ContactFailure::Missed);
    }
    // Pass 2: every feature within the tolerance of the best (same arithmetic).
    let limit = best + tolerance;
    let mut found = [Feature::Vertex(0); 4];
    let mut count = 0usize;
    let mut push = |f: Feature| {
        if count < found.len() {
            found[count] = f;
        }
        count += 1;
    };
    for i in 0..n {
        let j = if i + 1 == n { 0 } else { i + 1 };
        let (sa, la, lb) = (s[i] - s0, lat[i] - lat0, lat[j] - lat0);
        if la.abs() <= hw && sa <= limit {
            push(Feature::Vertex(i));
        }
        if crosses(la, lb, hw) && crossing_travel(sa, s[j] - s0, la, lb, hw) <= limit {
            push(Feature::Crossing(i, JawEnd::Plus));
        }
        if crosses(la, lb, -hw) && crossing_travel(sa, s[j] - s0, la, lb, -hw) <= limit {
            push(Feature::Crossing(i, JawEnd::Minus));
        }
    }
    finish_contact(
        part,
        approach,
        |i| s[i],
        |i| lat[i],
        s0,
        lat0,
        hw,
        best,
        &found,
        count,
    )
}

/// Shared end of both first-contact searches: classifies the features found
/// within the tolerance of the smallest travel `best` (`count` of them, the
/// first four in `found`) and builds the contact.
#[allow(clippy::too_many_arguments)]
#[inline]
fn finish_contact(
    part: &Part,
    approach: &Approach,
    s: impl Fn(usize) -> f64,
    lat: impl Fn(usize) -> f64,
    s0: f64,
    lat0: f64,
    hw: f64,
    best: f64,
    found: &[Feature; 4],
    count: usize,
) -> Result<FirstContact, ContactFailure> {
    let n = part.len();
    let features = &found[..count.min(found.len())];
    let kind = match (count, features) {
        (1, [Feature::Vertex(v)]) => ContactKind::Vertex { vertex: *v },
        (1, [Feature::Crossing(e, end)]) => ContactKind::JawEnd {
            edge: *e,
            end: *end,
        },
        (2..=4, _) => match common_edge(part, features) {
            Some(edge) => ContactKind::Flush { edge },
            None => return Err(ContactFailure::Ambiguous { features: count }),
        },
        _ => return Err(ContactFailure::Ambiguous { features: count }),
    };
    let u = approach.direction;
    let l = approach.lateral();
    // Travel and offset are relative to the approach origin whatever s0 and lat0 were.
    let at = |travel: f64, offset: f64| approach.origin + u * travel + l * offset;
    let contact = match kind {
        ContactKind::Vertex { vertex } => FirstContact {
            kind,
            travel: s(vertex) - s0,
            point: part.vertices()[vertex],
            jaw_offset: lat(vertex) - lat0,
        },
        ContactKind::JawEnd { end, .. } => {
            let offset = match end {
                JawEnd::Plus => hw,
                JawEnd::Minus => -hw,
            };
            FirstContact {
                kind,
                travel: best,
                point: at(best, offset),
                jaw_offset: offset,
            }
        }
        ContactKind::Flush { edge } => {
            // Middle of the part of the edge inside the strip.
            let j = (edge + 1) % n;
            let (la, lb) = (lat(edge) - lat0, lat(j) - lat0);
            let lo = la.min(lb).max(-hw);
            let hi = la.max(lb).min(hw);
            let mid = 0.5 * (lo + hi);
            FirstContact {
                kind,
                travel: best,
                point: at(best, mid),
                jaw_offset: mid,
            }
        }
    };
    Ok(contact)
}

/// One candidate's first contact from projections shared by its direction group,
/// visiting edges in ascending order of `min(s[i], s[i + 1])` (`order`) and
/// stopping as soon as no later edge can hold a feature within the tolerance
/// of the best travel found so far.
///
/// Gives exactly the result of [`first_contact_projected`]: every feature it
/// evaluates uses the same arithmetic, and an edge is skipped only when its
/// smallest projection exceeds the current best plus the tolerance plus
/// `margin`, which must cover the rounding of a crossing's travel (a few units
/// in the last place of the projections; see `DirectionProjection`).
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn first_contact_ordered(
    part: &Part,
    approach: &Approach,
    s: &[f64],
    lat: &[f64],
    order: &[(f64, u32)],
    s0: f64,
    lat0: f64,
    half_width: f64,
    tolerance: f64,
    margin: f64,
    seen: &mut Vec<(f64, Feature)>,
) -> Result<FirstContact, ContactFailure> {
    let n = s.len();
    let hw = half_width;
    seen.clear();
    let mut best = f64::INFINITY;
    for &(key, edge) in order {
        if key - s0 > best + tolerance + margin {
            break;
        }
        let i = edge as usize;
        let j = if i + 1 == n { 0 } else { i + 1 };
        let (sa, la, lb) = (s[i] - s0, lat[i] - lat0, lat[j] - lat0);
        edge_features(i, sa, s[j] - s0, la, lb, hw, &mut best, seen);
    }
    contact_within_tolerance(
        part,
        approach,
        |i| s[i],
        |i| lat[i],
        (s0, lat0),
        hw,
        tolerance,
        best,
        seen,
    )
}

/// [`first_contact_ordered`] for a candidate alone in its direction group:
/// every edge is visited in turn and each vertex projected as it is reached
/// (`s = v . u`, `lat = v . l`, exactly as the group projections), with
/// nothing sorted. The edges the ordered search stops before hold only
/// features beyond the tolerance of the smallest travel (its `margin`
/// covers the rounding of a crossing), so the features within it, and with
/// them the contact, are the same. For one candidate this costs less than
/// projecting every vertex into buffers and ordering the edges.
///
/// Lateral offsets come first: an edge whose two ends both lie beyond the
/// same side of the strip has no vertex in it and crosses neither side (the
/// tests of [`edge_features`] on those very offsets all fail), so its
/// travels are never computed.
#[allow(clippy::too_many_arguments)]
pub fn first_contact_scan(
    part: &Part,
    approach: &Approach,
    lateral: Vector,
    s0: f64,
    lat0: f64,
    half_width: f64,
    tolerance: f64,
    seen: &mut Vec<(f64, Feature)>,
) -> Result<FirstContact, ContactFailure> {
    let (u, l) = (approach.direction, lateral);
    let verts = part.vertices();
    let n = verts.len();
    let hw = half_width;
    let s_of = |i: usize| verts[i].coords.dot(&u);
    let lat_of = |i: usize| verts[i].coords.dot(&l);
    seen.clear();
    let mut best = f64::INFINITY;
    if n > 0 {
        let first_la = lat_of(0) - lat0;
        let mut la = first_la;
        for i in 0..n {
            let j = if i + 1 == n { 0 } else { i + 1 };
            let lb = if j == 0 { first_la } else { lat_of(j) - lat0 };
            let beside = (la > hw && lb > hw) || (la < -hw && lb < -hw);
            if !beside {
                let (sa, sb) = (s_of(i) - s0, s_of(j) - s0);
                edge_features(i, sa, sb, la, lb, hw, &mut best, seen);
            }
            la = lb;
        }
    }
    contact_within_tolerance(
        part,
        approach,
        s_of,
        lat_of,
        (s0, lat0),
        hw,
        tolerance,
        best,
        seen,
    )
}

/// The features of edge `i` jaw 1 can touch, into `seen` with their travel,
/// lowering `best` to the smallest travel: the edge's first vertex (travel
/// `sa`, lateral offset `la` from the jaw's centre) if it lies in the strip,
/// and where the edge (to the next vertex at `sb`, `lb`) crosses a side of it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn edge_features(
    i: usize,
    sa: f64,
    sb: f64,
    la: f64,
    lb: f64,
    hw: f64,
    best: &mut f64,
    seen: &mut Vec<(f64, Feature)>,
) {
    if la.abs() <= hw {
        *best = best.min(sa);
        seen.push((sa, Feature::Vertex(i)));
    }
    if crosses(la, lb, hw) {
        let travel = crossing_travel(sa, sb, la, lb, hw);
        *best = best.min(travel);
        seen.push((travel, Feature::Crossing(i, JawEnd::Plus)));
    }
    if crosses(la, lb, -hw) {
        let travel = crossing_travel(sa, sb, la, lb, -hw);
        *best = best.min(travel);
        seen.push((travel, Feature::Crossing(i, JawEnd::Minus)));
    }
}

/// The contact made by the features of `seen` within `tolerance` of the
/// smallest travel `best` (`offsets`: the candidate's own `s0`, `lat0`).
/// The classification depends on the set of those features only, not on
/// the order in which they were seen.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn contact_within_tolerance(
    part: &Part,
    approach: &Approach,
    s: impl Fn(usize) -> f64,
    lat: impl Fn(usize) -> f64,
    offsets: (f64, f64),
    hw: f64,
    tolerance: f64,
    best: f64,
    seen: &[(f64, Feature)],
) -> Result<FirstContact, ContactFailure> {
    if !best.is_finite() {
        return Err(ContactFailure::Missed);
    }
    let limit = best + tolerance;
    let mut found = [Feature::Vertex(0); 4];
    let mut count = 0usize;
    for &(travel, feature) in seen.iter() {
        if travel <= limit {
            if count < found.len() {
                found[count] = feature;
            }
            count += 1;
        }
    }
    let (s0, lat0) = offsets;
    finish_contact(part, approach, s, lat, s0, lat0, hw, best, &found, count)
}

/// [`first_contact_ordered`] for a part with an [`EdgeIndex`]: the same
/// search, but only over the leaves of the index whose box meets the strip,
/// nearer boxes (along `u`) first, and with each
/// vertex projected when its edge is visited (`s = v . u`, `lat = v . l`,
/// exactly as the group projections). A box is skipped only when its bound,
/// less the index's allowance, proves that none of its edges can hold a
/// feature within the tolerance of the final minimum, so the features found
/// within the tolerance, and hence the contact, are those of the full scan.
#[allow(clippy::too_many_arguments)]
pub fn first_contact_indexed(
    part: &Part,
    index: &EdgeIndex,
    approach: &Approach,
    lateral: Vector,
    s0: f64,
    lat0: f64,
    half_width: f64,
    tolerance: f64,
    margin: f64,
    seen: &mut Vec<(f64, Feature)>,
) -> Result<FirstContact, ContactFailure> {
    let (u, l) = (approach.direction, lateral);
    let verts = part.vertices();
    let n = verts.len();
    let hw = half_width;
    let s_of = |i: usize| verts[i].coords.dot(&u);
    let lat_of = |i: usize| verts[i].coords.dot(&l);
    let slack = index.allowance(Point::new(s0, lat0)) + 1e-9 * hw;
    let (strip_lo, strip_hi) = (lat0 - hw - slack, lat0 + hw + slack);
    seen.clear();
    let mut best = f64::INFINITY;
    index.ascending(
        |b| {
            if b.max_along(l) < strip_lo || b.min_along(l) > strip_hi {
                None
            } else {
                Some(b.min_along(u) - slack)
            }
        },
        |edges| {
            for i in edges {
                let j = if i + 1 == n { 0 } else { i + 1 };
                let (si, sj) = (s_of(i), s_of(j));
                if si.min(sj) - s0 > best + tolerance + margin {
                    continue;
                }
                let (sa, la, lb) = (si - s0, lat_of(i) - lat0, lat_of(j) - lat0);
                edge_features(i, sa, sj - s0, la, lb, hw, &mut best, seen);
            }
            // Boxes whose lower bound lies beyond this cannot matter.
            s0 + best + tolerance + margin + slack
        },
    );
    contact_within_tolerance(
        part,
        approach,
        s_of,
        lat_of,
        (s0, lat0),
        hw,
        tolerance,
        best,
        seen,
    )
}

#[inline(always)]
fn crosses(la: f64, lb: f64, side: f64) -> bool {
    (la - side) * (lb - side) < 0.0
}

#[inline(always)]
fn crossing_travel(sa: f64, sb: f64, la: f64, lb: f64, side: f64) -> f64 {
    sa + (sb - sa) * (side - la) / (lb - la)
}

/// The one edge that every feature lies on, if there is exactly one.
fn common_edge(part: &Part, features: &[Feature]) -> Option<usize> {
    let edges_of = |f: &Feature| -> [Option<usize>; 2] {
        match *f {
            Feature::Vertex(v) => [Some(part.edge_before(v)), Some(v)],
            Feature::Crossing(e, _) => [Some(e), None],
        }
    };
    let first = edges_of(&features[0]);
    let mut common: Vec<usize> = first
        .iter()
        .flatten()
        .copied()
        .filter(|e| {
            features[1..]
                .iter()
                .all(|f| edges_of(f).contains(&Some(*e)))
        })
        .collect();
    common.dedup();
    match common.as_slice() {
        [e] => Some(*e),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Part {
        Part::new(
            vec![
                Point::new(0.0, 0.0),
                Point::new(10.0, 0.0),
                Point::new(10.0, 10.0),
                Point::new(0.0, 10.0),
            ],
            Point::new(5.0, 5.0),
        )
    }

    #[test]
    fn straight_push_on_an_edge_is_flush() {
        let a = Approach {
            origin: Point::new(5.0, 0.0),
            direction: Vector::new(0.0, 1.0),
        };
        let c = first_contact(&square(), &a, 2.0, 1e-9).unwrap();
        assert_eq!(c.kind, ContactKind::Flush { edge: 0 });
        assert_eq!(c.travel, 0.0);
        assert_eq!(c.point, Point::new(5.0, 0.0));
    }

    #[test]
    fn a_tilted_jaw_touches_with_one_end() {
        let a = Approach {
            origin: Point::new(5.0, 0.0),
            direction: Vector::new(0.2f64.sin(), 0.2f64.cos()),
        };
        let c = first_contact(&square(), &a, 2.0, 1e-9).unwrap();
        assert!(
            matches!(c.kind, ContactKind::JawEnd { edge: 0, .. }),
            "{c:?}"
        );
        assert!(c.point.y.abs() < 1e-12);
    }

    #[test]
    fn a_diagonal_approach_meets_the_corner_vertex() {
        let d = Vector::new(1.0, 1.0).normalize();
        let a = Approach {
            origin: Point::new(0.0, 0.0),
            direction: d,
        };
        let c = first_contact(&square(), &a, 2.0, 1e-9).unwrap();
        assert_eq!(c.kind, ContactKind::Vertex { vertex: 0 });
        assert!(c.travel.abs() < 1e-12 && c.jaw_offset.abs() < 1e-12);
    }

    #[test]
    fn a_jaw_beside_the_part_misses() {
        let a = Approach {
            origin: Point::new(20.0, 0.0),
            direction: Vector::new(0.0, 1.0),
        };
        assert_eq!(
            first_contact(&square(), &a, 2.0, 1e-9),
            Err(ContactFailure::Missed)
        );
    }

    #[test]
    fn two_prongs_touching_together_are_ambiguous() {
        // A U shape opening downwards: both prong tips touch a wide jaw at once.
        let u = Part::new(
            vec![
                Point::new(0.0, 0.0),
                Point::new(2.0, 0.0),
                Point::new(2.0, 5.0),
                Point::new(8.0, 5.0),
                Point::new(8.0, 0.0),
                Point::new(10.0, 0.0),
                Point::new(10.0, 10.0),
                Point::new(0.0, 10.0),
            ],
            Point::new(5.0, 7.0),
        );
        let a = Approach {
            origin: Point::new(5.0, 0.0),
            direction: Vector::new(0.0, 1.0),
        };
        assert!(matches!(
            first_contact(&u, &a, 6.0, 1e-9),
            Err(ContactFailure::Ambiguous { .. })
        ));
    }
}
