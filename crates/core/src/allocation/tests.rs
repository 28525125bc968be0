//! Policy invariants on synthetic recordings.

use proptest::prelude::*;

use super::counterfactual::{VerdictMatrix, judge, replication_order, simulate};
use super::*;
use crate::quality::Weighting;

/// A recording of `rows` perturbations where grasp `g` succeeds with
/// probability `p[g]` (drawn from a seeded generator).
fn synthetic(p: &[f64], rows: usize, seed: u64) -> VerdictMatrix {
    use rand::RngExt;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = VerdictMatrix::new(p.len());
    for _ in 0..rows {
        let row: Vec<bool> = p.iter().map(|&q| rng.random::<f64>() < q).collect();
        m.push(&row).unwrap();
    }
    m
}

fn probabilities() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(
        prop_oneof![Just(0.0), Just(1.0), 0.0..1.0f64, 0.85..1.0f64],
        1..12,
    )
}

fn policies() -> impl Strategy<Value = Policy> {
    (
        0..POLICY_NAMES.len(),
        1u32..12,
        0.0..3.0f64,
        prop_oneof![Just(1.0), 1.0..2.0f64],
        any::<bool>(),
        0..=2u32,
    )
        .prop_map(|(i, round, epsilon, growth, each_bound, lookahead)| {
            let p = Policy::with_defaults(POLICY_NAMES[i]).unwrap();
            let bounds = match p {
                Policy::Prune { .. } if each_bound => ",bounds=each",
                _ => "",
            };
            match p {
                Policy::Fixed => p,
                _ => format!(
                    "{}:round={round},epsilon={epsilon},growth={growth},lookahead={lookahead}{bounds}",
                    p.name()
                )
                .parse()
                .unwrap(),
            }
        })
}

/// The old fold (`QualityAccumulator` + `StopRule`) over the same rows.
fn fixed_reference(m: &VerdictMatrix, n: usize, rule: StopRule) -> (u64, usize, f64, Vec<f64>) {
    let mut acc = crate::quality::QualityAccumulator::new(m.grasps(), Weighting::Uniform);
    for row in 0..n {
        acc.add_successes((0..m.grasps()).map(|g| m.success(row, g)), 0.0);
        if row + 1 < n && rule.should_stop(&acc) {
            break;
        }
    }
    let (b, q) = acc.best();
    (acc.evaluations(), b, q, acc.convergence().q_star.clone())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn fixed_reproduces_the_plain_fold(p in probabilities(), n in 1usize..120, seed in 0u64..1000, rule in 0usize..3) {
        let rule = [
            StopRule::Fixed,
            StopRule::moving_window(),
            StopRule::Confidence { half_width: 8.0, min_perturbations: 10 },
        ][rule];
        let m = synthetic(&p, n, seed);
        let order = replication_order(n, 0, 0);
        let r = simulate(Policy::Fixed, &m, &order, n as u64, seed, rule).unwrap();
        let (perturbations, best, q, curve) = fixed_reference(&m, n, rule);
        prop_assert_eq!(r.perturbations, perturbations);
        prop_assert_eq!(r.best, Some(best));
        prop_assert_eq!(r.q_star.to_bits(), q.to_bits());
        prop_assert_eq!(&r.convergence.q_star, &curve);
        prop_assert_eq!(r.evaluations, perturbations * p.len() as u64);
        prop_assert!(r.grasps.iter().all(|g| g.evaluations == perturbations));
    }

    #[test]
    fn a_pruned_grasp_is_never_the_reported_best(p in probabilities(), seed in 0u64..1000, policy in policies()) {
        let m = synthetic(&p, 400, seed);
        let order = replication_order(400, seed, 1);
        let r = simulate(policy, &m, &order, 400, seed, StopRule::Fixed).unwrap();
        let best = r.best.unwrap();
        prop_assert_eq!(r.pruned_after_round[best], None);
        // Allocations cover consecutive perturbations with ascending subsets.
        let mut k = 0;
        for a in &r.allocations {
            prop_assert_eq!(a.k_start, k);
            k = a.k_end;
            if let Some(g) = &a.grasps {
                prop_assert!(g.windows(2).all(|w| w[0] < w[1]));
                prop_assert!(g.iter().all(|&i| (i as usize) < p.len()));
                // A pruned grasp is never evaluated again.
                for &i in g {
                    prop_assert!(r.pruned_after_round[i as usize].is_none_or(|after| after >= a.round));
                }
            }
        }
        prop_assert!(r.perturbations <= k);
        let used: u64 = r.grasps.iter().map(|g| g.evaluations).sum();
        prop_assert_eq!(used, r.evaluations);
        prop_assert!(r.evaluations <= r.fixed_evaluations);
    }

    #[test]
    fn decisions_are_a_pure_function_of_the_folded_statistics(p in probabilities(), seed in 0u64..1000, policy in policies()) {
        // Two recordings that agree on every verdict a run asks for give the
        // same decisions, whatever the verdicts it never asks for.
        let m = synthetic(&p, 300, seed);
        let order = replication_order(300, seed, 2);
        let first = simulate(policy, &m, &order, 300, seed, StopRule::Fixed).unwrap();
        let mut flipped = VerdictMatrix::new(p.len());
        for (k, &row) in order.iter().enumerate() {
            let covering = first.allocations.iter().find(|a| a.k_start <= k as u64 && (k as u64) < a.k_end);
            let flags: Vec<bool> = (0..p.len())
                .map(|g| {
                    let asked = k < first.perturbations as usize
                        && covering.is_some_and(|a| a.contains(g as u32));
                    if asked { m.success(row, g) } else { !m.success(row, g) }
                })
                .collect();
            flipped.push(&flags).unwrap();
        }
        let second = simulate(policy, &flipped, &(0..300).collect::<Vec<_>>(), 300, seed, StopRule::Fixed).unwrap();
        prop_assert_eq!(&first.allocations, &second.allocations);
        prop_assert_eq!(first.best, second.best);
        prop_assert_eq!(first.stop, second.stop);
    }
}

