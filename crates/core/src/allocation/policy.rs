//! Allocation policies, their parameters and `--policy NAME[:KEY=VALUE,...]`.

use std::fmt;
use std::str::FromStr;

/// Which grasps the next round of perturbations evaluates, and when to stop.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[serde(tag = "policy", rename_all = "snake_case")]
pub enum Policy {
    /// Every grasp on every perturbation (today's planner, the baseline).
    #[default]
    Fixed,
    /// Iterative pruning (successive elimination): every surviving grasp on
    /// every round; a grasp is dropped once its upper bound falls below the
    /// best survivor's lower bound. Stops when one grasp survives or the
    /// survivors are `epsilon`-separated.
    Prune {
        /// Tolerance in Q points for stopping with several survivors.
        epsilon: f64,
        /// Probability that the bounds ever fail (the guarantee's risk).
        delta: f64,
        /// Perturbations in the first round.
        round: u32,
        /// Each round is this many times as long as the previous one
        /// (rounded up); 1 keeps every round at `round` perturbations.
        /// Absent (runs recorded before it existed): 1.
        #[serde(default = "constant_rounds")]
        growth: f64,
        /// `bounds=each`: `delta` is the risk of each bound on its own (the
        /// per-grasp confidence intervals of T-ASE-style pruning), with no
        /// union bound over grasps and rounds, so no run-wide guarantee.
        /// `false` (`bounds=joint`, the default and the only form before the
        /// parameter existed) is not serialised, so older runs replay unchanged.
        #[serde(default, skip_serializing_if = "is_false")]
        per_bound: bool,
        /// Rounds decided ahead of the fold: the decision for round `r +
        /// lookahead` is made when round `r` starts, from the counts folded
        /// through round `r - 1`, so the workers need not wait for the fold
        /// of the round they just finished. `None` (not given, and every run
        /// recorded before it existed) decides as 0, round `r` when it
        /// starts, and is neither serialised nor written in the policy's
        /// text, so those runs replay unchanged.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lookahead: Option<u32>,
    },
    /// LUCB with Chernoff (KL) bounds: each round evaluates the empirical best
    /// and the `arms - 1` other grasps with the highest upper bounds; stops
    /// once the best's lower bound is within `epsilon` of every other upper bound.
    Lucb {
        epsilon: f64,
        delta: f64,
        arms: u32,
        round: u32,
        #[serde(default = "constant_rounds")]
        growth: f64,
        /// Rounds decided ahead of the fold, as for `prune`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lookahead: Option<u32>,
    },
    /// Beta-Bernoulli Thompson sampling: each round evaluates the `arms`
    /// grasps with the largest posterior draws.
    Thompson {
        arms: u32,
        /// Stop after this fraction of the fixed run's evaluations.
        budget: f64,
        epsilon: f64,
        delta: f64,
        round: u32,
        #[serde(default = "constant_rounds")]
        growth: f64,
        /// Rounds decided ahead of the fold, as for `prune`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lookahead: Option<u32>,
    },
    /// KL-UCB: each round evaluates the `arms` grasps with the highest KL
    /// upper confidence index at level `ln t` (t: evaluations so far).
    Ucb {
        arms: u32,
        budget: f64,
        epsilon: f64,
        delta: f64,
        round: u32,
        #[serde(default = "constant_rounds")]
        growth: f64,
        /// Rounds decided ahead of the fold, as for `prune`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lookahead: Option<u32>,
    },
    /// Gittins index for Beta-Bernoulli arms with discount `gamma`: each
    /// round evaluates the `arms` grasps with the highest indices.
    Gittins {
        gamma: f64,
        arms: u32,
        budget: f64,
        epsilon: f64,
        delta: f64,
        round: u32,
        #[serde(default = "constant_rounds")]
        growth: f64,
        /// Rounds decided ahead of the fold, as for `prune`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        lookahead: Option<u32>,
    },
}

/// A `--policy` value that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("policy `{text}`: {reason}")]
pub struct PolicyParseError {
    pub text: String,
    pub reason: String,
}

/// The default `growth` of `prune`: rounds of 5, 7, 9, 12, 15, ...
/// perturbations, so a run of 500 has 14 decision points instead of 100 (each
/// one a moment the workers wait for the aggregator), while the early rounds,
/// where most grasps are dropped, stay short.
pub const PRUNE_GROWTH: f64 = 1.25;

