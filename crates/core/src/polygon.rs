//! Validated simple polygons: the planner's model of an extruded part outline.

use crate::geometry::{self, Point};

/// Why a list of vertices is not a usable part outline.
///
/// Vertex and edge numbers refer to the caller's input order, counting from 0;
/// edge `i` runs from vertex `i` to the next distinct vertex.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PolygonError {
    #[error("a polygon needs at least 3 vertices, got {count}")]
    TooFewVertices { count: usize },
    #[error("vertex {vertex} has a non-finite coordinate ({x}, {y})")]
    NonFinite { vertex: usize, x: f64, y: f64 },
    #[error(
        "vertex {vertex} at ({x:e}, {y:e}) is out of range: coordinates must lie within \
         ±{limit:e}, beyond which areas and squared distances overflow or lose all precision; \
         express the part in a smaller unit or move it nearer the origin"
    )]
    OutOfRange {
        vertex: usize,
        x: f64,
        y: f64,
        limit: f64,
    },
    #[error(
        "only {distinct} distinct vertices remain after merging repeated consecutive vertices; \
         a polygon needs at least 3"
    )]
    TooFewDistinctVertices { distinct: usize },
    #[error(
        "the polygon is not simple: edge {first_edge} (from vertex {first_edge}) and edge \
         {second_edge} (from vertex {second_edge}) touch or cross"
    )]
    SelfIntersection {
        first_edge: usize,
        second_edge: usize,
    },
    #[error("the polygon has zero area (|area| = {area:e}); its vertices are collinear")]
    ZeroArea { area: f64 },
}

/// The largest accepted coordinate magnitude, in polygon units. Products of
/// two coordinates (areas, squared distances) stay far from overflow, and a
/// part a kilometre wide still has sub-micrometre resolution in nanometres.
pub const MAX_COORDINATE: f64 = 1e12;

/// What validation changed in the caller's input (reported, never silent).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InputReport {
    /// Number of repeated consecutive vertices that were merged.
    pub merged_duplicates: usize,
    /// Whether the input was clockwise and was reversed to counter-clockwise.
    pub reversed: bool,
}

/// A simple polygon with counter-clockwise vertices and non-zero area.
///
/// Construction validates the outline; everything derived from it (area,
/// centroid, radius, diameter) is computed once.
///
/// ```
/// use pushgrasp_core::{Point, Polygon};
/// let square = Polygon::new(&[
///     Point::new(0.0, 0.0), Point::new(0.0, 2.0), Point::new(2.0, 2.0), Point::new(2.0, 0.0),
/// ]).unwrap();
/// assert_eq!(square.area(), 4.0);          // the clockwise input was reversed
/// assert_eq!(square.centroid(), Point::new(1.0, 1.0));
/// assert!((square.max_radius() - 2f64.sqrt()).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Polygon {
    vertices: Vec<Point>,
    area: f64,
    centroid: Point,
    max_radius: f64,
    max_diameter: f64,
}

impl Polygon {
    /// Validates `input` (any orientation) into a counter-clockwise polygon.
    pub fn new(input: &[Point]) -> Result<Polygon, PolygonError> {
        Self::validate(input).map(|(polygon, _)| polygon)
    }