/// `policy` as a run recorded before `lookahead` existed stores it.
fn without_lookahead(policy: Policy) -> Policy {
    let mut stored = serde_json::to_value(policy).unwrap();
    if let Some(fields) = stored.as_object_mut() {
        fields.remove("lookahead");
    }
    serde_json::from_value(stored).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn lookahead_zero_decides_as_runs_recorded_before_it(p in probabilities(), seed in 0u64..1000, policy in policies()) {
        let m = synthetic(&p, 300, seed);
        let order = replication_order(300, seed, 3);
        let zero: Policy = match policy {
            Policy::Fixed => policy,
            _ => format!("{policy},lookahead=0").parse().unwrap(),
        };
        let old = without_lookahead(policy);
        prop_assert_eq!(old.lookahead(), 0);
        let a = simulate(zero, &m, &order, 300, seed, StopRule::Fixed).unwrap();
        let b = simulate(old, &m, &order, 300, seed, StopRule::Fixed).unwrap();
        prop_assert_eq!(&a.allocations, &b.allocations);
        prop_assert_eq!(&a.convergence, &b.convergence);
        prop_assert_eq!((a.best, a.evaluations, a.stop), (b.best, b.evaluations, b.stop));
        // The old text form is kept: no `lookahead` in it.
        prop_assert!(!b.policy.contains("lookahead"));
    }

    #[test]
    fn a_decision_made_ahead_ignores_the_rounds_in_flight(p in probabilities(), seed in 0u64..1000, policy in policies(), cut in 0u64..300) {
        // Round `j` is decided when round `j - lookahead` starts: with every
        // verdict from `cut` on flipped, the decisions made before the fold
        // passed `cut` stay as they were.
        let m = synthetic(&p, 300, seed);
        let order = replication_order(300, seed, 4);
        let mut flipped = VerdictMatrix::new(p.len());
        for (k, &row) in order.iter().enumerate() {
            let flags: Vec<bool> = (0..p.len())
                .map(|g| m.success(row, g) != (k as u64 >= cut))
                .collect();
            flipped.push(&flags).unwrap();
        }
        let first = simulate(policy, &m, &order, 300, seed, StopRule::Fixed).unwrap();
        let second = simulate(policy, &flipped, &(0..300).collect::<Vec<_>>(), 300, seed, StopRule::Fixed).unwrap();
        let lookahead = policy.lookahead() as usize;
        for (j, a) in first.allocations.iter().enumerate() {
            let decided_at = j.checked_sub(lookahead).map_or(0, |i| first.allocations[i].k_start);
            if decided_at <= cut {
                prop_assert_eq!(Some(a), second.allocations.get(j), "round {}", j);
            }
        }
        // Rounds decided before any data evaluate every grasp.
        for a in first.allocations.iter().take(lookahead + 1) {
            prop_assert_eq!(&a.grasps, &None);
        }
    }

    #[test]
    fn rounds_grow_by_their_factor_and_budgets_are_kept_to_one_perturbation(
        p in probabilities(), seed in 0u64..1000, policy in policies(), n in 1u64..600,
    ) {
        let m = synthetic(&p, n as usize, seed);
        let order = replication_order(n as usize, seed, 1);
        let r = simulate(policy, &m, &order, n, seed, StopRule::Fixed).unwrap();
        prop_assert!(r.allocations.len() as u64 <= policy.rounds(n));
        if policy.is_fixed() {
            return Ok(());
        }
        let mut length = u64::from(policy.round());
        for a in &r.allocations {
            let used = a.k_end - a.k_start;
            // A round is its scheduled length, unless the run's end or the budget cuts it.
            prop_assert!(used == length || a.k_end == n || policy.budget().is_some(), "{:?}", a);
            prop_assert!(used <= length);
            length = policy.next_round_length(length);
        }
        if let Some(budget) = policy.budget() {
            let allowed = budget * r.fixed_evaluations as f64;
            prop_assert!((r.evaluations as f64) < allowed + p.len() as f64, "{} of {allowed}", r.evaluations);
        }
    }
}

