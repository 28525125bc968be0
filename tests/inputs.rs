//! Answers that do not depend on units or typos (issue 11): the exit-code
//! policy per subcommand, negative numbers, stop rules, the unit-safe noise
//! default, resampling of non-simple perturbations, messages that name the
//! real cause, help headings, and Ctrl-C.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;
use common::ScratchDir;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn pushgrasp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "failed: {}", stderr(o));
    serde_json::from_slice(&o.stdout).expect("valid JSON on stdout")
}

fn temp_dir(name: &str) -> ScratchDir {
    ScratchDir::new(&format!("inputs-{name}"))
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A photo of the built-in l_bracket (PNG), as the contour stage would see it.
fn photo(dir: &Path) -> PathBuf {
    let shape = pushgrasp_shapes::builtin("l_bracket").unwrap();
    let rendered = pushgrasp_vision::synth::render_shape(
        &shape,
        &pushgrasp_vision::synth::RenderOptions::default(),
    )
    .unwrap();
    let file = dir.join("l_bracket.png");
    std::fs::write(
        &file,
        pushgrasp_vision::synth::encode_png(&rendered.image).unwrap(),
    )
    .unwrap();
    file
}

/// Checks that every `(arguments, code)` exits with `code`; prints all mismatches.
fn expect_codes(cases: &[(Vec<&str>, i32)]) {
    let mut wrong = Vec::new();
    for (args, code) in cases {
        let o = pushgrasp(args);
        let got = o.status.code();
        if got != Some(*code) {
            wrong.push(format!(
                "{args:?}: expected {code}, got {got:?}: {}",
                stderr(&o).lines().next().unwrap_or("")
            ));
        }
        assert!(
            !stderr(&o).contains("panicked"),
            "{args:?} panicked: {}",
            stderr(&o)
        );
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn plan_exit_codes_follow_the_policy() {
    let dir = temp_dir("plan-codes");
    let missing = dir.join("missing.json");
    let bad_svg = dir.join("no-such-dir").join("plan.svg");
    let fast = ["plan", "--in-process", "-q", "-n", "3"];
    let with = |extra: &[&'static str]| -> Vec<&str> {
        let mut v = fast.to_vec();
        v.extend_from_slice(extra);
        v
    };
    let mut cases = vec![
        (with(&[]), 0),
        // Usage: the command line itself is malformed.
        (with(&["--bogus"]), 2),
        (with(&["--rho"]), 2),
        (with(&["--shape", "plug", "--polygon", "x.json"]), 2),
        // Invalid values, whether the parser or the planner finds them.
        (with(&["--stop", "windo"]), 3),
        (with(&["--vertex-sigma", "foo:1"]), 3),
        (with(&["--rho", "0"]), 3),
        (with(&["--mu", "-1"]), 3),
        (with(&["--mu=-1"]), 3),
        (with(&["--seed", "-1"]), 3),
        (vec!["plan", "--in-process", "-q", "-n", "-5"], 3),
        (with(&["--run-id", "a/b", "--record", "/tmp"]), 3),
        (with(&["--stop", "window:1e20"]), 3),
        (with(&["--stop", "window:2.5"]), 3),
        (with(&["--workers", "1000"]), 3),
        (with(&["--shape", "no_such_part"]), 3),
        (with(&["--invalid-shapes", "ignore"]), 3),
        (with(&["--com", "1e300,0"]), 3),
    ];
    cases.push((
        vec!["plan", "--in-process", "-q", "--polygon", path(&missing)],
        3,
    ));
    // A runtime failure: the result cannot be written.
    cases.push((
        vec![
            "plan",
            "--in-process",
            "-q",
            "-n",
            "3",
            "--svg",
            path(&bad_svg),
        ],
        1,
    ));
    expect_codes(&cases);
}

#[test]
fn other_subcommands_follow_the_same_policy() {
    let dir = temp_dir("codes");
    let missing = dir.join("missing");
    let bad_svg = dir.join("no-such-dir").join("x.svg");
    let random = dir.join("random.mcap");
    std::fs::write(&random, b"these bytes are not an MCAP file at all").unwrap();
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let no_logs = dir.join("no-logs");
    std::fs::create_dir_all(&no_logs).unwrap();
    let png = photo(&dir);
    let truncated = dir.join("truncated.png");
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let golden = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/golden-rectangle");
    let golden_log = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/recordings/golden-rectangle/aggregate.mcap"
    );
    expect_codes(&[
        // eval
        (vec!["eval", "--grasp", "0"], 0),
        (vec!["eval", "--grasp", "0", "-n", "5"], 2),
        (vec!["eval", "--grasp", "0", "--stop", "window"], 2),
        (vec!["eval", "--grasp", "0", "--weighting", "density"], 2),
        (vec!["eval", "--grasp", "99999"], 3),
        (vec!["eval", "--grasp", "-1"], 3),
        (vec!["eval", "--point", "1,1", "--direction", "0,0"], 3),
        (vec!["eval", "--grasp", "0", "--mu", "-2"], 3),
        (vec!["eval", "--grasp", "0", "--svg", path(&bad_svg)], 1),
        // sweep
        (
            vec![
                "sweep",
                "--dc-values",
                "0",
                "--angle-counts",
                "5",
                "--rho-values",
                "1.5",
                "-n",
                "3",
            ],
            0,
        ),
        (vec!["sweep", "--bogus"], 2),
        (vec!["sweep", "--rho-values", "-1", "-n", "3"], 3),
        (vec!["sweep", "--stop", "window:2.5"], 3),
        // convergence
        (vec!["convergence", "-n", "5"], 0),
        (vec!["convergence", "--bogus"], 2),
        (vec!["convergence", "-n", "0"], 3),
        (vec!["convergence", "-n", "5", "--svg", path(&bad_svg)], 1),
        // shapes
        (vec!["shapes"], 0),
        (vec!["shapes", "--bogus"], 2),
        (vec!["shapes", "no_such_part"], 3),
        // contour
        (vec!["contour", "--image", path(&png)], 0),
        (vec!["contour"], 2),
        (vec!["contour", "--image", path(&missing)], 3),
        (vec!["contour", "--image", path(&truncated)], 3),
        (vec!["contour", "--image", path(&png), "--scale", "-1"], 3),
        (
            vec![
                "contour",
                "--image",
                path(&png),
                "--out",
                path(&dir.join("no-such-dir").join("x.json")),
            ],
            1,
        ),
        // replay
        (vec!["replay", golden, "--aggregate-only"], 0),
        (vec!["replay"], 2),
        (vec!["replay", path(&missing), "--verify"], 3),
        (vec!["replay", path(&no_logs), "--verify"], 3),
        (
            vec!["replay", golden, "--aggregate-only", "--stop", "windo"],
            3,
        ),
        // log
        (vec!["log", "info", golden_log], 0),
        (vec!["log", "info"], 2),
        (vec!["log", "info", path(&missing)], 3),
        (vec!["log", "info", path(&random)], 3),
        (vec!["log", "cat", path(&random)], 3),
        (vec!["log", "info", path(&empty)], 5),
        // bench
        (
            vec![
                "bench",
                "--shapes",
                "rectangle",
                "--threads",
                "1",
                "--repeats",
                "1",
                "-n",
                "3",
            ],
            0,
        ),
        (vec!["bench", "--bogus"], 2),
        (vec!["bench", "--rho", "0"], 3),
    ]);
}

/// A copy of the golden run whose aggregate log lost its second half (a damaged run).
fn damaged_run(dir: &Path) -> PathBuf {
    let golden = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/recordings/golden-rectangle"
    ));
    let copy = dir.join("damaged-run");
    std::fs::create_dir_all(&copy).unwrap();
    for entry in std::fs::read_dir(golden).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), copy.join(entry.file_name())).unwrap();
    }
    let aggregate = copy.join("aggregate.mcap");
    let bytes = std::fs::read(&aggregate).unwrap();
    std::fs::write(&aggregate, &bytes[..bytes.len() / 2]).unwrap();
    copy
}

