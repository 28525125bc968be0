//! DXF outlines through the `dxf` crate.

use dxf::entities::EntityType;
use dxf::enums::Units;

use crate::{Outline, OutlineError, OutlineOptions, arc_segments, clean_loop};

/// A closed loop of the drawing: its vertices (with bulges) in drawing units.
struct Candidate {
    layer: String,
    handle: String,
    /// `LWPOLYLINE`, `POLYLINE`, `CIRCLE`, or a chain of LINE and ARC entities.
    kind: String,
    /// `(x, y, bulge)`: the bulge of the segment from this vertex to the next.
    vertices: Vec<(f64, f64, f64)>,
}

impl Candidate {
    fn name(&self) -> String {
        format!(
            "{} handle {} on layer `{}`",
            self.kind, self.handle, self.layer
        )
    }
}

/// Reads an outline from DXF bytes (ASCII or binary DXF; see the crate
/// documentation).
pub fn read_dxf(data: &[u8], options: &OutlineOptions) -> Result<Outline, OutlineError> {
    let mut reader = std::io::Cursor::new(data);
    let drawing = dxf::Drawing::load(&mut reader).map_err(|e| OutlineError::Dxf(e.to_string()))?;
    let (mm_per_unit, assumed) = match drawing.header.default_drawing_units {
        Units::Unitless => (
            1.0,
            Some(
                "the DXF drawing has no units ($INSUNITS 0 or absent); read as millimetres"
                    .to_string(),
            ),
        ),
        units => (mm_per(units)?, None),
    };
    let mut candidates = Vec::new();
    let mut pieces = Vec::new();
    let mut open = 0usize;
    for entity in drawing.entities() {
        let layer = entity.common.layer.clone();
        let handle = format!("{:X}", entity.common.handle.0);
        match &entity.specific {
            EntityType::LwPolyline(p) => {
                if p.is_closed() {
                    candidates.push(Candidate {
                        layer,
                        handle,
                        kind: "LWPOLYLINE".to_string(),
                        vertices: p.vertices.iter().map(|v| (v.x, v.y, v.bulge)).collect(),
                    });
                } else {
                    open += 1;
                }
            }
            EntityType::Polyline(p) => {
                if p.is_closed() {
                    candidates.push(Candidate {
                        layer,
                        handle,
                        kind: "POLYLINE".to_string(),
                        vertices: p
                            .vertices()
                            .map(|v| (v.location.x, v.location.y, v.bulge))
                            .collect(),
                    });
                } else {
                    open += 1;
                }
            }
            EntityType::Circle(c) if c.radius > 0.0 => {
                let ocs = Ocs::new(c.normal.z);
                let (x, y, r) = (c.center.x, c.center.y, c.radius);
                let half = ocs.piece([x + r, y], [x - r, y], 1.0);
                let other = ocs.piece([x - r, y], [x + r, y], 1.0);
                candidates.push(Candidate {
                    layer,
                    handle,
                    kind: "CIRCLE".to_string(),
                    vertices: vec![
                        (half.from[0], half.from[1], half.bulge),
                        (other.from[0], other.from[1], other.bulge),
                    ],
                });
            }
            EntityType::Line(l) => pieces.push(Drawn {
                layer,
                handle,
                piece: Piece {
                    from: [l.p1.x, l.p1.y],
                    to: [l.p2.x, l.p2.y],
                    bulge: 0.0,
                },
            }),
            EntityType::Arc(a) if a.radius > 0.0 => {
                pieces.extend(arc_pieces(a).into_iter().map(|piece| Drawn {
                    layer: layer.clone(),
                    handle: handle.clone(),
                    piece,
                }))
            }
            _ => {}
        }
    }
    let (chains, open_chains) = join_chains(&pieces);
    open += open_chains;
    candidates.extend(chains);
    let available = || {
        if candidates.is_empty() {
            "none".to_string()
        } else {
            candidates
                .iter()
                .map(Candidate::name)
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let chosen = match &options.id {
        Some(wanted) => {
            let matching: Vec<usize> = (0..candidates.len())
                .filter(|&i| {
                    candidates[i].layer == *wanted
                        || candidates[i].handle.eq_ignore_ascii_case(wanted)
                })
                .collect();
            match matching.as_slice() {
                [i] => *i,
                [] => {
                    return Err(OutlineError::NotFound {
                        wanted: wanted.clone(),
                        available: available(),
                    });
                }
                several => {
                    return Err(OutlineError::SeveralLoops {
                        element: format!("`{wanted}`"),
                        loops: several.len(),
                    });
                }
            }
        }
        None => match candidates.len() {
            1 => 0,
            0 => {
                return Err(OutlineError::NoClosedLoop(format!(
                    " (no closed LWPOLYLINE, POLYLINE, CIRCLE or chain of LINE and ARC entities; {open} open ones)"
                )));
            }
            count => {
                return Err(OutlineError::Ambiguous {
                    count,
                    available: available(),
                });
            }
        },
    };
    let c = &candidates[chosen];
    let tolerance_units = options.tolerance_mm.max(1e-6) / mm_per_unit;
    let points = flatten_bulges(&c.vertices, tolerance_units);
    let vertices = clean_loop(
        points
            .into_iter()
            .map(|[x, y]| [x * mm_per_unit, y * mm_per_unit]),
    )
    .map_err(|message| OutlineError::BadLoop {
        element: c.name(),
        message,
    })?;
    Ok(Outline {
        vertices,
        units: "mm",
        source: c.name(),
        assumed,
    })
}

/// A straight (`bulge` 0) or circular piece of an outline, in drawing units;
/// `bulge` as in a polyline (`tan(θ/4)`, positive counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Piece {
    from: [f64; 2],
    to: [f64; 2],
    bulge: f64,
}

impl Piece {
    fn reversed(self) -> Piece {
        Piece {
            from: self.to,
            to: self.from,
            bulge: -self.bulge,
        }
    }
}

/// A LINE or ARC entity as a piece, with where it came from.
struct Drawn {
    layer: String,
    handle: String,
    piece: Piece,
}

/// An entity's object coordinate system, for flat drawings: its normal is
/// +z (coordinates as they are) or -z, which by DXF's arbitrary-axis rule
/// mirrors x and so reverses the sense of arcs.
struct Ocs {
    mirrored: bool,
}

impl Ocs {
    fn new(normal_z: f64) -> Ocs {
        Ocs {
            mirrored: normal_z < 0.0,
        }
    }

    /// The piece from `from` to `to` (object coordinates) in world coordinates.
    fn piece(&self, from: [f64; 2], to: [f64; 2], bulge: f64) -> Piece {
        if self.mirrored {
            Piece {
                from: [-from[0], from[1]],
                to: [-to[0], to[1]],
                bulge: -bulge,
            }
        } else {
            Piece { from, to, bulge }
        }
    }
}

/// An ARC entity (counter-clockwise from its start to its end angle, in
/// degrees) as one piece, or two for a full turn (a bulge cannot say 360°).
fn arc_pieces(arc: &dxf::entities::Arc) -> Vec<Piece> {
    let ocs = Ocs::new(arc.normal.z);
    let (cx, cy, r) = (arc.center.x, arc.center.y, arc.radius);
    let at = |degrees: f64| {
        let a = degrees.to_radians();
        [cx + r * a.cos(), cy + r * a.sin()]
    };
    let sweep = (arc.end_angle - arc.start_angle).rem_euclid(360.0);
    if !sweep.is_finite() {
        return Vec::new();
    }
    if sweep < 1e-9 {
        let half = arc.start_angle + 180.0;
        return vec![
            ocs.piece(at(arc.start_angle), at(half), 1.0),
            ocs.piece(at(half), at(arc.start_angle), 1.0),
        ];
    }
    let bulge = (sweep.to_radians() / 4.0).tan();
    vec![ocs.piece(at(arc.start_angle), at(arc.end_angle), bulge)]
}

/// Joins LINE and ARC pieces whose ends meet into loops, in drawing order:
/// each loop starts at the first piece not yet used and takes, at each end,
/// the first unused piece that starts or ends there. Returns the closed
/// loops and how many chains stayed open.
fn join_chains(drawn: &[Drawn]) -> (Vec<Candidate>, usize) {
    let extent = drawn
        .iter()
        .flat_map(|d| d.piece.from.into_iter().chain(d.piece.to))
        .fold(1.0_f64, |m, c| m.max(c.abs()));
    let tolerance = 1e-9 * extent;
    let meets = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) <= tolerance;
    let mut used = vec![false; drawn.len()];
    let mut loops = Vec::new();
    let mut open = 0;
    for first in 0..drawn.len() {
        if used[first] {
            continue;
        }
        used[first] = true;
        let mut chain = vec![drawn[first].piece];
        let start = drawn[first].piece.from;
        let closed = loop {
            let end = chain[chain.len() - 1].to;
            if chain.len() > 1 && meets(end, start) {
                break true;
            }
            let next = (0..drawn.len()).find_map(|j| {
                let p = drawn[j].piece;
                match used[j] {
                    true => None,
                    false if meets(p.from, end) => Some((j, p)),
                    false if meets(p.to, end) => Some((j, p.reversed())),
                    false => None,
                }
            });
            match next {
                Some((j, p)) => {
                    used[j] = true;
                    chain.push(p);
                }
                None => break false,
            }
        };
        if closed {
            loops.push(Candidate {
                layer: drawn[first].layer.clone(),
                handle: drawn[first].handle.clone(),
                kind: format!("chain of {} LINE/ARC pieces from", chain.len()),
                vertices: chain
                    .iter()
                    .map(|p| (p.from[0], p.from[1], p.bulge))
                    .collect(),
            });
        } else {
            open += 1;
        }
    }
    (loops, open)
}

