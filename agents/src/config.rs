//! Hyperparameters of the three algorithms, grouped as the papers group them. `Default` values are
//! the seed study's (`paper` preset); the HER-baselines values are in [`AgentConfig::baselines`].

use documented::DocumentedFields;
use serde::{Deserialize, Serialize};

/// Which algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algo {
    Ddpg,
    Td3,
    Sac,
}

impl Algo {
    /// Whether the algorithm keeps a target actor (a Polyak average of its actor) that a test
    /// can act with: DDPG and TD3; SAC's targets are critics only.
    pub fn has_target_actor(self) -> bool {
        matches!(self, Algo::Ddpg | Algo::Td3)
    }
}

impl std::str::FromStr for Algo {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "ddpg" => Ok(Algo::Ddpg),
            "td3" => Ok(Algo::Td3),
            "sac" => Ok(Algo::Sac),
            _ => Err(format!(
                "unknown algorithm {s:?}: expected ddpg, td3 or sac"
            )),
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Algo::Ddpg => "ddpg",
            Algo::Td3 => "td3",
            Algo::Sac => "sac",
        })
    }
}

/// Everything an agent needs to build its networks and run updates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields, default)]
pub struct AgentConfig {
    /// The algorithm (`--algo`). Valid: ddpg, td3, sac.
    pub algo: Algo,
    /// Network input: normalised observation ++ normalised goal. Valid: the task's (13 for
    /// reach, 28 for the object tasks).
    pub input_dim: usize,
    /// Action dimension. Valid: 4 (Fetch's).
    pub action_dim: usize,
    /// Hidden widths of the actor and the critics (the study: 3 × 256 for DDPG and TD3, 2 × 256
    /// for SAC). Valid: at least one layer, every width ≥ 1.
    pub hidden: Vec<usize>,
    /// Actor learning rate (the study: 1e-4; baselines: 1e-3). Valid: > 0.
    pub actor_lr: f64,
    /// Critic learning rate (the study: 1e-4; baselines: 1e-3). Valid: > 0.
    pub critic_lr: f64,
    /// Discount γ. Valid: 0 ≤ γ < 1.
    pub gamma: f64,
    /// Polyak step τ: target ← (1−τ)·target + τ·online (the study's "polyak 0.05"; baselines
    /// write 0.95 for the target's share). Valid: 0 < τ ≤ 1.
    pub tau: f64,
    /// Updates between Polyak steps (40: once per cycle of 40 batches, as baselines).
    /// Valid: ≥ 1.
    pub target_update_every: usize,
    /// Clip TD targets to [−1/(1−γ), 0], valid because rewards are −1/0 (baselines'
    /// clip_return). Valid: true, false.
    pub clip_target: bool,
    /// Weight of mean(a²) in the actor loss (baselines' action_l2). Valid: ≥ 0.
    pub action_l2: f64,
    /// Transitions per update. Valid: ≥ the thread count.
    pub batch_size: usize,
    /// Fraction of each batch the actor's loss is taken on (DDPG, TD3): the first rows of each
    /// thread's share, in proportion to its size — a random subset, since the batch is drawn at
    /// random; the critic keeps every row. Valid: 0 < f ≤ 1, 1 on SAC, and at least one row
    /// per thread.
    pub actor_batch_fraction: f64,
    /// Worker threads for one update (the batch is split across them; `--threads`, else what
    /// the local launcher places). Valid: ≥ 1.
    pub threads: usize,
    /// Arithmetic of the learner's matrix products: `f32` (the reference) or `bf16` (bf16
    /// products, f32 sums and weights on AMX or AVX512-BF16; f32 on CPUs with neither). Actors
    /// always run f32. Valid: f32, bf16.
    pub matmul: mlp::Matmul,
    /// Exploration (DDPG, TD3): std of the Gaussian action noise. Valid: ≥ 0.
    pub noise_eps: f64,
    /// Exploration (DDPG, TD3): probability of a uniformly random action. Valid: 0 to 1.
    pub random_eps: f64,
    /// TD3's own settings.
    pub td3: Td3Config,
    /// SAC's own settings.
    pub sac: SacConfig,
    /// Adam's β1, β2 (PyTorch's defaults). Valid: each in [0, 1).
    pub adam_betas: (f64, f64),
    /// Adam's ε (PyTorch's default). Valid: > 0.
    pub adam_eps: f64,
}

