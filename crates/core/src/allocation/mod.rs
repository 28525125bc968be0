//! Adaptive allocation: which grasps the next perturbations evaluate, and
//! when a run may stop.
//!
//! A run is cut into rounds of consecutive perturbations (`round` of them at
//! first, each round `growth` times as long as the previous one: policy
//! parameters). At the start of each round the [`Allocator`] looks at
//! the per-grasp statistics folded so far, in `k` order, and decides either a
//! grasp subset for the whole round (an [`Allocation`]) or to stop. Every
//! grasp of the subset is evaluated on every perturbation of the round. The
//! decisions are a pure function of the folded statistics, the run's seed and
//! the round number, so a run gives the same decisions and the same result
//! however its evaluations are scheduled, and a recording of complete runs
//! can be replayed under any policy without physics ([`counterfactual`]).
//!
//! The first round of every adaptive policy evaluates every grasp, so each
//! has data. [`Policy`] lists the policies and their parameters;
//! `docs/algorithm.md` states their guarantees.

pub mod bounds;
pub mod counterfactual;
pub mod gittins;
pub mod live;
mod policy;

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution};

pub use live::{AdaptiveAggregator, AllocationSummary, GraspSubset};
pub use policy::{POLICY_NAMES, Policy, PolicyParseError};

use crate::quality::{Convergence, GraspQuality, wilson_interval};
use crate::stopping::StopRule;
use bounds::{kl_lower, kl_upper};
use gittins::GittinsTable;

/// The grasp subset for a range of perturbations.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Allocation {
    /// Round number, from 0.
    pub round: u64,
    /// First perturbation index of the round.
    pub k_start: u64,
    /// One past the last perturbation index of the round.
    pub k_end: u64,
    /// Candidate indices evaluated, ascending (`None`: every candidate).
    pub grasps: Option<Vec<u32>>,
}

impl Allocation {
    /// Grasps evaluated per perturbation of this round, out of `total`.
    pub fn len(&self, total: usize) -> usize {
        self.grasps.as_ref().map_or(total, Vec::len)
    }

    /// Whether the round evaluates no grasp at all.
    pub fn is_empty(&self, total: usize) -> bool {
        self.len(total) == 0
    }

    /// Whether candidate `grasp` is evaluated in this round.
    pub fn contains(&self, grasp: u32) -> bool {
        self.grasps
            .as_ref()
            .is_none_or(|g| g.binary_search(&grasp).is_ok())
    }
}

/// Why an allocated run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// All `N` perturbations were used.
    Limit,
    /// The `--stop` rule fired.
    StopRule,
    /// The reported best is `epsilon`-separated from every other grasp.
    Separated,
    /// Pruning left one grasp.
    SingleSurvivor,
    /// The evaluation budget is spent.
    Budget,
    /// There are no candidates.
    NoCandidates,
}

/// A decision or fold that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AllocationError {
    #[error("invalid policy: {0}")]
    Policy(String),
    #[error("the run is over: no perturbation is expected")]
    Done,
    #[error("perturbation {k} was allocated {expected} grasps but {got} verdicts arrived")]
    WrongCount { k: u64, expected: usize, got: usize },
    #[error("the fold expects perturbation {expected}, not {got}")]
    OutOfOrder { expected: u64, got: u64 },
}

/// The result of an allocated run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct AllocationReport {
    /// The policy, in its canonical text form.
    pub policy: String,
    /// Perturbations used (some grasps may have seen fewer).
    pub perturbations: u64,
    /// `g*` (`None` when there are no candidates).
    pub best: Option<usize>,
    /// `Q*` in percent, from `g*`'s own evaluations.
    pub q_star: f64,
    /// Every grasp's quality, each from its own evaluations.
    pub grasps: Vec<GraspQuality>,
    /// Grasp-perturbation evaluations used.
    pub evaluations: u64,
    /// Evaluations the fixed policy would use for the same `N`: `N |G|`.
    pub fixed_evaluations: u64,
    pub stop: StopReason,
    /// For `prune`: the round after which each grasp was dropped (`None`: kept).
    pub pruned_after_round: Vec<Option<u64>>,
    /// Every decision, in round order.
    pub allocations: Vec<Allocation>,
    /// `Q*` and `g*` after each perturbation.
    pub convergence: Convergence,
}

