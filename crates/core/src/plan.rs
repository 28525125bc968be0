//! The planner as a fold: evaluate perturbation `k` for `k = 0, 1, ...` (in
//! any order, on any number of threads), then aggregate the evaluations in
//! `k` order. The result is bit-identical however the evaluations ran.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Mutex, MutexGuard};

use rayon::prelude::*;

use crate::geometry::{self, Point};
use crate::mechanics::part::{Part, ShapeValidity};
use crate::mechanics::{Outcome, Scratch, Verdict, evaluate_shape};
use crate::model::{InvalidShapes, MAX_DRAW_ATTEMPTS, ObjectModel};
use crate::quality::{Convergence, GraspQuality, QualityAccumulator};
use crate::uncertainty::{Perturbation, perturb_attempt, perturb_attempt_unless};

/// The evaluation of every candidate on one perturbed shape.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct ShapeEvaluation {
    /// Perturbation index `k`.
    pub k: u64,
    pub validity: ShapeValidity,
    pub log_density: f64,
    /// Draws of `k` discarded before this one (`--invalid-shapes resample`).
    #[serde(default)]
    pub redraws: u32,
    /// One outcome per candidate, in candidate order.
    pub outcomes: Vec<Outcome>,
}

/// Outlines with more vertices than this abandon a redrawn perturbation as
/// soon as its vertices drawn so far tangle (see [`ObjectModel::perturbation`]).
const ABANDON_DRAWS_FROM_VERTICES: usize = 64;

/// Whether `vertices` (in the nominal order) form a simple counter-clockwise polygon.
pub fn shape_validity(vertices: &[Point]) -> ShapeValidity {
    if geometry::is_self_intersecting(vertices) {
        ShapeValidity::SelfIntersecting
    } else if geometry::signed_area(vertices) <= 0.0 {
        ShapeValidity::Inverted
    } else {
        ShapeValidity::Simple
    }
}

/// Evaluates `candidates` (all of `model`'s, or a subset) on `perturbation`,
/// whose validity is `validity`: one outcome per candidate, in their order.
pub(crate) fn evaluate_candidates(
    model: &ObjectModel,
    candidates: &crate::candidates::CandidateSet,
    perturbation: &Perturbation,
    validity: ShapeValidity,
    scratch: &mut Scratch,
) -> ShapeEvaluation {
    let mut outcomes = vec![Outcome::failed(Verdict::InvalidShape); candidates.len()];
    if validity == ShapeValidity::Simple || model.params.invalid_shapes == InvalidShapes::Evaluate {
        let part = match scratch.part.take() {
            Some(mut part) => {
                part.rebuild(&perturbation.vertices, perturbation.center_of_mass);
                part
            }
            None => Box::new(Part::new(
                perturbation.vertices.clone(),
                perturbation.center_of_mass,
            )),
        };
        evaluate_shape(candidates, &part, &model.push, scratch, &mut outcomes);
        scratch.part = Some(part);
    }
    ShapeEvaluation {
        k: perturbation.index,
        validity,
        log_density: perturbation.log_density,
        redraws: perturbation.redraws,
        outcomes,
    }
}

impl ObjectModel {
    /// Perturbation `k` of this model's nominal shape.
    ///
    /// Under [`InvalidShapes::Resample`] this is the first of attempts 0, 1,
    /// ... (at most [`MAX_DRAW_ATTEMPTS`]) that is a simple polygon, or the
    /// last attempt if none is; its `redraws` field says how many were
    /// discarded. It stays a pure function of `(seed, k)`.
    pub fn perturbation(&self, k: u64) -> Perturbation {
        self.perturbation_with_validity(k).0
    }

    /// [`shape_validity`] of `vertices`, a perturbation of the nominal
    /// outline: the same answer, its simplicity test limited to the edge
    /// pairs the perturbation moved near enough to meet
    /// ([`geometry::NearEdgePairs`]).
    pub fn validity_of(&self, vertices: &[Point]) -> ShapeValidity {
        let near = self.near_edge_pairs.get(&self.nominal);
        if near.is_self_intersecting(self.nominal.vertices(), vertices) {
            ShapeValidity::SelfIntersecting
        } else if geometry::signed_area(vertices) <= 0.0 {
            ShapeValidity::Inverted
        } else {
            ShapeValidity::Simple
        }
    }

