#!/usr/bin/env bash
# What the container path costs: env steps/s with 1 and 2 actor containers beside the same
# numbers from `fetchrl train --actors N` outside containers (same binary, same config, rounds
# interleaved), the image size, and the time from `compose up` to a healthy learner, the first
# stored episode and the first finished epoch. A benchmark, not a test: it takes ~10 minutes and
# wants a quiet machine.
#
# Usage: deploy/bench.sh [ROUNDS]   (default 2; needs deploy/build-image.sh run first)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
rounds=${1:-2}
bin=target/release/fetchrl
tag=${FETCHRL_IMAGE:-fetchrl:latest}
export FETCHRL_IMAGE=$tag
if docker compose version > /dev/null 2>&1; then compose=(docker compose); else compose=(docker-compose); fi
work=$(mktemp -d /tmp/fetchrl-deploy-bench.XXXXXX)
project=fetchrl-bench-$$
od -An -N16 -tx1 /dev/urandom | tr -d ' \n' > "$work/token"
dc() { "${compose[@]}" -p "$project" -f deploy/compose.yaml "$@"; }
cleanup() { dc down -v > /dev/null 2>&1 || true; pkill -f "$work/out" 2> /dev/null || true; rm -rf "$work"; }
trap cleanup EXIT

# Env-bound: no updates, one test episode per epoch, so the actors are what is measured.
sets="updates_per_episode=0 eval_episodes=1 episodes_per_epoch=50"
warmup=10
window=${FETCHRL_BENCH_WINDOW:-30}
field() { python3 -c "import json,sys; print(json.loads(sys.argv[1])[sys.argv[2]])" "$1" "$2"; }

# steps_per_s ADDR: env steps per second stored by the learner over the window.
steps_per_s() {
  local addr=$1 a b
  sleep "$warmup"
  a=$("$bin" status --addr "$addr" --token-file "$work/token" --json)
  sleep "$window"
  b=$("$bin" status --addr "$addr" --token-file "$work/token" --json)
  python3 -c "import json,sys; a,b=json.loads(sys.argv[1]),json.loads(sys.argv[2]); print('%.0f' % ((b['env_steps']-a['env_steps'])/(b['uptime_s']-a['uptime_s'])))" "$a" "$b"
}

outside() {
  local n=$1 out=$work/out-$n-$RANDOM
  FETCHRL_TOKEN=$(cat "$work/token") "$bin" train --task push --algo ddpg --preset paper --epochs 100000 --actors "$n" --out "$out" --quiet \
    $(for s in $sets; do echo --set "$s"; done) --set grpc.enabled=true --set grpc.bind=127.0.0.1:0 \
    > "$work/outside.log" 2>&1 &
  local pid=$!
  until [ -s "$out/grpc.addr" ]; do sleep 0.2; done
  steps_per_s "$(cat "$out/grpc.addr")"
  kill -INT "$pid"; wait "$pid" 2> /dev/null || true
}

inside() {
  local n=$1
  FETCHRL_RUNS=$work/runs FETCHRL_RUN=bench-$n-$RANDOM FETCHRL_TOKEN_FILE=$work/token \
    FETCHRL_TASK=push FETCHRL_ALGO=ddpg FETCHRL_PRESET=paper FETCHRL_EPOCHS=100000 \
    FETCHRL_SET="$sets" FETCHRL_GRPC_PUBLISH=127.0.0.1: dc up -d --scale actor="$n" > /dev/null 2>&1
  local port
  until port=$(dc port learner 50051 2> /dev/null | sed 's/.*://') && [ -n "$port" ] \
    && "$bin" status --health --addr "127.0.0.1:$port" > /dev/null 2>&1; do sleep 0.2; done
  steps_per_s "127.0.0.1:$port"
  dc down -v > /dev/null 2>&1
}

echo "image $tag: $(($(docker image inspect -f '{{.Size}}' "$tag") / 1000000)) MB"
declare -A results
for r in $(seq "$rounds"); do
  for n in 1 2; do
    results[out-$n]+=" $(outside "$n")"
    results[in-$n]+=" $(inside "$n")"
  done
done
median() { printf '%s\n' $1 | sort -n | awk '{a[NR]=$1} END {print (NR%2 ? a[(NR+1)/2] : (a[NR/2]+a[NR/2+1])/2)}'; }
echo "env steps/s stored by the learner (push, no updates), median of $rounds interleaved rounds of ${window} s:"
for n in 1 2; do
  o=$(median "${results[out-$n]}"); i=$(median "${results[in-$n]}")
  echo "  $n actor(s): outside ${o} (${results[out-$n]# }), containers ${i} (${results[in-$n]# }), containers/outside $(python3 -c "print('%.3f' % ($i/$o))")"
done

# Start-up: compose up → learner healthy → first episode stored → first epoch (the default
# config: push, paper preset, 50 episodes × 40 updates + 10 test episodes).
export FETCHRL_RUNS=$work/runs FETCHRL_RUN=startup FETCHRL_TOKEN_FILE=$work/token FETCHRL_GRPC_PUBLISH=127.0.0.1:
unset FETCHRL_SET
t0=$(date +%s.%N)
dc up -d --scale actor=2 > /dev/null 2>&1
until port=$(dc port learner 50051 2> /dev/null | sed 's/.*://') && [ -n "$port" ] \
  && "$bin" status --health --addr "127.0.0.1:$port" > /dev/null 2>&1; do sleep 0.1; done
t_health=$(date +%s.%N)
until [ "$(field "$("$bin" status --addr "127.0.0.1:$port" --token-file "$work/token" --json)" episodes)" -gt 0 ]; do sleep 0.1; done
t_episode=$(date +%s.%N)
until [ -s "$work/runs/startup/metrics.jsonl" ]; do sleep 0.2; done
t_epoch=$(date +%s.%N)
dc down -v > /dev/null 2>&1
python3 -c "import sys; t0,h,e,p=map(float,sys.argv[1:]); print('compose up -> learner healthy %.1f s, first episode stored %.1f s, first epoch in metrics.jsonl %.1f s (2 actors, default config)' % (h-t0, e-t0, p-t0))" "$t0" "$t_health" "$t_episode" "$t_epoch"