    /// Like [`Polygon::new`], also telling what was merged or reversed.
    pub fn validate(input: &[Point]) -> Result<(Polygon, InputReport), PolygonError> {
        if input.len() < 3 {
            return Err(PolygonError::TooFewVertices { count: input.len() });
        }
        if let Some((i, v)) = input
            .iter()
            .enumerate()
            .find(|(_, v)| !(v.x.is_finite() && v.y.is_finite()))
        {
            return Err(PolygonError::NonFinite {
                vertex: i,
                x: v.x,
                y: v.y,
            });
        }
        if let Some((i, v)) = input
            .iter()
            .enumerate()
            .find(|(_, v)| v.x.abs().max(v.y.abs()) > MAX_COORDINATE)
        {
            return Err(PolygonError::OutOfRange {
                vertex: i,
                x: v.x,
                y: v.y,
                limit: MAX_COORDINATE,
            });
        }
        // Merge repeated consecutive vertices (including a closing repeat of the first).
        let mut kept: Vec<(usize, Point)> = Vec::with_capacity(input.len());
        for (i, &v) in input.iter().enumerate() {
            if kept.last().is_none_or(|&(_, last)| last != v) {
                kept.push((i, v));
            }
        }
        while kept.len() > 1 && kept[0].1 == kept[kept.len() - 1].1 {
            kept.pop();
        }
        let merged_duplicates = input.len() - kept.len();
        if kept.len() < 3 {
            return Err(PolygonError::TooFewDistinctVertices {
                distinct: kept.len(),
            });
        }
        let mut vertices: Vec<Point> = kept.iter().map(|&(_, v)| v).collect();
        let scale = bounding_extent(&vertices);
        if all_collinear(&vertices, scale) {
            return Err(PolygonError::ZeroArea {
                area: geometry::signed_area(&vertices),
            });
        }
        if let Some((a, b)) = geometry::first_self_intersection(&vertices) {
            return Err(PolygonError::SelfIntersection {
                first_edge: kept[a].0,
                second_edge: kept[b].0,
            });
        }
        let mut area = geometry::signed_area(&vertices);
        if area.is_nan() || area.abs() <= 1e-12 * scale * scale {
            return Err(PolygonError::ZeroArea { area });
        }
        let reversed = area < 0.0;
        if reversed {
            vertices.reverse();
            area = -area;
        }
        Ok((
            Self::from_ccw_parts(vertices, area),
            InputReport {
                merged_duplicates,
                reversed,
            },
        ))
    }

    /// Builds from vertices already known to be simple and counter-clockwise.
    pub(crate) fn from_ccw_parts(vertices: Vec<Point>, area: f64) -> Polygon {
        let centroid = geometry::area_centroid(&vertices);
        let max_radius = vertices
            .iter()
            .map(|v| (v - centroid).norm())
            .fold(0.0, f64::max);
        let max_diameter = max_vertex_distance(&vertices);
        Polygon {
            vertices,
            area,
            centroid,
            max_radius,
            max_diameter,
        }
    }

    /// The vertices, counter-clockwise, without a closing repeat.
    pub fn vertices(&self) -> &[Point] {
        &self.vertices
    }

    /// Number of vertices (and of edges).
    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Always false: a valid polygon has at least three vertices.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Vertex `i`, with the index taken modulo the vertex count.
    pub fn vertex(&self, i: usize) -> Point {
        self.vertices[i % self.vertices.len()]
    }

    /// Edge `i` as `(start, end)`: from vertex `i` to vertex `i + 1`.
    pub fn edge(&self, i: usize) -> (Point, Point) {
        (self.vertex(i), self.vertex(i + 1))
    }