/// The largest `lookahead` accepted.
pub const MAX_LOOKAHEAD: u32 = 3;

/// The `growth` of runs recorded before rounds could grow.
fn constant_rounds() -> f64 {
    1.0
}

fn is_false(value: &bool) -> bool {
    !*value
}

/// The largest `growth` accepted.
pub const MAX_GROWTH: f64 = 4.0;

/// The policy names, for messages.
pub const POLICY_NAMES: [&str; 6] = ["fixed", "prune", "lucb", "thompson", "ucb", "gittins"];

impl Policy {
    /// Whether this is `fixed` (every grasp on every perturbation).
    pub fn is_fixed(&self) -> bool {
        matches!(self, Policy::Fixed)
    }

    /// The policy's name (`fixed`, `prune`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Policy::Fixed => "fixed",
            Policy::Prune { .. } => "prune",
            Policy::Lucb { .. } => "lucb",
            Policy::Thompson { .. } => "thompson",
            Policy::Ucb { .. } => "ucb",
            Policy::Gittins { .. } => "gittins",
        }
    }

    /// The policy `name` with its default parameters.
    pub fn with_defaults(name: &str) -> Option<Policy> {
        let (epsilon, delta, round, budget) = (1.0, 0.05, 5, 0.1);
        // Pruning loses nothing by deciding less often (it only drops grasps
        // later); the bandits and LUCB choose which few grasps to sample next,
        // and long late rounds lock them on the wrong few (see
        // docs/algorithm.md), so they keep constant rounds by default.
        let (growth, bandit_growth) = (PRUNE_GROWTH, 1.0);
        // No look-ahead unless asked for (`lookahead=1`): deciding a round
        // ahead costs evaluations (README, "Adaptive allocation").
        let lookahead = None;
        Some(match name {
            "fixed" => Policy::Fixed,
            "prune" => Policy::Prune {
                epsilon,
                delta,
                round,
                growth,
                per_bound: false,
                lookahead,
            },
            "lucb" => Policy::Lucb {
                epsilon,
                delta,
                arms: 2,
                round,
                growth: bandit_growth,
                lookahead,
            },
            "thompson" => Policy::Thompson {
                arms: 10,
                budget,
                epsilon,
                delta,
                round,
                growth: bandit_growth,
                lookahead,
            },
            "ucb" => Policy::Ucb {
                arms: 10,
                budget,
                epsilon,
                delta,
                round,
                growth: bandit_growth,
                lookahead,
            },
            "gittins" => Policy::Gittins {
                gamma: 0.9,
                arms: 10,
                budget,
                epsilon,
                delta,
                round,
                growth: bandit_growth,
                lookahead,
            },
            _ => return None,
        })
    }

    /// Every policy with its default parameters.
    pub fn all_defaults() -> Vec<Policy> {
        POLICY_NAMES
            .iter()
            .filter_map(|n| Policy::with_defaults(n))
            .collect()
    }

    /// `(round, growth)`: the first round's length and how much longer each
    /// later one is (`(1, 1)` for `fixed`, which never changes its mind).
    fn schedule(&self) -> (u32, f64) {
        match *self {
            Policy::Fixed => (1, 1.0),
            Policy::Prune { round, growth, .. }
            | Policy::Lucb { round, growth, .. }
            | Policy::Thompson { round, growth, .. }
            | Policy::Ucb { round, growth, .. }
            | Policy::Gittins { round, growth, .. } => (round, growth),
        }
    }

    /// Perturbations in the first round (1 for `fixed`).
    pub fn round(&self) -> u32 {
        self.schedule().0
    }

    /// How much longer each round is than the previous one (1 for `fixed`).
    pub fn growth(&self) -> f64 {
        self.schedule().1
    }

    /// Rounds decided ahead of the fold (0 for `fixed` and for runs recorded
    /// before the parameter existed).
    pub fn lookahead(&self) -> u32 {
        self.stored_lookahead().unwrap_or(0)
    }

    /// The `lookahead` as given or recorded (`None`: not given).
    fn stored_lookahead(&self) -> Option<u32> {
        match *self {
            Policy::Fixed => None,
            Policy::Prune { lookahead, .. }
            | Policy::Lucb { lookahead, .. }
            | Policy::Thompson { lookahead, .. }
            | Policy::Ucb { lookahead, .. }
            | Policy::Gittins { lookahead, .. } => lookahead,
        }
    }

    /// The length of the round after one of `length` perturbations:
    /// `growth` times as long, rounded up (the `1e-9` keeps products such as
    /// `10 * 1.1` that land a rounding error above a whole number on it).
    pub fn next_round_length(&self, length: u64) -> u64 {
        let grown = (length as f64 * self.growth() - 1e-9).ceil();
        // `as` saturates; a round never needs to be longer than any run.
        (grown as u64).max(length).max(1)
    }

    /// How many rounds a run of `perturbations` perturbations has at most.
    pub fn rounds(&self, perturbations: u64) -> u64 {
        let (mut covered, mut length, mut rounds) = (0u64, u64::from(self.round()).max(1), 0u64);
        while covered < perturbations {
            covered = covered.saturating_add(length);
            length = self.next_round_length(length);
            rounds += 1;
        }
        rounds.max(1)
    }

    /// `(epsilon, delta)` of the stopping test, if the policy has one.
    pub fn separation(&self) -> Option<(f64, f64)> {
        match *self {
            Policy::Fixed => None,
            Policy::Prune { epsilon, delta, .. }
            | Policy::Lucb { epsilon, delta, .. }
            | Policy::Thompson { epsilon, delta, .. }
            | Policy::Ucb { epsilon, delta, .. }
            | Policy::Gittins { epsilon, delta, .. } => Some((epsilon, delta)),
        }
    }

    /// The level `beta` of every Chernoff bound of a run over `grasps`
    /// candidates in `rounds` rounds: by default each bound fails with
    /// probability at most `delta / (2 |G| R)`, so that all of them hold
    /// together with probability `1 - delta`; with `bounds=each` (prune),
    /// each bound on its own fails with probability at most `delta / 2`.
    /// 0 for a policy without bounds.
    pub fn bound_level(&self, grasps: usize, rounds: u64) -> f64 {
        let Some((_, delta)) = self.separation() else {
            return 0.0;
        };
        let bounds = match *self {
            Policy::Prune {
                per_bound: true, ..
            } => 2.0,
            _ => 2.0 * grasps.max(1) as f64 * rounds as f64,
        };
        (bounds / delta).ln()
    }

    /// The evaluation budget as a fraction of the fixed run's, if any.
    pub fn budget(&self) -> Option<f64> {
        match *self {
            Policy::Thompson { budget, .. }
            | Policy::Ucb { budget, .. }
            | Policy::Gittins { budget, .. } => Some(budget),
            _ => None,
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), String> {
        let unit = |name: &str, v: f64| {
            if v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(format!(
                    "{name} must lie strictly between 0 and 1 (got {v})"
                ))
            }
        };
        if let Some((epsilon, delta)) = self.separation() {
            if !(epsilon.is_finite() && epsilon >= 0.0) {
                return Err(format!("epsilon must be >= 0 Q points (got {epsilon})"));
            }
            unit("delta", delta)?;
        }
        if self.round() == 0 {
            return Err("round must be at least 1 perturbation".into());
        }
        let growth = self.growth();
        if !(1.0..=MAX_GROWTH).contains(&growth) {
            return Err(format!(
                "growth must lie in [1, {MAX_GROWTH}] (got {growth})"
            ));
        }
        if self.lookahead() > MAX_LOOKAHEAD {
            return Err(format!(
                "lookahead must lie in [0, {MAX_LOOKAHEAD}] rounds (got {})",
                self.lookahead()
            ));
        }
        if let Some(budget) = self.budget()
            && !(budget > 0.0 && budget <= 1.0)
        {
            return Err(format!("budget must lie in (0, 1] (got {budget})"));
        }
        match *self {
            Policy::Lucb { arms, .. } if arms < 2 => {
                Err("lucb needs arms >= 2 (the best and a challenger)".into())
            }
            Policy::Thompson { arms, .. }
            | Policy::Ucb { arms, .. }
            | Policy::Gittins { arms, .. }
                if arms == 0 =>
            {
                Err("arms must be at least 1".into())
            }
            Policy::Gittins { gamma, .. } if !(gamma > 0.0 && gamma <= 0.95) => Err(format!(
                "gamma must lie in (0, 0.95] (got {gamma}); the index table grows like 1/(1 - gamma)^2"
            )),
            _ => Ok(()),
        }
    }

    fn set(&mut self, key: &str, value: &str) -> Result<(), String> {
        let number = || {
            value
                .parse::<f64>()
                .map_err(|_| format!("`{key}={value}`: not a number"))
        };
        let count = || {
            value
                .parse::<u32>()
                .map_err(|_| format!("`{key}={value}`: not a whole number"))
        };
        let name = self.name();
        let unknown = || format!("`{key}` is not a parameter of {name}");
        match (self, key) {
            (
                Policy::Prune { epsilon, .. }
                | Policy::Lucb { epsilon, .. }
                | Policy::Thompson { epsilon, .. }
                | Policy::Ucb { epsilon, .. }
                | Policy::Gittins { epsilon, .. },
                "epsilon",
            ) => *epsilon = number()?,
            (
                Policy::Prune { delta, .. }
                | Policy::Lucb { delta, .. }
                | Policy::Thompson { delta, .. }
                | Policy::Ucb { delta, .. }
                | Policy::Gittins { delta, .. },
                "delta",
            ) => *delta = number()?,
            (
                Policy::Prune { round, .. }
                | Policy::Lucb { round, .. }
                | Policy::Thompson { round, .. }
                | Policy::Ucb { round, .. }
                | Policy::Gittins { round, .. },
                "round",
            ) => *round = count()?,
            (
                Policy::Prune { growth, .. }
                | Policy::Lucb { growth, .. }
                | Policy::Thompson { growth, .. }
                | Policy::Ucb { growth, .. }
                | Policy::Gittins { growth, .. },
                "growth",
            ) => *growth = number()?,
            (
                Policy::Lucb { arms, .. }
                | Policy::Thompson { arms, .. }
                | Policy::Ucb { arms, .. }
                | Policy::Gittins { arms, .. },
                "arms",
            ) => *arms = count()?,
            (
                Policy::Thompson { budget, .. }
                | Policy::Ucb { budget, .. }
                | Policy::Gittins { budget, .. },
                "budget",
            ) => *budget = number()?,
            (
                Policy::Prune { lookahead, .. }
                | Policy::Lucb { lookahead, .. }
                | Policy::Thompson { lookahead, .. }
                | Policy::Ucb { lookahead, .. }
                | Policy::Gittins { lookahead, .. },
                "lookahead",
            ) => *lookahead = Some(count()?),
            (Policy::Gittins { gamma, .. }, "gamma") => *gamma = number()?,
            (Policy::Prune { per_bound, .. }, "bounds") => {
                *per_bound = match value {
                    "joint" => false,
                    "each" => true,
                    _ => return Err(format!("`bounds={value}`: expected `joint` or `each`")),
                }
            }
            _ => return Err(unknown()),
        }
        Ok(())
    }
}

