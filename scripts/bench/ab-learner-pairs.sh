#!/usr/bin/env bash
# Side-by-side learner update timings of two fetchrl binaries, short runs alternating N times;
# prints each run's milliseconds per update and the medians. (scripts/bench/ab.sh does the same
# for any --json benchmark and field.)
# Usage: scripts/bench/ab-learner-pairs.sh N BIN_A BIN_B -- BENCH_LEARNER_ARGS...
set -euo pipefail
n=$1; a=$2; b=$3; shift 4
exec "$(dirname "$0")/ab.sh" "$n" ms_per_update "$a" "$b" -- bench learner "$@" --rounds 1
