//! The single-process trainer: collect an episode with the current policy, store it with HER,
//! update, repeat; test deterministically at the end of every epoch. All state lives in
//! [`Trainer`], so a checkpoint of it resumes the run exactly.

use std::time::Instant;

use agents::{ActMode, Agent, Batch, Metrics, Policy};
use fetch_env::{Assets, EnvError, FetchEnv, GoalEnv, GoalReward, MAX_EPISODE_STEPS};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use replay::{Episode, EpisodeShape, Normalizers, RawBatch, ReplayBuffer, TrainBatch};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    /// Fraction of deterministic test episodes successful at their last step.
    pub success_rate: f64,
    /// Mean achieved-to-desired distance at the end of the test episodes.
    pub mean_final_distance: f64,
    /// Training env steps so far (test episodes not counted).
    pub env_steps: u64,
    pub episodes: u64,
    pub updates: u64,
    /// Seconds since the run started (resumes continue the clock).
    pub wall_s: f64,
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q_mean: f64,
    /// SAC's entropy temperature, else null.
    pub alpha: Option<f64>,
}

/// Result of a batch of deterministic test episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalResult {
    pub success_rate: f64,
    pub mean_final_distance: f64,
}

/// Seeds of test episodes live in the upper half of u64, training seeds in the lower half.
pub fn eval_seed(epoch: usize, index: usize) -> u64 {
    (1u64 << 63) | ((epoch as u64) << 20) | index as u64
}

/// Counters that advance with training.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    pub epoch: usize,
    pub env_steps: u64,
    pub episodes: u64,
    pub wall_s: f64,
}

pub struct Trainer {
    pub(crate) cfg: TrainConfig,
    pub(crate) env: FetchEnv,
    pub(crate) agent: Agent,
    pub(crate) policy: Policy,
    pub(crate) buffer: ReplayBuffer,
    pub(crate) norm: Normalizers,
    pub(crate) rng: Pcg64,
    pub(crate) counters: Counters,
    shape: EpisodeShape,
    reward: GoalReward,
    episode: Episode,
    raw: RawBatch,
    norm_scratch: RawBatch,
    batch: TrainBatch,
    input: Vec<f32>,
}

