#!/usr/bin/env bash
# Learning curves for results/curves/: every algorithm on Reach and Push with both presets, each
# run in results/curves/DATE-HOST-COMMIT-TASK-ALGO-PRESET (HOST: $FETCHRL_HOST_CLASS, e.g. zen3).
# Usage: scripts/bench/curves.sh [REACH_EPOCHS] [PUSH_BASELINES_EPOCHS] [PUSH_PAPER_EPOCHS]
# (a benchmark, not a test: it takes long)
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
reach_epochs=${1:-5}
push_epochs=${2:-30}
push_paper_epochs=${3:-$push_epochs}
bin=${FETCHRL_BIN:-target/release/fetchrl}
commit=$(git rev-parse --short HEAD)
run() {
  local task=$1 algo=$2 preset=$3 epochs=$4
  local out="results/curves/$(date -u +%F)-${FETCHRL_HOST_CLASS:-host-unknown}-$commit-$task-$algo-$preset"
  if [ -f "$out/metrics.jsonl" ] && [ "$(wc -l < "$out/metrics.jsonl")" -ge "$epochs" ]; then
    echo "$out: done already"; return
  fi
  mkdir -p "$out"
  local cmd="fetchrl train --single-process --task $task --algo $algo --preset $preset --epochs $epochs --seed 0 --out $out --quiet"
  echo "$cmd  # commit $commit" > "$out/COMMAND"
  $bin train --single-process --task "$task" --algo "$algo" --preset "$preset" --epochs "$epochs" --seed 0 --out "$out" --quiet \
    2> "$out/train.log"
  rm -rf "$out/checkpoint"
  echo "$out: $(tail -n 1 "$out/metrics.jsonl")"
}
for preset in baselines paper; do
  for algo in ddpg td3 sac; do run reach "$algo" "$preset" "$reach_epochs"; done
done
for algo in ddpg td3 sac; do run push "$algo" baselines "$push_epochs"; done
for algo in ddpg td3 sac; do run push "$algo" paper "$push_paper_epochs"; done