/// Folded per-grasp statistics.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ArmStats {
    pub successes: Vec<u64>,
    pub evaluations: Vec<u64>,
}

impl ArmStats {
    /// `Q` of grasp `i` in percent (0 before any evaluation).
    pub fn q(&self, i: usize) -> f64 {
        match self.evaluations[i] {
            0 => 0.0,
            n => 100.0 * self.successes[i] as f64 / n as f64,
        }
    }
}

/// The generator for the policy's own randomness in `round`: keyed by the
/// run's seed and a tag of its own, so it is independent of the perturbations.
pub fn allocation_rng(seed: u64, round: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..26].copy_from_slice(b"pushgrasp/allocate");
    let mut rng = ChaCha8Rng::from_seed(key);
    rng.set_stream(round);
    rng
}

/// The allocation fold: ask [`Allocator::allocation`] which grasps perturbation
/// [`Allocator::next_k`] needs, feed their verdicts with [`Allocator::add`],
/// repeat until [`Allocator::is_done`], then [`Allocator::finish`].
///
/// ```
/// use pushgrasp_core::allocation::{Allocator, Policy};
/// use pushgrasp_core::StopRule;
/// // Three grasps that succeed with probability 0.9, 0.5 and 0.1 (by k mod 10).
/// let truth = |g: u32, k: u64| (k % 10) < [9, 5, 1][g as usize];
/// let policy: Policy = "prune:round=10".parse().unwrap();
/// let mut run = Allocator::new(policy, 3, 500, 1, StopRule::Fixed).unwrap();
/// while let Some(a) = run.allocation() {
///     let grasps: Vec<u32> = a.grasps.clone().unwrap_or_else(|| vec![0, 1, 2]);
///     let k = run.next_k();
///     let verdicts: Vec<bool> = grasps.iter().map(|&g| truth(g, k)).collect();
///     run.add(&verdicts).unwrap();
/// }
/// let report = run.finish();
/// assert_eq!(report.best, Some(0));
/// assert!(report.evaluations < report.fixed_evaluations);
/// ```
#[derive(Debug, Clone)]
pub struct Allocator {
    policy: Policy,
    grasps: usize,
    limit: u64,
    seed: u64,
    stop_rule: StopRule,
    stats: ArmStats,
    next_k: u64,
    evaluations: u64,
    survivors: Vec<bool>,
    pruned_after_round: Vec<Option<u64>>,
    allocations: Vec<Allocation>,
    /// The index in `allocations` of the round covering `next_k`
    /// (`allocations.len()` before it is decided).
    current: usize,
    convergence: Convergence,
    stopped: Option<StopReason>,
    /// A decision made ahead (`lookahead`) said to stop: the run ends when
    /// the fold reaches this perturbation, the end of the rounds decided before.
    stop_ahead: Option<(u64, StopReason)>,
    /// Confidence level `beta` of every bound (see `docs/algorithm.md`).
    beta: f64,
    gittins: Option<Arc<GittinsTable>>,
    /// Lower and upper bounds at level `beta`, in Q points, per grasp.
    lower_bound: Vec<f64>,
    upper_bound: Vec<f64>,
    /// Grasps whose bounds predate their latest evaluation.
    stale: Vec<bool>,
    /// Among the stale ones, those whose lower bound is already recomputed.
    lower_fresh: Vec<bool>,
    /// Perturbations in the next round the policy decides.
    next_round_length: u64,
    /// `prune`'s reported `(g*, Q*)` as of the last perturbation folded
    /// (`None` when the survivors changed since): kept up to date from the
    /// grasps each perturbation evaluated, so that reporting after every
    /// perturbation does not scan every grasp.
    survivor_best: Option<(usize, f64)>,
}

