//! The perturb stage: samples perturbations and hands them out as leases.
//!
//! It is the only source of work. Workers pull: each request reports the
//! leases the worker finished and asks for the next. A lease is issued again
//! (with a higher attempt number) when its worker is lost or it outlives the
//! lease timeout; the aggregator keys results by `k`, so duplicates are
//! harmless. A finished lease counts as done only once the aggregator's
//! progress shows it folded: a worker that dies right after publishing may
//! take its unread results with it, and its finished leases are issued again. Requests that cannot be served yet are parked and answered when
//! work reappears or the run ends, so nothing polls.
//!
//! Under an adaptive allocation policy the perturb stage issues only what
//! the aggregator's decisions ([`Allocation`]) cover: leases never cross a
//! round's end, each carries its round's grasp subset, and requests wait
//! (parked) for the next decision. A policy with lookahead decides a round
//! before the previous one is folded, so several decided rounds may wait
//! here to be issued, in order.
//!
//! In a run whose workers draw their perturbations (`RunInfo::workers_draw`,
//! every new run) a lease is only its `k` range and subset, and this stage
//! draws nothing: drawing was most of its work, and it ran on the thread (or
//! process) every round waits for, whatever the number of workers.
//!
//! A worker may keep several requests open (the run's `leases_per_worker`):
//! it then holds several leases, and parked requests are served one at a
//! time, the worker with the most parked (the fewest leases in hand) first.

use std::collections::{BTreeMap, VecDeque};

use pushgrasp_core::Perturbation;
use pushgrasp_core::mechanics::part::ShapeValidity;
use pushgrasp_events::{
    Allocation, Event, LeaseRequeued, Message, PerturbationBatch, RequeueReason, Stage, Stop,
    WorkIdle, WorkRequest,
};

use crate::machine::{SharedModel, StageError, StageMachine, planner_model};

/// Tuning of the perturb stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PerturbConfig {
    /// Perturbations per lease.
    pub batch_size: u64,
    /// A lease held longer than this (by the `Tick` clock) is issued again.
    pub lease_timeout_ms: u64,
    /// Workers of the run: an adaptive round is split into this many leases
    /// (fewer when it is shorter), so every worker has a share of it.
    pub workers: u32,
    /// The run's `RunInfo::protocol`: below 2, rounds are split into leases of at most
    /// `batch_size` and batches carry no validity, as recordings of then expect.
    pub protocol: u32,
    /// The run's `RunInfo::workers_draw`: batches carry no perturbations, and
    /// nothing is drawn here.
    pub workers_draw: bool,
}

impl PerturbConfig {
    /// The settings a run recorded in its `RunInfo`.
    pub fn from_run_info(info: &pushgrasp_events::RunInfo) -> PerturbConfig {
        PerturbConfig {
            batch_size: info.batch_size.max(1),
            lease_timeout_ms: info.lease_timeout_ms,
            workers: info.workers.max(1),
            protocol: info.protocol,
            workers_draw: info.workers_draw,
        }
    }
}

impl Default for PerturbConfig {
    fn default() -> Self {
        PerturbConfig {
            batch_size: 4,
            lease_timeout_ms: 10_000,
            workers: 1,
            protocol: pushgrasp_events::RunInfo::CURRENT_PROTOCOL,
            workers_draw: true,
        }
    }
}

#[derive(Debug, Clone)]
struct Lease {
    k_start: u64,
    k_end: u64,
    attempt: u32,
    worker: u32,
    issued_ms: u64,
    grasps: Option<Vec<u32>>,
}

/// A range of perturbations to issue (again), with its attempt and grasps.
#[derive(Debug, Clone)]
struct Pending {
    k_start: u64,
    k_end: u64,
    attempt: u32,
    grasps: Option<Vec<u32>>,
}

/// A decided round of an adaptive run.
#[derive(Debug, Clone)]
struct Round {
    k_end: u64,
    grasps: Option<Vec<u32>>,
    /// Perturbations per lease in this round.
    lease_size: u64,
}

