//! The zero-slip push: from jaw 1's first contact to an edge lying flush on the jaw.
//!
//! Everything is measured in the frame of the aligning edge `e = (a -> b)` of
//! the (counter-clockwise) part: `x` along the unit tangent `t` from `a`, `y`
//! along the inward normal `n`. The centre of mass `c` has foot
//! `g = (c - a) . t` and height `r = (c - a) . n`; the contact point `p` has
//! `d = (p - a) . t`. The contact angle `phi` is the signed angle from `n` to
//! the push direction `u` (how far the jaw still has to turn, relative to the
//! part, to lie flush on `e`).
//!
//! The conditions (see `docs/algorithm.md` for the derivation):
//!
//! * **Z1** `r > 0`: the centre of mass is on the interior side of `e`.
//! * **Z3, rotates towards alignment**: the part turns about `p` in the sense
//!   that closes the gap between `e` and the jaw: `d > g + r tan(phi)` for
//!   `phi > 0`, `d < g + r tan(phi)` for `phi < 0`.
//! * **Z2, no slip**: the line from `p` to the centre of mass stays inside the
//!   friction cone about the jaw normal during the whole rotation, which
//!   reduces to `d <= b2 = g + mu r` for `phi > 0` and `d >= b1 = g - mu r` for
//!   `phi < 0` (the inverse friction cone cut by the edge line).
//! * **Z4, stable flush push**: once flush, the jaw covers the contact section
//!   `S1 = [max(0, lo), min(|e|, hi)]` of `e` (`[lo, hi]` the jaw's final span,
//!   fixed because the contact does not slip), and the foot `g` lies in `S1`.
//! * **Z5, unobstructed**: the half of the jaw that swings towards the part
//!   sweeps a circular sector about `p`; no other edge may enter it. (The other
//!   half swings back into the strip the jaw has just travelled through, which
//!   the first contact already proved empty.)

use super::contact::{ContactKind, FirstContact};
use super::part::Part;
use crate::geometry::{Point, Vector, cross, signed_angle};

/// Parameters of the push mechanics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushParams {
    /// Coulomb friction coefficient between jaw and part.
    pub friction: f64,
    /// Half the gripper jaw width.
    pub half_width: f64,
    /// Length tolerance for touching and degenerate cases.
    pub tolerance: f64,
    /// Whether Z4 (centre-of-mass foot over the contact section) is required.
    pub require_stable_flush: bool,
}

/// A contact whose push geometry is known: the aligning edge and its numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushGeometry {
    /// The edge that ends flush on jaw 1.
    pub edge: usize,
    /// Contact angle in radians (0 for a flush first contact).
    pub contact_angle: f64,
    /// Contact position along the edge.
    pub d: f64,
    /// Foot of the perpendicular from the centre of mass.
    pub g: f64,
    /// Distance of the centre of mass from the edge line.
    pub r: f64,
    /// Inverse friction cone bounds on the edge line: `g - mu r`, `g + mu r`.
    pub b1: f64,
    pub b2: f64,
    /// The rotation bound `g + r tan(phi)`.
    pub rotation_bound: f64,
    /// Jaw 1's final span along the edge.
    pub jaw_span: (f64, f64),
    /// The part of the edge jaw 1 covers when flush (`S1`).
    pub contact_section: (f64, f64),
    /// The pivot (contact point) in world coordinates.
    pub pivot: Point,
    /// Edge length.
    pub edge_length: f64,
    /// Margin by which each inequality must hold: a configuration on a
    /// boundary (a measure-zero event) counts as a failure.
    pub tolerance: f64,
}

/// Why a contact does not give a zero-slip push.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum PushFailure {
    /// The centre of mass is on the push line: the part does not turn (degenerate).
    CenterOfMassOnPushLine,
    /// The contact vertex has no incident edge that the rotation brings flush.
    NoAligningEdge,
    /// Z1: the centre of mass is not on the interior side of the aligning edge.
    CenterOfMassBehindEdge { edge: usize, r: f64 },
    /// Z3: the part turns away from alignment.
    RotatesAway { edge: usize, d: f64, bound: f64 },
    /// Z2: the contact slips (outside the inverse friction cone).
    Slips {
        edge: usize,
        d: f64,
        b1: f64,
        b2: f64,
    },
    /// Z4: once flush, the centre of mass foot is outside the contact section.
    UnstableFlush {
        edge: usize,
        g: f64,
        lo: f64,
        hi: f64,
    },
    /// Z5: another edge is in the way of the rotating jaw.
    Obstructed { edge: usize, by_edge: usize },
}

