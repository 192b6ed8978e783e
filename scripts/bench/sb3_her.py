"""The peer fetchrl is measured against: Stable-Baselines3 + HER on gymnasium-robotics' Fetch*-v4.

Two measurements (issue 13), each printed as one JSON object on stdout:

  epoch  the study's settings (DDPG/TD3 3x256, SAC 2x256, lr 1e-4, gamma 0.98, tau 0.05, batch 256,
         HER future k=4) with fetchrl's paper-preset epoch: 50 episodes of 50 steps and 40 gradient
         steps of 256 after each episode (2,000 per epoch). Seconds per epoch, epoch to epoch.
  solve  rl-zoo's tuned entry for the task (hyperparams/tqc.yml: TQC, 3x512, 2 critics, batch
         2048 (FetchPickAndPlace-v1: 1024), lr 1e-3, gamma 0.95, tau 0.05, HER future k=4, one
         gradient step per env step) for a wall-clock budget; every `--eval-every` epochs (2,500
         env steps) 100 deterministic test episodes, with the training clock stopped while they
         run (generous to the peer: fetchrl's wall time includes its evaluator).

Torch runs on `--threads` threads (2: the whole machine, as fetchrl's learner uses it).
"""

import argparse
import json
import sys
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import torch
import stable_baselines3 as sb3
from stable_baselines3 import DDPG, SAC, TD3, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise

gym.register_envs(gymnasium_robotics)

TASKS = {
    "reach": "FetchReach-v4",
    "push": "FetchPush-v4",
    "slide": "FetchSlide-v4",
    "pick_and_place": "FetchPickAndPlace-v4",
}
EPISODE_STEPS = 50
EPISODES_PER_EPOCH = 50
HER = dict(n_sampled_goal=4, goal_selection_strategy="future")


class EpochClock(BaseCallback):
    """Marks the end of every epoch (50 finished episodes) on a training clock that stops while
    `on_epoch` (test episodes) runs; training ends once the clock passes `budget_s`."""

    def __init__(self, on_epoch=None, budget_s=float("inf")):
        super().__init__()
        self.episodes = 0
        self.paused_s = 0.0
        self.start = time.perf_counter()
        self.epoch_ends = []
        self.on_epoch = on_epoch
        self.budget_s = budget_s

    def elapsed(self):
        return time.perf_counter() - self.start - self.paused_s

    def _on_step(self):
        self.episodes += int(np.sum(self.locals["dones"]))
        if self.episodes >= EPISODES_PER_EPOCH * (len(self.epoch_ends) + 1):
            self.epoch_ends.append(self.elapsed())
            if self.on_epoch is not None:
                t0 = time.perf_counter()
                self.on_epoch(len(self.epoch_ends), self.elapsed())
                self.paused_s += time.perf_counter() - t0
        return self.elapsed() < self.budget_s


def study_model(algo, env, seed):
    """The study's settings on fetchrl's paper-preset epoch (40 gradient steps per episode)."""
    common = dict(
        learning_rate=1e-4,
        buffer_size=1_000_000,
        batch_size=256,
        tau=0.05,
        gamma=0.98,
        train_freq=(1, "episode"),
        gradient_steps=40,
        learning_starts=EPISODE_STEPS,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=HER,
        seed=seed,
        verbose=0,
    )
    n_actions = env.action_space.shape[0]
    noise = NormalActionNoise(np.zeros(n_actions), 0.2 * np.ones(n_actions))
    if algo == "ddpg":
        return DDPG("MultiInputPolicy", env, action_noise=noise,
                    policy_kwargs=dict(net_arch=[256, 256, 256]), **common)
    if algo == "td3":
        return TD3("MultiInputPolicy", env, action_noise=noise,
                   policy_kwargs=dict(net_arch=[256, 256, 256]), **common)
    return SAC("MultiInputPolicy", env, policy_kwargs=dict(net_arch=[256, 256]), **common)


