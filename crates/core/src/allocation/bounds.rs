//! Confidence bounds on a Bernoulli success probability from `s` successes in
//! `n` trials: Chernoff (binary relative entropy) bounds, valid at a level
//! `beta` that the caller chooses for its union bound.

/// Binary relative entropy `kl(p, q)` in nats, with the conventions
/// `0 ln 0 = 0` and `kl(p, q) = inf` for `q` in {0, 1} unless `q = p`.
///
/// ```
/// use pushgrasp_core::allocation::bounds::bernoulli_kl;
/// assert_eq!(bernoulli_kl(0.3, 0.3), 0.0);
/// assert!((bernoulli_kl(0.5, 0.25) - 0.143_841).abs() < 1e-6);
/// ```
pub fn bernoulli_kl(p: f64, q: f64) -> f64 {
    let term = |x: f64, y: f64| {
        if x <= 0.0 {
            0.0
        } else if y <= 0.0 {
            f64::INFINITY
        } else {
            x * (x / y).ln()
        }
    };
    (term(p, q) + term(1.0 - p, 1.0 - q)).max(0.0)
}

/// Most refinement steps of [`kl_upper`]; Newton's method converges in
/// about six, bisection (the fallback) gains one bit per step.
const STEPS: usize = 64;

/// A Newton step shorter than this ends the search: the step after it would
/// change the bound by less than `1e-20`, far below anything a policy acts on.
const TOLERANCE: f64 = 1e-10;

/// The largest `q >= s/n` with `n kl(s/n, q) <= beta` (1 when `n = 0`), to
/// within `1e-10`.
///
/// `kl(p, .)` is convex and increasing on `[p, 1)`, so Newton's method
/// started above the root stays above it and descends to it quadratically
/// (the tangent lies below the curve); a step that would leave the bracket
/// (only possible through rounding) bisects instead. The policies call this
/// after every perturbation for every evaluated grasp, where the bisection
/// it replaces spent 60 logarithms per call (this one about 12).
pub fn kl_upper(successes: u64, n: u64, beta: f64) -> f64 {
    if n == 0 {
        return 1.0;
    }
    let p = successes as f64 / n as f64;
    let level = beta / n as f64;
    if p >= 1.0 || bernoulli_kl(p, 1.0) <= level {
        return 1.0;
    }
    // Pinsker's inequality kl(p, q) >= 2 (q - p)^2 brackets the answer.
    let (mut lo, mut hi) = (p, (p + (0.5 * level).sqrt()).min(1.0));
    let mut kl_hi = bernoulli_kl(p, hi);
    if kl_hi <= level {
        return hi;
    }
    // Invariant: kl(p, lo) <= level < kl(p, hi); hi is what is returned, so
    // the bound errs (by under 1e-10) on the safe side: a little too wide.
    for _ in 0..STEPS {
        let excess = kl_hi - level;
        // At hi = 1 the slope is infinite and the step undefined: bisect.
        let slope = (hi - p) / (hi * (1.0 - hi));
        let newton = hi - excess / slope;
        let (next, converging) = if newton > lo && newton < hi {
            (newton, hi - newton < TOLERANCE)
        } else {
            (0.5 * (lo + hi), false)
        };
        let kl_next = bernoulli_kl(p, next);
        if kl_next <= level {
            lo = next;
        } else {
            (hi, kl_hi) = (next, kl_next);
        }
        if converging || hi - lo < TOLERANCE {
            break;
        }
    }
    hi
}

/// Whether `100 kl_upper(successes, n, beta) > floor` holds for certain,
/// decided without solving for the bound: `false` means "maybe not", and the
/// caller then computes the bound. The pruning policies compare most upper
/// bounds with a floor they are far from, and one divergence costs two
/// logarithms where the solve costs about twelve.
///
/// Why `true` is sound: the solver's answer `hi` is never below `p = s/n`,
/// and is either the Pinsker end `min(p + sqrt(level / 2), 1)`, or 1, or a
/// point where the computed `kl(p, hi)` exceeds `level = beta / n`. With
/// `t` just above `floor / 100`, below both 1 and the Pinsker end, and
/// `kl(p, t)` below `level` by far more than the rounding of two
/// divergences, `kl` increasing on `(p, 1)` puts `hi` above `t`.
///
/// ```
/// use pushgrasp_core::allocation::bounds::{kl_upper, upper_exceeds};
/// assert!(upper_exceeds(30, 100, 3.0, 35.0));
/// assert!(100.0 * kl_upper(30, 100, 3.0) > 35.0);
/// // Near the bound (about 45.9 here) it gives no answer.
/// assert!(!upper_exceeds(30, 100, 3.0, 45.9));
/// ```
pub fn upper_exceeds(successes: u64, n: u64, beta: f64, floor: f64) -> bool {
    if n == 0 {
        // The bound is 1.
        return floor < 100.0;
    }
    if floor.is_nan() || floor <= 0.0 {
        return false;
    }
    // Exactly as `kl_upper` computes them.
    let p = successes as f64 / n as f64;
    let level = beta / n as f64;
    if 100.0 * p > floor {
        // The bound is at least p, and multiplying by 100 keeps the order.
        return true;
    }
    let pinsker = (p + (0.5 * level).sqrt()).min(1.0);
    // Above floor / 100 by far more than its rounding, so 100 t > floor too.
    let t = floor / 100.0 * (1.0 + 1e-12);
    if t >= 1.0 || t >= pinsker || pinsker.is_nan() {
        return false;
    }
    bernoulli_kl(p, t) < level * (1.0 - 1e-9) - 1e-12
}

