#!/usr/bin/env bash
# fetchrl on a real Docker Swarm of three engines on this host (deploy/swarm/local.sh: this host's
# engine as manager, two worker engines in network namespaces of their own), deployed with
# deploy/stack.yaml:
#   - 4 actors spread over the 2 workers: `fetchrl status` shows actors from both worker hosts,
#     and the evaluator beside the learner reports success;
#   - scaled to 6;
#   - node loss: worker 1's engine and everything it runs SIGKILLed → its actors are rescheduled
#     on worker 2 and training goes on;
#   - partition: worker 2's link down for 30 s, then up → its actors reconnect; scaled to 0, each
#     says what the learner acknowledged and what was still unacknowledged when it stopped: the
#     learner stored every acknowledged episode once (acknowledged ≤ stored ≤ acknowledged +
#     unacknowledged, and no sequence gap);
#   - `stack rm` and `down` leave no container, network, volume, namespace, link or engine.
# Figures (env steps/s with actors on 1 vs 2 workers, node loss → delivering again, heal →
# reconnected) are printed and, with FETCHRL_SWARM_FIGURES=FILE, written there as JSON.
# Skipped, with the reason, without Docker or root. Traffic goes only to the namespaces it made.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"

skip() { echo "swarm test: SKIPPED: $*"; exit 0; }
docker info > /dev/null 2>&1 || skip "no Docker Engine answers ('docker info' failed)"
[ "$(id -u)" -eq 0 ] || skip "needs root (network namespaces and a second Docker Engine)"
[ "$(docker info -f '{{.Swarm.LocalNodeState}}')" = inactive ] || skip "this host's engine is already in a Swarm"

bin=target/release/fetchrl
# Names of its own (≤ 15 characters for links), a /24 of its own, a short heartbeat grace that a
# 30 s partition still rides out (3 × 20 s) — node loss is seen after it.
export FETCHRL_SWARM_NAME=frlt$(($$ % 100000))
export FETCHRL_SWARM_SUBNET=10.233.$(($$ % 200 + 20))
export FETCHRL_SWARM_POOL=10.234.0.0/16
export FETCHRL_SWARM_STATE=/tmp/$FETCHRL_SWARM_NAME
export FETCHRL_SWARM_HEARTBEAT=20s
export FETCHRL_IMAGE=fetchrl:swarm-test-$$
stack=frlt$$
w1=$FETCHRL_SWARM_NAME-w1 w2=$FETCHRL_SWARM_NAME-w2
work=$(mktemp -d /tmp/fetchrl-swarm-test.XXXXXX)
swarm() { deploy/swarm/local.sh "$@"; }

fail() {
  echo "swarm test: FAILED: $*" >&2
  docker stack ps "$stack" --no-trunc --format '{{.Name}} {{.Node}} {{.DesiredState}} {{.CurrentState}} {{.Error}}' >&2 2> /dev/null || true
  docker service logs --tail 20 "${stack}_learner" >&2 2> /dev/null || true
  exit 1
}
stack_gone() {
  [ -z "$(docker service ls -q --filter "label=com.docker.stack.namespace=$stack")" ] &&
    [ -z "$(docker network ls -q --filter "label=com.docker.stack.namespace=$stack")" ] &&
    [ -z "$(docker ps -aq --filter "label=com.docker.stack.namespace=$stack")" ]
}
cleanup() {
  set +e
  jobs -p | xargs -r kill 2> /dev/null
  docker stack rm "$stack" > /dev/null 2>&1
  local deadline=$((SECONDS + 60))
  until stack_gone 2> /dev/null || [ $SECONDS -ge $deadline ]; do sleep 1; done
  swarm down > /dev/null 2>&1
  docker volume rm "${stack}_shm" "${stack}_iceoryx2" "${stack}_runs" > /dev/null 2>&1
  docker image rm -f "$FETCHRL_IMAGE" > /dev/null 2>&1
  rm -rf "$work"
}
trap cleanup EXIT

FETCHRL_SKIP_SETUP=1 deploy/build-image.sh "$FETCHRL_IMAGE"
t0=$SECONDS
swarm up 3
od -An -N16 -tx1 /dev/urandom | tr -d ' \n' > "$work/token"
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
mkdir -p "$work/runs"
export FETCHRL_RUNS=$work/runs FETCHRL_TOKEN_FILE=$work/token FETCHRL_GRPC_PORT=$port FETCHRL_RUN=swarm
export FETCHRL_TASK=reach FETCHRL_ALGO=ddpg FETCHRL_PRESET=baselines FETCHRL_EPOCHS=10000 FETCHRL_ACTORS=4
# Short epochs: success is reported within a minute.
export FETCHRL_SET="episodes_per_epoch=10 updates_per_episode=10 eval_episodes=5"
docker stack deploy -c deploy/stack.yaml "$stack" > /dev/null || fail "stack deploy"