# rl-zoo's hyperparams/tqc.yml entries per task (Fetch*-v1 there): the same but for the batch.
# (Its FetchReach-v1 entry is another kind, 2 x 64 with observation normalisation: not run here.)
ZOO_ENTRY = {
    "push": ("FetchPush-v1", 2048),
    "slide": ("FetchSlide-v1", 2048),
    "pick_and_place": ("FetchPickAndPlace-v1", 1024),
}


def zoo_model(task, env, seed):
    """rl-zoo's tuned entry for `task` (hyperparams/tqc.yml)."""
    from sb3_contrib import TQC

    return TQC(
        "MultiInputPolicy", env,
        buffer_size=1_000_000, batch_size=ZOO_ENTRY[task][1], gamma=0.95,
        learning_rate=1e-3, tau=0.05,
        replay_buffer_class=HerReplayBuffer, replay_buffer_kwargs=HER,
        policy_kwargs=dict(net_arch=[512, 512, 512], n_critics=2), seed=seed, verbose=0,
    )


def success_rate(model, env_id, episodes, seed):
    """Deterministic test episodes; success is the last step's `is_success`."""
    env = gym.make(env_id)
    wins = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        for _ in range(EPISODE_STEPS):
            action, _ = model.predict(obs, deterministic=True)
            obs, _, _, _, info = env.step(action)
        wins += int(info["is_success"] > 0.5)
    env.close()
    return wins / episodes


def run_epoch(args):
    env = gym.make(TASKS[args.task])
    model = study_model(args.algo, env, args.seed)
    clock = EpochClock()
    model.learn(total_timesteps=args.epochs * EPISODES_PER_EPOCH * EPISODE_STEPS, callback=clock)
    per_epoch = np.diff([0.0] + clock.epoch_ends)
    return dict(
        mode="epoch", task=args.task, algo=args.algo, epochs=len(per_epoch),
        epoch_s=[round(float(s), 3) for s in per_epoch],
        # The first epoch fills the buffer before its first update: left out of the median.
        median_epoch_s=round(float(np.median(per_epoch[1:] if len(per_epoch) > 1 else per_epoch)), 3),
    )


def run_solve(args):
    if args.task not in ZOO_ENTRY:
        sys.exit(f"solve: no rl-zoo TQC entry of this kind for {args.task}")
    env_id = TASKS[args.task]
    model = zoo_model(args.task, gym.make(env_id), args.seed)
    checks = []

    def check(epoch, wall_s, env_steps):
        rate = success_rate(model, env_id, args.eval_episodes, 10_000 + epoch * 1000)
        checks.append(dict(epoch=epoch, wall_s=round(wall_s, 1), env_steps=env_steps,
                           success_rate=rate))
        print(json.dumps(checks[-1]), file=sys.stderr, flush=True)

    def on_epoch(epoch, wall_s):
        if epoch % args.eval_every == 0:
            check(epoch, wall_s, model.num_timesteps)

    clock = EpochClock(on_epoch, budget_s=args.budget_min * 60)
    model.learn(total_timesteps=10**9, callback=clock)
    # The budget's end: the policy as it stands then (a partial epoch).
    check(len(clock.epoch_ends), clock.elapsed(), model.num_timesteps)
    return dict(mode="solve", task=args.task, algo=f"tqc (rl-zoo {ZOO_ENTRY[args.task][0]})",
                budget_min=args.budget_min, checks=checks,
                best_success_rate=max((c["success_rate"] for c in checks), default=None))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("mode", choices=["epoch", "solve"])
    p.add_argument("--task", choices=sorted(TASKS), default="push")
    p.add_argument("--algo", choices=["ddpg", "td3", "sac"], default="ddpg")
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--budget-min", type=float, default=5.0)
    p.add_argument("--eval-every", type=int, default=2)
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    out = run_epoch(args) if args.mode == "epoch" else run_solve(args)
    out.update(threads=args.threads, seed=args.seed,
               versions={m.__name__: m.__version__ for m in (torch, gym, gymnasium_robotics, sb3)})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
