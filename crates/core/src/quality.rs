//! Grasp quality: success counts per grasp folded over perturbations in `k`
//! order, `Q` with a confidence interval, `g*`, `Q*` and the convergence curve.
//!
//! `Q(g)` is a percentage: the estimated probability (under the shape model)
//! that grasp `g` gives a zero-slip push followed by force closure. Because
//! both mechanics conditions are conservative, it is a lower bound on the
//! probability of force closure.

use crate::mechanics::Outcome;

/// How perturbations are weighted in `Q`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(rename_all = "snake_case")]
pub enum Weighting {
    /// Plain Monte Carlo mean: each perturbation counts once. Unbiased for the
    /// stated shape model (the default).
    #[default]
    Uniform,
    /// The paper's literal reading: each perturbation weighted by its density.
    /// Computed in log space; the interval uses Kish's effective sample size.
    Density,
}

/// `z` for a two-sided 95% interval.
const Z95: f64 = 1.959_963_984_540_054;

/// Wilson score interval for `p_hat` with (effective) sample size `n`, in percent.
///
/// ```
/// let (lo, hi) = pushgrasp_core::quality::wilson_interval(0.5, 100.0);
/// assert!((lo - 40.38).abs() < 0.01 && (hi - 59.62).abs() < 0.01);
/// ```
pub fn wilson_interval(p_hat: f64, n: f64) -> (f64, f64) {
    if n.is_nan() || n <= 0.0 {
        return (0.0, 100.0);
    }
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p_hat + z2 / (2.0 * n)) / denom;
    let half = Z95 * (p_hat * (1.0 - p_hat) / n + z2 / (4.0 * n * n)).sqrt() / denom;
    // At p_hat = 0 or 1 one bound is exactly 0 or 1; avoid rounding just inside it.
    let lo = if p_hat <= 0.0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if p_hat >= 1.0 {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    (100.0 * lo, 100.0 * hi)
}

/// The quality of one grasp after `n` perturbations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct GraspQuality {
    pub index: usize,
    /// Perturbations on which the grasp succeeded.
    pub successes: u64,
    /// Perturbations it was evaluated on.
    pub evaluations: u64,
    /// Quality in percent (0..=100).
    pub q: f64,
    /// 95% confidence interval of `q`, in percent.
    pub ci95: (f64, f64),
}

/// `Q*(n)` and `g*(n)` for every prefix of the perturbations.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct Convergence {
    /// `q_star[n - 1]` is `Q*` after the first `n` perturbations.
    pub q_star: Vec<f64>,
    /// `best[n - 1]` is `g*` after the first `n` perturbations.
    pub best: Vec<usize>,
}

impl Convergence {
    /// The smallest `n` from which `g*` no longer changes (0 when empty).
    pub fn best_stable_from(&self) -> usize {
        match self.best.last() {
            None => 0,
            Some(last) => self
                .best
                .iter()
                .rposition(|b| b != last)
                .map_or(1, |i| i + 2),
        }
    }
}

/// Folds per-perturbation outcomes, in `k` order, into qualities.
#[derive(Debug, Clone)]
pub struct QualityAccumulator {
    weighting: Weighting,
    successes: Vec<u64>,
    evaluations: u64,
    // Density weighting, scaled by exp(-max_log) to stay finite.
    max_log: f64,
    weight_sum: f64,
    weight_square_sum: f64,
    weighted_successes: Vec<f64>,
    convergence: Convergence,
}

impl QualityAccumulator {
    /// An empty accumulator for `grasps` candidates.
    pub fn new(grasps: usize, weighting: Weighting) -> QualityAccumulator {
        QualityAccumulator {
            weighting,
            successes: vec![0; grasps],
            evaluations: 0,
            max_log: f64::NEG_INFINITY,
            weight_sum: 0.0,
            weight_square_sum: 0.0,
            weighted_successes: match weighting {
                Weighting::Uniform => Vec::new(),
                Weighting::Density => vec![0.0; grasps],
            },
            convergence: Convergence::default(),
        }
    }

    /// Adds the next perturbation (the caller keeps `k` order).
    pub fn add(&mut self, outcomes: &[Outcome], log_density: f64) {
        self.add_successes(outcomes.iter().map(|o| o.verdict.is_success()), log_density);
    }

    /// Adds the next perturbation from per-grasp success flags.
    pub fn add_successes(
        &mut self,
        successes: impl ExactSizeIterator<Item = bool>,
        log_density: f64,
    ) {
        debug_assert_eq!(successes.len(), self.successes.len());
        self.evaluations += 1;
        let weight = match self.weighting {
            Weighting::Uniform => 1.0,
            Weighting::Density => {
                if log_density > self.max_log {
                    let scale = (self.max_log - log_density).exp();
                    self.weight_sum *= scale;
                    self.weight_square_sum *= scale * scale;
                    self.weighted_successes.iter_mut().for_each(|w| *w *= scale);
                    self.max_log = log_density;
                }
                let w = (log_density - self.max_log).exp();
                self.weight_sum += w;
                self.weight_square_sum += w * w;
                w
            }
        };
        for (i, success) in successes.enumerate() {
            if success {
                self.successes[i] += 1;
                if self.weighting == Weighting::Density {
                    self.weighted_successes[i] += weight;
                }
            }
        }
        let (best, q_star) = self.best();
        self.convergence.best.push(best);
        self.convergence.q_star.push(q_star);
    }

