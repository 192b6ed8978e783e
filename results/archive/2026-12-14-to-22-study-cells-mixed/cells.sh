#!/usr/bin/env bash
# The study cells run so far (fast preset, seed $SEED, cells $CELLS), one after another, resumable: each trains to
# EPOCHS (default 300), then gets a 100-episode eval.json. Runs live in $RUNS outside the work tree;
# results/archive/2026-12-14-to-22-study-cells-mixed/snapshot.sh copies their metrics in. Superseded by `fetchrl sweep` (issue 12).
set -u
mkdir -p "${RUNS:?set RUNS to a directory outside the work tree}" && cd "$RUNS"
B=${FETCHRL:-fetchrl}
EPOCHS=${EPOCHS:-300}
CELLS=${CELLS:-pick_and_place-ddpg slide-ddpg pick_and_place-td3 slide-td3 pick_and_place-sac slide-sac}
SEED=${SEED:-0}
for cell in $CELLS; do
  task=${cell%-*}; algo=${cell#*-}; dir=$cell-s$SEED
  [ -f $dir/eval.json ] && continue
  if [ -d $dir/checkpoint ]; then
    nice -n 19 $B train --resume $dir --epochs $EPOCHS --quiet >>$dir.log 2>&1
  else
    nice -n 19 $B train --task $task --algo $algo --preset fast --seed $SEED --epochs $EPOCHS --out $dir --quiet >$dir.log 2>&1
  fi
  nice -n 19 $B eval --checkpoint $dir --episodes 100 > $dir/eval.json.tmp 2>>$dir.log && mv $dir/eval.json.tmp $dir/eval.json
done