#[test]
fn the_default_schedule_has_few_rounds() {
    let policy = Policy::with_defaults("prune").unwrap();
    let lengths: Vec<u64> = std::iter::successors(Some(5), |&l| Some(policy.next_round_length(l)))
        .take(6)
        .collect();
    assert_eq!(lengths, [5, 7, 9, 12, 15, 19]);
    assert_eq!(policy.rounds(500), 14);
    for name in ["lucb", "thompson", "ucb", "gittins"] {
        assert_eq!(Policy::with_defaults(name).unwrap().growth(), 1.0, "{name}");
    }
    let constant: Policy = "prune:growth=1".parse().unwrap();
    assert_eq!(constant.rounds(500), 100);
    assert_eq!(constant.next_round_length(5), 5);
}

#[test]
fn pruning_keeps_the_best_and_saves_evaluations() {
    let p = [0.95, 0.6, 0.5, 0.9, 0.3, 0.2, 0.75, 0.1];
    let m = synthetic(&p, 2000, 3);
    let reference = m.reference_q();
    let mut wins = 0;
    for rep in 0..20 {
        let order = replication_order(2000, 9, rep);
        let r = simulate(
            Policy::with_defaults("prune").unwrap(),
            &m,
            &order,
            500,
            rep,
            StopRule::Fixed,
        )
        .unwrap();
        let j = judge(&r, &reference, 1.0);
        wins += usize::from(j.chosen == Some(0));
        assert!(r.evaluations < r.fixed_evaluations / 2, "{}", r.evaluations);
    }
    assert!(wins >= 19, "{wins}");
}

