//! Grey image -> the part's pixel mask: threshold, polarity, blobs, holes.

use std::borrow::Cow;

use image::{GrayImage, Luma};
use imageproc::contrast::otsu_level;
use imageproc::distance_transform::Norm;
use imageproc::region_labelling::{Connectivity, connected_components};

use crate::error::{BlobInfo, Border, PixelBox, VisionError};
use crate::options::{ContourOptions, Pick, Polarity, Threshold};

/// Foreground value of the binary masks.
pub(crate) const ON: u8 = 255;

/// The part's silhouette and how it was found.
#[derive(Debug, Clone)]
pub(crate) struct Silhouette {
    pub threshold: u8,
    pub polarity: Polarity,
    pub dark_mean: f64,
    pub light_mean: f64,
    /// The part's pixels (`ON`), cropped to its bounding box plus a margin of
    /// one background pixel on every side.
    pub mask: GrayImage,
    /// Image column and row of `mask`'s pixel (0, 0).
    pub origin: (u32, u32),
    /// The part's blob as found (before hole filling).
    pub part: BlobInfo,
    /// Pixels of the final mask (after hole filling when enabled).
    pub area_px: u64,
    pub blobs_removed: usize,
    pub removed_pixels: u64,
    pub holes: usize,
    pub hole_pixels: u64,
}

#[derive(Debug, Clone, Copy)]
struct BlobStats {
    area: u64,
    left: u32,
    top: u32,
    right: u32,
    bottom: u32,
}

impl BlobStats {
    fn info(&self) -> BlobInfo {
        BlobInfo {
            area_px: self.area,
            bbox: PixelBox {
                left: self.left,
                top: self.top,
                right: self.right,
                bottom: self.bottom,
            },
        }
    }
}

/// Largest image on which `imageproc`'s Otsu level is computed directly: its
/// histogram sums `level * count` in `u32`, which stays exact while no count
/// exceeds `2^24`. Larger images are decimated for the level only.
const OTSU_MAX_PIXELS: u64 = 1 << 24;

