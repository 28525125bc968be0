//! Adaptive allocation in the live pipeline: the same result as the direct
//! planner for any number of workers, decisions logged as events, workers
//! evaluating only their lease's grasps, and recordings that verify.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::*;
use pushgrasp_core::allocation::Policy;
use pushgrasp_core::{PlanParams, StopRule, plan};
use pushgrasp_events::Event;
use pushgrasp_pipeline::replay::{Outcome, aggregate_only, load_run, verify};
use pushgrasp_pipeline::run_in_process;

fn params(policy: &str, perturbations: usize, seed: u64) -> PlanParams {
    PlanParams {
        perturbations,
        density: 2.0,
        seed,
        policy: policy.parse::<Policy>().unwrap(),
        ..PlanParams::default()
    }
}

#[test]
fn every_policy_gives_the_direct_planners_result_for_1_2_and_4_workers() {
    for (shape, policy, seed) in [
        ("l_bracket", "prune:round=4", 1),
        ("plug", "lucb", 3),
        ("t_bracket", "thompson:round=3", 2),
        ("u_bracket", "ucb", 4),
        ("hook_bracket", "gittins:arms=4", 5),
    ] {
        let params = params(policy, 60, seed);
        let req = request(shape, params.clone());
        let direct = plan(&core_model(&req));
        let summary = direct.allocation.clone().unwrap();
        assert!(
            summary.evaluations < summary.fixed_evaluations,
            "{shape} {policy}: {summary:?}"
        );
        for workers in [1, 2, 4] {
            let out =
                run_in_process(req.clone(), &config("a", &params, workers, None), |_| {}).unwrap();
            assert_eq!(
                out.result.report, direct,
                "{shape} {policy} with {workers} workers"
            );
        }
    }
}

#[test]
fn fixed_keeps_the_plain_fold_and_logs_no_allocation() {
    let tmp = tempfile::tempdir().unwrap();
    let params = params("fixed", 20, 7);
    let req = request("rectangle", params.clone());
    let out = run_in_process(
        req.clone(),
        &config("f", &params, 2, Some(tmp.path())),
        |_| {},
    )
    .unwrap();
    assert_eq!(out.result.report.allocation, None);
    let run = load_run(&out.run_dir.unwrap()).unwrap();
    for stage in &run.stages {
        for e in &stage.entries {
            assert!(!matches!(e.message.event, Event::Allocation(_)));
            if let Event::PerturbationBatch(b) = &e.message.event {
                assert_eq!(b.grasps, None);
            }
        }
    }
}

#[test]
fn an_adaptive_recording_verifies_and_its_leases_carry_the_decided_subsets() {
    let tmp = tempfile::tempdir().unwrap();
    let params = PlanParams {
        stop_rule: StopRule::moving_window(),
        ..params("prune:round=5", 80, 11)
    };
    let req = request("tabbed_bracket", params.clone());
    let out = run_in_process(req, &config("v", &params, 2, Some(tmp.path())), |_| {}).unwrap();
    let run = load_run(&out.run_dir.unwrap()).unwrap();
    let report = verify(&run).unwrap();
    assert_eq!(report.outcome, Outcome::Complete, "{report:?}");
    let again = aggregate_only(&run, None, None).unwrap();
    assert_eq!(again.matches_logged, Some(true));
    assert_eq!(again.report, out.result.report);

    // Every decision is logged by the aggregator and received by the perturb stage.
    let mut decided = Vec::new();
    let mut batches = Vec::new();
    let mut results = Vec::new();
    for stage in &run.stages {
        for e in &stage.entries {
            match (&e.message.event, e.message.header.stage) {
                (Event::Allocation(a), pushgrasp_events::Stage::Aggregate)
                    if stage.stage == pushgrasp_events::Stage::Aggregate =>
                {
                    decided.push(a.clone())
                }
                (Event::PerturbationBatch(b), _)
                    if stage.stage == pushgrasp_events::Stage::Perturb =>
                {
                    batches.push(b.clone())
                }
                (Event::EvalResult(r), _) if stage.stage == pushgrasp_events::Stage::Worker => {
                    results.push(r.clone())
                }
                _ => {}
            }
        }
    }
    let rounds = out.result.report.allocation.as_ref().unwrap().rounds;
    assert_eq!(decided.len() as u64, rounds);
    assert!(rounds > 1);
    for b in &batches {
        let a = decided
            .iter()
            .find(|a| a.k_start <= b.k_start && b.k_end <= a.k_end)
            .expect("a lease lies inside one round");
        assert_eq!(b.grasps, a.grasps, "lease {}", b.lease);
    }
    // Workers evaluate only their lease's grasps: one verdict per subset grasp.
    assert!(results.iter().any(|r| r.grasps.is_some()));
    for r in &results {
        let n = r.grasps.as_ref().map_or(r.verdicts.len(), Vec::len);
        assert_eq!(r.verdicts.len(), n);
    }
}
