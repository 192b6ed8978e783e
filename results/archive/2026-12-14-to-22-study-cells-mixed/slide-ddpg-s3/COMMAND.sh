#!/bin/bash
# Slide DDPG, fast preset, seed 3, 400 epochs in segments: from epoch 300 every 10 epochs the
# actor and its target actor each tested on the same 100 episodes.
cd /work/runs
export FETCHRL_IPC_PREFIX=slt
B=/work/runs/fetchrl-target
R=/work/runs/slide-t/slide-ddpg-s3
mkdir -p /work/runs/slide-t
log=/work/runs/slide.log
if [ ! -f $R/checkpoint/state.json ]; then
  $B train --task slide --algo ddpg --preset fast --seed 3 --epochs 300 --out $R --quiet >> $log 2>&1 || exit 1
fi
for e in 300 310 320 330 340 350 360 370 380 390 400; do
  if [ -f $R/eval-e$e-target.json ]; then continue; fi
  if [ $e -gt 300 ]; then $B train --resume $R --epochs $e --quiet >> $log 2>&1 || exit 1; fi
  $B eval --checkpoint $R --episodes 100 > $R/eval-e$e-actor.json 2>> $log || exit 1
  $B eval --checkpoint $R --episodes 100 --target > $R/eval-e$e-target.json 2>> $log || exit 1
  echo "epoch $e actor $(cat $R/eval-e$e-actor.json) target $(cat $R/eval-e$e-target.json)" >> $log
done
echo done >> $log
