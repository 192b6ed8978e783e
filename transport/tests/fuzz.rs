//! A bounded fuzz run of the record decoders on stable Rust: valid records mutated at random (bit
//! flips, byte overwrites, truncation, extension, spliced headers) and pure noise. The decoders
//! must refuse or accept — never panic, never accept a record with a non-finite value. (cargo-fuzz
//! needs a nightly toolchain, which this project's machines do not have.)

use fetch_env::Task;
use rand::{Rng, SeedableRng};
use replay::{Episode, EpisodeShape};
use transport::wire::{EpisodeRecord, EvalRecord, StatusRecord, WeightsRecord};

const SHAPE: EpisodeShape = EpisodeShape {
    steps: 50,
    obs_dim: 25,
    goal_dim: 3,
    action_dim: 4,
};

fn valid_episode() -> Vec<u8> {
    let t = SHAPE.steps;
    let e = Episode {
        obs: (0..(t + 1) * 25).map(|i| (i as f32).sin()).collect(),
        achieved: (0..(t + 1) * 3).map(|i| (i as f32).cos()).collect(),
        desired: vec![1.0; t * 3],
        actions: (0..t * 4).map(|i| ((i as f32) * 0.3).sin()).collect(),
        success: (0..t).map(|i| (i % 2) as f32).collect(),
    };
    let rec = EpisodeRecord {
        episode: e,
        ..Default::default()
    };
    let mut b = Vec::new();
    rec.encode(Task::Push, &SHAPE, &mut b);
    b
}

fn valid_weights() -> Vec<u8> {
    let w = WeightsRecord {
        sizes: vec![28, 8, 4],
        params: vec![0.5; 29 * 8 + 9 * 4],
        obs_mean: vec![0.0; 25],
        obs_std: vec![1.0; 25],
        goal_mean: vec![0.0; 3],
        goal_std: vec![1.0; 3],
        ..Default::default()
    };
    let mut b = Vec::new();
    w.encode(&mut b);
    b
}

fn mutate(rng: &mut rand_pcg::Pcg64, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    for _ in 0..rng.gen_range(1..6) {
        match rng.gen_range(0..5) {
            0 if !b.is_empty() => {
                let i = rng.gen_range(0..b.len());
                b[i] ^= 1 << rng.gen_range(0..8);
            }
            1 if !b.is_empty() => {
                let i = rng.gen_range(0..b.len());
                b[i] = rng.gen();
            }
            2 => b.truncate(rng.gen_range(0..=b.len())),
            3 => b.extend((0..rng.gen_range(1..64)).map(|_| rng.gen::<u8>())),
            _ if b.len() > 40 => {
                // Overwrite a header field region (dimensions, counts).
                let i = rng.gen_range(0..40);
                b[i] = rng.gen();
            }
            _ => {}
        }
    }
    b
}

#[test]
fn decoders_never_panic_on_mutated_or_random_input() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xf022);
    let (ep, w) = (valid_episode(), valid_weights());
    let mut out = EpisodeRecord::default();
    let mut wout = WeightsRecord::default();
    let (mut accepted, mut refused) = (0usize, 0usize);
    for i in 0..60_000 {
        let input = match i % 4 {
            0 | 1 => mutate(&mut rng, &ep),
            2 => mutate(&mut rng, &w),
            _ => (0..rng.gen_range(0..512))
                .map(|_| rng.gen::<u8>())
                .collect(),
        };
        match out.decode_into(&input, Task::Push, &SHAPE) {
            Ok(()) => {
                accepted += 1;
                assert!(out
                    .episode
                    .obs
                    .iter()
                    .chain(&out.episode.actions)
                    .all(|v| v.is_finite()));
                assert!(out.episode.actions.iter().all(|a| (-1.0..=1.0).contains(a)));
            }
            Err(_) => refused += 1,
        }
        if wout.decode_into(&input).is_ok() {
            assert!(wout.params.iter().all(|v| v.is_finite()));
            assert!(wout.obs_std.iter().all(|&s| s > 0.0));
        }
        let _ = EvalRecord::decode(&input);
        let _ = StatusRecord::decode(&input);
    }
    assert!(
        refused > 40_000,
        "mutations must mostly be refused ({refused} refused, {accepted} accepted)"
    );
    assert!(accepted > 0, "payload-only mutations of finite values stay valid; none accepted means the fuzzer is broken");
}
