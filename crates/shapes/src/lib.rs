//! Built-in part library and the JSON shape file format of pushgrasp.
//!
//! A part is an extruded polygon given by its outline in the plane, plus an
//! optional nominal centre of mass. The same JSON format is used for the
//! built-in library (embedded in this crate) and for user files passed with
//! `--polygon FILE`:
//!
//! ```json
//! {
//!   "name": "my_part",
//!   "description": "what it is",
//!   "units": "px",
//!   "vertices": [[0, 0], [120, 0], [120, 40], [0, 40]],
//!   "center_of_mass": [60, 20]
//! }
//! ```
//!
//! Only `vertices` is required. This crate parses the file and performs
//! structural checks (at least three vertices, finite numbers); geometric
//! validation (simplicity, area, duplicate points) belongs to the planner.
//!
//! ```
//! use pushgrasp_shapes::{builtin, builtin_names, ShapeFile, DEFAULT_SHAPE};
//!
//! let part = builtin(DEFAULT_SHAPE).expect("the default shape is built in");
//! assert!(part.vertices.len() >= 12);
//! assert!(builtin_names().contains(&"plug"));
//!
//! let user = ShapeFile::from_json_str(r#"{"vertices": [[0, 0], [10, 0], [0, 10]]}"#)?;
//! assert_eq!(user.name, "polygon");
//! assert_eq!(user.units, "px");
//! assert_eq!(user.center_of_mass, None);
//! # Ok::<(), pushgrasp_shapes::ShapeError>(())
//! ```

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Name given to a parsed shape whose file has no `name` and no fallback was supplied.
pub const DEFAULT_NAME: &str = "polygon";

/// Units assumed when a shape file has no `units` field.
pub const DEFAULT_UNITS: &str = "px";

/// Built-in shape used when the user does not choose one: a non-convex L
/// bracket with long outer edges and a mounting lug.
pub const DEFAULT_SHAPE: &str = "l_bracket";

