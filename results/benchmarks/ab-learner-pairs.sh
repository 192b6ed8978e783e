#!/bin/bash
# Side-by-side learner update timings, short runs alternating many times; prints medians.
# usage: ab-learner-pairs.sh N  binA binB -- bench-learner-args...
n=$1; a=$2; b=$3; shift 4
for i in $(seq $n); do
  for x in $a $b; do
    t=$(/work/runs/$x/fetchrl bench learner "$@" --rounds 1 2>&1 | grep -E 'fetchrl  ' | awk '{print $2}')
    echo "$x $t"
  done
done | tee /dev/stderr | awk '{v[$1]=v[$1]" "$2} END{for(k in v){print k, v[k]}}' | while read k vals; do
  echo "$k median $(echo $vals | tr ' ' '\n' | sort -n | awk '{a[NR]=$1} END{print a[int((NR+1)/2)]}') of: $vals"; done
