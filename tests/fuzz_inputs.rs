//! Fuzzing of the user's inputs on stable Rust (proptest): shape files and
//! polygon validation, and image decoding, through the binary itself: each
//! generated shape file goes through `pushgrasp plan --polygon FILE -n 2
//! --in-process`, each mutated photo through `pushgrasp contour --image FILE`,
//! the same code path a user's command takes (argument parsing, loading,
//! validation, the model, the plan; decoding, contouring). No input may
//! panic or fail at run time: every one must exit 0 (a result) or 3 (invalid
//! input, with a message), and within [`CASE_LIMIT`] (a hang guard, not a
//! timing: the slowest case so far took about 2 s).
//!
//! CI runs a short budget. The full run (10^5 polygons, 10^4 images):
//!
//! ```sh
//! PUSHGRASP_FUZZ_POLYGONS=100000 PUSHGRASP_FUZZ_IMAGES=10000 \
//!     cargo test --release -p pushgrasp --test fuzz_inputs -- --nocapture
//! ```
//!
//! Each target prints how many inputs it ran, how many were accepted, and the
//! slowest input's time.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;
use common::ScratchDir;

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// The most one input may take before the target fails as hung.
const CASE_LIMIT: Duration = Duration::from_secs(20);

fn cases(variable: &str, default: u32) -> u32 {
    std::env::var(variable)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Counts and the slowest input of one target.
#[derive(Default)]
struct Tally {
    inputs: u64,
    accepted: u64,
    slowest: Duration,
}

impl Tally {
    fn record(&mut self, accepted: bool, took: Duration) {
        self.inputs += 1;
        self.accepted += u64::from(accepted);
        self.slowest = self.slowest.max(took);
    }
}

/// A coordinate: everyday, tiny, huge, or not a number at all.
fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -500.0..500.0f64,
        1 => -1e-9..1e-9f64,
        1 => prop::sample::select(vec![
            0.0, -0.0, 1e12, -1e12, 1.0000001e12, 1e150, -1e150, 1e300, f64::MAX, f64::MIN_POSITIVE,
            f64::INFINITY, f64::NEG_INFINITY, f64::NAN,
        ]),
    ]
}

/// Vertex lists of every kind: random, degenerate (repeats, collinear),
/// huge or non-finite, and dense (a noisy circle of up to 1,000 vertices).
fn vertices() -> impl Strategy<Value = Vec<[f64; 2]>> {
    prop_oneof![
        // Random points: mostly self-intersecting.
        4 => prop::collection::vec((coordinate(), coordinate()).prop_map(|(x, y)| [x, y]), 0..40),
        // Star-shaped around the origin: simple, the planner's real work.
        3 => prop::collection::vec((0.0..1.0f64, 0.2..1.0f64), 3..60).prop_map(|mut spokes| {
            spokes.sort_by(|a, b| a.0.total_cmp(&b.0));
            spokes
                .iter()
                .map(|&(t, r)| {
                    let a = t * std::f64::consts::TAU;
                    [200.0 * r * a.cos(), 200.0 * r * a.sin()]
                })
                .collect()
        }),
        // Degenerate: repeats and points on one line.
        1 => prop::collection::vec((0u8..4, -3i32..3), 0..12).prop_map(|pts| {
            pts.iter().map(|&(i, k)| [f64::from(i) * 10.0, f64::from(k) * f64::from(i)]).collect()
        }),
        // Dense: a circle with jitter.
        1 => (100usize..1000, 0.0..2.0f64, 1e-6..1e6f64).prop_map(|(n, jitter, radius)| {
            (0..n)
                .map(|i| {
                    let a = i as f64 * std::f64::consts::TAU / n as f64;
                    let r = radius * (1.0 + jitter * 1e-3 * ((i * 7919) % 13) as f64);
                    [r * a.cos(), r * a.sin()]
                })
                .collect()
        }),
    ]
}

/// A shape file as text: usually well-formed JSON, sometimes mangled.
fn shape_text() -> impl Strategy<Value = String> {
    let json = (
        vertices(),
        prop::option::of((coordinate(), coordinate())),
        any::<bool>(),
    )
        .prop_map(|(vertices, com, extra)| {
            let number = |v: f64| {
                if v.is_finite() {
                    serde_json::json!(v)
                } else {
                    // JSON has no NaN or infinity: a string, which must be refused.
                    serde_json::json!(v.to_string())
                }
            };
            let mut doc = serde_json::json!({
                "name": "fuzz",
                "vertices": vertices.iter().map(|[x, y]| vec![number(*x), number(*y)]).collect::<Vec<_>>(),
            });
            if let Some((x, y)) = com {
                doc["center_of_mass"] = serde_json::json!([number(x), number(y)]);
            }
            if extra {
                doc["colour"] = serde_json::json!("red");
            }
            doc.to_string()
        });
    prop_oneof![
        8 => json,
        1 => "\\PC{0,200}",
        1 => (vertices(), 0usize..400, any::<u8>()).prop_map(|(v, cut, byte)| {
            let mut text = serde_json::json!({ "vertices": v }).to_string().into_bytes();
            if !text.is_empty() {
                let at = cut % text.len();
                text[at] = byte;
                text.truncate(at + 1 + cut % 7);
            }
            String::from_utf8_lossy(&text).into_owned()
        }),
    ]
}

fn temp_dir(name: &str) -> ScratchDir {
    ScratchDir::new(&format!("fuzz-{name}"))
}

