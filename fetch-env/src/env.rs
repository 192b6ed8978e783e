//! One Fetch environment: the MuJoCo simulation plus the v4 step, reset and observation logic.

use mujoco::{EqualityType, JointType, ObjKind, Simulation};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use crate::assets::Assets;
use crate::reward::{goal_distance, GoalReward, RewardType};
use crate::rotations::mat2euler;
use crate::task::*;
use crate::{EnvError, GoalEnv, GoalObs, Step};

/// A mocap weld: mocap index and the body it drags.
#[derive(Debug, Clone, Copy)]
struct Weld {
    mocap: usize,
    body: usize,
}

/// A gripper actuator: whether it is a position servo (bias term) and its joint's qpos address.
#[derive(Debug, Clone, Copy)]
struct GripperActuator {
    has_bias: bool,
    qpos_addr: usize,
}

/// Model indices resolved once at construction, so stepping does no name look-ups.
#[derive(Debug, Clone)]
struct Ids {
    grip_site: usize,
    /// The object, for tasks with one.
    object: Option<ObjectIds>,
    mocap_body: usize,
    /// qpos and qvel addresses of the last two `robot*` joints (the fingers), in joint order, as
    /// gymnasium-robotics' `robot_get_obs(...)[-2:]` takes them.
    finger_qpos: [usize; 2],
    finger_dof: [usize; 2],
    welds: Vec<Weld>,
    actuators: Vec<GripperActuator>,
}

/// Where the object lives in the model: site `object0` and `object0:joint`'s qpos and dof
/// (qvel) addresses.
#[derive(Debug, Clone, Copy)]
struct ObjectIds {
    site: usize,
    qpos: usize,
    dof: usize,
}

/// gymnasium-robotics' default Fetch camera (`fetch_env.py`, `DEFAULT_CAMERA_CONFIG`).
pub const FETCH_CAMERA: mujoco::Camera = mujoco::Camera {
    distance: 2.5,
    azimuth: 132.0,
    elevation: -14.0,
    lookat: [1.3, 0.75, 0.55],
};

/// A Fetch task with Fetch*-v4 semantics. Reset and step allocate nothing.
pub struct FetchEnv {
    task: Task,
    spec: &'static TaskSpec,
    reward: GoalReward,
    sim: Simulation,
    ids: Ids,
    rng: Pcg64,
    /// Seconds per env step: n_substeps × timestep.
    dt: f64,
    initial_time: f64,
    initial_qpos: Vec<f64>,
    initial_qvel: Vec<f64>,
    /// Grip-site position after settling: the centre of goal and object sampling.
    initial_gripper_xpos: [f64; 3],
    /// Object height after settling (the table surface goal height); 0 without an object.
    height_offset: f64,
    goal: [f64; 3],
    elapsed: usize,
    /// The share of `reset`s that start with the object in the gripper (see
    /// [`FetchEnv::set_grasped_starts`]); 0, gymnasium's reset, unless set.
    grasped_starts: f64,
    /// Jacobian scratch, 3 × nv each.
    jacp: Vec<f64>,
    jacr: Vec<f64>,
}

impl FetchEnv {
    /// Builds `task` from verified assets with the sparse reward.
    pub fn new(task: Task, assets: &Assets) -> Result<Self, EnvError> {
        Self::with_reward(task, assets, RewardType::Sparse)
    }

    /// Builds `task` with the given reward type and runs the v4 initialisation (initial joints,
    /// weld reset, mocap placement, 10 settling steps), then snapshots the initial state.
    pub fn with_reward(
        task: Task,
        assets: &Assets,
        reward_type: RewardType,
    ) -> Result<Self, EnvError> {
        let spec = task.spec();
        let sim = Simulation::from_xml(&assets.model(spec.model_file))?;
        let ids = resolve_ids(&sim, spec)?;
        let nv = sim.nv();
        let dt = N_SUBSTEPS as f64 * sim.timestep();
        let mut env = FetchEnv {
            task,
            spec,
            reward: GoalReward {
                distance_threshold: spec.distance_threshold,
                reward_type,
            },
            initial_time: 0.0,
            initial_qpos: vec![0.0; sim.nq()],
            initial_qvel: vec![0.0; nv],
            sim,
            ids,
            rng: Pcg64::seed_from_u64(0),
            dt,
            initial_gripper_xpos: [0.0; 3],
            height_offset: 0.0,
            goal: [0.0; 3],
            elapsed: 0,
            grasped_starts: 0.0,
            jacp: vec![0.0; 3 * nv],
            jacr: vec![0.0; 3 * nv],
        };
        env.setup()?;
        Ok(env)
    }

