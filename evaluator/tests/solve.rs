//! The solve check: its episodes continue the epoch's own test with the same seeds, so a
//! 10-episode test plus the check's 90 is exactly the 100-episode test of those weights.

use agents::{Agent, AgentConfig, Algo, Policy};
use evaluator::{evaluate, evaluate_observed, Checked, EvalResult, SolveRule};
use fetch_env::{Assets, FetchEnv, Task};
use rand::SeedableRng;
use replay::{Episode, EpisodeShape, Normalizers, ReplayConfig};

/// An untrained policy on Reach, with what a test needs beside it.
struct Untrained {
    env: FetchEnv,
    policy: Policy,
    norm: Normalizers,
    rng: rand_pcg::Pcg64,
    scratch: Episode,
}

impl Untrained {
    fn reach(seed: u64) -> Self {
        let assets = Assets::locate().expect("Fetch assets (scripts/setup.sh)");
        let task = Task::Reach;
        let shape = EpisodeShape {
            steps: fetch_env::MAX_EPISODE_STEPS,
            obs_dim: task.obs_dim(),
            goal_dim: fetch_env::GOAL_DIM,
            action_dim: fetch_env::ACTION_DIM,
        };
        let mut cfg = AgentConfig::baselines(Algo::Ddpg);
        cfg.input_dim = task.obs_dim() + fetch_env::GOAL_DIM;
        cfg.action_dim = fetch_env::ACTION_DIM;
        cfg.hidden = vec![32];
        Untrained {
            env: FetchEnv::new(task, &assets).unwrap(),
            policy: Agent::new(cfg, seed).unwrap().policy(),
            norm: Normalizers::new(&shape, &ReplayConfig::default()),
            rng: rand_pcg::Pcg64::seed_from_u64(0),
            scratch: Episode::with_shape(shape),
        }
    }
}

#[test]
fn a_check_after_the_epochs_test_equals_one_test_of_all_its_episodes() {
    let Untrained {
        mut env,
        mut policy,
        norm,
        mut rng,
        mut scratch,
    } = Untrained::reach(3);
    let epoch = 7;
    let mut test = |n| {
        evaluate(
            &mut env,
            &mut policy,
            &norm,
            &mut rng,
            epoch,
            n,
            &mut scratch,
        )
    };
    let own = test(10);
    let whole = test(40);

    // At 0.0 no failure ends the check early: it runs all 40, then the 20 of its confirmation.
    let rule = SolveRule {
        episodes: 40,
        success: 0.0,
        confirm: 20,
    };
    let checked = rule.check(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        &own,
        &mut scratch,
    );
    let all = checked.check;
    assert_eq!(all.episodes, 40);
    assert_eq!(all.successes, whole.successes);
    assert_eq!(all.success_rate, whole.success_rate);
    let d = (all.mean_final_distance - whole.mean_final_distance).abs();
    assert!(d < 1e-9, "{all:?} vs {whole:?}");
    // Another epoch's seeds give other episodes: the check really follows the epoch.
    let other = evaluate(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch + 1,
        40,
        &mut scratch,
    );
    assert_ne!(other.mean_final_distance, whole.mean_final_distance);
    // The confirmation: 20 episodes on seeds of their own, none of the check's or the test's.
    let confirm = checked.confirm.expect("a passing check is confirmed");
    assert_eq!(confirm.episodes, 20);
    let first20 = evaluate(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        20,
        &mut scratch,
    );
    assert_ne!(confirm.mean_final_distance, first20.mean_final_distance);
    let again = rule.check(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        &own,
        &mut scratch,
    );
    assert_eq!(
        again.confirm,
        Some(confirm),
        "a confirmation is deterministic"
    );
    assert!(rule.outcome(&checked, 0.0).solved);
    // A rule without one asks none.
    let alone = SolveRule { confirm: 0, ..rule };
    let c = alone.check(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        &own,
        &mut scratch,
    );
    assert_eq!((c.check, c.confirm), (all, None));
}

