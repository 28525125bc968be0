//! The allocation fold of a live run: what the aggregate stage folds when the
//! run's policy is adaptive, and what a worker evaluates for a lease that
//! carries a grasp subset.
//!
//! [`AdaptiveAggregator`] is [`Aggregator`](crate::plan::Aggregator)'s
//! counterpart for an adaptive [`Policy`]: it folds evaluations of the
//! allocated subsets in `k` order, decides each round's subset when the fold
//! reaches the round's first index, and ends in the same [`PlanReport`]
//! (with an [`AllocationSummary`]). [`GraspSubset`] evaluates only the
//! grasps of a subset, grouped by direction and aligned edge as the full
//! evaluation is, with the same verdicts.

use crate::candidates::CandidateSet;
use crate::mechanics::part::ShapeValidity;
use crate::mechanics::{Outcome, Scratch, Verdict};
use crate::model::ObjectModel;
use crate::plan::{
    PlanReport, ShapeCounts, ShapeEvaluation, evaluate_candidates, nominal_comparison,
};
use crate::uncertainty::Perturbation;

use super::{Allocation, AllocationError, Allocator, Policy, StopReason};

/// What an adaptive run's report says about its allocation.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct AllocationSummary {
    /// The policy, in its canonical text form.
    pub policy: String,
    /// Grasp-perturbation evaluations used.
    pub evaluations: u64,
    /// Evaluations `fixed` would use for the same `N`: `N |G|`.
    pub fixed_evaluations: u64,
    /// Why the run ended.
    pub stop: StopReason,
    /// Rounds decided.
    pub rounds: u64,
    /// For `prune`: the round after which each grasp was dropped (`None`: kept).
    pub pruned_after_round: Vec<Option<u64>>,
}

/// The fold of an adaptive run: ask [`AdaptiveAggregator::allocation`] for
/// the subset of perturbation [`AdaptiveAggregator::next_k`], feed its
/// evaluation (outcomes in the subset's order) with
/// [`AdaptiveAggregator::add`], and [`AdaptiveAggregator::finish`] once done.
#[derive(Debug, Clone)]
pub struct AdaptiveAggregator {
    allocator: Allocator,
    grasps: usize,
    shapes: ShapeCounts,
    verdict_counts: Vec<[u32; Verdict::ALL.len()]>,
    flags: Vec<bool>,
}

impl AdaptiveAggregator {
    /// The fold for `model` under its own policy, `N`, seed and stop rule.
    pub fn new(model: &ObjectModel) -> Result<AdaptiveAggregator, AllocationError> {
        AdaptiveAggregator::with_policy(model, model.params.policy)
    }

    /// The fold for `model` under `policy`.
    pub fn with_policy(
        model: &ObjectModel,
        policy: Policy,
    ) -> Result<AdaptiveAggregator, AllocationError> {
        let grasps = model.candidates.len();
        let allocator = Allocator::new(
            policy,
            grasps,
            model.params.perturbations as u64,
            model.params.seed,
            model.params.stop_rule,
        )?;
        Ok(AdaptiveAggregator {
            allocator,
            grasps,
            shapes: ShapeCounts::default(),
            verdict_counts: vec![[0; Verdict::ALL.len()]; grasps],
            flags: Vec::with_capacity(grasps),
        })
    }

    /// The next perturbation index the fold expects.
    pub fn next_k(&self) -> u64 {
        self.allocator.next_k()
    }

    /// Whether the run is over.
    pub fn is_done(&self) -> bool {
        self.allocator.is_done()
    }

    /// `N`: the most perturbations the run may use.
    pub fn limit(&self) -> u64 {
        self.allocator.limit()
    }

    /// The decision covering [`AdaptiveAggregator::next_k`], made now if the
    /// previous round is used up; `None` once the run is over.
    pub fn allocation(&mut self) -> Option<&Allocation> {
        self.allocator.allocation()
    }

    /// Every decision so far.
    pub fn allocations(&self) -> &[Allocation] {
        self.allocator.allocations()
    }

    /// The reported `g*` and `Q*` so far.
    pub fn best(&self) -> (Option<usize>, f64) {
        let (best, q) = self.allocator.current_best();
        ((self.grasps > 0).then_some(best), q)
    }

    /// Evaluations folded so far.
    pub fn evaluations(&self) -> u64 {
        self.allocator.evaluations()
    }