impl Allocator {
    /// A run of `perturbations` perturbations over `grasps` candidates.
    pub fn new(
        policy: Policy,
        grasps: usize,
        perturbations: u64,
        seed: u64,
        stop_rule: StopRule,
    ) -> Result<Allocator, AllocationError> {
        policy.validate().map_err(AllocationError::Policy)?;
        let rounds = policy.rounds(perturbations);
        let beta = policy.bound_level(grasps, rounds);
        let gittins = match policy {
            Policy::Gittins { gamma, .. } => Some(GittinsTable::shared(gamma)),
            _ => None,
        };
        Ok(Allocator {
            policy,
            grasps,
            limit: perturbations,
            seed,
            stop_rule,
            stats: ArmStats {
                successes: vec![0; grasps],
                evaluations: vec![0; grasps],
            },
            next_k: 0,
            evaluations: 0,
            survivors: vec![true; grasps],
            pruned_after_round: vec![None; grasps],
            allocations: Vec::new(),
            current: 0,
            convergence: Convergence::default(),
            stopped: (grasps == 0).then_some(StopReason::NoCandidates),
            stop_ahead: None,
            beta,
            gittins,
            lower_bound: vec![0.0; grasps],
            upper_bound: vec![100.0; grasps],
            stale: vec![false; grasps],
            lower_fresh: vec![false; grasps],
            next_round_length: u64::from(policy.round()).max(1),
            survivor_best: None,
        })
    }

    /// The next perturbation index the fold expects.
    pub fn next_k(&self) -> u64 {
        self.next_k
    }

    /// The statistics folded so far.
    pub fn stats(&self) -> &ArmStats {
        &self.stats
    }

    /// Whether the run is over.
    pub fn is_done(&self) -> bool {
        self.stopped.is_some() || self.next_k >= self.limit
    }

    /// The decisions made so far.
    pub fn allocations(&self) -> &[Allocation] {
        &self.allocations
    }

    /// `N`: the most perturbations the run may use.
    pub fn limit(&self) -> u64 {
        self.limit
    }

    /// Grasp-perturbation evaluations folded so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// The `(g*, Q*)` the run would report now (grasp 0 and 0 before any data).
    pub fn current_best(&self) -> (usize, f64) {
        self.best()
    }

    /// Why the run ended, once it has.
    pub fn stop_reason(&self) -> Option<StopReason> {
        self.stopped
            .or((self.next_k >= self.limit).then_some(StopReason::Limit))
    }

    /// The allocation covering perturbation [`Allocator::next_k`], deciding a
    /// new round when the previous one is used up; `None` when the run is over.
    ///
    /// With the policy's `lookahead` at `L`, the rounds up to `r + L` are
    /// decided as soon as round `r` covers `next_k`, i.e. when the fold
    /// reaches round `r`'s first perturbation (the counts then are those
    /// folded through round `r - 1`); rounds `0..=L` are decided before any
    /// data and evaluate every grasp.
    pub fn allocation(&mut self) -> Option<&Allocation> {
        self.settle_stop_ahead();
        if self.is_done() {
            return None;
        }
        while self
            .allocations
            .get(self.current)
            .is_some_and(|a| a.k_end <= self.next_k)
        {
            self.current += 1;
        }
        if self.current == self.allocations.len() && !self.decide_next() {
            self.settle_stop_ahead();
            return None;
        }
        let ahead = self.current + self.policy.lookahead() as usize;
        while self.allocations.len() <= ahead
            && self.stop_ahead.is_none()
            && self
                .allocations
                .last()
                .is_some_and(|a| a.k_end < self.limit)
        {
            self.decide_next();
        }
        self.allocations.get(self.current)
    }

