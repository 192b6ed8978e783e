//! Energy-based prioritisation (EBP) in the replay: episodes are drawn in proportion to
//! energy^(1 / (temperature + 0.01)), an episode whose object never moved is never drawn, the
//! weights follow the ring's overwrites and a restore, and without EBP the draw stays uniform.

use fetch_env::{GoalReward, RewardType};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use replay::{
    trajectory_energy, EnergyPriority, Episode, EpisodeShape, RawBatch, ReplayBuffer, Returns,
    STEP_SECONDS,
};

const SHAPE: EpisodeShape = EpisodeShape {
    steps: 50,
    obs_dim: 2,
    goal_dim: 3,
    action_dim: 1,
};
const SPARSE: GoalReward = GoalReward {
    distance_threshold: 0.05,
    reward_type: RewardType::Sparse,
};
const ONE_STEP: Returns = Returns {
    n_step: 1,
    gamma: 0.98,
};
const EBP: EnergyPriority = EnergyPriority {
    clip: 0.5,
    temperature: 1.0,
};

/// An episode whose observations carry `id`, and whose object is pushed 2 cm along x at each
/// step in `pushes` (then at rest again): each push gains ½ · (0.02 / 0.04)² = 0.125 J.
fn episode(id: f32, pushes: &[usize]) -> Episode {
    let mut e = Episode::default();
    let mut x = 1.3f32;
    for k in 0..=SHAPE.steps {
        if pushes.contains(&k) {
            x += 0.02;
        }
        e.obs.extend([id, k as f32]);
        e.achieved.extend([x, 0.75, 0.42]);
    }
    for _ in 0..SHAPE.steps {
        e.desired.extend([1.4, 0.75, 0.42]);
        e.actions.push(0.0);
        e.success.push(0.0);
    }
    e
}

/// How many of `draws` batches' rows came from each episode id (0..ids).
fn shares(buf: &ReplayBuffer, ids: usize, draws: usize, seed: u64) -> Vec<f64> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut out = RawBatch::new(1024, &SHAPE);
    let mut counts = vec![0usize; ids];
    for _ in 0..draws {
        buf.sample(&mut rng, 0.8, &SPARSE, ONE_STEP, &mut out);
        for row in out.obs.chunks_exact(SHAPE.obs_dim) {
            counts[row[0] as usize] += 1;
        }
    }
    let total = (draws * 1024) as f64;
    counts.iter().map(|&c| c as f64 / total).collect()
}

#[test]
fn the_test_episodes_have_the_energy_they_are_built_with() {
    let energy = |pushes: &[usize]| trajectory_energy(&episode(0.0, pushes).achieved, 3, 0.5);
    assert_eq!(energy(&[]), 0.0);
    let one = 0.5 * (0.02f64 / STEP_SECONDS).powi(2);
    assert!((energy(&[10]) - one).abs() < 1e-5);
    assert!((energy(&[10, 30]) - 2.0 * one).abs() < 1e-5);
}

#[test]
fn episodes_are_drawn_in_proportion_to_their_weight_and_never_when_still() {
    let mut buf = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps).with_energy_priority(Some(EBP));
    for e in [
        episode(0.0, &[]),
        episode(1.0, &[10]),
        episode(2.0, &[10, 30]),
    ] {
        buf.store(&e).unwrap();
    }
    let got = shares(&buf, 3, 40, 1);
    let w = |e: f64| EBP.weight(e);
    let (a, b) = (w(0.125), w(0.25));
    assert_eq!(got[0], 0.0, "the still episode was drawn");
    let want = a / (a + b);
    // 40 960 draws: the share's standard error is ~0.0023.
    assert!((got[1] - want).abs() < 0.012, "{} against {want}", got[1]);
    // Without EBP the same buffer's episodes are drawn alike.
    let mut plain = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps);
    for e in [
        episode(0.0, &[]),
        episode(1.0, &[10]),
        episode(2.0, &[10, 30]),
    ] {
        plain.store(&e).unwrap();
    }
    for s in shares(&plain, 3, 40, 1) {
        assert!((s - 1.0 / 3.0).abs() < 0.012, "{s}");
    }
}

#[test]
fn a_buffer_of_still_episodes_is_drawn_uniformly() {
    let mut buf = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps).with_energy_priority(Some(EBP));
    for id in 0..4 {
        buf.store(&episode(id as f32, &[])).unwrap();
    }
    for s in shares(&buf, 4, 20, 2) {
        assert!((s - 0.25).abs() < 0.015, "{s}");
    }
}

#[test]
fn an_overwritten_slot_takes_its_new_episodes_weight() {
    // Three slots: the pushed episode in slot 0 is overwritten by a still one.
    let mut buf = ReplayBuffer::new(SHAPE, 3 * SHAPE.steps).with_energy_priority(Some(EBP));
    for e in [episode(0.0, &[5]), episode(1.0, &[]), episode(2.0, &[10])] {
        buf.store(&e).unwrap();
    }
    let before = shares(&buf, 4, 10, 3);
    assert!((before[0] - 0.5).abs() < 0.03, "{before:?}");
    buf.store(&episode(3.0, &[])).unwrap();
    let after = shares(&buf, 4, 10, 3);
    assert_eq!(after, vec![0.0, 0.0, 1.0, 0.0]);
}

#[test]
fn a_restored_buffer_draws_as_the_one_it_was_saved_from() {
    let mut buf = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps).with_energy_priority(Some(EBP));
    for (id, pushes) in [(0.0, vec![3]), (1.0, vec![]), (2.0, vec![4, 9, 20])] {
        buf.store(&episode(id, &pushes)).unwrap();
    }
    let (o, a, d, act, stored) = buf.raw();
    let mut back = ReplayBuffer::new(SHAPE, 10 * SHAPE.steps).with_energy_priority(Some(EBP));
    back.restore(o.to_vec(), a.to_vec(), d.to_vec(), act.to_vec(), stored);
    let draw = |b: &ReplayBuffer| {
        let mut out = RawBatch::new(256, &SHAPE);
        b.sample(
            &mut Pcg64::seed_from_u64(9),
            0.8,
            &SPARSE,
            ONE_STEP,
            &mut out,
        );
        out.obs
    };
    let first = draw(&buf);
    assert_eq!(first, draw(&back));
    assert!(first.chunks_exact(2).all(|row| row[0] != 1.0));
}
