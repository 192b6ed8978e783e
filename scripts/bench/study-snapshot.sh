#!/usr/bin/env bash
# Copies the study's finished cells from its run directories (kept outside the work tree while
# they train) into results/study/GRID/<cell>/: config.toml, metrics.jsonl, eval.json,
# eval-target.json, starts.jsonl, profile/ and the grid's sweep.json. No checkpoints, no policies.
# A cell is copied once its tests are in (eval.json, and eval-target.json for DDPG and TD3).
# Then writes the generated tables of README.md and results/ anew.
# Usage: scripts/bench/study-snapshot.sh RUNS   (RUNS/fast, RUNS/paper as scripts/bench/study.sh lays them)
set -euo pipefail
runs=${1:?usage: study-snapshot.sh RUNS}
here=$(cd "$(dirname "$0")/../.." && pwd)
for grid in fast paper; do
  [ -d "$runs/$grid" ] || continue
  dest="$here/results/study/$grid"
  mkdir -p "$dest"
  for cell in "$runs/$grid"/*-s[0-9]*/; do
    name=$(basename "$cell")
    [ -f "$cell/eval.json" ] || continue
    case "$name" in *-ddpg-*|*-td3-*) [ -f "$cell/eval-target.json" ] || continue ;; esac
    mkdir -p "$dest/$name"
    for f in config.toml metrics.jsonl eval.json eval-target.json starts.jsonl; do
      [ -f "$cell/$f" ] && cp "$cell/$f" "$dest/$name/"
    done
    [ -d "$cell/profile" ] && cp -r "$cell/profile" "$dest/$name/"
  done
  [ -f "$runs/$grid/sweep.json" ] && cp "$runs/$grid/sweep.json" "$dest/sweep.json"
  echo "study-snapshot: $grid: $(ls -d "$dest"/*-s[0-9]* 2>/dev/null | wc -l) cells"
done
# The tables that show the cells, made anew from them.
bin="$here/target/release/fetchrl"
if [ -x "$bin" ]; then
  (cd "$here" && "$bin" report --summary results --write README.md results/README.md results/study/README.md results/solve/README.md)
else
  echo "study-snapshot: no $bin: run 'fetchrl report --summary results --write …' (docs/study.md) after building"
fi
