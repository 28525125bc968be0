//! Shape filtering: the polygon extension of Ramer-Douglas-Peucker.
//!
//! Plain RDP simplifies an open polyline between two fixed end points. For a
//! closed outline we try every edge as the "cut": drop edge `(v_i, v_{i+1})`,
//! simplify the open chain `v_{i+1} .. v_i` that remains, close it again, and
//! keep the simple polygon with the fewest vertices (lowest `i` on ties).
//!
//! The tolerance is inclusive and padded by a tiny absolute epsilon, so a
//! distance of zero still merges exactly collinear edges.
//!
//! Every cut costs one RDP run, so trying all `n` of them is quadratic. Up to
//! [`ALL_CUTS_UP_TO`] vertices every edge is tried; denser outlines try
//! [`DENSE_CUTS`] evenly spaced cuts (edge 0 among them). Each cut gives a valid
//! simplification within the tolerance, so only the vertex count of the
//! result can differ from trying them all.

use crate::geometry::{self, Point};
use crate::polygon::Polygon;

/// A filtered polygon and where its vertices came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Filtered {
    /// The simplified outline (counter-clockwise, simple).
    pub polygon: Polygon,
    /// For each vertex of `polygon`, its index in the input polygon.
    pub kept: Vec<usize>,
    /// The absolute tolerance used, in polygon units.
    pub tolerance: f64,
}

/// Relative padding that makes the distance comparison robust at `d = 0`.
const EPS_RELATIVE: f64 = 1e-9;

/// Outlines with at most this many vertices try every edge as the cut.
pub const ALL_CUTS_UP_TO: usize = 2048;

/// How many cuts denser outlines try: edges `floor(c * n / DENSE_CUTS)`.
pub const DENSE_CUTS: usize = 16;

/// The cuts [`filter_polygon`] tries for an outline of `n` vertices, ascending.
pub fn cuts(n: usize) -> Vec<usize> {
    if n <= ALL_CUTS_UP_TO {
        (0..n).collect()
    } else {
        (0..DENSE_CUTS).map(|c| c * n / DENSE_CUTS).collect()
    }
}

/// Simplifies `polygon`, removing vertices within `distance_fraction * R_max`
/// of the simplified outline.
///
/// ```
/// use pushgrasp_core::{filter_polygon, Point, Polygon};
/// // A square with a redundant collinear vertex in its bottom edge.
/// let square = Polygon::new(&[
///     Point::new(0.0, 0.0), Point::new(1.0, 0.0), Point::new(2.0, 0.0),
///     Point::new(2.0, 2.0), Point::new(0.0, 2.0),
/// ]).unwrap();
/// let filtered = filter_polygon(&square, 0.0);
/// assert_eq!(filtered.polygon.len(), 4);
/// assert_eq!(filtered.kept, vec![0, 2, 3, 4]);
/// ```
pub fn filter_polygon(polygon: &Polygon, distance_fraction: f64) -> Filtered {
    let n = polygon.len();
    let r = polygon.max_radius();
    let tolerance = distance_fraction.max(0.0) * r;
    let threshold = tolerance + EPS_RELATIVE * r;
    let v = polygon.vertices();

    let mut best: Option<Vec<usize>> = None;
    let mut chain: Vec<usize> = Vec::with_capacity(n);
    let mut keep = vec![false; n];
    for cut in cuts(n) {
        chain.clear();
        chain.extend((1..=n).map(|j| (cut + j) % n));
        rdp(v, &chain, threshold, &mut keep);
        let mut kept: Vec<usize> = chain
            .iter()
            .zip(&keep)
            .filter(|&(_, &k)| k)
            .map(|(&i, _)| i)
            .collect();
        if kept.len() < 3 || best.as_ref().is_some_and(|b| b.len() <= kept.len()) {
            continue;
        }
        kept.sort_unstable();
        let points: Vec<Point> = kept.iter().map(|&i| v[i]).collect();
        if geometry::signed_area(&points) > 0.0
            && geometry::first_self_intersection(&points).is_none()
        {
            best = Some(kept);
        }
    }
    match best {
        Some(kept) => {
            let points: Vec<Point> = kept.iter().map(|&i| v[i]).collect();
            let area = geometry::signed_area(&points);
            Filtered {
                polygon: Polygon::from_ccw_parts(points, area),
                kept,
                tolerance,
            }
        }
        // Not reachable for a valid input at d = 0, but never worse than the input.
        None => Filtered {
            polygon: polygon.clone(),
            kept: (0..n).collect(),
            tolerance,
        },
    }
}

