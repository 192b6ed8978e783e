#!/usr/bin/env bash
# Side-by-side learner update timings (Push DDPG at the fast preset's shape, f32 and bf16) of
# the fetchrl binaries given, in turn, 3 rounds each.
# Usage: scripts/bench/ab-learner.sh BIN...
set -euo pipefail
for round in 1 2 3; do
  for b in "$@"; do
    echo "== round $round $b"
    "$b" bench learner --algo ddpg --threads 1 --batch 1024 --hidden 128,128,128 --updates 40 --rounds 3 2>&1 | grep -E 'fetchrl  |fetchrl bf16'
  done
done
