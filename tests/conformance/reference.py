"""Generates reference trajectories from gymnasium-robotics' own Fetch*-v4 envs.

For every task it writes scenario files (object position, goal, actions) and the expected JSON lines
that `fetchrl env replay` must reproduce. The object and goal are imposed with the same semantics as
our `reset_to`: the env's settled initial state, the object moved to object_xy, then mj_forward.

Usage: python reference.py OUT_DIR
"""
import json
import pathlib
import sys

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np
from gymnasium_robotics.utils import mujoco_utils

gym.register_envs(gymnasium_robotics)

TASKS = {
    "reach": "FetchReach-v4",
    "push": "FetchPush-v4",
    "slide": "FetchSlide-v4",
    "pick_and_place": "FetchPickAndPlace-v4",
}
STEPS = 50


def reset_to(env, object_xy, goal):
    """Our reset_to, written with gymnasium-robotics' own pieces (MujocoFetchEnv._reset_sim)."""
    m, d = env.model, env.data
    mujoco.mj_resetData(m, d)
    d.time = env.initial_time
    d.qpos[:] = np.copy(env.initial_qpos)
    d.qvel[:] = np.copy(env.initial_qvel)
    if env.has_object:
        q = mujoco_utils.get_joint_qpos(m, d, "object0:joint")
        q[:2] = object_xy
        mujoco_utils.set_joint_qpos(m, d, "object0:joint", q)
    mujoco.mj_forward(m, d)
    env.goal = np.array(goal, dtype=np.float64)
    return env._get_obs()


def line(obs, reward, success):
    return {
        "observation": obs["observation"].tolist(),
        "achieved_goal": obs["achieved_goal"].tolist(),
        "desired_goal": obs["desired_goal"].tolist(),
        "reward": float(reward),
        "is_success": float(success),
    }


def scripted_action(obs, goal, t, task):
    """A proportional controller: to the object (behind it, seen from the goal), then to the goal."""
    o = obs["observation"]
    grip = o[:3]
    if task == "reach":
        target, grip_cmd = goal, 0.0
    else:
        obj = o[3:6]
        away = obj - goal
        away[2] = 0.0
        n = np.linalg.norm(away)
        behind = obj + (0.06 * away / n if n > 1e-6 else 0.0)
        if t < 15:
            target, grip_cmd = behind + np.array([0, 0, 0.03]), 1.0
        elif t < 25:
            target, grip_cmd = obj, 1.0 if task != "pick_and_place" else -1.0
        else:
            target, grip_cmd = goal, -1.0
    a = np.zeros(4)
    a[:3] = np.clip(10.0 * (target - grip), -1.0, 1.0)
    a[3] = grip_cmd
    return a


def episode(env, task, kind, seed):
    rng = np.random.default_rng(1000 + seed)
    obs, _ = env.reset(seed=seed)
    object_xy = obs["achieved_goal"][:2].tolist() if env.has_object else None
    goal = env.goal.tolist()
    obs = reset_to(env, object_xy, goal)
    lines = [line(obs, 0.0, 0.0)]
    actions = []
    for t in range(STEPS):
        if kind == "random":
            a = rng.uniform(-1.0, 1.0, size=4)
        elif kind == "out_of_range":
            a = rng.uniform(-3.0, 3.0, size=4)
        else:
            a = scripted_action(obs, np.array(goal), t, task)
        actions.append([float(x) for x in a])
        obs, reward, _, _, info = env.step(np.array(a, dtype=np.float64))
        lines.append(line(obs, reward, info["is_success"]))
    scenario = {"task": task, "object_xy": object_xy, "goal": goal, "actions": actions}
    return scenario, lines


def main():
    out = pathlib.Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    print(f"mujoco {mujoco.__version__}, gymnasium-robotics {gymnasium_robotics.__version__}")
    for task, gym_id in TASKS.items():
        env = gym.make(gym_id).unwrapped
        cases = [("random", s) for s in range(3)] + [("scripted", s) for s in range(3, 6)] + [("out_of_range", 6)]
        for kind, seed in cases:
            scenario, lines = episode(env, task, kind, seed)
            name = f"{task}-{kind}-{seed}"
            (out / f"{name}.json").write_text(json.dumps(scenario))
            (out / f"{name}.expected.jsonl").write_text("".join(json.dumps(l) + "\n" for l in lines))
        env.close()
        print(f"{task}: {len(cases)} episodes")


if __name__ == "__main__":
    main()