/// Marks in `keep` (parallel to `chain`) the vertices RDP keeps.
fn rdp(v: &[Point], chain: &[usize], threshold: f64, keep: &mut [bool]) {
    let m = chain.len();
    keep[..m].fill(false);
    keep[0] = true;
    keep[m - 1] = true;
    let mut stack = vec![(0usize, m - 1)];
    while let Some((lo, hi)) = stack.pop() {
        if hi <= lo + 1 {
            continue;
        }
        let (a, b) = (v[chain[lo]], v[chain[hi]]);
        let (mut far, mut far_d) = (lo, -1.0);
        for (j, &idx) in chain.iter().enumerate().take(hi).skip(lo + 1) {
            let d = geometry::point_segment_distance(v[idx], a, b);
            if d > far_d {
                far = j;
                far_d = d;
            }
        }
        if far_d > threshold {
            keep[far] = true;
            stack.push((lo, far));
            stack.push((far, hi));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn poly(c: &[(f64, f64)]) -> Polygon {
        Polygon::new(&c.iter().map(|&(x, y)| Point::new(x, y)).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn zero_distance_merges_only_collinear_vertices() {
        let p = poly(&[
            (0.0, 0.0),
            (5.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (5.0, 10.5),
            (0.0, 10.0),
        ]);
        let f = filter_polygon(&p, 0.0);
        assert_eq!(f.kept, vec![0, 2, 3, 4, 5]);
    }

    #[test]
    fn a_cut_through_a_collinear_vertex_still_merges_it() {
        // Vertex 0 sits in the middle of the bottom edge: only cuts that do not
        // keep it as a chain end can drop it.
        let p = poly(&[
            (5.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (0.0, 10.0),
            (0.0, 0.0),
        ]);
        assert_eq!(filter_polygon(&p, 0.0).polygon.len(), 4);
    }

    #[test]
    fn small_bumps_are_removed_at_a_larger_distance() {
        let p = poly(&[
            (0.0, 0.0),
            (50.0, 1.0),
            (100.0, 0.0),
            (100.0, 100.0),
            (0.0, 100.0),
        ]);
        assert_eq!(filter_polygon(&p, 0.0).polygon.len(), 5);
        assert_eq!(filter_polygon(&p, 0.02).polygon.len(), 4);
    }

    #[test]
    fn dense_outlines_try_evenly_spaced_cuts() {
        assert_eq!(cuts(5), vec![0, 1, 2, 3, 4]);
        let dense = cuts(10_000);
        assert_eq!(dense.len(), DENSE_CUTS);
        assert_eq!(dense[0], 0);
        assert!(dense.windows(2).all(|w| w[1] - w[0] == 625));
        // A dense circle keeps every vertex at d = 0 and loses most at d = 0.01.
        let circle: Vec<Point> = (0..5000)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 5000.0;
                Point::new(100.0 * a.cos(), 100.0 * a.sin())
            })
            .collect();
        let p = Polygon::new(&circle).unwrap();
        assert_eq!(filter_polygon(&p, 0.0).polygon.len(), 5000);
        let coarse = filter_polygon(&p, 0.01);
        assert!(coarse.polygon.len() < 100, "{}", coarse.polygon.len());
    }

    #[test]
    fn tolerance_is_a_fraction_of_the_max_radius() {
        let p = poly(&[(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]);
        assert!((filter_polygon(&p, 0.5).tolerance - 0.5 * 2f64.sqrt()).abs() < 1e-12);
    }
}