/// TD3 (Fujimoto et al. 2018).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// Std of the target policy smoothing noise. Valid: ≥ 0.
    pub policy_noise: f64,
    /// Clip of the smoothing noise. Valid: ≥ 0.
    pub noise_clip: f64,
    /// Critic updates per actor (and target) update. Valid: ≥ 1.
    pub policy_delay: usize,
}

impl Default for Td3Config {
    fn default() -> Self {
        Td3Config {
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
        }
    }
}

/// SAC (Haarnoja et al. 2018).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, DocumentedFields)]
#[serde(deny_unknown_fields, default)]
pub struct SacConfig {
    /// Entropy temperature α (its first value when tuned; the study keeps it fixed).
    /// Valid: > 0.
    pub alpha: f64,
    /// Tune α towards `target_entropy` (SAC v2). Valid: true, false.
    pub autotune: bool,
    /// Learning rate of log α; the actor's when unset. Valid: > 0; unset.
    pub alpha_lr: Option<f64>,
    /// Target entropy when α is tuned; −|A| when unset. Valid: any; unset.
    pub target_entropy: Option<f64>,
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            alpha: 0.2,
            autotune: false,
            alpha_lr: None,
            target_entropy: None,
        }
    }
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            algo: Algo::Ddpg,
            input_dim: 28,
            action_dim: 4,
            hidden: vec![256, 256, 256],
            actor_lr: 1e-4,
            critic_lr: 1e-4,
            gamma: 0.98,
            tau: 0.05,
            target_update_every: 40,
            clip_target: true,
            action_l2: 1.0,
            batch_size: 256,
            actor_batch_fraction: 1.0,
            threads: 1,
            matmul: mlp::Matmul::F32,
            noise_eps: 0.2,
            random_eps: 0.3,
            td3: Td3Config::default(),
            sac: SacConfig::default(),
            adam_betas: (0.9, 0.999),
            adam_eps: 1e-8,
        }
    }
}

/// Why a configuration cannot be used.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid agent config: {0}")]
pub struct ConfigError(pub String);

impl AgentConfig {
    /// The seed study's settings for `algo` (2 × 256 for SAC).
    pub fn paper(algo: Algo) -> Self {
        let hidden = if algo == Algo::Sac {
            vec![256, 256]
        } else {
            vec![256, 256, 256]
        };
        AgentConfig {
            algo,
            hidden,
            ..Default::default()
        }
    }

    /// OpenAI baselines' HER defaults for `algo` (lr 1e-3; α auto-tuned for SAC).
    pub fn baselines(algo: Algo) -> Self {
        let mut c = Self::paper(algo);
        c.actor_lr = 1e-3;
        c.critic_lr = 1e-3;
        c.hidden = vec![256, 256, 256];
        if algo == Algo::Sac {
            c.sac.autotune = true;
        }
        c
    }

    /// The actor's and each critic's shape: `input → hidden… → action` (tanh; SAC: mean and
    /// log-std, linear) and `input + action → hidden… → Q`.
    pub fn network_specs(&self) -> (mlp::MlpSpec, mlp::MlpSpec) {
        use mlp::{Activation, MlpSpec};
        let a = self.action_dim;
        let actor = match self.algo {
            Algo::Ddpg | Algo::Td3 => {
                MlpSpec::relu(self.input_dim, &self.hidden, a, Activation::Tanh)
            }
            Algo::Sac => MlpSpec::relu(self.input_dim, &self.hidden, 2 * a, Activation::Identity),
        };
        let critic = MlpSpec::relu(self.input_dim + a, &self.hidden, 1, Activation::Identity);
        (actor, critic)
    }