/// Millimetres per drawing unit.
fn mm_per(units: Units) -> Result<f64, OutlineError> {
    Ok(match units {
        Units::Millimeters => 1.0,
        Units::Centimeters => 10.0,
        Units::Decimeters => 100.0,
        Units::Meters => 1000.0,
        Units::Microns => 0.001,
        Units::Nanometers => 1e-6,
        Units::Inches => 25.4,
        Units::Feet => 304.8,
        Units::Mils => 0.0254,
        Units::Microinches => 25.4e-6,
        Units::USSurveyInch => 1000.0 / 39.37,
        Units::USSurveyFeet => 1200.0 / 3937.0 * 1000.0,
        other => return Err(OutlineError::Units(format!("{other:?}"))),
    })
}

/// The closed polyline with its arc segments flattened: each vertex, then
/// the interior points of the arc to the next vertex (cyclically). A bulge
/// `b` is `tan(θ/4)` of the arc's included angle `θ`, positive counter-clockwise.
fn flatten_bulges(vertices: &[(f64, f64, f64)], tolerance: f64) -> Vec<[f64; 2]> {
    let n = vertices.len();
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let (x0, y0, bulge) = vertices[i];
        let (x1, y1, _) = vertices[(i + 1) % n];
        out.push([x0, y0]);
        if !bulge.is_finite() || bulge.abs() < 1e-12 {
            continue;
        }
        let (dx, dy) = (x1 - x0, y1 - y0);
        let chord = dx.hypot(dy);
        if chord == 0.0 {
            continue;
        }
        let theta = 4.0 * bulge.atan();
        // The centre sits on the chord's perpendicular bisector.
        let k = (1.0 - bulge * bulge) / (4.0 * bulge);
        let (cx, cy) = (0.5 * (x0 + x1) - k * dy, 0.5 * (y0 + y1) + k * dx);
        let r = (x0 - cx).hypot(y0 - cy);
        let start = (y0 - cy).atan2(x0 - cx);
        let segments = arc_segments(r, theta, tolerance);
        for s in 1..segments {
            let a = start + theta * s as f64 / segments as f64;
            out.push([cx + r * a.cos(), cy + r * a.sin()]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bulge_of_one_is_a_half_circle_to_the_left() {
        // From (0,0) to (2,0) counter-clockwise: the arc dips below the chord (centre (1,0)).
        let pts = flatten_bulges(&[(0.0, 0.0, 1.0), (2.0, 0.0, 0.0)], 0.001);
        assert!(pts.len() > 10);
        for [x, y] in &pts[1..pts.len() - 1] {
            assert!(((x - 1.0).hypot(*y) - 1.0).abs() < 1e-9);
            assert!(*y < 0.0, "counter-clockwise from (0,0) to (2,0) goes below");
        }
    }
}
