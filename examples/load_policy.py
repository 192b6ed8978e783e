#!/usr/bin/env python3
"""Load a fetchrl checkpoint's policy in PyTorch and act in gymnasium-robotics' Fetch*-v4.

Needs only PyTorch and gymnasium-robotics (the safetensors file is read with the standard
library). The actor is an `nn.Sequential` whose parameter names are the checkpoint's own:

    Linear(in, h1) ReLU Linear(h1, h2) ReLU ... Linear(hk, out)      (+ Tanh for DDPG and TD3)

with `in = obs_dim + 3` (observation, then desired goal) and `out = 4` (DDPG, TD3) or `8` (SAC:
mean and log-std; the deterministic action is tanh(mean)). Its input is normalised as in training:
`clip((clip(x, ±obs_clip) - mean) / std, ±norm_clip)` with the checkpoint's `norm.*.mean/std` and
`config.toml`'s `replay.obs_clip` / `replay.norm_clip`.

    python examples/load_policy.py runs/push --episodes 100 [--seed 0] [--json] [--solved]

`--solved` loads `solved-policy.safetensors` instead (the policy that passed the run's solve
check; the same tensor names).
"""
import argparse
import json
import struct
import sys
import tomllib
from pathlib import Path

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import torch
from torch import nn

ENV_IDS = {
    "reach": "FetchReach-v4",
    "push": "FetchPush-v4",
    "slide": "FetchSlide-v4",
    "pick_and_place": "FetchPickAndPlace-v4",
}
DTYPES = {"F32": torch.float32, "F64": torch.float64}


def read_safetensors(path: Path) -> dict[str, torch.Tensor]:
    """The safetensors format: u64 header length (LE), a JSON header, then the raw tensors."""
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    data = memoryview(raw)[8 + n :]
    tensors = {}
    for name, info in header.items():
        if name == "__metadata__" or info["dtype"] not in DTYPES:
            continue
        start, end = info["data_offsets"]
        t = torch.frombuffer(bytearray(data[start:end]), dtype=DTYPES[info["dtype"]])
        tensors[name] = t.reshape(info["shape"])
    return tensors


class Policy:
    """The checkpoint's deterministic policy: normaliser + actor network."""

    def __init__(self, run_dir: Path, solved: bool = False):
        self.config = tomllib.loads((run_dir / "config.toml").read_text())
        file = "solved-policy.safetensors" if solved else "checkpoint/state.safetensors"
        state = read_safetensors(run_dir / file)
        self.algo = self.config["agent"]["algo"]
        layers = sorted(
            {int(k.split(".")[1]) for k in state if k.startswith("actor.")}
        )
        modules: list[nn.Module] = []
        for i, index in enumerate(layers):
            w = state[f"actor.{index}.weight"]
            modules.append(nn.Linear(w.shape[1], w.shape[0]))
            if i + 1 < len(layers):
                modules.append(nn.ReLU())
        if self.algo in ("ddpg", "td3"):
            modules.append(nn.Tanh())
        self.actor = nn.Sequential(*modules)
        self.actor.load_state_dict(
            {k[len("actor."):]: v.float() for k, v in state.items() if k.startswith("actor.")}
        )
        self.actor.eval()
        replay = self.config["replay"]
        self.obs_clip, self.norm_clip = replay["obs_clip"], replay["norm_clip"]
        self.obs_mean, self.obs_std = state["norm.obs.mean"].float(), state["norm.obs.std"].float()
        self.goal_mean, self.goal_std = state["norm.goal.mean"].float(), state["norm.goal.std"].float()

    def _norm(self, x, mean, std):
        x = torch.as_tensor(np.asarray(x, dtype=np.float32))
        return ((x.clamp(-self.obs_clip, self.obs_clip) - mean) / std).clamp(-self.norm_clip, self.norm_clip)

    @torch.no_grad()
    def act(self, obs: dict) -> np.ndarray:
        x = torch.cat([
            self._norm(obs["observation"], self.obs_mean, self.obs_std),
            self._norm(obs["desired_goal"], self.goal_mean, self.goal_std),
        ])
        y = self.actor(x)
        if self.algo == "sac":
            y = torch.tanh(y[: y.shape[0] // 2])
        return y.numpy().astype(np.float64)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.add_argument("--solved", action="store_true", help="the policy that passed the solve check")
    args = p.parse_args()
    policy = Policy(args.run_dir, args.solved)
    gym.register_envs(gymnasium_robotics)
    env = gym.make(ENV_IDS[policy.config["task"]])
    successes, distances = 0, []
    for i in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + i)
        for _ in range(50):
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            if terminated or truncated:
                break
        successes += int(info["is_success"])
        distances.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
    result = {
        "task": policy.config["task"],
        "algo": policy.algo,
        "episodes": args.episodes,
        "success_rate": successes / args.episodes,
        "mean_final_distance": float(np.mean(distances)),
    }
    print(json.dumps(result) if args.json else
          f"{result['task']} {result['algo']}: success {result['success_rate']:.2f} over {args.episodes} episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
