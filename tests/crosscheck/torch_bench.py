"""Times the PyTorch update (eager, optionally fused Adam) on random batches; prints JSON."""
import argparse
import json
import time

import torch

from torch_algos import Agent

p = argparse.ArgumentParser()
p.add_argument("--algo", default="ddpg")
p.add_argument("--threads", type=int, default=1)
p.add_argument("--batch", type=int, default=256)
p.add_argument("--hidden", default="256,256,256")
p.add_argument("--updates", type=int, default=200)
p.add_argument("--input", type=int, default=28)
p.add_argument("--fused", action="store_true")
# bf16 autocast: PyTorch's own mixed precision (oneDNN uses AMX where the CPU has it).
p.add_argument("--bf16", action="store_true")
args = p.parse_args()
torch.set_num_threads(args.threads)
torch.manual_seed(0)
cfg = {
    "algo": args.algo, "input_dim": args.input, "action_dim": 4,
    "hidden": [int(h) for h in args.hidden.split(",")], "actor_lr": 1e-4, "critic_lr": 1e-4,
    "gamma": 0.98, "tau": 0.05, "target_update_every": 1, "clip_target": True, "action_l2": 1.0,
    "td3": {"policy_noise": 0.2, "noise_clip": 0.5, "policy_delay": 2},
    "sac": {"alpha": 0.2, "autotune": False, "alpha_lr": None, "target_entropy": None},
}
agent = Agent(cfg, fused=args.fused)
b, s, a = args.batch, args.input, 4
obs, next_obs = torch.rand(b, s) * 4 - 2, torch.rand(b, s) * 4 - 2
act = (torch.rand(b, a) * 2 - 1)
rew = -(torch.rand(b, 1) < 0.75).float()
nn_, nc = torch.randn(b, a), torch.randn(b, a)
autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16)
with autocast:
    for _ in range(20):
        agent.update(obs, act, rew, next_obs, nn_, nc)
    t0 = time.perf_counter()
    for _ in range(args.updates):
        nn_.normal_()
        nc.normal_()
        agent.update(obs, act, rew, next_obs, nn_, nc)
ms = (time.perf_counter() - t0) * 1e3 / args.updates
print(json.dumps({"ms_per_update": ms, "torch": torch.__version__, "threads": torch.get_num_threads()}))
