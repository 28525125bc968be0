//! Legend pieces in picture pixels: the Q colour bar and key swatches.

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
