//! The Foxglove SceneUpdate message against the vendored JSON Schema.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

use pushgrasp_core::{ObjectModel, PlanParams, PlanReport, Point, plan};

/// The model and plan of built-in part `name` with `n` perturbations.
fn planned(name: &str, n: usize) -> (ObjectModel, PlanReport) {
    let shape = pushgrasp_shapes::builtin(name).expect("built-in part");
    let vertices: Vec<Point> = shape
        .vertices
        .iter()
        .map(|v| Point::new(v[0], v[1]))
        .collect();
    let com = shape.center_of_mass.map(|c| Point::new(c[0], c[1]));
    let params = PlanParams {
        perturbations: n,
        ..PlanParams::default()
    };
    let model = ObjectModel::build(&vertices, com, params).expect("valid built-in part");
    let report = plan(&model);
    (model, report)
}
use pushgrasp_scene::{
    FOXGLOVE_FRAME, FOXGLOVE_SCENE_UPDATE_SCHEMA, FOXGLOVE_SCENE_UPDATE_SCHEMA_NAME,
    foxglove_plan_update_json, foxglove_scene_update, foxglove_scene_update_json,
};
use serde_json::Value;

fn schema() -> Value {
    serde_json::from_str(FOXGLOVE_SCENE_UPDATE_SCHEMA).expect("the vendored schema is JSON")
}

fn assert_valid(message: &Value) {
    let validator = jsonschema::validator_for(&schema()).expect("a valid JSON Schema");
    let errors: Vec<String> = validator
        .iter_errors(message)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:#?}");
}

fn entity<'a>(message: &'a Value, id: &str) -> &'a Value {
    message["entities"]
        .as_array()
        .expect("entities")
        .iter()
        .find(|e| e["id"] == id)
        .unwrap_or_else(|| panic!("no entity {id}"))
}

#[test]
fn the_vendored_schema_is_foxglove_scene_update() {
    let s = schema();
    assert_eq!(s["title"], FOXGLOVE_SCENE_UPDATE_SCHEMA_NAME);
    assert_eq!(s["type"], "object");
    // Self-contained: no references to resolve.
    assert!(!FOXGLOVE_SCENE_UPDATE_SCHEMA.contains("$ref"));
}

#[test]
fn a_plan_scene_validates_and_has_every_entity() {
    let (model, report) = planned("l_bracket", 20);
    let perturbations: Vec<_> = (0..12).map(|k| model.perturbation(k)).collect();
    let ts = 1_700_000_123_456_789_012;
    let message = foxglove_scene_update(&model, Some(&report), &perturbations, ts, 0.001);
    assert_valid(&message);
    assert_eq!(message["deletions"], Value::Array(vec![]));
    for e in message["entities"].as_array().expect("entities") {
        assert_eq!(e["frame_id"], FOXGLOVE_FRAME);
        assert_eq!(e["timestamp"]["sec"], 1_700_000_123u64);
        assert_eq!(e["timestamp"]["nsec"], 456_789_012u64);
    }

    let part = entity(&message, "pushgrasp/part");
    let outline = &part["lines"][0];
    assert_eq!(outline["type"], 1, "the part is a LINE_LOOP");
    let points = outline["points"].as_array().expect("points");
    assert_eq!(points.len(), model.nominal.vertices().len());
    let v0 = model.nominal.vertices()[0];
    assert!((points[0]["x"].as_f64().expect("x") - v0.x * 0.001).abs() < 1e-12);
    assert!((points[0]["y"].as_f64().expect("y") - v0.y * 0.001).abs() < 1e-12);

    let faint = entity(&message, "pushgrasp/perturbations")["lines"]
        .as_array()
        .expect("lines");
    assert_eq!(faint.len(), 12);
    assert!(faint.iter().all(|l| l["color"]["a"].as_f64() < Some(0.5)));

    let approaches = entity(&message, "pushgrasp/approaches")["lines"]
        .as_array()
        .expect("lines");
    let mut points = 0;
    for line in approaches {
        assert_eq!(line["type"], 2, "approach lines are LINE_LISTs");
        assert_eq!(line["colors"], Value::Array(vec![]), "one colour a list");
        points += line["points"].as_array().map_or(0, Vec::len);
    }
    assert_eq!(
        points,
        2 * model.candidates.len(),
        "a segment per candidate"
    );

    let gstar = entity(&message, "pushgrasp/gstar");
    assert_eq!(
        gstar["lines"].as_array().map(Vec::len),
        Some(3),
        "approach and both jaws"
    );
    let text = gstar["texts"][0]["text"].as_str().expect("label");
    assert!(text.contains(&format!("{:.1}%", report.q_star)), "{text}");
    let labels = entity(&message, "pushgrasp/labels");
    assert!(
        labels["texts"][0]["text"]
            .as_str()
            .is_some_and(|t| t.contains("N = 20"))
    );
}

#[test]
fn a_scene_without_a_report_validates_too() {
    let (model, _) = planned("plug", 1);
    for scale in [1.0, 0.0, f64::NAN] {
        let message = foxglove_scene_update(&model, None, &[], 0, scale);
        assert_valid(&message);
        let ids: Vec<&str> = message["entities"]
            .as_array()
            .expect("entities")
            .iter()
            .filter_map(|e| e["id"].as_str())
            .collect();
        // Without a report: no approach lines and no g*, just the part and the label.
        assert_eq!(
            ids,
            [
                "pushgrasp/part",
                "pushgrasp/perturbations",
                "pushgrasp/labels"
            ]
        );
        // A bad scale falls back to 1: coordinates are the polygon's own.
        let x = entity(&message, "pushgrasp/part")["lines"][0]["points"][0]["x"].as_f64();
        assert_eq!(x, Some(model.nominal.vertices()[0].x));
    }
}

