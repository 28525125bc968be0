//! The in-process runner gives the planner's result, bit for bit.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::*;
use pushgrasp_core::{PlanParams, StopRule, plan};
use pushgrasp_pipeline::run_in_process;

#[test]
fn in_process_result_equals_the_direct_planner_for_any_worker_count() {
    for (shape, seed) in [("l_bracket", 1), ("plug", 9), ("u_bracket", 4)] {
        let params = PlanParams {
            perturbations: 40,
            density: 3.0,
            seed,
            ..PlanParams::default()
        };
        let req = request(shape, params.clone());
        let direct = plan(&core_model(&req));
        for workers in [1, 2, 4] {
            let mut progress = Vec::new();
            let out = run_in_process(req.clone(), &config("t", &params, workers, None), |p| {
                progress.push(p.done)
            })
            .unwrap();
            assert_eq!(out.result.report, direct, "{shape} with {workers} workers");
            assert_eq!(progress.last().copied(), Some(40));
            assert!(progress.windows(2).all(|w| w[0] < w[1]));
        }
    }
}

#[test]
fn a_stop_rule_ends_the_run_where_the_direct_planner_does() {
    let params = PlanParams {
        perturbations: 400,
        stop_rule: StopRule::moving_window(),
        ..PlanParams::default()
    };
    let req = request("rectangle", params.clone());
    let direct = plan(&core_model(&req));
    assert!(direct.stopped_early && direct.perturbations < 400);
    let out = run_in_process(req, &config("t", &params, 2, None), |_| {}).unwrap();
    assert_eq!(out.result.report, direct);
}
