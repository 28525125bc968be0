//! Draws a built-in part as a synthetic photo, writes it as PNG or JPEG, and
//! contours it again, timing each step.
//!
//! ```sh
//! cargo run --release -p pushgrasp-vision --example photo -- l_bracket /tmp/l_bracket.png
//! cargo run --release -p pushgrasp-vision --example photo -- plug /tmp/plug.jpg --rotate 17 --light
//! ```
//!
//! Options: `--rotate DEG` (default 0), `--light` (light part on a dark
//! board), `--seed S` (noise seed, default 1), `--size N` (square image
//! side, default 512; the part is scaled by N / 512). The image is the
//! tests' `photo_like` setting: blur 1 px, noise 6 grey levels, a 15% linear
//! lighting ramp. The contoured outline is printed as a shape file.

use std::process::ExitCode;
use std::time::Instant;

use pushgrasp_vision::synth::{self, Placement, RenderOptions};
use pushgrasp_vision::{ContourOptions, contour_bytes};

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: photo SHAPE OUT.{png,jpg} [--rotate DEG] [--light] [--seed S] [--size N]";
    let name = args.next().ok_or(usage)?;
    let out = args.next().ok_or(usage)?;
    let (mut rotation, mut light, mut seed, mut size) = (0.0, false, 1, 512u32);
    while let Some(flag) = args.next() {
        match flag.as_str() {
            "--rotate" => rotation = args.next().ok_or(usage)?.parse()?,
            "--light" => light = true,
            "--seed" => seed = args.next().ok_or(usage)?.parse()?,
            "--size" => size = args.next().ok_or(usage)?.parse()?,
            _ => return Err(usage.into()),
        }
    }
    let shape =
        pushgrasp_shapes::builtin(&name).ok_or_else(|| format!("no built-in part {name}"))?;
    let mut options = RenderOptions {
        width: size,
        height: size,
        ..RenderOptions::photo_like(seed)
    }
    .placed(Placement {
        scale: f64::from(size) / 512.0,
        rotation_deg: rotation,
        ..Placement::default()
    });
    if light {
        options = options.inverted();
    }
    let t = Instant::now();
    let drawn = synth::render_shape(&shape, &options)?;
    let render_ms = t.elapsed().as_secs_f64() * 1e3;
    let bytes = if out.ends_with(".jpg") || out.ends_with(".jpeg") {
        synth::encode_jpeg(&drawn.image, 90)?
    } else {
        synth::encode_png(&drawn.image)?
    };
    std::fs::write(&out, &bytes)?;

    let runs = 20;
    let mut times = Vec::with_capacity(runs);
    let mut part = None;
    for _ in 0..runs {
        let t = Instant::now();
        part = Some(contour_bytes(&bytes, &ContourOptions::default())?);
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let part = part.ok_or("no run")?;
    let h = pushgrasp_vision::metrics::hausdorff(part.nominal.vertices(), &drawn.polygon, 0.05);
    eprintln!(
        "{out}: {size}x{size}, rendered in {render_ms:.1} ms; decode + contour median {:.1} ms \
         (min {:.1}) over {runs} runs; |S_0| = {} (drawn {}), Hausdorff {h:.2} px",
        times[runs / 2],
        times[0],
        part.nominal.len(),
        drawn.polygon.len()
    );
    print!(
        "{}",
        part.shape_file(&format!("{name}_photo")).to_json_pretty()
    );
    Ok(())
}
