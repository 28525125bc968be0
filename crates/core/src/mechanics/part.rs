//! The shape being grasped in one evaluation: a nominal or perturbed outline
//! plus its centre of mass, with per-edge data computed once.

use super::index::EdgeIndex;
use crate::geometry::{self, Point, Vector, perp};

/// From this many vertices on, a part carries an [`EdgeIndex`] and the inner
/// loop searches it instead of scanning projections of every vertex.
pub const INDEXED_FROM_VERTICES: usize = 256;

/// One edge of a [`Part`], from vertex `i` to vertex `i + 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeData {
    /// Start point `a`.
    pub start: Point,
    /// Unit tangent from start to end.
    pub tangent: Vector,
    /// Unit inward normal: the tangent turned +90 degrees (interior on the left).
    pub inward_normal: Vector,
    /// Edge length.
    pub length: f64,
}

/// Whether a part outline can be evaluated as it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum ShapeValidity {
    /// Simple and counter-clockwise.
    Simple,
    /// Two non-adjacent edges touch or cross.
    SelfIntersecting,
    /// Simple, but the perturbation turned it clockwise (or flat).
    Inverted,
}

/// A part outline (vertex order as in the nominal polygon) with its centre of mass.
#[derive(Debug, Clone)]
pub struct Part {
    vertices: Vec<Point>,
    edges: Vec<EdgeData>,
    center_of_mass: Point,
    index: Option<EdgeIndex>,
}

impl Part {
    /// Prepares `vertices` (counter-clockwise for a valid part) and `center_of_mass`.
    ///
    /// Zero-length edges get a zero tangent and normal; every condition that
    /// uses them then fails, which is the conservative outcome.
    pub fn new(vertices: Vec<Point>, center_of_mass: Point) -> Part {
        let indexed = vertices.len() >= INDEXED_FROM_VERTICES;
        Part::build(vertices, center_of_mass, indexed)
    }

    /// [`Part::new`] in place: the same part, built in this one's buffers
    /// (the planner evaluates one perturbed shape after another).
    pub fn rebuild(&mut self, vertices: &[Point], center_of_mass: Point) {
        self.vertices.clear();
        self.vertices.extend_from_slice(vertices);
        self.edges.clear();
        self.edges.extend(edge_data(vertices));
        self.center_of_mass = center_of_mass;
        self.index = (vertices.len() >= INDEXED_FROM_VERTICES).then(|| EdgeIndex::new(vertices));
    }

    /// [`Part::new`] with an [`EdgeIndex`] whatever the vertex count, so that
    /// tests can check the indexed searches on small outlines too.
    pub fn with_index(vertices: Vec<Point>, center_of_mass: Point) -> Part {
        Part::build(vertices, center_of_mass, true)
    }

    fn build(vertices: Vec<Point>, center_of_mass: Point, indexed: bool) -> Part {
        let edges = edge_data(&vertices).collect();
        let index = indexed.then(|| EdgeIndex::new(&vertices));
        Part {
            vertices,
            edges,
            center_of_mass,
            index,
        }
    }

    /// The edge hierarchy, for parts of [`INDEXED_FROM_VERTICES`] vertices or
    /// more (or built with [`Part::with_index`]).
    pub fn index(&self) -> Option<&EdgeIndex> {
        self.index.as_ref()
    }

    /// The outline's vertices.
    pub fn vertices(&self) -> &[Point] {
        &self.vertices
    }

    /// Number of vertices (and edges).
    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Whether the outline has no vertices (never true for planner inputs).
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    /// Per-edge data; edge `i` starts at vertex `i`.
    pub fn edges(&self) -> &[EdgeData] {
        &self.edges
    }

    /// The centre of mass used by the push mechanics.
    pub fn center_of_mass(&self) -> Point {
        self.center_of_mass
    }

    /// Index of the edge before vertex `i` (the edge that ends at `i`).
    pub fn edge_before(&self, i: usize) -> usize {
        (i + self.len() - 1) % self.len()
    }

    /// Classifies the outline as simple, self-intersecting or inverted.
    pub fn validity(&self) -> ShapeValidity {
        if geometry::is_self_intersecting(&self.vertices) {
            ShapeValidity::SelfIntersecting
        } else if geometry::signed_area(&self.vertices) <= 0.0 {
            ShapeValidity::Inverted
        } else {
            ShapeValidity::Simple
        }
    }
}

/// The edges of the closed outline `vertices`, from each vertex to the next.
fn edge_data(vertices: &[Point]) -> impl Iterator<Item = EdgeData> + '_ {
    let n = vertices.len();
    (0..n).map(move |i| {
        let a = vertices[i];
        let b = vertices[(i + 1) % n];
        let d = b - a;
        let length = d.norm();
        let tangent = if length > 0.0 {
            d / length
        } else {
            Vector::zeros()
        };
        EdgeData {
            start: a,
            tangent,
            inward_normal: perp(tangent),
            length,
        }
    })
}
