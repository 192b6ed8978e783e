//! `fetchrl env bench`: env steps per second with random actions, beside the raw MuJoCo bound
//! (20 bare `mj_step` calls an env step) and, given a Python with gymnasium-robotics, beside
//! gymnasium's own env, interleaved.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use fetch_env::{Assets, FetchEnv, GoalEnv, Task};
use rand::{Rng, SeedableRng};

/// One round of our env: (env steps/s, raw-bound steps/s, mean reset µs).
struct Round {
    env_sps: f64,
    bound_sps: f64,
    reset_us: f64,
}

fn random_action(rng: &mut rand_pcg::Pcg64) -> [f64; 4] {
    [0; 4].map(|_| rng.gen_range(-1.0..1.0))
}

fn bench_round(env: &mut FetchEnv, steps: usize, seed: u64) -> Round {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    // Pass 1: plain env steps and resets, as an actor runs them.
    let mut reset_time = Duration::ZERO;
    let mut resets = 0usize;
    let t0 = Instant::now();
    let mut i = 0;
    while i < steps {
        let r = Instant::now();
        env.reset(Some(seed + i as u64));
        reset_time += r.elapsed();
        resets += 1;
        for _ in 0..fetch_env::MAX_EPISODE_STEPS.min(steps - i) {
            std::hint::black_box(env.step(random_action(&mut rng)));
            i += 1;
        }
    }
    let env_time = t0.elapsed() - reset_time;
    // Pass 2: the same episodes, timing only the 20 bare mj_step calls of each env step.
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut physics = Duration::ZERO;
    let mut i = 0;
    while i < steps {
        env.reset(Some(seed + i as u64));
        for _ in 0..fetch_env::MAX_EPISODE_STEPS.min(steps - i) {
            std::hint::black_box(env.step_timing_physics(random_action(&mut rng), &mut physics));
            i += 1;
        }
    }
    Round {
        env_sps: steps as f64 / env_time.as_secs_f64(),
        bound_sps: steps as f64 / physics.as_secs_f64(),
        reset_us: reset_time.as_secs_f64() * 1e6 / resets as f64,
    }
}

fn python_round(python: &PathBuf, task: Task, steps: usize) -> Result<f64> {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/conformance/bench_gym.py"
    );
    let out = std::process::Command::new(python)
        .args([script, task.gym_id(), &steps.to_string()])
        .output()
        .with_context(|| format!("running {}", python.display()))?;
    anyhow::ensure!(
        out.status.success(),
        "gymnasium bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).context("gymnasium bench output")?;
    v["steps_per_s"].as_f64().context("steps_per_s missing")
}

/// The median of measured rounds (there is always at least one: `rounds` is checked).
fn median(mut xs: Vec<f64>) -> f64 {
    study::median(&mut xs).unwrap_or(f64::NAN)
}

/// Measures `rounds` rounds of `steps` random-action env steps and prints them.
pub fn bench(
    task: Task,
    steps: usize,
    rounds: usize,
    python: Option<PathBuf>,
    json: bool,
) -> Result<()> {
    anyhow::ensure!(
        steps > 0 && rounds > 0,
        "--steps and --rounds must be positive"
    );
    let assets = Assets::locate()?;
    let mut env = FetchEnv::new(task, &assets)?;
    bench_round(&mut env, steps.min(500), 99); // warm-up
    let mut ours = Vec::new();
    let mut gym = Vec::new();
    for r in 0..rounds {
        ours.push(bench_round(&mut env, steps, 1000 * r as u64));
        if let Some(py) = &python {
            gym.push(python_round(py, task, steps)?);
        }
    }
    let env_sps = median(ours.iter().map(|r| r.env_sps).collect());
    let bound_sps = median(ours.iter().map(|r| r.bound_sps).collect());
    let reset_us = median(ours.iter().map(|r| r.reset_us).collect());
    let gym_sps = (!gym.is_empty()).then(|| median(gym.clone()));
    let result = serde_json::json!({
        "task": task,
        "mujoco": mujoco::version_string(),
        "steps_per_round": steps,
        "rounds": rounds,
        "env_steps_per_s": env_sps,
        "raw_bound_steps_per_s": bound_sps,
        "fraction_of_bound": env_sps / bound_sps,
        "mj_step_us": 1e6 / (bound_sps * fetch_env::task::N_SUBSTEPS as f64),
        "reset_us": reset_us,
        "gymnasium_steps_per_s": gym_sps,
        "speedup_vs_gymnasium": gym_sps.map(|g| env_sps / g),
    });
    if json {
        println!("{result}");
    } else {
        println!(
            "task {task}: {steps} random-action steps per round, median of {rounds} rounds (one core), MuJoCo {}",
            mujoco::version_string()
        );
        println!("  fetchrl env        {env_sps:>9.0} steps/s");
        println!(
            "  raw MuJoCo bound   {bound_sps:>9.0} steps/s  (1 / 20 bare mj_step; {:.1} µs each)",
            1e6 / (bound_sps * 20.0)
        );
        println!("  fraction of bound  {:>9.3}", env_sps / bound_sps);
        println!("  reset              {reset_us:>9.1} µs");
        if let Some(g) = gym_sps {
            println!(
                "  gymnasium-robotics {g:>9.0} steps/s  (fetchrl is {:.2}×)",
                env_sps / g
            );
        }
    }
    Ok(())
}