/// The edge that the contact will align, with all the numbers of Fig. 3.
pub fn push_geometry(
    part: &Part,
    contact: &FirstContact,
    direction: Vector,
    params: &PushParams,
) -> Result<PushGeometry, PushFailure> {
    push_geometry_with(part, contact, direction, params, |edge| {
        edge_angle(part, edge, direction)
    })
}

/// The signed angle `phi` from the inward normal of `edge` to `direction`, and `tan(phi)`.
#[inline]
pub fn edge_angle(part: &Part, edge: usize, direction: Vector) -> (f64, f64) {
    let phi = signed_angle(part.edges()[edge].inward_normal, direction);
    (phi, phi.tan())
}

/// [`push_geometry`] with the edge angles supplied by `angle` (which must
/// return exactly [`edge_angle`]): candidates that share an approach direction
/// also share each edge's angle, so the inner loop computes it once per group.
#[inline]
pub fn push_geometry_with(
    part: &Part,
    contact: &FirstContact,
    direction: Vector,
    params: &PushParams,
    mut angle: impl FnMut(usize) -> (f64, f64),
) -> Result<PushGeometry, PushFailure> {
    let p = contact.point;
    // For a vertex contact, the chosen edge's angle, already computed.
    let mut chosen_angle = None;
    let edge = match contact.kind {
        ContactKind::Flush { edge } | ContactKind::JawEnd { edge, .. } => edge,
        ContactKind::Vertex { vertex } => {
            // The part turns about p in the sense given by the side of the push
            // line the centre of mass is on (counter-clockwise when on the left).
            let lateral = cross(direction, part.center_of_mass() - p);
            if lateral.abs() <= params.tolerance {
                return Err(PushFailure::CenterOfMassOnPushLine);
            }
            // A counter-clockwise turn of the part closes the gap to the edge
            // with phi > 0, which for a contact vertex is the edge ending there.
            let (before, after) = (part.edge_before(vertex), vertex);
            let chosen = if lateral > 0.0 { before } else { after };
            let (phi, tan_phi) = angle(chosen);
            if (phi > 0.0) != (lateral > 0.0) || phi.abs() >= std::f64::consts::FRAC_PI_2 {
                return Err(PushFailure::NoAligningEdge);
            }
            chosen_angle = Some((phi, tan_phi));
            chosen
        }
    };
    let e = part.edges()[edge];
    // tan(0) is exactly 0.
    let (phi, tan_phi) = match contact.kind {
        ContactKind::Flush { .. } => (0.0, 0.0),
        _ => chosen_angle.unwrap_or_else(|| angle(edge)),
    };
    let d = match contact.kind {
        ContactKind::Vertex { vertex } if vertex == edge => 0.0,
        ContactKind::Vertex { .. } => e.length,
        _ => (p - e.start).dot(&e.tangent),
    };
    let to_com = part.center_of_mass() - e.start;
    let g = to_com.dot(&e.tangent);
    let r = to_com.dot(&e.inward_normal);
    // Jaw offsets map to edge coordinates as x = d + offset_p - offset.
    let centre = d + contact.jaw_offset;
    let jaw_span = (centre - params.half_width, centre + params.half_width);
    let contact_section = (jaw_span.0.max(0.0), jaw_span.1.min(e.length));
    Ok(PushGeometry {
        edge,
        contact_angle: phi,
        d,
        g,
        r,
        b1: g - params.friction * r,
        b2: g + params.friction * r,
        rotation_bound: g + r * tan_phi,
        jaw_span,
        contact_section,
        pivot: p,
        edge_length: e.length,
        tolerance: params.tolerance,
    })
}

impl PushGeometry {
    /// Whether the first contact was already flush (no rotation).
    pub fn is_flush(&self) -> bool {
        self.contact_angle == 0.0
    }

    /// Z1: the centre of mass is on the interior side of the edge.
    pub fn com_inside(&self) -> bool {
        self.r > self.tolerance
    }