    /// Decides the round after the last decided one; `false` when the policy
    /// says to stop instead (then the run ends where the decided rounds end).
    fn decide_next(&mut self) -> bool {
        let round = self.allocations.len() as u64;
        let k_start = self.allocations.last().map_or(self.next_k, |a| a.k_end);
        match self.decide(round) {
            Err(reason) => {
                self.stop_ahead = Some((k_start, reason));
                false
            }
            Ok(grasps) => {
                let k_end = match self.policy {
                    Policy::Fixed => self.limit,
                    _ => {
                        let length =
                            self.next_round_length.min(self.budget_perturbations(
                                grasps.as_ref().map_or(self.grasps, Vec::len),
                            ));
                        self.next_round_length =
                            self.policy.next_round_length(self.next_round_length);
                        (k_start + length).min(self.limit)
                    }
                };
                self.allocations.push(Allocation {
                    round,
                    k_start,
                    k_end,
                    grasps,
                });
                true
            }
        }
    }

    /// Ends the run once the fold has reached a stop decided ahead.
    fn settle_stop_ahead(&mut self) {
        if let Some((k, reason)) = self.stop_ahead
            && self.next_k >= k
            && self.stopped.is_none()
        {
            self.stopped = Some(reason);
        }
    }

    /// Evaluations folded plus those the decided rounds still hold for the
    /// perturbations not yet folded: what a decision made ahead may count
    /// as spent (with no lookahead, just the folded ones).
    fn committed_evaluations(&self) -> u64 {
        let ahead: u64 = self.allocations[self.current.min(self.allocations.len())..]
            .iter()
            .map(|a| {
                let left = a.k_end.saturating_sub(a.k_start.max(self.next_k));
                left * a.len(self.grasps) as u64
            })
            .sum();
        self.evaluations + ahead
    }

    /// Folds the verdicts of perturbation `next_k()`, one per grasp of its
    /// allocation, in the allocation's order (`true`: success).
    pub fn add(&mut self, successes: &[bool]) -> Result<(), AllocationError> {
        let k = self.next_k;
        let grasps = self.grasps;
        self.allocation().ok_or(AllocationError::Done)?;
        let Some(allocation) = self.allocations.get(self.current) else {
            return Err(AllocationError::Done);
        };
        let expected = allocation.len(grasps);
        if successes.len() != expected {
            return Err(AllocationError::WrongCount {
                k,
                expected,
                got: successes.len(),
            });
        }
        match &allocation.grasps {
            None => {
                for (i, &s) in successes.iter().enumerate() {
                    self.stats.evaluations[i] += 1;
                    self.stats.successes[i] += u64::from(s);
                    self.stale[i] = true;
                    self.lower_fresh[i] = false;
                }
            }
            Some(subset) => {
                for (&g, &s) in subset.iter().zip(successes) {
                    self.stats.evaluations[g as usize] += 1;
                    self.stats.successes[g as usize] += u64::from(s);
                    self.stale[g as usize] = true;
                    self.lower_fresh[g as usize] = false;
                }
            }
        }
        if matches!(self.policy, Policy::Prune { .. }) {
            let updated = match (self.survivor_best, &allocation.grasps) {
                (Some(before), Some(subset)) => self.survivor_best_after(before, subset),
                _ => None,
            };
            self.survivor_best = Some(updated.unwrap_or_else(|| self.survivors_best_scan()));
        }
        // These policies report by lower bound after every perturbation.
        if matches!(
            self.policy,
            Policy::Thompson { .. } | Policy::Ucb { .. } | Policy::Gittins { .. }
        ) {
            self.refresh_lower_bounds();
        }
        self.evaluations += expected as u64;
        self.next_k += 1;
        let (best, q) = self.best();
        self.convergence.best.push(best);
        self.convergence.q_star.push(q);
        if self.next_k < self.limit && self.stop_rule_fires() {
            self.stopped = Some(StopReason::StopRule);
        }
        self.settle_stop_ahead();
        Ok(())
    }

