#!/usr/bin/env bash
# Where an epoch's time goes (`fetchrl profile`) for `fetchrl train` as a user runs it — learner +
# 1 actor + evaluator — on Push with DDPG: the paper preset and the fast preset, each with the
# learner on 1 thread (the default on 2 cores: one per core the actor leaves) and on 2. Each case
# trains EPOCHS epochs (default 3) from scratch; the cases run one after another in one
# invocation, so their figures are side by side. A benchmark, not a test: run it on a quiet machine.
# Usage: scripts/bench/profile-bench.sh [EPOCHS] [OUT]   (OUT: one directory per case, kept)
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
bin=${FETCHRL_BIN:-target/release/fetchrl}
epochs=${1:-3}
out=${2:-$(mktemp -d /tmp/fetchrl-profile-bench.XXXXXX)}
mkdir -p "$out"
echo "Push DDPG, learner + 1 actor + evaluator, $epochs epochs per case"
echo "commit $(git rev-parse --short HEAD), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(date -u +%FT%TZ)"
for preset in paper fast; do
  for threads in 1 2; do
    run="$out/push-ddpg-$preset-t$threads"
    rm -rf "$run"
    "$bin" train --task push --algo ddpg --preset "$preset" --epochs "$epochs" --seed 0 \
      --actors 1 --threads "$threads" --out "$run" --quiet > "$run.log" 2>&1 \
      || { echo "failed: $preset, $threads thread(s)"; tail -5 "$run.log"; exit 1; }
    matmul=$(grep -m1 '^matmul' "$run/config.toml" | cut -d'"' -f2)
    echo
    echo "== $preset preset, learner on $threads thread(s), agent.matmul = $matmul (bf16 runs as f32 without AMX or AVX512-BF16) =="
    "$bin" profile "$run"
  done
done