    /// Z3: the rotation closes the gap between edge and jaw.
    pub fn rotates_towards_alignment(&self) -> bool {
        let (phi, tol) = (self.contact_angle, self.tolerance);
        phi == 0.0
            || (phi > 0.0 && self.d - self.rotation_bound > tol)
            || (phi < 0.0 && self.rotation_bound - self.d > tol)
    }

    /// Z2: the contact sticks during the whole rotation.
    pub fn sticks(&self) -> bool {
        let (phi, tol) = (self.contact_angle, self.tolerance);
        phi == 0.0 || (phi > 0.0 && self.b2 - self.d > tol) || (phi < 0.0 && self.d - self.b1 > tol)
    }

    /// Z4: the centre of mass foot lies over the final contact section.
    pub fn stable_flush(&self) -> bool {
        self.g - self.contact_section.0 > self.tolerance
            && self.contact_section.1 - self.g > self.tolerance
    }

    /// Z5: the first edge (other than those at the pivot) that the turning jaw
    /// would hit, if any.
    pub fn obstruction(
        &self,
        part: &Part,
        contact: &FirstContact,
        tolerance: f64,
    ) -> Option<usize> {
        let phi = self.contact_angle;
        if phi == 0.0 {
            return None;
        }
        let e = part.edges()[self.edge];
        let (t, n) = (e.tangent, e.inward_normal);
        let sector = Sector::swept(phi, self.d, self.jaw_span, tolerance)?;
        let (from, to) = (sector.from, sector.to);
        let skip: [usize; 2] = match contact.kind {
            ContactKind::Vertex { vertex } => [part.edge_before(vertex), vertex],
            _ => [self.edge, self.edge],
        };
        let local = |v: Point| {
            let w = v - self.pivot;
            (w.dot(&t), w.dot(&n))
        };
        let verts = part.vertices();
        let count = verts.len();
        if let Some(index) = part.index() {
            // Only edges with a point within the sector's radius of the pivot
            // can meet it; the same first edge in index order as the scan below.
            // The same for the sector's two half-planes, `w . g1 >= margin`
            // and `w . g2 >= margin` in world terms (`w` from the pivot).
            let slack = index.allowance(self.pivot);
            let reach = sector.radius + slack;
            let g1 = n * from.0 - t * from.1;
            let g2 = t * to.1 - n * to.0;
            let (p1, p2) = (self.pivot.coords.dot(&g1), self.pivot.coords.dot(&g2));
            let least = sector.margin - slack;
            return index.first_in_order(
                |b| {
                    b.distance_squared_to(self.pivot) <= reach * reach
                        && b.max_along(g1) - p1 >= least
                        && b.max_along(g2) - p2 >= least
                },
                |i| {
                    let next = if i + 1 == count { 0 } else { i + 1 };
                    !skip.contains(&i) && sector.meets_segment(local(verts[i]), local(verts[next]))
                },
            );
        }
        // Only edges that reach into the sector's box can meet it, so the
        // others are passed over without their local coordinates.
        let bounds =
            (phi.abs() < std::f64::consts::FRAC_PI_2).then(|| sector.world_box(self.pivot, t, n));
        for i in 0..count {
            let j = if i + 1 == count { 0 } else { i + 1 };
            let (a, b) = (verts[i], verts[j]);
            if bounds.is_some_and(|bounds| bounds.excludes_segment(a, b)) || skip.contains(&i) {
                continue;
            }
            if sector.meets_segment(local(a), local(b)) {
                return Some(i);
            }
        }
        None
    }

    /// Runs Z1-Z5 in order and stops at the first failure.
    // Forced inline: since the contact search for a lone candidate became a
    // third caller of `settle_push`, the compiler kept this out of line, and
    // that cost the fixed planner 4.6% more instructions at rho 20, |Phi| 9.
    #[inline(always)]
    pub fn check(
        &self,
        part: &Part,
        contact: &FirstContact,
        params: &PushParams,
    ) -> Result<(), PushFailure> {
        let edge = self.edge;
        if !self.com_inside() {
            return Err(PushFailure::CenterOfMassBehindEdge { edge, r: self.r });
        }
        if !self.rotates_towards_alignment() {
            return Err(PushFailure::RotatesAway {
                edge,
                d: self.d,
                bound: self.rotation_bound,
            });
        }
        if !self.sticks() {
            return Err(PushFailure::Slips {
                edge,
                d: self.d,
                b1: self.b1,
                b2: self.b2,
            });
        }
        if params.require_stable_flush && !self.stable_flush() {
            return Err(PushFailure::UnstableFlush {
                edge,
                g: self.g,
                lo: self.contact_section.0,
                hi: self.contact_section.1,
            });
        }
        if let Some(by_edge) = self.obstruction(part, contact, params.tolerance) {
            return Err(PushFailure::Obstructed { edge, by_edge });
        }
        Ok(())
    }
}