/// The smallest `q <= s/n` with `n kl(s/n, q) <= beta` (0 when `n = 0`).
pub fn kl_lower(successes: u64, n: u64, beta: f64) -> f64 {
    if n == 0 {
        return 0.0;
    }
    // By symmetry: the lower bound on p is one minus the upper bound on 1 - p.
    1.0 - kl_upper(n - successes.min(n), n, beta)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_bracket_the_estimate_and_tighten_with_n() {
        let beta = 3.0;
        let (lo10, hi10) = (kl_lower(8, 10, beta), kl_upper(8, 10, beta));
        let (lo1k, hi1k) = (kl_lower(800, 1000, beta), kl_upper(800, 1000, beta));
        assert!(lo10 < lo1k && lo1k < 0.8 && 0.8 < hi1k && hi1k < hi10);
        // The bound is where n kl reaches the level.
        assert!((1000.0 * bernoulli_kl(0.8, hi1k) - beta).abs() < 1e-6);
        assert!((1000.0 * bernoulli_kl(0.8, lo1k) - beta).abs() < 1e-6);
    }

    #[test]
    fn newton_finds_the_root_bisection_finds() {
        // The plain bisection of the definition, to 2^-50.
        let bisect = |s: u64, n: u64, beta: f64| {
            let p = s as f64 / n as f64;
            let (mut lo, mut hi) = (p, 1.0);
            for _ in 0..50 {
                let mid = 0.5 * (lo + hi);
                if n as f64 * bernoulli_kl(p, mid) <= beta {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            lo
        };
        for n in [1u64, 2, 3, 5, 10, 37, 100, 501, 2000, 100_000] {
            for s in (0..=n).step_by((n as usize / 7).max(1)) {
                for beta in [0.01, 0.7, 3.0, 9.5, 40.0] {
                    let (fast, slow) = (kl_upper(s, n, beta), bisect(s, n, beta));
                    assert!(
                        (fast - slow).abs() < 1e-9 && fast >= slow - 1e-12,
                        "s={s} n={n} beta={beta}: {fast} vs {slow}"
                    );
                }
            }
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(4000))]
        /// The certificate never claims what the solved bound does not give.
        #[test]
        fn upper_exceeds_only_when_the_bound_does(
            n in proptest::prop_oneof![0u64..20, 20u64..2000, 2000u64..200_000],
            share in 0.0..=1.0f64,
            beta in proptest::prop_oneof![0.001..0.1f64, 0.1..50.0f64],
            floor in proptest::prop_oneof![0.0..=100.0f64, -1.0..101.0f64],
            near in proptest::bool::ANY,
            offset in -1e-6..1e-6f64,
        ) {
            let s = ((n as f64) * share).round() as u64;
            let bound = 100.0 * kl_upper(s, n, beta);
            // Also floors right at the bound, on either side, where rounding decides.
            let floor = if near { bound * (1.0 + offset) } else { floor };
            if upper_exceeds(s, n, beta, floor) {
                proptest::prop_assert!(bound > floor, "s={s} n={n} beta={beta}: {bound} vs {floor}");
            }
        }
    }

    #[test]
    fn upper_exceeds_answers_far_from_the_bound_only() {
        let bound = 100.0 * kl_upper(300, 1000, 3.0);
        assert!(upper_exceeds(300, 1000, 3.0, 29.0), "below the estimate");
        assert!(upper_exceeds(300, 1000, 3.0, bound - 0.5));
        assert!(!upper_exceeds(300, 1000, 3.0, bound + 1e-6));
        assert!(!upper_exceeds(300, 1000, 3.0, bound));
        assert!(upper_exceeds(0, 0, 3.0, 99.0) && !upper_exceeds(0, 0, 3.0, 100.0));
        // No successes, a tiny level: the floor at the bound itself is no certainty.
        let tight = 100.0 * kl_upper(0, 5, 0.001);
        assert!(!upper_exceeds(0, 5, 0.001, tight));
    }

    #[test]
    fn extremes_stay_in_range() {
        assert_eq!(kl_upper(5, 5, 2.0), 1.0);
        assert_eq!(kl_lower(0, 5, 2.0), 0.0);
        assert!(kl_lower(5, 5, 2.0) > 0.5);
        assert!(kl_upper(0, 5, 2.0) < 0.5);
        assert_eq!((kl_lower(0, 0, 1.0), kl_upper(0, 0, 1.0)), (0.0, 1.0));
    }

    #[test]
    fn chernoff_bound_covers_the_truth_as_often_as_promised() {
        // P(mu > upper) <= exp(-beta) for each n: check empirically at beta = ln 20.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mu, n, beta) = (0.9, 50u64, 20f64.ln());
        let trials = 4000;
        let misses = (0..trials)
            .filter(|_| {
                let s = (0..n).filter(|_| rng.random::<f64>() < mu).count() as u64;
                kl_upper(s, n, beta) < mu
            })
            .count();
        assert!((misses as f64) / (trials as f64) <= 0.05, "{misses}");
    }
}
