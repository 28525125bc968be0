//! # pushgrasp-vision
//!
//! From a photo of a flat part to the outline the planner works on: the
//! contoured polygon `S_I`, its filtered version `S_0` and a nominal centre
//! of mass, as in section VI of Kehoe, Berenson and Goldberg (ICRA 2012),
//! where the part lay on a whiteboard, was photographed and contoured.
//!
//! ## Pipeline ([`contour_image`])
//!
//! 1. Decode PNG or JPEG ([`decode_gray`], [`load_gray`]) to 8-bit grey;
//!    transparency is composited over white.
//! 2. Optionally blur (`smooth_sigma`), then threshold: Otsu's level by
//!    default, or a fixed level. Grey levels `<= t` are *dark*, `> t`
//!    *light*. The polarity says which class is the part; `Auto` takes the
//!    class holding most of the image's border pixels as the background.
//! 3. Optionally open the mask (`open_radius`). Label 8-connected blobs;
//!    blobs under `min_blob_fraction` of the largest are specks. Another blob
//!    of at least `similar_fraction` of the largest is a rival part: an error
//!    unless `pick` is `Largest`. The part must not touch the image border.
//!    Holes (4-connected background regions not reaching the outside) are
//!    filled unless `fill_holes` is off.
//! 4. Trace the outer border (Suzuki-Abe, `imageproc`), cut off one-pixel
//!    spurs and lobes pinched off at a single pixel, merge straight runs,
//!    then reduce the pixel staircase with the project's polygon RDP
//!    (`pushgrasp_core::filter_polygon`) at `staircase_px` pixels (by default
//!    1% of the contour's radius, at least 1 px). Unless `fit_edges` is off,
//!    refit each edge by least squares to its boundary pixels and put the
//!    vertices where neighbouring edges meet, which restores corners rounded
//!    by blur; short edges at such corners are dropped. With the default
//!    `Boundary::PixelEdges` every edge is moved outward by half a pixel
//!    (see below). That is `S_I`; then `S_0 = filter(S_I, d_I)`.
//! 5. The centre of mass is the user's value or the area centroid of the
//!    final pixel mask.
//!
//! ## Coordinates
//!
//! The output frame is right-handed with **y up**: a point at image column
//! `u` and row `v` (continuous; pixel `(c, r)` covers `[c, c+1] x [r, r+1]`,
//! row 0 at the top) has `x = u`, `y = H - v`, with `H` the image height,
//! all times `scale` when one is given. Pixel `(c, r)`'s centre is therefore
//! `(c + 0.5, H - r - 0.5)`, and the silhouette centroid is the mean of the
//! part pixels' centres. Polygons are stored counter-clockwise.
//!
//! The traced border runs through the **centres** of the part's boundary
//! pixels (as OpenCV's `findContours` does), 0.35 to 0.5 px inside the
//! outline of the silhouette's pixel squares. `Boundary::PixelEdges` (the
//! default) moves the reduced outline out by half a pixel along each edge's
//! normal, which removes that bias (the mean signed distance to the true
//! outline drops from about -0.45 px to about 0 on the test images);
//! `Boundary::PixelCentres` keeps the centre contour.
//!
//! ```
//! use pushgrasp_vision::{contour_image, synth, ContourOptions};
//!
//! let shape = pushgrasp_shapes::builtin("rectangle").expect("built in");
//! let render = synth::RenderOptions { width: 128, height: 128, ..Default::default() }
//!     .placed(synth::Placement { scale: 0.25, ..Default::default() });
//! let image = synth::render_shape(&shape, &render)?;
//! let part = contour_image(&image.image, &ContourOptions::default())?;
//! assert_eq!(part.nominal.len(), 4);
//! assert!((part.center_of_mass - image.center_of_mass).norm() < 0.5);
//! let file = part.shape_file("rectangle_from_image");
//! assert_eq!(file.vertices.len(), 4);
//! # Ok::<(), pushgrasp_vision::VisionError>(())
//! ```

mod decode;
mod error;
pub mod metrics;
mod options;
mod outline;
mod segment;
pub mod synth;

use std::path::Path;

pub use decode::{MAX_PIXELS, MAX_SIDE, decode_gray, load_gray};
pub use error::{BlobInfo, Border, PixelBox, VisionError};
pub use image::GrayImage;
pub use options::{Boundary, ContourOptions, Pick, Polarity, Threshold};

use pushgrasp_core::{Point, Polygon};
use pushgrasp_shapes::ShapeFile;
use serde::{Serialize, Serializer};

/// Where the nominal centre of mass came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CenterOfMassSource {
    /// The area centroid of the part's pixel mask.
    Silhouette,
    /// The `center_of_mass` option.
    User,
}

