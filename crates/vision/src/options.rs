//! Options of the pipeline, with the defaults a CLI should expose.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;

use crate::error::VisionError;

/// How the grey level separating part from background is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case", tag = "mode", content = "value")]
pub enum Threshold {
    /// Otsu's method on the grey-level histogram (the default).
    #[default]
    Otsu,
    /// A fixed level: grey levels `<= t` are dark, `> t` are light.
    Fixed(u8),
}

impl fmt::Display for Threshold {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Threshold::Otsu => f.write_str("otsu"),
            Threshold::Fixed(t) => write!(f, "{t}"),
        }
    }
}

impl FromStr for Threshold {
    type Err = String;

    /// `otsu` or a grey level `0`..=`255`.
    ///
    /// ```
    /// use pushgrasp_vision::Threshold;
    /// assert_eq!("otsu".parse(), Ok(Threshold::Otsu));
    /// assert_eq!("128".parse(), Ok(Threshold::Fixed(128)));
    /// assert!("300".parse::<Threshold>().is_err());
    /// ```
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("otsu") || s.eq_ignore_ascii_case("auto") {
            return Ok(Threshold::Otsu);
        }
        s.parse::<u8>().map(Threshold::Fixed).map_err(|_| {
            format!("invalid threshold `{s}`: expected `otsu` or a grey level from 0 to 255")
        })
    }
}

/// Which side of the threshold is the part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    /// Decide from the image: the class that holds the majority of the
    /// pixels on the image's border is the background (ties: dark on light).
    #[default]
    Auto,
    /// A dark part on a light background (the paper's whiteboard).
    DarkOnLight,
    /// A light part on a dark background.
    LightOnDark,
}

impl fmt::Display for Polarity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Polarity::Auto => "auto polarity",
            Polarity::DarkOnLight => "dark part on light background",
            Polarity::LightOnDark => "light part on dark background",
        })
    }
}

impl FromStr for Polarity {
    type Err = String;

    /// `auto`, `dark` (or `dark-on-light`), `light` (or `light-on-dark`).
    ///
    /// ```
    /// use pushgrasp_vision::Polarity;
    /// assert_eq!("dark".parse(), Ok(Polarity::DarkOnLight));
    /// assert_eq!("light-on-dark".parse(), Ok(Polarity::LightOnDark));
    /// ```
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().replace('_', "-").as_str() {
            "auto" => Ok(Polarity::Auto),
            "dark" | "dark-on-light" => Ok(Polarity::DarkOnLight),
            "light" | "light-on-dark" => Ok(Polarity::LightOnDark),
            _ => Err(format!(
                "invalid polarity `{s}`: expected `auto`, `dark` (dark part on light background) \
                 or `light` (light part on dark background)"
            )),
        }
    }
}

/// What to do when several blobs are large enough to be the part.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Pick {
    /// Report [`VisionError::SeveralParts`] (the default).
    #[default]
    Unique,
    /// Take the largest blob (on an exact tie, the first in raster order).
    Largest,
}

impl FromStr for Pick {
    type Err = String;

    /// `unique` or `largest`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "unique" => Ok(Pick::Unique),
            "largest" => Ok(Pick::Largest),
            _ => Err(format!(
                "invalid pick `{s}`: expected `unique` (several similar parts are an error) or \
                 `largest`"
            )),
        }
    }
}

/// Which outline the contour follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Boundary {
    /// The outline of the silhouette's pixel squares, approximately: the
    /// pixel-centre contour after the staircase reduction, moved outward by
    /// half a pixel along each edge's normal (mitred corners). This removes
    /// the centre contour's inward bias. The default.
    #[default]
    PixelEdges,
    /// Through the centres of the part's boundary pixels, like OpenCV's
    /// `findContours`: 0.35 to 0.5 px inside the silhouette on average.
    PixelCentres,
}

impl FromStr for Boundary {
    type Err = String;

    /// `edges` or `centres` (also `centers`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "edges" | "pixel-edges" => Ok(Boundary::PixelEdges),
            "centres" | "centers" | "pixel-centres" | "pixel-centers" => Ok(Boundary::PixelCentres),
            _ => Err(format!(
                "invalid boundary `{s}`: expected `edges` (pixel-edge outline) or `centres` \
                 (through boundary pixel centres)"
            )),
        }
    }
}

