//! A small SVG text writer and the world-to-picture mapping.
//!
//! Polygons are y-up; SVG is y-down. World geometry is written inside a group
//! whose `transform="matrix(s 0 0 -s tx ty)"` flips and scales it (see
//! [`View::world_transform`]), so world coordinates appear unchanged in the
//! file. Text is never written inside that group (it would be mirrored): it is
//! placed in picture pixels with [`View::to_px`].

use std::fmt::Write as _;

use pushgrasp_core::Point;

/// Escapes `&`, `<`, `>`, `"` and `'` for XML text and attribute values.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // Characters XML 1.0 does not allow at all.
            c if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') => {}
            c => out.push(c),
        }
    }
    out
}

/// Formats `v` with at most `decimals` decimals, trailing zeros removed.
/// Non-finite values are written as `0` so the document stays valid.
pub fn num(v: f64, decimals: usize) -> String {
    if !v.is_finite() {
        return "0".to_string();
    }
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" { "0".to_string() } else { s }
}

/// An attribute value: text (escaped) or a number.
#[derive(Debug, Clone)]
pub enum Value {
    /// Escaped on output.
    Text(String),
    /// Formatted with the writer's precision.
    Num(f64),
}

impl From<&str> for Value {
    fn from(s: &str) -> Value {
        Value::Text(s.to_string())
    }
}

impl From<String> for Value {
    fn from(s: String) -> Value {
        Value::Text(s)
    }
}

impl From<&String> for Value {
    fn from(s: &String) -> Value {
        Value::Text(s.clone())
    }
}

impl From<f64> for Value {
    fn from(v: f64) -> Value {
        Value::Num(v)
    }
}

/// Builds an SVG document as text, element by element.
#[derive(Debug)]
pub struct SvgWriter {
    out: String,
    open: Vec<&'static str>,
    /// Decimals for numbers in world units.
    pub decimals: usize,
}

/// Decimals that keep about five significant digits for sizes around `extent`.
pub fn decimals_for(extent: f64) -> usize {
    if !(extent.is_finite() && extent > 0.0) {
        return 3;
    }
    let magnitude = extent.log10().floor() as i64;
    (4 - magnitude).clamp(1, 9) as usize
}

