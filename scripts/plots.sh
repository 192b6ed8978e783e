#!/usr/bin/env bash
# The figures in results/: success per epoch (10-epoch mean for Push) of the committed runs, and
# Push success against training wall time for the solved runs.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
bin=${FETCHRL_BIN:-target/release/fetchrl}
r=results
"$bin" plot $r/reach-{ddpg,td3,sac}-{paper,baselines} --title "Reach: success per epoch" --out $r/reach.svg
"$bin" plot $r/push-{ddpg,td3,sac}-paper $r/push-{ddpg,td3,sac}-baselines --smooth 10 \
  --title "Push, paper and baselines presets (40 updates of 256 per episode): success, 10-epoch mean" \
  --out $r/push-paper-baselines.svg
solved=($r/push-ddpg-baselines-b1024 $r/push-td3-baselines-b1024 $r/push-ddpg-baselines-b1024-bf16
  $r/push-ddpg-fast-seed1 $r/push-sac-fast)
"$bin" plot "${solved[@]}" --smooth 10 \
  --title "Push, batch 1024 × 5 updates per episode: success, 10-epoch mean" --out $r/push-b1024.svg
"$bin" plot "${solved[@]}" --smooth 10 --x wall-min \
  --title "Push, batch 1024 × 5 updates per episode: success against training wall time" \
  --out $r/push-b1024-wall.svg