impl FromStr for Policy {
    type Err = PolicyParseError;

    /// `NAME` or `NAME:KEY=VALUE,KEY=VALUE`, for example `lucb:epsilon=0.5,delta=0.1`.
    ///
    /// ```
    /// use pushgrasp_core::allocation::Policy;
    /// let p: Policy = "gittins:gamma=0.8,arms=2".parse().unwrap();
    /// assert_eq!(p.to_string(), "gittins:gamma=0.8,arms=2,budget=0.1,epsilon=1,delta=0.05,round=5,growth=1");
    /// assert_eq!(p.to_string().parse::<Policy>().unwrap(), p);
    /// assert!("ucb:gamma=0.9".parse::<Policy>().is_err());
    /// ```
    fn from_str(text: &str) -> Result<Policy, PolicyParseError> {
        let fail = |reason: String| PolicyParseError {
            text: text.to_string(),
            reason,
        };
        let (name, params) = match text.split_once(':') {
            Some((n, p)) => (n, Some(p)),
            None => (text, None),
        };
        let mut policy = Policy::with_defaults(name).ok_or_else(|| {
            fail(format!(
                "unknown policy; expected one of {}",
                POLICY_NAMES.join(", ")
            ))
        })?;
        for pair in params.into_iter().flat_map(|p| p.split(',')) {
            let (key, value) = pair
                .split_once('=')
                .ok_or_else(|| fail(format!("expected KEY=VALUE, got `{pair}`")))?;
            policy.set(key.trim(), value.trim()).map_err(fail)?;
        }
        policy.validate().map_err(fail)?;
        Ok(policy)
    }
}

