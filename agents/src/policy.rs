//! The policy actors and the evaluator run: actor weights plus an allocation-free inference path
//! and the algorithm's exploration rule.

use mlp::{gaussian, Inference, Mlp};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::config::Algo;

/// Largest action dimension the stack-allocated exploration buffers hold.
const MAX_ACTION: usize = 16;

/// How to pick the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActMode {
    /// Training: DDPG/TD3 add Gaussian noise and sometimes act uniformly at random; SAC samples.
    Explore,
    /// Evaluation: μ(s), or tanh(mean) for SAC.
    Deterministic,
}

/// An actor network ready for single-observation inference.
#[derive(Debug, Clone)]
pub struct Policy {
    algo: Algo,
    actor: Mlp,
    inference: Inference,
    noise_eps: f32,
    random_eps: f64,
}

impl Policy {
    pub fn new(algo: Algo, actor: Mlp, noise_eps: f64, random_eps: f64) -> Self {
        let inference = Inference::new(&actor, 1);
        Policy {
            algo,
            actor,
            inference,
            noise_eps: noise_eps as f32,
            random_eps,
        }
    }

    pub fn algo(&self) -> Algo {
        self.algo
    }
    pub fn actor(&self) -> &Mlp {
        &self.actor
    }
    /// Replaces the weights (same shapes) without reallocating.
    pub fn set_weights(&mut self, params: &[f32]) {
        self.actor.params_mut().copy_from_slice(params);
    }
    pub fn action_dim(&self) -> usize {
        match self.algo {
            Algo::Sac => self.actor.output_dim() / 2,
            _ => self.actor.output_dim(),
        }
    }

    /// Writes the action for one normalised input (`input_dim` values) into `out`, in [−1, 1].
    pub fn act(&mut self, input: &[f32], mode: ActMode, rng: &mut impl Rng, out: &mut [f32]) {
        let a_dim = self.action_dim();
        assert_eq!(out.len(), a_dim, "out must hold one action");
        assert!(a_dim <= MAX_ACTION, "action dimension above {MAX_ACTION}");
        let y = self.inference.run(&self.actor, input, 1);
        match (self.algo, mode) {
            (Algo::Sac, ActMode::Deterministic) => gaussian::mean_action(&y[..a_dim], out),
            (Algo::Sac, ActMode::Explore) => {
                let mut eps = [0.0f32; MAX_ACTION];
                for e in &mut eps[..a_dim] {
                    *e = StandardNormal.sample(rng);
                }
                gaussian::sample(y, &eps[..a_dim], out);
            }
            (_, ActMode::Deterministic) => out.copy_from_slice(y),
            (_, ActMode::Explore) => {
                // baselines' HER: u = clip(μ(s) + noise_eps·N(0, 1)); with probability random_eps
                // the whole action is replaced by a uniform one.
                if rng.gen::<f64>() < self.random_eps {
                    for o in out.iter_mut() {
                        *o = rng.gen_range(-1.0..1.0);
                    }
                } else {
                    for (o, &m) in out.iter_mut().zip(y) {
                        let n: f32 = StandardNormal.sample(rng);
                        *o = (m + self.noise_eps * n).clamp(-1.0, 1.0);
                    }
                }
            }
        }
    }
}