    /// Number of perturbations folded so far.
    pub fn evaluations(&self) -> u64 {
        self.evaluations
    }

    /// The convergence curve so far.
    pub fn convergence(&self) -> &Convergence {
        &self.convergence
    }

    /// `Q` of grasp `i` in percent.
    pub fn q(&self, i: usize) -> f64 {
        if self.evaluations == 0 {
            return 0.0;
        }
        match self.weighting {
            Weighting::Uniform => 100.0 * self.successes[i] as f64 / self.evaluations as f64,
            Weighting::Density => 100.0 * self.weighted_successes[i] / self.weight_sum,
        }
    }

    /// `(g*, Q*)`: the grasp with the highest `Q` (lowest index on ties).
    pub fn best(&self) -> (usize, f64) {
        let mut best = (0, f64::NEG_INFINITY);
        for i in 0..self.successes.len() {
            let q = self.q(i);
            if q > best.1 {
                best = (i, q);
            }
        }
        (best.0, best.1.max(0.0))
    }

    /// Sample size behind the intervals (Kish's effective size for density weights).
    pub fn effective_sample_size(&self) -> f64 {
        match self.weighting {
            Weighting::Uniform => self.evaluations as f64,
            Weighting::Density if self.weight_square_sum > 0.0 => {
                self.weight_sum * self.weight_sum / self.weight_square_sum
            }
            Weighting::Density => 0.0,
        }
    }

    /// The quality of grasp `i`.
    pub fn grasp(&self, i: usize) -> GraspQuality {
        let q = self.q(i);
        GraspQuality {
            index: i,
            successes: self.successes[i],
            evaluations: self.evaluations,
            q,
            ci95: wilson_interval(q / 100.0, self.effective_sample_size()),
        }
    }

    /// Every grasp's quality, in candidate order.
    pub fn grasps(&self) -> Vec<GraspQuality> {
        (0..self.successes.len()).map(|i| self.grasp(i)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mechanics::Verdict;

    fn outcomes(bits: &[bool]) -> Vec<Outcome> {
        bits.iter()
            .map(|&b| {
                Outcome::failed(if b {
                    Verdict::ForceClosure
                } else {
                    Verdict::Slips
                })
            })
            .collect()
    }

    #[test]
    fn uniform_q_is_the_success_percentage() {
        let mut acc = QualityAccumulator::new(2, Weighting::Uniform);
        acc.add(&outcomes(&[true, false]), 0.0);
        acc.add(&outcomes(&[true, true]), 0.0);
        acc.add(&outcomes(&[false, true]), 0.0);
        acc.add(&outcomes(&[true, false]), 0.0);
        assert_eq!(acc.q(0), 75.0);
        assert_eq!(acc.q(1), 50.0);
        assert_eq!(acc.best(), (0, 75.0));
        assert_eq!(acc.convergence().best, vec![0, 0, 0, 0]);
        assert_eq!(
            acc.convergence().q_star,
            vec![100.0, 100.0, 200.0 / 3.0, 75.0]
        );
    }

    #[test]
    fn density_weights_favour_likely_shapes_and_survive_huge_logs() {
        let mut acc = QualityAccumulator::new(1, Weighting::Density);
        acc.add(&outcomes(&[true]), -1000.0);
        acc.add(&outcomes(&[false]), -1000.0 + 2f64.ln()); // twice as likely
        assert!((acc.q(0) - 100.0 / 3.0).abs() < 1e-9);
        assert!((acc.effective_sample_size() - 9.0 / 5.0).abs() < 1e-9);
    }

    #[test]
    fn ties_pick_the_lowest_index_and_stability_is_reported() {
        let mut acc = QualityAccumulator::new(3, Weighting::Uniform);
        acc.add(&outcomes(&[false, true, true]), 0.0);
        acc.add(&outcomes(&[false, false, true]), 0.0);
        acc.add(&outcomes(&[true, false, true]), 0.0);
        assert_eq!(acc.convergence().best, vec![1, 2, 2]);
        assert_eq!(acc.convergence().best_stable_from(), 2);
    }

    #[test]
    fn wilson_interval_at_the_extremes_stays_in_range() {
        let (lo, hi) = wilson_interval(1.0, 10.0);
        assert!(lo > 69.0 && hi == 100.0, "{lo} {hi}");
        let (lo, hi) = wilson_interval(0.0, 10.0);
        assert!(lo == 0.0 && hi < 31.0);
    }
}
