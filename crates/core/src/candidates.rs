//! Candidate grasps: nominal contact points times approach angles.
//!
//! Nominal contact points are spread over the edges of the coarse shape
//! `S_C`, `max(1, round(rho * |e| / mean edge length))` per edge at the
//! interior fractions `(k - 1/2) / count` (so none falls on a vertex, where
//! the normal is undefined), then projected onto the nominal shape `S_0`. Each
//! point gets every approach angle, measured counter-clockwise from the inward
//! normal of the `S_0` edge it lies on. A grasp is dropped when the straight
//! approach line reaches `S_0` elsewhere before the contact point (occluded).

use std::collections::BTreeMap;

use parry2d_f64::query::{PointQueryWithLocation, Ray, RayCast};
use parry2d_f64::shape::Polyline;

use crate::geometry::{Point, Vector, perp, rotate};
use crate::polygon::Polygon;

/// One candidate grasp `g_ij = (p_i, phi_j)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct CandidateGrasp {
    /// Position in the candidate set.
    pub index: usize,
    /// The nominal contact point on `S_0`.
    #[cfg_attr(feature = "schema", schemars(with = "[f64; 2]"))]
    pub point: Point,
    /// The `S_0` edge holding `point`.
    pub edge: usize,
    /// Index of the nominal contact point (before angles and occlusion).
    pub contact_index: usize,
    /// Index into the approach-angle set.
    pub angle_index: usize,
    /// Approach angle in radians, counter-clockwise from the inward normal.
    pub approach_angle: f64,
    /// Unit approach direction (jaw 1's motion), pointing into the part.
    #[cfg_attr(feature = "schema", schemars(with = "[f64; 2]"))]
    pub direction: Vector,
}

/// Candidates sharing one approach direction (same `S_0` edge, same angle).
#[derive(Debug, Clone, PartialEq)]
pub struct DirectionGroup {
    pub direction: Vector,
    /// Candidate indices, ascending.
    pub members: Vec<usize>,
}

/// The candidate grasp set `G` of a shape.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateSet {
    grasps: Vec<CandidateGrasp>,
    groups: Vec<DirectionGroup>,
    contact_points: usize,
    occluded: usize,
}

impl CandidateSet {
    /// The candidates in index order.
    pub fn grasps(&self) -> &[CandidateGrasp] {
        &self.grasps
    }

    /// Number of candidates `|G|`.
    pub fn len(&self) -> usize {
        self.grasps.len()
    }

    /// Whether there is no candidate at all.
    pub fn is_empty(&self) -> bool {
        self.grasps.is_empty()
    }

    /// Candidates grouped by approach direction, in a fixed order.
    pub fn direction_groups(&self) -> &[DirectionGroup] {
        &self.groups
    }

    /// Number of nominal contact points `|P|`.
    pub fn contact_points(&self) -> usize {
        self.contact_points
    }

    /// Number of (point, angle) pairs removed as occluded.
    pub fn occluded(&self) -> usize {
        self.occluded
    }

    /// Rebuilds a set from its grasps (in index order) and its counts, as
    /// [`generate_candidates`] made it. Grasp indices are renumbered `0..`.
    pub fn from_parts(
        mut grasps: Vec<CandidateGrasp>,
        contact_points: usize,
        occluded: usize,
    ) -> CandidateSet {
        for (i, g) in grasps.iter_mut().enumerate() {
            g.index = i;
        }
        let groups = group_by_direction(&grasps);
        CandidateSet {
            grasps,
            groups,
            contact_points,
            occluded,
        }
    }
}

/// `count` approach angles evenly spaced over `[-range, +range]` (radians).
///
/// One angle gives `[0]`. The planner only accepts odd counts, so 0 is included.
pub fn approach_angles(count: usize, range: f64) -> Vec<f64> {
    if count <= 1 {
        return vec![0.0];
    }
    (0..count)
        .map(|j| -range + 2.0 * range * j as f64 / (count - 1) as f64)
        .collect()
}

