//! HER sampling against its closed-form distribution, reward recomputation, ring behaviour and
//! refusal of malformed episodes.

use fetch_env::{GoalReward, RewardType};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use replay::{her_indices, Episode, EpisodeError, EpisodeShape, RawBatch, ReplayBuffer, Returns};

const SHAPE: EpisodeShape = EpisodeShape {
    steps: 50,
    obs_dim: 4,
    goal_dim: 3,
    action_dim: 2,
};
const SPARSE: GoalReward = GoalReward {
    distance_threshold: 0.05,
    reward_type: RewardType::Sparse,
};
const ONE_STEP: Returns = Returns {
    n_step: 1,
    gamma: 0.98,
};

/// An episode whose achieved goal at step k is (k·0.01 + id, 0, 0): the goal identifies its step.
fn episode(id: f32) -> Episode {
    let t = SHAPE.steps;
    let mut e = Episode::default();
    for k in 0..=t {
        e.obs.extend([k as f32, id, 0.0, 0.0]);
        e.achieved.extend([k as f32 * 0.01 + id, 0.0, 0.0]);
    }
    for k in 0..t {
        e.desired.extend([1000.0 + id, 0.0, 0.0]);
        e.actions.extend([k as f32, -(k as f32)]);
        e.success.push(0.0);
    }
    e
}

#[test]
fn future_indices_are_uniform_over_the_rest_of_the_episode() {
    let mut rng = Pcg64::seed_from_u64(1);
    let steps = 50;
    let n = 400_000;
    let (mut relabelled, mut t_counts) = (0usize, vec![0usize; steps]);
    // For t = 40: future_t must be uniform on {41, …, 50} (10 values).
    let mut at_40 = vec![0usize; steps + 1];
    for _ in 0..n {
        let (t, f) = her_indices(&mut rng, steps, 0.8);
        t_counts[t] += 1;
        if let Some(f) = f {
            assert!(f > t && f <= steps, "future {f} for t {t}");
            relabelled += 1;
            if t == 40 {
                at_40[f] += 1;
            }
        }
    }
    let frac = relabelled as f64 / n as f64;
    assert!((frac - 0.8).abs() < 0.005, "relabel fraction {frac}");
    for (t, &c) in t_counts.iter().enumerate() {
        let expect = n as f64 / steps as f64;
        assert!(
            (c as f64 - expect).abs() < 5.0 * expect.sqrt(),
            "t = {t}: {c}"
        );
    }
    let total: usize = at_40.iter().sum();
    for (f, &count) in at_40.iter().enumerate().take(steps + 1).skip(41) {
        let expect = total as f64 / 10.0;
        assert!(
            (count as f64 - expect).abs() < 5.0 * expect.sqrt(),
            "future {f}: {count} of {total}"
        );
    }
    assert_eq!(at_40[..41].iter().sum::<usize>(), 0);
}

#[test]
fn sampled_rows_are_consistent_and_rewards_recomputed() {
    let mut buf = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps);
    for id in 0..3 {
        buf.store(&episode(id as f32 * 10.0)).unwrap();
    }
    let mut rng = Pcg64::seed_from_u64(2);
    let mut out = RawBatch::new(4096, &SHAPE);
    buf.sample(&mut rng, 0.8, &SPARSE, ONE_STEP, &mut out);
    let mut relabelled = 0;
    let mut zero_rewards = 0;
    for i in 0..out.rows {
        let t = out.obs[i * 4] as usize;
        let id = out.obs[i * 4 + 1];
        assert_eq!(out.next_obs[i * 4], (t + 1) as f32, "next obs is step t+1");
        assert_eq!(out.next_obs[i * 4 + 1], id, "same episode");
        assert_eq!(out.actions[i * 2], t as f32);
        let ag_next = out.achieved_next[i * 3];
        assert!((ag_next - ((t + 1) as f32 * 0.01 + id)).abs() < 1e-6);
        let g = out.goal[i * 3];
        if g < 999.0 {
            relabelled += 1;
            let step = ((g - id) / 0.01).round() as usize;
            assert!(
                step > t && step <= SHAPE.steps,
                "relabelled goal from step {step}, t = {t}"
            );
        }
        // Reward from the relabelled goal: 0 iff |ag_next − g| ≤ 0.05.
        let d = (f64::from(ag_next) - f64::from(g)).abs();
        assert_eq!(
            out.rewards[i],
            if d > 0.05 { -1.0 } else { 0.0 },
            "row {i}: d = {d}"
        );
        zero_rewards += (out.rewards[i] == 0.0) as usize;
        assert_eq!(out.discounts[i], 0.98_f32, "one-step rows bootstrap with γ");
    }
    let frac = relabelled as f64 / out.rows as f64;
    assert!((frac - 0.8).abs() < 0.03, "{frac}");
    assert!(zero_rewards > 0, "HER must create successes");
}

