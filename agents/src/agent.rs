//! The learner-side agent: networks, targets, optimisers, per-thread scratch and RNG — all
//! training state in one value — with `update(batch) → Metrics`.

use mlp::{Adam, AdamConfig, F32Kernels, Mlp, Threads};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64;

use crate::common::{Batch, Metrics, Shard, UpdateNoise};
use crate::config::{AgentConfig, Algo, ConfigError};
use crate::policy::Policy;
use crate::sac::Temperature;
use crate::update::{Grads, Online, UpdateCtx};

/// Online and target networks with their optimisers.
#[derive(Debug, Clone, PartialEq)]
pub struct Nets {
    /// DDPG/TD3: tanh-bounded deterministic policy. SAC: `[mean, log_std]` head (identity output).
    pub actor: Mlp,
    /// One critic for DDPG, two for TD3 and SAC.
    pub critics: Vec<Mlp>,
    pub critic_targets: Vec<Mlp>,
    pub actor_opt: Adam,
    pub critic_opts: Vec<Adam>,
    /// What the algorithm keeps besides: it says which algorithm the networks are for.
    pub own: AlgoNets,
}

/// The state only one algorithm keeps.
#[derive(Debug, Clone, PartialEq)]
pub enum AlgoNets {
    /// DDPG's target actor μ' (a Polyak average of the actor) that its TD target acts with.
    Ddpg { actor_target: Mlp },
    /// TD3's target actor, likewise.
    Td3 { actor_target: Mlp },
    /// SAC bootstraps with the current policy: no target actor, but an entropy temperature.
    Sac(Temperature),
}

impl Nets {
    /// The target actor (DDPG, TD3).
    pub fn actor_target(&self) -> Option<&Mlp> {
        match &self.own {
            AlgoNets::Ddpg { actor_target } | AlgoNets::Td3 { actor_target } => Some(actor_target),
            AlgoNets::Sac(_) => None,
        }
    }
    pub fn actor_target_mut(&mut self) -> Option<&mut Mlp> {
        match &mut self.own {
            AlgoNets::Ddpg { actor_target } | AlgoNets::Td3 { actor_target } => Some(actor_target),
            AlgoNets::Sac(_) => None,
        }
    }
    /// The entropy temperature (SAC).
    pub fn temperature(&self) -> Option<&Temperature> {
        match &self.own {
            AlgoNets::Sac(t) => Some(t),
            _ => None,
        }
    }
    pub fn temperature_mut(&mut self) -> Option<&mut Temperature> {
        match &mut self.own {
            AlgoNets::Sac(t) => Some(t),
            _ => None,
        }
    }
    /// The algorithm these networks are for.
    pub fn algo(&self) -> Algo {
        match self.own {
            AlgoNets::Ddpg { .. } => Algo::Ddpg,
            AlgoNets::Td3 { .. } => Algo::Td3,
            AlgoNets::Sac(_) => Algo::Sac,
        }
    }
}

/// An agent of any of the three algorithms: all training state in one value.
pub struct Agent {
    cfg: AgentConfig,
    nets: Nets,
    /// Each thread's scratch, sized for its share of the batch.
    shards: Vec<Shard>,
    threads: Threads,
    grads: Grads,
    noise: UpdateNoise,
    rng: Pcg64,
    /// Updates done so far.
    updates: u64,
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
        let own = match cfg.algo {
            Algo::Ddpg => AlgoNets::Ddpg {
                actor_target: actor.clone(),
            },
            Algo::Td3 => AlgoNets::Td3 {
                actor_target: actor.clone(),
            },
            Algo::Sac => AlgoNets::Sac(Temperature {
                log_alpha: cfg.sac.alpha.ln(),
                opt: Adam::new(adam(cfg.sac.alpha_lr.unwrap_or(cfg.actor_lr)), 1),
            }),
        };
        let nets = Nets {
            critic_targets: critics.clone(),
            actor_opt: Adam::new(adam(cfg.actor_lr), actor.num_params()),
            critic_opts: critics
                .iter()
                .map(|c| Adam::new(adam(cfg.critic_lr), c.num_params()))
                .collect(),
            own,
            actor,
            critics,
        };
        Self::from_nets(cfg, nets, rng)
    }

    /// An agent around existing networks (checkpoints, cross-checks); they must be the
    /// configured algorithm's.
    pub fn from_nets(cfg: AgentConfig, nets: Nets, rng: Pcg64) -> Result<Self, ConfigError> {
        if nets.algo() != cfg.algo {
            return Err(ConfigError(format!(
                "algo = {} but the networks are {}'s",
                cfg.algo,
                nets.algo()
            )));
        }
        let threads = Threads::new(cfg.threads);
        let b = cfg.batch_size;
        let shards = shards(&cfg, &nets, F32Kernels::Auto);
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
        Ok(Agent {
            cfg,
            nets,
            shards,
            threads,
            grads,
            noise,
            rng,
            updates: 0,
        })
    }

    /// The same agent with its f32 products on `kernels` (benchmarks time both the default and
    /// the other).
    pub fn with_f32_kernels(mut self, kernels: F32Kernels) -> Self {
        self.shards = shards(&self.cfg, &self.nets, kernels);
        self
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
    pub fn alpha(&self) -> Option<f64> {
        self.nets.temperature().map(|t| t.log_alpha.exp())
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
        let mut ctx = UpdateCtx {
            cfg: &self.cfg,
            threads: &self.threads,
            shards: &mut self.shards,
            grads: &mut self.grads,
            update: self.updates,
        };
        let Nets {
            actor,
            critics,
            critic_targets,
            actor_opt,
            critic_opts,
            own,
        } = &mut self.nets;
        let mut online = Online {
            actor,
            critics,
            critic_targets,
            actor_opt,
            critic_opts,
        };
        match own {
            AlgoNets::Ddpg { actor_target } => {
                crate::ddpg::update(&mut ctx, &mut online, actor_target, batch)
            }
            AlgoNets::Td3 { actor_target } => {
                crate::td3::update(&mut ctx, &mut online, actor_target, batch, noise)
            }
            AlgoNets::Sac(t) => crate::sac::update(&mut ctx, &mut online, t, batch, noise),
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
        crate::config::update_flops_of(
            &self.cfg,
            [actor.forward_flops(b), actor.forward_flops(m)],
            [critic.forward_flops(b), critic.forward_flops(m)],
        )
    }
}

/// One scratch shard per thread, each for the whole batch (a thread's share never exceeds it).
fn shards(cfg: &AgentConfig, nets: &Nets, kernels: F32Kernels) -> Vec<Shard> {
    let (actor, critic) = (&nets.actor, &nets.critics[0]);
    let b = cfg.batch_size;
    (0..cfg.threads)
        .map(|_| Shard::new(actor, critic, b, cfg.action_dim, (cfg.matmul, kernels)))
        .collect()
}
