"""Replays every scenario with `fetchrl env replay` and compares against gymnasium-robotics.

Tolerances (issue #2): max abs error on every observation field < 1e-5 over the first 10 steps; over
all 50 steps < 1e-3 for Reach; reward and is_success agreeing on >= 98% of steps per task.
Exits non-zero on any violation. Usage: python compare.py REF_DIR FETCHRL_BINARY
"""
import json
import pathlib
import subprocess
import sys

import numpy as np

FIELDS = ("observation", "achieved_goal", "desired_goal")
EARLY_STEPS, EARLY_TOL = 10, 1e-5
REACH_TOL = 1e-3
AGREEMENT = 0.98


def load_lines(text):
    return [json.loads(l) for l in text.splitlines() if l.strip()]


def main():
    ref, binary = pathlib.Path(sys.argv[1]), sys.argv[2]
    scenarios = sorted(ref.glob("*.json"))
    if not scenarios:
        sys.exit(f"no scenarios in {ref}")
    failures = []
    per_task = {}
    checks = 0
    for path in scenarios:
        name = path.stem
        task = json.loads(path.read_text())["task"]
        expected = load_lines((ref / f"{name}.expected.jsonl").read_text())
        run = subprocess.run([binary, "env", "replay", str(path)], capture_output=True, text=True)
        if run.returncode != 0:
            failures.append(f"{name}: replay failed ({run.returncode}): {run.stderr.strip()}")
            continue
        got = load_lines(run.stdout)
        if len(got) != len(expected):
            failures.append(f"{name}: {len(got)} lines, expected {len(expected)}")
            continue
        early, whole = 0.0, 0.0
        for t, (g, e) in enumerate(zip(got, expected)):
            for f in FIELDS:
                a, b = np.array(g[f]), np.array(e[f])
                if a.shape != b.shape:
                    failures.append(f"{name} step {t}: {f} has shape {a.shape}, expected {b.shape}")
                    continue
                err = float(np.max(np.abs(a - b)))
                checks += 1
                whole = max(whole, err)
                if t <= EARLY_STEPS:
                    early = max(early, err)
        agree = sum(g["reward"] == e["reward"] and g["is_success"] == e["is_success"]
                    for g, e in zip(got[1:], expected[1:]))
        n = len(expected) - 1
        st = per_task.setdefault(task, {"agree": 0, "steps": 0, "early": 0.0, "whole": 0.0})
        st["agree"] += agree
        st["steps"] += n
        st["early"] = max(st["early"], early)
        st["whole"] = max(st["whole"], whole)
        if early >= EARLY_TOL:
            failures.append(f"{name}: max abs error {early:.3g} in the first {EARLY_STEPS} steps (limit {EARLY_TOL})")
        if task == "reach" and whole >= REACH_TOL:
            failures.append(f"{name}: max abs error {whole:.3g} over all steps (Reach limit {REACH_TOL})")
        print(f"{name:28s} max|err| first {EARLY_STEPS}: {early:.2e}  all: {whole:.2e}  reward/success agree {agree}/{n}")
    for task, st in sorted(per_task.items()):
        frac = st["agree"] / st["steps"]
        print(f"{task:16s} agreement {frac:.4f} over {st['steps']} steps; max err first {EARLY_STEPS} {st['early']:.2e}, all {st['whole']:.2e}")
        if frac < AGREEMENT:
            failures.append(f"{task}: reward/is_success agree on {frac:.4f} of steps (need {AGREEMENT})")
    if len(per_task) != 4:
        failures.append(f"expected scenarios for 4 tasks, found {sorted(per_task)}")
    if failures:
        print("\n".join(["CONFORMANCE FAILURES:"] + failures))
        print(f"conformance: 0 passed, {len(failures)} failed")
        sys.exit(1)
    print(f"conformance: {len(scenarios)} passed, 0 failed ({checks} field comparisons)")


if __name__ == "__main__":
    main()
