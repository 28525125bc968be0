//! Part mask -> raw pixel contour -> `S_I` -> `S_0`.

use std::collections::HashMap;

use image::GrayImage;
use imageproc::contours::{BorderType, find_contours};
use pushgrasp_core::{Point, Polygon, Vector, filter_polygon};

use crate::error::VisionError;
use crate::options::Boundary;

/// The outlines, in the output frame but still in pixel units.
#[derive(Debug, Clone)]
pub(crate) struct Outline {
    /// Points of the traced outer border (pixel centres, one per boundary
    /// pixel visit).
    pub traced_points: usize,
    /// After removing spurs and pinched-off loops and merging collinear
    /// runs.
    pub raw: Polygon,
    /// `S_I`: after the staircase reduction, the edge fit and the half-pixel
    /// offset.
    pub input: Polygon,
    /// The convention `input` follows (the requested one, unless the offset
    /// outline was not simple).
    pub boundary: Boundary,
    /// Whether `input`'s vertices come from fitted edge lines.
    pub edges_fitted: bool,
    /// The staircase tolerance used, in pixels.
    pub staircase_px: f64,
    /// `S_0 = filter(S_I, d_I)`.
    pub nominal: Polygon,
}

/// How the reduced outline is finished.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Finish {
    /// `None`: automatic, see [`auto_staircase`].
    pub staircase_px: Option<f64>,
    pub input_filter: f64,
    pub boundary: Boundary,
    pub fit_edges: bool,
}

/// Traces the outer border of the blob in `mask` and reduces it. `origin`
/// is the mask's offset in the image and `image_height` the image's height,
/// for the y-up frame.
pub(crate) fn outline(
    mask: &GrayImage,
    origin: (u32, u32),
    image_height: u32,
    finish: Finish,
) -> Result<Outline, VisionError> {
    let contours = find_contours::<i32>(mask);
    let border = contours
        .iter()
        .filter(|c| c.border_type == BorderType::Outer && c.parent.is_none())
        .max_by_key(|c| c.points.len())
        .map(|c| c.points.iter().map(|p| (p.x, p.y)).collect::<Vec<_>>())
        .unwrap_or_default();
    let traced_points = border.len();
    let (ox, oy) = (f64::from(origin.0), f64::from(origin.1));
    let h = f64::from(image_height);
    let frame =
        |(c, r): (i32, i32)| Point::new(ox + f64::from(c) + 0.5, h - (oy + f64::from(r)) - 0.5);

    // The main loop, counter-clockwise in the output frame.
    let mut main = largest_loop(&border);
    let mut chain: Vec<Point> = main.iter().map(|&q| frame(q)).collect();
    if pushgrasp_core::geometry::signed_area(&chain) < 0.0 {
        main.reverse();
        chain.reverse();
    }
    let corners = corner_indices(&main);
    let vertices: Vec<Point> = corners.iter().map(|&i| chain[i]).collect();
    let (raw, report) = Polygon::validate(&vertices)?;
    // Indices into `chain` of `raw`'s vertices, when validation kept them as
    // they were (it always does for a traced loop; anything else skips the fit).
    let raw_in_chain = (!report.reversed && report.merged_duplicates == 0).then_some(&corners);

    let staircase_px = finish
        .staircase_px
        .unwrap_or_else(|| auto_staircase(raw.max_radius()));
    let (centred, kept) = if staircase_px > 0.0 {
        let f = filter_polygon(&raw, staircase_px / raw.max_radius());
        (f.polygon, f.kept)
    } else {
        (raw.clone(), (0..raw.len()).collect())
    };
    let offset = match finish.boundary {
        Boundary::PixelEdges => 0.5,
        Boundary::PixelCentres => 0.0,
    };
    let fitted = match raw_in_chain {
        Some(corners) if finish.fit_edges && staircase_px > 0.0 => {
            let ends: Vec<usize> = kept.iter().map(|&k| corners[k]).collect();
            fit_edges(&chain, &ends, &centred, offset, staircase_px)
        }
        _ => None,
    };
    let (input, boundary, edges_fitted) = match fitted {
        Some(p) => (p, finish.boundary, true),
        None if offset > 0.0 => match offset_outward(&centred, offset) {
            Some(p) => (p, Boundary::PixelEdges, false),
            None => (centred, Boundary::PixelCentres, false),
        },
        None => (centred, Boundary::PixelCentres, false),
    };
    let nominal = filter_polygon(&input, finish.input_filter).polygon;
    Ok(Outline {
        traced_points,
        raw,
        input,
        boundary,
        edges_fitted,
        staircase_px,
        nominal,
    })
}

