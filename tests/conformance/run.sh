#!/usr/bin/env bash
# Step-for-step conformance of `fetchrl env replay` against gymnasium-robotics Fetch*-v4.
# Expects scripts/setup.sh --test to have run and target/release/fetchrl to be built.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
py="$here/.venv-ref/bin/python"
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
"$py" "$here/tests/conformance/reference.py" "$out" 2> >(grep -v -i adroit >&2)
"$py" "$here/tests/conformance/compare.py" "$out" "$here/target/release/fetchrl"