    /// [`ObjectModel::perturbation`] `k` with its [`shape_validity`], which
    /// drawing under [`InvalidShapes::Resample`] finds anyway: handed to
    /// [`ObjectModel::evaluate_known`], the test is not made twice.
    pub fn perturbation_with_validity(&self, k: u64) -> (Perturbation, ShapeValidity) {
        let draw = |attempt| {
            perturb_attempt(
                self.nominal.vertices(),
                self.center_of_mass,
                &self.uncertainty,
                self.params.seed,
                k,
                attempt,
            )
        };
        let tested = |shape: Perturbation| {
            let validity = self.validity_of(&shape.vertices);
            (shape, validity)
        };
        if self.params.invalid_shapes != InvalidShapes::Resample {
            return tested(draw(0));
        }
        let dense = self.nominal.len() > ABANDON_DRAWS_FROM_VERTICES;
        for attempt in 0..MAX_DRAW_ATTEMPTS - 1 {
            let shape = if dense {
                // A draw that tangles early cannot be simple: stop drawing it.
                match perturb_attempt_unless(
                    self.nominal.vertices(),
                    self.center_of_mass,
                    &self.uncertainty,
                    self.params.seed,
                    k,
                    attempt,
                    |prefix| {
                        geometry::newest_edge_conflicts(
                            prefix,
                            prefix.len().saturating_sub(2),
                            geometry::LOCAL_WINDOW,
                        )
                    },
                ) {
                    Some(shape) => shape,
                    None => continue,
                }
            } else {
                draw(attempt)
            };
            if self.validity_of(&shape.vertices) == ShapeValidity::Simple {
                return (shape, ShapeValidity::Simple);
            }
        }
        // The last attempt is kept whatever it is.
        tested(draw(MAX_DRAW_ATTEMPTS - 1))
    }

    /// Evaluates every candidate on `perturbation`.
    pub fn evaluate(&self, perturbation: &Perturbation, scratch: &mut Scratch) -> ShapeEvaluation {
        self.evaluate_known(
            perturbation,
            self.validity_of(&perturbation.vertices),
            scratch,
        )
    }

    /// [`ObjectModel::evaluate`] of a perturbation whose [`shape_validity`]
    /// is already known (from [`ObjectModel::perturbation_with_validity`]).
    pub fn evaluate_known(
        &self,
        perturbation: &Perturbation,
        validity: ShapeValidity,
        scratch: &mut Scratch,
    ) -> ShapeEvaluation {
        evaluate_candidates(self, &self.candidates, perturbation, validity, scratch)
    }

    /// Samples and evaluates perturbation `k`.
    pub fn evaluate_k(&self, k: u64, scratch: &mut Scratch) -> ShapeEvaluation {
        let (perturbation, validity) = self.perturbation_with_validity(k);
        self.evaluate_known(&perturbation, validity, scratch)
    }

    /// Every candidate on the nominal shape itself (the planner that ignores uncertainty).
    pub fn evaluate_nominal(&self) -> Vec<Outcome> {
        let part = Part::new(self.nominal.vertices().to_vec(), self.center_of_mass);
        let mut outcomes = vec![Outcome::failed(Verdict::Missed); self.candidates.len()];
        evaluate_shape(
            &self.candidates,
            &part,
            &self.push,
            &mut Scratch::default(),
            &mut outcomes,
        );
        outcomes
    }
}

/// Counts of perturbed shapes by validity.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct ShapeCounts {
    pub simple: u64,
    pub self_intersecting: u64,
    pub inverted: u64,
    /// Perturbations whose first draw was not simple and was drawn again
    /// (`--invalid-shapes resample`; the counts above are of the final draws).
    #[serde(default)]
    pub redrawn: u64,
    /// Discarded draws in all.
    #[serde(default)]
    pub redraws: u64,
}

impl ShapeCounts {
    /// Counts the shape of `evaluation`: its validity and its redraws.
    pub(crate) fn count(&mut self, evaluation: &ShapeEvaluation) {
        match evaluation.validity {
            ShapeValidity::Simple => self.simple += 1,
            ShapeValidity::SelfIntersecting => self.self_intersecting += 1,
            ShapeValidity::Inverted => self.inverted += 1,
        }
        if evaluation.redraws > 0 {
            self.redrawn += 1;
            self.redraws += u64::from(evaluation.redraws);
        }
    }

    /// Perturbations counted.
    pub fn total(&self) -> u64 {
        self.simple + self.self_intersecting + self.inverted
    }