/// The perturb stage's state machine.
#[derive(Debug)]
pub struct PerturbStage {
    config: PerturbConfig,
    model: Option<(String, SharedModel)>,
    /// The planner's model offered for the next `ObjectModel` ([`planner_model`]).
    offered: Option<(String, SharedModel)>,
    next_k: u64,
    /// No perturbation at or after this is needed.
    limit: u64,
    outstanding: BTreeMap<u64, Lease>,
    /// Leases a worker reported finished whose results the aggregator has not
    /// yet confirmed folding: a worker that dies now may take unread results
    /// with it, so these are requeued too.
    reported: BTreeMap<u64, Lease>,
    /// The aggregator's folded prefix (from its progress events).
    folded: u64,
    requeued: VecDeque<Pending>,
    /// Whether the run's policy is adaptive: then nothing is issued beyond
    /// the decided rounds.
    adaptive: bool,
    /// The decided rounds not yet wholly issued, in order, and the end of
    /// the last one decided (what stays decided when the queue is empty).
    rounds: VecDeque<Round>,
    decided_end: u64,
    /// Perturbations in the next round the policy will decide (its schedule's
    /// length after the last decided round's): how far an adaptive run draws ahead.
    next_round_length: u64,
    /// Requests that wait for work or the end, per worker.
    parked: BTreeMap<u32, u32>,
    /// Perturbations from `next_k` on, drawn ahead of their lease while the
    /// stage had nothing to do ([`StageMachine::prepare`]): a worker that
    /// asks then gets its lease without waiting for the draws (with their
    /// simplicity tests and redraws), which otherwise sat between every
    /// request and its answer.
    drawn: BTreeMap<u64, (Perturbation, ShapeValidity)>,
    next_lease: u64,
    now_ms: u64,
    stopped: bool,
}

impl PerturbStage {
    /// Takes `offer` (a model id and its planner's model) for the next
    /// `ObjectModel` of that id instead of reassembling it ([`planner_model`]).
    pub(crate) fn offer_model(&mut self, offer: Option<(String, SharedModel)>) {
        self.offered = offer;
    }

    pub fn new(config: PerturbConfig) -> PerturbStage {
        PerturbStage {
            config,
            model: None,
            offered: None,
            next_k: 0,
            limit: 0,
            outstanding: BTreeMap::new(),
            reported: BTreeMap::new(),
            folded: 0,
            requeued: VecDeque::new(),
            adaptive: false,
            rounds: VecDeque::new(),
            decided_end: 0,
            next_round_length: 0,
            parked: BTreeMap::new(),
            drawn: BTreeMap::new(),
            next_lease: 0,
            now_ms: 0,
            stopped: false,
        }
    }

    /// Whether every perturbation has been handed out and reported back.
    pub fn is_drained(&self) -> bool {
        self.model.is_some() && self.all_settled()
    }

    /// Leases currently held by workers.
    pub fn outstanding(&self) -> usize {
        self.outstanding.len()
    }

    fn all_issued(&self) -> bool {
        self.stopped || (self.next_k >= self.limit && self.requeued.is_empty())
    }

    /// One past the last perturbation that may be issued now.
    fn issuable_end(&self) -> u64 {
        match self.adaptive {
            false => self.limit,
            true => self.decided_end.min(self.limit),
        }
    }

    /// Whether a new (not requeued) lease can be issued now.
    fn has_fresh_work(&self) -> bool {
        !self.stopped && self.next_k < self.issuable_end()
    }

    /// A new lease for `worker`, if there is work left.
    fn issue(&mut self, worker: u32) -> Option<Event> {
        let (model_id, model) = self.model.as_ref()?;
        let pending = if let Some(r) = self.requeued.pop_front() {
            r
        } else if self.has_fresh_work() {
            let start = self.next_k;
            // Rounds wholly issued are done with.
            while self.rounds.front().is_some_and(|r| r.k_end <= start) {
                self.rounds.pop_front();
            }
            let (end, grasps) = match self.rounds.front() {
                Some(r) if self.adaptive => ((start + r.lease_size).min(r.k_end), r.grasps.clone()),
                _ => (start + self.config.batch_size, None),
            };
            self.next_k = end.min(self.issuable_end());
            Pending {
                k_start: start,
                k_end: self.next_k,
                attempt: 0,
                grasps,
            }
        } else {
            return None;
        };
        let Pending {
            k_start,
            k_end,
            attempt,
            grasps,
        } = pending;
        let (perturbations, validity): (Vec<_>, Vec<_>) = match self.config.workers_draw {
            true => (Vec::new(), Vec::new()),
            false => (k_start..k_end)
                .map(|k| {
                    self.drawn
                        .remove(&k)
                        .unwrap_or_else(|| model.perturbation_with_validity(k))
                })
                .unzip(),
        };
        // Drawn ahead but now behind the issued range (a decision moved past them).
        self.drawn = self.drawn.split_off(&self.next_k);
        let lease = self.next_lease;
        self.next_lease += 1;
        self.outstanding.insert(
            lease,
            Lease {
                k_start,
                k_end,
                attempt,
                worker,
                issued_ms: self.now_ms,
                grasps: grasps.clone(),
            },
        );
        Some(Event::PerturbationBatch(PerturbationBatch {
            lease,
            attempt,
            worker,
            model_id: model_id.clone(),
            k_start,
            k_end,
            grasps,
            perturbations,
            validity: (self.config.protocol >= 2 && !self.config.workers_draw).then_some(validity),
        }))
    }

