#!/usr/bin/env bash
# Sets up this machine and runs the main job: a short training run on the embedded local default
# (learner + actors + evaluator as processes on this host over iceoryx2): DDPG+HER on FetchReach
# with the default (fast) preset, 5 epochs of 50 episodes: solved (100 test episodes ≥ 0.9, and 100 more) by
# epoch 4 here (by 5 on a busy machine, where actors and learner interleave differently). Metrics
# land in runs/quickstart/metrics.jsonl.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
scripts/setup.sh
cargo build --release --locked
target/release/fetchrl train --task reach --algo ddpg --epochs 5 --seed 0 --out runs/quickstart "$@"
