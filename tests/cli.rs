//! The real binary, run as a user would.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;
use common::ScratchDir;

use std::process::{Command, Output};

fn pushgrasp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "failed: {}", stderr(o));
    serde_json::from_slice(&o.stdout).expect("valid JSON on stdout")
}

fn temp_dir(name: &str) -> ScratchDir {
    ScratchDir::new(&format!("cli-{name}"))
}

#[test]
fn plan_with_no_arguments_ranks_the_default_shape() {
    let o = pushgrasp(&["plan"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("l_bracket"));
    assert!(text.contains("g* = grasp"));
    assert!(text.contains("evaluations per second"));
}

#[test]
fn plan_json_has_the_documented_fields() {
    let doc = json(&pushgrasp(&[
        "plan", "--shape", "plug", "--json", "-n", "30",
    ]));
    for key in [
        "shape",
        "params",
        "candidates",
        "perturbations",
        "best",
        "grasps",
        "nominal",
        "convergence",
        "elapsed_s",
    ] {
        assert!(doc.get(key).is_some(), "missing {key}");
    }
    let grasps = doc["grasps"].as_array().unwrap();
    assert_eq!(grasps.len() as u64, doc["candidates"].as_u64().unwrap());
    for (i, g) in grasps.iter().enumerate() {
        assert_eq!(g["index"].as_u64(), Some(i as u64));
        let q = g["q"].as_f64().unwrap();
        assert!((0.0..=100.0).contains(&q));
        let ci = g["ci95"].as_array().unwrap();
        assert!(ci[0].as_f64().unwrap() <= q && q <= ci[1].as_f64().unwrap());
        for key in [
            "point",
            "edge",
            "approach_deg",
            "direction",
            "successes",
            "nominal_force_closure",
        ] {
            assert!(g.get(key).is_some(), "grasp missing {key}");
        }
    }
    let best = doc["best"]["index"].as_u64().unwrap() as usize;
    let q_star = doc["best"]["q"].as_f64().unwrap();
    assert_eq!(grasps[best]["q"].as_f64(), Some(q_star));
    assert!(grasps.iter().all(|g| g["q"].as_f64().unwrap() <= q_star));
    assert_eq!(doc["perturbations"], 30);
    assert_eq!(doc["convergence"]["q_star"].as_array().unwrap().len(), 30);
    // Absolute units for the resolved parameters.
    let p = &doc["params"];
    assert!(p["gripper_width"].as_f64().unwrap() > 50.0);
    // The default `paper-rel:0.2`: the paper's sigma at R_max = 200, scaled with the part.
    assert!(
        (p["vertex_sigma"].as_f64().unwrap()
            - (0.2f64 / 200.0).sqrt() * doc["shape"]["r_max"].as_f64().unwrap())
        .abs()
            < 1e-9
    );
}

#[test]
fn same_seed_gives_identical_json_with_one_and_two_threads() {
    let run = |threads: &str| {
        let mut doc = json(&pushgrasp(&[
            "plan",
            "--shape",
            "tabbed_bracket",
            "--rho",
            "4",
            "--json",
            "--seed",
            "7",
            "--threads",
            threads,
        ]));
        let obj = doc.as_object_mut().unwrap();
        obj.remove("elapsed_s");
        obj.remove("evaluations_per_second");
        obj.remove("run_id");
        obj["params"].as_object_mut().unwrap().remove("threads");
        serde_json::to_string(&doc).unwrap()
    };
    assert_eq!(run("1"), run("2"));
}

#[test]
fn a_self_intersecting_polygon_is_rejected_with_a_clear_message() {
    let dir = temp_dir("bowtie");
    let file = dir.join("bowtie.json");
    std::fs::write(&file, r#"{"vertices": [[0,0],[100,100],[100,0],[0,100]]}"#).unwrap();
    let o = pushgrasp(&["plan", "--polygon", file.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3));
    let err = stderr(&o);
    assert!(
        err.contains("not simple") && err.contains("edge 0") && err.contains("edge 2"),
        "{err}"
    );
}

#[test]
fn bad_inputs_fail_with_input_or_usage_codes_never_a_panic() {
    let dir = temp_dir("bad");
    let missing = dir.join("missing.json");
    let garbage = dir.join("garbage.json");
    std::fs::write(&garbage, "{not json").unwrap();
    let cases: Vec<(Vec<String>, i32)> = vec![
        (
            vec![
                "plan".into(),
                "--polygon".into(),
                missing.display().to_string(),
            ],
            3,
        ),
        (
            vec![
                "plan".into(),
                "--polygon".into(),
                garbage.display().to_string(),
            ],
            3,
        ),
        (
            vec!["plan".into(), "--shape".into(), "no_such_part".into()],
            3,
        ),
        (vec!["plan".into(), "--angles".into(), "4".into()], 3),
        (vec!["plan".into(), "--mu=-1".into()], 3),
        (
            vec!["plan".into(), "--vertex-sigma".into(), "std:3".into()],
            3,
        ),
        (vec!["plan".into(), "-n".into(), "0".into()], 3),
        (vec!["plan".into(), "--stop".into(), "window:0".into()], 3),
        (vec!["eval".into(), "--grasp".into(), "100000".into()], 3),
    ];
    for (args, code) in cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = pushgrasp(&args);
        assert_eq!(o.status.code(), Some(code), "{args:?}: {}", stderr(&o));
        assert!(!stderr(&o).contains("panicked"), "{args:?}");
    }
}

#[test]
fn eval_explains_every_step_of_a_successful_grasp() {
    let dir = temp_dir("eval");
    let file = dir.join("plate.json");
    std::fs::write(
        &file,
        r#"{"name": "plate", "units": "mm", "vertices": [[0,0],[200,0],[200,100],[0,100]]}"#,
    )
    .unwrap();
    let o = pushgrasp(&[
        "eval",
        "--polygon",
        file.to_str().unwrap(),
        "--point",
        "100,0",
        "--direction",
        "0,1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    for needle in [
        "first contact",
        "edge 0 flush",
        "Z1",
        "Z2",
        "Z3",
        "Z4",
        "Z5",
        "jaw 2",
        "verdict: SUCCESS",
    ] {
        assert!(text.contains(needle), "missing `{needle}` in\n{text}");
    }
    // Every length is in the part's unit (the file says mm).
    for needle in [
        "gripper width ",
        "d = ",
        "g = ",
        "r = ",
        "b1 = ",
        "b2 = ",
        "opening ",
    ] {
        let at = text.find(needle).unwrap_or_else(|| panic!("no `{needle}`"));
        let rest = &text[at + needle.len()..];
        let number_end = rest
            .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+')))
            .unwrap_or(rest.len());
        assert!(
            rest[number_end..].starts_with(" mm"),
            "`{needle}` without mm in\n{text}"
        );
    }
    assert!(!text.contains(" px"), "{text}");
    let e = json(&pushgrasp(&[
        "eval",
        "--polygon",
        file.to_str().unwrap(),
        "--point",
        "100,0",
        "--direction",
        "-0.3,1",
        "--json",
    ]));
    assert!(e["push"]["contact_angle_deg"].as_f64().unwrap().abs() > 1.0);
    assert!(e["push"]["b1"].is_number() && e["push"]["b2"].is_number());
}

#[test]
fn eval_of_a_plan_candidate_matches_its_nominal_force_closure_flag() {
    let doc = json(&pushgrasp(&[
        "plan",
        "--shape",
        "u_bracket",
        "--json",
        "-n",
        "5",
    ]));
    for g in doc["grasps"].as_array().unwrap().iter().take(20) {
        let index = g["index"].to_string();
        let e = json(&pushgrasp(&[
            "eval",
            "--shape",
            "u_bracket",
            "--grasp",
            &index,
            "--json",
        ]));
        assert_eq!(
            e["outcome"]["verdict"] == "force_closure",
            g["nominal_force_closure"].as_bool().unwrap(),
            "grasp {index}"
        );
    }
}

#[test]
fn shapes_lists_the_library() {
    let list = json(&pushgrasp(&["shapes", "--json"]));
    assert!(list.as_array().unwrap().len() >= 13);
    let one = pushgrasp(&["shapes", "plug"]);
    assert!(stdout(&one).contains("\"vertices\""));
}

#[test]
fn convergence_prints_one_csv_row_per_prefix() {
    let o = pushgrasp(&["convergence", "--shape", "rectangle", "-n", "40"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let mut lines = text.lines();
    assert!(lines.next().unwrap().contains("best_stable_from="));
    assert_eq!(lines.next(), Some("n,q_star,best_grasp,best_changed"));
    assert_eq!(lines.count(), 40);
}

#[test]
fn sweep_covers_the_requested_grid() {
    let doc = json(&pushgrasp(&[
        "sweep",
        "--shape",
        "trapezoid",
        "--dc-values",
        "0,0.06",
        "--angle-counts",
        "5",
        "--rho-values",
        "1.5,3",
        "-n",
        "10",
        "--json",
    ]));
    assert_eq!(doc["rows"].as_array().unwrap().len(), 4);
}

/// Without a config file (none in the working directory, the home directory or
/// /etc) iceoryx2 warns "No config file was loaded" at its first use, in every
/// stage process. Its defaults are what pushgrasp wants, so a multi-process
/// plan must not say so, even at the library's warning level.
#[test]
fn a_missing_shared_memory_config_file_is_not_reported() {
    let home = temp_dir("no-iox2-config");
    let out = Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(["plan", "-q", "-n", "5", "--shape", "rectangle"])
        .current_dir(&home)
        .env("HOME", &home)
        .env("XDG_CONFIG_HOME", home.join(".config"))
        .env("IOX2_LOG_LEVEL", "Warn")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        !stderr(&out).to_lowercase().contains("config"),
        "{}",
        stderr(&out)
    );
    let _ = std::fs::remove_dir_all(&home);
}