    /// How far ahead of `next_k` perturbations are drawn: two leases for
    /// every worker, and under an adaptive policy the rest of the decided
    /// rounds and the whole next one, so that the leases of a round go out
    /// drawn as soon as it is decided (drawing them then kept the workers
    /// waiting at every round's start).
    fn draw_ahead_end(&self) -> u64 {
        let ahead = 2 * self.config.batch_size.max(1) * u64::from(self.config.workers.max(1));
        let leases = self.next_k.saturating_add(ahead);
        let rounds = match self.adaptive {
            true => self.decided_end.saturating_add(self.next_round_length),
            false => 0,
        };
        self.limit.min(leases.max(rounds))
    }

    /// Every perturbation of the run is issued and accounted for. Never before the model:
    /// until it comes the run's size is unknown, and a worker that asks first (it may get
    /// the model sooner) must be parked, not told that the work is done.
    fn all_settled(&self) -> bool {
        self.model.is_some()
            && self.all_issued()
            && self.outstanding.is_empty()
            && self.reported.is_empty()
    }

    /// Forgets reported leases the aggregator has folded.
    fn confirm(&mut self) {
        let folded = self.folded;
        self.reported.retain(|_, l| l.k_end > folded);
    }

    /// Returns the leases selected by `lost` to the queue; with `reported`,
    /// also finished leases whose results are not yet folded.
    fn requeue(
        &mut self,
        lost: impl Fn(&Lease) -> bool,
        reported: bool,
        reason: RequeueReason,
    ) -> Vec<Event> {
        let mut ids: Vec<(bool, u64)> = self
            .outstanding
            .iter()
            .filter(|(_, l)| lost(l))
            .map(|(&id, _)| (false, id))
            .collect();
        if reported {
            ids.extend(
                self.reported
                    .iter()
                    .filter(|(_, l)| lost(l))
                    .map(|(&id, _)| (true, id)),
            );
        }
        let mut out = Vec::new();
        for (from_reported, id) in ids {
            let taken = if from_reported {
                self.reported.remove(&id)
            } else {
                self.outstanding.remove(&id)
            };
            if let Some(l) = taken {
                let k_end = l.k_end.min(self.limit);
                if l.k_start < k_end {
                    self.requeued.push_back(Pending {
                        k_start: l.k_start,
                        k_end,
                        attempt: l.attempt + 1,
                        grasps: l.grasps.clone(),
                    });
                }
                out.push(Event::LeaseRequeued(LeaseRequeued {
                    lease: id,
                    worker: l.worker,
                    k_start: l.k_start,
                    k_end: l.k_end,
                    reason,
                }));
            }
        }
        out
    }

    /// No perturbation at or after `k` is needed any more.
    fn stop_at(&mut self, k: u64) {
        self.stopped = true;
        self.limit = self.limit.min(k);
        self.requeued.retain(|p| p.k_start < k);
        // Leases wholly past the stop point are no longer needed.
        self.outstanding.retain(|_, l| l.k_start < k);
        self.reported.retain(|_, l| l.k_start < k);
        self.drawn.clear();
    }

    /// Takes the policy's decision for its round: the perturbations up to
    /// its end may be issued, with its grasps, once the rounds before it are.
    fn allocate(&mut self, a: &Allocation) {
        let ours = self.model.as_ref().is_some_and(|(id, _)| *id == a.model_id);
        // Decisions arrive in round order; an older one (a repeat) changes nothing.
        if !ours || !self.adaptive || self.decided_end >= a.k_end {
            return;
        }
        let length = a.k_end.saturating_sub(a.k_start);
        let workers = u64::from(self.config.workers.max(1));
        // Rounds are consecutive; were one ever skipped, issue from this one.
        if self.next_k >= self.decided_end {
            self.next_k = self.next_k.max(a.k_start);
        }
        self.decided_end = a.k_end;
        if let Some((_, model)) = &self.model {
            self.next_round_length = model.params.policy.next_round_length(length);
        }
        // One lease per worker, whatever the batch size: every further lease
        // of a round costs a request and an answer between threads or
        // processes, and the round ends only when its last lease is folded.
        let per_worker = length.div_ceil(workers).max(1);
        self.rounds.push_back(Round {
            k_end: a.k_end,
            grasps: a.grasps.clone(),
            lease_size: if self.config.protocol >= 2 {
                per_worker
            } else {
                per_worker.min(self.config.batch_size.max(1))
            },
        });
    }

    /// Takes one parked request: of the worker with the most parked (it has the
    /// fewest leases in hand), the lowest number among equals. With one request per
    /// worker that is simply the lowest number.
    fn unpark(&mut self) -> Option<u32> {
        let (&worker, _) = self
            .parked
            .iter()
            .max_by(|(wa, a), (wb, b)| a.cmp(b).then(wb.cmp(wa)))?;
        match self.parked.get_mut(&worker) {
            Some(n) if *n > 1 => *n -= 1,
            _ => {
                self.parked.remove(&worker);
            }
        }
        Some(worker)
    }