    /// Folds the evaluation of perturbation `next_k()`: one outcome per grasp
    /// of its allocation, in the allocation's (ascending) order.
    pub fn add(&mut self, evaluation: &ShapeEvaluation) -> Result<(), AllocationError> {
        let k = self.next_k();
        if evaluation.k != k {
            return Err(AllocationError::OutOfOrder {
                expected: k,
                got: evaluation.k,
            });
        }
        let allocation = self.allocator.allocation().ok_or(AllocationError::Done)?;
        let expected = allocation.len(self.grasps);
        if evaluation.outcomes.len() != expected {
            return Err(AllocationError::WrongCount {
                k,
                expected,
                got: evaluation.outcomes.len(),
            });
        }
        // Counted while the allocation is borrowed, before the allocator
        // moves on: `Allocator::add` checks no more than the two tests above.
        let mut count = |g: usize, o: &Outcome| {
            self.verdict_counts[g][o.verdict.code() as usize] += 1;
        };
        match &allocation.grasps {
            None => evaluation
                .outcomes
                .iter()
                .enumerate()
                .for_each(|(g, o)| count(g, o)),
            Some(subset) => subset
                .iter()
                .zip(&evaluation.outcomes)
                .for_each(|(&g, o)| count(g as usize, o)),
        }
        self.flags.clear();
        self.flags
            .extend(evaluation.outcomes.iter().map(|o| o.verdict.is_success()));
        self.allocator.add(&self.flags)?;
        self.shapes.count(evaluation);
        Ok(())
    }

    /// The report, with the nominal-shape outcomes for the section V-B comparison.
    pub fn finish(self, nominal: &[Outcome]) -> PlanReport {
        let report = self.allocator.finish();
        let stopped_early = !matches!(report.stop, StopReason::Limit);
        let nominal = nominal_comparison(nominal, &report.grasps, report.q_star);
        PlanReport {
            perturbations: report.perturbations,
            stopped_early,
            best: report.best,
            q_star: report.q_star,
            convergence: report.convergence,
            nominal,
            shapes: self.shapes,
            verdict_counts: self.verdict_counts,
            allocation: Some(AllocationSummary {
                policy: report.policy,
                evaluations: report.evaluations,
                fixed_evaluations: report.fixed_evaluations,
                stop: report.stop,
                rounds: report.allocations.len() as u64,
                pruned_after_round: report.pruned_after_round,
            }),
            grasps: report.grasps,
        }
    }
}

/// A grasp subset prepared for evaluation: its own candidate set, so the
/// grouping by approach direction and aligned edge covers only the subset.
#[derive(Debug, Clone)]
pub struct GraspSubset {
    indices: Vec<u32>,
    candidates: CandidateSet,
}

impl GraspSubset {
    /// The candidates of `model` with indices `indices` (ascending; indices
    /// beyond the candidate set are left out).
    pub fn new(model: &ObjectModel, indices: &[u32]) -> GraspSubset {
        let all = model.candidates.grasps();
        let indices: Vec<u32> = indices
            .iter()
            .copied()
            .filter(|&g| (g as usize) < all.len())
            .collect();
        let grasps = indices.iter().map(|&g| all[g as usize]).collect();
        GraspSubset {
            candidates: CandidateSet::from_parts(
                grasps,
                model.candidates.contact_points(),
                model.candidates.occluded(),
            ),
            indices,
        }
    }

    /// The candidate indices, ascending.
    pub fn indices(&self) -> &[u32] {
        &self.indices
    }

    /// Evaluates the subset on `perturbation`: one outcome per subset grasp,
    /// in the subset's order, each the verdict the full evaluation gives it.
    pub fn evaluate(
        &self,
        model: &ObjectModel,
        perturbation: &Perturbation,
        scratch: &mut Scratch,
    ) -> ShapeEvaluation {
        let validity = crate::plan::shape_validity(&perturbation.vertices);
        self.evaluate_known(model, perturbation, validity, scratch)
    }

    /// [`GraspSubset::evaluate`] of a perturbation whose validity is already
    /// known (from [`ObjectModel::perturbation_with_validity`]).
    pub fn evaluate_known(
        &self,
        model: &ObjectModel,
        perturbation: &Perturbation,
        validity: ShapeValidity,
        scratch: &mut Scratch,
    ) -> ShapeEvaluation {
        evaluate_candidates(model, &self.candidates, perturbation, validity, scratch)
    }
}