/// The n-step row recomputed from the episode alone: Σ_{j<k} γ^j r(ag_{t+1+j}, g), k = min(n, T − t).
fn n_step_reference(id: f32, t: usize, goal: f64, n: usize, gamma: f64) -> (f64, usize) {
    let k = n.min(SHAPE.steps - t);
    let sum = (0..k)
        .map(|j| {
            let ag = ((t + 1 + j) as f32 * 0.01 + id) as f64;
            let r = if (ag - goal).abs() > 0.05 { -1.0 } else { 0.0 };
            gamma.powi(j as i32) * r
        })
        .sum();
    (sum, k)
}

#[test]
fn n_step_rows_sum_rewards_against_their_goal_and_bootstrap_k_steps_on() {
    let mut buf = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps);
    for id in 0..3 {
        buf.store(&episode(id as f32 * 10.0)).unwrap();
    }
    let (n, gamma) = (3, 0.98);
    let mut rng = Pcg64::seed_from_u64(4);
    let mut out = RawBatch::new(8192, &SHAPE);
    let returns = Returns { n_step: n, gamma };
    buf.sample(&mut rng, 0.8, &SPARSE, returns, &mut out);
    let (mut partial, mut truncated) = (0, 0);
    for i in 0..out.rows {
        let t = out.obs[i * 4] as usize;
        let id = out.obs[i * 4 + 1];
        let g = f64::from(out.goal[i * 3]);
        let (sum, k) = n_step_reference(id, t, g, n, gamma);
        assert!(
            (f64::from(out.rewards[i]) - sum).abs() < 1e-5,
            "row {i}: t {t}, goal {g}"
        );
        assert_eq!(
            out.next_obs[i * 4],
            (t + k) as f32,
            "row {i}: bootstrap from t + k"
        );
        assert_eq!(out.next_obs[i * 4 + 1], id, "same episode");
        let d = f64::from(out.discounts[i]) - gamma.powi(k as i32);
        assert!(d.abs() < 1e-6, "row {i}: discount for k = {k}");
        let ag_next = out.achieved_next[i * 3];
        assert!(
            (ag_next - ((t + 1) as f32 * 0.01 + id)).abs() < 1e-6,
            "still step t+1"
        );
        partial += (sum < 0.0 && sum > -(1.0 + gamma + gamma * gamma) + 1e-9) as usize;
        truncated += (k < n) as usize;
    }
    // Both kinds of row the sum must handle occur: a success inside the window, and the episode end.
    assert!(
        partial > 0,
        "no row reached its goal inside the 3-step window"
    );
    assert!(truncated > 0, "no row was cut short by the episode's end");
}

#[test]
fn one_step_returns_are_n_step_with_n_of_one() {
    let mut buf = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps);
    buf.store(&episode(0.0)).unwrap();
    let mut a = RawBatch::new(512, &SHAPE);
    let mut b = RawBatch::new(512, &SHAPE);
    buf.sample(&mut Pcg64::seed_from_u64(5), 0.8, &SPARSE, ONE_STEP, &mut a);
    let two = Returns {
        n_step: 2,
        gamma: 0.98,
    };
    buf.sample(&mut Pcg64::seed_from_u64(5), 0.8, &SPARSE, two, &mut b);
    // Same draws: the same rows, goals and first step; only the sum and the bootstrap differ.
    assert_eq!(a.obs, b.obs);
    assert_eq!(a.goal, b.goal);
    assert_eq!(a.achieved_next, b.achieved_next);
    assert_ne!(a.next_obs, b.next_obs);
}

#[test]
fn ring_overwrites_the_oldest_episode() {
    let mut buf = ReplayBuffer::new(SHAPE, 2 * SHAPE.steps);
    for id in 0..5 {
        buf.store(&episode(id as f32)).unwrap();
    }
    assert_eq!(buf.episodes(), 2);
    assert_eq!(buf.transitions(), 100);
    assert_eq!(buf.stored(), 5);
    let mut rng = Pcg64::seed_from_u64(3);
    let mut out = RawBatch::new(256, &SHAPE);
    buf.sample(&mut rng, 0.0, &SPARSE, ONE_STEP, &mut out);
    for i in 0..out.rows {
        let id = out.obs[i * 4 + 1];
        assert!(
            id == 3.0 || id == 4.0,
            "only the two newest episodes remain, got {id}"
        );
    }
}

#[test]
fn malformed_episodes_are_refused_without_changing_the_buffer() {
    let mut buf = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps);
    let mut short = episode(0.0);
    short.actions.pop();
    assert!(matches!(
        buf.store(&short),
        Err(EpisodeError::Length {
            field: "actions",
            ..
        })
    ));
    let mut nan = episode(0.0);
    nan.obs[17] = f32::NAN;
    assert_eq!(
        buf.store(&nan),
        Err(EpisodeError::NotFinite {
            field: "obs",
            index: 17
        })
    );
    assert_eq!(buf.stored(), 0);
    buf.store(&episode(1.0)).unwrap();
    assert_eq!(buf.stored(), 1);
}