    /// The fraction of perturbations whose first draw was not simple: the
    /// redraw rate under `resample`, the invalid fraction otherwise.
    pub fn invalid_first_draw_fraction(&self) -> f64 {
        let bad = self.redrawn.max(self.self_intersecting + self.inverted);
        bad as f64 / self.total().max(1) as f64
    }
}

/// The paper's section V-B comparison with a planner that ignores uncertainty.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct NominalComparison {
    /// Candidates predicted to reach force closure on the nominal shape.
    pub force_closure: Vec<usize>,
    /// How many of them are also best under uncertainty (`Q = Q*`).
    pub also_best: usize,
    /// `also_best` as a fraction of `force_closure` (0 when there are none).
    pub fraction_best: f64,
    /// Their mean `Q` divided by `Q*` (`None` when there are none or `Q* = 0`).
    pub mean_q_relative: Option<f64>,
}

/// The result of a planning run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct PlanReport {
    /// Perturbations folded into the result.
    pub perturbations: u64,
    /// Whether the stop rule ended the run before `N`.
    pub stopped_early: bool,
    /// Every grasp's quality, in candidate order.
    pub grasps: Vec<GraspQuality>,
    /// `g*` (`None` when there are no candidates).
    pub best: Option<usize>,
    /// `Q*` in percent.
    pub q_star: f64,
    /// `Q*(n)` and `g*(n)` for every prefix.
    pub convergence: Convergence,
    /// The nominal-planner comparison.
    pub nominal: NominalComparison,
    /// Perturbed shapes by validity.
    pub shapes: ShapeCounts,
    /// For each candidate, how often each verdict occurred (indexed by verdict code).
    pub verdict_counts: Vec<[u32; Verdict::ALL.len()]>,
    /// What an adaptive policy evaluated (absent for `fixed`, whose grasps
    /// all saw every perturbation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub allocation: Option<crate::allocation::AllocationSummary>,
}

impl PlanReport {
    /// Candidate indices ranked by `Q` (descending; lower index first on ties).
    pub fn ranking(&self) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.grasps.len()).collect();
        order.sort_by(|&a, &b| {
            self.grasps[b]
                .q
                .total_cmp(&self.grasps[a].q)
                .then(a.cmp(&b))
        });
        order
    }

    /// The most frequent failure of candidate `i`, if it ever failed.
    pub fn main_failure(&self, i: usize) -> Option<Verdict> {
        let counts = &self.verdict_counts[i];
        (1..counts.len())
            .filter(|&c| counts[c] > 0)
            .max_by_key(|&c| (counts[c], std::cmp::Reverse(c)))
            .and_then(|c| Verdict::from_code(c as u8))
    }
}

/// The aggregation fold: feed evaluations in `k` order, then [`Aggregator::finish`].
#[derive(Debug, Clone)]
pub struct Aggregator {
    quality: QualityAccumulator,
    stop_rule: crate::stopping::StopRule,
    limit: u64,
    shapes: ShapeCounts,
    verdict_counts: Vec<[u32; Verdict::ALL.len()]>,
    stopped: bool,
}

impl Aggregator {
    /// A fold for `model`'s candidates, weighting and stop rule.
    pub fn new(model: &ObjectModel) -> Aggregator {
        let grasps = model.candidates.len();
        Aggregator {
            quality: QualityAccumulator::new(grasps, model.params.weighting),
            stop_rule: model.params.stop_rule,
            limit: model.params.perturbations as u64,
            shapes: ShapeCounts::default(),
            verdict_counts: vec![[0; Verdict::ALL.len()]; grasps],
            stopped: false,
        }
    }

    /// The next `k` the fold expects.
    pub fn next_k(&self) -> u64 {
        self.quality.evaluations()
    }

    /// Whether the fold is complete (all `N` folded, or the stop rule fired).
    pub fn is_done(&self) -> bool {
        self.stopped || self.next_k() >= self.limit
    }

    /// Whether the stop rule ended the fold early.
    pub fn stopped_early(&self) -> bool {
        self.stopped
    }

    /// The statistics so far.
    pub fn quality(&self) -> &QualityAccumulator {
        &self.quality
    }

