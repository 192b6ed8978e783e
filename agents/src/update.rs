//! What one update of any algorithm works with: the [`UpdateCtx`] (configuration, threads, each
//! thread's scratch, the reduced gradients, the update's number) and the [`Online`] networks with
//! their optimisers, lent by the agent for the update. The algorithms' own state (DDPG's and
//! TD3's target actor, SAC's temperature) comes to each one beside these.

use std::ops::Range;

use mlp::parallel::sum_into;
use mlp::{Adam, Mlp, Threads};

use crate::common::{Shard, ShardStats};
use crate::config::AgentConfig;

/// Gradients of the last update, reduced over threads (also what the PyTorch cross-check compares).
#[derive(Debug, Clone, PartialEq)]
pub struct Grads {
    pub actor: Vec<f32>,
    pub critics: Vec<Vec<f32>>,
    pub log_alpha: f64,
}

/// The agent's update machinery, lent to one update.
pub(crate) struct UpdateCtx<'a> {
    pub cfg: &'a AgentConfig,
    pub threads: &'a Threads,
    pub shards: &'a mut [Shard],
    pub grads: &'a mut Grads,
    /// This update's number, from 1.
    pub update: u64,
}

impl UpdateCtx<'_> {
    /// Runs `f` on each thread's rows of the batch and its scratch.
    pub fn for_each_shard(&mut self, f: impl Fn(Range<usize>, &mut Shard) + Sync) {
        let b = self.cfg.batch_size;
        self.threads
            .for_each_shard(b, self.shards, |_, rows, shard| f(rows, shard));
    }

    /// Sums the shards' gradients of the first `n` critics into the reduced gradients.
    pub fn reduce_critics(&mut self, n: usize) {
        for k in 0..n {
            sum_into(
                &mut self.grads.critics[k],
                self.shards.iter().map(|s| s.g_critic[k].as_slice()),
            );
        }
    }

    pub fn reduce_actor(&mut self) {
        sum_into(
            &mut self.grads.actor,
            self.shards.iter().map(|s| s.g_actor.as_slice()),
        );
    }

    /// Sums a per-shard statistic.
    pub fn stat(&self, f: impl Fn(&ShardStats) -> f64) -> f64 {
        self.shards.iter().map(|s| f(&s.stats)).sum()
    }

    /// Whether this update is one of every `n`th.
    pub fn every(&self, n: usize) -> bool {
        self.update.is_multiple_of(n as u64)
    }
}

/// The networks every algorithm has, with their optimisers: the actor, the critics (one for DDPG,
/// two for TD3 and SAC) and their targets.
pub(crate) struct Online<'a> {
    pub actor: &'a mut Mlp,
    pub critics: &'a mut [Mlp],
    pub critic_targets: &'a mut [Mlp],
    pub actor_opt: &'a mut Adam,
    pub critic_opts: &'a mut [Adam],
}

impl Online<'_> {
    /// One Adam step of each critic on its reduced gradient.
    pub fn step_critics(&mut self, grads: &Grads) {
        for ((c, opt), g) in self
            .critics
            .iter_mut()
            .zip(self.critic_opts.iter_mut())
            .zip(&grads.critics)
        {
            opt.update(c.params_mut(), g);
        }
    }

    pub fn step_actor(&mut self, grads: &Grads) {
        self.actor_opt.update(self.actor.params_mut(), &grads.actor);
    }

    /// Polyak-averages the critics' targets towards the critics (and `actor_target`, when the
    /// algorithm keeps one, towards the actor).
    pub fn update_targets(&mut self, tau: f64, actor_target: Option<&mut Mlp>) {
        if let Some(t) = actor_target {
            mlp::polyak_update(t.params_mut(), self.actor.params(), tau);
        }
        for (t, c) in self.critic_targets.iter_mut().zip(self.critics.iter()) {
            mlp::polyak_update(t.params_mut(), c.params(), tau);
        }
    }
}