/// The automatic staircase tolerance for a contour of radius `r_max` pixels:
/// 1% of `r_max`, but at least 1 px (2 px for a part of radius 200 px).
pub(crate) fn auto_staircase(r_max: f64) -> f64 {
    (0.01 * r_max).max(1.0)
}

/// A line `{x : n . x = c}` with unit normal `n` pointing out of the part.
#[derive(Debug, Clone, Copy)]
struct Line {
    n: Vector,
    c: f64,
}

impl Line {
    fn project(&self, p: Point) -> Point {
        p - self.n * (self.n.dot(&p.coords) - self.c)
    }

    fn intersect(&self, other: &Line) -> Option<Point> {
        let det = self.n.x * other.n.y - self.n.y * other.n.x;
        // Lines closer than ~8 degrees to parallel: no reliable corner.
        if det.abs() < 0.14 {
            return None;
        }
        Some(Point::new(
            (self.c * other.n.y - self.n.y * other.c) / det,
            (self.n.x * other.c - self.c * other.n.x) / det,
        ))
    }
}

/// Refits the edges of the reduced outline `reduced` to the traced points.
///
/// `chain` is the traced loop (counter-clockwise) and `ends[k]` the index in
/// it of `reduced`'s vertex `k`. Each edge's line is the total least squares
/// fit to the chain points between its ends, leaving out those within a
/// margin of either end (where blur rounds the corner); a short edge, or a
/// fit that turns more than 20 degrees from the chord, keeps the chord. Each
/// line is moved out by `offset`, and each vertex becomes the intersection
/// of its two edges' lines, unless they are nearly parallel or the
/// intersection is far from the reduced vertex (then the vertex is projected
/// on both lines and averaged). An edge that would come out reversed is
/// dropped, and so is an edge shorter than 3 times the tolerance whose
/// neighbours' lines meet near it (a corner rounded by blur, not a facet).
/// `None` if the result is not a simple polygon.
fn fit_edges(
    chain: &[Point],
    ends: &[usize],
    reduced: &Polygon,
    offset: f64,
    tolerance: f64,
) -> Option<Polygon> {
    let v = reduced.vertices();
    let n = v.len();
    let m = chain.len();
    if ends.len() != n || n < 3 {
        return None;
    }
    let outward = |t: Vector| Vector::new(t.y, -t.x);
    let lines: Vec<Line> = (0..n)
        .map(|k| {
            let (a, b) = (v[k], v[(k + 1) % n]);
            let chord = b - a;
            let len = chord.norm();
            let t = chord / len;
            let chord_line = Line {
                n: outward(t),
                c: outward(t).dot(&a.coords),
            };
            let margin = (1.5 * tolerance).min(len / 4.0);
            let (i, j) = (ends[k], ends[(k + 1) % n]);
            let count = (j + m - i) % m;
            let points: Vec<Point> = (0..=count)
                .map(|s| chain[(i + s) % m])
                .filter(|p| (p - a).norm() >= margin && (p - b).norm() >= margin)
                .collect();
            let line = if points.len() < 4 {
                chord_line
            } else {
                fit_line(&points, t)
                    .filter(|l| l.n.dot(&chord_line.n) > 20f64.to_radians().cos())
                    .unwrap_or(chord_line)
            };
            Line {
                n: line.n,
                c: line.c + offset,
            }
        })
        .collect();
    // Edge `k` keeps its line and its chord's ends; an edge whose fitted
    // version would run backwards (a spurious short edge at a rounded
    // corner, overtaken by its neighbours' lines) is dropped and its
    // neighbours meet directly.
    let reach = 4.0 * tolerance + 1.0;
    let short = 3.0 * tolerance;
    let mut active: Vec<usize> = (0..n).collect();
    loop {
        let count = active.len();
        if count < 3 {
            return None;
        }
        let corners: Vec<Point> = (0..count)
            .map(|i| {
                let (e, f) = (active[(i + count - 1) % count], active[i]);
                // Where the two chords met (or, across dropped edges, the
                // middle of the gap between them).
                let reference = Point::from((v[(e + 1) % n].coords + v[f].coords) / 2.0);
                match lines[e].intersect(&lines[f]) {
                    Some(p) if (p - reference).norm() <= reach => p,
                    _ => {
                        let (p, q) = (lines[e].project(reference), lines[f].project(reference));
                        Point::from((p.coords + q.coords) / 2.0)
                    }
                }
            })
            .collect();
        let backwards = (0..count).find(|&i| {
            let e = active[i];
            let chord = v[(e + 1) % n] - v[e];
            (corners[(i + 1) % count] - corners[i]).dot(&chord) <= 0.0
        });
        // A short edge whose neighbours meet near it is a corner rounded off
        // by blur rather than a facet of the part.
        let rounded = || {
            (0..count)
                .filter(|_| count > 3)
                .map(|i| (i, (corners[(i + 1) % count] - corners[i]).norm()))
                .filter(|&(_, len)| len < short)
                .filter(|&(i, _)| {
                    let (e, g) = (active[(i + count - 1) % count], active[(i + 1) % count]);
                    let middle =
                        Point::from((corners[i].coords + corners[(i + 1) % count].coords) / 2.0);
                    lines[e]
                        .intersect(&lines[g])
                        .is_some_and(|p| (p - middle).norm() <= reach)
                })
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(i, _)| i)
        };
        match backwards.or_else(rounded) {
            Some(i) => {
                active.remove(i);
            }
            None => {
                return Polygon::validate(&corners)
                    .ok()
                    .filter(|(_, r)| !r.reversed && r.merged_duplicates == 0)
                    .map(|(p, _)| p);
            }
        }
    }
}