    /// `_env_setup` of gymnasium-robotics' MujocoFetchEnv.
    fn setup(&mut self) -> Result<(), EnvError> {
        let spec = self.spec;
        for (k, value) in spec.initial_slides.iter().enumerate() {
            let j = self.sim.id(ObjKind::Joint, &format!("robot0:slide{k}"))?;
            let adr = self.sim.joint_qpos_addr(j)?;
            self.sim.qpos_mut()[adr] = *value;
        }
        if let (Some(q), Some(object)) = (spec.initial_object, self.ids.object) {
            self.sim.qpos_mut()[object.qpos..object.qpos + 7].copy_from_slice(&q);
        }
        // reset_mocap_welds: identity relative pose for every weld, then forward.
        for i in 0..self.sim.neq() {
            if self.sim.equality(i)?.0 == EqualityType::Weld {
                self.sim.eq_data_mut(i)?[..7].copy_from_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
            }
        }
        self.sim.forward();
        self.sim.forward();
        let grip = self.sim.site_xpos(self.ids.grip_site);
        let mocap = self
            .sim
            .body_mocap_id(self.ids.mocap_body)?
            .ok_or(EnvError::Model("robot0:mocap is not a mocap body".into()))?;
        let target = [
            GRIPPER_START_OFFSET[0] + grip[0],
            GRIPPER_START_OFFSET[1] + grip[1],
            GRIPPER_START_OFFSET[2] + spec.gripper_extra_height + grip[2],
        ];
        *self.sim.mocap_pos_mut(mocap) = target;
        *self.sim.mocap_quat_mut(mocap) = ROTATION_DELTA;
        for _ in 0..SETTLE_STEPS * N_SUBSTEPS {
            self.sim.step();
        }
        self.initial_gripper_xpos = self.sim.site_xpos(self.ids.grip_site);
        if let Some(object) = self.ids.object {
            self.height_offset = self.sim.site_xpos(object.site)[2];
        }
        self.initial_time = self.sim.time();
        self.initial_qpos.copy_from_slice(self.sim.qpos());
        self.initial_qvel.copy_from_slice(self.sim.qvel());
        Ok(())
    }

    /// The grip-site position after settling (centre of goal sampling).
    pub fn initial_gripper_xpos(&self) -> [f64; 3] {
        self.initial_gripper_xpos
    }
    /// Makes a share `p` of the episodes `reset` starts begin with the object held between the
    /// closed fingers at the grip site, the goal drawn as usual: Andrychowicz et al. (2017, §4)
    /// start half of Pick-and-Place's training episodes so, because lifting is otherwise found
    /// only by chance. For training only: a test episode must start as gymnasium's do (p = 0,
    /// the default). Refused for a task whose gripper is blocked or that has no object, and for
    /// p outside [0, 1].
    pub fn set_grasped_starts(&mut self, p: f64) -> Result<(), EnvError> {
        if !(0.0..=1.0).contains(&p) {
            return Err(EnvError::BadInput(format!(
                "grasped_starts = {p} is not a share in [0, 1]"
            )));
        }
        if p > 0.0 && !self.task.can_hold_object() {
            return Err(EnvError::BadInput(format!(
                "grasped_starts = {p}: {} has no object the gripper can hold",
                self.task
            )));
        }
        self.grasped_starts = p;
        Ok(())
    }

    /// Seconds of simulated time per step.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    /// The current goal.
    pub fn goal(&self) -> [f64; 3] {
        self.goal
    }
    /// Whether the current goal is for an object above the table (Pick-and-Place draws half its
    /// goals so): reachable only by lifting it. Never for Reach, which has no object.
    pub fn goal_in_the_air(&self) -> bool {
        self.spec.has_object && self.spec.target_in_the_air && self.goal[2] > self.height_offset
    }
    /// Steps taken since the last reset.
    pub fn elapsed(&self) -> usize {
        self.elapsed
    }
    /// An offscreen renderer of this env's scene (see [`FetchEnv::render`]).
    pub fn renderer(
        &mut self,
        width: usize,
        height: usize,
    ) -> Result<mujoco::Renderer, mujoco::RenderError> {
        mujoco::Renderer::new(&mut self.sim, width, height)
    }

