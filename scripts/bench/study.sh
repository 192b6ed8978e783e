#!/usr/bin/env bash
# The study at one commit (issue 48), one cell after another, at nice 19 so work can go on beside
# it; resumable: run the same command again and each sweep skips what is done.
#   1. today's defaults (--preset fast) on 4 tasks x 3 algorithms x 3 seeds never used before,
#      each cell stopped at its first passing solve check (unconfirmed: the rule it began with)
#      or at the study's 400 epochs, then
#      tested on 100 episodes (and DDPG/TD3 on 100 more with the target actor);
#   2. the study's own settings (--preset paper), 400 epochs, seed 0, the cells where the study's
#      findings differ most first (Push, Pick-and-Place, Slide, then Reach).
# Usage: scripts/bench/study.sh RUNS [FETCHRL]   (RUNS outside the work tree; FETCHRL the binary,
# built at the commit the study is of: every cell's starts.jsonl names it)
set -euo pipefail
runs=${1:?usage: study.sh RUNS [FETCHRL]}
bin=${2:-fetchrl}
# Seeds picked fresh on 2026-12-24 from the date (26-12-24, then 01-03); no run before used them.
seeds=${STUDY_SEEDS:-26122401,26122402,26122403}
mkdir -p "$runs"
nice -n 19 "$bin" sweep --tasks reach,push,pick_and_place,slide --algos ddpg,td3,sac \
  --seeds "$seeds" --preset fast --epochs 400 --until-solved --set solve.confirm=0 --out "$runs/fast"
nice -n 19 "$bin" sweep --tasks push,pick_and_place,slide,reach --algos ddpg,td3,sac \
  --seeds 0 --preset paper --epochs 400 --out "$runs/paper"
