//! Small planar-geometry helpers shared by the planner.
//!
//! Points and vectors are nalgebra types; the helpers here are the few
//! predicates the planner needs in its inner loops, written out so they stay
//! branch-light and allocation-free.

use nalgebra::{Point2, Vector2};

/// A point in the part's plane, in polygon units.
pub type Point = Point2<f64>;
/// A displacement or direction in the part's plane.
pub type Vector = Vector2<f64>;

/// The z component of the cross product `a x b`.
#[inline]
pub fn cross(a: Vector, b: Vector) -> f64 {
    a.x * b.y - a.y * b.x
}

/// `v` rotated by +90 degrees (counter-clockwise).
#[inline]
pub fn perp(v: Vector) -> Vector {
    Vector::new(-v.y, v.x)
}

/// `v` rotated counter-clockwise by `angle` radians.
#[inline]
pub fn rotate(v: Vector, angle: f64) -> Vector {
    let (s, c) = angle.sin_cos();
    Vector::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Signed angle in radians (-pi, pi] that rotates direction `from` onto `to`.
#[inline]
pub fn signed_angle(from: Vector, to: Vector) -> f64 {
    cross(from, to).atan2(from.dot(&to))
}

/// Distance from `p` to the closed segment `[a, b]`.
pub fn point_segment_distance(p: Point, a: Point, b: Point) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 == 0.0 {
        return (p - a).norm();
    }
    let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

/// Orientation of the triangle `(a, b, c)`: twice its signed area.
#[inline]
pub fn orient(a: Point, b: Point, c: Point) -> f64 {
    cross(b - a, c - a)
}

/// Whether the closed segments `[a, b]` and `[c, d]` share at least one point.
///
/// Exact for the inputs' floating-point values up to the sign of the
/// orientation determinants; collinear overlaps count as intersections.
pub fn segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    (d1 == 0.0 && on_segment(c, d, a))
        || (d2 == 0.0 && on_segment(c, d, b))
        || (d3 == 0.0 && on_segment(a, b, c))
        || (d4 == 0.0 && on_segment(a, b, d))
}

/// For `p` collinear with `[a, b]`: whether it lies within the segment's box.
#[inline]
fn on_segment(a: Point, b: Point, p: Point) -> bool {
    p.x >= a.x.min(b.x) && p.x <= a.x.max(b.x) && p.y >= a.y.min(b.y) && p.y <= a.y.max(b.y)
}

/// Signed area of a closed polygon given by its vertices (positive when CCW).
pub fn signed_area(vertices: &[Point]) -> f64 {
    let n = vertices.len();
    let mut twice = 0.0;
    for i in 0..n {
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
        twice += a.x * b.y - b.x * a.y;
    }
    0.5 * twice
}

/// Area centroid of a closed polygon with non-zero area.
pub fn area_centroid(vertices: &[Point]) -> Point {
    let n = vertices.len();
    // Shift to the first vertex to keep the sums well conditioned far from the origin.
    let o = vertices[0];
    let (mut cx, mut cy, mut twice) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let a = vertices[i] - o;
        let b = vertices[(i + 1) % n] - o;
        let w = a.x * b.y - b.x * a.y;
        twice += w;
        cx += (a.x + b.x) * w;
        cy += (a.y + b.y) * w;
    }
    Point::new(o.x + cx / (3.0 * twice), o.y + cy / (3.0 * twice))
}

