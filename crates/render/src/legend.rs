//! Legend pieces in picture pixels: the Q colour bar, key swatches and the
//! scale bar.

use crate::color::{fixed, q_color};
use crate::svg::{SvgWriter, num};

/// Approximate advance of one character at `font_size` (DejaVu/Arial-like sans).
pub fn text_width(text: &str, font_size: f64) -> f64 {
    0.56 * font_size * text.chars().count() as f64
}

/// A horizontal colour bar for Q from 0 to 100 % at (`x`, `y`), `width` wide,
/// with ticks at 0, 25, 50, 75, 100 and an optional marker at `q_star`.
pub fn q_colour_bar(svg: &mut SvgWriter, x: f64, y: f64, width: f64, q_star: Option<f64>) {
    let h = 12.0;
    svg.open("defs", &[]);
    svg.open(
        "linearGradient",
        &[
            ("id", "q-ramp".into()),
            ("x1", "0".into()),
            ("y1", "0".into()),
            ("x2", "1".into()),
            ("y2", "0".into()),
        ],
    );
    for i in 0..=20 {
        let t = i as f64 / 20.0;
        svg.leaf(
            "stop",
            &[
                ("offset", num(t, 3).into()),
                ("stop-color", q_color(100.0 * t).hex().into()),
            ],
        );
    }
    svg.close();
    svg.close();
    svg.text(
        x,
        y + 8.0,
        &[
            ("fill", fixed::TEXT.hex().into()),
            ("font-size", "12".into()),
        ],
        "Q (%)",
    );
    let bx = x + 42.0;
    let bw = (width - 42.0).max(40.0);
    svg.leaf(
        "rect",
        &[
            ("id", "q-colour-bar".into()),
            ("x", num(bx, 2).into()),
            ("y", num(y, 2).into()),
            ("width", num(bw, 2).into()),
            ("height", num(h, 2).into()),
            ("fill", "url(#q-ramp)".into()),
            ("stroke", "#7a8591".into()),
            ("stroke-width", "0.6".into()),
        ],
    );
    for q in [0.0, 25.0, 50.0, 75.0, 100.0] {
        let tx = bx + bw * q / 100.0;
        svg.leaf(
            "line",
            &[
                ("x1", num(tx, 2).into()),
                ("y1", num(y + h, 2).into()),
                ("x2", num(tx, 2).into()),
                ("y2", num(y + h + 4.0, 2).into()),
                ("stroke", "#7a8591".into()),
            ],
        );
        svg.text(
            tx,
            y + h + 15.0,
            &[
                ("text-anchor", "middle".into()),
                ("font-size", "10.5".into()),
                ("fill", fixed::MUTED.hex().into()),
            ],
            &num(q, 0),
        );
    }
    if let Some(q) = q_star.filter(|q| q.is_finite()) {
        let tx = bx + bw * q.clamp(0.0, 100.0) / 100.0;
        svg.leaf(
            "path",
            &[
                ("id", "q-star-marker".into()),
                (
                    "d",
                    format!("M{} {} l-5 -7 h10 z", num(tx, 2), num(y - 1.0, 2)).into(),
                ),
                ("fill", fixed::TEXT.hex().into()),
            ],
        );
    }
}

/// A filled-rectangle key entry; returns the x just after its label.
pub fn swatch_rect(
    svg: &mut SvgWriter,
    x: f64,
    y: f64,
    colour: &str,
    opacity: f64,
    label: &str,
) -> f64 {
    svg.leaf(
        "rect",
        &[
            ("x", num(x, 2).into()),
            ("y", num(y - 5.0, 2).into()),
            ("width", "18".into()),
            ("height", "8".into()),
            ("fill", colour.into()),
            ("fill-opacity", num(opacity, 2).into()),
            ("stroke", colour.into()),
            ("stroke-width", "0.8".into()),
        ],
    );
    key_label(svg, x + 24.0, y, label)
}

/// A line key entry (dashed if asked); returns the x just after its label.
pub fn swatch_line(
    svg: &mut SvgWriter,
    x: f64,
    y: f64,
    colour: &str,
    opacity: f64,
    dashed: bool,
    label: &str,
) -> f64 {
    let mut attrs = vec![
        ("x1", num(x, 2).into()),
        ("y1", num(y - 1.0, 2).into()),
        ("x2", num(x + 18.0, 2).into()),
        ("y2", num(y - 1.0, 2).into()),
        ("stroke", colour.into()),
        ("stroke-opacity", num(opacity, 2).into()),
        ("stroke-width", "2".into()),
    ];
    if dashed {
        attrs.push(("stroke-dasharray", "4 3".into()));
    }
    svg.leaf("line", &attrs);
    key_label(svg, x + 24.0, y, label)
}

fn key_label(svg: &mut SvgWriter, x: f64, y: f64, label: &str) -> f64 {
    svg.text(
        x,
        y + 3.0,
        &[
            ("fill", fixed::TEXT.hex().into()),
            ("font-size", "12".into()),
        ],
        label,
    );
    x + text_width(label, 12.0)
}

/// A scale bar ending at `right_x`, baseline `y`: a round length near a
/// fifth of the part's diameter `d_max`, labelled in `unit`. Left out when
/// it would be too short to read.
pub fn scale_bar(
    svg: &mut SvgWriter,
    right_x: f64,
    y: f64,
    d_max: f64,
    px_per_unit: f64,
    unit: &str,
) {
    let length = round_length(0.2 * d_max);
    let bar_px = length * px_per_unit;
    if !(bar_px.is_finite() && bar_px > 4.0) {
        return;
    }
    let x1 = right_x - bar_px;
    svg.open("g", &[("id", "scale-bar".into())]);
    svg.leaf(
        "path",
        &[
            (
                "d",
                format!(
                    "M {} {} v 5 h {} v -5",
                    num(x1, 2),
                    num(y - 5.0, 2),
                    num(bar_px, 2)
                )
                .into(),
            ),
            ("fill", "none".into()),
            ("stroke", fixed::TEXT.hex().into()),
            ("stroke-width", "1.6".into()),
        ],
    );
    svg.text(
        x1 + 0.5 * bar_px,
        y + 16.0,
        &[
            ("text-anchor", "middle".into()),
            ("fill", fixed::TEXT.hex().into()),
        ],
        &format!("{} {unit}", num(length, 3)),
    );
    svg.close();
}

/// The largest 1, 2 or 5 times a power of ten not above `length` (`length`
/// itself when it is not a positive number).
fn round_length(length: f64) -> f64 {
    if !(length.is_finite() && length > 0.0) {
        return length;
    }
    let mag = 10f64.powf(length.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|v| *v <= length)
        .unwrap_or(mag)
}
