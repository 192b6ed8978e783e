//! The four Fetch tasks and their constants, as gymnasium-robotics 1.4.2 defines them (`envs/fetch/*.py`).

use serde::{Deserialize, Serialize};

/// One of the study's four manipulation tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    Reach,
    Push,
    Slide,
    PickAndPlace,
}

impl Task {
    pub const ALL: [Task; 4] = [Task::Reach, Task::Push, Task::Slide, Task::PickAndPlace];

    /// The task's spec: model file, initial joints and sampling ranges.
    pub fn spec(self) -> &'static TaskSpec {
        match self {
            Task::Reach => &REACH,
            Task::Push => &PUSH,
            Task::Slide => &SLIDE,
            Task::PickAndPlace => &PICK_AND_PLACE,
        }
    }

    /// The snake_case name used in scenario files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Task::Reach => "reach",
            Task::Push => "push",
            Task::Slide => "slide",
            Task::PickAndPlace => "pick_and_place",
        }
    }

    /// The gymnasium-robotics id this task reproduces.
    pub fn gym_id(self) -> &'static str {
        match self {
            Task::Reach => "FetchReach-v4",
            Task::Push => "FetchPush-v4",
            Task::Slide => "FetchSlide-v4",
            Task::PickAndPlace => "FetchPickAndPlace-v4",
        }
    }

    /// Whether the gripper can hold the task's object (Pick-and-Place: an object and fingers
    /// that open), so that an episode may start with it grasped.
    pub fn can_hold_object(self) -> bool {
        self.spec().has_object && !self.spec().block_gripper
    }

    /// Length of the `observation` vector (10 for Reach, 25 with an object).
    pub fn obs_dim(self) -> usize {
        if self.spec().has_object {
            25
        } else {
            10
        }
    }
}

impl std::str::FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().replace('-', "_").as_str() {
            "reach" => Ok(Task::Reach),
            "push" => Ok(Task::Push),
            "slide" => Ok(Task::Slide),
            "pick_and_place" | "pickandplace" => Ok(Task::PickAndPlace),
            _ => Err(format!(
                "unknown task {s:?}: expected reach, push, slide or pick_and_place"
            )),
        }
    }
}

impl std::fmt::Display for Task {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Constants of one task (gymnasium-robotics `Mujoco*Env.__init__`).
#[derive(Debug, Clone, Serialize)]
pub struct TaskSpec {
    /// The MJCF file under `fetch/`.
    pub model_file: &'static str,
    pub has_object: bool,
    /// Fingers held shut (their qpos forced to 0 after every step) and the gripper action ignored.
    pub block_gripper: bool,
    /// Height added to the gripper's start above the table.
    pub gripper_extra_height: f64,
    /// With probability 0.5 the goal is lifted by U(0, 0.45) (Pick-and-Place).
    pub target_in_the_air: bool,
    pub target_offset: [f64; 3],
    /// Object xy is drawn from gripper xy ± obj_range.
    pub obj_range: f64,
    /// Goal is drawn from gripper ± target_range.
    pub target_range: f64,
    pub distance_threshold: f64,
    /// Initial robot slide joints (robot0:slide0, slide1, slide2).
    pub initial_slides: [f64; 3],
    /// Initial object free-joint qpos (position, quaternion), when there is an object.
    pub initial_object: Option<[f64; 7]>,
}

/// Simulation substeps per environment step (`n_substeps`).
pub const N_SUBSTEPS: usize = 20;
/// Steps per episode (gymnasium's TimeLimit for Fetch*-v4).
pub const MAX_EPISODE_STEPS: usize = 50;
/// Metres of mocap motion per unit action.
pub const POSITION_SCALE: f64 = 0.05;
/// The fixed end-effector rotation added to the mocap quaternion every step.
pub const ROTATION_DELTA: [f64; 4] = [1.0, 0.0, 1.0, 0.0];
/// Offset of the gripper start relative to the grip site before `gripper_extra_height`.
pub const GRIPPER_START_OFFSET: [f64; 3] = [-0.498, 0.005, -0.431];
/// Environment steps of settling after placing the mocap at start.
pub const SETTLE_STEPS: usize = 10;
/// Substeps the fingers get to close on the object of a grasped start (0.2 s of simulated time,
/// the cost of 5 env steps): from wide open they rest on the 5 cm box (0.024 each) after ~90.
pub const GRASP_SUBSTEPS: usize = 100;
/// Each finger joint's upper limit (`range="0 0.05"` in robot.xml): wide open.
pub const FINGER_OPEN: f64 = 0.05;
/// Action dimension (dx, dy, dz, gripper).
pub const ACTION_DIM: usize = 4;
/// Goal dimension.
pub const GOAL_DIM: usize = 3;
/// Largest observation length across tasks.
pub const MAX_OBS_DIM: usize = 25;

const REACH: TaskSpec = TaskSpec {
    model_file: "reach.xml",
    has_object: false,
    block_gripper: true,
    gripper_extra_height: 0.2,
    target_in_the_air: true,
    target_offset: [0.0; 3],
    obj_range: 0.15,
    target_range: 0.15,
    distance_threshold: 0.05,
    initial_slides: [0.4049, 0.48, 0.0],
    initial_object: None,
};

const PUSH: TaskSpec = TaskSpec {
    model_file: "push.xml",
    has_object: true,
    block_gripper: true,
    gripper_extra_height: 0.0,
    target_in_the_air: false,
    target_offset: [0.0; 3],
    obj_range: 0.15,
    target_range: 0.15,
    distance_threshold: 0.05,
    initial_slides: [0.405, 0.48, 0.0],
    initial_object: Some([1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0]),
};

const SLIDE: TaskSpec = TaskSpec {
    model_file: "slide.xml",
    has_object: true,
    block_gripper: true,
    gripper_extra_height: -0.02,
    target_in_the_air: false,
    target_offset: [0.4, 0.0, 0.0],
    obj_range: 0.1,
    target_range: 0.3,
    distance_threshold: 0.05,
    initial_slides: [0.05, 0.48, 0.0],
    initial_object: Some([1.7, 1.1, 0.41, 1.0, 0.0, 0.0, 0.0]),
};

const PICK_AND_PLACE: TaskSpec = TaskSpec {
    model_file: "pick_and_place.xml",
    has_object: true,
    block_gripper: false,
    gripper_extra_height: 0.2,
    target_in_the_air: true,
    target_offset: [0.0; 3],
    obj_range: 0.15,
    target_range: 0.15,
    distance_threshold: 0.05,
    initial_slides: [0.405, 0.48, 0.0],
    initial_object: Some([1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0]),
};
