//! Fitting the tools users already have: a generic Python reader (`mcap`,
//! `cbor2`, `jsonschema`) on our logs and on `log export`, CAD outlines,
//! `--version`.
//!
//! The Python test needs a venv with `tests/python/requirements.txt`: it uses
//! `$PUSHGRASP_PYTHON` if set, else `.venv/bin/python` of the workspace,
//! creating that venv (`python3 -m venv` + pip) when it is missing. Where that
//! cannot be done, the test says so on stderr and passes, except under
//! `CI=true` (as `.ci/run` sets), where it fails.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn pushgrasp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pushgrasp"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("pushgrasp-eco-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

/// A Python with the reader's packages, or `None` (outside CI) when none can be had.
fn python() -> Option<PathBuf> {
    static PYTHON: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    let found = PYTHON.get_or_init(find_or_make_python);
    match found {
        Ok(p) => Some(p.clone()),
        Err(why) if in_ci() => panic!("CI=true and no Python reader: {why}"),
        Err(why) => {
            eprintln!("NOT RUN (no Python reader; set up .venv as .ci/run does): {why}");
            None
        }
    }
}

fn has_packages(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import mcap.reader, cbor2, jsonschema"])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn find_or_make_python() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("PUSHGRASP_PYTHON") {
        let p = PathBuf::from(p);
        return if has_packages(&p) {
            Ok(p)
        } else {
            Err(format!(
                "PUSHGRASP_PYTHON={} lacks mcap, cbor2 or jsonschema",
                p.display()
            ))
        };
    }
    let venv = workspace().join(".venv");
    let python = venv.join("bin/python");
    if has_packages(&python) {
        return Ok(python);
    }
    if !python.exists() {
        let o = Command::new("python3")
            .args(["-m", "venv"])
            .arg(&venv)
            .output()
            .map_err(|e| format!("python3 -m venv: {e}"))?;
        if !o.status.success() {
            return Err(format!(
                "python3 -m venv: {}",
                String::from_utf8_lossy(&o.stderr)
            ));
        }
    }
    let o = Command::new(&python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "-r",
        ])
        .arg(workspace().join("tests/python/requirements.txt"))
        .output()
        .map_err(|e| format!("pip: {e}"))?;
    if !o.status.success() || !has_packages(&python) {
        return Err(format!(
            "pip install: {}",
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    Ok(python)
}

fn check(python: &Path, args: &[&str]) -> String {
    let o = Command::new(python)
        .arg(workspace().join("tests/python/check_mcap.py"))
        .args(args)
        .output()
        .expect("python runs");
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn mcap_files(dir: &Path) -> Vec<String> {
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .map(|p| p.display().to_string())
        .collect();
    files.sort();
    files
}

#[test]
fn a_generic_python_reader_validates_every_logged_message() {
    let Some(python) = python() else { return };
    let mut files = Vec::new();
    for golden in [
        "golden-l_bracket",
        "golden-plug",
        "golden-rectangle",
        "golden-protocol2-l_bracket",
        "golden-protocol3-l_bracket",
    ] {
        files.extend(mcap_files(&workspace().join("recordings").join(golden)));
    }
    let dir = temp_dir("python-logs");
    ok(&pushgrasp(&[
        "plan",
        "--shape",
        "plug",
        "-n",
        "12",
        "--quiet",
        "--record",
        dir.to_str().unwrap(),
        "--run-id",
        "fresh",
    ]));
    files.extend(mcap_files(&dir.join("fresh")));
    let mut args = vec!["logs"];
    args.extend(files.iter().map(String::as_str));
    let out = check(&python, &args);
    assert!(out.contains("worker-0.mcap"), "{out}");
    // A fresh run logs its model and result once; its other logs refer to them.
    let fresh = format!("{}: ", dir.join("fresh").display());
    let references = out
        .lines()
        .find_map(|l| {
            l.strip_prefix(fresh.as_str())?
                .strip_suffix(" references resolved")
        })
        .and_then(|n| n.parse::<u32>().ok());
    assert!(references.is_some_and(|n| n >= 4), "{out}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn log_export_opens_as_json_with_schemas_in_a_generic_reader() {
    let Some(python) = python() else { return };
    let dir = temp_dir("python-export");
    let run = dir.join("r");
    ok(&pushgrasp(&[
        "plan",
        "--shape",
        "l_bracket",
        "-n",
        "25",
        "--quiet",
        "--record",
        dir.to_str().unwrap(),
        "--run-id",
        "r",
    ]));
    let view = dir.join("view.mcap");
    let text = ok(&pushgrasp(&[
        "log",
        "export",
        run.to_str().unwrap(),
        "--out",
        view.to_str().unwrap(),
        "--scale",
        "0.1",
    ]));
    assert!(text.contains("0.0001 m per px"), "{text}");
    let out = check(&python, &["export", view.to_str().unwrap(), "25"]);
    // 0.1 mm per px: the l_bracket (294 px wide) is 29.4 mm wide.
    assert!(out.contains("scene part width 0.0294 m"), "{out}");
    // The audit log is untouched CBOR.
    let info = ok(&pushgrasp(&[
        "log",
        "info",
        run.join("aggregate.mcap").to_str().unwrap(),
    ]));
    assert!(info.contains("/ cbor]"), "{info}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn export_of_a_part_in_millimetres_needs_no_scale_and_pixels_warn_without_one() {
    let dir = temp_dir("export-units");
    let bracket = workspace().join("examples/bracket.dxf");
    ok(&pushgrasp(&[
        "plan",
        "--outline",
        bracket.to_str().unwrap(),
        "-n",
        "10",
        "--in-process",
        "--quiet",
        "--vertex-sigma",
        "rel:0.02",
        "--com-sigma",
        "rel:0.05",
        "--record",
        dir.to_str().unwrap(),
        "--run-id",
        "mm",
    ]));
    let view = dir.join("mm.mcap");
    let o = pushgrasp(&[
        "log",
        "export",
        dir.join("mm").to_str().unwrap(),
        "--out",
        view.to_str().unwrap(),
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_slice(ok(&o).as_bytes()).unwrap();
    assert_eq!(summary["units"], "mm");
    assert_eq!(summary["metres_per_unit"], 0.001);
    assert_eq!(summary["warnings"], serde_json::json!([]));

    ok(&pushgrasp(&[
        "plan",
        "--shape",
        "rectangle",
        "-n",
        "5",
        "--in-process",
        "--quiet",
        "--record",
        dir.to_str().unwrap(),
        "--run-id",
        "px",
    ]));
    let o = pushgrasp(&[
        "log",
        "export",
        dir.join("px").to_str().unwrap(),
        "--out",
        dir.join("px.mcap").to_str().unwrap(),
    ]);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--scale"));
    let o = pushgrasp(&[
        "log",
        "export",
        dir.join("nope").to_str().unwrap(),
        "--out",
        dir.join("x.mcap").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    std::fs::remove_dir_all(&dir).ok();
}

/// `plan --json` of a part, without what differs between runs by design.
fn plan_document(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["plan", "--json", "-n", "40", "--in-process", "--quiet"];
    all.extend_from_slice(args);
    let mut doc: serde_json::Value = serde_json::from_str(&ok(&pushgrasp(&all))).unwrap();
    let o = doc.as_object_mut().unwrap();
    for k in ["elapsed_s", "evaluations_per_second", "run_id"] {
        o.remove(k);
    }
    o["params"].as_object_mut().unwrap().remove("threads");
    doc
}

#[test]
fn the_same_part_as_svg_dxf_and_shape_json_plans_identically() {
    let ex = workspace().join("examples");
    let noise = ["--vertex-sigma", "rel:0.02", "--com-sigma", "rel:0.05"];
    let from = |flag: &str, file: &str| {
        let path = ex.join(file);
        let mut args = vec![flag, path.to_str().unwrap()];
        args.extend_from_slice(&noise);
        plan_document(&args)
    };
    let json = from("--polygon", "bracket.json");
    let svg = from("--outline", "bracket.svg");
    let dxf = from("--outline", "bracket.dxf");
    assert!(json["grasps"].as_array().unwrap().len() > 10);
    for (name, doc) in [("svg", &svg), ("dxf", &dxf)] {
        for key in [
            "shape",
            "params",
            "grasps",
            "best",
            "convergence",
            "nominal",
            "perturbed_shapes",
        ] {
            let (a, b) = (&json[key], &doc[key]);
            if key == "shape" {
                assert_eq!(a["vertices"], b["vertices"], "{name}: {key}");
                assert_eq!(a["center_of_mass"], b["center_of_mass"], "{name}: {key}");
            } else {
                assert_eq!(a, b, "{name}: {key}");
            }
        }
    }
}

#[test]
fn outline_errors_are_invalid_input() {
    let dir = temp_dir("outline-errors");
    let holed = dir.join("holed.svg");
    std::fs::write(
        &holed,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="50mm" height="50mm" viewBox="0 0 50 50">
        <path id="plate" fill-rule="evenodd" d="M 0 0 H 50 V 50 H 0 Z M 20 20 H 30 V 30 H 20 Z"/></svg>"#,
    )
    .unwrap();
    let o = pushgrasp(&["plan", "--outline", holed.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("2 closed loops") && err.contains("--outline-id"),
        "{err}"
    );
    let o = pushgrasp(&[
        "eval",
        "--outline",
        dir.join("missing.dxf").to_str().unwrap(),
        "--grasp",
        "0",
    ]);
    assert_eq!(o.status.code(), Some(3));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn contour_converts_an_outline_into_a_shape_file() {
    let dir = temp_dir("contour-outline");
    let out = dir.join("bracket.json");
    let svg = workspace().join("examples/bracket.svg");
    ok(&pushgrasp(&[
        "contour",
        "--outline",
        svg.to_str().unwrap(),
        "--outline-id",
        "bracket",
        "--out",
        out.to_str().unwrap(),
    ]));
    let file: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let example: serde_json::Value =
        serde_json::from_slice(&std::fs::read(workspace().join("examples/bracket.json")).unwrap())
            .unwrap();
    assert_eq!(file["units"], "mm");
    let as_f64 =
        |v: &serde_json::Value| -> Vec<[f64; 2]> { serde_json::from_value(v.clone()).unwrap() };
    assert_eq!(as_f64(&file["vertices"]), as_f64(&example["vertices"]));
    // sweep takes it too.
    ok(&pushgrasp(&[
        "sweep",
        "--outline",
        svg.to_str().unwrap(),
        "-n",
        "4",
        "--dc-values",
        "0",
        "--angle-counts",
        "5",
        "--rho-values",
        "1.5",
        "--json",
    ]));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn version_names_the_git_commit() {
    let text = ok(&pushgrasp(&["--version"]));
    assert!(
        text.starts_with(&format!("pushgrasp {} (git ", env!("CARGO_PKG_VERSION"))),
        "{text}"
    );
    // The same commit the logs record.
    let dir = temp_dir("version");
    ok(&pushgrasp(&[
        "plan",
        "--shape",
        "rectangle",
        "-n",
        "3",
        "--in-process",
        "--quiet",
        "--record",
        dir.to_str().unwrap(),
        "--run-id",
        "v",
    ]));
    let info = ok(&pushgrasp(&[
        "log",
        "info",
        dir.join("v/plan.mcap").to_str().unwrap(),
    ]));
    let commit = info
        .lines()
        .find_map(|l| l.trim().strip_prefix("git_commit: "))
        .unwrap()
        .to_string();
    assert!(
        text.contains(&format!("(git {commit})")),
        "{text} vs {commit}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
