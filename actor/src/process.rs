//! The actor process: K environments, the latest weights, episodes streamed to the learner.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use agents::ActMode;
use fetch_env::{Assets, FetchEnv, RewardType, Task, MAX_EPISODE_STEPS};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use replay::{EpisodeShape, Normalizers, ReplayConfig};
use transport::wire::{EpisodeRecord, WeightsRecord};
use transport::{ActorLink, TransportError};

use crate::rollout::{run_episode, EpisodeTimes};
use crate::weights::{apply, policy_from};

/// What an actor needs to know about its run.
#[derive(Debug, Clone)]
pub struct ActorOptions {
    /// Stamped on every episode so a learner refuses another run's data.
    pub run_id: u64,
    pub actor_id: u32,
    pub task: Task,
    pub reward_type: RewardType,
    /// The share of episodes that start with the object in the gripper
    /// ([`FetchEnv::set_grasped_starts`]).
    pub grasped_starts: f64,
    /// Per-actor seed = run seed + actor index.
    pub seed: u64,
    pub envs: usize,
    pub noise_eps: f64,
    pub random_eps: f64,
    pub replay: ReplayConfig,
}

#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Env(#[from] fetch_env::EnvError),
    #[error("weights from the learner are unusable: {0}")]
    Weights(String),
}

/// What an actor did, reported when it exits.
#[derive(Debug, Clone, Copy, Default)]
pub struct ActorReport {
    pub episodes: u64,
    pub weight_updates: u64,
    pub throttled_ms: u64,
    /// Weights records that failed to decode: refused and skipped, the previous weights kept.
    pub refused_weights: u64,
    /// Weights older than those held (a learner restarted and counting from below): ignored. Zero
    /// while weight versions only go up, as the learner promises.
    pub older_weights: u64,
    /// The version of the weights held at exit.
    pub weight_version: u64,
    /// True when the learner said the run is over (as opposed to a termination signal).
    pub run_finished: bool,
    /// The learner's epochs when this actor took up its first weights and its last.
    pub first_epoch: u32,
    pub last_epoch: u32,
    pub times: ActorTimes,
}

impl ActorReport {
    /// This life's line of the run's profile, phase by phase (`process`: `actor-N`).
    pub fn life(&self, process: &str) -> run_dir::profile::Life {
        let t = &self.times;
        run_dir::profile::Life::new(
            process,
            (self.first_epoch as usize, self.last_epoch as usize),
            t.total,
        )
        .phase("waiting for the first weights", t.first_weights)
        .phase("env stepping (MuJoCo)", t.episodes.stepping)
        .phase("inference (policy forward passes)", t.episodes.inference)
        .phase("sending episodes (queue waits included)", t.sending)
        .phase("taking up new weights", t.weights)
    }
}

/// Where an actor's time went over its life (`fetchrl profile`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ActorTimes {
    /// Waiting for the learner's first weights.
    pub first_weights: Duration,
    /// The environments' steps and the policy's forward passes.
    pub episodes: EpisodeTimes,
    /// Encoding episodes and handing them to the link, waiting for room in the learner's queue
    /// included.
    pub sending: Duration,
    /// Taking up new weights between episodes.
    pub weights: Duration,
    pub total: Duration,
}