/// The outline of the part found in an image, and how it was found.
///
/// Coordinates are in the output frame (see the crate docs) and in `units`
/// (`"px"`, or `"mm"` when a scale was given); areas in `units^2`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[non_exhaustive]
pub struct PartOutline {
    /// `S_I`: the traced contour after spur removal, collinear merging and
    /// the staircase reduction.
    #[serde(serialize_with = "polygon_vertices")]
    pub input: Polygon,
    /// `S_0 = filter(S_I, d_I)`: the nominal outline for the planner.
    #[serde(serialize_with = "polygon_vertices")]
    pub nominal: Polygon,
    /// The centre of mass to plan with.
    pub center_of_mass: Point,
    /// Whether `center_of_mass` is the silhouette's centroid or the user's.
    pub center_of_mass_source: CenterOfMassSource,
    /// The area centroid of the part's pixel mask (whatever was used).
    pub silhouette_centroid: Point,
    /// The threshold used: grey levels `<= threshold` are dark.
    pub threshold: u8,
    /// Whether the threshold came from Otsu's method or the options.
    pub threshold_mode: Threshold,
    /// The polarity used (never `Auto`).
    pub polarity: Polarity,
    /// Mean grey level of the dark class.
    pub dark_mean: f64,
    /// Mean grey level of the light class.
    pub light_mean: f64,
    /// Pixels of the part's mask (holes included when filled).
    pub area_px: u64,
    /// `area_px * scale^2`: the silhouette's area in `units^2`.
    pub area: f64,
    /// Area enclosed by `S_0`, in `units^2`: close to `area` with
    /// `Boundary::PixelEdges`, about half a pixel times the perimeter less
    /// with `Boundary::PixelCentres`.
    pub polygon_area: f64,
    /// The part's bounding box in pixel indices.
    pub bbox_px: PixelBox,
    /// The same box in the output frame, `[x_min, y_min, x_max, y_max]` over
    /// the pixels' full extent.
    pub bbox: [f64; 4],
    /// Blobs removed: specks and smaller objects other than the part.
    pub blobs_removed: usize,
    /// Their total pixels.
    pub removed_pixels: u64,
    /// Holes found in the part.
    pub holes: usize,
    /// Their total pixels.
    pub hole_pixels: u64,
    /// Whether the holes were filled (option `fill_holes`).
    pub holes_filled: bool,
    /// Points on the traced pixel border, before any reduction.
    pub traced_points: usize,
    /// Vertices after spur removal and collinear merging (before the
    /// staircase reduction).
    pub corner_points: usize,
    /// Image width in pixels.
    pub image_width: u32,
    /// Image height in pixels.
    pub image_height: u32,
    /// Output units per pixel (1 without a scale).
    pub units_per_pixel: f64,
    /// `"px"` or `"mm"`.
    pub units: String,
    /// The outline convention used: the requested one, or `PixelCentres`
    /// when the half-pixel offset would not have been a simple polygon.
    pub boundary: Boundary,
    /// Whether `S_I`'s vertices come from fitted edge lines (option
    /// `fit_edges`; false also when the fit did not give a simple polygon).
    pub edges_fitted: bool,
    /// The staircase tolerance used, in pixels (the option, or the automatic
    /// value).
    pub staircase_px: f64,
    /// `d_I` used (a fraction of `S_I`'s `R_max`).
    pub input_filter: f64,
}

fn polygon_vertices<S: Serializer>(p: &Polygon, s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(p.vertices().iter().map(|v| [v.x, v.y]))
}

impl PartOutline {
    /// The result as a shape file for `--polygon`: `S_0` and the centre of
    /// mass, in the result's units. Planning it with `d_I = 0` gives back
    /// `S_0` (it has no collinear vertices left to merge).
    ///
    /// ```
    /// # use pushgrasp_vision::{contour_image, synth, ContourOptions};
    /// # let shape = pushgrasp_shapes::builtin("trapezoid").expect("built in");
    /// # let opts = synth::RenderOptions { width: 128, height: 128, ..Default::default() }
    /// #     .placed(synth::Placement { scale: 0.25, ..Default::default() });
    /// # let image = synth::render_shape(&shape, &opts)?;
    /// let part = contour_image(&image.image, &ContourOptions::default())?;
    /// let json = part.shape_file("trapezoid_photo").to_json_pretty();
    /// let back = pushgrasp_shapes::ShapeFile::from_json_str(&json).expect("valid shape file");
    /// assert_eq!(back.vertices.len(), part.nominal.len());
    /// assert_eq!(back.units, "px");
    /// # Ok::<(), pushgrasp_vision::VisionError>(())
    /// ```
    pub fn shape_file(&self, name: &str) -> ShapeFile {
        let name = if name.trim().is_empty() {
            pushgrasp_shapes::DEFAULT_NAME.to_owned()
        } else {
            name.to_owned()
        };
        let polarity = match self.polarity {
            Polarity::LightOnDark => "light on dark",
            _ => "dark on light",
        };
        ShapeFile {
            name,
            description: format!(
                "contoured from a {}x{} image: threshold {} ({}), {polarity}, {} px, \
                 staircase {:.2} px, d_I {}",
                self.image_width,
                self.image_height,
                self.threshold,
                self.threshold_mode,
                self.area_px,
                self.staircase_px,
                self.input_filter
            ),
            units: self.units.clone(),
            vertices: self.nominal.vertices().iter().map(|v| [v.x, v.y]).collect(),
            center_of_mass: Some([self.center_of_mass.x, self.center_of_mass.y]),
        }
    }
}