/// Every option of [`crate::contour_image`]. [`ContourOptions::default`]
/// gives the documented defaults.
///
/// Lengths in pixels are in the image's pixels whatever `scale` is; `scale`
/// only changes the units of the results.
///
/// ```
/// use pushgrasp_vision::{ContourOptions, Pick, Threshold};
/// let options = ContourOptions {
///     threshold: Threshold::Fixed(120),
///     pick: Pick::Largest,
///     scale: Some(0.25), // mm per pixel
///     ..ContourOptions::default()
/// };
/// assert!(options.validate().is_ok());
/// ```
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ContourOptions {
    /// Threshold: Otsu (default) or a fixed grey level.
    pub threshold: Threshold,
    /// Which side of the threshold is the part; `Auto` by default.
    pub polarity: Polarity,
    /// Smallest difference of the two classes' mean grey levels for the
    /// image to count as showing a part (default 20 grey levels).
    pub min_contrast: f64,
    /// Standard deviation in pixels of a Gaussian blur applied to the grey
    /// image before thresholding; 0 (the default) turns it off.
    pub smooth_sigma: f32,
    /// Radius in pixels of a morphological opening (3 x 3 square per unit)
    /// of the part mask, which removes hairs and one-pixel bridges; 0 (the
    /// default) turns it off.
    pub open_radius: u8,
    /// Blobs smaller than this fraction of the largest blob are specks and
    /// are removed (default 0.02).
    pub min_blob_fraction: f64,
    /// The part must have at least this many pixels (default 25).
    pub min_part_area_px: u64,
    /// Another blob of at least this fraction of the largest one's area is a
    /// rival part (default 0.5); smaller ones are removed like specks.
    pub similar_fraction: f64,
    /// What to do with rival parts; `Unique` (an error) by default.
    pub pick: Pick,
    /// Fill holes in the part (default true). The outline is the outer
    /// contour either way; this changes only the area and the centroid of
    /// the silhouette. Turn it off for a part with through-holes whose
    /// centre of mass should account for them.
    pub fill_holes: bool,
    /// RDP tolerance in pixels of the staircase reduction of the raw pixel
    /// contour, giving `S_I`. `None` (the default) is automatic: 1% of the
    /// contour's `R_max`, at least 1 px (so 2 px for a part of radius
    /// 200 px). A digital straight edge's boundary pixels stray up to 1 px
    /// from its chord, and blur and noise add to that; too small a tolerance
    /// leaves spurious vertices along edges and at rounded corners, which
    /// matters because the planner perturbs every vertex independently (see
    /// the crate README). Features smaller than about the tolerance, and
    /// edges shorter than 3 times it at a corner, are smoothed away. 0
    /// only drops exactly collinear points (and turns the edge fit off).
    pub staircase_px: Option<f64>,
    /// Refit every edge of the reduced outline to its boundary pixels (total
    /// least squares, leaving out the pixels near its ends) and put the
    /// vertices where neighbouring edges meet (default true). This recovers
    /// corners that blur has rounded off.
    pub fit_edges: bool,
    /// Pixel-edge (default) or pixel-centre outline.
    pub boundary: Boundary,
    /// `d_I`: filtering distance `S_I -> S_0` as a fraction of `R_max`
    /// (default 0.002, the paper's value for imaged parts).
    pub input_filter: f64,
    /// Millimetres per pixel. `None` (the default) reports everything in
    /// pixels (`units = "px"`); `Some(s)` multiplies every coordinate by `s`
    /// and every area by `s^2` (`units = "mm"`).
    pub scale: Option<f64>,
    /// Centre of mass in the output frame and units (see the crate docs);
    /// `None` (the default) uses the area centroid of the silhouette.
    pub center_of_mass: Option<[f64; 2]>,
}

impl Default for ContourOptions {
    fn default() -> Self {
        ContourOptions {
            threshold: Threshold::Otsu,
            polarity: Polarity::Auto,
            min_contrast: 20.0,
            smooth_sigma: 0.0,
            open_radius: 0,
            min_blob_fraction: 0.02,
            min_part_area_px: 25,
            similar_fraction: 0.5,
            pick: Pick::Unique,
            fill_holes: true,
            staircase_px: None,
            fit_edges: true,
            boundary: Boundary::PixelEdges,
            input_filter: 0.002,
            scale: None,
            center_of_mass: None,
        }
    }
}

impl ContourOptions {
    /// Checks every option's range.
    ///
    /// ```
    /// use pushgrasp_vision::{ContourOptions, VisionError};
    /// let bad = ContourOptions { input_filter: 1.5, ..ContourOptions::default() };
    /// assert!(matches!(bad.validate(), Err(VisionError::InvalidOption { name: "input_filter", .. })));
    /// ```
    pub fn validate(&self) -> Result<(), VisionError> {
        fn check(
            ok: bool,
            name: &'static str,
            value: impl fmt::Debug,
            expected: &'static str,
        ) -> Result<(), VisionError> {
            if ok {
                Ok(())
            } else {
                Err(VisionError::InvalidOption {
                    name,
                    value: format!("{value:?}"),
                    expected,
                })
            }
        }
        check(
            self.min_contrast.is_finite() && (0.0..=255.0).contains(&self.min_contrast),
            "min_contrast",
            self.min_contrast,
            "grey levels in [0, 255]",
        )?;
        check(
            self.smooth_sigma.is_finite() && (0.0..=50.0).contains(&self.smooth_sigma),
            "smooth_sigma",
            self.smooth_sigma,
            "pixels in [0, 50] (0 = off)",
        )?;
        check(
            self.min_blob_fraction.is_finite() && (0.0..=1.0).contains(&self.min_blob_fraction),
            "min_blob_fraction",
            self.min_blob_fraction,
            "a fraction of the largest blob in [0, 1]",
        )?;
        check(
            self.similar_fraction.is_finite()
                && self.similar_fraction > 0.0
                && self.similar_fraction <= 1.0,
            "similar_fraction",
            self.similar_fraction,
            "a fraction of the largest blob in (0, 1]",
        )?;
        if let Some(t) = self.staircase_px {
            check(
                t.is_finite() && (0.0..=100.0).contains(&t),
                "staircase_px",
                t,
                "pixels in [0, 100]",
            )?;
        }
        check(
            self.input_filter.is_finite() && (0.0..1.0).contains(&self.input_filter),
            "input_filter",
            self.input_filter,
            "a fraction of R_max in [0, 1)",
        )?;
        if let Some(s) = self.scale {
            check(
                s.is_finite() && s > 0.0,
                "scale",
                s,
                "a positive number of millimetres per pixel",
            )?;
        }
        if let Some(c) = self.center_of_mass {
            check(
                c[0].is_finite() && c[1].is_finite(),
                "center_of_mass",
                c,
                "finite coordinates",
            )?;
        }
        Ok(())
    }

    /// Units per pixel of the results: `scale`, or 1 for pixels.
    pub fn units_per_pixel(&self) -> f64 {
        self.scale.unwrap_or(1.0)
    }

    /// The units of the results: `"mm"` when `scale` is set, else `"px"`.
    pub fn units(&self) -> &'static str {
        if self.scale.is_some() { "mm" } else { "px" }
    }
}
