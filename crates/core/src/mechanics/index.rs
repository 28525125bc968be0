//! A hierarchy of bounding boxes over a part's edges, for dense outlines.
//!
//! The inner loop's searches (jaw 1's first contact, the obstruction test of
//! the turning jaw, jaw 2's top) each look for features of the part inside a
//! strip or a disk. For outlines of a few dozen vertices a scan over projected
//! vertices is fastest; for thousands of vertices the scans dominate (every
//! approach direction projected the whole outline). [`EdgeIndex`] groups
//! consecutive edges into leaves of [`LEAF_EDGES`] and builds a complete binary
//! tree of their axis-aligned boxes, so a search only opens the leaves that can
//! hold a feature that matters.
//!
//! The index never decides a verdict: it only skips leaves whose box proves,
//! with an allowance ([`EdgeIndex::allowance`]) far above the rounding of any
//! projection, that no edge in them can matter. Every edge that is visited is
//! evaluated with exactly the arithmetic of the full scans, so the verdicts are
//! bit-identical (property-tested against `evaluate_reference`).

use std::ops::Range;

use crate::geometry::{Point, Vector};

/// Edges per leaf of the hierarchy.
pub const LEAF_EDGES: usize = 8;

/// An axis-aligned box (empty when `lo > hi`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    pub lo: (f64, f64),
    pub hi: (f64, f64),
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        lo: (f64::INFINITY, f64::INFINITY),
        hi: (f64::NEG_INFINITY, f64::NEG_INFINITY),
    };

    fn include(&mut self, p: Point) {
        self.lo = (self.lo.0.min(p.x), self.lo.1.min(p.y));
        self.hi = (self.hi.0.max(p.x), self.hi.1.max(p.y));
    }

    fn union(a: &Aabb, b: &Aabb) -> Aabb {
        Aabb {
            lo: (a.lo.0.min(b.lo.0), a.lo.1.min(b.lo.1)),
            hi: (a.hi.0.max(b.hi.0), a.hi.1.max(b.hi.1)),
        }
    }

    /// Whether the box holds no point (padding leaves of the tree).
    pub fn is_empty(&self) -> bool {
        !(self.lo.0 <= self.hi.0 && self.lo.1 <= self.hi.1)
    }

    /// The smallest value of `p . u` over the box (up to rounding).
    #[inline]
    pub fn min_along(&self, u: Vector) -> f64 {
        let x = if u.x >= 0.0 { self.lo.0 } else { self.hi.0 };
        let y = if u.y >= 0.0 { self.lo.1 } else { self.hi.1 };
        x * u.x + y * u.y
    }

    /// The largest value of `p . u` over the box (up to rounding).
    #[inline]
    pub fn max_along(&self, u: Vector) -> f64 {
        let x = if u.x >= 0.0 { self.hi.0 } else { self.lo.0 };
        let y = if u.y >= 0.0 { self.hi.1 } else { self.lo.1 };
        x * u.x + y * u.y
    }

    /// The squared distance from `p` to the box (0 inside).
    #[inline]
    pub fn distance_squared_to(&self, p: Point) -> f64 {
        let dx = (self.lo.0 - p.x).max(p.x - self.hi.0).max(0.0);
        let dy = (self.lo.1 - p.y).max(p.y - self.hi.1).max(0.0);
        dx * dx + dy * dy
    }
}

/// The box hierarchy of one outline's edges.
#[derive(Debug, Clone)]
pub struct EdgeIndex {
    /// Node 1 is the root, node `k` has children `2k` and `2k + 1`; leaf `j`
    /// is node `first_leaf + j` and holds edges `j * LEAF_EDGES ..`. Node 0 is unused.
    boxes: Vec<Aabb>,
    first_leaf: usize,
    edges: usize,
    /// The largest `|x| + |y|` of any vertex: bounds every projection's magnitude.
    extent: f64,
}

impl EdgeIndex {
    /// Builds the hierarchy of the closed outline `vertices` (edge `i` joins
    /// vertex `i` to vertex `i + 1 mod n`).
    pub fn new(vertices: &[Point]) -> EdgeIndex {
        let n = vertices.len();
        let leaves = n.div_ceil(LEAF_EDGES).max(1);
        let first_leaf = leaves.next_power_of_two();
        let mut boxes = vec![Aabb::EMPTY; 2 * first_leaf];
        for (j, leaf) in boxes[first_leaf..first_leaf + leaves]
            .iter_mut()
            .enumerate()
        {
            let start = j * LEAF_EDGES;
            let end = ((j + 1) * LEAF_EDGES).min(n);
            for v in start..=end {
                if n > 0 {
                    leaf.include(vertices[v % n]);
                }
            }
        }
        for k in (1..first_leaf).rev() {
            boxes[k] = Aabb::union(&boxes[2 * k], &boxes[2 * k + 1]);
        }
        let extent = vertices
            .iter()
            .fold(0.0f64, |m, v| m.max(v.x.abs() + v.y.abs()));
        EdgeIndex {
            boxes,
            first_leaf,
            edges: n,
            extent,
        }
    }

    /// The largest `|x| + |y|` of any vertex.
    pub fn extent(&self) -> f64 {
        self.extent
    }

    /// How far a box bound may be trusted: many orders of magnitude above the
    /// rounding of a projection of a vertex (or of a box corner) whose
    /// coordinates, and those of the reference point `origin`, are bounded by
    /// the extent.
    pub fn allowance(&self, origin: Point) -> f64 {
        1e-9 * (self.extent + origin.x.abs() + origin.y.abs())
    }

