//! Comparing outlines: the Hausdorff distance between polygon boundaries.

use pushgrasp_core::Point;
use pushgrasp_core::geometry::point_segment_distance;

/// Distance from `p` to the closed boundary through `polygon`'s vertices.
pub fn distance_to_boundary(p: Point, polygon: &[Point]) -> f64 {
    let n = polygon.len();
    (0..n)
        .map(|i| point_segment_distance(p, polygon[i], polygon[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}

/// Largest distance from a point of `a`'s boundary to `b`'s boundary.
///
/// `a`'s boundary is sampled at every vertex and at spacing at most `step`
/// along each edge; each sample's distance to `b` is exact (point to
/// segment). The result is below the true directed distance by at most
/// `step / 2`.
pub fn directed_hausdorff(a: &[Point], b: &[Point], step: f64) -> f64 {
    let n = a.len();
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        1.0
    };
    let mut worst: f64 = 0.0;
    for i in 0..n {
        let (p, q) = (a[i], a[(i + 1) % n]);
        let len = (q - p).norm();
        let samples = ((len / step).ceil() as usize).max(1);
        for k in 0..samples {
            let t = k as f64 / samples as f64;
            worst = worst.max(distance_to_boundary(p + (q - p) * t, b));
        }
    }
    worst
}

/// Symmetric Hausdorff distance between the boundaries of two polygons (as
/// vertex lists, closed implicitly), by [`directed_hausdorff`] both ways.
///
/// ```
/// use pushgrasp_core::Point;
/// use pushgrasp_vision::metrics::hausdorff;
/// let square = [Point::new(0.0, 0.0), Point::new(10.0, 0.0), Point::new(10.0, 10.0), Point::new(0.0, 10.0)];
/// let bigger = [Point::new(-1.0, -1.0), Point::new(11.0, -1.0), Point::new(11.0, 11.0), Point::new(-1.0, 11.0)];
/// let d = hausdorff(&square, &bigger, 0.01);
/// assert!((d - 2f64.sqrt()).abs() < 1e-9); // corner to corner
/// ```
pub fn hausdorff(a: &[Point], b: &[Point], step: f64) -> f64 {
    directed_hausdorff(a, b, step).max(directed_hausdorff(b, a, step))
}