/// Total least squares line through `points`, its normal pointing to the
/// right of the direction `t` (out of a counter-clockwise part).
fn fit_line(points: &[Point], t: Vector) -> Option<Line> {
    let k = points.len() as f64;
    let mean = points.iter().fold(Vector::zeros(), |s, p| s + p.coords) / k;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p.coords - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // Direction of largest spread: angle of the principal axis.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let mut dir = Vector::new(theta.cos(), theta.sin());
    if dir.dot(&t) < 0.0 {
        dir = -dir;
    }
    let n = Vector::new(dir.y, -dir.x);
    let c = n.dot(&mean);
    (n.x.is_finite() && c.is_finite()).then_some(Line { n, c })
}

/// Moves every edge of a counter-clockwise polygon outward by `d` along its
/// normal, joining neighbours at the intersection of the moved edges (a
/// mitre). `None` when that is not a clean offset: a turn sharper than about
/// 155 degrees (the mitre would be long), an edge that would reverse, or an
/// outline that would not be simple.
fn offset_outward(polygon: &Polygon, d: f64) -> Option<Polygon> {
    let v = polygon.vertices();
    let n = v.len();
    let outward = |a: Point, b: Point| {
        let t = (b - a) / (b - a).norm();
        Vector::new(t.y, -t.x)
    };
    let mut moved = Vec::with_capacity(n);
    for i in 0..n {
        let (p, c, q) = (v[(i + n - 1) % n], v[i], v[(i + 1) % n]);
        let (n1, n2) = (outward(p, c), outward(c, q));
        let k = 1.0 + n1.dot(&n2);
        // Also rejects NaN.
        if k.is_nan() || k <= 0.1 {
            return None;
        }
        moved.push(c + (n1 + n2) * (d / k));
    }
    let reversed = (0..n).any(|i| {
        let j = (i + 1) % n;
        (moved[j] - moved[i]).dot(&(v[j] - v[i])) <= 0.0
    });
    if reversed {
        return None;
    }
    Polygon::new(&moved).ok()
}