status_json() { "$bin" status --addr "127.0.0.1:$port" --token-file "$work/token" --json 2> /dev/null; }
# wait_for SECONDS PYTHON_CONDITION: polls the status until the condition on `s` holds (`on(h)`:
# the actors whose host starts with h and that delivered in the last 5 s).
wait_for() {
  local deadline=$((SECONDS + $1)) json=""
  while [ $SECONDS -lt $deadline ]; do
    json=$(status_json || true)
    if [ -n "$json" ] && python3 - "$json" "$2" "$w1" "$w2" << 'EOF'
import json, sys
s = json.loads(sys.argv[1])
w1, w2 = sys.argv[3] + "-", sys.argv[4] + "-"
def on(h):
    return [a for a in s["actors"] if a["host"].startswith(h) and a["last_seen_s"] < 5 and a["episodes"] > 0]
sys.exit(0 if eval(sys.argv[2]) else 1)
EOF
    then
      echo "$json"
      return 0
    fi
    sleep 1
  done
  echo "last status: $json" >&2
  return 1
}
field() { python3 -c "import json,sys; s=json.loads(sys.argv[1]); print($2)" "$1"; }
# steps_per_s SECONDS: env steps/s stored over a window.
steps_per_s() {
  local a b ta tb
  a=$(field "$(status_json)" "s['env_steps']") ta=$(date +%s.%N)
  sleep "$1"
  b=$(field "$(status_json)" "s['env_steps']") tb=$(date +%s.%N)
  python3 -c "print(round(($b - $a) / ($tb - $ta)))"
}

# --- 4 actors on 2 workers -----------------------------------------------------------------------
s=$(wait_for 300 "len(on(w1)) == 2 and len(on(w2)) == 2 and s['latest_success'] is not None") \
  || fail "4 actors delivering from both workers (2 each) and a success rate reported"
echo "swarm test: 4 actors deliver from $w1 and $w2, success $(field "$s" "s['latest_success']") at epoch $(field "$s" "s['epoch']"), $((SECONDS - t0)) s after up"

# --- scale to 6 ----------------------------------------------------------------------------------
docker service scale -d "${stack}_actor=6" > /dev/null || fail "service scale"
wait_for 180 "len(on(w1)) == 3 and len(on(w2)) == 3" > /dev/null || fail "6 actors delivering, 3 per worker"
two_nodes=$(steps_per_s 20)
echo "swarm test: scaled to 6 (3 per worker): $two_nodes env steps/s stored"

# --- node loss -----------------------------------------------------------------------------------
episodes=$(field "$(status_json)" "s['episodes']")
swarm kill 1 > /dev/null
lost_at=$SECONDS
deadline=$((SECONDS + 240))
until [ "$(docker node ls -f "name=$w1" --format '{{.Status}}')" = Down ]; do
  [ $SECONDS -lt $deadline ] || fail "the manager does not see $w1 as Down"
  sleep 1
done
down_s=$((SECONDS - lost_at))
running_on_w2() {
  [ "$(docker service ps "${stack}_actor" -f desired-state=running --format '{{.Node}} {{.CurrentState}}' | grep -c "^$w2 Running")" -eq 6 ]
}
until running_on_w2; do
  [ $SECONDS -lt $deadline ] || fail "worker 1's actor tasks not running on $w2"
  sleep 1
done
running_s=$((SECONDS - lost_at))
s=$(wait_for 240 "len(on(w2)) == 6 and len(on(w1)) == 0 and s['state'] == 'training' and s['episodes'] > $episodes") \
  || fail "worker 1's actors rescheduled on worker 2, training going on"
node_loss_s=$((SECONDS - lost_at))
one_node=$(steps_per_s 20)
echo "swarm test: node loss: $w1 Down after ${down_s} s, its 3 actors running on $w2 after ${running_s} s and delivering ${node_loss_s} s after the kill; $one_node env steps/s stored"

# --- partition -----------------------------------------------------------------------------------
before=$(field "$(status_json)" "json.dumps({a['id']: a['episodes'] for a in s['actors']})")
swarm cut 2 > /dev/null
sleep 30 # the partition's length, not a wait for a condition
swarm heal 2 > /dev/null
healed_at=$SECONDS
s=$(wait_for 180 "len(on(w2)) == 6 and all(a['episodes'] > json.loads('$before').get(str(a['id']), 0) for a in on(w2))") \
  || fail "worker 2's actors reconnected and delivering after the partition"
