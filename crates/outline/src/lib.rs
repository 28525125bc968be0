//! # pushgrasp-outline
//!
//! Reads the outline of a flat part from a CAD drawing, as the vertices
//! pushgrasp plans for: in millimetres, y up, one closed loop.
//!
//! * **SVG** through `usvg`, which resolves the document's `width`/`height`
//!   units, its `viewBox` and every transform, and turns `rect`, `polygon`,
//!   `circle` and friends into paths. The outline is the first path (in
//!   document order) that holds a closed loop, or the element named with
//!   [`OutlineOptions::id`]. Curves are flattened with `kurbo` so that the
//!   polygon is within [`OutlineOptions::tolerance_mm`] of the curve. Lengths
//!   come out at usvg's 96 user units per inch, so a document sized in `mm`
//!   (or `in`, `cm`) gives true millimetres; a document without units is
//!   read as CSS pixels (1 px = 25.4/96 mm). usvg computes in single
//!   precision, so coordinates are snapped to a 1 µm grid.
//! * **DXF** through the `dxf` crate: closed `LWPOLYLINE` and `POLYLINE`
//!   entities, `CIRCLE`s, and `LINE`/`ARC` entities whose ends meet, joined
//!   into loops in drawing order; arc segments (bulges) flattened to the same tolerance,
//!   `$INSUNITS` honoured (a drawing without units is read as millimetres and
//!   says so in [`Outline::assumed`]). [`OutlineOptions::id`] picks an entity
//!   by layer name or by handle (hex).
//!
//! A part with holes, or a drawing with several candidate loops and no
//! choice made, is an [`OutlineError`] that names the loops.
//!
//! ```
//! use pushgrasp_outline::{OutlineOptions, read_svg};
//!
//! let svg = br#"<svg xmlns="http://www.w3.org/2000/svg" width="40mm" height="20mm" viewBox="0 0 40 20">
//!   <path id="part" d="M 0 20 L 40 20 L 40 0 L 0 0 Z" stroke="black" fill="none"/>
//! </svg>"#;
//! let outline = read_svg(svg, &OutlineOptions::default()).unwrap();
//! assert_eq!(outline.vertices, vec![[0.0, 0.0], [40.0, 0.0], [40.0, 20.0], [0.0, 20.0]]);
//! assert_eq!(outline.units, "mm");
//! ```

mod dxf_file;
mod error;
mod svg_file;

use std::path::Path;

pub use dxf_file::read_dxf;
pub use error::OutlineError;
pub use svg_file::read_svg;

/// The default flattening tolerance: 0.01 mm, far below any shape
/// uncertainty the planner models.
pub const DEFAULT_TOLERANCE_MM: f64 = 0.01;

/// Grid the coordinates are snapped to, in millimetres (1 µm).
pub const GRID_MM: f64 = 0.001;

/// How to read a drawing.
#[derive(Debug, Clone, PartialEq)]
pub struct OutlineOptions {
    /// The loop to take: an SVG element `id`, or a DXF layer name or entity
    /// handle. `None`: the first (SVG) or only (DXF) closed loop.
    pub id: Option<String>,
    /// Largest distance between a curve and its polygon, in millimetres.
    pub tolerance_mm: f64,
}

impl Default for OutlineOptions {
    fn default() -> Self {
        OutlineOptions {
            id: None,
            tolerance_mm: DEFAULT_TOLERANCE_MM,
        }
    }
}

/// A part outline read from a drawing.
#[derive(Debug, Clone, PartialEq)]
pub struct Outline {
    /// The loop's vertices in millimetres, y up, in drawing order, not closed
    /// (the first vertex is not repeated), no two consecutive alike.
    pub vertices: Vec<[f64; 2]>,
    /// Always `mm`.
    pub units: &'static str,
    /// Which element of the drawing the loop came from, for messages.
    pub source: String,
    /// Set when the drawing did not say its units and millimetres were assumed.
    pub assumed: Option<String>,
}

/// Reads `path` by its extension: `.svg` or `.dxf` (any case).
pub fn read_outline(path: &Path, options: &OutlineOptions) -> Result<Outline, OutlineError> {
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let read = || {
        std::fs::read(path).map_err(|e| OutlineError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    };
    match extension.as_deref() {
        Some("svg") => read_svg(&read()?, options),
        Some("dxf") => read_dxf(&read()?, options),
        _ => Err(OutlineError::UnknownFormat(path.display().to_string())),
    }
}

/// Snaps to the 1 µm grid ([`GRID_MM`]): a coordinate given to the
/// micrometre in the drawing reads back as exactly the decimal written there
/// (an integer count of micrometres divided by 1000 is the double nearest
/// that decimal).
fn snap(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// Snapped, without consecutive duplicates or a closing repeat; `None` if
/// fewer than three vertices remain or a coordinate is not finite.
fn clean_loop(points: impl IntoIterator<Item = [f64; 2]>) -> Result<Vec<[f64; 2]>, String> {
    let mut out: Vec<[f64; 2]> = Vec::new();
    for [x, y] in points {
        if !(x.is_finite() && y.is_finite()) {
            return Err("a coordinate is not finite".into());
        }
        let p = [snap(x), snap(y)];
        if out.last() != Some(&p) {
            out.push(p);
        }
    }
    while out.len() > 1 && out.first() == out.last() {
        out.pop();
    }
    if out.len() < 3 {
        return Err(format!("only {} distinct vertices", out.len()));
    }
    Ok(out)
}

/// Segments for an arc of `sweep` radians on radius `r` so that the chords
/// stay within `tolerance` of the arc (sagitta bound).
fn arc_segments(r: f64, sweep: f64, tolerance: f64) -> usize {
    if !(r.is_finite() && r > 0.0 && sweep.is_finite()) {
        return 1;
    }
    let t = tolerance.clamp(1e-6, r);
    let step = 2.0 * (1.0 - t / r).clamp(-1.0, 1.0).acos();
    if step <= 0.0 {
        return 1;
    }
    ((sweep.abs() / step).ceil() as usize).clamp(1, 100_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapping_gives_the_written_decimal() {
        for s in ["12.3", "0.001", "-7.25", "99.999", "0"] {
            let v: f64 = s.parse().unwrap_or(f64::NAN);
            let off = v + 3e-6 * v.abs().max(1.0) * 0.1;
            assert_eq!(snap(off).to_bits(), v.to_bits(), "{s}");
        }
    }

    #[test]
    fn arcs_get_enough_segments() {
        // A full circle of radius 10 mm at 0.01 mm: sagitta bound gives 71 segments.
        let n = arc_segments(10.0, std::f64::consts::TAU, 0.01);
        let step = std::f64::consts::TAU / n as f64;
        assert!(10.0 * (1.0 - (step / 2.0).cos()) <= 0.01);
        assert!(n > 50 && n < 100, "{n}");
    }

    #[test]
    fn loops_lose_repeats() {
        let l = clean_loop([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0]]);
        assert_eq!(l, Ok(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]));
        assert!(clean_loop([[0.0, 0.0], [1.0, 0.0]]).is_err());
    }
}
