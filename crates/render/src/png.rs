//! SVG to PNG through resvg and tiny-skia.

use std::sync::{Arc, OnceLock};

use resvg::tiny_skia;
use resvg::usvg;

/// Why an SVG could not be rendered to PNG.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// The scale is not a positive finite number.
    #[error("invalid PNG scale {0}: expected a positive finite number")]
    Scale(f64),
    /// The SVG could not be parsed.
    #[error("invalid SVG: {0}")]
    Svg(#[from] usvg::Error),
    /// The scaled picture is empty or too large for a pixmap.
    #[error("cannot render a {width} x {height} pixel picture (empty or too large)")]
    Size { width: f64, height: f64 },
    /// PNG encoding failed.
    #[error("PNG encoding failed: {0}")]
    Encode(String),
}

/// Largest side of a rendered picture, in pixels.
pub const MAX_PNG_SIDE: f64 = 16_384.0;

/// The system's fonts, loaded once. Empty when the machine has none: text
/// then simply does not appear in PNGs (the SVG keeps it).
fn fonts() -> Arc<usvg::fontdb::Database> {
    static FONTS: OnceLock<Arc<usvg::fontdb::Database>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            let mut db = usvg::fontdb::Database::new();
            db.load_system_fonts();
            // Our SVGs ask for DejaVu Sans, Liberation Sans, Arial, Helvetica,
            // then the generic sans-serif; point that generic name at a face
            // that exists, preferring a sans one.
            let families: Vec<String> = db
                .faces()
                .filter_map(|f| f.families.first().map(|(name, _)| name.clone()))
                .collect();
            let preferred = [
                "DejaVu Sans",
                "Liberation Sans",
                "Arial",
                "Noto Sans",
                "FreeSans",
            ];
            let pick = preferred
                .iter()
                .find(|p| families.iter().any(|f| f == *p))
                .map(|p| p.to_string())
                .or_else(|| families.iter().find(|f| f.contains("Sans")).cloned())
                .or_else(|| families.first().cloned());
            if let Some(family) = pick {
                db.set_sans_serif_family(family);
            }
            Arc::new(db)
        })
        .clone()
}

/// Whether any font was found for PNG text (a diagnostic; rendering works
/// either way).
pub fn fonts_available() -> bool {
    !fonts().is_empty()
}

/// Renders `svg` to PNG bytes at `scale` times its own pixel size (1.0 keeps
/// the SVG's `width` x `height`; 2.0 doubles both).
pub fn render_png(svg: &str, scale: f64) -> Result<Vec<u8>, RenderError> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(RenderError::Scale(scale));
    }
    let options = usvg::Options {
        fontdb: fonts(),
        font_family: "DejaVu Sans".to_string(),
        ..usvg::Options::default()
    };
    let tree = usvg::Tree::from_str(svg, &options)?;
    let size = tree.size();
    let (w, h) = (
        (f64::from(size.width()) * scale).ceil(),
        (f64::from(size.height()) * scale).ceil(),
    );
    let too_big = || RenderError::Size {
        width: w,
        height: h,
    };
    if !(w >= 1.0 && h >= 1.0 && w <= MAX_PNG_SIDE && h <= MAX_PNG_SIDE) {
        return Err(too_big());
    }
    let mut pixmap = tiny_skia::Pixmap::new(w as u32, h as u32).ok_or_else(too_big)?;
    pixmap.fill(tiny_skia::Color::WHITE);
    let s = scale as f32;
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(s, s),
        &mut pixmap.as_mut(),
    );
    pixmap
        .encode_png()
        .map_err(|e| RenderError::Encode(e.to_string()))
}