/// Runs until `shutdown` is set or the learner's weights say stop.
pub fn run(
    link: &mut dyn ActorLink,
    opts: &ActorOptions,
    assets: &Assets,
    shutdown: Arc<AtomicBool>,
) -> Result<ActorReport, ActorError> {
    let shape = EpisodeShape {
        steps: MAX_EPISODE_STEPS,
        obs_dim: opts.task.obs_dim(),
        goal_dim: fetch_env::GOAL_DIM,
        action_dim: fetch_env::ACTION_DIM,
    };
    let mut envs: Vec<FetchEnv> = (0..opts.envs.max(1))
        .map(|_| {
            let mut env = FetchEnv::with_reward(opts.task, assets, opts.reward_type)?;
            env.set_grasped_starts(opts.grasped_starts)?;
            Ok::<_, fetch_env::EnvError>(env)
        })
        .collect::<Result<_, _>>()?;

    // The first weights, however long the learner takes to start.
    let born = Instant::now();
    let mut record = WeightsRecord::default();
    let mut report = ActorReport::default();
    let mut have = false;
    while !have {
        if shutdown.load(Ordering::Relaxed) {
            return Ok(report);
        }
        link.poll_weights(&mut |b| match record.decode_into(b) {
            Ok(()) => have = true,
            Err(e) => refuse(&mut report, &e),
        })?;
        if !have {
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let mut policy =
        policy_from(&record, opts.noise_eps, opts.random_eps).map_err(ActorError::Weights)?;
    let mut norm = Normalizers::new(&shape, &opts.replay);
    apply(&record, &mut policy, &mut norm).map_err(ActorError::Weights)?;
    let mut version = record.version;
    report.weight_updates = 1;
    report.weight_version = version;
    report.first_epoch = record.epoch;
    report.last_epoch = record.epoch;
    report.times.first_weights = born.elapsed();
    if record.stop {
        report.run_finished = true;
        report.times.total = born.elapsed();
        return Ok(report);
    }

    let mut rng = Pcg64::seed_from_u64(opts.seed);
    let mut input = vec![0.0f32; norm.input_dim()];
    let mut out = EpisodeRecord {
        run_id: opts.run_id,
        actor_id: opts.actor_id,
        ..Default::default()
    };
    out.episode = replay::Episode::with_shape(shape);
    let mut bytes = Vec::with_capacity(transport::wire::episode_len(&shape));
    'run: loop {
        for env in envs.iter_mut() {
            if shutdown.load(Ordering::Relaxed) {
                break 'run;
            }
            let seed = rng.gen::<u64>() >> 1;
            run_episode(
                env,
                &mut policy,
                &norm,
                &mut input,
                &mut rng,
                seed,
                ActMode::Explore,
                &mut out.episode,
                &mut report.times.episodes,
            );
            let sending = Instant::now();
            out.seed = seed;
            out.weight_version = version;
            out.sequence = report.episodes;
            out.encode(opts.task, &shape, &mut bytes);
            match link.send_episode(out.sequence, &bytes) {
                Ok(()) => report.episodes += 1,
                Err(TransportError::Shutdown) => {
                    report.run_finished = !shutdown.load(Ordering::Relaxed);
                    break 'run;
                }
                Err(e) => return Err(e.into()),
            }
            let polling = Instant::now();
            report.times.sending += polling - sending;
            // New weights are picked up between episodes.
            let mut stop = false;
            let mut bad = None;
            link.poll_weights(&mut |b| match record.decode_into(b) {
                Ok(()) if record.version > version => {
                    stop = record.stop;
                    match apply(&record, &mut policy, &mut norm) {
                        Ok(()) => {
                            version = record.version;
                            report.weight_updates += 1;
                            report.last_epoch = record.epoch;
                        }
                        Err(e) => bad = Some(e),
                    }
                }
                Ok(()) => {
                    stop = record.stop;
                    if record.version < version {
                        report.older_weights += 1;
                    }
                }
                // A corrupt record is skipped: the next broadcast replaces it.
                Err(e) => refuse(&mut report, &e),
            })?;
            report.times.weights += polling.elapsed();
            if let Some(e) = bad {
                return Err(ActorError::Weights(e));
            }
            if stop {
                report.run_finished = true;
                break 'run;
            }
        }
    }
    report.throttled_ms = link.throttled_ms();
    report.weight_version = version;
    report.times.total = born.elapsed();
    Ok(report)
}

/// Counts and reports a weights record that failed to decode; the actor keeps its weights.
fn refuse(report: &mut ActorReport, e: &dyn std::fmt::Display) {
    report.refused_weights += 1;
    eprintln!("actor: refused a weights record ({e}); keeping the previous weights");
}
