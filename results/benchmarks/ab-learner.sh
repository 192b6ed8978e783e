#!/bin/bash
# Side-by-side learner update timings: the binaries in turn, 3 rounds each.
for round in 1 2 3; do
  for b in bin-8ea306c bin-skinny bin-store; do
    for algo in ddpg; do
      echo "== round $round $b $algo"
      /work/runs/$b/fetchrl bench learner --algo $algo --threads 1 --batch 1024 --hidden 128,128,128 --updates 40 --rounds 3 2>&1 | grep -E 'fetchrl  |fetchrl bf16'
    done
  done
done