/// Whether `p` lies strictly inside the closed polygon (even-odd rule).
pub fn point_in_polygon(p: Point, vertices: &[Point]) -> bool {
    let n = vertices.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (vertices[i], vertices[j]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// The first pair of edges `(i, j)`, `i < j`, of a closed polygon that are not
/// neighbours and still touch, or neighbours that fold back onto each other.
///
/// Edge `i` joins vertex `i` to vertex `i + 1 (mod n)`. Returns `None` for a
/// simple polygon. Small polygons are tested pair by pair
/// ([`first_self_intersection_quadratic`]); larger ones through a uniform grid
/// of edge bounding boxes, which tests only pairs whose boxes share a cell:
/// two closed segments that share a point have overlapping boxes, and the
/// cell of a point of that overlap is in both edges' cell ranges because the
/// cell index is monotone in each coordinate. For dense outlines this is
/// close to linear time.
pub fn first_self_intersection(vertices: &[Point]) -> Option<(usize, usize)> {
    if vertices.len() <= GRID_THRESHOLD {
        first_self_intersection_small(vertices)
    } else {
        first_self_intersection_grid(vertices)
    }
}

/// Whether the closed polygon `vertices` is not simple: exactly
/// `first_self_intersection(vertices).is_some()`, but a badly tangled outline
/// (a dense one under noise) is usually caught by a first pass over pairs of
/// nearby edges, before any grid is built.
pub fn is_self_intersecting(vertices: &[Point]) -> bool {
    let n = vertices.len();
    if n > GRID_THRESHOLD {
        for j in 1..n {
            if newest_edge_conflicts(&vertices[..=j], j - 1, LOCAL_WINDOW) {
                return true;
            }
        }
    }
    first_self_intersection(vertices).is_some()
}

/// How many earlier edges [`is_self_intersecting`]'s first pass (and the
/// planner's abandoned draws) test each edge against.
pub const LOCAL_WINDOW: usize = 8;

/// For the open chain `prefix` (vertices `0..=m`), whether its last edge
/// `m - 1` (from vertex `m - 1` to `m`) conflicts, in the sense of
/// [`first_self_intersection`], with one of the `window` edges before it.
/// `last` must be `m - 1`. Every edge of the chain is also an edge of any
/// closed polygon that begins with it and has more than `m + 1` vertices, and
/// the pairs tested here are never that polygon's closing pair, so a conflict
/// found here is one of the closed polygon's.
pub fn newest_edge_conflicts(prefix: &[Point], last: usize, window: usize) -> bool {
    if prefix.len() < 3 || last + 2 != prefix.len() {
        return false;
    }
    (last.saturating_sub(window)..last).any(|i| edges_conflict(prefix, i, last))
}

/// Below this many edges the pairwise test is faster than building a grid.
const GRID_THRESHOLD: usize = 64;

/// The reference: [`first_self_intersection`] by testing every pair, O(n^2).
pub fn first_self_intersection_quadratic(vertices: &[Point]) -> Option<(usize, usize)> {
    let n = vertices.len();
    for i in 0..n {
        for j in (i + 1)..n {
            if edges_conflict(vertices, i, j) {
                return Some((i, j));
            }
        }
    }
    None
}

/// [`first_self_intersection_quadratic`] for at most [`GRID_THRESHOLD`]
/// vertices, with each edge's bounding box computed once: two closed
/// segments that share a point have overlapping boxes, so a pair of
/// non-neighbours whose boxes are apart needs no orientation test. Every
/// perturbation is tested, twice (when drawn and when evaluated), so this is
/// on the planner's hot path.
fn first_self_intersection_small(vertices: &[Point]) -> Option<(usize, usize)> {
    let n = vertices.len();
    let mut boxes = [[0.0f64; 4]; GRID_THRESHOLD];
    for (i, (a, slot)) in vertices.iter().zip(boxes.iter_mut()).enumerate() {
        let b = vertices[(i + 1) % n];
        *slot = [a.x.min(b.x), a.x.max(b.x), a.y.min(b.y), a.y.max(b.y)];
    }
    for (i, &[x0, x1, y0, y1]) in boxes[..n].iter().enumerate() {
        for (j, &[u0, u1, v0, v1]) in boxes[..n].iter().enumerate().skip(i + 1) {
            // Neighbours share a vertex, so their boxes are never apart.
            let apart = u0 > x1 || x0 > u1 || v0 > y1 || y0 > v1;
            if !apart && edges_conflict(vertices, i, j) {
                return Some((i, j));
            }
        }
    }
    None
}

/// The pairs of edges of a small outline (3 to [`GRID_THRESHOLD`] vertices)
/// in the order of how far apart their bounding boxes are, for testing
/// perturbations of that outline for simplicity.
///
/// A perturbation that moves no vertex farther than `m` along either axis
/// grows every edge's box by at most `m` on each side, so two edges whose
/// boxes were more than `2 m` apart still have boxes apart, and
/// [`is_self_intersecting`] passes over such a pair without testing it.
/// [`NearEdgePairs::is_self_intersecting`] therefore tests only the pairs
/// nearer than that, the first few of the list, and gives exactly
/// [`is_self_intersecting`]'s answer. At the default noise a 16-edge part
/// keeps about six of its 104 pairs of non-neighbours (and its 16 pairs of
/// neighbours); every perturbation is tested, so this is on the planner's
/// hot path for the adaptive runs, which evaluate few grasps per
/// perturbation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NearEdgePairs {
    /// `(gap, i, j)` for every pair of edges `i < j` that are not
    /// neighbours, by ascending gap: how far apart the two nominal boxes are
    /// along the axis where they are farthest apart (zero or negative for
    /// boxes that meet). Empty for an outline this does not serve.
    pairs: Vec<(f64, u16, u16)>,
    /// The nominal outline's largest coordinate magnitude, which scales the
    /// allowance for rounding (see [`NearEdgePairs::is_self_intersecting`]).
    extent: f64,
}

impl NearEdgePairs {
    /// The pairs of `nominal`'s edges; empty (every test falls back to
    /// [`is_self_intersecting`]) for outlines with fewer than 3 or more than
    /// [`GRID_THRESHOLD`] vertices, or with a coordinate that is not finite.
    pub fn new(nominal: &[Point]) -> NearEdgePairs {
        let n = nominal.len();
        let finite = nominal.iter().all(|p| p.x.is_finite() && p.y.is_finite());
        if !(3..=GRID_THRESHOLD).contains(&n) || !finite {
            return NearEdgePairs::default();
        }
        let boxes: Vec<[f64; 4]> = (0..n)
            .map(|i| {
                let (a, b) = (nominal[i], nominal[(i + 1) % n]);
                [a.x.min(b.x), a.x.max(b.x), a.y.min(b.y), a.y.max(b.y)]
            })
            .collect();
        let mut pairs = Vec::with_capacity(n * (n - 1) / 2);
        for (i, &[x0, x1, y0, y1]) in boxes.iter().enumerate() {
            for (j, &[u0, u1, v0, v1]) in boxes.iter().enumerate().skip(i + 1) {
                if j == i + 1 || (i == 0 && j == n - 1) {
                    continue;
                }
                let gap = (u0 - x1).max(x0 - u1).max(v0 - y1).max(y0 - v1);
                // n <= GRID_THRESHOLD, so the indices fit.
                pairs.push((gap, i as u16, j as u16));
            }
        }
        pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let extent = nominal
            .iter()
            .map(|p| p.x.abs().max(p.y.abs()))
            .fold(0.0, f64::max);
        NearEdgePairs { pairs, extent }
    }

    /// Whether `vertices`, a perturbation of the outline `nominal` these
    /// pairs were made for (its vertices moved, in the same order), is not
    /// simple: exactly [`is_self_intersecting`]`(vertices)`. Any other input
    /// (another vertex count, pairs made for no outline) gets that function's
    /// answer directly.
    pub fn is_self_intersecting(&self, nominal: &[Point], vertices: &[Point]) -> bool {
        let n = vertices.len();
        if self.pairs.is_empty() || n != nominal.len() || n > GRID_THRESHOLD {
            return is_self_intersecting(vertices);
        }
        // The displacement bound. A coordinate that is not finite (or a
        // difference that overflows) leaves the answer to the full search.
        let mut reach = 0.0f64;
        for (p, q) in vertices.iter().zip(nominal) {
            let (dx, dy) = ((p.x - q.x).abs(), (p.y - q.y).abs());
            if !(dx <= f64::MAX && dy <= f64::MAX) {
                return is_self_intersecting(vertices);
            }
            // Plain comparisons: both are numbers here.
            if dx > reach {
                reach = dx;
            }
            if dy > reach {
                reach = dy;
            }
        }
        // The gaps and `reach` are rounded, by a few units in the last place
        // of the coordinates; the allowance is many times that.
        let limit = 2.0 * reach + 1e-9 * (1.0 + self.extent + reach);
        // Neighbours first, as `edges_conflict` tests them: they always share
        // a point, so no distance spares them.
        for i in 0..n - 1 {
            let q = vertices[if i + 2 >= n { i + 2 - n } else { i + 2 }];
            if folds_back(vertices[i], vertices[i + 1], q) {
                return true;
            }
        }
        if folds_back(vertices[1], vertices[0], vertices[n - 1]) {
            return true;
        }
        // Then the other pairs near enough, with the full search's box test.
        for &(gap, i, j) in &self.pairs {
            if gap > limit {
                break;
            }
            let (i, j) = (usize::from(i), usize::from(j));
            let (a, b) = (vertices[i], vertices[if i + 1 == n { 0 } else { i + 1 }]);
            let (c, d) = (vertices[j], vertices[if j + 1 == n { 0 } else { j + 1 }]);
            let apart = c.x.min(d.x) > a.x.max(b.x)
                || a.x.min(b.x) > c.x.max(d.x)
                || c.y.min(d.y) > a.y.max(b.y)
                || a.y.min(b.y) > c.y.max(d.y);
            if !apart && segments_intersect(a, b, c, d) {
                return true;
            }
        }
        false
    }
}

/// Whether edges `i < j` of the closed polygon are bad: non-neighbours that
/// touch, or neighbours that overlap along a common line (a fold-back spike).
#[inline]
fn edges_conflict(vertices: &[Point], i: usize, j: usize) -> bool {
    let n = vertices.len();
    let (a, b) = (vertices[i], vertices[(i + 1) % n]);
    let (c, d) = (vertices[j], vertices[(j + 1) % n]);
    let adjacent_after = j == i + 1;
    let adjacent_before = i == 0 && j == n - 1;
    if adjacent_after || adjacent_before {
        // Neighbours share one vertex; they are bad only if they overlap
        // along a common line (a fold-back spike).
        return if adjacent_after {
            folds_back(a, b, d)
        } else {
            folds_back(b, a, c)
        };
    }
    segments_intersect(a, b, c, d)
}

/// Whether the edges `p`-`shared` and `shared`-`q` overlap along a common
/// line: the outline folds back on itself at `shared` (a spike).
#[inline]
fn folds_back(p: Point, shared: Point, q: Point) -> bool {
    orient(p, shared, q) == 0.0 && (p - shared).dot(&(q - shared)) > 0.0
}

/// [`first_self_intersection`] through a uniform grid over the outline's bounding box.
fn first_self_intersection_grid(vertices: &[Point]) -> Option<(usize, usize)> {
    let n = vertices.len();
    let (mut lo, mut hi) = (vertices[0], vertices[0]);
    for v in vertices {
        lo = Point::new(lo.x.min(v.x), lo.y.min(v.y));
        hi = Point::new(hi.x.max(v.x), hi.y.max(v.y));
    }
    let (width, height) = (hi.x - lo.x, hi.y - lo.y);
    if !(width.is_finite() && height.is_finite()) {
        return first_self_intersection_quadratic(vertices);
    }
    // About one cell per edge, square cells, at least one cell per axis.
    let side = ((width * height) / n as f64).sqrt();
    let cells_along = |extent: f64| -> usize {
        if side > 0.0 {
            ((extent / side).ceil() as usize).clamp(1, 4 * n)
        } else {
            1
        }
    };
    let (cols, rows) = (cells_along(width), cells_along(height));
    let (sx, sy) = (
        cols as f64 / width.max(f64::MIN_POSITIVE),
        rows as f64 / height.max(f64::MIN_POSITIVE),
    );
    // Monotone in x (and y): the property the correctness argument rests on.
    let cell_x = |x: f64| (((x - lo.x) * sx) as usize).min(cols - 1);
    let cell_y = |y: f64| (((y - lo.y) * sy) as usize).min(rows - 1);
    let edge_cells = |i: usize| {
        let (a, b) = (vertices[i], vertices[(i + 1) % n]);
        (
            cell_x(a.x.min(b.x)),
            cell_x(a.x.max(b.x)),
            cell_y(a.y.min(b.y)),
            cell_y(a.y.max(b.y)),
        )
    };
    // Bucket the edges by cell (counting sort: offsets, then fill).
    let mut start = vec![0u32; cols * rows + 1];
    for i in 0..n {
        let (x0, x1, y0, y1) = edge_cells(i);
        for y in y0..=y1 {
            for x in x0..=x1 {
                start[y * cols + x + 1] += 1;
            }
        }
    }
    for c in 1..start.len() {
        start[c] += start[c - 1];
    }
    let mut fill = start.clone();
    let mut members = vec![0u32; start[cols * rows] as usize];
    for i in 0..n {
        let (x0, x1, y0, y1) = edge_cells(i);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let slot = &mut fill[y * cols + x];
                members[*slot as usize] = i as u32;
                *slot += 1;
            }
        }
    }
    // For each edge in order, the smallest later edge it conflicts with.
    let mut stamp = vec![u32::MAX; n];
    for i in 0..n {
        // Neighbours share a vertex, hence a cell: they are tested here too.
        let mut first: Option<usize> = None;
        let (x0, x1, y0, y1) = edge_cells(i);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let cell = y * cols + x;
                for &j in &members[start[cell] as usize..start[cell + 1] as usize] {
                    let j = j as usize;
                    if j <= i || stamp[j] == i as u32 || first.is_some_and(|f| j >= f) {
                        continue;
                    }
                    stamp[j] = i as u32;
                    if edges_conflict(vertices, i, j) {
                        first = Some(j);
                    }
                }
            }
        }
        if let Some(j) = first {
            return Some((i, j));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point {
        Point::new(x, y)
    }

    #[test]
    fn crossing_segments_intersect() {
        assert!(segments_intersect(
            p(0.0, 0.0),
            p(2.0, 2.0),
            p(0.0, 2.0),
            p(2.0, 0.0)
        ));
    }

    #[test]
    fn disjoint_segments_do_not_intersect() {
        assert!(!segments_intersect(
            p(0.0, 0.0),
            p(1.0, 0.0),
            p(0.0, 1.0),
            p(1.0, 1.0)
        ));
    }

    #[test]
    fn touching_endpoint_counts_as_intersection() {
        assert!(segments_intersect(
            p(0.0, 0.0),
            p(1.0, 0.0),
            p(1.0, 0.0),
            p(1.0, 1.0)
        ));
    }

    #[test]
    fn unit_square_area_and_centroid() {
        let sq = [p(0.0, 0.0), p(1.0, 0.0), p(1.0, 1.0), p(0.0, 1.0)];
        assert_eq!(signed_area(&sq), 1.0);
        assert_eq!(area_centroid(&sq), p(0.5, 0.5));
        assert!(point_in_polygon(p(0.5, 0.5), &sq));
        assert!(!point_in_polygon(p(1.5, 0.5), &sq));
    }

    #[test]
    fn bow_tie_is_self_intersecting() {
        let bow = [p(0.0, 0.0), p(1.0, 1.0), p(1.0, 0.0), p(0.0, 1.0)];
        assert_eq!(first_self_intersection(&bow), Some((0, 2)));
    }

    #[test]
    fn fold_back_spike_is_self_intersecting() {
        let spike = [p(0.0, 0.0), p(2.0, 0.0), p(1.0, 0.0), p(1.0, 1.0)];
        assert!(first_self_intersection(&spike).is_some());
    }

    #[test]
    fn signed_angle_is_ccw_positive() {
        let a = signed_angle(Vector::new(1.0, 0.0), Vector::new(0.0, 1.0));
        assert!((a - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
    }
}