    /// Serves parked workers now that work or the end has come.
    fn serve_parked(&mut self, out: &mut Vec<Event>) {
        while !self.requeued.is_empty() || self.has_fresh_work() {
            let Some(worker) = self.unpark() else {
                return;
            };
            if let Some(batch) = self.issue(worker) {
                out.push(batch);
            }
        }
        if self.all_settled() {
            for (worker, requests) in std::mem::take(&mut self.parked) {
                for _ in 0..requests {
                    out.push(Event::WorkIdle(WorkIdle { worker, done: true }));
                }
            }
        }
    }
}

impl StageMachine for PerturbStage {
    fn stage(&self) -> Stage {
        Stage::Perturb
    }

    fn handle(&mut self, input: &Message) -> Result<Vec<Event>, StageError> {
        let mut out = Vec::new();
        match &input.event {
            // The same model again (a history sample after the live one): nothing new.
            Event::ObjectModel(m)
                if self.model.as_ref().is_some_and(|(id, _)| *id == m.model_id) => {}
            Event::ObjectModel(m) => {
                let model = planner_model(&mut self.offered, m)?;
                self.limit = model.params.perturbations as u64;
                self.adaptive = !model.params.policy.is_fixed();
                self.model = Some((m.model_id.clone(), model));
                self.serve_parked(&mut out);
            }
            Event::WorkRequest(WorkRequest { worker, finished }) => {
                for lease in finished {
                    if let Some(mut l) = self.outstanding.remove(lease) {
                        // The timeout now waits for the results to be folded.
                        l.issued_ms = self.now_ms;
                        self.reported.insert(*lease, l);
                    }
                }
                self.confirm();
                match self.issue(*worker) {
                    Some(batch) => out.push(batch),
                    None if self.all_settled() => {
                        out.push(Event::WorkIdle(WorkIdle {
                            worker: *worker,
                            done: true,
                        }));
                    }
                    None => {
                        *self.parked.entry(*worker).or_default() += 1;
                    }
                }
                self.serve_parked(&mut out);
            }
            Event::Allocation(a) => {
                self.allocate(a);
                self.serve_parked(&mut out);
            }
            Event::Stop(Stop { perturbations, .. }) => {
                self.stop_at(*perturbations);
                self.serve_parked(&mut out);
            }
            // The result itself also ends the sampling (a stage that joins late
            // may see only the result on the control topic).
            Event::PlanResult(result) => {
                self.stop_at(result.report.perturbations);
                self.serve_parked(&mut out);
            }
            Event::Tick(tick) => {
                self.now_ms = self.now_ms.max(tick.now_ms);
                let (now, timeout) = (self.now_ms, self.config.lease_timeout_ms);
                // Reported leases time out too: a worker stopped (not killed)
                // after asking for more work but before its results were read
                // would otherwise hold the fold back forever. For those the
                // clock starts at the report, so a lease that only waits behind
                // a slower one is rarely evaluated twice (twice is harmless: the
                // aggregator keys results by k).
                out = self.requeue(
                    |l| now.saturating_sub(l.issued_ms) > timeout,
                    true,
                    RequeueReason::Timeout,
                );
                self.serve_parked(&mut out);
            }
            Event::WorkerLost(lost) => {
                self.parked.remove(&lost.worker);
                out = self.requeue(|l| l.worker == lost.worker, true, RequeueReason::WorkerGone);
                self.serve_parked(&mut out);
            }
            Event::Progress(p) => {
                self.folded = self.folded.max(p.done);
                self.confirm();
                self.serve_parked(&mut out);
            }
            _ => {}
        }
        Ok(out)
    }

    /// Never: the perturb stage serves until the plan process shuts the run
    /// down, because a worker may still ask after the last lease came back.
    fn is_finished(&self) -> bool {
        false
    }

    /// Draws the next perturbation not yet drawn, up to [`PerturbStage::draw_ahead_end`].
    /// Under an adaptive policy too: a perturbation does not depend on the
    /// grasps it will be evaluated on, only on `k`. Nothing in a run whose
    /// workers draw (`RunInfo::workers_draw`).
    fn prepare(&mut self) -> bool {
        if self.stopped || self.config.workers_draw {
            return false;
        }
        let end = self.draw_ahead_end();
        let Some((_, model)) = &self.model else {
            return false;
        };
        let k = self
            .drawn
            .last_key_value()
            .map_or(self.next_k, |(&k, _)| k + 1)
            .max(self.next_k);
        if k >= end {
            return false;
        }
        self.drawn.insert(k, model.perturbation_with_validity(k));
        k + 1 < end
    }
}