/// Splits a closed chain of pixel positions at every repeated position (the
/// tracer visits a pixel twice at a one-pixel spur or where two lobes touch
/// at a corner) and returns the sub-loop of largest area.
fn largest_loop(chain: &[(i32, i32)]) -> Vec<(i32, i32)> {
    let mut stack: Vec<(i32, i32)> = Vec::with_capacity(chain.len());
    let mut at: HashMap<(i32, i32), usize> = HashMap::with_capacity(chain.len());
    let mut best: Vec<(i32, i32)> = Vec::new();
    let mut best_area = -1i64;
    let mut consider = |lp: &[(i32, i32)], best: &mut Vec<(i32, i32)>| {
        let a = twice_area(lp).abs();
        if a > best_area {
            best_area = a;
            *best = lp.to_vec();
        }
    };
    for &p in chain {
        if let Some(&j) = at.get(&p) {
            consider(&stack[j..], &mut best);
            for q in stack.drain(j + 1..) {
                at.remove(&q);
            }
        } else {
            at.insert(p, stack.len());
            stack.push(p);
        }
    }
    consider(&stack, &mut best);
    best
}

fn twice_area(lp: &[(i32, i32)]) -> i64 {
    let n = lp.len();
    (0..n)
        .map(|i| {
            let (a, b) = (lp[i], lp[(i + 1) % n]);
            i64::from(a.0) * i64::from(b.1) - i64::from(b.0) * i64::from(a.1)
        })
        .sum()
}

/// Indices of the corners of the chain code: every point except the
/// interior points of straight runs (whose incoming and outgoing steps are
/// equal).
fn corner_indices(lp: &[(i32, i32)]) -> Vec<usize> {
    let n = lp.len();
    if n < 3 {
        return (0..n).collect();
    }
    (0..n)
        .filter(|&i| {
            let (p, c, q) = (lp[(i + n - 1) % n], lp[i], lp[(i + 1) % n]);
            let (d1, d2) = ((c.0 - p.0, c.1 - p.1), (q.0 - c.0, q.1 - c.1));
            d1.0 * d2.1 - d1.1 * d2.0 != 0 || d1.0 * d2.0 + d1.1 * d2.1 <= 0
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn the_offset_of_a_square_is_the_bigger_square() {
        let sq = Polygon::new(&[
            Point::new(0.0, 0.0),
            Point::new(4.0, 0.0),
            Point::new(4.0, 4.0),
            Point::new(0.0, 4.0),
        ])
        .unwrap();
        let big = offset_outward(&sq, 0.5).unwrap();
        assert!((big.area() - 25.0).abs() < 1e-12);
        assert!((big.vertices()[0] - Point::new(-0.5, -0.5)).norm() < 1e-12);
    }

    #[test]
    fn a_needle_has_no_clean_offset() {
        let needle = Polygon::new(&[
            Point::new(0.0, 0.0),
            Point::new(10.0, 0.0),
            Point::new(0.0, 0.5),
        ])
        .unwrap();
        assert!(offset_outward(&needle, 0.5).is_none());
    }

    #[test]
    fn a_spur_is_cut_off_and_collinear_runs_merge() {
        // A 3 x 3 square traced clockwise with a two-pixel spur on top.
        let chain = [
            (0, 0),
            (1, 0),
            (1, -1),
            (1, -2),
            (1, -1),
            (1, 0),
            (2, 0),
            (2, 1),
            (2, 2),
            (1, 2),
            (0, 2),
            (0, 1),
        ];
        let main = largest_loop(&chain);
        assert_eq!(main.len(), 8);
        let corners: Vec<_> = corner_indices(&main).iter().map(|&i| main[i]).collect();
        assert_eq!(corners, vec![(0, 0), (2, 0), (2, 2), (0, 2)]);
    }

    #[test]
    fn of_two_lobes_touching_at_a_corner_the_larger_is_kept() {
        // A 2 x 2 lobe (start) and a 3 x 3 lobe sharing the pixel (1, 1).
        let chain = [
            (0, 0),
            (1, 0),
            (1, 1),
            (2, 1),
            (3, 1),
            (3, 2),
            (3, 3),
            (2, 3),
            (1, 3),
            (1, 2),
            (1, 1),
            (0, 1),
        ];
        let main = largest_loop(&chain);
        assert_eq!(twice_area(&main).abs(), 8);
        assert!(main.contains(&(3, 3)) && !main.contains(&(0, 0)));
    }
}