#[test]
fn the_schema_check_rejects_a_broken_message() {
    let (model, _) = planned("rectangle", 1);
    let mut message = foxglove_scene_update(&model, None, &[], 0, 1.0);
    message["entities"][0]["lines"][0]["type"] = Value::from(7);
    let validator = jsonschema::validator_for(&schema()).expect("a valid JSON Schema");
    assert!(!validator.is_valid(&message));
    message["entities"][0]["lines"][0]["type"] = Value::from(1);
    assert!(validator.is_valid(&message));
    message["entities"][0]
        .as_object_mut()
        .expect("object")
        .remove("frame_id");
    assert!(!validator.is_valid(&message));
}

/// `a` and `b` are the same JSON, floats equal to within a rounding of the
/// last digit (JSON float parsing need not be exact).
fn assert_same_json(a: &Value, b: &Value, path: &str) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let kx: Vec<_> = x.keys().collect();
            let ky: Vec<_> = y.keys().collect();
            assert_eq!(kx, ky, "keys at {path}");
            for (k, v) in x {
                assert_same_json(v, &y[k], &format!("{path}/{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "length at {path}");
            for (i, (v, w)) in x.iter().zip(y).enumerate() {
                assert_same_json(v, w, &format!("{path}/{i}"));
            }
        }
        (Value::Number(x), Value::Number(y)) if x.is_f64() || y.is_f64() => {
            let (x, y) = (x.as_f64().expect("f64"), y.as_f64().expect("f64"));
            assert!(
                (x - y).abs() <= 1e-15 * x.abs().max(y.abs()),
                "{x} != {y} at {path}"
            );
        }
        _ => assert_eq!(a, b, "at {path}"),
    }
}

#[test]
fn the_json_bytes_are_the_value_message() {
    let (model, report) = planned("l_bracket", 20);
    let perturbations: Vec<_> = (0..12).map(|k| model.perturbation(k)).collect();
    let ts = 1_700_000_123_456_789_012;
    for (report, perturbations, scale) in [
        (Some(&report), &perturbations[..], 0.001),
        (Some(&report), &[][..], 1.0),
        (None, &perturbations[..], 1.0),
        (None, &[][..], f64::NAN),
    ] {
        let bytes = foxglove_scene_update_json(&model, report, perturbations, ts, scale);
        let parsed: Value = serde_json::from_slice(&bytes).expect("the bytes are JSON");
        let value = foxglove_scene_update(&model, report, perturbations, ts, scale);
        assert_same_json(&parsed, &value, "");
        assert_valid(&parsed);
        // The typed structs write no non-finite numbers (they would be `null`).
        assert!(!String::from_utf8_lossy(&bytes).contains("null"));
    }
}

#[test]
fn a_plan_update_is_the_plan_s_entities_of_the_whole_scene() {
    let (model, report) = planned("l_bracket", 20);
    let perturbations: Vec<_> = (0..12).map(|k| model.perturbation(k)).collect();
    let ts = 1_700_000_123_456_789_012;
    let bytes = foxglove_plan_update_json(&model, &report, ts, 1.0);
    let update: Value = serde_json::from_slice(&bytes).expect("the bytes are JSON");
    assert_valid(&update);
    let whole = foxglove_scene_update(&model, Some(&report), &perturbations, ts, 1.0);
    let ids: Vec<&str> = update["entities"]
        .as_array()
        .expect("entities")
        .iter()
        .map(|e| e["id"].as_str().expect("an id"))
        .collect();
    assert_eq!(
        ids,
        [
            "pushgrasp/approaches",
            "pushgrasp/gstar",
            "pushgrasp/labels"
        ]
    );
    for id in ids {
        assert_same_json(entity(&update, id), entity(&whole, id), id);
    }
    let start = foxglove_scene_update_json(&model, None, &perturbations, ts, 1.0);
    assert!(
        bytes.len()
            < foxglove_scene_update_json(&model, Some(&report), &perturbations, ts, 1.0).len()
                - start.len() / 2
    );
}

#[test]
fn approach_colours_follow_q() {
    let (model, report) = planned("l_bracket", 20);
    let message = foxglove_scene_update(&model, Some(&report), &[], 0, 1.0);
    let lines = entity(&message, "pushgrasp/approaches")["lines"]
        .as_array()
        .expect("lines");
    let best = report.best.expect("a g*");
    let max_q = report.grasps.iter().map(|g| g.q).fold(0.0, f64::max);
    assert_eq!(max_q, report.grasps[best].q);
    // A list per distinct Q, lowest first, with a segment per candidate of that Q.
    let mut qs: Vec<f64> = report.grasps.iter().map(|g| g.q.max(0.0)).collect();
    qs.sort_by(f64::total_cmp);
    let mut counts: Vec<usize> = Vec::new();
    for (i, q) in qs.iter().enumerate() {
        match i.checked_sub(1).map(|j| qs[j]) {
            Some(previous) if previous == *q => *counts.last_mut().expect("a count") += 1,
            _ => counts.push(1),
        }
    }
    let sizes: Vec<usize> = lines
        .iter()
        .map(|l| l["points"].as_array().map_or(0, Vec::len) / 2)
        .collect();
    assert_eq!(sizes, counts);
    // The last list holds g*, in the colour at the top of the Q ramp at Q*.
    let top = pushgrasp_scene::q_color(report.q_star);
    let c = &lines[lines.len() - 1]["color"];
    assert!((c["r"].as_f64().expect("r") - top.r).abs() < 1e-4, "{c}");
    assert!((c["g"].as_f64().expect("g") - top.g).abs() < 1e-4, "{c}");
    assert!((c["b"].as_f64().expect("b") - top.b).abs() < 1e-4, "{c}");
}