pub(crate) fn segment(
    gray: &GrayImage,
    options: &ContourOptions,
) -> Result<Silhouette, VisionError> {
    let (width, height) = gray.dimensions();
    crate::decode::check_size(width, height)?;
    let gray: Cow<'_, GrayImage> = if options.smooth_sigma > 0.0 {
        Cow::Owned(imageproc::filter::gaussian_blur_f32(
            gray,
            options.smooth_sigma,
        ))
    } else {
        Cow::Borrowed(gray)
    };

    let mut hist = [0u64; 256];
    for p in gray.pixels() {
        hist[usize::from(p.0[0])] += 1;
    }
    let lo = hist.iter().position(|&h| h > 0).unwrap_or(0);
    let hi = hist.iter().rposition(|&h| h > 0).unwrap_or(0);
    if lo == hi {
        return Err(VisionError::UniformImage { value: lo as u8 });
    }

    let threshold = match options.threshold {
        Threshold::Fixed(t) => t,
        Threshold::Otsu => otsu(&gray),
    };
    let class_mean = |range: std::ops::RangeInclusive<usize>| {
        let (mut n, mut sum) = (0u64, 0f64);
        for level in range {
            n += hist[level];
            sum += level as f64 * hist[level] as f64;
        }
        (n, if n > 0 { sum / n as f64 } else { f64::NAN })
    };
    let t = usize::from(threshold);
    let (n_dark, dark_mean) = class_mean(0..=t);
    let (n_light, light_mean) = if t < 255 {
        class_mean(t + 1..=255)
    } else {
        (0, f64::NAN)
    };

    // Polarity: the class holding most of the border pixels is the background.
    let polarity = match options.polarity {
        Polarity::Auto => {
            let (mut light, mut total) = (0u64, 0u64);
            for_each_border_pixel(width, height, |x, y| {
                total += 1;
                if gray.get_pixel(x, y).0[0] > threshold {
                    light += 1;
                }
            });
            if 2 * light >= total {
                Polarity::DarkOnLight
            } else {
                Polarity::LightOnDark
            }
        }
        p => p,
    };
    let no_part = |reason: String| VisionError::NoPart {
        reason,
        threshold,
        polarity,
    };
    let part_pixels = match polarity {
        Polarity::LightOnDark => n_light,
        _ => n_dark,
    };
    if n_dark == 0 || n_light == 0 || part_pixels == 0 {
        let side = if n_light == 0 { "at or below" } else { "above" };
        return Err(no_part(format!("every pixel is {side} the threshold")));
    }
    if light_mean - dark_mean < options.min_contrast {
        return Err(VisionError::LowContrast {
            threshold,
            dark_mean,
            light_mean,
            min_contrast: options.min_contrast,
        });
    }

    let is_part = |v: u8| match polarity {
        Polarity::LightOnDark => v > threshold,
        _ => v <= threshold,
    };
    let mut fg = GrayImage::from_fn(width, height, |x, y| {
        Luma([if is_part(gray.get_pixel(x, y).0[0]) {
            ON
        } else {
            0
        }])
    });
    drop(gray);
    if options.open_radius > 0 {
        imageproc::morphology::open_mut(&mut fg, Norm::LInf, options.open_radius);
    }

    let labels = connected_components(&fg, Connectivity::Eight, Luma([0u8]));
    let mut blobs: Vec<BlobStats> = Vec::new();
    for (x, y, l) in labels.enumerate_pixels() {
        let l = l.0[0] as usize;
        if l == 0 {
            continue;
        }
        if blobs.len() < l {
            blobs.resize(
                l,
                BlobStats {
                    area: 0,
                    left: u32::MAX,
                    top: u32::MAX,
                    right: 0,
                    bottom: 0,
                },
            );
        }
        let b = &mut blobs[l - 1];
        b.area += 1;
        b.left = b.left.min(x);
        b.top = b.top.min(y);
        b.right = b.right.max(x);
        b.bottom = b.bottom.max(y);
    }
    // `blobs[l - 1]` is label `l`; labels are dense, but skip any unused one.
    let mut order: Vec<usize> = (0..blobs.len()).filter(|&i| blobs[i].area > 0).collect();
    // Largest first; equal areas keep raster order (the sort is stable).
    order.sort_by(|&a, &b| blobs[b].area.cmp(&blobs[a].area));
    let Some(&chosen) = order.first() else {
        return Err(no_part(
            "nothing is left after the morphological opening".to_owned(),
        ));
    };
    let largest = blobs[chosen];
    if largest.area < options.min_part_area_px {
        return Err(no_part(format!(
            "the largest blob has {} pixels, fewer than the minimum part area of {}",
            largest.area, options.min_part_area_px
        )));
    }
    let rival_min = options.similar_fraction * largest.area as f64;
    let rivals: Vec<BlobInfo> = order
        .iter()
        .map(|&i| blobs[i])
        .take_while(|b| b.area as f64 >= rival_min)
        .map(|b| b.info())
        .collect();
    if rivals.len() > 1 && options.pick == Pick::Unique {
        return Err(VisionError::SeveralParts {
            count: rivals.len(),
            parts: rivals,
        });
    }
    let mut sides = Vec::new();
    if largest.left == 0 {
        sides.push(Border::Left);
    }
    if largest.right + 1 == width {
        sides.push(Border::Right);
    }
    if largest.top == 0 {
        sides.push(Border::Top);
    }
    if largest.bottom + 1 == height {
        sides.push(Border::Bottom);
    }
    if !sides.is_empty() {
        return Err(VisionError::TouchesBorder {
            sides,
            part: largest.info(),
        });
    }
    let total_fg: u64 = blobs.iter().map(|b| b.area).sum();

    // Crop with a one-pixel background margin (inside the image: the part
    // does not touch its border).
    let origin = (largest.left - 1, largest.top - 1);
    let (cw, ch) = (
        largest.right - largest.left + 3,
        largest.bottom - largest.top + 3,
    );
    let label = (chosen + 1) as u32;
    let mut mask = GrayImage::from_fn(cw, ch, |x, y| {
        let (ix, iy) = (x + origin.0, y + origin.1);
        let inside = x > 0 && y > 0 && x + 1 < cw && y + 1 < ch;
        Luma([if inside && labels.get_pixel(ix, iy).0[0] == label {
            ON
        } else {
            0
        }])
    });
    drop(labels);

    // Holes: background regions (4-connected, the dual of the part's
    // 8-connectivity) that do not reach the crop's margin.
    let background = GrayImage::from_fn(cw, ch, |x, y| {
        Luma([if mask.get_pixel(x, y).0[0] == ON {
            0
        } else {
            ON
        }])
    });
    let bg_labels = connected_components(&background, Connectivity::Four, Luma([0u8]));
    let outside = bg_labels.get_pixel(0, 0).0[0];
    let mut hole_ids = std::collections::BTreeSet::new();
    let mut hole_pixels = 0u64;
    for p in bg_labels.pixels() {
        let l = p.0[0];
        if l != 0 && l != outside {
            hole_ids.insert(l);
            hole_pixels += 1;
        }
    }
    if options.fill_holes && hole_pixels > 0 {
        for (m, l) in mask.pixels_mut().zip(bg_labels.pixels()) {
            let l = l.0[0];
            if l != 0 && l != outside {
                m.0[0] = ON;
            }
        }
    }
    let area_px = if options.fill_holes {
        largest.area + hole_pixels
    } else {
        largest.area
    };

    Ok(Silhouette {
        threshold,
        polarity,
        dark_mean,
        light_mean,
        mask,
        origin,
        part: largest.info(),
        area_px,
        blobs_removed: order.len() - 1,
        removed_pixels: total_fg - largest.area,
        holes: hole_ids.len(),
        hole_pixels,
    })
}

/// Otsu's level, on a decimated copy when the image is too large for
/// `imageproc`'s `u32` histogram arithmetic.
fn otsu(gray: &GrayImage) -> u8 {
    let (w, h) = gray.dimensions();
    let pixels = u64::from(w) * u64::from(h);
    if pixels <= OTSU_MAX_PIXELS {
        return otsu_level(gray);
    }
    let mut step = 2u32;
    while (u64::from(w.div_ceil(step)) * u64::from(h.div_ceil(step))) > OTSU_MAX_PIXELS {
        step += 1;
    }
    let small = GrayImage::from_fn(w.div_ceil(step), h.div_ceil(step), |x, y| {
        *gray.get_pixel(x * step, y * step)
    });
    otsu_level(&small)
}

fn for_each_border_pixel(width: u32, height: u32, mut f: impl FnMut(u32, u32)) {
    for x in 0..width {
        f(x, 0);
        if height > 1 {
            f(x, height - 1);
        }
    }
    for y in 1..height.saturating_sub(1) {
        f(0, y);
        if width > 1 {
            f(width - 1, y);
        }
    }
}
