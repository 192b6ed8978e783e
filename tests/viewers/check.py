#!/usr/bin/env python3
"""Independent readers of what fetchrl writes: TensorBoard's own event reader, Pillow's GIF
decoder, and the agreement of `fetchrl eval` with the PyTorch + gymnasium-robotics loader.

    check.py tensorboard RUN_DIR     scalars under RUN_DIR/tb equal RUN_DIR/metrics.jsonl
    check.py gif FILE FRAMES SIZE    decodes, FRAMES frames of SIZE², not blank, the arm moves
    check.py agree A.json B.json     success rates within sampling noise of each other
"""
import json
import math
import sys
from pathlib import Path


def fail(msg: str) -> None:
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def tensorboard(run: Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    metrics = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines() if l]
    if not metrics:
        fail("metrics.jsonl is empty")
    pairs = {
        "eval/success_rate": "success_rate",
        "eval/mean_final_distance": "mean_final_distance",
        "losses/critic_loss": "critic_loss",
        "losses/actor_loss": "actor_loss",
        "losses/q_mean": "q_mean",
        "charts/epoch": "epoch",
        "charts/updates": "updates",
        "charts/policy_lag": "policy_lag",
    }
    for tag, key in pairs.items():
        if tag not in tags:
            fail(f"tag {tag} missing; TensorBoard sees {sorted(tags)}")
        events = acc.Scalars(tag)
        if [e.step for e in events] != [m["env_steps"] for m in metrics]:
            fail(f"{tag}: steps {[e.step for e in events]} != env_steps of metrics.jsonl")
        for e, m in zip(events, metrics):
            want = float(m[key])
            if not math.isclose(e.value, want, rel_tol=1e-6, abs_tol=1e-6):
                fail(f"{tag} at step {e.step}: {e.value} != {want}")
    for tag in ("charts/env_steps_per_s", "charts/updates_per_s"):
        if tag not in tags or any(e.value <= 0 for e in acc.Scalars(tag)):
            fail(f"{tag} missing or not positive")
    actor_tags = [t for t in tags if t.startswith("actors/")]
    last = metrics[-1]
    if actor_tags:
        total = sum(acc.Scalars(t)[-1].value for t in actor_tags)
        if total != last["episodes"]:
            fail(f"per-actor episodes sum to {total}, metrics.jsonl says {last['episodes']}")
    print(f"tensorboard: {len(tags)} tags, {len(metrics)} epochs equal metrics.jsonl; actors {sorted(actor_tags)}")


def gif(path: Path, frames: int, size: int) -> None:
    from PIL import Image, ImageChops, ImageStat

    im = Image.open(path)
    if im.format != "GIF" or im.n_frames != frames or im.size != (size, size):
        fail(f"{path}: {im.format} {im.n_frames} frames of {im.size}, want GIF {frames} of {size}²")
    shots = []
    for i in range(im.n_frames):
        im.seek(i)
        shots.append(im.convert("RGB"))
    below_bar = (0, size // 10, size, size)
    for i, s in enumerate(shots):
        if max(ImageStat.Stat(s.crop(below_bar)).stddev) < 5:
            fail(f"frame {i} is blank")
    moved = sum(
        1 for a, b in zip(shots, shots[1:])
        if ImageChops.difference(a.crop(below_bar), b.crop(below_bar)).getbbox() is not None
    )
    if moved < frames // 4:
        fail(f"only {moved} of {frames - 1} consecutive frames differ")
    print(f"gif: {frames} frames of {size}², {moved} consecutive pairs differ")


def agree(a: Path, b: Path) -> None:
    ra, rb = (json.loads(p.read_text().strip().splitlines()[-1]) for p in (a, b))
    pa, pb = ra["success_rate"], rb["success_rate"]
    n = min(ra["episodes"], rb["episodes"])
    p = (pa + pb) / 2
    # Two independent binomial samples: 3 standard errors of the difference, at least 3 episodes.
    bound = max(3 * math.sqrt(2 * p * (1 - p) / n), 3 / n)
    if abs(pa - pb) > bound:
        fail(f"success {pa} (fetchrl) vs {pb} (PyTorch) differ by more than {bound:.3f}")
    print(f"agree: fetchrl {pa:.2f}, PyTorch + gymnasium-robotics {pb:.2f} over {n} episodes (bound {bound:.3f})")


if __name__ == "__main__":
    cmd, *rest = sys.argv[1:]
    if cmd == "tensorboard":
        tensorboard(Path(rest[0]))
    elif cmd == "gif":
        gif(Path(rest[0]), int(rest[1]), int(rest[2]))
    elif cmd == "agree":
        agree(Path(rest[0]), Path(rest[1]))
    else:
        fail(f"unknown check {cmd}")
