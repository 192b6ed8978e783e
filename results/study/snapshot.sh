#!/usr/bin/env bash
# Copies what study cells produced so far (metrics.jsonl, config.toml, eval.json; not checkpoints)
# from a runs directory kept outside the work tree into results/study/<cell>/.
# Usage: results/study/snapshot.sh RUNS_DIR
set -euo pipefail
runs=${1:?runs directory}
dest=$(cd "$(dirname "$0")" && pwd)
for cell in "$runs"/*-s[0-9]*/; do
  name=$(basename "$cell")
  [ -f "$cell/metrics.jsonl" ] || continue
  mkdir -p "$dest/$name"
  cp "$cell/config.toml" "$cell/metrics.jsonl" "$dest/$name/"
  [ -f "$cell/eval.json" ] && cp "$cell/eval.json" "$dest/$name/"
  echo "$name: $(wc -l < "$cell/metrics.jsonl") epochs$( [ -f "$cell/eval.json" ] && echo ", evaluated")"
done
# The sweep's command and cell states.
[ -f "$runs/sweep.json" ] && cp "$runs/sweep.json" "$dest/sweep.json"
true