impl SvgWriter {
    /// Starts a document of `width` x `height` pixels (viewBox in pixels too).
    pub fn new(width: f64, height: f64) -> SvgWriter {
        let mut out = String::new();
        let (w, h) = (num(width, 2), num(height, 2));
        let _ = writeln!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Liberation Sans, Arial, Helvetica, sans-serif">"#
        );
        // Every picture has a white background (PNGs would be transparent otherwise).
        let _ = writeln!(
            out,
            r##"<rect id="background" width="{w}" height="{h}" fill="#ffffff"/>"##
        );
        SvgWriter {
            out,
            open: vec!["svg"],
            decimals: 3,
        }
    }

    /// Opens the group of world geometry (y up, flipped into SVG's y down by `view`).
    pub fn open_world(&mut self, view: &View) {
        self.open(
            "g",
            &[
                ("id", "world".into()),
                ("transform", view.world_transform().into()),
                ("stroke-linejoin", "round".into()),
                ("stroke-linecap", "round".into()),
            ],
        );
    }

    fn write_attrs(&mut self, attrs: &[(&str, Value)]) {
        for (name, value) in attrs {
            let v = match value {
                Value::Text(s) => escape(s),
                Value::Num(x) => num(*x, self.decimals),
            };
            let _ = write!(self.out, r#" {name}="{v}""#);
        }
    }

    /// An empty element `<tag .../>`.
    pub fn leaf(&mut self, tag: &str, attrs: &[(&str, Value)]) {
        self.indent();
        let _ = write!(self.out, "<{tag}");
        self.write_attrs(attrs);
        self.out.push_str("/>\n");
    }

    /// A `<line>` from `from` to `to` (world units), then `attrs`.
    pub fn line(&mut self, from: Point, to: Point, attrs: &[(&str, Value)]) {
        let mut all = vec![
            ("x1", Value::Num(from.x)),
            ("y1", Value::Num(from.y)),
            ("x2", Value::Num(to.x)),
            ("y2", Value::Num(to.y)),
        ];
        all.extend(attrs.iter().cloned());
        self.leaf("line", &all);
    }

    /// Opens `<tag ...>`; close it with [`SvgWriter::close`].
    pub fn open(&mut self, tag: &'static str, attrs: &[(&str, Value)]) {
        self.indent();
        let _ = write!(self.out, "<{tag}");
        self.write_attrs(attrs);
        self.out.push_str(">\n");
        self.open.push(tag);
    }

    /// Closes the innermost open element.
    pub fn close(&mut self) {
        if self.open.len() > 1
            && let Some(tag) = self.open.pop()
        {
            self.indent();
            let _ = writeln!(self.out, "</{tag}>");
        }
    }

    /// An element with escaped text content, `<tag ...>text</tag>`.
    pub fn text_element(&mut self, tag: &str, attrs: &[(&str, Value)], text: &str) {
        self.indent();
        let _ = write!(self.out, "<{tag}");
        self.write_attrs(attrs);
        let _ = writeln!(self.out, ">{}</{tag}>", escape(text));
    }

    /// An element with one `<title>` child (a tooltip in browsers).
    pub fn leaf_with_title(&mut self, tag: &'static str, attrs: &[(&str, Value)], title: &str) {
        self.open(tag, attrs);
        self.text_element("title", &[], title);
        self.close();
    }

    /// A `<text>` at a pixel position.
    pub fn text(&mut self, x: f64, y: f64, attrs: &[(&str, Value)], text: &str) {
        let mut all = vec![("x", Value::Text(num(x, 2))), ("y", Value::Text(num(y, 2)))];
        all.extend(attrs.iter().cloned());
        self.text_element("text", &all, text);
    }

    /// A `points` attribute value for `points` with the writer's precision.
    pub fn points(&self, points: &[Point]) -> String {
        let mut s = String::new();
        for (i, p) in points.iter().enumerate() {
            if i > 0 {
                s.push(' ');
            }
            let _ = write!(s, "{},{}", num(p.x, self.decimals), num(p.y, self.decimals));
        }
        s
    }

    /// A `points` attribute with pixel precision (2 decimals).
    pub fn px_points(points: &[(f64, f64)]) -> String {
        let mut s = String::new();
        for (i, (x, y)) in points.iter().enumerate() {
            if i > 0 {
                s.push(' ');
            }
            let _ = write!(s, "{},{}", num(*x, 2), num(*y, 2));
        }
        s
    }

    fn indent(&mut self) {
        for _ in 0..self.open.len() {
            self.out.push_str("  ");
        }
    }

    /// Closes every open element and returns the document.
    pub fn finish(mut self) -> String {
        while self.open.len() > 1 {
            self.close();
        }
        self.out.push_str("</svg>\n");
        self.out
    }
}

/// An axis-aligned box in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min_x: f64,
    pub min_y: f64,
    pub max_x: f64,
    pub max_y: f64,
}

impl Bounds {
    /// An empty box (the first included point defines it).
    pub fn empty() -> Bounds {
        Bounds {
            min_x: f64::INFINITY,
            min_y: f64::INFINITY,
            max_x: f64::NEG_INFINITY,
            max_y: f64::NEG_INFINITY,
        }
    }

    /// Grows the box to hold `p` (non-finite points are ignored).
    pub fn include(&mut self, p: Point) {
        if p.x.is_finite() && p.y.is_finite() {
            self.min_x = self.min_x.min(p.x);
            self.min_y = self.min_y.min(p.y);
            self.max_x = self.max_x.max(p.x);
            self.max_y = self.max_y.max(p.y);
        }
    }

