//! The solve check: its episodes continue the epoch's own test with the same seeds, so a
//! 10-episode test plus the check's 90 is exactly the 100-episode test of those weights.

use agents::{Agent, AgentConfig, Algo};
use evaluator::{evaluate, EvalResult, SolveRule};
use fetch_env::{Assets, FetchEnv, Task};
use rand::SeedableRng;
use replay::{Episode, EpisodeShape, Normalizers, ReplayConfig};

#[test]
fn a_check_after_the_epochs_test_equals_one_test_of_all_its_episodes() {
    let assets = Assets::locate().expect("Fetch assets (scripts/setup.sh)");
    let task = Task::Reach;
    let mut env = FetchEnv::new(task, &assets).unwrap();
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
    let mut policy = Agent::new(cfg, 3).unwrap().policy();
    let norm = Normalizers::new(&shape, &ReplayConfig::default());
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    let mut scratch = Episode::with_shape(shape);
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

    let rule = SolveRule {
        episodes: 40,
        success: 0.0001,
    };
    let (episodes, all) = rule.check(
        &mut env,
        &mut policy,
        &norm,
        &mut rng,
        epoch,
        &own,
        10,
        &mut scratch,
    );
    assert_eq!(episodes, 40);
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
}

#[test]
fn ninety_of_a_hundred_is_solved_and_a_solved_run_is_not_checked_again() {
    let rule = SolveRule {
        episodes: 100,
        success: 0.9,
    };
    let rate = |s| EvalResult {
        success_rate: s,
        mean_final_distance: 0.0,
    };
    assert!(rule.wants_check(false, &rate(0.9)));
    assert!(!rule.wants_check(false, &rate(0.8)));
    assert!(!rule.wants_check(true, &rate(1.0)));
    let off = SolveRule {
        episodes: 0,
        ..rule
    };
    assert!(!off.wants_check(false, &rate(1.0)));
    // 9 of 10, then 81 of 90: 90 of 100, at the bar.
    let c = rule.outcome((100, rate((9.0 + 81.0) / 100.0)), 12.5);
    assert!(c.solved && c.episodes == 100 && c.wall_s == 12.5);
    assert!(!rule.outcome((100, rate(0.89)), 1.0).solved);
}