    /// The current state from gymnasium-robotics' default Fetch camera, RGB rows top to bottom.
    /// As its `_render_callback` does, the `target0` site is first moved onto the goal (by the
    /// offset of site 0) and the derived quantities recomputed; the dynamics are untouched.
    pub fn render<'r>(&mut self, renderer: &'r mut mujoco::Renderer) -> &'r [u8] {
        if let Ok(target) = self.sim.id(ObjKind::Site, "target0") {
            let (xpos, pos) = (self.sim.site_xpos(0), self.sim.site_pos(0));
            let goal = self.goal;
            let p = self.sim.site_pos_mut(target);
            for k in 0..3 {
                p[k] = goal[k] - (xpos[k] - pos[k]);
            }
            self.sim.forward();
        }
        renderer.render(&self.sim, &FETCH_CAMERA)
    }

    /// The underlying simulation (for benchmarks and diagnostics).
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// `_reset_sim` up to (not including) the object placement: the snapshot after settling.
    fn restore_initial_state(&mut self) {
        self.sim.reset_data();
        self.sim.set_time(self.initial_time);
        self.sim.qpos_mut().copy_from_slice(&self.initial_qpos);
        self.sim.qvel_mut().copy_from_slice(&self.initial_qvel);
        self.sim.act_mut().fill(0.0);
        self.elapsed = 0;
    }

    fn place_object(&mut self, xy: [f64; 2]) {
        if let Some(object) = self.ids.object {
            self.sim.qpos_mut()[object.qpos..object.qpos + 2].copy_from_slice(&xy);
        }
    }

    /// Opens the fingers (they start shut), then closes them on the object while it is held at
    /// the grip site (put back there, at rest and upright, before each substep), and lets it go:
    /// the fingers come to rest against its faces whatever the geometry, as they would had the
    /// policy grasped it. The arm holds still meanwhile (the action's deltas are zero).
    fn grasp_object(&mut self) {
        let Some(ObjectIds { qpos: adr, dof, .. }) = self.ids.object else {
            return;
        };
        for f in self.ids.finger_qpos {
            self.sim.qpos_mut()[f] = FINGER_OPEN;
        }
        self.sim.forward();
        let grip = self.sim.site_xpos(self.ids.grip_site);
        self.apply_action([0.0, 0.0, 0.0, -1.0]);
        for _ in 0..GRASP_SUBSTEPS {
            let q = self.sim.qpos_mut();
            q[adr..adr + 3].copy_from_slice(&grip);
            q[adr + 3..adr + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
            self.sim.qvel_mut()[dof..dof + 6].fill(0.0);
            self.sim.step();
        }
        self.sim.forward();
    }

    /// Object xy = gripper xy + U(±obj_range)², redrawn until at least 0.1 m from the gripper.
    fn sample_object_xy(&mut self) -> [f64; 2] {
        let g = self.initial_gripper_xpos;
        let r = self.spec.obj_range;
        loop {
            let xy = [g[0] + self.uniform(-r, r), g[1] + self.uniform(-r, r)];
            if ((xy[0] - g[0]).powi(2) + (xy[1] - g[1]).powi(2)).sqrt() >= 0.1 {
                return xy;
            }
        }
    }

    /// `_sample_goal` of BaseFetchEnv.
    fn sample_goal(&mut self) -> [f64; 3] {
        let g = self.initial_gripper_xpos;
        let r = self.spec.target_range;
        let mut goal = [
            g[0] + self.uniform(-r, r),
            g[1] + self.uniform(-r, r),
            g[2] + self.uniform(-r, r),
        ];
        if self.spec.has_object {
            for (x, o) in goal.iter_mut().zip(self.spec.target_offset) {
                *x += o;
            }
            goal[2] = self.height_offset;
            if self.spec.target_in_the_air && self.rng.gen::<f64>() < 0.5 {
                goal[2] += self.uniform(0.0, 0.45);
            }
        }
        goal
    }

    /// numpy's `uniform(low, high)`: low + (high − low)·U[0, 1).
    fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.rng.gen::<f64>()
    }

    /// The v4 observation of the current state (`_get_obs`).
    fn observe(&mut self) -> GoalObs {
        let dt = self.dt;
        let ids = &self.ids;
        let grip_pos = self.sim.site_xpos(ids.grip_site);
        let (grip_vel, _) = self
            .sim
            .site_velocity(ids.grip_site, &mut self.jacp, &mut self.jacr);
        let grip_velp = grip_vel.map(|v| v * dt);
        let qpos = self.sim.qpos();
        let qvel = self.sim.qvel();
        let gripper_state = [qpos[ids.finger_qpos[0]], qpos[ids.finger_qpos[1]]];
        let gripper_vel = [qvel[ids.finger_dof[0]] * dt, qvel[ids.finger_dof[1]] * dt];

        let mut obs = GoalObs {
            observation: [0.0; MAX_OBS_DIM],
            obs_dim: self.task.obs_dim(),
            achieved_goal: grip_pos,
            desired_goal: self.goal,
        };
        let o = &mut obs.observation;
        match ids.object {
            None => {
                o[0..3].copy_from_slice(&grip_pos);
                o[3..5].copy_from_slice(&gripper_state);
                o[5..8].copy_from_slice(&grip_velp);
                o[8..10].copy_from_slice(&gripper_vel);
            }
            Some(ObjectIds { site, .. }) => {
                let object_pos = self.sim.site_xpos(site);
                let object_rot = mat2euler(&self.sim.site_xmat(site));
                let (velp, velr) = self.sim.site_velocity(site, &mut self.jacp, &mut self.jacr);
                let mut object_velp = velp.map(|v| v * dt);
                let object_velr = velr.map(|v| v * dt);
                let mut object_rel_pos = [0.0; 3];
                for k in 0..3 {
                    object_rel_pos[k] = object_pos[k] - grip_pos[k];
                    object_velp[k] -= grip_velp[k];
                }
                o[0..3].copy_from_slice(&grip_pos);
                o[3..6].copy_from_slice(&object_pos);
                o[6..9].copy_from_slice(&object_rel_pos);
                o[9..11].copy_from_slice(&gripper_state);
                o[11..14].copy_from_slice(&object_rot);
                o[14..17].copy_from_slice(&object_velp);
                o[17..20].copy_from_slice(&object_velr);
                o[20..23].copy_from_slice(&grip_velp);
                o[23..25].copy_from_slice(&gripper_vel);
                obs.achieved_goal = object_pos;
            }
        }
        obs
    }

    /// Applies the clipped action to ctrl and mocap (`_set_action`).
    fn apply_action(&mut self, action: [f64; 4]) {
        // np.clip(action, -1, 1). A NaN would poison the simulation for the rest of the episode, so
        // it is treated as 0 (gymnasium-robotics would propagate it).
        let a = action.map(|x| if x.is_nan() { 0.0 } else { x.clamp(-1.0, 1.0) });
        let gripper = if self.spec.block_gripper {
            [0.0, 0.0]
        } else {
            [a[3], a[3]]
        };
        // ctrl_set_action: position servos get a target relative to the current joint position.
        for (i, act) in self.ids.actuators.iter().enumerate() {
            let g = gripper[i.min(1)];
            let value = if act.has_bias {
                self.sim.qpos()[act.qpos_addr] + g
            } else {
                g
            };
            self.sim.ctrl_mut()[i] = value;
        }
        // mocap_set_action: snap each mocap onto its welded body, then add the deltas.
        for w in &self.ids.welds {
            let (xpos, xquat) = (self.sim.body_xpos(w.body), self.sim.body_xquat(w.body));
            let pos = self.sim.mocap_pos_mut(w.mocap);
            for k in 0..3 {
                pos[k] = xpos[k] + a[k] * POSITION_SCALE;
            }
            let quat = self.sim.mocap_quat_mut(w.mocap);
            for k in 0..4 {
                quat[k] = xquat[k] + ROTATION_DELTA[k];
            }
        }
    }

    /// Forces the fingers shut when the gripper is blocked (`_step_callback`).
    fn after_substeps(&mut self) {
        if self.spec.block_gripper {
            let [a, b] = self.ids.finger_qpos;
            let q = self.sim.qpos_mut();
            q[a] = 0.0;
            q[b] = 0.0;
            self.sim.forward();
        }
    }

    fn outcome(&mut self) -> Step {
        self.elapsed += 1;
        let obs = self.observe();
        Step {
            reward: self.reward.reward(&obs.achieved_goal, &obs.desired_goal),
            is_success: self
                .reward
                .is_success(&obs.achieved_goal, &obs.desired_goal),
            truncated: self.elapsed >= MAX_EPISODE_STEPS,
            obs,
        }
    }

    /// One step with the physics part timed separately: `physics` grows by the time spent in the 20
    /// bare `mj_step` calls. For the benchmark's raw bound; behaves exactly like `step`.
    pub fn step_timing_physics(
        &mut self,
        action: [f64; 4],
        physics: &mut std::time::Duration,
    ) -> Step {
        self.apply_action(action);
        let t0 = std::time::Instant::now();
        for _ in 0..N_SUBSTEPS {
            self.sim.step();
        }
        *physics += t0.elapsed();
        self.after_substeps();
        self.outcome()
    }
}