    /// Folds the evaluation of perturbation `next_k()`. Evaluations for other
    /// `k`, or after the fold is done, are ignored and `false` is returned.
    pub fn add(&mut self, evaluation: &ShapeEvaluation) -> bool {
        if self.is_done()
            || evaluation.k != self.next_k()
            || evaluation.outcomes.len() != self.verdict_counts.len()
        {
            return false;
        }
        self.shapes.count(evaluation);
        for (counts, outcome) in self.verdict_counts.iter_mut().zip(&evaluation.outcomes) {
            counts[outcome.verdict.code() as usize] += 1;
        }
        self.quality
            .add(&evaluation.outcomes, evaluation.log_density);
        if self.next_k() < self.limit && self.stop_rule.should_stop(&self.quality) {
            self.stopped = true;
        }
        true
    }

    /// The report, with the nominal-shape outcomes for the section V-B comparison.
    pub fn finish(self, nominal: &[Outcome]) -> PlanReport {
        let grasps = self.quality.grasps();
        let (best, q_star) = if grasps.is_empty() {
            (None, 0.0)
        } else {
            let (b, q) = self.quality.best();
            (Some(b), q)
        };
        let nominal = nominal_comparison(nominal, &grasps, q_star);
        PlanReport {
            perturbations: self.quality.evaluations(),
            stopped_early: self.stopped,
            grasps,
            best,
            q_star,
            convergence: self.quality.convergence().clone(),
            nominal,
            shapes: self.shapes,
            verdict_counts: self.verdict_counts,
            allocation: None,
        }
    }
}

/// The section V-B comparison of the grasps that reach force closure on the
/// nominal shape (`nominal`) with the qualities under uncertainty.
pub(crate) fn nominal_comparison(
    nominal: &[Outcome],
    grasps: &[GraspQuality],
    q_star: f64,
) -> NominalComparison {
    let force_closure: Vec<usize> = nominal
        .iter()
        .enumerate()
        .filter(|(_, o)| o.verdict.is_success())
        .map(|(i, _)| i)
        .collect();
    let also_best = force_closure
        .iter()
        .filter(|&&i| grasps[i].q == q_star)
        .count();
    let mean_q =
        force_closure.iter().map(|&i| grasps[i].q).sum::<f64>() / force_closure.len().max(1) as f64;
    NominalComparison {
        fraction_best: if force_closure.is_empty() {
            0.0
        } else {
            also_best as f64 / force_closure.len() as f64
        },
        mean_q_relative: (!force_closure.is_empty() && q_star > 0.0).then(|| mean_q / q_star),
        also_best,
        force_closure,
    }
}

/// Runs `f` with this thread's evaluation scratch space. One per thread for
/// the thread's life: rayon's `map_init` made a new one for every job it
/// split off, and growing fresh buffers cost a 2-thread run about a sixth
/// more CPU per evaluation than a 1-thread run.
fn with_scratch<T>(f: impl FnOnce(&mut Scratch) -> T) -> T {
    thread_local! {
        static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
    }
    SCRATCH.with(|scratch| match scratch.try_borrow_mut() {
        Ok(mut scratch) => f(&mut scratch),
        // Only if `f` itself reached here again on this thread (it does not).
        Err(_) => f(&mut Scratch::default()),
    })
}

/// Runs the whole planner on `model` using the current rayon thread pool.
///
/// ```
/// use pushgrasp_core::{plan, ObjectModel, PlanParams, Point};
/// let rect = [Point::new(0.0, 0.0), Point::new(300.0, 0.0), Point::new(300.0, 120.0), Point::new(0.0, 120.0)];
/// let params = PlanParams { perturbations: 20, ..PlanParams::default() };
/// let report = plan(&ObjectModel::build(&rect, None, params).unwrap());
/// assert_eq!(report.perturbations, 20);
/// assert!(report.q_star > 50.0); // a rectangle is easy to grasp
/// ```
pub fn plan(model: &ObjectModel) -> PlanReport {
    if !model.params.policy.is_fixed() {
        return plan_adaptive(model);
    }
    let fold = OrderedFold::new(Aggregator::new(model));
    // The nominal evaluation runs beside the perturbations rather than after
    // them, so that it does not leave a core idle at the end.
    let (nominal, ()) = rayon::join(
        || model.evaluate_nominal(),
        || {
            // One evaluation loop per thread, each taking the next `k` of one
            // shared counter, so that the evaluations run close to `k` order,
            // and each folding whatever prefix of them is ready when it finds
            // the fold free. No core waits for a batch's slowest evaluation or
            // for the fold of a last batch: the fold follows a perturbation or
            // two behind, and after a stop rule fires at most one evaluation
            // per thread was made for nothing.
            rayon::scope(|scope| {
                for _ in 0..rayon::current_num_threads() {
                    scope.spawn(|_| {
                        while let Some(k) = fold.claim() {
                            let evaluation = with_scratch(|scratch| model.evaluate_k(k, scratch));
                            fold.offer(evaluation);
                        }
                    });
                }
            });
        },
    );
    fold.into_aggregator().finish(&nominal)
}