/// A convex circular sector at the origin, shrunk inwards by `margin`: the
/// points within `radius` that are at least `margin` left of `from` and right
/// of `to` (the sector turns counter-clockwise from `from` to `to`, by less
/// than a half turn).
struct Sector {
    from: (f64, f64),
    to: (f64, f64),
    radius: f64,
    margin: f64,
}

impl Sector {
    /// The sector the turning half of jaw 1 sweeps about the pivot, in the
    /// aligning edge's frame, for contact angle `phi` (not 0), contact
    /// position `d` and jaw span `jaw_span` along the edge; `None` when that
    /// half is no longer than the tolerance. The half over the edge spans
    /// offsets from the pivot along the edge in `[lo - d, 0]` when `phi > 0`,
    /// `[0, hi - d]` when `phi < 0`.
    fn swept(phi: f64, d: f64, jaw_span: (f64, f64), tolerance: f64) -> Option<Sector> {
        let (s, c) = phi.sin_cos();
        let (radius, from, to) = if phi > 0.0 {
            (d - jaw_span.0, (-1.0, 0.0), (-c, -s))
        } else {
            (jaw_span.1 - d, (c, s), (1.0, 0.0))
        };
        (radius > tolerance).then_some(Sector {
            from,
            to,
            radius: radius - tolerance,
            margin: tolerance,
        })
    }

    /// A world-axis box that holds the sector when its local coordinates are
    /// taken from `pivot` along `t` and `n` (orthonormal, as an edge's tangent
    /// and inward normal): the box of the apex, the arc's two ends and the
    /// arc's points furthest along each axis the arc passes, grown by far more
    /// than the rounding of those local coordinates, so that a segment apart
    /// from it cannot be found to meet the sector. For sectors of less than a
    /// half turn.
    fn world_box(&self, pivot: Point, t: Vector, n: Vector) -> WorldBox {
        let world = |d: (f64, f64)| t * d.0 + n * d.1;
        let (from, to) = (world(self.from), world(self.to));
        let radius = self.radius.max(0.0);
        let mut bounds = WorldBox {
            min: pivot,
            max: pivot,
        };
        bounds.include(pivot + from * radius);
        bounds.include(pivot + to * radius);
        for axis in [
            Vector::new(1.0, 0.0),
            Vector::new(0.0, 1.0),
            Vector::new(-1.0, 0.0),
            Vector::new(0.0, -1.0),
        ] {
            if cross(from, axis) >= 0.0 && cross(axis, to) >= 0.0 {
                bounds.include(pivot + axis * radius);
            }
        }
        let allowance = self.margin + 1e-9 * (radius + pivot.x.abs() + pivot.y.abs());
        bounds.min -= Vector::new(allowance, allowance);
        bounds.max += Vector::new(allowance, allowance);
        bounds
    }

    /// Whether the segment `[p, q]` meets the sector.
    fn meets_segment(&self, p: (f64, f64), q: (f64, f64)) -> bool {
        let (mut lo, mut hi) = (0.0f64, 1.0f64);
        // Clip against the two half-planes, both linear along the segment.
        let side = |d: (f64, f64), v: (f64, f64)| d.0 * v.1 - d.1 * v.0;
        for (fp, fq) in [
            (
                side(self.from, p) - self.margin,
                side(self.from, q) - self.margin,
            ),
            (
                -side(self.to, p) - self.margin,
                -side(self.to, q) - self.margin,
            ),
        ] {
            if !clip_linear(fp, fq, &mut lo, &mut hi) {
                return false;
            }
        }
        // Clip against the disk: |p + s (q - p)|^2 <= radius^2.
        let (dx, dy) = (q.0 - p.0, q.1 - p.1);
        let a = dx * dx + dy * dy;
        let b = 2.0 * (p.0 * dx + p.1 * dy);
        let c = p.0 * p.0 + p.1 * p.1 - self.radius * self.radius;
        if a == 0.0 {
            return c <= 0.0;
        }
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            return false;
        }
        let root = disc.sqrt();
        let (s0, s1) = ((-b - root) / (2.0 * a), (-b + root) / (2.0 * a));
        lo.max(s0) <= hi.min(s1)
    }
}