    /// The report of the run so far.
    pub fn finish(self) -> AllocationReport {
        let (best, q_star) = self.best();
        let grasps: Vec<GraspQuality> = (0..self.grasps)
            .map(|i| {
                let q = self.stats.q(i);
                let n = self.stats.evaluations[i];
                GraspQuality {
                    index: i,
                    successes: self.stats.successes[i],
                    evaluations: n,
                    q,
                    ci95: wilson_interval(q / 100.0, n as f64),
                }
            })
            .collect();
        AllocationReport {
            policy: self.policy.to_string(),
            perturbations: self.next_k,
            best: (self.grasps > 0).then_some(best),
            q_star,
            grasps,
            evaluations: self.evaluations,
            fixed_evaluations: self.limit * self.grasps as u64,
            stop: self.stopped.unwrap_or(StopReason::Limit),
            pruned_after_round: self.pruned_after_round,
            allocations: self.allocations,
            convergence: self.convergence,
        }
    }

    /// The most perturbations of `width` grasps each that the evaluation
    /// budget still allows, rounded up: a round is cut short there, so the
    /// budget is overshot by less than one perturbation's evaluations
    /// however long the rounds have grown.
    fn budget_perturbations(&self, width: usize) -> u64 {
        let Some(budget) = self.policy.budget() else {
            return u64::MAX;
        };
        let allowed = budget * (self.limit * self.grasps as u64) as f64;
        let left = (allowed - self.committed_evaluations() as f64).max(0.0);
        ((left / width.max(1) as f64).ceil() as u64).max(1)
    }

    /// Recomputes the bounds of every grasp evaluated since they were last computed.
    fn refresh_bounds(&mut self) {
        self.refresh_lower_bounds();
        for i in 0..self.grasps {
            if self.stale[i] {
                let (s, n) = (self.stats.successes[i], self.stats.evaluations[i]);
                self.upper_bound[i] = 100.0 * kl_upper(s, n, self.beta);
                self.stale[i] = false;
            }
        }
    }

    /// Recomputes the lower bounds only (the upper ones stay marked stale).
    fn refresh_lower_bounds(&mut self) {
        for i in 0..self.grasps {
            if self.stale[i] && !self.lower_fresh[i] {
                let (s, n) = (self.stats.successes[i], self.stats.evaluations[i]);
                self.lower_bound[i] = 100.0 * kl_lower(s, n, self.beta);
                self.lower_fresh[i] = true;
            }
        }
    }

    /// Lower bound of grasp `i` (fresh after `refresh_bounds`).
    fn lower(&self, i: usize) -> f64 {
        self.lower_bound[i]
    }

    /// Upper bound of grasp `i` (fresh after `refresh_bounds`, or after
    /// `upper_exceeds(i, _)` answered `false`: pruning refreshes only the
    /// lower bounds).
    fn upper(&self, i: usize) -> f64 {
        self.upper_bound[i]
    }

    /// Whether grasp `i`'s upper bound exceeds `floor`, computing (and
    /// keeping) the bound only when [`bounds::upper_exceeds`] cannot tell:
    /// the same answer as `upper(i) > floor` after `refresh_bounds`, so the
    /// decisions are too. The pruning policy's tests ask this of every
    /// survivor each round, and most are far from the floor.
    fn upper_exceeds(&mut self, i: usize, floor: f64) -> bool {
        if self.stale[i] {
            let (s, n) = (self.stats.successes[i], self.stats.evaluations[i]);
            if bounds::upper_exceeds(s, n, self.beta, floor) {
                return true;
            }
            self.upper_bound[i] = 100.0 * kl_upper(s, n, self.beta);
            self.stale[i] = false;
        }
        self.upper_bound[i] > floor
    }

    /// The highest `Q` among `candidates` (lowest index on ties).
    fn empirical_best(&self, candidates: impl Iterator<Item = usize>) -> (usize, f64) {
        let mut best = (0, f64::NEG_INFINITY);
        for i in candidates {
            let q = self.stats.q(i);
            if q > best.1 {
                best = (i, q);
            }
        }
        (best.0, best.1.max(0.0))
    }

    /// `prune`'s `(g*, Q*)`: the empirical best among the survivors.
    fn survivors_best_scan(&self) -> (usize, f64) {
        self.empirical_best((0..self.grasps).filter(|&i| self.survivors[i]))
    }

