#!/usr/bin/env bash
# fetchrl against Stable-Baselines3 + HER, side by side in one invocation (issue 13). A benchmark,
# not a test: run it on a quiet machine. The peer gets a venv of its own, .venv-sb3
# (scripts/bench/sb3-requirements.txt; torch's wheel is shared with .venv-ref through pip's cache).
#
#   scripts/bench/bench-sb3.sh epoch [TASK] [ALGO] [EPOCHS]
#       the paper preset's epoch (50 episodes + 2,000 updates of 256): `fetchrl train --preset paper`
#       (learner + 1 actor + evaluator), then SB3 with the same settings (scripts/bench/sb3_her.py epoch);
#       median seconds per epoch of each and the ratio. Defaults: push ddpg 5.
#   scripts/bench/bench-sb3.sh solve [TASK] [BUDGET_MIN]
#       what rl-zoo's tuned TQC reaches within BUDGET_MIN minutes of training (100 test episodes
#       every 2 epochs), to put beside `fetchrl bench solve`. Defaults: push 5.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
bin=${FETCHRL_BIN:-target/release/fetchrl}
venv="$here/.venv-sb3"
reqs="$here/scripts/bench/sb3-requirements.txt"
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$reqs" "$venv/.requirements"; then
  echo "bench-sb3: preparing $venv" >&2
  [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$reqs" >&2
  cp "$reqs" "$venv/.requirements"
fi
"$here/scripts/fetch-assets.sh" >&2

median_epoch_s() {
  python3 - "$1/metrics.jsonl" <<'PY'
import json, statistics, sys
walls = [json.loads(l)["wall_s"] for l in open(sys.argv[1])]
print(f"{statistics.median(b - a for a, b in zip(walls, walls[1:])):.2f}")
PY
}

echo "commit $(git rev-parse --short HEAD), $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(date -u +%FT%TZ)"
mode=${1:-epoch}
case "$mode" in
  epoch)
    task=${2:-push} algo=${3:-ddpg} epochs=${4:-5}
    work=$(mktemp -d /tmp/fetchrl-bench-sb3.XXXXXX)
    trap 'rm -rf "$work"' EXIT
    "$bin" train --task "$task" --algo "$algo" --preset paper --epochs "$epochs" --seed 0 \
      --actors 1 --out "$work/fetchrl" --quiet > "$work/fetchrl.log" 2>&1 \
      || { echo "fetchrl failed:"; tail -5 "$work/fetchrl.log"; exit 1; }
    ours=$(median_epoch_s "$work/fetchrl")
    matmul=$(grep -m1 '^matmul' "$work/fetchrl/config.toml" | cut -d'"' -f2)
    peer_json=$("$venv/bin/python" scripts/bench/sb3_her.py epoch --task "$task" --algo "$algo" --epochs "$epochs")
    peer=$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["median_epoch_s"])' "$peer_json")
    echo "$task $algo, paper preset epoch (50 episodes + 2000 updates of 256), median of epochs 2..$epochs"
    printf '%-44s %8s\n' "fetchrl (learner + 1 actor + evaluator, $matmul)" "$ours s" \
      "Stable-Baselines3 $("$venv/bin/python" -c 'import stable_baselines3 as s; print(s.__version__)') + HER, 2 torch threads" "$peer s"
    python3 -c "import sys; print(f'ratio: {float(sys.argv[2]) / float(sys.argv[1]):.1f}x')" "$ours" "$peer"
    echo "sb3: $peer_json"
    ;;
  solve)
    task=${2:-push} budget=${3:-5}
    "$venv/bin/python" scripts/bench/sb3_her.py solve --task "$task" --budget-min "$budget"
    ;;
  *) echo "usage: $0 epoch [TASK] [ALGO] [EPOCHS] | solve [TASK] [BUDGET_MIN]" >&2; exit 2 ;;
esac