/// An axis-aligned box in world coordinates.
#[derive(Debug, Clone, Copy)]
struct WorldBox {
    min: Point,
    max: Point,
}

impl WorldBox {
    fn include(&mut self, p: Point) {
        self.min = Point::new(self.min.x.min(p.x), self.min.y.min(p.y));
        self.max = Point::new(self.max.x.max(p.x), self.max.y.max(p.y));
    }

    /// Whether the segment `[a, b]` lies wholly outside the box (both ends
    /// beyond one of its sides; a NaN coordinate is never beyond).
    #[inline(always)]
    fn excludes_segment(&self, a: Point, b: Point) -> bool {
        (a.x < self.min.x && b.x < self.min.x)
            || (a.x > self.max.x && b.x > self.max.x)
            || (a.y < self.min.y && b.y < self.min.y)
            || (a.y > self.max.y && b.y > self.max.y)
    }
}

/// Restricts `[lo, hi]` to where the linear function from `fp` (at 0) to `fq`
/// (at 1) is non-negative. Returns false when nothing is left.
fn clip_linear(fp: f64, fq: f64, lo: &mut f64, hi: &mut f64) -> bool {
    if fp < 0.0 && fq < 0.0 {
        return false;
    }
    if fp < 0.0 {
        *lo = lo.max(fp / (fp - fq));
    } else if fq < 0.0 {
        *hi = hi.min(fp / (fp - fq));
    }
    lo <= hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// The obstruction scan passes over segments apart from the sector's
        /// world box: none of them is found to meet the sector.
        #[test]
        fn segments_apart_from_the_world_box_never_meet_the_sector(
            pivot in (-1e3..1e3f64, -1e3..1e3f64),
            edge_angle in -3.2..3.2f64,
            phi in prop_oneof![-1.57..-1e-6f64, 1e-6..1.57f64],
            half in 1e-3..100.0f64,
            ends in ((-1.6..1.6f64, -1.6..1.6f64), (-1.6..1.6f64, -1.6..1.6f64)),
        ) {
            let tolerance = 1e-7;
            let d = 10.0;
            let span = if phi > 0.0 { (d - half, d + 1.0) } else { (d - 1.0, d + half) };
            let Some(sector) = Sector::swept(phi, d, span, tolerance) else { return Ok(()) };
            let t = Vector::new(edge_angle.cos(), edge_angle.sin());
            let n = crate::geometry::perp(t);
            let pivot = Point::new(pivot.0, pivot.1);
            let world = |p: (f64, f64)| pivot + (t * p.0 + n * p.1) * half;
            let (a, b) = (world(ends.0), world(ends.1));
            let local = |v: Point| {
                let w = v - pivot;
                (w.dot(&t), w.dot(&n))
            };
            if sector.meets_segment(local(a), local(b)) {
                prop_assert!(!sector.world_box(pivot, t, n).excludes_segment(a, b));
            }
        }
    }

    #[test]
    fn sector_meets_a_segment_crossing_it() {
        let angle = 0.5f64;
        let s = Sector {
            from: (1.0, 0.0),
            to: (angle.cos(), angle.sin()),
            radius: 10.0,
            margin: 1e-9,
        };
        assert!(s.meets_segment((5.0, -1.0), (5.0, 1.0)));
        assert!(!s.meets_segment((11.0, -1.0), (11.0, 5.0)));
        assert!(!s.meets_segment((-5.0, -1.0), (-5.0, 1.0)));
        // Entirely inside.
        assert!(s.meets_segment((4.0, 0.5), (5.0, 0.6)));
        // Along the boundary ray (touching only) does not count.
        assert!(!s.meets_segment((1.0, 0.0), (3.0, 0.0)));
    }
}
