//! Wire records round-trip exactly, and every kind of malformed record is refused with a reason.

use fetch_env::Task;
use replay::{Episode, EpisodeShape};
use transport::wire::{
    episode_len, EpisodeRecord, EpochStats, EvalRecord, StatusRecord, WeightsRecord, WireError,
};

const SHAPE: EpisodeShape = EpisodeShape {
    steps: 50,
    obs_dim: 25,
    goal_dim: 3,
    action_dim: 4,
};

fn record() -> EpisodeRecord {
    let t = SHAPE.steps;
    let e = Episode {
        obs: (0..(t + 1) * 25).map(|i| i as f32 * 0.01).collect(),
        achieved: (0..(t + 1) * 3).map(|i| i as f32 * 0.02).collect(),
        desired: vec![1.3; t * 3],
        actions: (0..t * 4).map(|i| ((i as f32) * 0.1).sin()).collect(),
        success: (0..t).map(|i| (i % 7 == 0) as u8 as f32).collect(),
    };
    EpisodeRecord {
        run_id: 7,
        actor_id: 3,
        weight_version: 11,
        task: None,
        seed: 99,
        sequence: 4,
        shape: None,
        episode: e,
    }
}

#[test]
fn episode_round_trip() {
    let rec = record();
    let mut bytes = Vec::new();
    rec.encode(Task::Push, &SHAPE, &mut bytes);
    assert_eq!(bytes.len(), episode_len(&SHAPE));
    let mut back = EpisodeRecord::default();
    back.decode_into(&bytes, Task::Push, &SHAPE).unwrap();
    assert_eq!(back.episode, rec.episode);
    assert_eq!(
        (
            back.run_id,
            back.actor_id,
            back.weight_version,
            back.seed,
            back.sequence
        ),
        (7, 3, 11, 99, 4)
    );
    assert_eq!(back.task, Some(Task::Push));
}

#[test]
fn malformed_episodes_are_refused() {
    let mut bytes = Vec::new();
    record().encode(Task::Push, &SHAPE, &mut bytes);
    let mut out = EpisodeRecord::default();
    let decode = |b: &[u8], out: &mut EpisodeRecord| out.decode_into(b, Task::Push, &SHAPE);

    assert!(matches!(
        decode(&bytes[..10], &mut out),
        Err(WireError::Truncated { .. })
    ));
    let mut b = bytes.clone();
    b[0] = b'X';
    assert!(matches!(decode(&b, &mut out), Err(WireError::Magic { .. })));
    let mut b = bytes.clone();
    b[4] = 9;
    assert!(matches!(
        decode(&b, &mut out),
        Err(WireError::Version { found: 9 })
    ));
    let mut b = bytes.clone();
    b.push(0);
    assert!(matches!(
        decode(&b, &mut out),
        Err(WireError::Length { .. })
    ));
    // Wrong dimensions: an episode of another obs_dim.
    let other = EpisodeShape {
        obs_dim: 10,
        ..SHAPE
    };
    let mut r = record();
    r.episode.obs.truncate((SHAPE.steps + 1) * 10);
    let mut b = Vec::new();
    r.encode(Task::Push, &other, &mut b);
    assert!(matches!(decode(&b, &mut out), Err(WireError::Shape { .. })));
    // Another task.
    let mut b = Vec::new();
    record().encode(Task::Slide, &SHAPE, &mut b);
    assert!(matches!(decode(&b, &mut out), Err(WireError::Invalid(_))));
    // NaN and infinity anywhere.
    for field in 0..3 {
        let mut r = record();
        match field {
            0 => r.episode.obs[5] = f32::NAN,
            1 => r.episode.achieved[0] = f32::INFINITY,
            _ => r.episode.actions[3] = f32::NAN,
        }
        let mut b = Vec::new();
        r.encode(Task::Push, &SHAPE, &mut b);
        assert!(
            matches!(decode(&b, &mut out), Err(WireError::NotFinite { .. })),
            "field {field}"
        );
    }
    // Actions out of range and non-binary success flags.
    let mut r = record();
    r.episode.actions[0] = 1.5;
    let mut b = Vec::new();
    r.encode(Task::Push, &SHAPE, &mut b);
    assert!(matches!(decode(&b, &mut out), Err(WireError::Invalid(_))));
    let mut r = record();
    r.episode.success[2] = 0.5;
    r.encode(Task::Push, &SHAPE, &mut b);
    assert!(matches!(decode(&b, &mut out), Err(WireError::Invalid(_))));
    // Random garbage of the right length.
    let garbage: Vec<u8> = (0..bytes.len()).map(|i| (i * 31 % 251) as u8).collect();
    assert!(decode(&garbage, &mut out).is_err());
}

fn weights() -> WeightsRecord {
    let sizes = vec![28u32, 16, 4];
    let n = (28 + 1) * 16 + (16 + 1) * 4;
    WeightsRecord {
        run_id: 5,
        version: 42,
        algo: 1,
        updates: 4000,
        epoch: 2,
        stop: false,
        sizes,
        params: (0..n).map(|i| i as f32 * 1e-3).collect(),
        obs_mean: vec![0.5; 25],
        obs_std: vec![2.0; 25],
        goal_mean: vec![1.0; 3],
        goal_std: vec![0.1; 3],
        stats: EpochStats {
            env_steps: 5000,
            episodes: 100,
            wall_s: 12.5,
            critic_loss: 0.1,
            actor_loss: 2.0,
            q_mean: -3.0,
            alpha: f64::NAN,
            policy_lag: 12.5,
        },
        actor_episodes: vec![
            transport::wire::ActorEpisodes {
                actor_id: 0,
                episodes: 60,
            },
            transport::wire::ActorEpisodes {
                actor_id: 7,
                episodes: 40,
            },
        ],
    }
}

#[test]
fn weights_round_trip_and_refusals() {
    let w = weights();
    let mut bytes = Vec::new();
    w.encode(&mut bytes);
    let mut back = WeightsRecord::default();
    back.decode_into(&bytes).unwrap();
    assert!(back.stats.alpha.is_nan());
    let mut w2 = w.clone();
    w2.stats.alpha = 0.0;
    back.stats.alpha = 0.0;
    assert_eq!(back, w2);

    let mut bad = w.clone();
    bad.params.pop();
    bad.encode(&mut bytes);
    assert!(
        back.decode_into(&bytes).is_err(),
        "parameter count must match the sizes"
    );
    let mut bad = w.clone();
    bad.params[3] = f32::NAN;
    bad.encode(&mut bytes);
    assert!(matches!(
        back.decode_into(&bytes),
        Err(WireError::NotFinite {
            field: "params",
            ..
        })
    ));
    let mut bad = w.clone();
    bad.obs_std[0] = 0.0;
    bad.encode(&mut bytes);
    assert!(back.decode_into(&bytes).is_err());
}

#[test]
fn small_records_round_trip() {
    let e = EvalRecord {
        run_id: 1,
        epoch: 3,
        weight_version: 9,
        episodes: 10,
        success_rate: 0.7,
        mean_final_distance: 0.04,
    };
    let mut b = Vec::new();
    e.encode(&mut b);
    assert_eq!(b.len(), EvalRecord::LEN);
    assert_eq!(EvalRecord::decode(&b).unwrap(), e);
    let s = StatusRecord {
        run_id: 1,
        epoch: 2,
        epochs: 10,
        env_steps: 500,
        last_success: 0.5,
        ..Default::default()
    };
    s.encode(&mut b);
    assert_eq!(StatusRecord::decode(&b).unwrap(), s);
    assert!(StatusRecord::decode(&b[..b.len() - 1]).is_err());
}
