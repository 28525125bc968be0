//! Recording a run, then verifying, re-aggregating and explaining it.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;
#[path = "common/tamper.rs"]
mod tamper;

use std::path::{Path, PathBuf};

use common::*;
use pushgrasp_core::{PlanParams, StopRule, plan};
use pushgrasp_pipeline::replay::{
    Outcome, StageStatus, aggregate_only, explain_logged, load_run, verify,
};
use pushgrasp_pipeline::run_in_process;
use tamper::tamper_first_worker_result;

fn recorded_run(dir: &Path, run_id: &str, params: &PlanParams) -> PathBuf {
    let req = request("tabbed_bracket", params.clone());
    let out = run_in_process(req, &config(run_id, params, 2, Some(dir)), |_| {}).unwrap();
    out.run_dir.unwrap()
}

fn params() -> PlanParams {
    PlanParams {
        perturbations: 30,
        density: 2.0,
        seed: 5,
        ..PlanParams::default()
    }
}

#[test]
fn a_recorded_run_verifies_and_every_message_matches_its_schema() {
    let tmp = tempfile::tempdir().unwrap();
    let run = recorded_run(tmp.path(), "verify-ok", &params());
    let names: Vec<String> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    for expected in [
        "plan.mcap",
        "contour.mcap",
        "perturb.mcap",
        "aggregate.mcap",
        "worker-0.mcap",
        "worker-1.mcap",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} missing from {names:?}"
        );
    }
    let recording = load_run(&run).unwrap();
    assert!(recording.all_complete());
    let report = verify(&recording).unwrap();
    assert!(report.is_consistent(), "{report:#?}");
    assert_eq!(report.outcome, Outcome::Complete);
    for s in &report.stages {
        assert!(
            matches!(
                s.status,
                StageStatus::Identical { .. } | StageStatus::Origin { .. }
            ),
            "{s:?}"
        );
    }
    assert!(report.missing.is_empty(), "{:?}", report.missing);

    // Every message validates against the schema stored in its own file, which is the committed
    // one without its annotations and indentation.
    let mut validated = 0;
    for entry in std::fs::read_dir(&run).unwrap() {
        let file = pushgrasp_log::read(entry.unwrap().path()).unwrap();
        assert_eq!(file.run_info().unwrap()["run_id"], "verify-ok");
        for m in &file.messages {
            if m.message_encoding.as_ref() != "cbor" {
                continue;
            }
            let channel = file.channel(m.channel_id).unwrap();
            let schema_record = file.schema(channel.schema_id).unwrap();
            let committed = pushgrasp_events::embedded_schema(&schema_record.name).unwrap();
            let schema: serde_json::Value = serde_json::from_slice(&schema_record.data).unwrap();
            let mut expected: serde_json::Value = serde_json::from_str(committed).unwrap();
            pushgrasp_pipeline::strip_annotations(&mut expected);
            assert_eq!(schema, expected);
            assert!(!schema_record.data.contains(&b'\n'));
            let value = pushgrasp_log::cbor_bytes_to_json(&m.data).unwrap();
            let validator = jsonschema::validator_for(&schema).unwrap();
            assert!(
                validator.is_valid(&value),
                "{} fails {}",
                m.topic,
                schema_record.name
            );
            validated += 1;
        }
    }
    assert!(validated > 100, "{validated}");
}

#[test]
fn a_changed_result_is_reported_as_the_first_divergence() {
    let tmp = tempfile::tempdir().unwrap();
    let run = recorded_run(tmp.path(), "verify-bad", &params());
    let tampered = tamper_first_worker_result(&run, tmp.path());
    let report = verify(&load_run(&run).unwrap()).unwrap();
    assert!(!report.is_consistent());
    let d = report.first_divergence().unwrap();
    assert_eq!(d.stage, tampered);
    assert_eq!(d.schema, "pushgrasp.EvalResult");
    assert_eq!(d.grasp, Some(3));
    assert!(d.k.is_some());
    assert_eq!(d.path, "/body/verdicts/3");
}

#[test]
fn a_truncated_log_verifies_up_to_the_loss_and_says_what_is_missing() {
    let tmp = tempfile::tempdir().unwrap();
    let p = PlanParams {
        perturbations: 60,
        ..params()
    };
    let run = recorded_run(tmp.path(), "verify-cut", &p);
    let aggregate = run.join("aggregate.mcap");
    let bytes = std::fs::read(&aggregate).unwrap();
    std::fs::write(&aggregate, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let recording = load_run(&run).unwrap();
    assert!(!recording.all_complete());
    let report = verify(&recording).unwrap();
    assert!(report.is_consistent(), "{report:#?}");
    assert_eq!(report.outcome, Outcome::Damaged);
    let agg = report
        .stages
        .iter()
        .find(|s| s.stage == "aggregate")
        .unwrap();
    assert!(!agg.complete);
    assert!(
        report
            .missing
            .iter()
            .any(|m| m.contains("aggregate") && m.contains("truncated")),
        "{:?}",
        report.missing
    );
    // The workers' logs still hold every result: re-aggregation recovers the full answer.
    let again = aggregate_only(&recording, None, None).unwrap();
    assert_eq!(again.missing_from, None);
    assert_eq!(
        again.report,
        plan(&core_model(&request("tabbed_bracket", p)))
    );
}

#[test]
fn reaggregation_with_another_stop_rule_needs_no_physics() {
    let tmp = tempfile::tempdir().unwrap();
    let p = PlanParams {
        perturbations: 80,
        ..params()
    };
    let run = recorded_run(tmp.path(), "reagg", &p);
    let recording = load_run(&run).unwrap();
    let same = aggregate_only(&recording, None, None).unwrap();
    assert_eq!(same.matches_logged, Some(true));
    let rule = StopRule::MovingWindow {
        window: 10,
        tolerance: 0.1,
        min_perturbations: 10,
    };
    let early = aggregate_only(&recording, Some(rule), None).unwrap();
    let direct = plan(&core_model(&request(
        "tabbed_bracket",
        PlanParams {
            stop_rule: rule,
            ..p.clone()
        },
    )));
    assert_eq!(early.report, direct);
    let more = aggregate_only(&recording, None, Some(200)).unwrap();
    assert_eq!(more.missing_from, Some(80));
    assert_eq!(more.report.perturbations, 80);
}

#[test]
fn a_logged_pair_is_explained_with_the_logged_verdict() {
    let tmp = tempfile::tempdir().unwrap();
    let run = recorded_run(tmp.path(), "explain", &params());
    let recording = load_run(&run).unwrap();
    let results = recording.eval_results();
    for (k, grasp) in [(0u64, 0usize), (7, 11), (29, 40)] {
        let e = explain_logged(&recording, grasp, k).unwrap();
        let logged = pushgrasp_core::Verdict::from_code(results[&k].verdicts[grasp]);
        assert_eq!(e.logged_verdict, logged);
        assert_eq!(Some(e.explanation.outcome.verdict), logged);
    }
    assert!(explain_logged(&recording, 0, 999).is_err());
    assert!(explain_logged(&recording, 99_999, 0).is_err());
}
