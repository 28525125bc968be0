//! The perturb and aggregate stages as message-in/message-out machines: the
//! lease rules and the idempotent fold, without threads, processes or timing.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: a failed unwrap is a failed test

mod common;

use common::*;
use pushgrasp_core::PlanParams;
use pushgrasp_core::mechanics::part::ShapeValidity;
use pushgrasp_events::{
    EvalResult, Event, LeaseRequeued, Message, ObjectModel, PerturbationBatch, Progress,
    RequeueReason, Stage, Tick, WorkRequest, WorkerLost,
};
use pushgrasp_pipeline::{
    AggregateStage, Outbox, PerturbConfig, PerturbStage, StageMachine, WorkerStage,
};

const TIMEOUT_MS: u64 = 1_000;

fn params() -> PlanParams {
    PlanParams {
        perturbations: 12,
        density: 2.0,
        seed: 3,
        ..PlanParams::default()
    }
}

/// The object model event of the l_bracket part.
fn model_event() -> (pushgrasp_core::ObjectModel, ObjectModel) {
    let req = request("l_bracket", params());
    let model = core_model(&req);
    let event = ObjectModel::from_model(&model, "l_bracket", "mm");
    (model, event)
}

/// Stamps inputs as if another stage had sent them.
struct Sender(Outbox);

impl Sender {
    fn new(stage: Stage) -> Sender {
        Sender(Outbox::new("machines-test", stage, 0))
    }

    fn send(&mut self, machine: &mut impl StageMachine, event: Event) -> Vec<Event> {
        let (message, _): (Message, _) = self.0.message(event);
        machine.handle(&message).unwrap()
    }
}

/// A perturb stage of `workers` workers, leases of 3.
fn perturb_stage(workers: u32) -> PerturbStage {
    perturb_stage_drawing(workers, false)
}

/// [`perturb_stage`], its workers drawing their perturbations or not.
fn perturb_stage_drawing(workers: u32, workers_draw: bool) -> PerturbStage {
    PerturbStage::new(PerturbConfig {
        batch_size: 3,
        lease_timeout_ms: TIMEOUT_MS,
        workers,
        workers_draw,
        ..PerturbConfig::default()
    })
}

fn perturb_with_model() -> (PerturbStage, Sender) {
    with_model(perturb_stage(1))
}

/// `stage` once the model came, and a sender of work requests.
fn with_model(mut stage: PerturbStage) -> (PerturbStage, Sender) {
    let mut contour = Sender::new(Stage::Contour);
    let out = contour.send(&mut stage, Event::ObjectModel(Box::new(model_event().1)));
    assert!(out.is_empty(), "nobody asked for work yet: {out:?}");
    (stage, Sender::new(Stage::Worker))
}

fn batch(out: &[Event]) -> &PerturbationBatch {
    match out {
        [Event::PerturbationBatch(b)] => b,
        other => panic!("expected one batch, got {other:?}"),
    }
}

fn request_work(worker: u32, finished: Vec<u64>) -> Event {
    Event::WorkRequest(WorkRequest { worker, finished })
}

