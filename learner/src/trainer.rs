//! The single-process trainer: collect an episode with the current policy, store it with HER,
//! update, repeat; test deterministically at the end of every epoch. Everything lives in one
//! process, so a checkpoint of [`Trainer`] resumes the run exactly.

use std::time::{Duration, Instant};

use actor::{run_episode, EpisodeTimes};
use agents::{ActMode, Policy};
pub use evaluator::{evaluate, EvalResult};
use fetch_env::{Assets, EnvError, FetchEnv};
use rand::Rng;
use replay::Episode;

use run_dir::solved::{self, SolvedAt};
use run_dir::{Counters, EpochMetrics};
use train_config::TrainConfig;

use crate::core::LearnerCore;

pub struct Trainer {
    pub(crate) core: LearnerCore,
    /// The training episodes' env (grasped starts as configured).
    pub(crate) env: FetchEnv,
    /// The test episodes' env: always gymnasium's reset.
    test_env: FetchEnv,
    pub(crate) policy: Policy,
    episode: Episode,
    input: Vec<f32>,
    /// A solve check has passed (no more checks).
    solved: bool,
    times: TrainerTimes,
}

/// Where the single-process trainer's time went (`fetchrl profile`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TrainerTimes {
    /// The environment's steps and the policy's forward passes.
    pub episodes: EpisodeTimes,
    /// Storing episodes with HER and updating the normalisers.
    pub ingest: Duration,
    pub updates: Duration,
    /// The deterministic test episodes of every epoch, solve checks included.
    pub testing: Duration,
}

impl TrainerTimes {
    /// The single-process trainer's line of the run's profile for `epochs` (first, last).
    pub fn life(&self, epochs: (usize, usize), wall: Duration) -> run_dir::profile::Life {
        run_dir::profile::Life::new("trainer", epochs, wall)
            .phase("env stepping (MuJoCo)", self.episodes.stepping)
            .phase("inference (policy forward passes)", self.episodes.inference)
            .phase("ingest (episodes into the HER replay)", self.ingest)
            .phase("updates", self.updates)
            .phase("test episodes and solve checks", self.testing)
    }
}

impl Trainer {
    pub fn new(cfg: TrainConfig, assets: &Assets) -> Result<Self, crate::Error> {
        let mut env = FetchEnv::with_reward(cfg.task, assets, cfg.reward_type)?;
        env.set_grasped_starts(cfg.grasped_starts)?;
        let test_env = FetchEnv::with_reward(cfg.task, assets, cfg.reward_type)?;
        let core = LearnerCore::new(cfg)?;
        let policy = core.agent.policy();
        Ok(Trainer {
            episode: Episode::with_shape(*core.shape()),
            input: vec![0.0; core.cfg.agent.input_dim],
            core,
            env,
            test_env,
            policy,
            solved: false,
            times: TrainerTimes::default(),
        })
    }

    /// Says that an earlier epoch of this run passed its solve check (a resumed run).
    pub fn mark_solved(&mut self) {
        self.solved = true;
    }

    pub fn config(&self) -> &TrainConfig {
        &self.core.cfg
    }
    /// Where this process's epochs went so far (a resumed run counts from the resume).
    pub fn times(&self) -> TrainerTimes {
        self.times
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
    /// Saves the acting policy as the run's solved one ([`run_dir::solved`]).
    pub fn save_solved_policy(
        &self,
        run: &std::path::Path,
        at: &SolvedAt,
    ) -> Result<(), run_dir::Error> {
        solved::save(run, &self.policy, &self.core.norm, self.core.cfg.task, at)
    }
    /// Acts (and tests) with the run's solved policy instead of the learner's weights.
    pub fn use_solved_policy(&mut self, run: &std::path::Path) -> Result<SolvedAt, run_dir::Error> {
        solved::load(run, &mut self.policy, &mut self.core.norm)
    }

    /// Acts with the actor's target network instead of the actor: the Polyak average of the
    /// last ~1/τ target steps, which moves less from one epoch to the next. `false` for SAC,
    /// which keeps no target actor.
    pub fn use_target_policy(&mut self) -> bool {
        match self.core.agent.nets().actor_target() {
            Some(target) => {
                self.policy.set_weights(target.params());
                true
            }
            None => false,
        }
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
                &mut self.times.episodes,
            );
            let ingesting = Instant::now();
            self.core
                .ingest(&self.episode)
                .map_err(crate::Error::Episode)?;
            let updating = Instant::now();
            while self.core.updates_owed() > 0 {
                self.core.update();
            }
            self.times.ingest += updating - ingesting;
            self.times.updates += updating.elapsed();
            // The next episode acts with the newest weights.
            self.sync_policy();
            progress(i + 1, per_epoch);
        }
        let epoch = self.core.counters.epoch + 1;
        let testing = Instant::now();
        let eval = self.evaluate(epoch, self.core.cfg.eval_episodes);
        let solve = self.solve_check(epoch, &eval);
        self.times.testing += testing.elapsed();
        let losses = self.core.take_epoch_losses();
        let c = &mut self.core.counters;
        c.epoch = epoch;
        c.wall_s += started.elapsed().as_secs_f64();
        let solve =
            solve.map(|r| evaluator::SolveRule::from(self.core.cfg.solve).outcome(&r, c.wall_s));
        self.solved |= solve.is_some_and(|c| c.solved);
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
            policy_lag: None,
            solve,
        })
    }

    /// The solve check of this epoch (and its confirmation), when its own test reached the bar.
    fn solve_check(&mut self, epoch: usize, test: &EvalResult) -> Option<evaluator::Checked> {
        let rule = evaluator::SolveRule::from(self.core.cfg.solve);
        rule.wants_check(self.solved, test).then(|| {
            rule.check(
                &mut self.test_env,
                &mut self.policy,
                &self.core.norm,
                &mut self.core.rng,
                epoch,
                test,
                &mut self.episode,
            )
        })
    }

    /// [`Trainer::evaluate`], calling `observe(env, episode, is_success)` after every reset and
    /// step; `prepare` first gets the env alone (to make a renderer of its scene, say).
    pub fn evaluate_observed<R>(
        &mut self,
        epoch: usize,
        episodes: usize,
        prepare: impl FnOnce(&mut FetchEnv) -> R,
        observe: &mut dyn FnMut(&mut R, &mut FetchEnv, usize, bool),
    ) -> (EvalResult, R) {
        let mut state = prepare(&mut self.test_env);
        let r = evaluator::evaluate_observed(
            &mut self.test_env,
            &mut self.policy,
            &self.core.norm,
            &mut self.core.rng,
            epoch,
            episodes,
            &mut self.episode,
            &mut |env, i, success| observe(&mut state, env, i, success),
        );
        (r, state)
    }

    /// `episodes` deterministic test episodes with the seeds of `epoch`.
    pub fn evaluate(&mut self, epoch: usize, episodes: usize) -> EvalResult {
        evaluator::evaluate(
            &mut self.test_env,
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
