#!/bin/bash
# Push DDPG, fast preset, f32 products, 1 learner thread (the default on 2 cores): queue 8 vs 2, seeds 1 and 2, all four side by side (learner-bound: epochs only)
B=/work/runs/bin-lag/fetchrl
for s in 1 2; do for q in 8 2; do
  $B train --task push --algo ddpg --preset fast --seed $s --epochs 250 --until-solved --set agent.matmul=f32 --set transport.episode_queue=$q --out /work/runs/lag/q$q-s$s --quiet > /work/runs/lag/q$q-s$s.log 2>&1 &
done; done
wait