/// Generates the candidate set on `s0`, spacing contact points on `sc`.
///
/// ```
/// use pushgrasp_core::{approach_angles, generate_candidates, Point, Polygon};
/// let square = Polygon::new(&[
///     Point::new(0.0, 0.0), Point::new(10.0, 0.0), Point::new(10.0, 10.0), Point::new(0.0, 10.0),
/// ]).unwrap();
/// let set = generate_candidates(&square, &square, 2.0, &approach_angles(3, 0.2));
/// assert_eq!(set.contact_points(), 8); // 2 points per edge
/// assert_eq!(set.len(), 24);           // 3 angles each, nothing occluded
/// ```
pub fn generate_candidates(s0: &Polygon, sc: &Polygon, rho: f64, angles: &[f64]) -> CandidateSet {
    let boundary = closed_polyline(s0);
    let mean_length = sc.perimeter() / sc.len() as f64;
    let reach = 2.0 * s0.max_diameter() + 1.0;
    let tolerance = 1e-9 * s0.max_radius();
    let mut grasps = Vec::new();
    let mut contact_index = 0;
    let mut occluded = 0;
    for (a, b) in sc.edges() {
        let count = ((rho * (b - a).norm() / mean_length).round() as usize).max(1);
        for k in 0..count {
            let on_sc = a + (b - a) * ((k as f64 + 0.5) / count as f64);
            let (projection, (segment, _)) =
                boundary.project_local_point_and_get_location(&on_sc, false);
            let point = projection.point;
            let edge = segment as usize;
            let (ea, eb) = s0.edge(edge);
            let normal = perp((eb - ea).normalize());
            for (angle_index, &angle) in angles.iter().enumerate() {
                let direction = rotate(normal, angle);
                let ray = Ray::new(point - direction * reach, direction);
                let hit = boundary.cast_local_ray(&ray, reach, false);
                if hit.is_some_and(|toi| toi < reach - tolerance) {
                    occluded += 1;
                    continue;
                }
                grasps.push(CandidateGrasp {
                    index: grasps.len(),
                    point,
                    edge,
                    contact_index,
                    angle_index,
                    approach_angle: angle,
                    direction,
                });
            }
            contact_index += 1;
        }
    }
    let groups = group_by_direction(&grasps);
    CandidateSet {
        grasps,
        groups,
        contact_points: contact_index,
        occluded,
    }
}

fn group_by_direction(grasps: &[CandidateGrasp]) -> Vec<DirectionGroup> {
    let mut by_key: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
    for g in grasps {
        by_key
            .entry((g.edge, g.angle_index))
            .or_default()
            .push(g.index);
    }
    by_key
        .into_values()
        .map(|members| DirectionGroup {
            direction: grasps[members[0]].direction,
            members,
        })
        .collect()
}

fn closed_polyline(polygon: &Polygon) -> Polyline {
    let n = polygon.len() as u32;
    let indices = (0..n).map(|i| [i, (i + 1) % n]).collect();
    Polyline::new(polygon.vertices().to_vec(), Some(indices))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(c: &[(f64, f64)]) -> Polygon {
        Polygon::new(&c.iter().map(|&(x, y)| Point::new(x, y)).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn angles_are_symmetric_and_include_zero() {
        let a = approach_angles(5, 15f64.to_radians());
        assert_eq!(a.len(), 5);
        assert_eq!(a[2], 0.0);
        assert_eq!(a[0], -a[4]);
    }

    #[test]
    fn points_per_edge_follow_rho_and_edge_length() {
        // Edges 20, 10, 20, 10: mean 15; rho 3 -> 4, 2, 4, 2 points.
        let rect = poly(&[(0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (0.0, 10.0)]);
        let set = generate_candidates(&rect, &rect, 3.0, &[0.0]);
        assert_eq!(set.contact_points(), 12);
        let on_bottom: Vec<f64> = set
            .grasps()
            .iter()
            .filter(|g| g.edge == 0)
            .map(|g| g.point.x)
            .collect();
        assert_eq!(on_bottom, vec![2.5, 7.5, 12.5, 17.5]);
        assert_eq!(set.grasps()[0].direction, Vector::new(0.0, 1.0));
    }

    #[test]
    fn approaches_into_a_notch_from_behind_a_wall_are_occluded() {
        // A U opening upwards; the inner side walls can only be reached at steep angles.
        let u = poly(&[
            (0.0, 0.0),
            (30.0, 0.0),
            (30.0, 30.0),
            (20.0, 30.0),
            (20.0, 10.0),
            (10.0, 10.0),
            (10.0, 30.0),
            (0.0, 30.0),
        ]);
        let set = generate_candidates(&u, &u, 1.0, &approach_angles(3, 0.3));
        // The notch floor (edge 4) sees straight down; its approaches are clear.
        assert!(set.grasps().iter().any(|g| g.edge == 4));
        // Inner wall points near the floor are hidden behind the opposite wall
        // at the angle that points downwards into the notch.
        assert!(set.occluded() > 0);
    }
}
