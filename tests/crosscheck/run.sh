#!/usr/bin/env bash
# DDPG/TD3/SAC updates of fetchrl against the same updates in PyTorch from identical weights,
# batches and noise. Expects scripts/setup.sh --test and target/release/fetchrl.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$here/.venv-ref/bin/python" "$here/tests/crosscheck/crosscheck.py" "$here/target/release/fetchrl" "$work"