#[test]
fn pruning_with_each_bound_at_risk_delta_drops_grasps_sooner() {
    let p = [0.95, 0.6, 0.5, 0.9, 0.3, 0.2, 0.75, 0.1];
    let m = synthetic(&p, 2000, 3);
    let reference = m.reference_q();
    let (joint, each): (Policy, Policy) = (
        "prune".parse().unwrap(),
        "prune:bounds=each".parse().unwrap(),
    );
    assert!(each.bound_level(p.len(), 14) < joint.bound_level(p.len(), 14));
    let mut wins = 0;
    for rep in 0..20 {
        let order = replication_order(2000, 9, rep);
        let run = |policy| simulate(policy, &m, &order, 500, rep, StopRule::Fixed).unwrap();
        let (j, e) = (run(joint), run(each));
        assert!(
            e.evaluations < j.evaluations,
            "{} vs {}",
            e.evaluations,
            j.evaluations
        );
        wins += usize::from(judge(&e, &reference, 1.0).chosen == Some(0));
    }
    assert!(wins >= 19, "{wins}");
}

#[test]
fn lucb_stops_with_an_epsilon_good_grasp_when_gaps_are_wide() {
    let p = [0.2, 0.5, 0.98, 0.4, 0.3];
    let m = synthetic(&p, 2000, 5);
    let order = replication_order(2000, 1, 0);
    let r = simulate(
        "lucb:epsilon=2".parse().unwrap(),
        &m,
        &order,
        2000,
        1,
        StopRule::Fixed,
    )
    .unwrap();
    assert_eq!(r.stop, StopReason::Separated);
    assert_eq!(r.best, Some(2));
    assert!(r.perturbations < 2000);
}

#[test]
fn bandits_respect_their_budget_and_find_a_clear_winner() {
    let p = [0.3, 0.5, 0.4, 0.97, 0.6, 0.2, 0.55, 0.45, 0.35, 0.5];
    let m = synthetic(&p, 2000, 11);
    for name in ["thompson", "ucb", "gittins"] {
        let policy: Policy = format!("{name}:budget=0.2,delta=0.01").parse().unwrap();
        let r = simulate(
            policy,
            &m,
            &replication_order(2000, 1, 3),
            500,
            4,
            StopRule::Fixed,
        )
        .unwrap();
        assert_eq!(r.best, Some(3), "{name}");
        // At most one round past the budget.
        let round = u64::from(policy.round()) * 4;
        assert!(
            r.evaluations <= r.fixed_evaluations / 5 + round,
            "{name} {}",
            r.evaluations
        );
    }
}

#[test]
fn thompson_draws_depend_only_on_seed_and_round() {
    let p = [0.5, 0.5, 0.5, 0.5, 0.5, 0.5];
    let m = synthetic(&p, 500, 2);
    let order = replication_order(500, 1, 0);
    let policy: Policy = "thompson:arms=2".parse().unwrap();
    let a = simulate(policy, &m, &order, 500, 7, StopRule::Fixed).unwrap();
    let b = simulate(policy, &m, &order, 500, 7, StopRule::Fixed).unwrap();
    let c = simulate(policy, &m, &order, 500, 8, StopRule::Fixed).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.allocations, c.allocations);
}

#[test]
fn replication_orders_are_keyed_permutations() {
    let a = replication_order(100, 5, 3);
    let mut sorted = a.clone();
    sorted.sort_unstable();
    assert_eq!(sorted, (0..100).collect::<Vec<_>>());
    assert_eq!(a, replication_order(100, 5, 3));
    assert_ne!(a, replication_order(100, 5, 4));
    assert_eq!(replication_order(10, 5, 0), (0..10).collect::<Vec<_>>());
}

#[test]
fn wrong_verdict_counts_are_refused() {
    let mut run = Allocator::new(Policy::Fixed, 3, 10, 1, StopRule::Fixed).unwrap();
    assert_eq!(
        run.add(&[true]),
        Err(AllocationError::WrongCount {
            k: 0,
            expected: 3,
            got: 1
        })
    );
    let mut empty = Allocator::new(Policy::Fixed, 0, 10, 1, StopRule::Fixed).unwrap();
    assert!(empty.allocation().is_none());
    assert_eq!(empty.finish().stop, StopReason::NoCandidates);
}
