#!/usr/bin/env bash
# Epoch wall time on Push with the paper preset (50 episodes + 2,000 updates of batch 256 + 10 test
# episodes) for every algorithm, f32 and bf16 (AMX or AVX512-BF16) products, one process (1 and 2 threads) and
# learner + 1 actor + evaluator over iceoryx2. Each case trains 2 epochs; the second epoch's time is
# reported (the first includes start-up). Cases run one after another in one invocation, so the
# ratios are side by side. A benchmark, not a test: ~5 minutes on 2 cores.
# Usage: scripts/bench/epoch-bench.sh [ALGOS...]   (default: ddpg td3 sac)
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
bin=${FETCHRL_BIN:-target/release/fetchrl}
algos=("$@")
[ ${#algos[@]} -gt 0 ] || algos=(ddpg td3 sac)
work=$(mktemp -d /tmp/fetchrl-epoch-bench.XXXXXX)
trap 'rm -rf "$work"' EXIT

second_epoch_s() {
  python3 -c "
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
print(f'{rows[1][\"wall_s\"] - rows[0][\"wall_s\"]:.2f}')" "$1/metrics.jsonl"
}

echo "Push, paper preset, one epoch = 50 episodes + 2000 updates (batch 256) + 10 test episodes"
echo "commit $(git rev-parse --short HEAD), $(nproc) cores, $(date -u +%FT%TZ)"
printf '%-5s %-6s %-28s %8s\n' algo matmul mode "epoch s"
for algo in "${algos[@]}"; do
  for matmul in f32 bf16; do
    for mode in "single-process 1" "single-process 2" "actors 1"; do
      set -- $mode
      out="$work/$algo-$matmul-$1-$2"
      if [ "$1" = single-process ]; then
        args=(--single-process --threads "$2")
        label="one process, $2 thread(s)"
      else
        args=(--actors 1)  # the learner then gets the 1 core the actor leaves
        label="learner + 1 actor + evaluator"
      fi
      "$bin" train "${args[@]}" --task push --algo "$algo" --preset paper --epochs 2 --seed 0 \
        --set agent.matmul="$matmul" --out "$out" --quiet > "$out.log" 2>&1 \
        || { echo "failed: $algo $matmul $mode (see below)"; tail -5 "$out.log"; exit 1; }
      printf '%-5s %-6s %-28s %8s\n' "$algo" "$matmul" "$label" "$(second_epoch_s "$out")"
    done
  done
done
