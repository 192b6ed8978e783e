//! The learner-side agent: networks, targets, optimisers, per-thread scratch and RNG — all
//! training state in one value — with `update(batch) → Metrics`.

use mlp::parallel::sum_into;
use mlp::{Adam, AdamConfig, Mlp, Threads};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;

use crate::common::{Batch, Metrics, Shard, UpdateNoise};
use crate::config::{AgentConfig, Algo, ConfigError};
use crate::policy::Policy;

/// Online and target networks with their optimisers.
#[derive(Debug, Clone, PartialEq)]
pub struct Nets {
    /// DDPG/TD3: tanh-bounded deterministic policy. SAC: `[mean, log_std]` head (identity output).
    pub actor: Mlp,
    /// DDPG/TD3 only (SAC bootstraps with the current policy).
    pub actor_target: Option<Mlp>,
    /// One critic for DDPG, two for TD3 and SAC.
    pub critics: Vec<Mlp>,
    pub critic_targets: Vec<Mlp>,
    pub actor_opt: Adam,
    pub critic_opts: Vec<Adam>,
    /// SAC: log α and its optimiser (one parameter).
    pub log_alpha: f64,
    pub alpha_opt: Adam<f64>,
}

/// Gradients of the last update, reduced over threads (also what the PyTorch cross-check compares).
#[derive(Debug, Clone, PartialEq)]
pub struct Grads {
    pub actor: Vec<f32>,
    pub critics: Vec<Vec<f32>>,
    pub log_alpha: f64,
}

/// An agent of any of the three algorithms.
pub struct Agent {
    pub(crate) cfg: AgentConfig,
    pub(crate) nets: Nets,
    pub(crate) shards: Vec<Shard>,
    pub(crate) threads: Threads,
    pub(crate) grads: Grads,
    pub(crate) noise: UpdateNoise,
    pub(crate) rng: Pcg64,
    /// Updates done so far.
    pub(crate) updates: u64,
}

