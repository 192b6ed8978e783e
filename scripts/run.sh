#!/usr/bin/env bash
# Sets up this machine and runs the main job: a short training run on the embedded local default
# (learner + actors + evaluator as processes on this host over iceoryx2): DDPG+HER on FetchReach,
# 3 epochs of 50 episodes. Metrics land in runs/quickstart/metrics.jsonl.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
scripts/setup.sh
cargo build --release --locked
target/release/fetchrl train --task reach --algo ddpg --preset baselines --epochs 3 --seed 0 --out runs/quickstart "$@"