/// An [`Aggregator`] fed from several threads: evaluations arrive in any order
/// and are folded in `k` order, by whichever thread finds the fold free.
struct OrderedFold {
    /// The next `k` to hand out.
    next: AtomicU64,
    limit: u64,
    /// Set once the fold is done (all folded, or the stop rule fired).
    done: AtomicBool,
    /// Evaluations that arrived before every smaller `k`.
    waiting: Mutex<BTreeMap<u64, ShapeEvaluation>>,
    aggregator: Mutex<Aggregator>,
}

impl OrderedFold {
    fn new(aggregator: Aggregator) -> OrderedFold {
        OrderedFold {
            next: AtomicU64::new(aggregator.next_k()),
            limit: aggregator.limit,
            done: AtomicBool::new(aggregator.is_done()),
            waiting: Default::default(),
            aggregator: Mutex::new(aggregator),
        }
    }

    /// The next perturbation to evaluate, or `None` when there is none left
    /// or the fold is done.
    fn claim(&self) -> Option<u64> {
        if self.done.load(Ordering::Acquire) {
            return None;
        }
        let k = self.next.fetch_add(1, Ordering::Relaxed);
        (k < self.limit).then_some(k)
    }

    /// Hands in the evaluation of a claimed `k`, and folds what is ready
    /// unless another thread is folding (that thread then folds it, or the
    /// next offer does, or [`OrderedFold::into_aggregator`]).
    fn offer(&self, evaluation: ShapeEvaluation) {
        lock(&self.waiting).insert(evaluation.k, evaluation);
        // Only one thread folds; another's offer finds its result in `waiting`.
        let Ok(mut aggregator) = self.aggregator.try_lock() else {
            return;
        };
        Self::fold_ready(&mut aggregator, &self.waiting);
        if aggregator.is_done() {
            self.done.store(true, Ordering::Release);
        }
    }

    fn fold_ready(aggregator: &mut Aggregator, waiting: &Mutex<BTreeMap<u64, ShapeEvaluation>>) {
        while !aggregator.is_done() {
            let Some(evaluation) = lock(waiting).remove(&aggregator.next_k()) else {
                break;
            };
            aggregator.add(&evaluation);
        }
    }

    /// The aggregator, with every evaluation handed in folded (those past a
    /// stop are ignored).
    fn into_aggregator(self) -> Aggregator {
        let mut aggregator = self
            .aggregator
            .into_inner()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        Self::fold_ready(&mut aggregator, &self.waiting);
        aggregator
    }
}

/// A lock on `mutex`, also after a panic elsewhere (which rayon re-raises).
fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// [`plan`] under an adaptive policy: each round's subset is evaluated in
/// parallel, then folded in `k` order before the next round is decided.
fn plan_adaptive(model: &ObjectModel) -> PlanReport {
    use crate::allocation::{AdaptiveAggregator, GraspSubset};
    let (nominal, fold) = rayon::join(
        || model.evaluate_nominal(),
        || {
            // The policy was validated with the parameters.
            let mut fold = AdaptiveAggregator::new(model).ok()?;
            while let Some(allocation) = fold.allocation().cloned() {
                let subset = allocation
                    .grasps
                    .as_ref()
                    .map(|g| GraspSubset::new(model, g));
                let start = fold.next_k();
                let evaluations: Vec<ShapeEvaluation> = (start..allocation.k_end)
                    .into_par_iter()
                    .map(|k| {
                        with_scratch(|scratch| match &subset {
                            None => model.evaluate_k(k, scratch),
                            Some(s) => {
                                let (perturbation, validity) = model.perturbation_with_validity(k);
                                s.evaluate_known(model, &perturbation, validity, scratch)
                            }
                        })
                    })
                    .collect();
                for evaluation in &evaluations {
                    if fold.is_done() || fold.add(evaluation).is_err() {
                        break;
                    }
                }
            }
            Some(fold)
        },
    );
    match fold {
        Some(fold) => fold.finish(&nominal),
        None => Aggregator::new(model).finish(&nominal),
    }
}
