#!/usr/bin/env bash
# The chaos soak (tests/chaos/main.rs): a Reach run whose learner, evaluator and three actors are
# killed and stopped on a seeded schedule, checked against the same run without faults.
# Usage: scripts/chaos.sh --minutes M --seed S [--out DIR] [--epochs N]   (figures in DIR/summary.json)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
cargo build --release --locked -q -p fetchrl -p fetchrl-tests --bin fetchrl --bin fetchrl-chaos
exec target/release/fetchrl-chaos "$@"
