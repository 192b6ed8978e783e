//! The single-process trainer: collect an episode with the current policy, store it with HER,
//! update, repeat; test deterministically at the end of every epoch. Everything lives in one
//! process, so a checkpoint of [`Trainer`] resumes the run exactly.

use std::time::Instant;

use actor::{eval_seed, run_episode};
use agents::{ActMode, Policy};
use fetch_env::{Assets, EnvError, FetchEnv};
use rand::Rng;
use replay::Episode;
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::core::{Counters, LearnerCore};

/// One line of `metrics.jsonl` (the same for single- and multi-process runs).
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
    /// Version of the weights evaluated (multi-process runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_version: Option<u64>,
}

/// Result of a batch of deterministic test episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalResult {
    pub success_rate: f64,
    pub mean_final_distance: f64,
}

/// `episodes` deterministic test episodes of `policy` with the test seeds of `epoch`.
pub fn evaluate(
    env: &mut FetchEnv,
    policy: &mut Policy,
    norm: &replay::Normalizers,
    rng: &mut rand_pcg::Pcg64,
    epoch: usize,
    episodes: usize,
    scratch: &mut Episode,
) -> EvalResult {
    let mut input = vec![0.0f32; norm.input_dim()];
    let (mut successes, mut dist) = (0usize, 0.0);
    for i in 0..episodes {
        dist += run_episode(
            env,
            policy,
            norm,
            &mut input,
            rng,
            eval_seed(epoch, i),
            ActMode::Deterministic,
            scratch,
        );
        successes += usize::from(scratch.final_success());
    }
    EvalResult {
        success_rate: successes as f64 / episodes as f64,
        mean_final_distance: dist / episodes as f64,
    }
}

pub struct Trainer {
    pub(crate) core: LearnerCore,
    pub(crate) env: FetchEnv,
    pub(crate) policy: Policy,
    episode: Episode,
    input: Vec<f32>,
}

impl Trainer {
    pub fn new(cfg: TrainConfig, assets: &Assets) -> Result<Self, crate::Error> {
        let env = FetchEnv::with_reward(cfg.task, assets, cfg.reward_type)?;
        let core = LearnerCore::new(cfg)?;
        let policy = core.agent.policy();
        Ok(Trainer {
            episode: Episode::with_shape(*core.shape()),
            input: vec![0.0; core.cfg.agent.input_dim],
            core,
            env,
            policy,
        })
    }

    pub fn config(&self) -> &TrainConfig {
        &self.core.cfg
    }
    pub fn counters(&self) -> Counters {
        self.core.counters
    }
    pub fn agent(&self) -> &agents::Agent {
        &self.core.agent
    }
    pub fn core(&self) -> &LearnerCore {
        &self.core
    }
    pub fn core_mut(&mut self) -> &mut LearnerCore {
        &mut self.core
    }
    /// Copies the learner's actor weights into the acting policy.
    pub fn sync_policy(&mut self) {
        self.policy
            .set_weights(self.core.agent.nets().actor.params());
    }

    /// One epoch: `episodes_per_epoch` × (collect, store, normalise, `updates_per_episode` updates),
    /// then the deterministic test. Calls `progress` after every episode with (episode in epoch,
    /// episodes per epoch).
    pub fn run_epoch(
        &mut self,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<EpochMetrics, crate::Error> {
        let started = Instant::now();
        let per_epoch = self.core.cfg.episodes_per_epoch;
        for i in 0..per_epoch {
            let seed = self.core.rng.gen::<u64>() >> 1;
            run_episode(
                &mut self.env,
                &mut self.policy,
                &self.core.norm,
                &mut self.input,
                &mut self.core.rng,
                seed,
                ActMode::Explore,
                &mut self.episode,
            );
            self.core
                .ingest(&self.episode)
                .map_err(crate::Error::Episode)?;
            while self.core.updates_owed() > 0 {
                self.core.update();
            }
            // The next episode acts with the newest weights.
            self.sync_policy();
            progress(i + 1, per_epoch);
        }
        let epoch = self.core.counters.epoch + 1;
        let eval = self.evaluate(epoch, self.core.cfg.eval_episodes);
        let losses = self.core.take_epoch_losses();
        let c = &mut self.core.counters;
        c.epoch = epoch;
        c.wall_s += started.elapsed().as_secs_f64();
        Ok(EpochMetrics {
            epoch,
            success_rate: eval.success_rate,
            mean_final_distance: eval.mean_final_distance,
            env_steps: c.env_steps,
            episodes: c.episodes,
            updates: self.core.agent.updates(),
            wall_s: c.wall_s,
            critic_loss: losses.critic_loss,
            actor_loss: losses.actor_loss,
            q_mean: losses.q_mean,
            alpha: losses.alpha,
            weight_version: None,
        })
    }

    /// `episodes` deterministic test episodes with the seeds of `epoch`.
    pub fn evaluate(&mut self, epoch: usize, episodes: usize) -> EvalResult {
        evaluate(
            &mut self.env,
            &mut self.policy,
            &self.core.norm,
            &mut self.core.rng,
            epoch,
            episodes,
            &mut self.episode,
        )
    }
}

impl From<EnvError> for crate::Error {
    fn from(e: EnvError) -> Self {
        crate::Error::Env(e)
    }
}
