//! Synthetic photos of parts, for tests and demonstrations.
//!
//! [`render_shape`] draws a [`ShapeFile`] (or [`render_polygon`] a vertex
//! list) into a grey image the way a camera above a whiteboard might see
//! it: anti-aliased edges, optical blur, uneven lighting and sensor noise,
//! all reproducible from a seed (ChaCha8). The part is placed by a
//! similarity ([`Placement`]: scale, rotation, position); the result carries
//! the placed outline and centre of mass in the same y-up frame that
//! [`crate::contour_image`] reports, so the two can be compared directly.
//!
//! ```
//! use pushgrasp_vision::synth::{self, Lighting, Placement, RenderOptions};
//!
//! let plug = pushgrasp_shapes::builtin("plug").expect("built in");
//! let options = RenderOptions {
//!     width: 256,
//!     height: 256,
//!     blur_sigma: 1.0,
//!     noise_sigma: 6.0,
//!     lighting: Lighting::Linear { angle_deg: 30.0, amplitude: 0.15 },
//!     seed: 7,
//!     ..RenderOptions::default()
//! }
//! .placed(Placement { scale: 0.5, rotation_deg: 17.0, ..Placement::default() });
//! let a = synth::render_shape(&plug, &options)?;
//! let b = synth::render_shape(&plug, &options)?;
//! assert_eq!(a.image, b.image); // reproducible
//! let png = synth::encode_png(&a.image)?;
//! assert_eq!(pushgrasp_vision::decode_gray(&png)?, a.image);
//! # Ok::<(), pushgrasp_vision::VisionError>(())
//! ```

use std::io::Cursor;

use image::{GrayImage, Luma};
use pushgrasp_core::Point;
use pushgrasp_shapes::ShapeFile;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::Serialize;

use crate::error::VisionError;

/// How shape coordinates map into the image frame (y up, pixels):
/// `p' = position + scale * R(rotation) * (p - pivot)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Placement {
    /// Image pixels per shape unit (default 1).
    pub scale: f64,
    /// Counter-clockwise rotation in degrees, in the y-up frame (default 0).
    pub rotation_deg: f64,
    /// The shape point that is rotated about and placed at `position`;
    /// `None` (the default) is the area centroid of the outline.
    pub pivot: Option<[f64; 2]>,
    /// Where the pivot lands, in the image frame; `None` (the default) is
    /// the image centre.
    pub position: Option<[f64; 2]>,
}

impl Default for Placement {
    fn default() -> Self {
        Placement {
            scale: 1.0,
            rotation_deg: 0.0,
            pivot: None,
            position: None,
        }
    }
}

impl Placement {
    /// The placement as a function of shape points, for an outline
    /// `vertices` drawn in a `width` x `height` image.
    pub fn resolve(
        &self,
        vertices: &[[f64; 2]],
        width: u32,
        height: u32,
    ) -> impl Fn([f64; 2]) -> Point + use<> {
        let pivot = self.pivot.unwrap_or_else(|| area_centroid(vertices));
        let position = self
            .position
            .unwrap_or([f64::from(width) / 2.0, f64::from(height) / 2.0]);
        let (sin, cos) = self.rotation_deg.to_radians().sin_cos();
        let scale = self.scale;
        move |[x, y]: [f64; 2]| {
            let (dx, dy) = (x - pivot[0], y - pivot[1]);
            Point::new(
                position[0] + scale * (cos * dx - sin * dy),
                position[1] + scale * (sin * dx + cos * dy),
            )
        }
    }
}

/// A brightness gradient across the image, applied as a factor
/// `1 + amplitude * g(x, y)` with `g` in `[-1, 1]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Lighting {
    /// Even illumination (the default).
    #[default]
    Uniform,
    /// Linear ramp: `g` grows along the direction `angle_deg`
    /// (counter-clockwise from +x, y up), -1 and +1 at the image's extremes.
    Linear {
        /// Direction of increasing brightness.
        angle_deg: f64,
        /// Relative brightness change at the extremes.
        amplitude: f64,
    },
    /// Vignetting: `g = 1` at the centre, `-1` at the corners (quadratic in
    /// the distance from the centre).
    Radial {
        /// Relative brightness change.
        amplitude: f64,
    },
}