fn requeued(out: &[Event]) -> Vec<LeaseRequeued> {
    out.iter()
        .filter_map(|e| match e {
            Event::LeaseRequeued(l) => Some(l.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn a_work_request_before_the_model_is_parked_and_served_when_the_model_comes() {
    // Over shared memory a worker may see the model before the perturb stage does.
    let mut stage = perturb_stage(1);
    let mut worker = Sender::new(Stage::Worker);
    let out = worker.send(&mut stage, request_work(0, vec![]));
    assert!(
        out.is_empty(),
        "no work and no 'done' before the model: {out:?}"
    );
    let out =
        Sender::new(Stage::Contour).send(&mut stage, Event::ObjectModel(Box::new(model_event().1)));
    assert_eq!(batch(&out).k_start, 0, "{out:?}");
}

#[test]
fn perturbations_drawn_ahead_are_the_ones_a_lease_would_have_drawn() {
    // One stage is given every chance to draw ahead, the other none: they
    // issue the same leases, and answer alike after a stop.
    let (mut eager, mut eager_worker) = perturb_with_model();
    let (mut lazy, mut lazy_worker) = perturb_with_model();
    let mut drawn_ahead = 0;
    while eager.prepare() {
        drawn_ahead += 1;
    }
    assert!(drawn_ahead > 0, "nothing was drawn ahead");
    let mut finished = vec![];
    for lease in 0..2 {
        let a = eager_worker.send(&mut eager, request_work(0, finished.clone()));
        let b = lazy_worker.send(&mut lazy, request_work(0, finished.clone()));
        assert_eq!(a, b, "lease {lease}");
        finished = vec![batch(&a).lease];
        while eager.prepare() {}
    }
    let stop = |stage: &mut PerturbStage| {
        Sender::new(Stage::Aggregate).send(
            stage,
            Event::Stop(pushgrasp_events::Stop {
                reason: pushgrasp_events::StopReason::RuleFired,
                perturbations: 8,
            }),
        )
    };
    assert_eq!(stop(&mut eager), stop(&mut lazy));
    assert!(!eager.prepare(), "nothing is drawn after the stop");
    let a = eager_worker.send(&mut eager, request_work(0, finished.clone()));
    let b = lazy_worker.send(&mut lazy, request_work(0, finished));
    assert_eq!(a, b);
}

#[test]
fn a_lease_past_its_timeout_is_issued_again_with_the_next_attempt_number() {
    let (mut perturb, mut workers) = perturb_with_model();
    let mut clock = Sender::new(Stage::Perturb);
    let first = workers.send(&mut perturb, request_work(0, vec![]));
    let first = batch(&first).clone();
    assert_eq!(
        (first.lease, first.attempt, first.k_start, first.k_end),
        (0, 0, 0, 3)
    );

    // At the timeout exactly the lease is still held.
    let out = clock.send(&mut perturb, Event::Tick(Tick { now_ms: TIMEOUT_MS }));
    assert!(out.is_empty(), "{out:?}");
    let out = clock.send(
        &mut perturb,
        Event::Tick(Tick {
            now_ms: TIMEOUT_MS + 1,
        }),
    );
    let lost = requeued(&out);
    assert_eq!(lost.len(), 1, "{out:?}");
    assert_eq!(lost[0].reason, RequeueReason::Timeout);
    assert_eq!((lost[0].lease, lost[0].worker), (0, 0));

    // The next worker to ask gets the same perturbations, attempt 1, under a new lease.
    let again = workers.send(&mut perturb, request_work(1, vec![]));
    let again = batch(&again);
    assert_eq!((again.k_start, again.k_end), (first.k_start, first.k_end));
    assert_eq!(again.attempt, 1);
    assert_ne!(again.lease, first.lease);
    assert_eq!(again.perturbations, first.perturbations);
}

#[test]
fn a_lost_worker_has_its_held_and_its_reported_but_unfolded_leases_requeued() {
    let (mut perturb, mut workers) = perturb_with_model();
    let mut aggregate = Sender::new(Stage::Aggregate);
    let mut driver = Sender::new(Stage::Perturb);
    let a = batch(&workers.send(&mut perturb, request_work(0, vec![]))).clone();
    // Worker 0 reports lease a finished and gets b; worker 1 holds c.
    let b = batch(&workers.send(&mut perturb, request_work(0, vec![a.lease]))).clone();
    let c = batch(&workers.send(&mut perturb, request_work(1, vec![]))).clone();
    // The aggregator has folded nothing yet: a's results may still be unread.
    let none = Event::Progress(Progress {
        done: 0,
        total: 12,
        best: None,
        q_star: 0.0,
        evaluations_per_second: 0.0,
    });
    aggregate.send(&mut perturb, none);

    let out = driver.send(&mut perturb, Event::WorkerLost(WorkerLost { worker: 0 }));
    let mut leases: Vec<u64> = requeued(&out).iter().map(|l| l.lease).collect();
    leases.sort();
    assert_eq!(leases, vec![a.lease, b.lease], "{out:?}");
    assert!(
        requeued(&out)
            .iter()
            .all(|l| l.reason == RequeueReason::WorkerGone && l.worker == 0)
    );
    // Worker 1's lease is untouched; both requeued ranges come back at attempt 1.
    assert_eq!(perturb.outstanding(), 1);
    let next = batch(&workers.send(&mut perturb, request_work(1, vec![c.lease]))).clone();
    let after = batch(&workers.send(&mut perturb, request_work(1, vec![next.lease]))).clone();
    let mut ranges = vec![(next.k_start, next.attempt), (after.k_start, after.attempt)];
    ranges.sort();
    assert_eq!(ranges, vec![(a.k_start, 1), (b.k_start, 1)]);
}

#[test]
fn a_reported_lease_the_aggregator_has_folded_is_not_requeued() {
    let (mut perturb, mut workers) = perturb_with_model();
    let mut aggregate = Sender::new(Stage::Aggregate);
    let mut driver = Sender::new(Stage::Perturb);
    let a = batch(&workers.send(&mut perturb, request_work(0, vec![]))).clone();
    let b = batch(&workers.send(&mut perturb, request_work(0, vec![a.lease]))).clone();
    aggregate.send(
        &mut perturb,
        Event::Progress(Progress {
            done: a.k_end,
            total: 12,
            best: None,
            q_star: 0.0,
            evaluations_per_second: 0.0,
        }),
    );
    let out = driver.send(&mut perturb, Event::WorkerLost(WorkerLost { worker: 0 }));
    let leases: Vec<u64> = requeued(&out).iter().map(|l| l.lease).collect();
    assert_eq!(leases, vec![b.lease], "{out:?}");
}

#[test]
fn a_reported_but_unfolded_lease_times_out_from_the_report() {
    let (mut perturb, mut workers) = perturb_with_model();
    let mut clock = Sender::new(Stage::Perturb);
    let a = batch(&workers.send(&mut perturb, request_work(0, vec![]))).clone();
    // Worker 0 reports lease a finished at half the timeout, then goes silent
    // holding b; nothing is folded.
    let half = TIMEOUT_MS / 2;
    clock.send(&mut perturb, Event::Tick(Tick { now_ms: half }));
    let b = batch(&workers.send(&mut perturb, request_work(0, vec![a.lease]))).clone();
    let tick = |now_ms| Event::Tick(Tick { now_ms });
    // b was issued at `half`, as a's clock restarted at its report.
    assert!(requeued(&clock.send(&mut perturb, tick(half + TIMEOUT_MS))).is_empty());
    let out = clock.send(&mut perturb, tick(half + TIMEOUT_MS + 1));
    let mut leases: Vec<u64> = requeued(&out).iter().map(|l| l.lease).collect();
    leases.sort();
    assert_eq!(leases, vec![a.lease, b.lease], "{out:?}");
    let first = batch(&workers.send(&mut perturb, request_work(1, vec![]))).clone();
    let second = batch(&workers.send(&mut perturb, request_work(1, vec![first.lease]))).clone();
    let mut ranges = vec![
        (first.k_start, first.attempt),
        (second.k_start, second.attempt),
    ];
    ranges.sort();
    assert_eq!(ranges, vec![(a.k_start, 1), (b.k_start, 1)]);
}

/// Every perturbation's evaluation, as a worker machine produces them.
fn evaluations(model: &ObjectModel, n: u64) -> Vec<EvalResult> {
    evaluations_told(model, n, None)
}

/// [`evaluations`], with the batch carrying `validity`.
fn evaluations_told(
    model: &ObjectModel,
    n: u64,
    validity: Option<Vec<ShapeValidity>>,
) -> Vec<EvalResult> {
    evaluations_on(model, n, validity, 1)
}

/// [`evaluations_told`] by a worker that evaluates a batch on `threads` threads.
fn evaluations_on(
    model: &ObjectModel,
    n: u64,
    validity: Option<Vec<ShapeValidity>>,
    threads: usize,
) -> Vec<EvalResult> {
    let core = model.to_model().unwrap();
    let perturbations = (0..n).map(|k| core.perturbation(k)).collect();
    let worker = WorkerStage::new(0, 1).with_eval_threads(threads);
    results_of_one_batch(worker, model, n, perturbations, validity)
}

/// [`evaluations_on`] by a worker that draws the perturbations itself.
fn drawn_evaluations_on(model: &ObjectModel, n: u64, threads: usize) -> Vec<EvalResult> {
    let worker = WorkerStage::new(0, 1)
        .drawing(true)
        .with_eval_threads(threads);
    results_of_one_batch(worker, model, n, Vec::new(), None)
}

/// What `worker` sends for one batch of perturbations `0..n`.
fn results_of_one_batch(
    mut worker: WorkerStage,
    model: &ObjectModel,
    n: u64,
    perturbations: Vec<pushgrasp_core::Perturbation>,
    validity: Option<Vec<ShapeValidity>>,
) -> Vec<EvalResult> {
    let mut perturb = Sender::new(Stage::Perturb);
    perturb.send(&mut worker, Event::ObjectModel(Box::new(model.clone())));
    let out = perturb.send(
        &mut worker,
        Event::PerturbationBatch(PerturbationBatch {
            lease: 0,
            attempt: 0,
            worker: 0,
            model_id: model.model_id.clone(),
            k_start: 0,
            k_end: n,
            grasps: None,
            perturbations,
            validity,
        }),
    );
    out.into_iter()
        .filter_map(|e| match e {
            Event::EvalResult(r) => Some(r),
            _ => None,
        })
        .collect()
}

/// Everything but the measured evaluation time.
fn without_timing(results: Vec<EvalResult>) -> Vec<EvalResult> {
    results
        .into_iter()
        .map(|r| EvalResult { eval_ns: 0, ..r })
        .collect()
}

#[test]
fn a_worker_on_several_threads_sends_the_results_of_one_thread() {
    let (_, model) = model_event();
    for n in [1, 3, 7, 8, 9, 25] {
        let one = without_timing(evaluations_on(&model, n, None, 1));
        assert_eq!(
            one.iter().map(|r| r.k).collect::<Vec<_>>(),
            (0..n).collect::<Vec<_>>()
        );
        for threads in [2, 3] {
            assert_eq!(
                without_timing(evaluations_on(&model, n, None, threads)),
                one,
                "{n} perturbations on {threads} threads"
            );
        }
    }
}

#[test]
fn a_worker_takes_the_validity_the_perturb_stage_found() {
    let (core, model) = model_event();
    let n = 6;
    let found: Vec<ShapeValidity> = (0..n)
        .map(|k| core.perturbation_with_validity(k).1)
        .collect();
    // What a result says, without its timing.
    let verdicts = |results: Vec<EvalResult>| -> Vec<_> {
        results
            .into_iter()
            .map(|r| (r.k, r.validity, r.verdicts, r.aligned_edges))
            .collect()
    };
    // Told what it would find itself, it computes the same results.
    assert_eq!(
        verdicts(evaluations_told(&model, n, Some(found))),
        verdicts(evaluations(&model, n))
    );
    // Told otherwise, it does not test again: every grasp fails on every shape.
    let told = evaluations_told(
        &model,
        n,
        Some(vec![ShapeValidity::SelfIntersecting; n as usize]),
    );
    assert!(
        told.iter()
            .all(|r| r.validity == ShapeValidity::SelfIntersecting)
    );
    assert!(told.iter().all(|r| {
        r.outcomes()
            .unwrap()
            .iter()
            .all(|o| !o.verdict.is_success())
    }));
    // A list of the wrong length is not trusted.
    assert_eq!(
        verdicts(evaluations_told(
            &model,
            n,
            Some(vec![ShapeValidity::SelfIntersecting])
        )),
        verdicts(evaluations(&model, n))
    );
}

/// Feeds `results` to a fresh aggregator; returns every output, per input.
fn aggregate(model: &ObjectModel, results: &[EvalResult]) -> Vec<Vec<Event>> {
    let mut stage = AggregateStage::new(1);
    let mut contour = Sender::new(Stage::Contour);
    let mut workers = Sender::new(Stage::Worker);
    contour.send(&mut stage, Event::ObjectModel(Box::new(model.clone())));
    results
        .iter()
        .map(|r| workers.send(&mut stage, Event::EvalResult(r.clone())))
        .collect()
}

fn plan_result(outputs: &[Vec<Event>]) -> Vec<&pushgrasp_events::PlanResult> {
    outputs
        .iter()
        .flatten()
        .filter_map(|e| match e {
            Event::PlanResult(r) => Some(&**r),
            _ => None,
        })
        .collect()
}

#[test]
fn a_repeated_evaluation_result_is_folded_once() {
    let (core, model) = model_event();
    let all = evaluations(&model, 12);
    let in_order = aggregate(&model, &all);

    // Out of order, with a repeat of one waiting result and one already folded.
    let mut mixed = vec![
        all[1].clone(),
        all[1].clone(),
        all[0].clone(),
        all[0].clone(),
    ];
    let mut retried = all[2].clone();
    retried.attempt = 1;
    retried.worker = 3;
    mixed.push(retried);
    mixed.extend(all[2..].iter().cloned());
    let outputs = aggregate(&model, &mixed);
    // The repeats (inputs 1, 3 and the second k = 2) produce nothing.
    for repeat in [1, 3, 5] {
        assert!(
            outputs[repeat].is_empty(),
            "input {repeat}: {:?}",
            outputs[repeat]
        );
    }
    let folded: Vec<u64> = outputs
        .iter()
        .flatten()
        .filter_map(|e| match e {
            Event::Progress(p) => Some(p.done),
            _ => None,
        })
        .collect();
    assert_eq!(folded, (2..=12).collect::<Vec<_>>(), "each k counted once");
    let (a, b) = (plan_result(&in_order), plan_result(&outputs));
    assert_eq!((a.len(), b.len()), (1, 1));
    assert_eq!(a[0], b[0]);
    assert_eq!(b[0].report, pushgrasp_core::plan(&core));
}

/// A host whose messages stay in the process encodes them only for a
/// recorder; one that feeds a transport always does.
#[test]
fn an_in_process_host_that_does_not_record_sends_no_bytes() {
    use pushgrasp_pipeline::StageHost;
    let model = Event::ObjectModel(Box::new(model_event().1));
    let worker = |host: StageHost<WorkerStage>| {
        let mut host = host;
        let (message, bytes) = Sender::new(Stage::Contour).0.message(model.clone());
        host.deliver_message(&message, &bytes).unwrap()
    };
    let wire = worker(StageHost::new(
        WorkerStage::new(0, 1),
        "machines-test",
        0,
        None,
    ));
    let local =
        worker(StageHost::new(WorkerStage::new(0, 1), "machines-test", 0, None).in_process());
    assert_eq!(wire.len(), 1, "the worker asks for work: {wire:?}");
    assert_eq!(local.len(), 1);
    assert!(matches!(local[0].event, Event::WorkRequest(_)));
    assert_eq!(local[0].header, wire[0].header);
    assert!(local[0].bytes.is_empty());
    assert_eq!(
        pushgrasp_events::decode(&wire[0].bytes).unwrap().event,
        local[0].event
    );
}

fn progress(done: u64) -> Event {
    Event::Progress(Progress {
        done,
        total: 12,
        best: None,
        q_star: 0.0,
        evaluations_per_second: 0.0,
    })
}

fn idle_workers(out: &[Event]) -> Vec<u32> {
    out.iter()
        .filter_map(|e| match e {
            Event::WorkIdle(i) if i.done => Some(i.worker),
            _ => None,
        })
        .collect()
}

/// A perturb stage with the model whose worker 0 asked twice: it holds two leases.
fn two_leases_in_hand() -> (PerturbStage, Sender, PerturbationBatch, PerturbationBatch) {
    let (mut perturb, mut workers) = perturb_with_model();
    let a = batch(&workers.send(&mut perturb, request_work(0, vec![]))).clone();
    let b = batch(&workers.send(&mut perturb, request_work(0, vec![]))).clone();
    (perturb, workers, a, b)
}

#[test]
fn a_worker_that_keeps_two_requests_open_asks_twice_for_its_first_leases() {
    let (_, model) = model_event();
    let mut worker = WorkerStage::new(0, 2);
    let out = Sender::new(Stage::Contour).send(&mut worker, Event::ObjectModel(Box::new(model)));
    assert_eq!(
        out,
        vec![request_work(0, vec![]), request_work(0, vec![])],
        "two requests open"
    );
}

#[test]
fn two_open_requests_per_worker_hold_two_leases_and_a_lost_worker_has_all_three_kinds_requeued() {
    let (mut perturb, mut workers, a, b) = two_leases_in_hand();
    let mut driver = Sender::new(Stage::Perturb);
    assert_eq!((a.worker, b.worker), (0, 0));
    assert_eq!((a.k_start, b.k_start), (0, 3));
    assert_eq!(perturb.outstanding(), 2);
    // It reports a (unfolded) and gets c while still holding b.
    let c = batch(&workers.send(&mut perturb, request_work(0, vec![a.lease]))).clone();
    assert_eq!(perturb.outstanding(), 2);
    let out = driver.send(&mut perturb, Event::WorkerLost(WorkerLost { worker: 0 }));
    let mut leases: Vec<u64> = requeued(&out).iter().map(|l| l.lease).collect();
    leases.sort();
    assert_eq!(leases, vec![a.lease, b.lease, c.lease], "{out:?}");
    assert_eq!(perturb.outstanding(), 0);
    // The replacement's requests get every requeued range back, at attempt 1.
    let mut again: Vec<(u64, u32)> = (0..3)
        .map(|_| {
            let b = batch(&workers.send(&mut perturb, request_work(0, vec![]))).clone();
            (b.k_start, b.attempt)
        })
        .collect();
    again.sort();
    assert_eq!(again, vec![(a.k_start, 1), (b.k_start, 1), (c.k_start, 1)]);
}

#[test]
fn both_leases_of_a_worker_with_two_requests_open_time_out() {
    let (mut perturb, mut workers, a, b) = two_leases_in_hand();
    let mut clock = Sender::new(Stage::Perturb);
    let out = clock.send(
        &mut perturb,
        Event::Tick(Tick {
            now_ms: TIMEOUT_MS + 1,
        }),
    );
    let lost = requeued(&out);
    let mut leases: Vec<u64> = lost.iter().map(|l| l.lease).collect();
    leases.sort();
    assert_eq!(leases, vec![a.lease, b.lease], "{out:?}");
    assert!(lost.iter().all(|l| l.reason == RequeueReason::Timeout));
    let again = batch(&workers.send(&mut perturb, request_work(1, vec![]))).clone();
    assert_eq!((again.k_start, again.attempt), (a.k_start, 1));
}

#[test]
fn parked_requests_are_served_one_per_worker_in_turn_and_each_gets_its_done_answer() {
    let mut perturb = perturb_stage(2);
    let mut workers = Sender::new(Stage::Worker);
    // Both workers ask twice before the model: four parked requests.
    for worker in [0, 1, 0, 1] {
        let out = workers.send(&mut perturb, request_work(worker, vec![]));
        assert!(out.is_empty(), "{out:?}");
    }
    // 12 perturbations in leases of 3: one lease each, then one more each.
    let out = Sender::new(Stage::Contour)
        .send(&mut perturb, Event::ObjectModel(Box::new(model_event().1)));
    let issued: Vec<(u32, u64)> = out
        .iter()
        .filter_map(|e| match e {
            Event::PerturbationBatch(b) => Some((b.worker, b.k_start)),
            _ => None,
        })
        .collect();
    assert_eq!(issued, vec![(0, 0), (1, 3), (0, 6), (1, 9)], "{out:?}");
    // Every lease reported: the requests park until the aggregator has folded them all.
    for (worker, lease) in [(0, 0), (1, 1), (0, 2), (1, 3)] {
        let out = workers.send(&mut perturb, request_work(worker, vec![lease]));
        assert!(out.is_empty(), "{out:?}");
    }
    let out = Sender::new(Stage::Aggregate).send(&mut perturb, progress(12));
    let mut done = idle_workers(&out);
    done.sort();
    assert_eq!(
        done,
        vec![0, 0, 1, 1],
        "one answer per open request: {out:?}"
    );
    assert!(perturb.is_drained());
}

#[test]
fn a_worker_with_both_requests_parked_is_served_before_one_that_holds_a_lease() {
    let (mut perturb, mut workers) = perturb_with_model();
    let mut driver = Sender::new(Stage::Perturb);
    // Worker 2 takes every lease; worker 0 parks one request (as if it held a lease),
    // worker 1 parks both of its requests (it has nothing in hand).
    for _ in 0..4 {
        batch(&workers.send(&mut perturb, request_work(2, vec![])));
    }
    for worker in [0, 1, 1] {
        assert!(
            workers
                .send(&mut perturb, request_work(worker, vec![]))
                .is_empty()
        );
    }
    // Worker 2 is lost: its leases come back and go to worker 1 first, then in turn.
    let out = driver.send(&mut perturb, Event::WorkerLost(WorkerLost { worker: 2 }));
    let issued: Vec<u32> = out
        .iter()
        .filter_map(|e| match e {
            Event::PerturbationBatch(b) => Some(b.worker),
            _ => None,
        })
        .collect();
    assert_eq!(issued, vec![1, 0, 1], "{out:?}");
}

/// A run recorded before the protocol field (protocol 1) replays as it ran then: its
/// batches carry no validity; protocol 2 batches carry one per perturbation.
#[test]
fn batches_carry_validity_from_protocol_2_on() {
    for (protocol, expected) in [(1, false), (2, true)] {
        let mut stage = PerturbStage::new(PerturbConfig {
            batch_size: 3,
            lease_timeout_ms: TIMEOUT_MS,
            workers: 1,
            protocol,
            workers_draw: false,
        });
        Sender::new(Stage::Contour).send(&mut stage, Event::ObjectModel(Box::new(model_event().1)));
        let out = Sender::new(Stage::Worker).send(&mut stage, request_work(0, vec![]));
        let batch = batch(&out);
        assert_eq!(batch.validity.is_some(), expected, "protocol {protocol}");
        if let Some(validity) = &batch.validity {
            assert_eq!(validity.len(), batch.perturbations.len());
        }
    }
}

/// A run whose workers draw: its batches carry only their range (and subset), and the
/// perturb stage draws nothing ahead.
#[test]
fn batches_of_a_run_whose_workers_draw_carry_no_perturbations() {
    let (mut stage, mut worker) = with_model(perturb_stage_drawing(1, true));
    assert!(!stage.prepare(), "nothing is drawn ahead");
    let out = worker.send(&mut stage, request_work(0, vec![]));
    let batch = batch(&out);
    assert_eq!((batch.k_start, batch.k_end), (0, 3));
    assert!(batch.perturbations.is_empty(), "{batch:?}");
    assert_eq!(batch.validity, None);
}

/// A worker that draws its batch's perturbations sends what a worker given them sends.
#[test]
fn a_drawing_worker_sends_the_results_of_a_worker_given_the_perturbations() {
    let (_, model) = model_event();
    for n in [1, 9, 12] {
        let given = without_timing(evaluations_on(&model, n, None, 1));
        for threads in [1, 2] {
            assert_eq!(
                without_timing(drawn_evaluations_on(&model, n, threads)),
                given,
                "{n} perturbations on {threads} threads"
            );
        }
    }
}
