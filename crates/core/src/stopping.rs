//! Stopping rules: when a run may stop sampling perturbations.
//!
//! A rule looks only at the folded statistics (in `k` order), so a run that
//! stops early gives the same result however its evaluations were scheduled.

use crate::quality::QualityAccumulator;

/// When to stop drawing perturbations.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "rule", rename_all = "snake_case")]
pub enum StopRule {
    /// Always evaluate all `N` perturbations.
    #[default]
    Fixed,
    /// The paper's heuristic: stop once `Q*` has stayed within `tolerance`
    /// (relative, e.g. 0.05) of its current value over the last `window`
    /// perturbations, after at least `min_perturbations`.
    MovingWindow {
        window: usize,
        tolerance: f64,
        min_perturbations: usize,
    },
    /// Stop once the 95% interval of `Q*` is narrower than `half_width`
    /// percentage points on each side, after at least `min_perturbations`.
    Confidence {
        half_width: f64,
        min_perturbations: usize,
    },
}

impl StopRule {
    /// The paper's moving-window rule with its suggested constants
    /// (5% over 20 perturbations, at least 20).
    pub fn moving_window() -> StopRule {
        StopRule::MovingWindow {
            window: 20,
            tolerance: 0.05,
            min_perturbations: 20,
        }
    }

    /// Whether sampling may stop after the perturbations folded into `acc`.
    pub fn should_stop(&self, acc: &QualityAccumulator) -> bool {
        let n = acc.evaluations() as usize;
        match *self {
            StopRule::Fixed => false,
            StopRule::MovingWindow {
                window,
                tolerance,
                min_perturbations,
            } => {
                let curve = &acc.convergence().q_star;
                if n < min_perturbations.max(window + 1) {
                    return false;
                }
                let now = curve[n - 1];
                curve[n - 1 - window..n]
                    .iter()
                    .all(|q| (q - now).abs() <= tolerance * now)
            }
            StopRule::Confidence {
                half_width,
                min_perturbations,
            } => {
                if n < min_perturbations.max(1) {
                    return false;
                }
                let (best, q) = acc.best();
                let (lo, hi) = acc.grasp(best).ci95;
                q - lo <= half_width && hi - q <= half_width
            }
        }
    }

    /// Checks the rule's constants.
    pub fn validate(&self) -> Result<(), String> {
        match *self {
            StopRule::Fixed => Ok(()),
            StopRule::MovingWindow {
                window, tolerance, ..
            } => {
                if window == 0 || !(tolerance.is_finite() && tolerance >= 0.0) {
                    Err(format!(
                        "moving-window rule needs window >= 1 and a tolerance >= 0 (got {window}, {tolerance})"
                    ))
                } else {
                    Ok(())
                }
            }
            StopRule::Confidence { half_width, .. } => {
                if half_width.is_finite() && half_width > 0.0 {
                    Ok(())
                } else {
                    Err(format!(
                        "confidence rule needs a half-width > 0 percentage points (got {half_width})"
                    ))
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mechanics::{Outcome, Verdict};
    use crate::quality::Weighting;

    fn run(rule: StopRule, bits: impl Iterator<Item = bool>) -> Option<u64> {
        let mut acc = QualityAccumulator::new(1, Weighting::Uniform);
        for b in bits {
            let v = if b {
                Verdict::ForceClosure
            } else {
                Verdict::Slips
            };
            acc.add(&[Outcome::failed(v)], 0.0);
            if rule.should_stop(&acc) {
                return Some(acc.evaluations());
            }
        }
        None
    }

    #[test]
    fn fixed_never_stops() {
        assert_eq!(run(StopRule::Fixed, std::iter::repeat_n(true, 500)), None);
    }

    #[test]
    fn moving_window_stops_once_q_star_settles() {
        // Always successful: Q* = 100 from the start; stops at the first allowed n.
        assert_eq!(
            run(StopRule::moving_window(), std::iter::repeat_n(true, 100)),
            Some(21)
        );
        // Alternating successes: Q* hovers near 50 and settles after a while.
        let n = run(StopRule::moving_window(), (0..500).map(|i| i % 2 == 0)).unwrap();
        assert!((21..=100).contains(&n), "{n}");
    }

    #[test]
    fn confidence_rule_waits_for_a_narrow_interval() {
        let rule = StopRule::Confidence {
            half_width: 10.0,
            min_perturbations: 1,
        };
        let n = run(rule, (0..1000).map(|i| i % 2 == 0)).unwrap();
        // Half-width ~ 1.96 * sqrt(0.25 / n) * 100 <= 10 needs n ~ 96.
        assert!((90..=100).contains(&n), "{n}");
    }
}
