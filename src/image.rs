//! `--image FILE`: contouring a photo of the part (the contour stage's input).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use pushgrasp_core::Point;
use pushgrasp_vision::{ContourOptions, PartOutline, Pick, Polarity, Threshold};

use crate::exit::InputError;

/// How a photo is turned into an outline. Used with `--image`.
#[derive(Debug, Clone, Args)]
#[command(next_help_heading = "Image contouring (with --image)")]
pub struct VisionArgs {
    /// Grey-level threshold: `otsu` (automatic) or a level 0-255.
    #[arg(long, default_value = "otsu", value_name = "T")]
    pub threshold: Threshold,

    /// Which side of the threshold is the part: `auto`, `dark` (on a light
    /// surface, as on a whiteboard) or `light` (on a dark surface).
    #[arg(long, default_value = "auto", value_name = "P")]
    pub polarity: Polarity,

    /// When several parts of similar size are seen: `unique` (an error naming
    /// them) or `largest`.
    #[arg(long, default_value = "unique", value_name = "P")]
    pub pick: Pick,

    /// Millimetres per pixel: report the outline and results in millimetres.
    #[arg(long, value_name = "MM_PER_PX")]
    pub scale: Option<f64>,

    /// d_I for images: filtering of the traced outline (fraction of R_max).
    #[arg(long, default_value_t = 0.002, value_name = "F")]
    pub image_di: f64,

    /// Remove blobs smaller than this fraction of the largest one.
    #[arg(long, default_value_t = 0.02, value_name = "F")]
    pub min_blob: f64,
}

impl VisionArgs {
    fn options(&self, com: Option<Point>) -> ContourOptions {
        ContourOptions {
            threshold: self.threshold,
            polarity: self.polarity,
            pick: self.pick,
            scale: self.scale,
            input_filter: self.image_di,
            min_blob_fraction: self.min_blob,
            center_of_mass: com.map(|p| [p.x, p.y]),
            ..ContourOptions::default()
        }
    }

    /// Range-checks the contouring flags even without `--image` (a `--image-di -1` that
    /// would do nothing is still a mistake worth reporting), naming each by its flag.
    pub fn check(&self) -> Result<()> {
        use pushgrasp_vision::VisionError;
        match self.options(None).validate() {
            Ok(()) => Ok(()),
            Err(VisionError::InvalidOption {
                name,
                value,
                expected,
            }) => {
                let flag = match name {
                    "input_filter" => "--image-di",
                    "min_blob_fraction" => "--min-blob",
                    "scale" => "--scale",
                    "threshold" => "--threshold",
                    other => other,
                };
                Err(InputError(format!("{flag} must be {expected}, got {value}")).into())
            }
            Err(other) => Err(InputError(other.to_string()).into()),
        }
    }

    /// What the contour stage needs to trace `bytes` the same way.
    pub fn request(&self, bytes: Vec<u8>) -> pushgrasp_events::ImageInput {
        let name = |v: serde_json::Value| v.as_str().unwrap_or_default().to_string();
        pushgrasp_events::ImageInput {
            bytes,
            threshold: match self.threshold {
                Threshold::Fixed(t) => Some(t),
                _ => None,
            },
            polarity: name(serde_json::to_value(self.polarity).unwrap_or_default()),
            pick: name(serde_json::to_value(self.pick).unwrap_or_default()),
            scale: self.scale,
            input_filter: self.image_di,
            min_blob_fraction: self.min_blob,
        }
    }

    /// Contours an image file's bytes (a photo sent to the station), as [`VisionArgs::contour`].
    pub fn contour_bytes(&self, bytes: &[u8], com: Option<Point>) -> Result<PartOutline> {
        pushgrasp_vision::contour_bytes(bytes, &self.options(com))
            .map_err(|e| InputError(e.to_string()))
            .context("contouring the request's image")
    }

    /// Contours the image at `path`.
    pub fn contour(&self, path: &Path, com: Option<Point>) -> Result<PartOutline> {
        pushgrasp_vision::contour_file(path, &self.options(com))
            .map_err(|e| InputError(e.to_string()))
            .with_context(|| format!("contouring {}", path.display()))
    }
}

/// `pushgrasp contour`: photo in, outline out.
#[derive(Debug, Args)]
pub struct ContourArgs {
    /// The photo (PNG or JPEG).
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "outline",
        conflicts_with = "outline"
    )]
    pub image: Option<PathBuf>,

    /// Instead of a photo, a CAD outline (SVG or DXF) to convert into a shape file in millimetres.
    #[arg(long, value_name = "FILE")]
    pub outline: Option<PathBuf>,

    /// Which loop of `--outline`: an SVG element id, or a DXF layer name or entity handle.
    #[arg(long, value_name = "ID", requires = "outline")]
    pub outline_id: Option<String>,

    /// Nominal centre of mass `X,Y` in output units (default: the silhouette's area centroid).
    #[arg(long, value_name = "X,Y", value_parser = crate::args::parse_point, allow_hyphen_values = true)]
    pub com: Option<Point>,

    #[command(flatten)]
    pub vision: VisionArgs,

    /// Write the outline as a shape file (usable with `--polygon`).
    #[arg(long, value_name = "FILE", help_heading = "Output")]
    pub out: Option<PathBuf>,

    /// Print every contouring figure as JSON.
    #[arg(long, help_heading = "Output")]
    pub json: bool,
}

pub fn run_contour(args: &ContourArgs) -> Result<()> {
    let Some(image) = &args.image else {
        return run_outline_contour(args);
    };
    let outline = args.vision.contour(image, args.com)?;
    let stem = image
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("image");
    if let Some(out) = &args.out {
        let file = outline.shape_file(stem);
        std::fs::write(out, file.to_json_pretty())
            .with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outline)?);
    } else {
        println!(
            "{}: {}x{} px, threshold {} ({:?}), part {:?}: area {:.0} px ({:.1} {u}^2)",
            image.display(),
            outline.image_width,
            outline.image_height,
            outline.threshold,
            outline.threshold_mode,
            outline.polarity,
            outline.area_px,
            outline.area,
            u = outline.units
        );
        println!(
            "outline: {} traced points -> S_I {} vertices -> S_0 {} vertices; centre of mass ({:.2}, {:.2}) {}",
            outline.traced_points,
            outline.input.len(),
            outline.nominal.len(),
            outline.center_of_mass.x,
            outline.center_of_mass.y,
            outline.units
        );
        println!(
            "cleanup: {} small blobs removed, {} holes filled",
            outline.blobs_removed,
            if outline.holes_filled {
                outline.holes
            } else {
                0
            }
        );
        if let Some(out) = &args.out {
            println!("wrote {}", out.display());
        }
    }
    Ok(())
}

/// `contour --outline FILE`: a CAD outline converted into a shape file.
fn run_outline_contour(args: &ContourArgs) -> Result<()> {
    let path = args.outline.as_deref().unwrap_or(std::path::Path::new(""));
    let mut file = crate::args::load_outline(path, args.outline_id.as_deref())?;
    file.center_of_mass = args.com.map(|p| [p.x, p.y]);
    if let Some(out) = &args.out {
        std::fs::write(out, file.to_json_pretty())
            .with_context(|| format!("writing {}", out.display()))?;
    }
    if args.json {
        println!("{}", file.to_json_pretty());
    } else {
        println!(
            "{}: {}, {} vertices in {}",
            path.display(),
            file.description,
            file.vertices.len(),
            file.units
        );
        if let Some(out) = &args.out {
            println!("wrote {}", out.display());
        }
    }
    Ok(())
}