/// Errors from reading or parsing a shape file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ShapeError {
    /// The text is not valid JSON, or does not match the format (missing
    /// `vertices`, unknown field, wrong type...). The message carries
    /// serde_json's description with line and column.
    #[error("invalid shape file: {0}")]
    Json(#[from] serde_json::Error),
    /// Fewer than three vertices remain (after dropping a closing duplicate).
    #[error("a polygon needs at least 3 vertices, found {count}")]
    TooFewVertices {
        /// Number of distinct vertices found.
        count: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {index} has a non-finite coordinate: [{x}, {y}]")]
    NonFiniteVertex {
        /// Zero-based index of the vertex in the list.
        index: usize,
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// The centre of mass has a NaN or infinite coordinate.
    #[error("center_of_mass has a non-finite coordinate: [{x}, {y}]")]
    NonFiniteCenterOfMass {
        /// Its x coordinate.
        x: f64,
        /// Its y coordinate.
        y: f64,
    },
    /// The shape file could not be read.
    #[error("cannot read shape file {}: {source}", path.display())]
    Io {
        /// The path that was opened.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

/// A part outline as stored in a shape file.
///
/// Deserializing a `ShapeFile` with serde applies the same defaults and
/// structural checks as [`ShapeFile::from_json_str`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawShapeFile")]
pub struct ShapeFile {
    /// Short identifier of the part.
    pub name: String,
    /// One-line human description (may be empty).
    #[serde(skip_serializing_if = "String::is_empty")]
    pub description: String,
    /// Length units of the coordinates, `"px"` by default.
    pub units: String,
    /// Outline vertices in order, either orientation, not closed (the first
    /// vertex is not repeated at the end).
    pub vertices: Vec<[f64; 2]>,
    /// Nominal centre of mass; `None` means the area centroid, which the
    /// planner computes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub center_of_mass: Option<[f64; 2]>,
}

/// The on-disk form, with every optional field still optional.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawShapeFile {
    name: Option<String>,
    description: Option<String>,
    units: Option<String>,
    vertices: Vec<[f64; 2]>,
    center_of_mass: Option<[f64; 2]>,
}

impl RawShapeFile {
    fn into_shape(self, fallback_name: &str) -> Result<ShapeFile, ShapeError> {
        let name = match self.name {
            Some(n) if !n.trim().is_empty() => n,
            _ => fallback_name.to_owned(),
        };
        let units = match self.units {
            Some(u) if !u.trim().is_empty() => u,
            _ => DEFAULT_UNITS.to_owned(),
        };
        let mut vertices = self.vertices;
        if vertices.len() > 1 && vertices.first() == vertices.last() {
            vertices.pop();
        }
        let shape = ShapeFile {
            name,
            description: self.description.unwrap_or_default(),
            units,
            vertices,
            center_of_mass: self.center_of_mass,
        };
        shape.validate()?;
        Ok(shape)
    }
}

impl TryFrom<RawShapeFile> for ShapeFile {
    type Error = ShapeError;

    fn try_from(raw: RawShapeFile) -> Result<Self, Self::Error> {
        raw.into_shape(DEFAULT_NAME)
    }
}

impl ShapeFile {
    /// Parses a shape file; a missing `name` becomes [`DEFAULT_NAME`].
    ///
    /// A last vertex exactly equal to the first is dropped. Unknown fields
    /// are rejected so that typos are reported.
    ///
    /// ```
    /// use pushgrasp_shapes::{ShapeError, ShapeFile};
    ///
    /// let closed = r#"{"name": "tri", "vertices": [[0, 0], [4, 0], [0, 3], [0, 0]]}"#;
    /// assert_eq!(ShapeFile::from_json_str(closed)?.vertices.len(), 3);
    ///
    /// let typo = r#"{"vertex": [[0, 0], [4, 0], [0, 3]]}"#;
    /// let err = ShapeFile::from_json_str(typo).unwrap_err();
    /// assert!(err.to_string().contains("vertex"));
    /// # Ok::<(), ShapeError>(())
    /// ```
    pub fn from_json_str(json: &str) -> Result<Self, ShapeError> {
        Self::from_json_str_with_name(json, DEFAULT_NAME)
    }

    /// Like [`ShapeFile::from_json_str`], but a missing or empty `name`
    /// becomes `fallback_name` (typically the file stem).
    ///
    /// ```
    /// use pushgrasp_shapes::ShapeFile;
    ///
    /// let s = ShapeFile::from_json_str_with_name(r#"{"vertices": [[0,0],[1,0],[0,1]]}"#, "wedge")?;
    /// assert_eq!(s.name, "wedge");
    /// # Ok::<(), pushgrasp_shapes::ShapeError>(())
    /// ```
    pub fn from_json_str_with_name(json: &str, fallback_name: &str) -> Result<Self, ShapeError> {
        let raw: RawShapeFile = serde_json::from_str(json)?;
        raw.into_shape(fallback_name)
    }

    /// Reads and parses a shape file; a missing `name` becomes the file stem
    /// (or [`DEFAULT_NAME`] if the path has none).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ShapeError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ShapeError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .filter(|s| !s.is_empty())
            .unwrap_or(DEFAULT_NAME);
        Self::from_json_str_with_name(&text, stem)
    }

    /// Structural checks: at least three vertices, all coordinates finite.
    ///
    /// Parsing already runs these; call it on shapes built in code.
    ///
    /// ```
    /// use pushgrasp_shapes::{ShapeError, ShapeFile};
    ///
    /// let mut s = ShapeFile::from_json_str(r#"{"vertices": [[0,0],[1,0],[0,1]]}"#)?;
    /// s.vertices[1][0] = f64::NAN;
    /// assert!(matches!(s.validate(), Err(ShapeError::NonFiniteVertex { index: 1, .. })));
    /// # Ok::<(), ShapeError>(())
    /// ```
    pub fn validate(&self) -> Result<(), ShapeError> {
        if self.vertices.len() < 3 {
            return Err(ShapeError::TooFewVertices {
                count: self.vertices.len(),
            });
        }
        if let Some((index, &[x, y])) = self
            .vertices
            .iter()
            .enumerate()
            .find(|(_, v)| !(v[0].is_finite() && v[1].is_finite()))
        {
            return Err(ShapeError::NonFiniteVertex { index, x, y });
        }
        if let Some([x, y]) = self.center_of_mass
            && !(x.is_finite() && y.is_finite())
        {
            return Err(ShapeError::NonFiniteCenterOfMass { x, y });
        }
        Ok(())
    }

    /// Writes the shape as pretty JSON in the library's layout (one vertex
    /// per line). Parsing the result gives back an equal shape, provided
    /// all numbers are finite; non-finite numbers are written as `null`.
    ///
    /// ```
    /// use pushgrasp_shapes::{builtin, ShapeFile};
    ///
    /// let plug = builtin("plug").expect("built in");
    /// let again = ShapeFile::from_json_str(&plug.to_json_pretty())?;
    /// assert_eq!(again, plug);
    /// # Ok::<(), pushgrasp_shapes::ShapeError>(())
    /// ```
    pub fn to_json_pretty(&self) -> String {
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = self.write_json(&mut out);
        out
    }

    fn write_json(&self, out: &mut String) -> std::fmt::Result {
        let string = |s: &str| serde_json::Value::String(s.to_owned());
        writeln!(out, "{{")?;
        writeln!(out, "  \"name\": {},", string(&self.name))?;
        if !self.description.is_empty() {
            writeln!(out, "  \"description\": {},", string(&self.description))?;
        }
        writeln!(out, "  \"units\": {},", string(&self.units))?;
        write!(out, "  \"vertices\": [")?;
        for (i, v) in self.vertices.iter().enumerate() {
            let sep = if i == 0 { "" } else { "," };
            write!(out, "{sep}\n    {}", point(*v))?;
        }
        write!(out, "\n  ]")?;
        if let Some(c) = self.center_of_mass {
            write!(out, ",\n  \"center_of_mass\": {}", point(c))?;
        }
        writeln!(out, "\n}}")
    }
}

/// Formats a point as a JSON pair; Rust's shortest round-trip float
/// formatting keeps integers short (`256`, not `256.0`).
fn point([x, y]: [f64; 2]) -> String {
    format!("[{}, {}]", number(x), number(y))
}

fn number(v: f64) -> String {
    if v.is_finite() {
        v.to_string()
    } else {
        "null".to_owned()
    }
}

/// Embedded library, sorted by name.
const BUILTINS: [(&str, &str); 14] = [
    ("angle_plate", include_str!("../data/angle_plate.json")),
    (
        "forked_bracket",
        include_str!("../data/forked_bracket.json"),
    ),
    ("hook_bracket", include_str!("../data/hook_bracket.json")),
    ("l_bracket", include_str!("../data/l_bracket.json")),
    ("l_shape", include_str!("../data/l_shape.json")),
    ("long_strip", include_str!("../data/long_strip.json")),
    ("plug", include_str!("../data/plug.json")),
    ("rectangle", include_str!("../data/rectangle.json")),
    (
        "slotted_bracket",
        include_str!("../data/slotted_bracket.json"),
    ),
    ("t_bracket", include_str!("../data/t_bracket.json")),
    (
        "tabbed_bracket",
        include_str!("../data/tabbed_bracket.json"),
    ),
    ("trapezoid", include_str!("../data/trapezoid.json")),
    ("u_bracket", include_str!("../data/u_bracket.json")),
    ("z_bracket", include_str!("../data/z_bracket.json")),
];

const NAMES: [&str; BUILTINS.len()] = {
    let mut names = [""; BUILTINS.len()];
    let mut i = 0;
    while i < BUILTINS.len() {
        names[i] = BUILTINS[i].0;
        i += 1;
    }
    names
};

/// Names of the built-in shapes, sorted.
///
/// ```
/// let names = pushgrasp_shapes::builtin_names();
/// assert!(names.is_sorted());
/// assert!(names.contains(&pushgrasp_shapes::DEFAULT_SHAPE));
/// ```
pub fn builtin_names() -> &'static [&'static str] {
    &NAMES
}

/// The embedded JSON text of a built-in shape, exactly as shipped.
///
/// ```
/// let text = pushgrasp_shapes::builtin_json("rectangle").expect("built in");
/// assert!(text.contains("\"vertices\""));
/// ```
pub fn builtin_json(name: &str) -> Option<&'static str> {
    BUILTINS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, json)| *json)
}

/// A built-in shape by name, parsed on demand; `None` for an unknown name.
///
/// ```
/// let t = pushgrasp_shapes::builtin("t_bracket").expect("built in");
/// assert_eq!(t.name, "t_bracket");
/// assert!(pushgrasp_shapes::builtin("no_such_part").is_none());
/// ```
pub fn builtin(name: &str) -> Option<ShapeFile> {
    // The embedded files are checked by the crate's tests, so parsing succeeds.
    builtin_json(name).and_then(|json| ShapeFile::from_json_str(json).ok())
}

/// All built-in shapes, in [`builtin_names`] order.
///
/// ```
/// let all = pushgrasp_shapes::all_builtins();
/// assert_eq!(all.len(), pushgrasp_shapes::builtin_names().len());
/// ```
pub fn all_builtins() -> Vec<ShapeFile> {
    NAMES.iter().filter_map(|n| builtin(n)).collect()
}
