//! An actor never dies on what it receives: a corrupt weights record is refused, counted and
//! skipped, and the actor goes on with the weights it has (issue 11). And what it sends starts
//! as its options say (grasped starts).

use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use actor::{ActorOptions, ActorReport};
use fetch_env::{Assets, RewardType, Task};
use replay::EpisodeShape;
use transport::wire::{EpisodeRecord, WeightsRecord, ALGO_DDPG};
use transport::{ActorLink, TransportError};

/// A link that hands out a script of weights records, one per poll, and keeps the episodes.
#[derive(Default)]
struct ScriptedLink {
    script: Vec<Vec<u8>>,
    episodes: u64,
    sent: Vec<Vec<u8>>,
}

impl ActorLink for ScriptedLink {
    fn send_episode(&mut self, _sequence: u64, record: &[u8]) -> Result<(), TransportError> {
        self.episodes += 1;
        self.sent.push(record.to_vec());
        Ok(())
    }
    fn poll_weights(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, TransportError> {
        if self.script.is_empty() {
            return Ok(false);
        }
        f(&self.script.remove(0));
        Ok(true)
    }
    fn throttled_ms(&self) -> u64 {
        0
    }
    fn kind(&self) -> transport::TransportKind {
        transport::TransportKind::Iceoryx2
    }
}

fn weights(version: u64, stop: bool) -> Vec<u8> {
    weights_for(Task::Reach, version, stop)
}

fn weights_for(task: Task, version: u64, stop: bool) -> Vec<u8> {
    let (obs, goal) = (task.obs_dim(), fetch_env::GOAL_DIM);
    let sizes = vec![(obs + goal) as u32, 8, fetch_env::ACTION_DIM as u32];
    let params = sizes
        .windows(2)
        .map(|w| (w[0] as usize + 1) * w[1] as usize)
        .sum();
    let rec = WeightsRecord {
        version,
        stop,
        algo: ALGO_DDPG,
        sizes,
        params: vec![0.01; params],
        obs_mean: vec![0.0; obs],
        obs_std: vec![1.0; obs],
        goal_mean: vec![0.0; goal],
        goal_std: vec![1.0; goal],
        ..Default::default()
    };
    let mut b = Vec::new();
    rec.encode(&mut b);
    b
}

#[test]
fn corrupt_weights_records_are_refused_and_the_actor_goes_on() {
    let assets = Assets::locate().expect("Fetch assets (scripts/fetch-assets.sh)");
    let good = weights(1, false);
    let mut truncated = weights(2, false);
    truncated.truncate(truncated.len() / 2);
    let mut link = ScriptedLink {
        // Before the first weights, after the first episode, then the run's stop.
        script: vec![b"not weights".to_vec(), good, truncated, weights(3, true)],
        ..Default::default()
    };
    let opts = ActorOptions {
        run_id: 0,
        actor_id: 0,
        task: Task::Reach,
        reward_type: RewardType::Sparse,
        grasped_starts: 0.0,
        seed: 0,
        envs: 1,
        noise_eps: 0.2,
        random_eps: 0.3,
        replay: replay::ReplayConfig::default(),
    };
    let report: ActorReport =
        actor::run(&mut link, &opts, &assets, Arc::new(AtomicBool::new(false)))
            .expect("the actor survives corrupt records");
    assert_eq!(report.refused_weights, 2);
    assert!(report.run_finished, "the stop record after them was obeyed");
    assert_eq!(report.episodes, 2, "one episode after each usable poll");
    assert_eq!(link.episodes, 2);
    assert_eq!(report.weight_updates, 2, "the first weights and the stop's");
}

/// Grasped starts reach the episodes an actor sends: with a share of 1 every episode begins with
/// the object at the grip site, lifted off the table; with 0, on the table away from it.
#[test]
fn the_episodes_sent_start_grasped_as_the_options_say() {
    let assets = Assets::locate().expect("Fetch assets (scripts/fetch-assets.sh)");
    let task = Task::PickAndPlace;
    let shape = EpisodeShape {
        steps: fetch_env::MAX_EPISODE_STEPS,
        obs_dim: task.obs_dim(),
        goal_dim: fetch_env::GOAL_DIM,
        action_dim: fetch_env::ACTION_DIM,
    };
    for share in [1.0, 0.0] {
        let mut link = ScriptedLink {
            script: (1..=4).map(|v| weights_for(task, v, v == 4)).collect(),
            ..Default::default()
        };
        let opts = ActorOptions {
            run_id: 0,
            actor_id: 0,
            task,
            reward_type: RewardType::Sparse,
            grasped_starts: share,
            seed: 0,
            envs: 1,
            noise_eps: 0.2,
            random_eps: 0.3,
            replay: replay::ReplayConfig::default(),
        };
        actor::run(&mut link, &opts, &assets, Arc::new(AtomicBool::new(false))).unwrap();
        assert_eq!(link.sent.len(), 3);
        for bytes in &link.sent {
            let mut rec = EpisodeRecord {
                episode: replay::Episode::with_shape(shape),
                ..Default::default()
            };
            rec.decode_into(bytes, task, &shape).unwrap();
            let first = &rec.episode.obs[..shape.obs_dim];
            let grip_to_object = first[6..9].iter().map(|x| x * x).sum::<f32>().sqrt();
            let held = grip_to_object < 0.01;
            assert_eq!(
                held,
                share == 1.0,
                "share {share}: {grip_to_object} m from the grip"
            );
        }
    }
}