/// How to draw a synthetic photo.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RenderOptions {
    /// Image width in pixels (default 512).
    pub width: u32,
    /// Image height in pixels (default 512).
    pub height: u32,
    /// Where the part goes (default: its centroid at the image centre, scale 1).
    pub placement: Placement,
    /// Grey level of the part (default 40: dark).
    pub part_level: f32,
    /// Grey level of the background (default 215: a light board).
    pub background_level: f32,
    /// Anti-aliased edges (default true); otherwise a pixel is part or
    /// background by its centre.
    pub anti_alias: bool,
    /// Optical blur: Gaussian standard deviation in pixels (default 0).
    pub blur_sigma: f32,
    /// Uneven lighting (default uniform).
    pub lighting: Lighting,
    /// Additive Gaussian noise, standard deviation in grey levels (default 0).
    pub noise_sigma: f32,
    /// Seed of the noise (ChaCha8).
    pub seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            width: 512,
            height: 512,
            placement: Placement::default(),
            part_level: 40.0,
            background_level: 215.0,
            anti_alias: true,
            blur_sigma: 0.0,
            lighting: Lighting::Uniform,
            noise_sigma: 0.0,
            seed: 0,
        }
    }
}

impl RenderOptions {
    /// The same options with another placement.
    pub fn placed(self, placement: Placement) -> Self {
        RenderOptions { placement, ..self }
    }

    /// The same options with part and background levels swapped (a light
    /// part on a dark background, or back).
    pub fn inverted(self) -> Self {
        RenderOptions {
            part_level: self.background_level,
            background_level: self.part_level,
            ..self
        }
    }

    /// A camera-like setting used by the tests: blur 1 px, noise 6 grey
    /// levels, a 15% linear lighting ramp at 30 degrees, on a dark-on-light
    /// board; the seed as given.
    pub fn photo_like(seed: u64) -> Self {
        RenderOptions {
            blur_sigma: 1.0,
            noise_sigma: 6.0,
            lighting: Lighting::Linear {
                angle_deg: 30.0,
                amplitude: 0.15,
            },
            seed,
            ..RenderOptions::default()
        }
    }

    fn validate(&self) -> Result<(), VisionError> {
        let bad = |name: &'static str, value: String, expected: &'static str| {
            Err(VisionError::InvalidOption {
                name,
                value,
                expected,
            })
        };
        crate::decode::check_size(self.width, self.height)?;
        let p = &self.placement;
        if !(p.scale.is_finite() && p.scale > 0.0) {
            return bad("placement.scale", p.scale.to_string(), "a positive number");
        }
        let finite2 = |v: Option<[f64; 2]>| v.is_none_or(|[x, y]| x.is_finite() && y.is_finite());
        if !(p.rotation_deg.is_finite() && finite2(p.pivot) && finite2(p.position)) {
            return bad("placement", format!("{p:?}"), "finite numbers");
        }
        for (name, v) in [
            ("part_level", self.part_level),
            ("background_level", self.background_level),
        ] {
            if !(v.is_finite() && (0.0..=255.0).contains(&v)) {
                return bad(name, v.to_string(), "a grey level in [0, 255]");
            }
        }
        if !(self.blur_sigma.is_finite() && (0.0..=50.0).contains(&self.blur_sigma)) {
            return bad(
                "blur_sigma",
                self.blur_sigma.to_string(),
                "pixels in [0, 50]",
            );
        }
        if !(self.noise_sigma.is_finite() && self.noise_sigma >= 0.0) {
            return bad(
                "noise_sigma",
                self.noise_sigma.to_string(),
                "a grey-level spread >= 0",
            );
        }
        let amplitude_ok = |a: f64| a.is_finite() && (0.0..=1.0).contains(&a);
        let ok = match self.lighting {
            Lighting::Uniform => true,
            Lighting::Linear {
                angle_deg,
                amplitude,
            } => angle_deg.is_finite() && amplitude_ok(amplitude),
            Lighting::Radial { amplitude } => amplitude_ok(amplitude),
        };
        if !ok {
            return bad(
                "lighting",
                format!("{:?}", self.lighting),
                "finite values, amplitude in [0, 1]",
            );
        }
        Ok(())
    }
}