/// Runs `pushgrasp args`, whose input is the file `input`: whether it was accepted (exit
/// 0) or refused as invalid input (exit 3, with a message). Any other end (a panic, a
/// runtime failure, a signal) or a run longer than [`CASE_LIMIT`] fails the target, with
/// the input kept next to `input` for reproduction.
fn run_case(args: &[&str], input: &Path) -> bool {
    let keep = |why: String| -> ! {
        let kept = input.with_extension(format!(
            "failed.{}",
            input.extension().and_then(|e| e.to_str()).unwrap_or("bin")
        ));
        let _ = std::fs::copy(input, &kept);
        panic!("{why}; the input is kept in {}", kept.display());
    };
    let err_file = input.with_extension("stderr");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .arg(input)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err_file).unwrap())
        .spawn()
        .unwrap();
    let started = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if started.elapsed() > CASE_LIMIT {
            let _ = child.kill();
            let _ = child.wait();
            keep(format!("{args:?} ran for more than {CASE_LIMIT:?}"));
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let stderr = std::fs::read_to_string(&err_file).unwrap_or_default();
    match status.code() {
        Some(0) => true,
        Some(3) if stderr.contains("error: ") && !stderr.contains("panicked") => false,
        code => keep(format!(
            "{args:?} exited {code:?} (only 0 or 3 may): {stderr}"
        )),
    }
}

#[test]
fn fuzz_shape_files_and_polygon_validation() {
    let total = cases("PUSHGRASP_FUZZ_POLYGONS", 400);
    let dir = temp_dir("shapes");
    let input = dir.join("case.json");
    let plan = [
        "plan",
        "--in-process",
        "-q",
        "-n",
        "2",
        "--threads",
        "1",
        "--polygon",
    ];
    let tally = Mutex::new(Tally::default());
    let mut runner = TestRunner::new(Config {
        cases: total,
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&shape_text(), |text| {
            std::fs::write(&input, &text).unwrap();
            let start = Instant::now();
            let accepted = run_case(&plan, &input);
            tally.lock().unwrap().record(accepted, start.elapsed());
            Ok(())
        })
        .unwrap();
    let t = tally.into_inner().unwrap();
    println!(
        "shape files: {} inputs, {} planned, {} refused with an error, slowest {:.1} ms",
        t.inputs,
        t.accepted,
        t.inputs - t.accepted,
        t.slowest.as_secs_f64() * 1e3
    );
    assert!(t.inputs >= u64::from(total));
    assert!(t.accepted > 0, "no input got as far as planning");
}

/// PNG and JPEG photos of built-in parts, encoded once.
fn seed_images() -> Vec<Vec<u8>> {
    use pushgrasp_vision::synth::{self, RenderOptions};
    let mut out = Vec::new();
    for name in ["l_bracket", "plug"] {
        let shape = pushgrasp_shapes::builtin(name).unwrap();
        let rendered = synth::render_shape(&shape, &RenderOptions::default()).unwrap();
        // Smaller copies keep each decode short.
        let small = image::imageops::resize(
            &rendered.image,
            rendered.image.width() / 3,
            rendered.image.height() / 3,
            image::imageops::FilterType::Triangle,
        );
        out.push(synth::encode_png(&small).unwrap());
        out.push(synth::encode_jpeg(&small, 85).unwrap());
    }
    out
}

/// Mutations of a seed image: flipped bytes, cuts, splices and garbage.
fn mutated_image(seeds: Vec<Vec<u8>>) -> impl Strategy<Value = Vec<u8>> {
    let count = seeds.len();
    (
        0..count,
        prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..12),
        prop::option::of(any::<prop::sample::Index>()),
        0u8..4,
    )
        .prop_map(move |(which, flips, cut, kind)| {
            let mut bytes = seeds[which].clone();
            match kind {
                // Bytes flipped anywhere (headers included).
                0 | 1 => {
                    for (at, value) in flips {
                        let i = at.index(bytes.len());
                        bytes[i] = value;
                    }
                }
                // Flips only past the header, in the compressed data.
                2 => {
                    for (at, value) in flips {
                        let i = 64 + at.index(bytes.len() - 64);
                        bytes[i] ^= value;
                    }
                }
                // Another seed's tail spliced on.
                _ => {
                    let other = &seeds[(which + 1) % count];
                    let at = flips
                        .first()
                        .map_or(bytes.len() / 2, |(a, _)| a.index(bytes.len()));
                    bytes.truncate(at);
                    bytes.extend_from_slice(&other[other.len() / 2..]);
                }
            }
            if let Some(cut) = cut {
                bytes.truncate(cut.index(bytes.len() + 1));
            }
            bytes
        })
}

#[test]
fn fuzz_image_decoding_and_contouring() {
    let total = cases("PUSHGRASP_FUZZ_IMAGES", 150);
    let seeds = seed_images();
    let dir = temp_dir("images");
    // The unmutated seeds contour: the mutations start from working inputs.
    for (i, seed) in seeds.iter().enumerate() {
        let file = dir.join(format!("seed-{i}.img"));
        std::fs::write(&file, seed).unwrap();
        assert!(
            run_case(&["contour", "--image"], &file),
            "seed {i} does not contour"
        );
    }
    let input = dir.join("case.img");
    let tally = Mutex::new(Tally::default());
    let mut runner = TestRunner::new(Config {
        cases: total,
        failure_persistence: None,
        ..Config::default()
    });
    runner
        .run(&mutated_image(seeds), |bytes| {
            std::fs::write(&input, &bytes).unwrap();
            let start = Instant::now();
            let accepted = run_case(&["contour", "--image"], &input);
            tally.lock().unwrap().record(accepted, start.elapsed());
            Ok(())
        })
        .unwrap();
    let t = tally.into_inner().unwrap();
    println!(
        "images: {} inputs, {} contoured, {} refused with an error, slowest {:.1} ms",
        t.inputs,
        t.accepted,
        t.inputs - t.accepted,
        t.slowest.as_secs_f64() * 1e3
    );
    assert!(t.inputs >= u64::from(total));
}
