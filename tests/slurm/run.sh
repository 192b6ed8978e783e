#!/usr/bin/env bash
# fetchrl on a real Slurm cluster of three nodes on this host (deploy/slurm/local.sh: slurmctld
# here, one slurmd per node, each node a network namespace with its own host name and address,
# munge between them), trained by the sbatch script a user submits (deploy/slurm/train.sbatch):
#   - `sbatch -N 3`: the learner, evaluator and an iceoryx2 actor on the first node, gRPC actors
#     on the other two; `fetchrl status` (with the read-only status token) shows actors from both
#     other hosts delivering, and the role tokens hold (status may not stop, actors may not read);
#   - the time limit: brought near, Slurm warns the job (--signal) → it checkpoints, stops and
#     requeues itself → the requeued job resumes from the checkpoint with actors on all nodes;
#   - node loss: node 3's slurmd and everything it runs SIGKILLed → Slurm marks it DOWN and the
#     job goes on (--no-kill) with node 2's actors delivering;
#   - at a graceful stop the learner's books per actor balance in both lives (every sequence
#     number stored, refused or counted lost; nothing stored twice);
#   - `down` leaves no daemon, namespace, link or state.
# Figures (job start to first episode, node loss to DOWN, warning to resumed training) are
# printed and, with FETCHRL_SLURM_FIGURES=FILE, written there as JSON. Skipped, with the reason,
# without root or Slurm. Traffic goes only to the namespaces it made.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"

skip() { echo "slurm test: SKIPPED: $*"; exit 0; }
[ "$(id -u)" -eq 0 ] || skip "needs root (network namespaces and Slurm's daemons)"
for c in slurmctld slurmd sbatch munged; do
  command -v "$c" > /dev/null || skip "no $c (scripts/setup.sh --test installs Debian's slurmctld, slurmd, slurm-client, munge)"
done

bin=$here/target/release/fetchrl
export FETCHRL_SLURM_NAME=frls$(($$ % 10000))
export FETCHRL_SLURM_SUBNET=10.236.$(($$ % 200 + 20))
export FETCHRL_SLURM_STATE=/tmp/$FETCHRL_SLURM_NAME
export FETCHRL_SLURM_PORT=$((17000 + $$ % 2000 * 2))
cluster() { deploy/slurm/local.sh "$@"; }
export SLURM_CONF=$FETCHRL_SLURM_STATE/slurm.conf
work=$(mktemp -d /tmp/fetchrl-slurm-test.XXXXXX)
run=$work/run
n1=${FETCHRL_SLURM_NAME}n1 n2=${FETCHRL_SLURM_NAME}n2 n3=${FETCHRL_SLURM_NAME}n3
addr=$FETCHRL_SLURM_SUBNET.11
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
job=""