/// Finds the part in a grey image and returns its outline.
///
/// See the crate docs for the pipeline and the frame. Errors name what went
/// wrong: [`VisionError::UniformImage`], [`VisionError::LowContrast`],
/// [`VisionError::NoPart`], [`VisionError::TouchesBorder`],
/// [`VisionError::SeveralParts`], [`VisionError::Outline`],
/// [`VisionError::InvalidOption`], [`VisionError::EmptyImage`],
/// [`VisionError::TooLarge`].
pub fn contour_image(
    image: &GrayImage,
    options: &ContourOptions,
) -> Result<PartOutline, VisionError> {
    options.validate()?;
    let sil = segment::segment(image, options)?;
    let (width, height) = image.dimensions();
    let outline = outline::outline(
        &sil.mask,
        sil.origin,
        height,
        outline::Finish {
            staircase_px: options.staircase_px,
            input_filter: options.input_filter,
            boundary: options.boundary,
            fit_edges: options.fit_edges,
        },
    )?;

    let s = options.units_per_pixel();
    let h = f64::from(height);
    let (mut sx, mut sy, mut n) = (0f64, 0f64, 0u64);
    for (x, y, p) in sil.mask.enumerate_pixels() {
        if p.0[0] == segment::ON {
            sx += f64::from(x + sil.origin.0) + 0.5;
            sy += h - f64::from(y + sil.origin.1) - 0.5;
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    let silhouette_centroid = Point::new(s * sx / n, s * sy / n);
    let scaled = |p: &Polygon| -> Result<Polygon, VisionError> {
        if s == 1.0 {
            return Ok(p.clone());
        }
        let v: Vec<Point> = p
            .vertices()
            .iter()
            .map(|v| Point::new(s * v.x, s * v.y))
            .collect();
        Ok(Polygon::new(&v)?)
    };
    let input = scaled(&outline.input)?;
    let nominal = scaled(&outline.nominal)?;
    let (center_of_mass, center_of_mass_source) = match options.center_of_mass {
        Some([x, y]) => (Point::new(x, y), CenterOfMassSource::User),
        None => (silhouette_centroid, CenterOfMassSource::Silhouette),
    };
    let b = sil.part.bbox;
    let bbox = [
        s * f64::from(b.left),
        s * (h - f64::from(b.bottom) - 1.0),
        s * (f64::from(b.right) + 1.0),
        s * (h - f64::from(b.top)),
    ];
    Ok(PartOutline {
        polygon_area: nominal.area(),
        input,
        nominal,
        center_of_mass,
        center_of_mass_source,
        silhouette_centroid,
        threshold: sil.threshold,
        threshold_mode: options.threshold,
        polarity: sil.polarity,
        dark_mean: sil.dark_mean,
        light_mean: sil.light_mean,
        area_px: sil.area_px,
        area: sil.area_px as f64 * s * s,
        bbox_px: b,
        bbox,
        blobs_removed: sil.blobs_removed,
        removed_pixels: sil.removed_pixels,
        holes: sil.holes,
        hole_pixels: sil.hole_pixels,
        holes_filled: options.fill_holes,
        traced_points: outline.traced_points,
        corner_points: outline.raw.len(),
        image_width: width,
        image_height: height,
        units_per_pixel: s,
        units: options.units().to_owned(),
        boundary: outline.boundary,
        edges_fitted: outline.edges_fitted,
        staircase_px: outline.staircase_px,
        input_filter: options.input_filter,
    })
}

/// Decodes PNG or JPEG bytes and finds the part: [`decode_gray`] then
/// [`contour_image`].
///
/// ```
/// use pushgrasp_vision::{contour_bytes, ContourOptions, VisionError};
/// let err = contour_bytes(&[0x89, b'P', b'N', b'G'], &ContourOptions::default()).unwrap_err();
/// assert!(matches!(err, VisionError::Decode(_)));
/// ```
pub fn contour_bytes(bytes: &[u8], options: &ContourOptions) -> Result<PartOutline, VisionError> {
    options.validate()?;
    contour_image(&decode_gray(bytes)?, options)
}

/// Reads an image file and finds the part: [`load_gray`] then
/// [`contour_image`].
pub fn contour_file(
    path: impl AsRef<Path>,
    options: &ContourOptions,
) -> Result<PartOutline, VisionError> {
    options.validate()?;
    contour_image(&load_gray(path)?, options)
}
