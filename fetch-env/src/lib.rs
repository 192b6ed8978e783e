//! The Fetch robot tasks of the study — Reach, Push, Slide, Pick-and-Place — with the semantics of
//! gymnasium-robotics' `Fetch*-v4`, behind one goal-conditioned interface.
//!
//! Each [`FetchEnv`] owns its MuJoCo simulation; `reset` and `step` allocate nothing, and the same
//! seed gives the same episode bit for bit.

pub mod assets;
mod env;
pub mod reward;
pub mod rotations;
pub mod task;

pub use assets::{AssetError, Assets};
pub use env::{final_distance, FetchEnv, FETCH_CAMERA};
pub use reward::{goal_distance, GoalReward, RewardType};
pub use task::{Task, TaskSpec, ACTION_DIM, GOAL_DIM, MAX_EPISODE_STEPS, MAX_OBS_DIM};

/// What can go wrong building or driving an environment.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EnvError {
    #[error(transparent)]
    Assets(#[from] AssetError),
    #[error(transparent)]
    Mujoco(#[from] mujoco::Error),
    #[error("unexpected Fetch model: {0}")]
    Model(String),
    #[error("invalid input: {0}")]
    BadInput(String),
}

/// A goal-conditioned observation: the v4 `observation`, `achieved_goal` and `desired_goal`.
/// Fixed-size so it can be returned by value without allocating.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalObs {
    /// The first `obs_dim` entries are the observation; the rest are zero.
    pub observation: [f64; MAX_OBS_DIM],
    /// 10 for Reach, 25 for the object tasks.
    pub obs_dim: usize,
    pub achieved_goal: [f64; 3],
    pub desired_goal: [f64; 3],
}

impl GoalObs {
    /// The observation vector proper.
    pub fn observation(&self) -> &[f64] {
        &self.observation[..self.obs_dim]
    }
}

/// The result of one environment step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub obs: GoalObs,
    pub reward: f64,
    pub is_success: bool,
    /// True once the episode reached its 50 steps. Fetch tasks never terminate, so a learner must
    /// bootstrap through this time limit.
    pub truncated: bool,
}

/// The goal-env interface every task implements.
pub trait GoalEnv: Send {
    fn task(&self) -> Task;

    /// The reward rule, for batched relabelling away from the env.
    fn reward_rule(&self) -> GoalReward;

    /// Starts an episode: reseeds when `seed` is given, restores the settled initial state, draws
    /// the object position and the goal.
    fn reset(&mut self, seed: Option<u64>) -> GoalObs;

    /// The same initial state as `reset`, with the object at `object_xy` (drawn when `None` on
    /// object tasks; must be `None` for Reach) and the given goal.
    fn reset_to(
        &mut self,
        object_xy: Option<[f64; 2]>,
        goal: [f64; 3],
    ) -> Result<GoalObs, EnvError>;

    /// Applies one action (clipped to [-1, 1]) for 20 substeps.
    fn step(&mut self, action: [f64; 4]) -> Step;

    /// `step` for single-precision policy outputs.
    fn step_f32(&mut self, action: [f32; 4]) -> Step {
        self.step(action.map(f64::from))
    }

    /// Batched rewards over flat 3-D goal arrays (see [`GoalReward::compute_reward`]).
    fn compute_reward<T: Copy + Into<f64>, R: From<f32>>(
        &self,
        achieved: &[T],
        desired: &[T],
        out: &mut [R],
    ) where
        Self: Sized,
    {
        self.reward_rule().compute_reward(achieved, desired, out)
    }

    fn obs_dim(&self) -> usize {
        self.task().obs_dim()
    }
}