#[test]
fn ninety_of_a_hundred_is_solved_and_a_solved_run_is_not_checked_again() {
    let rule = SolveRule {
        episodes: 100,
        success: 0.9,
        confirm: 0,
    };
    let rate = |s: f64| EvalResult::from_counts(100, (s * 100.0).round() as usize, 0.0);
    let checked = |check: EvalResult, confirm: Option<EvalResult>| Checked { check, confirm };
    let of = |episodes, successes| EvalResult::from_counts(episodes, successes, 0.0);
    assert!(rule.wants_check(false, &rate(0.9)));
    assert!(!rule.wants_check(false, &rate(0.8)));
    assert!(!rule.wants_check(true, &rate(1.0)));
    let off = SolveRule {
        episodes: 0,
        ..rule
    };
    assert!(!off.wants_check(false, &rate(1.0)));
    // 9 of 10, then 81 of 90: 90 of 100, at the bar.
    let c = rule.outcome(&checked(of(10, 9).and(&of(90, 81)), None), 12.5);
    assert!(c.solved && c.episodes == 100 && c.wall_s == 12.5, "{c:?}");
    assert!(!rule.outcome(&checked(of(100, 89), None), 1.0).solved);
    // A check that stopped early did not pass, whatever the rate over the episodes it ran.
    assert!(!rule.outcome(&checked(of(60, 57), None), 1.0).solved);
    // With a confirmation asked for: solved only when it too reaches the bar over all of its.
    let confirming = SolveRule {
        confirm: 100,
        ..rule
    };
    let pass = of(100, 95);
    for (confirm, solved) in [
        (Some(of(100, 90)), true),
        (Some(of(100, 89)), false),
        (Some(of(11, 0)), false),
        (None, false),
    ] {
        let c = confirming.outcome(&checked(pass, confirm), 3.0);
        assert_eq!(c.solved, solved, "{confirm:?}: {c:?}");
        assert_eq!(
            (c.episodes, c.success_rate),
            (100, 0.95),
            "the check's own record stays"
        );
        assert_eq!(c.confirm.map(|k| k.episodes), confirm.map(|k| k.episodes));
    }
}

#[test]
fn a_check_that_can_no_longer_pass_stops_at_the_failure_that_decides_it() {
    let Untrained {
        mut env,
        mut policy,
        norm,
        mut rng,
        mut scratch,
    } = Untrained::reach(5);
    let (epoch, total, own_n) = (3, 40, 10);
    // Each episode's outcome, from one plain test of all 40 (the last is_success it reported).
    let mut success = vec![false; total];
    evaluate_observed(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        total,
        &mut scratch,
        &mut |_, i, s| success[i] = s,
    );
    let failures_at: Vec<usize> = (0..total).filter(|&i| !success[i]).collect();
    let own_failures = failures_at.iter().filter(|&&i| i < own_n).count();
    // A bar that leaves room for the epoch's own failures and 3 more: the check must stop right
    // after the 4th failure past its own test.
    let allowed = own_failures + 3;
    let decisive = *failures_at
        .get(allowed)
        .expect("an untrained policy fails more than that in 40 Reach episodes");
    let rule = SolveRule {
        episodes: total,
        success: (total - allowed) as f64 / total as f64,
        confirm: 100,
    };
    let own = evaluate(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        own_n,
        &mut scratch,
    );
    let checked = rule.check(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        &own,
        &mut scratch,
    );
    assert_eq!(checked.confirm, None, "a failed check is not confirmed");
    let r = checked.check;
    assert_eq!(r.episodes, decisive + 1, "failures at {failures_at:?}");
    let successes = (0..r.episodes).filter(|&i| success[i]).count();
    assert_eq!(r.successes, successes);
    assert!((r.success_rate - successes as f64 / r.episodes as f64).abs() < 1e-12);
    assert!(!rule.outcome(&checked, 0.0).solved);
}