impl fmt::Display for Policy {
    /// The canonical form, with every parameter given (parses back to the
    /// same policy); `lookahead` only when it was given, so the text of a
    /// policy without it is what it was before the parameter existed.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Policy::Fixed => return write!(f, "fixed"),
            Policy::Prune {
                epsilon,
                delta,
                round,
                growth,
                per_bound,
                ..
            } => write!(
                f,
                "prune:epsilon={epsilon},delta={delta},round={round},growth={growth}{}",
                if per_bound { ",bounds=each" } else { "" }
            )?,
            Policy::Lucb {
                epsilon,
                delta,
                arms,
                round,
                growth,
                ..
            } => write!(
                f,
                "lucb:epsilon={epsilon},delta={delta},arms={arms},round={round},growth={growth}"
            )?,
            Policy::Thompson {
                arms,
                budget,
                epsilon,
                delta,
                round,
                growth,
                ..
            } => write!(
                f,
                "thompson:arms={arms},budget={budget},epsilon={epsilon},delta={delta},round={round},growth={growth}"
            )?,
            Policy::Ucb {
                arms,
                budget,
                epsilon,
                delta,
                round,
                growth,
                ..
            } => write!(
                f,
                "ucb:arms={arms},budget={budget},epsilon={epsilon},delta={delta},round={round},growth={growth}"
            )?,
            Policy::Gittins {
                gamma,
                arms,
                budget,
                epsilon,
                delta,
                round,
                growth,
                ..
            } => write!(
                f,
                "gittins:gamma={gamma},arms={arms},budget={budget},epsilon={epsilon},delta={delta},round={round},growth={growth}"
            )?,
        }
        match self.stored_lookahead() {
            Some(lookahead) => write!(f, ",lookahead={lookahead}"),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_default_round_trips_through_its_text() {
        for p in Policy::all_defaults() {
            assert_eq!(p.to_string().parse::<Policy>(), Ok(p), "{p}");
            assert_eq!(p.name().parse::<Policy>(), Ok(p));
        }
    }

    #[test]
    fn per_bound_pruning_is_written_and_stored_only_when_chosen() {
        let each: Policy = "prune:bounds=each".parse().unwrap();
        assert_eq!(each.to_string().parse::<Policy>(), Ok(each));
        assert!(each.to_string().ends_with(",bounds=each"));
        assert_eq!("prune:bounds=joint".parse::<Policy>(), "prune".parse());
        // A recording made before the parameter existed reads as the default,
        // and the default is stored exactly as it was then.
        let old = r#"{"policy":"prune","epsilon":1.0,"delta":0.05,"round":5,"growth":1.25}"#;
        let joint: Policy = serde_json::from_str(old).unwrap();
        assert_eq!(joint, Policy::with_defaults("prune").unwrap());
        assert_eq!(serde_json::to_string(&joint).unwrap(), old);
        let stored = serde_json::to_string(&each).unwrap();
        assert_eq!(serde_json::from_str::<Policy>(&stored).unwrap(), each);
        // `delta / 2` per bound: two-sided intervals at 1 - delta.
        assert_eq!(each.bound_level(127, 14), 40f64.ln());
    }

    #[test]
    fn bad_values_are_rejected_with_a_reason() {
        for bad in [
            "greedy",
            "prune:delta=1",
            "prune:delta=0",
            "lucb:arms=1",
            "ucb:budget=0",
            "gittins:gamma=0.99",
            "thompson:round=0",
            "fixed:round=3",
            "lucb:epsilon",
            "prune:epsilon=-1",
            "lucb:growth=0.9",
            "ucb:growth=5",
            "gittins:growth=nan",
            "prune:bounds=maybe",
            "ucb:bounds=each",
        ] {
            let e = bad.parse::<Policy>().unwrap_err();
            assert_eq!(e.text, bad);
            assert!(!e.reason.is_empty());
        }
    }
}