    /// Matmul FLOPs of one update with these networks and batch, as [`crate::Agent::update_flops`]
    /// counts them, without building the networks: what a launcher weighs against env stepping.
    pub fn update_flops(&self) -> u64 {
        let (actor, critic) = self.network_specs();
        let (b, m) = (self.batch_size, self.actor_rows());
        update_flops_of(
            self,
            [actor.forward_flops(b), actor.forward_flops(m)],
            [critic.forward_flops(b), critic.forward_flops(m)],
        )
    }

    /// Rows the actor's loss is taken on: `actor_batch_fraction` of the batch, rounded.
    pub fn actor_rows(&self) -> usize {
        (self.batch_size as f64 * self.actor_batch_fraction).round() as usize
    }

    /// Checks the combinations that cannot work.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: String| Err(ConfigError(m));
        if self.input_dim == 0 || self.action_dim == 0 {
            return bad("input_dim and action_dim must be positive".into());
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(format!(
                "hidden {:?} needs at least one positive width",
                self.hidden
            ));
        }
        for (name, lr) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(format!("{name} = {lr} must be positive"));
            }
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return bad(format!("gamma = {} must be in [0, 1)", self.gamma));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad(format!("tau = {} must be in (0, 1]", self.tau));
        }
        if self.batch_size == 0 || self.threads == 0 || self.target_update_every == 0 {
            return bad("batch_size, threads and target_update_every must be positive".into());
        }
        if self.threads > self.batch_size {
            return bad(format!(
                "{} threads for a batch of {}",
                self.threads, self.batch_size
            ));
        }
        let f = self.actor_batch_fraction;
        if !(f > 0.0 && f <= 1.0) {
            return bad(format!("actor_batch_fraction = {f} must be in (0, 1]"));
        }
        if self.algo == Algo::Sac && f != 1.0 {
            return bad(format!(
                "actor_batch_fraction = {f}: SAC takes its actor loss on the whole batch (1)"
            ));
        }
        if self.actor_rows() < self.threads {
            return bad(format!(
                "actor_batch_fraction = {f} leaves {} of {} rows for {} threads: at least one each",
                self.actor_rows(),
                self.batch_size,
                self.threads
            ));
        }
        if !(0.0..=1.0).contains(&self.random_eps) || self.noise_eps < 0.0 {
            return bad("random_eps must be in [0, 1] and noise_eps ≥ 0".into());
        }
        if self.td3.policy_delay == 0 {
            return bad("td3.policy_delay must be positive".into());
        }
        if self.sac.alpha <= 0.0 {
            return bad(format!("sac.alpha = {} must be positive", self.sac.alpha));
        }
        if let Some(lr) = self
            .sac
            .alpha_lr
            .filter(|lr| !(*lr > 0.0 && lr.is_finite()))
        {
            return bad(format!("sac.alpha_lr = {lr} must be positive"));
        }
        if !(self.action_l2 >= 0.0 && self.action_l2.is_finite()) {
            return bad(format!("action_l2 = {} must be ≥ 0", self.action_l2));
        }
        let (b1, b2) = self.adam_betas;
        if !((0.0..1.0).contains(&b1) && (0.0..1.0).contains(&b2)) {
            return bad(format!("adam_betas = ({b1}, {b2}): each must be in [0, 1)"));
        }
        if !(self.adam_eps > 0.0 && self.adam_eps.is_finite()) {
            return bad(format!("adam_eps = {} must be positive", self.adam_eps));
        }
        for (name, v) in [
            ("td3.policy_noise", self.td3.policy_noise),
            ("td3.noise_clip", self.td3.noise_clip),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(format!("{name} = {v} must be ≥ 0"));
            }
        }
        Ok(())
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
