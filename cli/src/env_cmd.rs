//! `fetchrl env ...`: replay a scenario, print a task's constants, benchmark stepping.

use std::io::{BufWriter, Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Subcommand;
use fetch_env::{Assets, FetchEnv, GoalEnv, GoalObs, Task};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

#[derive(Subcommand)]
pub enum EnvCommand {
    /// Replay a scenario: reset_to(object_xy, goal), then each action; one JSON line per state.
    Replay {
        /// Scenario JSON file, or `-` for stdin.
        scenario: String,
    },
    /// Print a task's dimensions and constants as JSON.
    Info { task: Task },
    /// Env steps per second with random actions, beside the raw MuJoCo bound.
    Bench {
        #[arg(long, default_value = "push")]
        task: Task,
        /// Env steps per round.
        #[arg(long, default_value_t = 5000)]
        steps: usize,
        /// Interleaved rounds; the median is reported.
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Also run gymnasium-robotics' own env with this Python (a venv with gymnasium-robotics
        /// and mujoco), interleaved with ours.
        #[arg(long)]
        python: Option<PathBuf>,
        /// One JSON line instead of the table.
        #[arg(long)]
        json: bool,
    },
}

/// A scenario file the user must fix (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadScenario(pub String);

/// `{"task", "object_xy", "goal", "actions"}`, validated before anything runs.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Scenario {
    task: Task,
    object_xy: Option<[f64; 2]>,
    goal: [f64; 3],
    actions: Vec<[f64; 4]>,
}

#[derive(Serialize)]
struct StateLine<'a> {
    observation: &'a [f64],
    achieved_goal: &'a [f64; 3],
    desired_goal: &'a [f64; 3],
    reward: f64,
    is_success: f64,
}

pub fn run(cmd: EnvCommand) -> Result<()> {
    match cmd {
        EnvCommand::Replay { scenario } => replay(&scenario),
        EnvCommand::Info { task } => info(task),
        EnvCommand::Bench {
            task,
            steps,
            rounds,
            python,
            json,
        } => bench(task, steps, rounds, python, json),
    }
}

fn read_scenario(source: &str) -> Result<Scenario> {
    let mut text = String::new();
    if source == "-" {
        std::io::stdin()
            .read_to_string(&mut text)
            .context("reading the scenario from stdin")?;
    } else {
        text = std::fs::read_to_string(source)
            .map_err(|e| BadScenario(format!("cannot read scenario {source}: {e}")))?;
    }
    let scenario: Scenario = serde_json::from_str(&text)
        .map_err(|e| BadScenario(format!("scenario {source} is invalid: {e}")))?;
    let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
    if !finite(&scenario.goal) || !scenario.object_xy.is_none_or(|xy| finite(&xy)) {
        return Err(BadScenario(format!(
            "scenario {source}: goal and object_xy must be finite numbers"
        ))
        .into());
    }
    if let Some(i) = scenario.actions.iter().position(|a| !finite(a)) {
        return Err(BadScenario(format!("scenario {source}: action {i} is not finite")).into());
    }
    Ok(scenario)
}

fn replay(source: &str) -> Result<()> {
    let scenario = read_scenario(source)?;
    let assets = Assets::locate()?;
    let mut env = FetchEnv::new(scenario.task, &assets)?;
    let obs = env
        .reset_to(scenario.object_xy, scenario.goal)
        .map_err(|e| BadScenario(format!("scenario {source}: {e}")))?;
    let stdout = std::io::stdout();
    let mut out = BufWriter::new(stdout.lock());
    write_state(&mut out, &obs, 0.0, false)?;
    for action in &scenario.actions {
        let step = env.step(*action);
        write_state(&mut out, &step.obs, step.reward, step.is_success)?;
    }
    out.flush()?;
    Ok(())
}

fn write_state(out: &mut impl Write, obs: &GoalObs, reward: f64, is_success: bool) -> Result<()> {
    let line = StateLine {
        observation: obs.observation(),
        achieved_goal: &obs.achieved_goal,
        desired_goal: &obs.desired_goal,
        reward,
        is_success: if is_success { 1.0 } else { 0.0 },
    };
    serde_json::to_writer(&mut *out, &line)?;
    out.write_all(b"\n")?;
    Ok(())
}

fn info(task: Task) -> Result<()> {
    let assets = Assets::locate()?;
    let env = FetchEnv::new(task, &assets)?;
    let sim = env.simulation();
    let info = serde_json::json!({
        "task": task,
        "gym_id": task.gym_id(),
        "observation_dim": task.obs_dim(),
        "goal_dim": fetch_env::GOAL_DIM,
        "action_dim": fetch_env::ACTION_DIM,
        "max_episode_steps": fetch_env::MAX_EPISODE_STEPS,
        "dt": env.dt(),
        "n_substeps": fetch_env::task::N_SUBSTEPS,
        "spec": task.spec(),
        "initial_gripper_xpos": env.initial_gripper_xpos(),
        "model": {"nq": sim.nq(), "nv": sim.nv(), "nu": sim.nu(), "nmocap": sim.nmocap(), "neq": sim.neq()},
        "mujoco_version": mujoco::version(),
        "assets": assets.root(),
    });
    println!("{}", serde_json::to_string_pretty(&info)?);
    Ok(())
}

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

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    xs[xs.len() / 2]
}

fn bench(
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
        println!("task {task}: {steps} random-action steps per round, median of {rounds} rounds (one core)");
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