    fn leaf_edges(&self, node: usize) -> Range<usize> {
        let j = node - self.first_leaf;
        (j * LEAF_EDGES).min(self.edges)..((j + 1) * LEAF_EDGES).min(self.edges)
    }

    /// Visits the leaves whose box `bound` accepts (`Some(lower bound of the
    /// key of every edge in the box)`; `None` prunes it) and calls `visit`
    /// with each leaf's edges. `visit` returns the cutoff: boxes whose bound
    /// exceeds it are not opened. The walk is depth-first, nearer child first,
    /// so that the cutoff falls early; callers must not depend on the order of
    /// the leaves, only on every leaf within the final cutoff being visited.
    pub fn ascending(
        &self,
        bound: impl Fn(&Aabb) -> Option<f64>,
        mut visit: impl FnMut(Range<usize>) -> f64,
    ) {
        // At most one pending sibling per level, plus the root.
        let mut stack = [(0.0f64, 0u32); 2 * usize::BITS as usize];
        let mut top = 0;
        let mut cutoff = f64::INFINITY;
        if let Some(key) = bound(&self.boxes[1]) {
            stack[0] = (key, 1);
            top = 1;
        }
        while top > 0 {
            top -= 1;
            let (key, node) = stack[top];
            // NaN bounds never prune.
            if key > cutoff {
                continue;
            }
            let node = node as usize;
            if node >= self.first_leaf {
                cutoff = visit(self.leaf_edges(node));
                continue;
            }
            let mut children = [(f64::NAN, 0u32); 2];
            let mut count = 0;
            for child in [2 * node, 2 * node + 1] {
                let b = &self.boxes[child];
                if b.is_empty() {
                    continue;
                }
                if let Some(key) = bound(b)
                    && (key.is_nan() || key <= cutoff)
                {
                    children[count] = (key, child as u32);
                    count += 1;
                }
            }
            if count == 2 && children[1].0 > children[0].0 {
                children.swap(0, 1);
            }
            // The farther child first onto the stack, so the nearer one is opened first.
            for &entry in &children[..count] {
                stack[top] = entry;
                top += 1;
            }
        }
    }

    /// The first edge, in index order, for which `test` holds, opening only
    /// leaves whose box `keep` accepts.
    pub fn first_in_order(
        &self,
        keep: impl Fn(&Aabb) -> bool,
        mut test: impl FnMut(usize) -> bool,
    ) -> Option<usize> {
        // A depth-first walk holds at most one pending sibling per level.
        let mut stack = [0u32; 2 * usize::BITS as usize];
        let mut top = 1;
        stack[0] = 1;
        while top > 0 {
            top -= 1;
            let node = stack[top] as usize;
            let b = &self.boxes[node];
            if b.is_empty() || !keep(b) {
                continue;
            }
            if node >= self.first_leaf {
                if let Some(edge) = self.leaf_edges(node).find(|&i| test(i)) {
                    return Some(edge);
                }
                continue;
            }
            // Right child first, so the left one (lower edges) is visited first.
            stack[top] = (2 * node + 1) as u32;
            stack[top + 1] = (2 * node) as u32;
            top += 2;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(n: usize) -> Vec<Point> {
        (0..n)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / n as f64;
                Point::new(100.0 * a.cos(), 100.0 * a.sin())
            })
            .collect()
    }

    #[test]
    fn every_edge_is_inside_its_leaf_box() {
        for n in [3, 8, 9, 17, 100, 1000] {
            let v = circle(n);
            let index = EdgeIndex::new(&v);
            for i in 0..n {
                let leaf = index.first_leaf + i / LEAF_EDGES;
                let b = index.boxes[leaf];
                for p in [v[i], v[(i + 1) % n]] {
                    assert!(b.lo.0 <= p.x && p.x <= b.hi.0 && b.lo.1 <= p.y && p.y <= b.hi.1);
                }
                // Every ancestor holds the leaf.
                let mut k = leaf;
                while k > 1 {
                    k /= 2;
                    let a = index.boxes[k];
                    assert!(a.lo.0 <= b.lo.0 && a.hi.1 >= b.hi.1);
                }
            }
        }
    }

    #[test]
    fn ascending_opens_the_nearest_leaf_first_and_none_beyond_the_cutoff() {
        let v = circle(200);
        let index = EdgeIndex::new(&v);
        let u = Vector::new(1.0, 0.0);
        let mut seen = Vec::new();
        index.ascending(
            |b| Some(b.min_along(u)),
            |edges| {
                seen.push(edges.start);
                // Stop after the leaves within 10 units of the leftmost point.
                -100.0 + 10.0
            },
        );
        assert!(!seen.is_empty() && seen.len() < 200 / LEAF_EDGES);
        // The leftmost vertex (index 100) is in the first leaf visited.
        assert_eq!(seen[0], 100 / LEAF_EDGES * LEAF_EDGES);
        // Only leaves reaching within 10 units of the leftmost point are opened.
        for start in seen {
            let leaf = index.first_leaf + start / LEAF_EDGES;
            assert!(index.boxes[leaf].min_along(u) <= -90.0);
        }
    }

    #[test]
    fn first_in_order_finds_the_lowest_matching_edge() {
        let v = circle(500);
        let index = EdgeIndex::new(&v);
        let found = index.first_in_order(|_| true, |i| i % 97 == 96);
        assert_eq!(found, Some(96));
        let none = index.first_in_order(|b| b.lo.0 > 1000.0, |_| true);
        assert_eq!(none, None);
    }
}