/// A synthetic photo and the ground truth drawn in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// The image.
    pub image: GrayImage,
    /// The outline as drawn, in the image frame (y up, pixels), in the
    /// input's vertex order.
    pub polygon: Vec<Point>,
    /// The centre of mass as placed (the shape's `center_of_mass`, or its
    /// area centroid).
    pub center_of_mass: Point,
}

/// Draws a shape file's outline; its `center_of_mass` (or area centroid)
/// is placed along with it.
pub fn render_shape(shape: &ShapeFile, options: &RenderOptions) -> Result<Rendered, VisionError> {
    render_polygon(&shape.vertices, shape.center_of_mass, options)
}

/// Draws the polygon `vertices` (shape units, any orientation, y up).
pub fn render_polygon(
    vertices: &[[f64; 2]],
    center_of_mass: Option<[f64; 2]>,
    options: &RenderOptions,
) -> Result<Rendered, VisionError> {
    options.validate()?;
    if vertices.len() < 3
        || vertices
            .iter()
            .any(|v| !(v[0].is_finite() && v[1].is_finite()))
    {
        return Err(VisionError::InvalidOption {
            name: "vertices",
            value: format!("{} vertices", vertices.len()),
            expected: "at least 3 vertices with finite coordinates",
        });
    }
    let (w, h) = (options.width, options.height);
    let place = options.placement.resolve(vertices, w, h);
    let polygon: Vec<Point> = vertices.iter().map(|&v| place(v)).collect();
    let center_of_mass = place(center_of_mass.unwrap_or_else(|| area_centroid(vertices)));

    let coverage = coverage(&polygon, w, h, options.anti_alias)?;
    let (bg, fg) = (options.background_level, options.part_level);
    let mut values: Vec<f32> = coverage.iter().map(|&c| bg + (fg - bg) * c).collect();
    if options.blur_sigma > 0.0 {
        gaussian_blur(&mut values, w as usize, h as usize, options.blur_sigma);
    }
    apply_lighting(&mut values, w, h, options.lighting);
    if options.noise_sigma > 0.0 {
        let mut rng = noise_rng(options.seed);
        for v in &mut values {
            let z: f64 = rng.sample(StandardNormal);
            *v += options.noise_sigma * z as f32;
        }
    }
    let image = GrayImage::from_fn(w, h, |x, y| {
        let v = values[y as usize * w as usize + x as usize];
        Luma([v.round().clamp(0.0, 255.0) as u8])
    });
    Ok(Rendered {
        image,
        polygon,
        center_of_mass,
    })
}

/// Encodes a grey image as PNG.
pub fn encode_png(image: &GrayImage) -> Result<Vec<u8>, VisionError> {
    let mut out = Cursor::new(Vec::new());
    image
        .write_to(&mut out, image::ImageFormat::Png)
        .map_err(VisionError::Encode)?;
    Ok(out.into_inner())
}

/// Encodes a grey image as baseline JPEG with `quality` 1..=100.
pub fn encode_jpeg(image: &GrayImage, quality: u8) -> Result<Vec<u8>, VisionError> {
    let mut out = Vec::new();
    let encoder =
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.clamp(1, 100));
    image
        .write_with_encoder(encoder)
        .map_err(VisionError::Encode)?;
    Ok(out)
}

/// The generator of the noise for `seed`: keyed by the seed's bytes and a
/// fixed tag, independent of any library's seed expansion.
fn noise_rng(seed: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..29].copy_from_slice(b"pushgrasp/synth/noise");
    ChaCha8Rng::from_seed(key)
}

/// Area centroid of a polygon given in any orientation (the vertex mean for
/// a degenerate one).
fn area_centroid(v: &[[f64; 2]]) -> [f64; 2] {
    let n = v.len();
    let (mut a, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let (p, q) = (v[i], v[(i + 1) % n]);
        let c = p[0] * q[1] - q[0] * p[1];
        a += c;
        cx += (p[0] + q[0]) * c;
        cy += (p[1] + q[1]) * c;
    }
    if a.abs() > 0.0 {
        [cx / (3.0 * a), cy / (3.0 * a)]
    } else {
        let m = n.max(1) as f64;
        [
            v.iter().map(|p| p[0]).sum::<f64>() / m,
            v.iter().map(|p| p[1]).sum::<f64>() / m,
        ]
    }
}

