//! Adaptive allocation in the live pipeline: the same result as the direct
//! planner for any number of workers, decisions logged as events, workers
//! evaluating only their lease's grasps, and recordings that verify.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::*;
use proptest::prelude::*;
use pushgrasp_core::allocation::Policy;
use pushgrasp_core::allocation::counterfactual::{VerdictMatrix, simulate};
use pushgrasp_core::mechanics::Scratch;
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
        ("rectangle", "prune:round=2,growth=1", 6),
        ("l_bracket", "thompson:arms=3,growth=2", 7),
        ("l_bracket", "prune:round=4,lookahead=1", 1),
        ("plug", "thompson:round=3,arms=4,lookahead=2", 3),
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
    // Deciding each round as it starts, and one round ahead.
    for policy in ["prune:round=5", "prune:round=5,lookahead=1"] {
        recording_verifies_with_leases_inside_decided_rounds(policy);
    }
}

fn recording_verifies_with_leases_inside_decided_rounds(policy: &str) {
    let tmp = tempfile::tempdir().unwrap();
    let params = PlanParams {
        stop_rule: StopRule::moving_window(),
        ..params(policy, 80, 11)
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

/// Every verdict of every grasp on perturbations `0..n`, computed directly.
fn complete_verdicts(model: &pushgrasp_core::ObjectModel, n: u64) -> VerdictMatrix {
    let mut scratch = Scratch::default();
    let mut matrix = VerdictMatrix::new(model.candidates.len());
    for k in 0..n {
        let evaluation = model.evaluate_k(k, &mut scratch);
        let flags: Vec<bool> = evaluation
            .outcomes
            .iter()
            .map(|o| o.verdict.is_success())
            .collect();
        matrix.push(&flags).unwrap();
    }
    matrix
}

/// The decisions the aggregator logged, as the policy's own type.
fn logged_allocations(run_dir: &std::path::Path) -> Vec<pushgrasp_core::allocation::Allocation> {
    let run = load_run(run_dir).unwrap();
    run.stages
        .iter()
        .filter(|s| s.stage == pushgrasp_events::Stage::Aggregate)
        .flat_map(|s| &s.entries)
        .filter_map(|e| match &e.message.event {
            Event::Allocation(a)
                if e.message.header.stage == pushgrasp_events::Stage::Aggregate =>
            {
                Some(pushgrasp_core::allocation::Allocation {
                    round: a.round,
                    k_start: a.k_start,
                    k_end: a.k_end,
                    grasps: a.grasps.clone(),
                })
            }
            _ => None,
        })
        .collect()
}

fn live_policies() -> impl Strategy<Value = String> {
    (
        prop::sample::select(vec!["prune", "lucb", "thompson", "ucb", "gittins"]),
        1u32..8,
        prop_oneof![Just(1.0), Just(1.25), 1.0..2.5f64],
        2u32..6,
        0u32..=2,
    )
        .prop_map(|(name, round, growth, arms, lookahead)| match name {
            "prune" => format!("prune:round={round},growth={growth},lookahead={lookahead}"),
            _ => format!("{name}:round={round},growth={growth},arms={arms},lookahead={lookahead}"),
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// The live fold decides exactly what the counterfactual run of the
    /// same policy decides over the same verdicts: the decisions are a pure
    /// function of the folded statistics, whatever the workers' timing.
    #[test]
    fn live_decisions_equal_the_counterfactual_run_on_the_same_verdicts(
        shape in prop::sample::select(vec!["l_bracket", "plug", "t_bracket", "rectangle"]),
        policy in live_policies(),
        seed in 0u64..50,
        n in 10u64..70,
        workers in 1u32..4,
        window in any::<bool>(),
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let params = PlanParams {
            stop_rule: if window { StopRule::moving_window() } else { StopRule::Fixed },
            ..params(&policy, n as usize, seed)
        };
        let req = request(shape, params.clone());
        let model = core_model(&req);
        let matrix = complete_verdicts(&model, n);
        let order: Vec<usize> = (0..n as usize).collect();
        let counterfactual =
            simulate(params.policy, &matrix, &order, n, seed, params.stop_rule).unwrap();
        let out = run_in_process(req, &config("p", &params, workers, Some(tmp.path())), |_| {})
            .unwrap();
        let live = &out.result.report;
        prop_assert_eq!(logged_allocations(&out.run_dir.unwrap()), counterfactual.allocations.clone());
        prop_assert_eq!(live.best, counterfactual.best);
        prop_assert_eq!(live.q_star.to_bits(), counterfactual.q_star.to_bits());
        prop_assert_eq!(live.perturbations, counterfactual.perturbations);
        prop_assert_eq!(&live.convergence, &counterfactual.convergence);
        let summary = live.allocation.as_ref().unwrap();
        prop_assert_eq!(summary.evaluations, counterfactual.evaluations);
        prop_assert_eq!(summary.stop, counterfactual.stop);
        prop_assert_eq!(&summary.pruned_after_round, &counterfactual.pruned_after_round);
        let per_grasp: Vec<u64> = live.grasps.iter().map(|g| g.evaluations).collect();
        let expected: Vec<u64> = counterfactual.grasps.iter().map(|g| g.evaluations).collect();
        prop_assert_eq!(per_grasp, expected);
    }
}
