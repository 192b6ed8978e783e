#!/usr/bin/env bash
# The compose deployment, end to end, on this host's Docker Engine: build the image, bring the
# stack up with 2 actors over iceoryx2, see through `fetchrl status` that both deliver episodes
# and that success is reported, kill one actor's process and see it restart while training goes
# on, `down` and check that no shared memory or iceoryx2 state is left; then the same with 2
# actors over gRPC (the `grpc` profile). Skipped, with the reason, when no Docker Engine answers.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"

if ! docker info > /dev/null 2>&1; then
  echo "deploy test: SKIPPED: no Docker Engine answers ('docker info' failed)"
  exit 0
fi
if docker compose version > /dev/null 2>&1; then
  compose=(docker compose)
elif command -v docker-compose > /dev/null; then
  compose=(docker-compose)
else
  echo "deploy test: SKIPPED: neither 'docker compose' nor 'docker-compose' is installed"
  exit 0
fi

bin=target/release/fetchrl
tag=fetchrl:test-$$
project=fetchrl-test-$$
work=$(mktemp -d /tmp/fetchrl-deploy-test.XXXXXX)
fail() { echo "deploy test: FAILED: $*" >&2; "${compose[@]}" -p "$project" -f deploy/compose.yaml logs --tail 30 >&2 || true; exit 1; }
cleanup() {
  FETCHRL_CONFIG_FILE=${FETCHRL_CONFIG_FILE:-/dev/null} "${compose[@]}" -p "$project" -f deploy/compose.yaml --profile grpc down -v --remove-orphans > /dev/null 2>&1 || true
  docker image rm -f "$tag" > /dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT

FETCHRL_SKIP_SETUP=1 deploy/build-image.sh "$tag"
od -An -N16 -tx1 /dev/urandom | tr -d ' \n' > "$work/token"

export FETCHRL_IMAGE=$tag FETCHRL_RUNS=$work/runs FETCHRL_TOKEN_FILE=$work/token
export FETCHRL_TASK=reach FETCHRL_ALGO=ddpg FETCHRL_PRESET=baselines FETCHRL_EPOCHS=40
# Short epochs, so restarts and several epochs fit in a minute or two.
# The stack's own iceoryx2 prefix: the /dev/shm check below then sees only the stack's files, not
# those of a training run that starts on this host meanwhile.
export FETCHRL_IPC_PREFIX="fdeploy$$_"
export FETCHRL_SET="episodes_per_epoch=10 updates_per_episode=10 eval_episodes=5"
# An ephemeral host port: tests never collide with a real run on 50051.
export FETCHRL_GRPC_PUBLISH=127.0.0.1:
mkdir -p "$work/runs"
dc() { "${compose[@]}" -p "$project" -f deploy/compose.yaml "$@"; }

status_json() {
  local port
  port=$(dc port learner 50051 | sed 's/.*://')
  "$bin" status --addr "127.0.0.1:$port" --token-file "$work/token" --json 2> /dev/null
}
# wait_for SECONDS PYTHON_CONDITION: polls the status until the condition on `s` holds.
wait_for() {
  local secs=$1 cond=$2 deadline=$((SECONDS + $1)) json=""
  while [ $SECONDS -lt $deadline ]; do
    json=$(status_json || true)
    if [ -n "$json" ] && python3 -c "import json,sys; s=json.loads(sys.argv[1]); sys.exit(0 if ($cond) else 1)" "$json"; then
      echo "$json"
      return 0
    fi
    sleep 2
  done
  echo "last status: $json" >&2
  return 1
}

# --- iceoryx2 actors ---------------------------------------------------------------------------
export FETCHRL_RUN=ipc
t0=$SECONDS
dc up -d --scale actor=2 > /dev/null 2>&1 || fail "compose up"
s=$(wait_for 240 "len([a for a in s['actors'] if a['episodes'] > 0 and a['transport'] == 'iceoryx2']) == 2 and s['latest_success'] is not None") \
  || fail "two iceoryx2 actors delivering and a success rate reported"
echo "deploy test: 2 iceoryx2 actors deliver, success reported ($(python3 -c "import json,sys; s=json.loads(sys.argv[1]); print('epoch', s['epoch'], 'success', s['latest_success'])" "$s")), $((SECONDS - t0)) s after up"

# Read the whole list (a `head` could close the pipe early: SIGPIPE under pipefail).
victim=$(dc ps -q actor | sed -n 1p)
pid=$(docker inspect -f '{{.State.Pid}}' "$victim")
episodes_before=$(python3 -c "import json,sys; print(json.loads(sys.argv[1])['episodes'])" "$s")
# A crash, not a `docker stop` (which would suspend the restart policy): SIGKILL to the
# container's process from this host (root, as Docker's own socket requires here).
kill -9 "$pid" 2> /dev/null || sudo -n kill -9 "$pid" || fail "cannot kill the actor's process $pid (needs root)"
deadline=$((SECONDS + 90))
until [ "$(docker inspect -f '{{.RestartCount}}' "$victim")" -ge 1 ] && [ "$(docker inspect -f '{{.State.Running}}' "$victim")" = true ]; do
  [ $SECONDS -lt $deadline ] || fail "the killed actor was not restarted"
  sleep 1
done
wait_for 120 "s['episodes'] > $episodes_before + 20 and s['state'] == 'training' and len([a for a in s['actors'] if a['last_seen_s'] < 10]) == 2" > /dev/null \
  || fail "training did not go on with both actors after the restart"
echo "deploy test: killed actor restarted (restart count $(docker inspect -f '{{.RestartCount}}' "$victim")), training went on"

learner=$(dc ps -q learner)
code=$(timeout 400 docker wait "$learner") || fail "the run did not finish"
[ "$code" = 0 ] || fail "the learner exited with $code"
[ -s "$work/runs/ipc/metrics.jsonl" ] || fail "no metrics.jsonl in the run volume"
[ -f "$work/runs/ipc/checkpoint/state.json" ] || fail "no checkpoint in the run volume"
volume=$(docker volume ls -q | grep "^${project}_iceoryx2$" || true)
[ -n "$volume" ] || fail "the iceoryx2 volume is missing"
dc down > /dev/null 2>&1 || fail "compose down"
[ -z "$(docker ps -aq --filter "label=com.docker.compose.project=$project")" ] || fail "containers left after down"
# The runtime directory is a tmpfs: nothing of it survives the stack, and nothing was written to
# this host's /dev/shm.
mnt=$(docker volume inspect -f '{{.Mountpoint}}' "$volume")
[ -d "$mnt" ] || [ ! -e "$mnt" ] || fail "cannot inspect the iceoryx2 volume at $mnt"
left=$(ls -A "$mnt" 2> /dev/null || sudo -n ls -A "$mnt")
[ -z "$left" ] || fail "iceoryx2 state left after down: $left"
[ -z "$(find /dev/shm -maxdepth 1 -name "${FETCHRL_IPC_PREFIX}*" 2> /dev/null)" ] || fail "shared memory left in /dev/shm"
echo "deploy test: down leaves no containers, no iceoryx2 state, no shared memory; $(wc -l < "$work/runs/ipc/metrics.jsonl") epochs in metrics.jsonl"

# --- gRPC actors (as on other hosts) -------------------------------------------------------------
# With a config file mounted too (deploy/compose.config-file.yaml).
export FETCHRL_RUN=grpc FETCHRL_CONFIG_FILE=$work/run.toml
printf '[agent]\nnoise_eps = 0.25\n' > "$FETCHRL_CONFIG_FILE"
dc() { "${compose[@]}" -p "$project" -f deploy/compose.yaml -f deploy/compose.config-file.yaml "$@"; }
dc --profile grpc up -d --scale actor=0 --scale actor-grpc=2 > /dev/null 2>&1 || fail "compose up (grpc profile)"
wait_for 240 "len([a for a in s['actors'] if a['episodes'] > 0 and a['transport'] == 'grpc']) == 2 and s['latest_success'] is not None" > /dev/null \
  || fail "two gRPC actors delivering and a success rate reported"
grep -q '^noise_eps = 0.25$' "$work/runs/grpc/config.toml" || fail "the mounted config file was not applied"
echo "deploy test: 2 gRPC actors deliver, success reported; the mounted config file applied"
dc --profile grpc down -v > /dev/null 2>&1 || fail "compose down (grpc profile)"
echo "deploy test: passed"
