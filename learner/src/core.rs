//! The learning core both the single-process trainer and the learner process drive: the agent,
//! the HER replay and normalisers, and the run's counters. Episodes go in (`ingest`), updates come
//! out (`update`); where the episodes come from is the caller's business.

use agents::{Agent, Batch, Metrics};
use fetch_env::{GoalReward, MAX_EPISODE_STEPS};
use rand::SeedableRng;
use rand_pcg::Pcg64;
use replay::{
    Episode, EpisodeError, EpisodeShape, Normalizers, RawBatch, ReplayBuffer, Returns, TrainBatch,
};

use run_dir::Counters;
use train_config::TrainConfig;

/// Means of the update metrics since the last `take_epoch_losses`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EpochLosses {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q_mean: f64,
    pub alpha: Option<f64>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    critic: f64,
    actor: f64,
    actor_n: usize,
    q: f64,
    n: usize,
    alpha: Option<f64>,
}

pub struct LearnerCore {
    pub(crate) cfg: TrainConfig,
    pub(crate) agent: Agent,
    pub(crate) buffer: ReplayBuffer,
    pub(crate) norm: Normalizers,
    pub(crate) rng: Pcg64,
    pub(crate) counters: Counters,
    shape: EpisodeShape,
    reward: GoalReward,
    raw: RawBatch,
    norm_scratch: RawBatch,
    batch: TrainBatch,
    acc: Accumulator,
}

impl LearnerCore {
    pub fn new(cfg: TrainConfig) -> Result<Self, crate::Error> {
        cfg.validate()?;
        let agent = Agent::new(cfg.agent.clone(), cfg.seed)
            .map_err(|e| crate::Error::Config(e.to_string()))?;
        let shape = shape_of(&cfg);
        let b = cfg.agent.batch_size;
        let buffer = ReplayBuffer::new(shape, cfg.replay.capacity)
            .with_energy_priority(cfg.replay.energy_priority());
        crate::memory::check_replay_fits(buffer.bytes_when_full(), cfg.replay.capacity)?;
        Ok(LearnerCore {
            // The reward rule alone: the learner needs no simulator to relabel.
            reward: GoalReward {
                distance_threshold: cfg.task.spec().distance_threshold,
                reward_type: cfg.reward_type,
            },
            buffer,
            norm: Normalizers::new(&shape, &cfg.replay),
            rng: Pcg64::seed_from_u64(cfg.seed ^ 0x5eed_0ffe_7c00),
            counters: Counters::default(),
            raw: RawBatch::new(b, &shape),
            norm_scratch: RawBatch::new(shape.steps, &shape),
            batch: TrainBatch::new(b, cfg.agent.input_dim, shape.action_dim),
            acc: Accumulator::default(),
            shape,
            agent,
            cfg,
        })
    }

    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }
    pub fn shape(&self) -> &EpisodeShape {
        &self.shape
    }
    pub fn counters(&self) -> Counters {
        self.counters
    }
    pub fn counters_mut(&mut self) -> &mut Counters {
        &mut self.counters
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
    pub fn rng_mut(&mut self) -> &mut Pcg64 {
        &mut self.rng
    }

    /// Stores a (validated) episode and updates the normalisers from it; a malformed one is
    /// refused and changes nothing.
    pub fn ingest(&mut self, episode: &Episode) -> Result<(), EpisodeError> {
        self.buffer.store(episode)?;
        let future_p = self.cfg.replay.future_p();
        self.norm.update_from_episode(
            episode,
            &self.shape,
            &mut self.rng,
            future_p,
            &mut self.norm_scratch,
        );
        self.counters.episodes += 1;
        self.counters.env_steps += self.shape.steps as u64;
        Ok(())
    }

    /// Updates owed for the data ingested so far: `updates_per_episode` per episode (the replay
    /// ratio is fixed by the config, not by how fast episodes arrive).
    pub fn updates_owed(&self) -> i64 {
        (self.counters.episodes * self.cfg.updates_per_episode as u64) as i64
            - self.agent.updates() as i64
    }

    /// One HER batch and one agent update.
    ///
    /// # Panics
    /// Before the first episode is ingested.
    pub fn update(&mut self) -> Metrics {
        let future_p = self.cfg.replay.future_p();
        let returns = Returns {
            n_step: self.cfg.replay.n_step,
            gamma: self.cfg.agent.gamma,
        };
        self.buffer.sample(
            &mut self.rng,
            future_p,
            &self.reward,
            returns,
            &mut self.raw,
        );
        self.norm.batch(&self.raw, &mut self.batch);
        let batch = Batch {
            obs: &self.batch.obs,
            actions: &self.batch.actions,
            rewards: &self.batch.rewards,
            discounts: &self.batch.discounts,
            next_obs: &self.batch.next_obs,
        };
        let m = self.agent.update(&batch);
        let a = &mut self.acc;
        a.critic += m.critic_loss;
        a.q += m.q_mean;
        if let Some(l) = m.actor_loss {
            a.actor += l;
            a.actor_n += 1;
        }
        a.alpha = m.alpha;
        a.n += 1;
        m
    }

    /// Means of the update metrics since the last call, then resets them.
    pub fn take_epoch_losses(&mut self) -> EpochLosses {
        let a = std::mem::take(&mut self.acc);
        let n = a.n.max(1) as f64;
        EpochLosses {
            critic_loss: a.critic / n,
            actor_loss: a.actor / a.actor_n.max(1) as f64,
            q_mean: a.q / n,
            alpha: a.alpha,
        }
    }
}

/// The episode layout of a run.
pub fn shape_of(cfg: &TrainConfig) -> EpisodeShape {
    EpisodeShape {
        steps: MAX_EPISODE_STEPS,
        obs_dim: cfg.task.obs_dim(),
        goal_dim: fetch_env::GOAL_DIM,
        action_dim: fetch_env::ACTION_DIM,
    }
}