impl Trainer {
    pub fn new(cfg: TrainConfig, assets: &Assets) -> Result<Self, crate::Error> {
        cfg.validate()?;
        let env = FetchEnv::with_reward(cfg.task, assets, cfg.reward_type)?;
        let agent = Agent::new(cfg.agent.clone(), cfg.seed)
            .map_err(|e| crate::Error::Config(e.to_string()))?;
        let policy = agent.policy();
        let shape = EpisodeShape {
            steps: MAX_EPISODE_STEPS,
            obs_dim: cfg.task.obs_dim(),
            goal_dim: fetch_env::GOAL_DIM,
            action_dim: fetch_env::ACTION_DIM,
        };
        let b = cfg.agent.batch_size;
        Ok(Trainer {
            reward: env.reward_rule(),
            buffer: ReplayBuffer::new(shape, cfg.replay.capacity),
            norm: Normalizers::new(&shape, &cfg.replay),
            rng: Pcg64::seed_from_u64(cfg.seed ^ 0x5eed_0ffe_7c00),
            counters: Counters::default(),
            episode: Episode::with_shape(shape),
            raw: RawBatch::new(b, &shape),
            norm_scratch: RawBatch::new(shape.steps, &shape),
            batch: TrainBatch::new(b, cfg.agent.input_dim, shape.action_dim),
            input: vec![0.0; cfg.agent.input_dim],
            shape,
            env,
            agent,
            policy,
            cfg,
        })
    }

    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }
    pub fn counters(&self) -> Counters {
        self.counters
    }
    pub fn agent(&self) -> &Agent {
        &self.agent
    }
    pub fn normalizers(&self) -> &Normalizers {
        &self.norm
    }
    pub fn buffer(&self) -> &ReplayBuffer {
        &self.buffer
    }

    /// Runs one episode with `mode` from `seed` into `self.episode`; returns the final distance.
    fn run_episode(&mut self, seed: u64, mode: ActMode) -> f64 {
        run_episode(
            &mut self.env,
            &mut self.policy,
            &self.norm,
            &mut self.input,
            &mut self.rng,
            seed,
            mode,
            &mut self.episode,
        )
    }

    /// One epoch: `episodes_per_epoch` × (collect, store, normalise, `updates_per_episode` updates),
    /// then the deterministic test. Calls `progress` after every episode with (episode in epoch,
    /// episodes per epoch).
    pub fn run_epoch(
        &mut self,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<EpochMetrics, crate::Error> {
        let started = Instant::now();
        let (mut sums, mut count, mut actor_count) = (Metrics::default(), 0usize, 0usize);
        let mut actor_loss_sum = 0.0;
        let mut alpha = None;
        let future_p = self.cfg.replay.future_p();
        for i in 0..self.cfg.episodes_per_epoch {
            let seed = self.rng.gen::<u64>() >> 1;
            self.run_episode(seed, ActMode::Explore);
            self.buffer
                .store(&self.episode)
                .map_err(crate::Error::Episode)?;
            self.norm.update_from_episode(
                &self.episode,
                &self.shape,
                &mut self.rng,
                future_p,
                &mut self.norm_scratch,
            );
            self.counters.episodes += 1;
            self.counters.env_steps += self.shape.steps as u64;
            for _ in 0..self.cfg.updates_per_episode {
                self.buffer
                    .sample(&mut self.rng, future_p, &self.reward, &mut self.raw);
                self.norm.batch(&self.raw, &mut self.batch);
                let batch = Batch {
                    obs: &self.batch.obs,
                    actions: &self.batch.actions,
                    rewards: &self.batch.rewards,
                    next_obs: &self.batch.next_obs,
                };
                let m = self.agent.update(&batch);
                sums.critic_loss += m.critic_loss;
                sums.q_mean += m.q_mean;
                if let Some(a) = m.actor_loss {
                    actor_loss_sum += a;
                    actor_count += 1;
                }
                alpha = m.alpha;
                count += 1;
            }
            // Actors act with the newest weights from the next episode on.
            self.policy.set_weights(self.agent.nets().actor.params());
            progress(i + 1, self.cfg.episodes_per_epoch);
        }
        let epoch = self.counters.epoch + 1;
        let eval = self.evaluate(epoch, self.cfg.eval_episodes);
        self.counters.epoch = epoch;
        self.counters.wall_s += started.elapsed().as_secs_f64();
        let n = count.max(1) as f64;
        Ok(EpochMetrics {
            epoch,
            success_rate: eval.success_rate,
            mean_final_distance: eval.mean_final_distance,
            env_steps: self.counters.env_steps,
            episodes: self.counters.episodes,
            updates: self.agent.updates(),
            wall_s: self.counters.wall_s,
            critic_loss: sums.critic_loss / n,
            actor_loss: actor_loss_sum / actor_count.max(1) as f64,
            q_mean: sums.q_mean / n,
            alpha,
        })
    }

    /// `episodes` deterministic test episodes with the seeds of `epoch`.
    pub fn evaluate(&mut self, epoch: usize, episodes: usize) -> EvalResult {
        let (mut successes, mut dist) = (0usize, 0.0);
        for i in 0..episodes {
            dist += self.run_episode(eval_seed(epoch, i), ActMode::Deterministic);
            successes += usize::from(self.episode.final_success());
        }
        EvalResult {
            success_rate: successes as f64 / episodes as f64,
            mean_final_distance: dist / episodes as f64,
        }
    }
}

/// Runs one episode of `env` with `policy` from `seed`, recording it into `episode`; returns the
/// final achieved-to-desired distance. Shared by the trainer, the evaluator and actors.
#[allow(clippy::too_many_arguments)]
pub fn run_episode(
    env: &mut FetchEnv,
    policy: &mut Policy,
    norm: &Normalizers,
    input: &mut [f32],
    rng: &mut Pcg64,
    seed: u64,
    mode: ActMode,
    episode: &mut Episode,
) -> f64 {
    episode.clear();
    let mut obs = env.reset(Some(seed));
    let goal = obs.desired_goal.map(|x| x as f32);
    let mut o32 = [0.0f32; fetch_env::MAX_OBS_DIM];
    let dim = obs.obs_dim;
    let mut action = [0.0f32; fetch_env::ACTION_DIM];
    for t in 0..MAX_EPISODE_STEPS {
        for (d, &s) in o32.iter_mut().zip(obs.observation()) {
            *d = s as f32;
        }
        episode.obs.extend_from_slice(&o32[..dim]);
        episode
            .achieved
            .extend(obs.achieved_goal.iter().map(|&x| x as f32));
        episode.desired.extend_from_slice(&goal);
        norm.input(&o32[..dim], &goal, input);
        policy.act(input, mode, rng, &mut action);
        let step = env.step_f32(action);
        episode.actions.extend_from_slice(&action);
        episode
            .success
            .push(if step.is_success { 1.0 } else { 0.0 });
        obs = step.obs;
        debug_assert!(t + 1 < MAX_EPISODE_STEPS || step.truncated);
    }
    episode
        .obs
        .extend(obs.observation().iter().map(|&x| x as f32));
    episode
        .achieved
        .extend(obs.achieved_goal.iter().map(|&x| x as f32));
    fetch_env::final_distance(&obs)
}

impl From<EnvError> for crate::Error {
    fn from(e: EnvError) -> Self {
        crate::Error::Env(e)
    }
}