/// Fraction of each pixel covered by the polygon (image frame, y up), by
/// tiny-skia's anti-aliased scan converter.
fn coverage(polygon: &[Point], w: u32, h: u32, anti_alias: bool) -> Result<Vec<f32>, VisionError> {
    let invalid = |what: &str| VisionError::InvalidOption {
        name: "render",
        value: what.to_owned(),
        expected: "a drawable polygon in a drawable image",
    };
    let mut pixmap = tiny_skia::Pixmap::new(w, h).ok_or_else(|| invalid("image size"))?;
    let hf = f64::from(h);
    let mut pb = tiny_skia::PathBuilder::new();
    for (i, p) in polygon.iter().enumerate() {
        // Device coordinates: column, row from the top.
        let (u, v) = (p.x as f32, (hf - p.y) as f32);
        if i == 0 {
            pb.move_to(u, v);
        } else {
            pb.line_to(u, v);
        }
    }
    pb.close();
    let path = pb.finish().ok_or_else(|| invalid("degenerate polygon"))?;
    let mut paint = tiny_skia::Paint::default();
    paint.set_color_rgba8(255, 255, 255, 255);
    paint.anti_alias = anti_alias;
    pixmap.fill_path(
        &path,
        &paint,
        tiny_skia::FillRule::Winding,
        tiny_skia::Transform::identity(),
        None,
    );
    Ok(pixmap
        .pixels()
        .iter()
        .map(|p| f32::from(p.alpha()) / 255.0)
        .collect())
}

/// Separable Gaussian blur of a row-major `w x h` buffer, edges clamped.
fn gaussian_blur(values: &mut [f32], w: usize, h: usize, sigma: f32) {
    let radius = (3.0 * sigma).ceil() as usize;
    let kernel: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let d = i as f32 - radius as f32;
            (-0.5 * d * d / (sigma * sigma)).exp()
        })
        .collect();
    let total: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / total).collect();
    let mut tmp = vec![0f32; values.len()];
    let r = radius as isize;
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (k, &kv) in kernel.iter().enumerate() {
                let xx = (x as isize + k as isize - r).clamp(0, w as isize - 1) as usize;
                acc += kv * values[y * w + xx];
            }
            tmp[y * w + x] = acc;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            for (k, &kv) in kernel.iter().enumerate() {
                let yy = (y as isize + k as isize - r).clamp(0, h as isize - 1) as usize;
                acc += kv * tmp[yy * w + x];
            }
            values[y * w + x] = acc;
        }
    }
}

fn apply_lighting(values: &mut [f32], w: u32, h: u32, lighting: Lighting) {
    let (wf, hf) = (f64::from(w), f64::from(h));
    let (cx, cy) = (wf / 2.0, hf / 2.0);
    let g: Box<dyn Fn(f64, f64) -> f64> = match lighting {
        Lighting::Uniform => return,
        Lighting::Linear { angle_deg, .. } => {
            let (s, c) = angle_deg.to_radians().sin_cos();
            let reach = (c.abs() * cx + s.abs() * cy).max(f64::MIN_POSITIVE);
            Box::new(move |x, y| ((x - cx) * c + (y - cy) * s) / reach)
        }
        Lighting::Radial { .. } => {
            let r2 = (cx * cx + cy * cy).max(f64::MIN_POSITIVE);
            Box::new(move |x, y| 1.0 - 2.0 * ((x - cx).powi(2) + (y - cy).powi(2)) / r2)
        }
    };
    let amplitude = match lighting {
        Lighting::Uniform => 0.0,
        Lighting::Linear { amplitude, .. } | Lighting::Radial { amplitude } => amplitude,
    };
    for row in 0..h {
        let y = hf - f64::from(row) - 0.5;
        for col in 0..w {
            let x = f64::from(col) + 0.5;
            let i = row as usize * w as usize + col as usize;
            values[i] *= (1.0 + amplitude * g(x, y)) as f32;
        }
    }
}