impl Agent {
    /// Builds networks with PyTorch's default initialisation from `seed`.
    pub fn new(cfg: AgentConfig, seed: u64) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let mut rng = Pcg64::seed_from_u64(seed);
        let (actor_spec, critic_spec) = cfg.network_specs();
        let n_critics = if cfg.algo == Algo::Ddpg { 1 } else { 2 };
        let actor = Mlp::new(actor_spec, &mut rng);
        let critics: Vec<Mlp> = (0..n_critics)
            .map(|_| Mlp::new(critic_spec.clone(), &mut rng))
            .collect();
        let adam = |lr| AdamConfig {
            lr,
            beta1: cfg.adam_betas.0,
            beta2: cfg.adam_betas.1,
            eps: cfg.adam_eps,
        };
        let nets = Nets {
            actor_target: (cfg.algo != Algo::Sac).then(|| actor.clone()),
            critic_targets: critics.clone(),
            actor_opt: Adam::new(adam(cfg.actor_lr), actor.num_params()),
            critic_opts: critics
                .iter()
                .map(|c| Adam::new(adam(cfg.critic_lr), c.num_params()))
                .collect(),
            log_alpha: cfg.sac.alpha.ln(),
            alpha_opt: Adam::new(adam(cfg.sac.alpha_lr.unwrap_or(cfg.actor_lr)), 1),
            actor,
            critics,
        };
        Ok(Self::from_nets(cfg, nets, rng))
    }

    /// An agent around existing networks (checkpoints, cross-checks).
    pub fn from_nets(cfg: AgentConfig, nets: Nets, rng: Pcg64) -> Self {
        let threads = Threads::new(cfg.threads);
        let b = cfg.batch_size;
        let shards = (0..cfg.threads)
            .map(|_| Shard::new(&nets.actor, &nets.critics[0], b, cfg.action_dim, cfg.matmul))
            .collect();
        let grads = Grads {
            actor: vec![0.0; nets.actor.num_params()],
            critics: nets
                .critics
                .iter()
                .map(|c| vec![0.0; c.num_params()])
                .collect(),
            log_alpha: 0.0,
        };
        let noise = UpdateNoise {
            next: vec![0.0; b * cfg.action_dim],
            current: vec![0.0; b * cfg.action_dim],
        };
        Agent {
            cfg,
            nets,
            shards,
            threads,
            grads,
            noise,
            rng,
            updates: 0,
        }
    }

    pub fn config(&self) -> &AgentConfig {
        &self.cfg
    }
    pub fn nets(&self) -> &Nets {
        &self.nets
    }
    pub fn nets_mut(&mut self) -> &mut Nets {
        &mut self.nets
    }
    pub fn updates(&self) -> u64 {
        self.updates
    }
    pub fn set_updates(&mut self, n: u64) {
        self.updates = n;
    }
    pub fn rng(&self) -> &Pcg64 {
        &self.rng
    }
    pub fn set_rng(&mut self, rng: Pcg64) {
        self.rng = rng;
    }
    /// Gradients of the last update.
    pub fn last_grads(&self) -> &Grads {
        &self.grads
    }
    /// Current entropy temperature (SAC).
    pub fn alpha(&self) -> f64 {
        self.nets.log_alpha.exp()
    }

    /// Draws this update's noise from the agent's RNG, then updates.
    ///
    /// # Panics
    /// When the batch does not have `batch_size` rows of the configured widths: a caller bug.
    pub fn update(&mut self, batch: &Batch<'_>) -> Metrics {
        if self.cfg.algo != Algo::Ddpg {
            let Agent { noise, rng, .. } = self;
            for x in noise.next.iter_mut().chain(noise.current.iter_mut()) {
                *x = StandardNormal.sample(rng);
            }
        }
        let noise = std::mem::replace(
            &mut self.noise,
            UpdateNoise {
                next: Vec::new(),
                current: Vec::new(),
            },
        );
        let m = self.update_with_noise(batch, &noise);
        self.noise = noise;
        m
    }

    /// One update with the given noise (see [`UpdateNoise`]).
    pub fn update_with_noise(&mut self, batch: &Batch<'_>, noise: &UpdateNoise) -> Metrics {
        let (b, s, a) = (self.cfg.batch_size, self.cfg.input_dim, self.cfg.action_dim);
        assert_eq!(batch.len(), b, "batch must have batch_size rows");
        assert_eq!(batch.obs.len(), b * s, "obs must be batch × input_dim");
        assert_eq!(
            batch.next_obs.len(),
            b * s,
            "next_obs must be batch × input_dim"
        );
        assert_eq!(
            batch.actions.len(),
            b * a,
            "actions must be batch × action_dim"
        );
        self.updates += 1;
        match self.cfg.algo {
            Algo::Ddpg => crate::ddpg::update(self, batch),
            Algo::Td3 => crate::td3::update(self, batch, noise),
            Algo::Sac => crate::sac::update(self, batch, noise),
        }
    }

    /// The policy actors run, with the current actor weights.
    pub fn policy(&self) -> Policy {
        Policy::new(
            self.cfg.algo,
            self.nets.actor.clone(),
            self.cfg.noise_eps,
            self.cfg.random_eps,
        )
    }

    /// Matmul FLOPs of one update (for the benchmark's GFLOP/s), counting what the update computes:
    /// forward = 1, backward with weight and input gradients = 2, input-only backward = 1 unit.
    pub fn update_flops(&self) -> u64 {
        let (b, m) = (self.cfg.batch_size, self.cfg.actor_rows());
        let (actor, critic) = (&self.nets.actor, &self.nets.critics[0]);
        update_flops_of(
            &self.cfg,
            [actor.forward_flops(b), actor.forward_flops(m)],
            [critic.forward_flops(b), critic.forward_flops(m)],
        )
    }

    /// Sums the shards' gradients for the listed critics into `self.grads`.
    pub(crate) fn reduce_critics(&mut self, n: usize) {
        for k in 0..n {
            sum_into(
                &mut self.grads.critics[k],
                self.shards.iter().map(|s| s.g_critic[k].as_slice()),
            );
        }
    }
    pub(crate) fn reduce_actor(&mut self) {
        sum_into(
            &mut self.grads.actor,
            self.shards.iter().map(|s| s.g_actor.as_slice()),
        );
    }
    pub(crate) fn step_critics(&mut self, n: usize) {
        for k in 0..n {
            self.nets.critic_opts[k]
                .update(self.nets.critics[k].params_mut(), &self.grads.critics[k]);
        }
    }
    pub(crate) fn step_actor(&mut self) {
        self.nets
            .actor_opt
            .update(self.nets.actor.params_mut(), &self.grads.actor);
    }
    /// Polyak-averages every target network towards its online network.
    pub(crate) fn update_targets(&mut self) {
        let tau = self.cfg.tau;
        let n = &mut self.nets;
        if let Some(t) = n.actor_target.as_mut() {
            mlp::polyak_update(t.params_mut(), n.actor.params(), tau);
        }
        for (t, c) in n.critic_targets.iter_mut().zip(&n.critics) {
            mlp::polyak_update(t.params_mut(), c.params(), tau);
        }
    }
    /// Sums a per-shard statistic.
    pub(crate) fn stat(&self, f: impl Fn(&crate::common::ShardStats) -> f64) -> f64 {
        self.shards.iter().map(|s| f(&s.stats)).sum()
    }
}

/// One update's matmul FLOPs from the actor's (`af`) and critic's (`cf`) forward FLOPs on the
/// whole batch (`[0]`) and on the actor's rows (`[1]`, [`AgentConfig::actor_rows`]).
/// The first layer's input gradient is never needed; that small saving is ignored here.
pub(crate) fn update_flops_of(cfg: &AgentConfig, af: [u64; 2], cf: [u64; 2]) -> u64 {
    // The actor phase: actor fwd/bwd(w) + critic fwd/bwd(input), on the actor's rows.
    let actor_phase = 3 * af[1] + 2 * cf[1];
    let (af, cf) = (af[0], cf[0]);
    match cfg.algo {
        // target actor + target critic + critic fwd/bwd(w), then the actor phase
        Algo::Ddpg => af + cf + 3 * cf + actor_phase,
        // critic phase: target actor, 2 target critics, 2 critics fwd/bwd(w); the actor phase
        // every policy_delay
        Algo::Td3 => af + 2 * cf + 2 * 3 * cf + actor_phase / cfg.td3.policy_delay as u64,
        // critic phase: actor on s', 2 target critics, 2 critics fwd/bwd(w); actor phase: actor
        // fwd/bwd(w), 2 critics fwd/bwd(input)
        Algo::Sac => af + 2 * cf + 2 * 3 * cf + 3 * af + 2 * 2 * cf,
    }
}
