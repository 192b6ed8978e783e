"""Cross-checks fetchrl's DDPG/TD3/SAC updates against the same updates in PyTorch.

`fetchrl dev dump-updates` writes the initial weights, K batches with their noise, the gradients
of the first update and the weights after K updates. This script loads the same initial weights
into torch nn.Sequential nets (by their PyTorch names), runs the K updates in torch_algos.py, and
compares: first-update gradients and final parameters, each tensor's max abs difference relative
to the tensor's largest magnitude. Usage: crosscheck.py FETCHRL_BINARY WORKDIR
"""
import json
import pathlib
import struct
import subprocess
import sys

import numpy as np
import torch

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from torch_algos import Agent  # noqa: E402

GRAD_TOL = 1e-4
PARAM_TOL = 1e-4
DTYPES = {"F32": np.float32, "F64": np.float64}


def read_safetensors(path):
    raw = pathlib.Path(path).read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    base = 8 + n
    out = {}
    for name, info in header.items():
        start, end = info["data_offsets"]
        arr = np.frombuffer(raw[base + start:base + end], dtype=DTYPES[info["dtype"]]).reshape(info["shape"])
        out[name] = torch.from_numpy(arr.copy())
    return out, meta


def load_into(agent, tensors, prefix):
    for name, net in agent.named_nets().items():
        state = {k[len(prefix + name) + 1:]: v for k, v in tensors.items() if k.startswith(f"{prefix}{name}.")}
        net.load_state_dict(state)
    with torch.no_grad():
        agent.log_alpha.copy_(tensors[f"{prefix}log_alpha"].float())


def rel(a, b):
    scale = float(b.abs().max())
    return float((a - b).abs().max()) / max(scale, 1e-12)


def check(binary, algo, work, actor_rows=None):
    path = work / f"{algo}-{actor_rows}.safetensors"
    # dump-updates' batch is 256 rows.
    extra = [] if actor_rows is None else ["--actor-batch-fraction", repr(actor_rows / 256)]
    subprocess.run([binary, "dev", "dump-updates", "--algo", algo, "--out", str(path)] + extra, check=True)
    if actor_rows is not None:
        algo = f"{algo} (actor loss on {actor_rows} rows)"
    t, meta = read_safetensors(path)
    cfg = json.loads(meta["config"])
    k_updates = int(meta["updates"])
    torch.manual_seed(0)
    agent = Agent(cfg)
    load_into(agent, t, "init.")
    failures, worst_g, worst_p = [], 0.0, 0.0
    for k in range(k_updates):
        args = [t[f"batch{k}.{n}"] for n in ("obs", "actions", "rewards", "discounts", "next_obs")]
        args += [t[f"noise{k}.next"], t[f"noise{k}.current"]]
        agent.update(*args)
        if k == 0:
            nets = {"actor": agent.actor, **{f"critic{i}": c for i, c in enumerate(agent.critics)}}
            for name, net in nets.items():
                for pname, p in net.named_parameters():
                    ours = t[f"grad0.{name}.{pname}"]
                    theirs = p.grad if p.grad is not None else torch.zeros_like(p)
                    if float(theirs.abs().max()) == 0.0 and float(ours.abs().max()) == 0.0:
                        continue  # e.g. TD3's actor on a critic-only step: both untouched
                    e = rel(ours, theirs)
                    worst_g = max(worst_g, e)
                    if e > GRAD_TOL:
                        failures.append(f"{algo}: gradient {name}.{pname} differs by {e:.2e} relative")
    for name, net in agent.named_nets().items():
        for pname, p in net.state_dict().items():
            e = rel(t[f"after.{name}.{pname}"], p)
            worst_p = max(worst_p, e)
            if e > PARAM_TOL:
                failures.append(f"{algo}: {name}.{pname} after {k_updates} updates differs by {e:.2e} relative")
    a_ours, a_torch = float(t["after.log_alpha"][0]), float(agent.log_alpha.detach()[0])
    if abs(a_ours - a_torch) > 1e-5 * max(1.0, abs(a_torch)):
        failures.append(f"{algo}: log_alpha {a_ours} vs {a_torch}")
    print(f"{algo}: {k_updates} updates, worst gradient rel err {worst_g:.2e}, worst param rel err {worst_p:.2e}, "
          f"log_alpha {a_ours:.6f} vs {a_torch:.6f}")
    return failures


def main():
    binary, work = sys.argv[1], pathlib.Path(sys.argv[2])
    work.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    failures = []
    # 99 of 256 rows over 2 threads: shares of 49 and 50, uneven on purpose.
    algos = (("ddpg", None), ("td3", None), ("sac", None), ("ddpg", 99), ("td3", 99))
    for algo, actor_rows in algos:
        failures += check(binary, algo, work, actor_rows)
    if failures:
        print("\n".join(["CROSS-CHECK FAILURES:"] + failures))
        print(f"crosscheck: {len(algos) - len({f.split(':')[0] for f in failures})} passed, "
              f"{len({f.split(':')[0] for f in failures})} failed")
        sys.exit(1)
    print(f"crosscheck: {len(algos)} passed, 0 failed")


if __name__ == "__main__":
    main()
