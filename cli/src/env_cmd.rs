//! `fetchrl env ...`: replay a scenario, print a task's constants, benchmark stepping (the
//! `bench` crate's).

use std::io::{BufWriter, Read, Write};
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use fetch_env::{Assets, FetchEnv, GoalEnv, GoalObs, Task};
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
        } => bench::env::bench(task, steps, rounds, python, json),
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