    /// Grows the box to hold every point.
    pub fn include_all<'a>(&mut self, points: impl IntoIterator<Item = &'a Point>) {
        for p in points {
            self.include(*p);
        }
    }

    /// Grows the box to hold a disc.
    pub fn include_circle(&mut self, c: Point, r: f64) {
        self.include(Point::new(c.x - r, c.y - r));
        self.include(Point::new(c.x + r, c.y + r));
    }

    /// Whether no point was included.
    pub fn is_empty(&self) -> bool {
        !(self.min_x <= self.max_x && self.min_y <= self.max_y)
    }

    pub fn width(&self) -> f64 {
        self.max_x - self.min_x
    }

    pub fn height(&self) -> f64 {
        self.max_y - self.min_y
    }

    /// The box grown by `margin` on every side; an empty or flat box becomes
    /// a unit-sized one so the view stays finite.
    pub fn padded(&self, margin: f64) -> Bounds {
        let mut b = if self.is_empty() {
            Bounds {
                min_x: -0.5,
                min_y: -0.5,
                max_x: 0.5,
                max_y: 0.5,
            }
        } else {
            *self
        };
        let extent = b.width().max(b.height());
        let extent = if extent > 0.0 { extent } else { 1.0 };
        let m = margin.max(0.0);
        for (lo, hi) in [(&mut b.min_x, &mut b.max_x), (&mut b.min_y, &mut b.max_y)] {
            if *hi - *lo <= 0.0 {
                *lo -= 0.05 * extent;
                *hi += 0.05 * extent;
            }
            *lo -= m;
            *hi += m;
        }
        b
    }
}

/// Maps world coordinates (y-up) into a pixel rectangle of the picture (y-down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Pixels per world unit.
    pub scale: f64,
    /// Picture pixel of the world box's left edge.
    pub left: f64,
    /// Picture pixel of the world box's top edge.
    pub top: f64,
    /// The world box shown.
    pub world: Bounds,
}

impl View {
    /// Fits `world` into a `width` x `max_height` pixel area at (`left`, `top`),
    /// keeping the aspect ratio and centring horizontally.
    pub fn fit(world: Bounds, left: f64, top: f64, width: f64, max_height: f64) -> View {
        let (w, h) = (world.width().max(1e-12), world.height().max(1e-12));
        let scale = (width / w).min(max_height / h);
        let scale = if scale.is_finite() && scale > 0.0 {
            scale
        } else {
            1.0
        };
        let used = w * scale;
        View {
            scale,
            left: left + 0.5 * (width - used),
            top,
            world,
        }
    }

    /// Height in pixels of the world box.
    pub fn height_px(&self) -> f64 {
        self.world.height() * self.scale
    }

    /// Width in pixels of the world box.
    pub fn width_px(&self) -> f64 {
        self.world.width() * self.scale
    }

    /// A world point in picture pixels.
    pub fn to_px(&self, p: Point) -> (f64, f64) {
        (
            self.left + self.scale * (p.x - self.world.min_x),
            self.top + self.scale * (self.world.max_y - p.y),
        )
    }

    /// The SVG `transform` that draws world coordinates (y-up) in pixels:
    /// `x_px = s x + (left - s min_x)`, `y_px = -s y + (top + s max_y)`.
    pub fn world_transform(&self) -> String {
        let s = self.scale;
        format!(
            "matrix({} 0 0 {} {} {})",
            num(s, 6),
            num(-s, 6),
            num(self.left - s * self.world.min_x, 4),
            num(self.top + s * self.world.max_y, 4)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_drops_control_characters() {
        assert_eq!(
            escape(r#"a<b & "c" 'd'>"#),
            "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;"
        );
        assert_eq!(escape("x\u{1}y"), "xy");
    }

    #[test]
    fn numbers_are_short_and_finite() {
        assert_eq!(num(1.5, 3), "1.5");
        assert_eq!(num(2.0, 3), "2");
        assert_eq!(num(-0.0001, 3), "0");
        assert_eq!(num(f64::NAN, 3), "0");
        assert_eq!(decimals_for(300.0), 2);
        assert_eq!(decimals_for(0.3), 5);
    }

    #[test]
    fn the_view_flips_y() {
        let world = Bounds {
            min_x: 0.0,
            min_y: 0.0,
            max_x: 10.0,
            max_y: 5.0,
        };
        let v = View::fit(world, 10.0, 20.0, 100.0, 100.0);
        assert_eq!(v.to_px(Point::new(0.0, 5.0)), (10.0, 20.0));
        assert_eq!(v.to_px(Point::new(10.0, 0.0)), (110.0, 70.0));
        assert_eq!(v.world_transform(), "matrix(10 0 0 -10 10 70)");
    }
}