impl GoalEnv for FetchEnv {
    fn task(&self) -> Task {
        self.task
    }

    fn reward_rule(&self) -> GoalReward {
        self.reward
    }

    fn reset(&mut self, seed: Option<u64>) -> GoalObs {
        if let Some(seed) = seed {
            self.rng = Pcg64::seed_from_u64(seed);
        }
        self.restore_initial_state();
        if self.spec.has_object {
            let xy = self.sample_object_xy();
            self.place_object(xy);
        }
        self.sim.forward();
        self.goal = self.sample_goal();
        // Drawn only when asked for, so p = 0 leaves gymnasium's random sequence as it is.
        if self.grasped_starts > 0.0 && self.rng.gen::<f64>() < self.grasped_starts {
            self.grasp_object();
        }
        self.observe()
    }

    fn reset_to(
        &mut self,
        object_xy: Option<[f64; 2]>,
        goal: [f64; 3],
    ) -> Result<GoalObs, EnvError> {
        if !goal.iter().all(|x| x.is_finite()) {
            return Err(EnvError::BadInput(format!("goal {goal:?} is not finite")));
        }
        let xy = match (self.spec.has_object, object_xy) {
            (false, Some(_)) => {
                return Err(EnvError::BadInput(format!(
                    "{} has no object; object_xy must be null",
                    self.task
                )))
            }
            (false, None) => None,
            (true, Some(xy)) if xy.iter().all(|x| x.is_finite()) => Some(xy),
            (true, Some(xy)) => {
                return Err(EnvError::BadInput(format!(
                    "object_xy {xy:?} is not finite"
                )))
            }
            (true, None) => Some(self.sample_object_xy()),
        };
        self.restore_initial_state();
        if let Some(xy) = xy {
            self.place_object(xy);
        }
        self.sim.forward();
        self.goal = goal;
        Ok(self.observe())
    }

