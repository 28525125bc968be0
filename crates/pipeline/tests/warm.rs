//! Hosts that stay up across runs (what a long-running station needs): each
//! run starts with `begin_next_run` and is recorded and computed exactly as on
//! hosts made for it. Driven on one thread by the routing table alone.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use std::collections::VecDeque;
use std::path::Path;

use common::*;
use pushgrasp_core::PlanParams;
use pushgrasp_events::{Event, Message, PlanResult, RunInfo, Stage};
use pushgrasp_pipeline::replay::{load_run, verify};
use pushgrasp_pipeline::routing;
use pushgrasp_pipeline::{Machine, Outgoing, Recorder, StageHost, StageMachine};

const WORKERS: u32 = 2;

/// Every stage of one pipeline, kept between runs.
struct Pipeline {
    plan: StageHost<Machine>,
    others: Vec<StageHost<Machine>>,
}

fn recorder(dir: &Path, info: &RunInfo, stage: Stage, instance: u32) -> Option<Recorder> {
    let instance = (stage == Stage::Worker).then_some(instance);
    Some(Recorder::create(dir, info, stage, instance).unwrap())
}

impl Pipeline {
    fn new(info: &RunInfo, dir: &Path) -> Pipeline {
        let host = |stage, instance| {
            StageHost::for_run(info, stage, instance, recorder(dir, info, stage, instance))
        };
        let mut others = vec![
            host(Stage::Contour, 0),
            host(Stage::Perturb, 0),
            host(Stage::Aggregate, 0),
        ];
        others.extend((0..WORKERS).map(|w| host(Stage::Worker, w)));
        Pipeline {
            plan: host(Stage::Plan, 0),
            others,
        }
    }

    fn begin_next_run(&mut self, info: &RunInfo, dir: &Path) {
        for host in std::iter::once(&mut self.plan).chain(&mut self.others) {
            let (stage, instance) = (host.machine().stage(), host.instance());
            let finished = host
                .begin_next_run(info, recorder(dir, info, stage, instance))
                .unwrap();
            assert!(finished.is_some(), "the previous run's log is finished");
        }
    }

    /// Runs `request` to its result, delivering every message to the
    /// receivers the routing table names, in send order.
    fn run(&mut self, info: &RunInfo, params: PlanParams) -> PlanResult {
        let opening = self
            .plan
            .send(vec![
                Event::RunInfo(Box::new(info.clone())),
                Event::PlanRequest(Box::new(request("l_bracket", params))),
            ])
            .unwrap();
        let mut queue: VecDeque<Outgoing> = opening.into();
        while let Some(o) = queue.pop_front() {
            let message = Message {
                header: o.header.clone(),
                event: o.event.clone(),
            };
            if routing::delivers(&o.event, Stage::Plan, 0) {
                self.plan.deliver_message(&message, &o.bytes).unwrap();
                if let Some(r) = self.plan.machine().plan_result() {
                    return r.clone();
                }
            }
            for host in &mut self.others {
                let (stage, instance) = (host.machine().stage(), host.instance());
                if routing::delivers(&o.event, stage, instance) {
                    queue.extend(host.deliver_message(&message, &o.bytes).unwrap());
                }
            }
        }
        panic!("the run ended without a result");
    }

    fn finish(self) {
        for host in std::iter::once(self.plan).chain(self.others) {
            host.finish().unwrap();
        }
    }
}

fn params(seed: u64, perturbations: usize) -> PlanParams {
    PlanParams {
        perturbations,
        density: 3.0,
        seed,
        ..PlanParams::default()
    }
}

fn info(run_id: &str, params: &PlanParams, batch_size: u64) -> RunInfo {
    let mut info = config(run_id, params, WORKERS, None).run_info;
    info.batch_size = batch_size;
    info
}

#[test]
fn a_second_run_on_warm_hosts_equals_a_run_on_fresh_hosts_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    // Different seeds, sizes and lease sizes: nothing of the first run may leak.
    let (first_params, second_params) = (params(1, 30), params(2, 17));
    let first = info("warm-1", &first_params, 4);
    let second = info("warm-2", &second_params, 3);

    let mut warm = Pipeline::new(&first, dir.path());
    let first_result = warm.run(&first, first_params.clone());
    warm.begin_next_run(&second, dir.path());
    let second_result = warm.run(&second, second_params.clone());
    warm.finish();

    let fresh_dir = tempfile::tempdir().unwrap();
    let mut fresh = Pipeline::new(&second, fresh_dir.path());
    let fresh_result = fresh.run(&second, second_params.clone());
    fresh.finish();

    assert_eq!(second_result, fresh_result);
    let direct = |p: PlanParams| pushgrasp_core::plan(&core_model(&request("l_bracket", p)));
    assert_eq!(first_result.report, direct(first_params));
    assert_eq!(second_result.report, direct(second_params));

    for run_id in ["warm-1", "warm-2"] {
        let run = load_run(&dir.path().join(run_id)).unwrap();
        let report = verify(&run).unwrap();
        assert!(report.is_consistent(), "{run_id}: {report:?}");
        assert_eq!(
            run.plan_result().map(|r| &r.model_id),
            Some(&if run_id == "warm-1" {
                first_result.model_id.clone()
            } else {
                second_result.model_id.clone()
            })
        );
    }
    // The warm run's logs hold the same messages as the fresh run's, stage by stage.
    let warm_run = load_run(&dir.path().join("warm-2")).unwrap();
    let fresh_run = load_run(&fresh_dir.path().join("warm-2")).unwrap();
    assert_eq!(warm_run.stages.len(), fresh_run.stages.len());
    for (w, f) in warm_run.stages.iter().zip(&fresh_run.stages) {
        assert_eq!(w.label(), f.label());
        let strip = |s: &pushgrasp_pipeline::replay::StageRecording| -> Vec<Message> {
            s.entries
                .iter()
                .map(|e| {
                    let mut m = e.message.clone();
                    if let Event::EvalResult(r) = &mut m.event {
                        r.eval_ns = 0;
                    }
                    if let Event::Progress(p) = &mut m.event {
                        p.evaluations_per_second = 0.0;
                    }
                    m
                })
                .collect()
        };
        assert_eq!(strip(w), strip(f), "{}", w.label());
    }
}
