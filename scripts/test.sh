#!/usr/bin/env bash
# Sets up everything the tests need and runs all of them: formatting and lints (cargo fmt --check,
# clippy -D warnings), unit and integration tests (cargo; the docs checks among them: links,
# command lines, the generated tables and the configuration reference), then
# the conformance run against gymnasium-robotics, the update cross-check against PyTorch, a
# 2-minute chaos soak, the readers of what runs write (TensorBoard, PyTorch + gymnasium-robotics,
# a GIF decoder), the compose deployment on this host's Docker Engine and the stack on a
# three-engine Docker Swarm made on this host (each skipped, saying why, when there is no Docker
# Engine), and the sbatch job on a three-node Slurm cluster made on this host (skipped without
# root).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
scripts/setup.sh --test
# Formatting and lints first: they fail in seconds where the suites take minutes.
for tool in rustfmt clippy; do
  if ! cargo "${tool/rustfmt/fmt}" --version > /dev/null 2>&1; then
    rustup component add "$tool" > /dev/null 2>&1 || true
  fi
done
if cargo fmt --version > /dev/null 2>&1; then
  cargo fmt --all --check
else
  echo "test: cargo fmt is not installed and rustup could not add it: formatting not checked"
fi
if cargo clippy --version > /dev/null 2>&1; then
  cargo clippy --release --locked --workspace --all-targets -- -D warnings
else
  echo "test: cargo clippy is not installed and rustup could not add it: lints not checked"
fi
cargo build --release --locked
cargo test --workspace --release --locked
tests/conformance/run.sh
tests/crosscheck/run.sh
# The chaos soak: 2 minutes of seeded kills and stops (a new schedule each run; the seed is printed).
scripts/chaos.sh --minutes 2 --seed "${FETCHRL_CHAOS_SEED:-$(( $(date +%s) % 100000 ))}"
tests/viewers/run.sh
tests/report/run.sh
tests/deploy/manifests.sh
tests/deploy/run.sh
tests/swarm/run.sh
tests/slurm/run.sh
