//! Turning a broadcast weights record into a runnable policy and normaliser.

use agents::{Algo, Policy};
use mlp::{Activation, Mlp, MlpSpec};
use replay::Normalizers;
use transport::wire::{WeightsRecord, ALGO_DDPG, ALGO_SAC, ALGO_TD3};

pub fn algo_code(algo: Algo) -> u8 {
    match algo {
        Algo::Ddpg => ALGO_DDPG,
        Algo::Td3 => ALGO_TD3,
        Algo::Sac => ALGO_SAC,
    }
}

pub fn algo_from_code(code: u8) -> Option<Algo> {
    match code {
        ALGO_DDPG => Some(Algo::Ddpg),
        ALGO_TD3 => Some(Algo::Td3),
        ALGO_SAC => Some(Algo::Sac),
        _ => None,
    }
}

/// A policy with the record's architecture and parameters.
pub fn policy_from(
    record: &WeightsRecord,
    noise_eps: f64,
    random_eps: f64,
) -> Result<Policy, String> {
    let algo = algo_from_code(record.algo)
        .ok_or_else(|| format!("unknown algorithm code {}", record.algo))?;
    let output = if algo == Algo::Sac {
        Activation::Identity
    } else {
        Activation::Tanh
    };
    let spec = MlpSpec {
        sizes: record.sizes.iter().map(|&s| s as usize).collect(),
        hidden: Activation::Relu,
        output,
    };
    let mut actor = Mlp::zeros(spec);
    if actor.num_params() != record.params.len() {
        return Err(format!(
            "{} parameters for sizes {:?}",
            record.params.len(),
            record.sizes
        ));
    }
    actor.params_mut().copy_from_slice(&record.params);
    Ok(Policy::new(algo, actor, noise_eps, random_eps))
}

/// Applies a newer record to an existing policy and normaliser (same shapes), allocation-free.
pub fn apply(
    record: &WeightsRecord,
    policy: &mut Policy,
    norm: &mut Normalizers,
) -> Result<(), String> {
    if policy.actor().num_params() != record.params.len()
        || norm.obs.size() != record.obs_mean.len()
    {
        return Err("weights shape changed during the run".into());
    }
    policy.set_weights(&record.params);
    norm.obs.set_stats(&record.obs_mean, &record.obs_std);
    norm.goal.set_stats(&record.goal_mean, &record.goal_std);
    Ok(())
}