    /// [`Allocator::survivors_best_scan`] once the grasps of `subset` have
    /// been evaluated, from its value `before` (the survivors unchanged), or
    /// `None` when only a scan can tell: the best grasp's `Q` fell. A grasp
    /// that was not evaluated kept its `Q`, at most the best's, with the best
    /// first among equals, so only the evaluated ones can take its place.
    fn survivor_best_after(&self, before: (usize, f64), subset: &[u32]) -> Option<(usize, f64)> {
        let (mut best, mut q_best) = before;
        let evaluated = || {
            subset
                .iter()
                .map(|&g| g as usize)
                .filter(|&g| self.survivors[g])
        };
        if evaluated().any(|g| g == best) {
            let q = self.stats.q(best);
            if q < q_best {
                return None;
            }
            q_best = q;
        }
        for g in evaluated() {
            let q = self.stats.q(g);
            if q > q_best || (q == q_best && g < best) {
                (best, q_best) = (g, q);
            }
        }
        Some((best, q_best))
    }

    /// The reported `(g*, Q*)` for the statistics so far.
    fn best(&self) -> (usize, f64) {
        match self.policy {
            Policy::Fixed | Policy::Lucb { .. } => self.empirical_best(0..self.grasps),
            Policy::Prune { .. } => self
                .survivor_best
                .unwrap_or_else(|| self.survivors_best_scan()),
            // Regret-minimising policies leave little-tried grasps with noisy
            // means; report the grasp that is best with confidence.
            Policy::Thompson { .. } | Policy::Ucb { .. } | Policy::Gittins { .. } => {
                let mut best = (0, f64::NEG_INFINITY, f64::NEG_INFINITY);
                for i in 0..self.grasps {
                    let (lcb, q) = (self.lower(i), self.stats.q(i));
                    if lcb > best.1 || (lcb == best.1 && q > best.2) {
                        best = (i, lcb, q);
                    }
                }
                (best.0, self.stats.q(best.0))
            }
        }
    }

    /// Whether `best`'s lower bound is within `epsilon` of the upper bound of
    /// every other grasp in `others`.
    fn separated(&mut self, best: usize, others: impl Iterator<Item = usize>) -> bool {
        let Some((epsilon, _)) = self.policy.separation() else {
            return false;
        };
        let floor = self.lower(best) + epsilon;
        for i in others.filter(|&i| i != best) {
            if self.upper_exceeds(i, floor) {
                return false;
            }
        }
        true
    }

    /// The `count` grasps with the highest `score` (lowest index on ties), ascending.
    fn top(&self, count: usize, score: impl Fn(usize) -> f64) -> Vec<u32> {
        let mut order: Vec<(f64, usize)> = (0..self.grasps).map(|i| (score(i), i)).collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut chosen: Vec<u32> = order.iter().take(count).map(|&(_, i)| i as u32).collect();
        chosen.sort_unstable();
        chosen
    }