fail() {
  echo "slurm test: FAILED: $*" >&2
  cluster status >&2 2> /dev/null || true
  tail -n 20 "$work"/fetchrl-*.out "$run"/logs/*.log >&2 2> /dev/null || true
  exit 1
}
cleanup() {
  set +e
  cluster down > /dev/null 2>&1
  rm -rf "$work"
}
trap cleanup EXIT

t0=$SECONDS
cluster up 3
[ "$(sinfo -h -o %D -t idle)" = 3 ] || fail "3 idle nodes after up"

# --- the job -------------------------------------------------------------------------------------
cd "$work"
submitted=$SECONDS
job=$(FETCHRL_BIN=$bin FETCHRL_TASK=reach FETCHRL_ALGO=ddpg FETCHRL_PRESET=baselines FETCHRL_EPOCHS=100000 \
  FETCHRL_ACTORS_PER_NODE=1 FETCHRL_LOCAL_ACTORS=1 FETCHRL_GRPC_PORT=$port FETCHRL_RUN_DIR=$run \
  FETCHRL_SET="episodes_per_epoch=6 updates_per_episode=10 eval_episodes=3 agent.threads=1 checkpoint_every=5" \
  sbatch --parsable -N 3 "$here/deploy/slurm/train.sbatch") || fail "sbatch"
cd "$here"

status_json() { "$bin" status --addr "$addr:$port" --token-file "$run/tokens/status.token" --json 2> /dev/null; }
# wait_for SECONDS PYTHON_CONDITION: polls the status until the condition on `s` holds (`on(h)`:
# the actors on host h that delivered in the last 5 s).
wait_for() {
  local deadline=$((SECONDS + $1)) json=""
  while [ $SECONDS -lt $deadline ]; do
    json=$(status_json || true)
    if [ -n "$json" ] && python3 - "$json" "$2" << 'EOF'
import json, sys
s = json.loads(sys.argv[1])
def on(h):
    return [a for a in s["actors"] if a["host"] == h and a["last_seen_s"] < 5 and a["episodes"] > 0]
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
# update_job SETTING…: scontrol update, again while slurmctld is not ready for it (just after a
# job starts it answers "try again in a bit").
update_job() {
  local deadline=$((SECONDS + 60))
  until scontrol update JobId="$job" "$@" 2> "$work/scontrol.err"; do
    [ $SECONDS -lt $deadline ] || fail "scontrol update $*: $(cat "$work/scontrol.err")"
    sleep 2
  done
}

s=$(wait_for 240 "len(on('$n2')) == 1 and len(on('$n3')) == 1 and s['latest_success'] is not None") \
  || fail "actors delivering from $n2 and $n3 and a success rate reported"
first_episode_s=$((SECONDS - submitted))
echo "slurm test: job $job: actors deliver from $n2 and $n3, success $(field "$s" "s['latest_success']") at epoch $(field "$s" "s['epoch']"), $first_episode_s s after sbatch"

# The role tokens: the status token may not stop the run, the actors' may not read the status.
"$bin" status --addr "$addr:$port" --token-file "$run/tokens/status.token" --stop > /dev/null 2>&1 \
  && fail "the status token stopped the run"
"$bin" status --addr "$addr:$port" --token-file "$run/tokens/actor.token" --json > /dev/null 2>&1 \
  && fail "the actors' token read the status"
for t in actor status control; do
  [ "$(stat -c %a "$run/tokens/$t.token")" = 600 ] || fail "$t.token is readable by others"
done
s=$(status_json) && [ "$(field "$s" "s['permission_denied']")" = 2 ] || fail "2 refusals counted: $s"

# --- the time limit: warn, checkpoint, requeue, resume ------------------------------------------
s=$(status_json) || fail "status"
episodes_before=$(field "$s" "s['episodes']")
# Less than the script's 120 s warning left: Slurm signals it at its next check.
elapsed=$(squeue -h -j "$job" -o %M)
warned_at=$SECONDS
update_job TimeLimit=$(( $(echo "$elapsed" | awk -F: '{ if (NF == 3) print $1 * 60 + $2; else print $1 }') + 2 ))
deadline=$((SECONDS + 180))
until grep -q "requeueing" "$work"/fetchrl-*.out 2> /dev/null; do
  [ $SECONDS -lt $deadline ] || fail "no warning and requeue within 180 s of the time limit coming near"
  sleep 1
done
# The requeued job keeps its limit: give it room again (a user's job has its full --time).
update_job TimeLimit=UNLIMITED
deadline=$((SECONDS + 300))
until grep -q "restart 1\]: run" "$work"/fetchrl-*.out 2> /dev/null; do
  [ $SECONDS -lt $deadline ] || fail "the requeued job did not start within 300 s"
  sleep 1
done
s=$(wait_for 240 "s['episodes'] > $episodes_before + 20 and len(on('$n2')) == 1 and len(on('$n3')) == 1") \
  || fail "the requeued job training on, with actors on $n2 and $n3"
resumed_s=$((SECONDS - warned_at))
grep -q "resumed at epoch" "$run/logs/learner.log" || fail "the learner did not resume from its checkpoint"
echo "slurm test: time limit: warned, checkpointed, requeued and training again after ${resumed_s} s; $(grep -o 'resumed at epoch [0-9]*' "$run/logs/learner.log" | tail -1)"

# --- node loss -----------------------------------------------------------------------------------
killed=$SECONDS
cluster kill 3
deadline=$((SECONDS + 120))
until [ "$(sinfo -h -n "$n3" -o %T)" = down ] || [ "$(sinfo -h -n "$n3" -o %T)" = "down*" ]; do
  [ $SECONDS -lt $deadline ] || fail "$n3 not DOWN within 120 s of its loss"
  sleep 1
done
down_s=$((SECONDS - killed))
[ "$(squeue -h -j "$job" -o %T)" = RUNNING ] || fail "the job did not go on after losing $n3"
s=$(wait_for 60 "len(on('$n2')) == 1 and len(on('$n3')) == 0") || fail "$n2's actor delivering after $n3's loss"
echo "slurm test: node loss: $n3 DOWN after ${down_s} s; the job runs on, $n2's actor delivering"

# --- the books, at a graceful stop ---------------------------------------------------------------
"$bin" status --addr "$addr:$port" --token-file "$run/tokens/control.token" --stop > /dev/null || fail "stop with the control token"
deadline=$((SECONDS + 120))
while squeue -h -j "$job" 2> /dev/null | grep -q .; do
  [ $SECONDS -lt $deadline ] || fail "the job did not end after Stop"
  sleep 1
done
python3 - "$run/logs/learner.log" << 'EOF' || fail "the learner's books"
import re, sys
# Each life's books, per actor, as the learner prints them when it stops.
lives, life = [], {}
for line in open(sys.argv[1]):
    if line.startswith("learner: run "):
        life = {}
        lives.append(life)
    m = re.match(r"learner: actor (\d+) over (\S+): (\d+) sequence numbers: (\d+) stored, (\d+) rejected, (\d+) lost in gaps, (\d+) lost in a learner restart; (\d+) resent duplicates", line)
    if m:
        life[int(m[1])] = [int(x) for x in m.groups()[2:]]
assert len(lives) == 2, f"{len(lives)} learner lives, not 2"
for n, life in enumerate(lives):
    assert len(life) >= 3, f"life {n}: books of {sorted(life)}"
    for actor, (seqs, stored, rejected, gaps, lost, dup) in life.items():
        assert seqs == stored + rejected + gaps + lost, f"life {n}, actor {actor}: {seqs} != {stored}+{rejected}+{gaps}+{lost}"
        assert rejected == 0, f"life {n}, actor {actor}: {rejected} refused"
print("slurm test: books balance in both lives:", {a: b[1] for a, b in lives[-1].items()}, "stored")
EOF

# --- down ----------------------------------------------------------------------------------------
cluster down
for i in 1 2 3; do
  ip netns list | grep -q "^$FETCHRL_SLURM_NAME-n$i" && fail "namespace of node $i left"
done
ip link show "${FETCHRL_SLURM_NAME}br" > /dev/null 2>&1 && fail "bridge left"
pgrep -f "$FETCHRL_SLURM_STATE" > /dev/null && fail "a daemon left: $(pgrep -af "$FETCHRL_SLURM_STATE")"
[ ! -e "$FETCHRL_SLURM_STATE" ] || fail "state left in $FETCHRL_SLURM_STATE"
echo "slurm test: down leaves no daemon, namespace, link or state"
figures=$(printf '{"job_start_to_first_episodes_s": %s, "node_loss_to_down_s": %s, "warning_to_training_again_s": %s}' \
  "$first_episode_s" "$down_s" "$resumed_s")
echo "slurm test: figures $figures"
[ -z "${FETCHRL_SLURM_FIGURES:-}" ] || echo "$figures" > "$FETCHRL_SLURM_FIGURES"
echo "slurm test: passed in $((SECONDS - t0)) s"
