//! Running episodes with a policy: the one loop shared by actors, the evaluator and the
//! single-process trainer.

use std::time::{Duration, Instant};

use agents::{ActMode, Policy};
use fetch_env::{FetchEnv, GoalEnv, MAX_EPISODE_STEPS};
use rand_pcg::Pcg64;
use replay::{Episode, Normalizers};

/// Where an episode's time went: the environment (reset and steps) and the policy's forward
/// passes (normalising included). Summed over episodes by the caller.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EpisodeTimes {
    pub stepping: Duration,
    pub inference: Duration,
}

/// Runs one episode of `env` with `policy` from `seed`, recording it into `episode` and adding
/// its times to `times`; returns the final achieved-to-desired distance. Allocates nothing once
/// `episode` has grown to size.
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
    times: &mut EpisodeTimes,
) -> f64 {
    run_episode_observed(
        env,
        policy,
        norm,
        input,
        rng,
        seed,
        mode,
        episode,
        times,
        &mut |_, _| {},
    )
}

/// [`run_episode`], calling `observe(env, is_success)` after the reset (`false`) and after every
/// step, e.g. to render frames.
#[allow(clippy::too_many_arguments)]
pub fn run_episode_observed(
    env: &mut FetchEnv,
    policy: &mut Policy,
    norm: &Normalizers,
    input: &mut [f32],
    rng: &mut Pcg64,
    seed: u64,
    mode: ActMode,
    episode: &mut Episode,
    times: &mut EpisodeTimes,
    observe: &mut dyn FnMut(&mut FetchEnv, bool),
) -> f64 {
    episode.clear();
    let started = Instant::now();
    let mut obs = env.reset(Some(seed));
    times.stepping += started.elapsed();
    observe(env, false);
    let goal = obs.desired_goal.map(|x| x as f32);
    let mut o32 = [0.0f32; fetch_env::MAX_OBS_DIM];
    let dim = obs.obs_dim;
    let mut action = [0.0f32; fetch_env::ACTION_DIM];
    for _ in 0..MAX_EPISODE_STEPS {
        for (d, &s) in o32.iter_mut().zip(obs.observation()) {
            *d = s as f32;
        }
        episode.obs.extend_from_slice(&o32[..dim]);
        episode
            .achieved
            .extend(obs.achieved_goal.iter().map(|&x| x as f32));
        episode.desired.extend_from_slice(&goal);
        let acting = Instant::now();
        norm.input(&o32[..dim], &goal, input);
        policy.act(input, mode, rng, &mut action);
        let stepping = Instant::now();
        let step = env.step_f32(action);
        let stepped = Instant::now();
        times.inference += stepping - acting;
        times.stepping += stepped - stepping;
        observe(env, step.is_success);
        episode.actions.extend_from_slice(&action);
        episode
            .success
            .push(if step.is_success { 1.0 } else { 0.0 });
        obs = step.obs;
    }
    episode
        .obs
        .extend(obs.observation().iter().map(|&x| x as f32));
    episode
        .achieved
        .extend(obs.achieved_goal.iter().map(|&x| x as f32));
    fetch_env::final_distance(&obs)
}

/// Seeds of test episodes live in the upper half of u64, training seeds in the lower half, so the
/// evaluator never tests on a training episode.
pub fn eval_seed(epoch: usize, index: usize) -> u64 {
    (1u64 << 63) | ((epoch as u64) << 20) | index as u64
}