    /// Iterator over the edges `(start, end)`, edge 0 first.
    pub fn edges(&self) -> impl Iterator<Item = (Point, Point)> + '_ {
        (0..self.len()).map(|i| self.edge(i))
    }

    /// Enclosed area (positive).
    pub fn area(&self) -> f64 {
        self.area
    }

    /// Area centroid: the default nominal centre of mass.
    pub fn centroid(&self) -> Point {
        self.centroid
    }

    /// R_max: largest distance from the area centroid to a vertex.
    pub fn max_radius(&self) -> f64 {
        self.max_radius
    }

    /// D_max: largest distance between two vertices.
    pub fn max_diameter(&self) -> f64 {
        self.max_diameter
    }

    /// Perimeter length.
    pub fn perimeter(&self) -> f64 {
        self.edges().map(|(a, b)| (b - a).norm()).sum()
    }

    /// Whether `p` lies strictly inside.
    pub fn contains(&self, p: Point) -> bool {
        geometry::point_in_polygon(p, &self.vertices)
    }

    /// The convex hull's vertices, counter-clockwise (Andrew's monotone chain).
    pub fn convex_hull(&self) -> Vec<Point> {
        let mut points = self.vertices.clone();
        points.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
        points.dedup();
        let mut hull: Vec<Point> = Vec::with_capacity(points.len() + 1);
        for pass in 0..2 {
            let start = hull.len();
            for &p in &points {
                while hull.len() >= start + 2
                    && geometry::orient(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
                {
                    hull.pop();
                }
                hull.push(p);
            }
            hull.pop();
            if pass == 0 {
                points.reverse();
            }
        }
        hull
    }

    /// How far `p` lies outside the convex hull (0 inside or on it).
    ///
    /// A centre of mass outside the hull is physically impossible: every
    /// mass distribution over the part has its centre inside the hull.
    ///
    /// ```
    /// use pushgrasp_core::{Point, Polygon};
    /// let square = Polygon::new(&[
    ///     Point::new(0.0, 0.0), Point::new(2.0, 0.0), Point::new(2.0, 2.0), Point::new(0.0, 2.0),
    /// ]).unwrap();
    /// assert_eq!(square.distance_outside_hull(Point::new(1.0, 1.0)), 0.0);
    /// assert_eq!(square.distance_outside_hull(Point::new(5.0, 1.0)), 3.0);
    /// ```
    pub fn distance_outside_hull(&self, p: Point) -> f64 {
        let hull = self.convex_hull();
        let n = hull.len();
        let inside = (0..n).all(|i| geometry::orient(hull[i], hull[(i + 1) % n], p) >= 0.0);
        if inside {
            return 0.0;
        }
        (0..n)
            .map(|i| geometry::point_segment_distance(p, hull[i], hull[(i + 1) % n]))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Whether every vertex lies within a relative 1e-12 of one line.
fn all_collinear(vertices: &[Point], scale: f64) -> bool {
    let o = vertices[0];
    let far = vertices
        .iter()
        .copied()
        .max_by(|a, b| (a - o).norm_squared().total_cmp(&(b - o).norm_squared()))
        .unwrap_or(o);
    let len = (far - o).norm();
    len == 0.0
        || vertices
            .iter()
            .all(|&v| (geometry::orient(o, far, v) / len).abs() <= 1e-12 * scale)
}

fn bounding_extent(vertices: &[Point]) -> f64 {
    let (mut lo, mut hi) = (vertices[0], vertices[0]);
    for v in vertices {
        lo = Point::new(lo.x.min(v.x), lo.y.min(v.y));
        hi = Point::new(hi.x.max(v.x), hi.y.max(v.y));
    }
    (hi - lo).norm().max(f64::MIN_POSITIVE)
}

/// Up to this many vertices `D_max` is the largest distance over all pairs.
const ALL_PAIRS_DIAMETER_UP_TO: usize = 2048;

/// `D_max`: the largest distance between two vertices. Small outlines test
/// every pair; larger ones only the antipodal pairs of their convex hull (the
/// farthest pair of a point set is always one), found by rotating calipers.
pub(crate) fn max_vertex_distance(vertices: &[Point]) -> f64 {
    if vertices.len() <= ALL_PAIRS_DIAMETER_UP_TO {
        all_pairs_max_distance(vertices)
    } else {
        hull_max_distance(vertices)
    }
}

fn all_pairs_max_distance(vertices: &[Point]) -> f64 {
    let mut max: f64 = 0.0;
    for (i, a) in vertices.iter().enumerate() {
        for b in &vertices[i + 1..] {
            max = max.max((a - b).norm());
        }
    }
    max
}

/// The convex hull, counter-clockwise, without collinear points (monotone chain).
fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut sorted: Vec<Point> = points.to_vec();
    sorted.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    sorted.dedup();
    if sorted.len() < 3 {
        return sorted;
    }
    let mut hull: Vec<Point> = Vec::with_capacity(2 * sorted.len());
    for pass in 0..2 {
        let start = hull.len();
        let chain = |p: Point, hull: &mut Vec<Point>| {
            while hull.len() >= start + 2
                && geometry::orient(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        };
        if pass == 0 {
            sorted.iter().for_each(|&p| chain(p, &mut hull));
        } else {
            sorted.iter().rev().for_each(|&p| chain(p, &mut hull));
        }
        // The last point of each chain is the first of the next.
        hull.pop();
    }
    hull
}

fn hull_max_distance(vertices: &[Point]) -> f64 {
    let hull = convex_hull(vertices);
    let h = hull.len();
    if h < 3 {
        return all_pairs_max_distance(&hull);
    }
    let area = |i: usize, j: usize, k: usize| {
        geometry::orient(hull[i % h], hull[j % h], hull[k % h]).abs()
    };
    let mut max: f64 = 0.0;
    let mut j = 1;
    for i in 0..h {
        // Advance to the vertex farthest from the line of edge (i, i + 1).
        let mut steps = 0;
        while steps < h && area(i, i + 1, j + 1) > area(i, i + 1, j) {
            j += 1;
            steps += 1;
        }
        for (a, b) in [(i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)] {
            max = max.max((hull[a % h] - hull[b % h]).norm());
        }
    }
    max
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_diameter_equals_the_all_pairs_one() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for case in 0..200 {
            let n = 3 + case * 7 % 500;
            let points: Vec<Point> = (0..n)
                .map(|i| {
                    if case % 2 == 0 {
                        Point::new(rng.random::<f64>() * 300.0, rng.random::<f64>() * 100.0)
                    } else {
                        // On a wobbly circle: every point is (nearly) on the hull.
                        let t = std::f64::consts::TAU * i as f64 / n as f64;
                        let r = 100.0 + rng.random::<f64>();
                        Point::new(r * t.cos(), r * t.sin())
                    }
                })
                .collect();
            assert_eq!(
                hull_max_distance(&points),
                all_pairs_max_distance(&points),
                "case {case}"
            );
        }
    }

    #[test]
    fn huge_coordinates_are_out_of_range_not_collinear() {
        for big in [1e150, 1e300, 2e12] {
            let err = Polygon::new(&[
                Point::new(0.0, 0.0),
                Point::new(big, 0.0),
                Point::new(big, big),
            ])
            .unwrap_err();
            assert!(
                matches!(err, PolygonError::OutOfRange { vertex: 1, .. }),
                "{big}: {err}"
            );
            assert!(err.to_string().contains("out of range"), "{err}");
        }
        assert!(
            Polygon::new(&[
                Point::new(0.0, 0.0),
                Point::new(1e12, 0.0),
                Point::new(1e12, 1e12)
            ])
            .is_ok()
        );
    }

    #[test]
    fn hull_distance_of_an_l_shape() {
        let l = Polygon::new(&[
            Point::new(0.0, 0.0),
            Point::new(4.0, 0.0),
            Point::new(4.0, 1.0),
            Point::new(1.0, 1.0),
            Point::new(1.0, 4.0),
            Point::new(0.0, 4.0),
        ])
        .unwrap();
        // In the notch: outside the polygon but inside its hull.
        assert_eq!(l.distance_outside_hull(Point::new(2.0, 2.0)), 0.0);
        assert!((l.distance_outside_hull(Point::new(4.0, 4.0)) - 1.5 * 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(l.convex_hull().len(), 5);
    }

    fn pts(c: &[(f64, f64)]) -> Vec<Point> {
        c.iter().map(|&(x, y)| Point::new(x, y)).collect()
    }

    #[test]
    fn clockwise_input_is_reversed_and_reported() {
        let (poly, report) =
            Polygon::validate(&pts(&[(0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0)])).unwrap();
        assert!(report.reversed);
        assert!(geometry::signed_area(poly.vertices()) > 0.0);
    }

    #[test]
    fn repeated_and_closing_vertices_are_merged() {
        let input = pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 0.0)]);
        let (poly, report) = Polygon::validate(&input).unwrap();
        assert_eq!(poly.len(), 3);
        assert_eq!(report.merged_duplicates, 2);
    }

    #[test]
    fn too_few_vertices_is_an_error() {
        assert_eq!(
            Polygon::new(&pts(&[(0.0, 0.0), (1.0, 0.0)])),
            Err(PolygonError::TooFewVertices { count: 2 })
        );
    }

    #[test]
    fn nan_vertex_is_named() {
        let err = Polygon::new(&pts(&[(0.0, 0.0), (f64::NAN, 0.0), (1.0, 1.0)])).unwrap_err();
        assert!(matches!(err, PolygonError::NonFinite { vertex: 1, .. }));
    }

    #[test]
    fn bow_tie_names_the_crossing_edges_in_input_order() {
        let err = Polygon::new(&pts(&[
            (0.0, 0.0),
            (0.0, 0.0),
            (1.0, 1.0),
            (1.0, 0.0),
            (0.0, 1.0),
        ]))
        .unwrap_err();
        assert_eq!(
            err,
            PolygonError::SelfIntersection {
                first_edge: 0,
                second_edge: 3
            }
        );
    }

    #[test]
    fn collinear_points_have_zero_area() {
        let err = Polygon::new(&pts(&[(0.0, 0.0), (1.0, 1.0), (3.0, 3.0)])).unwrap_err();
        assert!(matches!(err, PolygonError::ZeroArea { .. }), "{err}");
    }

    #[test]
    fn diameter_and_radius_of_a_rectangle() {
        let poly = Polygon::new(&pts(&[(0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)])).unwrap();
        assert_eq!(poly.max_diameter(), 5.0);
        assert_eq!(poly.max_radius(), 2.5);
        assert_eq!(poly.perimeter(), 14.0);
    }
}