    fn step(&mut self, action: [f64; 4]) -> Step {
        self.apply_action(action);
        for _ in 0..N_SUBSTEPS {
            self.sim.step();
        }
        self.after_substeps();
        self.outcome()
    }
}

fn resolve_ids(sim: &Simulation, spec: &TaskSpec) -> Result<Ids, EnvError> {
    let grip_site = sim.id(ObjKind::Site, "robot0:grip")?;
    let mocap_body = sim.id(ObjKind::Body, "robot0:mocap")?;
    let object = if spec.has_object {
        let site = sim.id(ObjKind::Site, "object0")?;
        let joint = sim.id(ObjKind::Joint, "object0:joint")?;
        if sim.joint_type(joint)? != JointType::Free {
            return Err(EnvError::Model("object0:joint is not a free joint".into()));
        }
        Some(ObjectIds {
            site,
            qpos: sim.joint_qpos_addr(joint)?,
            dof: sim.joint_dof_addr(joint)?,
        })
    } else {
        None
    };
    let robot_joints: Vec<usize> = (0..sim.njnt())
        .filter(|&j| sim.name(ObjKind::Joint, j).starts_with("robot"))
        .collect();
    let [.., j0, j1] = robot_joints[..] else {
        return Err(EnvError::Model("fewer than two robot joints".into()));
    };
    let finger_qpos = [sim.joint_qpos_addr(j0)?, sim.joint_qpos_addr(j1)?];
    let finger_dof = [sim.joint_dof_addr(j0)?, sim.joint_dof_addr(j1)?];
    let mut welds = Vec::new();
    for i in 0..sim.neq() {
        let (kind, a, b) = sim.equality(i)?;
        if kind != EqualityType::Weld {
            continue;
        }
        let weld = match (sim.body_mocap_id(a)?, sim.body_mocap_id(b)?) {
            (Some(mocap), _) => Weld { mocap, body: b },
            (None, Some(mocap)) => Weld { mocap, body: a },
            (None, None) => return Err(EnvError::Model(format!("weld {i} joins no mocap body"))),
        };
        welds.push(weld);
    }
    let mut actuators = Vec::new();
    for i in 0..sim.nu() {
        let joint = sim.actuator_target(i)?;
        actuators.push(GripperActuator {
            has_bias: sim.actuator_has_bias(i)?,
            qpos_addr: sim.joint_qpos_addr(joint)?,
        });
    }
    if actuators.len() > 2 {
        return Err(EnvError::Model(format!(
            "{} actuators; Fetch has at most the two fingers",
            actuators.len()
        )));
    }
    Ok(Ids {
        grip_site,
        object,
        mocap_body,
        finger_qpos,
        finger_dof,
        welds,
        actuators,
    })
}

/// Distance from the achieved to the desired goal of an observation.
pub fn final_distance(obs: &GoalObs) -> f64 {
    goal_distance(&obs.achieved_goal, &obs.desired_goal)
}
