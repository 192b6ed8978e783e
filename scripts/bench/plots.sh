#!/usr/bin/env bash
# The figures in results/curves/ (from its runs, found by their names' task-algo-preset end): success per epoch (10-epoch mean for Push) of the committed runs, and
# Push success against training wall time for the solved runs.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
bin=${FETCHRL_BIN:-target/release/fetchrl}
r=results/curves
# The latest run of each TASK-ALGO-PRESET named.
runs() { for n in "$@"; do ls -d $r/*-"$n" | tail -n 1; done; }
"$bin" plot $(runs reach-{ddpg,td3,sac}-{paper,baselines}) --title "Reach: success per epoch" --out $r/reach.svg
"$bin" plot $(runs push-{ddpg,td3,sac}-paper push-{ddpg,td3,sac}-baselines) --smooth 10 \
  --title "Push, paper and baselines presets (40 updates of 256 per episode): success, 10-epoch mean" \
  --out $r/push-paper-baselines.svg
solved=($(runs push-ddpg-baselines-b1024 push-td3-baselines-b1024 push-ddpg-baselines-b1024-bf16
  push-ddpg-fast-seed1 push-sac-fast))
"$bin" plot "${solved[@]}" --smooth 10 \
  --title "Push, batch 1024 × 5 updates per episode: success, 10-epoch mean" --out $r/push-b1024.svg
"$bin" plot "${solved[@]}" --smooth 10 --x wall-min \
  --title "Push, batch 1024 × 5 updates per episode: success against training wall time" \
  --out $r/push-b1024-wall.svg