    /// The subset for `round`, or why the run stops.
    fn decide(&mut self, round: u64) -> Result<Option<Vec<u32>>, StopReason> {
        if self.grasps == 0 {
            return Err(StopReason::NoCandidates);
        }
        if matches!(self.policy, Policy::Fixed) || round == 0 {
            return Ok(None);
        }
        // Pruning compares upper bounds with a floor, which mostly needs no
        // bound solved (`upper_exceeds`); every other policy ranks by them.
        if matches!(self.policy, Policy::Prune { .. }) {
            self.refresh_lower_bounds();
        } else {
            self.refresh_bounds();
        }
        let fixed = (self.limit * self.grasps as u64) as f64;
        if let Some(budget) = self.policy.budget()
            && self.committed_evaluations() as f64 >= budget * fixed
        {
            return Err(StopReason::Budget);
        }
        // The rounds decided with round 0, before any data (`lookahead`),
        // give every grasp its first evaluations too.
        if round <= u64::from(self.policy.lookahead()) {
            return Ok(None);
        }
        let all = 0..self.grasps;
        match self.policy {
            Policy::Fixed => Ok(None),
            Policy::Prune { .. } => {
                let survivors: Vec<usize> = all.filter(|&i| self.survivors[i]).collect();
                let floor = survivors
                    .iter()
                    .map(|&i| self.lower(i))
                    .fold(f64::NEG_INFINITY, f64::max);
                for &i in &survivors {
                    // `upper < floor`, the bound solved only where it is near the floor.
                    if !self.upper_exceeds(i, floor) && self.upper(i) < floor {
                        self.survivors[i] = false;
                        self.survivor_best = None;
                        self.pruned_after_round[i] = Some(round - 1);
                    }
                }
                let kept: Vec<u32> = survivors
                    .into_iter()
                    .filter(|&i| self.survivors[i])
                    .map(|i| i as u32)
                    .collect();
                let (best, _) = self.best();
                if kept.len() == 1 {
                    Err(StopReason::SingleSurvivor)
                } else if self.separated(best, kept.iter().map(|&i| i as usize)) {
                    Err(StopReason::Separated)
                } else {
                    Ok(Some(kept))
                }
            }
            Policy::Lucb { arms, .. } => {
                let (best, _) = self.best();
                if self.separated(best, all) {
                    return Err(StopReason::Separated);
                }
                let mut chosen = self.top(arms as usize - 1, |i| {
                    if i == best {
                        f64::NEG_INFINITY
                    } else {
                        self.upper(i)
                    }
                });
                chosen.push(best as u32);
                chosen.sort_unstable();
                chosen.dedup();
                Ok(Some(chosen))
            }
            Policy::Thompson { arms, .. }
            | Policy::Ucb { arms, .. }
            | Policy::Gittins { arms, .. } => {
                let (best, _) = self.best();
                if self.separated(best, all) {
                    return Err(StopReason::Separated);
                }
                let arms = arms as usize;
                let s = &self.stats;
                let chosen = match self.policy {
                    Policy::Thompson { .. } => {
                        let mut rng = allocation_rng(self.seed, round);
                        let draws: Vec<f64> = (0..self.grasps)
                            .map(|i| {
                                let (a, b) = (
                                    s.successes[i] as f64 + 1.0,
                                    (s.evaluations[i] - s.successes[i]) as f64 + 1.0,
                                );
                                Beta::new(a, b).map_or(0.5, |d| d.sample(&mut rng))
                            })
                            .collect();
                        self.top(arms, |i| draws[i])
                    }
                    Policy::Ucb { .. } => {
                        let level = (self.evaluations.max(1) as f64).ln();
                        self.top(arms, |i| kl_upper(s.successes[i], s.evaluations[i], level))
                    }
                    _ => {
                        let table = self.gittins.clone();
                        self.top(arms, |i| {
                            table.as_ref().map_or(0.0, |t| {
                                t.index(s.successes[i], s.evaluations[i] - s.successes[i])
                            })
                        })
                    }
                };
                Ok(Some(chosen))
            }
        }
    }

    /// The `--stop` rule on the reported best, as `StopRule::should_stop`
    /// applies it to a fixed run (identical when every grasp is evaluated).
    fn stop_rule_fires(&self) -> bool {
        let n = self.next_k as usize;
        match self.stop_rule {
            StopRule::Fixed => false,
            StopRule::MovingWindow {
                window,
                tolerance,
                min_perturbations,
            } => crate::stopping::window_is_settled(
                &self.convergence.q_star,
                n,
                window,
                tolerance,
                min_perturbations,
            ),
            StopRule::Confidence {
                half_width,
                min_perturbations,
            } => {
                let (best, q) = self.best();
                let ci = wilson_interval(q / 100.0, self.stats.evaluations[best] as f64);
                crate::stopping::interval_is_narrow(n, q, ci, half_width, min_perturbations)
            }
        }
    }
}

#[cfg(test)]
mod tests;