heal_s=$((SECONDS - healed_at))
[ "$(docker node ls -f "name=$w2" --format '{{.Status}}')" = Ready ] || fail "$w2 not Ready after the partition"
echo "swarm test: partition: $w2 cut off for 30 s; its 6 actors delivering again ${heal_s} s after the link came back"

# --- every acknowledged episode stored once ------------------------------------------------------
mkdir -p "$work/logs"
containers=$(swarm docker 2 ps -q --filter "label=com.docker.swarm.service.name=${stack}_actor")
[ "$(echo "$containers" | wc -w)" -eq 6 ] || fail "expected 6 actor containers on $w2: $containers"
for c in $containers; do swarm docker 2 logs -f "$c" > "$work/logs/$c" 2>&1 & done
docker service scale -d "${stack}_actor=0" > /dev/null || fail "scale to 0"
deadline=$((SECONDS + 120))
while [ -n "$(swarm docker 2 ps -q --filter "label=com.docker.swarm.service.name=${stack}_actor")" ]; do
  [ $SECONDS -lt $deadline ] || fail "actors still running 120 s after scaling to 0"
  sleep 1
done
wait
s=$(status_json) || fail "no status after the actors stopped"
python3 - "$s" "$work"/logs/* << 'EOF' || fail "acknowledged and stored episodes disagree"
import json, re, sys
s = json.loads(sys.argv[1])
stored = {a["id"]: a for a in s["actors"]}
line = re.compile(r"actor (\d+): grpc link: \d+ connection attempts, (\d+) episodes acknowledged, "
                  r"(\d+) refused by the learner, (\d+) unacknowledged at exit")
checked = duplicates = 0
for path in sys.argv[2:]:
    found = [m for m in map(line.search, open(path, errors="replace")) if m]
    if len(found) != 1:
        sys.exit(f"{path}: no exit line with the link's counts")
    actor, acked, refused, unacked = map(int, found[0].groups())
    a = stored.get(actor)
    if a is None or not acked <= a["episodes"] <= acked + unacked or refused or a["dropped"]:
        sys.exit(f"actor {actor}: acknowledged {acked}, unacknowledged {unacked}, refused {refused}; learner: {a}")
    checked += 1
    duplicates += a["duplicates"]
if s["dropped"] or s["rejected"]:
    sys.exit(f"learner dropped {s['dropped']}, rejected {s['rejected']}")
print(f"swarm test: {checked} actors: every acknowledged episode stored once "
      f"({duplicates} resends dropped as duplicates), no sequence gap, none refused")
EOF

# --- stack rm, down ------------------------------------------------------------------------------
docker stack rm "$stack" > /dev/null
deadline=$((SECONDS + 90))
until stack_gone; do
  [ $SECONDS -lt $deadline ] || fail "stack $stack still has services, networks or containers after rm"
  sleep 1
done
[ -z "$(swarm docker 2 ps -aq --filter "label=com.docker.stack.namespace=$stack")" ] || fail "containers left on $w2"
docker volume rm "${stack}_shm" "${stack}_iceoryx2" > /dev/null || fail "the stack's volumes"
swarm down
[ "$(docker info -f '{{.Swarm.LocalNodeState}}')" = inactive ] || fail "this host's engine still in a Swarm"
! ip netns list | grep -q "^$FETCHRL_SWARM_NAME" || fail "network namespaces left"
! ip -br link | grep -q "^$FETCHRL_SWARM_NAME" || fail "links left"
! grep -q "$FETCHRL_SWARM_STATE" /proc/mounts || fail "mounts left"
[ ! -e "$FETCHRL_SWARM_STATE" ] || fail "state left in $FETCHRL_SWARM_STATE"
[ -z "$(docker ps -aq --filter "label=com.docker.stack.namespace=$stack")" ] || fail "containers left"
echo "swarm test: stack rm and down leave no container, network, volume, namespace, link or engine"

figures=$(printf '{"env_steps_per_s_2_workers": %s, "env_steps_per_s_1_worker": %s, "node_loss_to_down_s": %s, "node_loss_to_running_s": %s, "node_loss_to_delivering_s": %s, "heal_to_delivering_s": %s, "heartbeat": "%s", "actors": 6}' \
  "$two_nodes" "$one_node" "$down_s" "$running_s" "$node_loss_s" "$heal_s" "$FETCHRL_SWARM_HEARTBEAT")
echo "swarm test: figures $figures"
[ -z "${FETCHRL_SWARM_FIGURES:-}" ] || echo "$figures" > "$FETCHRL_SWARM_FIGURES"
echo "swarm test: passed in $((SECONDS - t0)) s"