/// `resume`, `experiment`, `log export`/`recover`, `request` and `station` sort the same
/// inputs into the same codes as `replay` and `log info` (README "Exit codes"), and a
/// negative number gets a range message (3), never clap's "unexpected argument" (2) nor
/// "invalid digit found in string".
#[test]
fn resume_experiment_export_request_and_station_follow_the_same_policy() {
    let dir = temp_dir("codes-more");
    let missing = dir.join("missing");
    let no_logs = dir.join("no-logs");
    std::fs::create_dir_all(&no_logs).unwrap();
    let random = dir.join("random.mcap");
    std::fs::write(&random, b"these bytes are not an MCAP file at all").unwrap();
    let damaged = damaged_run(&dir);
    let export = dir.join("export.mcap");
    let golden = concat!(env!("CARGO_MANIFEST_DIR"), "/recordings/golden-rectangle");
    let station = format!("codes-{}", std::process::id());
    expect_codes(&[
        // resume
        (vec!["resume"], 2),
        (vec!["resume", path(&missing)], 3),
        (vec!["resume", path(&no_logs)], 3),
        // experiment
        (vec!["experiment", "--bogus"], 2),
        (vec!["experiment", "--recording", path(&missing)], 3),
        (vec!["experiment", "--recording", path(&no_logs)], 3),
        // log export / recover
        (vec!["log", "export", golden, "--out", path(&export)], 0),
        (vec!["log", "export", golden], 2),
        (
            vec!["log", "export", path(&missing), "--out", path(&export)],
            3,
        ),
        (
            vec!["log", "export", path(&no_logs), "--out", path(&export)],
            3,
        ),
        (
            vec!["log", "export", path(&damaged), "--out", path(&export)],
            5,
        ),
        (vec!["log", "recover", path(&missing)], 3),
        (vec!["log", "recover", path(&random)], 3),
        (
            vec![
                "log",
                "recover",
                path(&damaged.join("aggregate.mcap")),
                "--output",
                path(&dir.join("recovered.mcap")),
            ],
            5,
        ),
        // request / station argument errors (no station is started or reached)
        (vec!["request", "--bogus"], 2),
        (
            vec!["request", "--station", &station, "--shape", "no_such_part"],
            3,
        ),
        (vec!["station", "--bogus"], 2),
        (
            vec!["station", "--name", &station, "--http", "no-address"],
            3,
        ),
    ]);
    // The damaged export is still written, as far as it could be read.
    assert!(export.exists());

    let negative: Vec<Vec<&str>> = vec![
        vec!["experiment", "--epsilon", "-1"],
        vec!["experiment", "--part-seeds", "-1"],
        vec!["experiment", "-n", "-5"],
        vec![
            "log",
            "export",
            golden,
            "--out",
            path(&export),
            "--scale",
            "-1",
        ],
        vec!["station", "--name", &station, "--stall-limit", "-1"],
        vec!["station", "--name", &station, "--queue", "-1"],
        vec!["station", "--name", &station, "--workers", "-2"],
        vec!["resume", "-1"],
        vec!["bench", "--timeout", "-1"],
        vec!["plan", "--in-process", "-q", "-n", "3", "--image-di", "-1"],
        vec!["plan", "--in-process", "-q", "-n", "3", "--workers", "-1"],
        vec!["replay", golden, "--aggregate-only", "-n", "-5"],
        vec![
            "replay",
            golden,
            "--explain",
            "--grasp",
            "-1",
            "--perturbation",
            "0",
        ],
        vec!["request", "--station", &station, "--deadline-ms", "-1"],
    ];
    let mut wrong = Vec::new();
    for args in &negative {
        let o = pushgrasp(args);
        let text = stderr(&o);
        let clap_words = ["unexpected argument", "invalid digit"];
        if o.status.code() != Some(3) || clap_words.iter().any(|w| text.contains(w)) {
            wrong.push(format!("{args:?}: {:?}: {}", o.status.code(), text.trim()));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn help_puts_each_option_group_under_its_own_heading() {
    for command in ["plan", "eval", "sweep", "convergence"] {
        let o = pushgrasp(&[command, "--help"]);
        assert!(o.status.success());
        let help = stdout(&o);
        let heading_of = |flag: &str| -> String {
            let mut heading = String::new();
            for line in help.lines() {
                if !line.starts_with(' ') && line.ends_with(':') {
                    heading = line.to_string();
                }
                let named = |text: &str| {
                    text.strip_prefix(flag)
                        .is_some_and(|rest| rest.is_empty() || rest.starts_with([' ', '=']))
                };
                let trimmed = line.trim_start();
                if named(trimmed) || trimmed.split_once(", ").is_some_and(|(_, r)| named(r)) {
                    return heading;
                }
            }
            panic!("{command} --help has no {flag}:\n{help}");
        };
        assert_eq!(heading_of("--shape"), "Shape:", "{command}");
        assert_eq!(
            heading_of("--threshold"),
            "Image contouring (with --image):"
        );
        assert_eq!(heading_of("--rho"), "Planner:", "{command}");
        assert_eq!(heading_of("--mu"), "Planner:", "{command}");
        assert_eq!(heading_of("--vertex-sigma"), "Uncertainty:", "{command}");
        assert_eq!(heading_of("--json"), "Output:", "{command}");
        if command == "eval" {
            for flag in ["--perturbations", "--stop", "--weighting"] {
                assert!(!help.contains(flag), "eval offers {flag}");
            }
        } else {
            assert_eq!(
                heading_of("-n, --perturbations"),
                "Uncertainty:",
                "{command}"
            );
        }
        if command == "plan" {
            assert_eq!(heading_of("--workers"), "Run:");
            assert_eq!(heading_of("--record"), "Run:");
        }
    }
}

/// With the default noise, the unit of a shape file changes no Q: the same
/// plug in px, in tenths of a px and in thousands.
#[test]
fn scaling_a_shape_file_changes_no_q() {
    let dir = temp_dir("scale-file");
    let plug = pushgrasp_shapes::builtin("plug").unwrap();
    let mut qualities = Vec::new();
    for factor in [1.0, 10.0, 1e-3] {
        let mut scaled = plug.clone();
        for v in &mut scaled.vertices {
            *v = [v[0] * factor, v[1] * factor];
        }
        scaled.center_of_mass = plug.center_of_mass.map(|[x, y]| [x * factor, y * factor]);
        let file = dir.join(format!("plug-{factor}.json"));
        std::fs::write(&file, scaled.to_json_pretty()).unwrap();
        let doc = json(&pushgrasp(&[
            "plan",
            "--in-process",
            "--polygon",
            path(&file),
            "-n",
            "60",
            "--json",
        ]));
        let sigma = doc["params"]["vertex_sigma"].as_f64().unwrap();
        let r_max = doc["shape"]["r_max"].as_f64().unwrap();
        // The default reproduces the paper's sigma at R_max = 200 and scales with the part.
        assert!(((sigma / r_max) - (0.2f64 / 200.0).sqrt()).abs() < 1e-12);
        let q: Vec<f64> = doc["grasps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| g["q"].as_f64().unwrap())
            .collect();
        qualities.push((factor, q));
    }
    for (factor, q) in &qualities[1..] {
        assert_eq!(q, &qualities[0].1, "scale {factor}");
    }
    // An explicit absolute sigma still means what it says.
    let doc = json(&pushgrasp(&[
        "plan",
        "--in-process",
        "-n",
        "5",
        "--vertex-sigma",
        "abs:2.5",
        "--com-sigma",
        "rel:0.01",
        "--json",
    ]));
    assert_eq!(doc["params"]["vertex_sigma"].as_f64(), Some(2.5));
    let r_max = doc["shape"]["r_max"].as_f64().unwrap();
    assert!((doc["params"]["com_sigma"].as_f64().unwrap() - 0.01 * r_max).abs() < 1e-12);
}

/// A photo's noise is in image pixels: reporting in millimetres (`--scale`)
/// changes no Q, and `params` shows the sigmas in millimetres.
#[test]
fn scale_on_a_photo_changes_no_q() {
    let dir = temp_dir("scale-photo");
    let png = photo(&dir);
    let run = |scale: Option<&str>| {
        let mut args = vec![
            "plan",
            "--in-process",
            "--image",
            path(&png),
            "-n",
            "60",
            "--json",
        ];
        if let Some(s) = scale {
            args.extend(["--scale", s]);
        }
        json(&pushgrasp(&args))
    };
    let px = run(None);
    let q_of = |doc: &serde_json::Value| -> Vec<f64> {
        doc["grasps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| g["q"].as_f64().unwrap())
            .collect()
    };
    let sigma_px = px["params"]["vertex_sigma"].as_f64().unwrap();
    let r_max_px = px["shape"]["r_max"].as_f64().unwrap();
    assert!((sigma_px - (0.2 * r_max_px).sqrt()).abs() < 1e-9);
    for (scale, factor) in [("0.2", 0.2), ("0.01", 0.01)] {
        let mm = run(Some(scale));
        assert_eq!(mm["shape"]["units"], "mm");
        assert_eq!(q_of(&mm), q_of(&px), "--scale {scale}");
        let sigma_mm = mm["params"]["vertex_sigma"].as_f64().unwrap();
        assert!(
            (sigma_mm - factor * sigma_px).abs() < 1e-9 * sigma_px,
            "{sigma_mm} vs {sigma_px}"
        );
    }
}

/// The plug's outline self-intersects under noise in about a fifth of the
/// draws; the default redraws those, reports the rate, and warns.
#[test]
fn non_simple_perturbations_are_redrawn_reported_and_warned_about() {
    let o = pushgrasp(&["plan", "--in-process", "--shape", "plug", "--json"]);
    let doc = json(&o);
    assert_eq!(doc["params"]["invalid_shapes"], "resample");
    let shapes = &doc["perturbed_shapes"];
    let redrawn = shapes["redrawn"].as_u64().unwrap();
    assert!((10..=40).contains(&redrawn), "{shapes}");
    assert!(shapes["redraws"].as_u64().unwrap() >= redrawn);
    assert_eq!(shapes["simple"].as_u64(), Some(100), "{shapes}");
    assert!((doc["redraw_rate"].as_f64().unwrap() - redrawn as f64 / 100.0).abs() < 1e-12);
    let warnings = doc["warnings"].as_array().unwrap();
    assert!(
        warnings
            .iter()
            .any(|w| w.as_str().unwrap().contains("--di 0.002")),
        "{warnings:?}"
    );
    assert!(stderr(&o).contains("warning:"), "{}", stderr(&o));
    // `evaluate` and `reject` keep working, and count the same invalid draws.
    for policy in ["evaluate", "reject"] {
        let doc = json(&pushgrasp(&[
            "plan",
            "--in-process",
            "--shape",
            "plug",
            "--invalid-shapes",
            policy,
            "--json",
        ]));
        let s = &doc["perturbed_shapes"];
        assert_eq!(s["redrawn"].as_u64(), Some(0));
        assert_eq!(
            s["self_intersecting"].as_u64(),
            Some(redrawn),
            "{policy}: {s}"
        );
    }
    // A small part without self-intersections warns about nothing.
    let o = pushgrasp(&["plan", "--in-process", "--shape", "rectangle", "--json"]);
    assert_eq!(json(&o)["warnings"].as_array().map(Vec::len), Some(0));
}

/// A dense outline (a 1,000-vertex circle) self-intersects in every draw
/// under the default noise: the run says so instead of a silent Q* = 1.
#[test]
fn a_dense_outline_gets_a_warning_with_advice() {
    let dir = temp_dir("dense");
    let vertices: Vec<[f64; 2]> = (0..1000)
        .map(|i| {
            let a = i as f64 * std::f64::consts::TAU / 1000.0;
            [200.0 * a.cos(), 200.0 * a.sin()]
        })
        .collect();
    let file = dir.join("circle.json");
    std::fs::write(
        &file,
        serde_json::json!({ "vertices": vertices }).to_string(),
    )
    .unwrap();
    let o = pushgrasp(&[
        "plan",
        "--in-process",
        "--polygon",
        path(&file),
        "-n",
        "10",
        "--json",
    ]);
    let doc = json(&o);
    assert!(
        doc["redraw_rate"].as_f64().unwrap() > 0.9,
        "{}",
        doc["redraw_rate"]
    );
    assert!(stderr(&o).contains("--di 0.002"), "{}", stderr(&o));
}

#[test]
fn messages_name_the_real_cause() {
    let dir = temp_dir("messages");
    let write = |name: &str, doc: serde_json::Value| {
        let file = dir.join(name);
        std::fs::write(&file, doc.to_string()).unwrap();
        file
    };
    // Huge coordinates: out of range, not "collinear" or "centre of mass not finite".
    for big in [1e300, 1e150] {
        let file = write(
            "huge.json",
            serde_json::json!({ "vertices": [[0, 0], [big, 0], [big, big], [0, big]] }),
        );
        let o = pushgrasp(&["plan", "--in-process", "-q", "--polygon", path(&file)]);
        assert_eq!(o.status.code(), Some(3));
        let e = stderr(&o);
        assert!(e.contains("out of range"), "{e}");
        assert!(!e.contains("collinear") && !e.contains("not finite"), "{e}");
    }
    // A centre of mass far outside the part: accepted, with a warning.
    let file = write(
        "far.json",
        serde_json::json!({ "vertices": [[0, 0], [100, 0], [100, 50], [0, 50]] }),
    );
    let o = pushgrasp(&[
        "plan",
        "--in-process",
        "-q",
        "-n",
        "5",
        "--polygon",
        path(&file),
        "--com",
        "500,500",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("outside the part's convex hull"),
        "{}",
        stderr(&o)
    );
    // ...but not for a centre of mass in the notch of an L (outside the part, inside its hull).
    let o = pushgrasp(&[
        "plan",
        "--in-process",
        "-q",
        "-n",
        "5",
        "--shape",
        "l_bracket",
    ]);
    assert!(!stderr(&o).contains("convex hull"), "{}", stderr(&o));
    // A tiny part: its size is printed with enough digits.
    let file = write(
        "tiny.json",
        serde_json::json!({ "vertices": [[0, 0], [2e-9, 0], [2e-9, 1e-9], [0, 1e-9]] }),
    );
    let o = pushgrasp(&["plan", "--in-process", "-n", "5", "--polygon", path(&file)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("R_max 1.118e-9"), "{text}");
    // A truncated JPEG is corrupt, not a part touching the borders.
    let shape = pushgrasp_shapes::builtin("l_bracket").unwrap();
    let rendered = pushgrasp_vision::synth::render_shape(
        &shape,
        &pushgrasp_vision::synth::RenderOptions::default(),
    )
    .unwrap();
    let jpeg = pushgrasp_vision::synth::encode_jpeg(&rendered.image, 90).unwrap();
    let file = dir.join("cut.jpg");
    std::fs::write(&file, &jpeg[..jpeg.len() * 2 / 3]).unwrap();
    let o = pushgrasp(&["contour", "--image", path(&file)]);
    assert_eq!(o.status.code(), Some(3));
    let e = stderr(&o);
    assert!(e.contains("corrupt or truncated"), "{e}");
    assert!(!e.contains("border"), "{e}");
    let whole = dir.join("whole.jpg");
    std::fs::write(&whole, &jpeg).unwrap();
    let o = pushgrasp(&["contour", "--image", path(&whole)]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// Ctrl-C (SIGINT) and SIGTERM on a long `plan`: the best result so far,
/// marked as interrupted, a finished recording, and exit 130 or 143.
#[test]
fn a_signal_stops_plan_with_the_best_result_so_far() {
    let dir = temp_dir("signals");
    for (mode, signal, code) in [
        ("--in-process", "INT", 130),
        ("--workers=2", "INT", 130),
        ("--in-process", "TERM", 143),
        ("--workers=2", "TERM", 143),
    ] {
        let run_id = format!("sig-{}-{signal}", &mode[2..4]);
        let prefix = format!("pgin{}{signal}", std::process::id());
        let child = Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
            .args([
                "plan",
                mode,
                "-n",
                "5000000",
                "--json",
                "--record",
                path(&dir),
                "--run-id",
                &run_id,
                "--ipc-prefix",
                &prefix.to_lowercase(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Wait for the first progress line, so that there is a best result to report.
        let mut child = child;
        let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
        let mut line = String::new();
        use std::io::BufRead as _;
        while err.read_line(&mut line).unwrap() > 0 && !line.contains("\"progress\"") {
            line.clear();
        }
        let status = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let mut rest = String::new();
        std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(code), "{mode} {signal}: {rest}");
        let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
        assert_eq!(doc["interrupted"], true);
        assert_eq!(doc["signal"], format!("SIG{signal}"));
        assert!(doc["perturbations"].as_u64().unwrap() > 0, "{doc}");
        assert!(doc["best"]["q"].as_f64().is_some(), "{doc}");
        assert!(rest.contains("recording was finished cleanly"), "{rest}");
        // Every stage's log is a finished file.
        let run_dir = dir.join(&run_id);
        let mut logs = 0;
        for entry in std::fs::read_dir(&run_dir).unwrap() {
            let file = entry.unwrap().path();
            let info = pushgrasp(&["log", "info", "--json", path(&file)]);
            let info = json(&info);
            assert_eq!(
                info["status"]["complete"],
                true,
                "{}: {info}",
                file.display()
            );
            logs += 1;
        }
        assert!(logs >= 4, "{logs} logs in {}", run_dir.display());
    }
    // About 370 MB of logs: a run of 5,000,000 perturbations records quickly.
    let _ = std::fs::remove_dir_all(&dir);
}
