#!/usr/bin/env bash
# Two fetchrl binaries side by side on one machine: the same `--json` benchmark alternating
# between them ROUNDS times (A, B, A, B, …, so drift in the machine's speed falls on both), each
# run's FIELD and the medians and their ratio B/A. Run it on a quiet machine.
# Usage: scripts/bench/ab.sh ROUNDS FIELD BIN_A BIN_B -- FETCHRL_ARGS...
#   e.g. scripts/bench/ab.sh 5 ms_per_update old/fetchrl new/fetchrl -- bench learner --algo ddpg
set -euo pipefail
rounds=${1:?rounds}; field=${2:?field}; a=${3:?binary A}; b=${4:?binary B}
shift 4
[ "${1:-}" = "--" ] && shift
declare -a va vb
for i in $(seq "$rounds"); do
  x=$("$a" "$@" --json 2>/dev/null | tail -n 1 | python3 -c "import json,sys; print(json.load(sys.stdin)['$field'])")
  y=$("$b" "$@" --json 2>/dev/null | tail -n 1 | python3 -c "import json,sys; print(json.load(sys.stdin)['$field'])")
  echo "round $i: A $x  B $y"
  va+=("$x"); vb+=("$y")
done
python3 - "$field" "${va[*]}" "${vb[*]}" <<'PY'
import statistics, sys
field, a, b = sys.argv[1], [float(x) for x in sys.argv[2].split()], [float(x) for x in sys.argv[3].split()]
ma, mb = statistics.median(a), statistics.median(b)
print(f"{field}: median A {ma:.4g}, B {mb:.4g}, B/A {mb / ma:.3f} (A {min(a):.4g}-{max(a):.4g}, B {min(b):.4g}-{max(b):.4g})")
PY
