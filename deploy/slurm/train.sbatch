#!/usr/bin/env bash
# One fetchrl run across the nodes of a Slurm job: the learner and the evaluator on the job's
# first node with iceoryx2 actors on its spare cores, gRPC actors on every other node (one job
# step, srun), the run directory on the cluster's shared file system.
#
#   sbatch -N 3 deploy/slurm/train.sbatch [--task push] [--algo td3] [--preset fast] [--epochs N]
#          [--seed S] [--actors-per-node K] [--local-actors L] [--run-dir DIR] [--port P]
#          [--set section.field=value …]
#
# or the same from the environment (FETCHRL_TASK, FETCHRL_ALGO, FETCHRL_PRESET, FETCHRL_EPOCHS,
# FETCHRL_SEED, FETCHRL_ACTORS_PER_NODE, FETCHRL_LOCAL_ACTORS, FETCHRL_RUN_DIR,
# FETCHRL_GRPC_PORT, FETCHRL_SET, FETCHRL_BIN: the fetchrl binary, default the one on PATH or
# target/release/fetchrl of the submit directory). Submitting the same run directory again
# resumes it from its checkpoint. Shortly before the time limit Slurm warns the job (--signal):
# it checkpoints, stops, and requeues itself, and the requeued job resumes where it stopped.
#
# The tokens are made once per run in RUN/tokens/, readable by the user alone: actor.token (the
# actors'), status.token (reads the status) and control.token (checkpoint, stop):
#   fetchrl status --addr FIRST_NODE:PORT --token-file RUN/tokens/status.token --watch
#SBATCH --job-name=fetchrl
#SBATCH --nodes=3
#SBATCH --requeue
#SBATCH --no-kill
#SBATCH --signal=B:USR1@120
#SBATCH --open-mode=append
#SBATCH --output=fetchrl-%x-%j.out
set -euo pipefail

task=${FETCHRL_TASK:-push} algo=${FETCHRL_ALGO:-ddpg} preset=${FETCHRL_PRESET:-fast}
epochs=${FETCHRL_EPOCHS:-} seed=${FETCHRL_SEED:-}
per_node=${FETCHRL_ACTORS_PER_NODE:-${SLURM_CPUS_ON_NODE:-1}}
local_actors=${FETCHRL_LOCAL_ACTORS:-1}
port=${FETCHRL_GRPC_PORT:-50051}
run=${FETCHRL_RUN_DIR:-}
sets=()
while [ $# -gt 0 ]; do
  case $1 in
    --task) task=$2 ;;
    --algo) algo=$2 ;;
    --preset) preset=$2 ;;
    --epochs) epochs=$2 ;;
    --seed) seed=$2 ;;
    --actors-per-node) per_node=$2 ;;
    --local-actors) local_actors=$2 ;;
    --run-dir) run=$2 ;;
    --port) port=$2 ;;
    --set) sets+=(--set "$2") ;;
    *) echo "train.sbatch: unknown argument $1 (see the head of this script)" >&2; exit 2 ;;
  esac
  shift 2
done
submit=${SLURM_SUBMIT_DIR:-$PWD}
run=$(realpath -m "${run:-$submit/runs/slurm-$task-$algo}")
bin=${FETCHRL_BIN:-$(command -v fetchrl || echo "$submit/target/release/fetchrl")}
[ -x "$bin" ] || { echo "train.sbatch: no fetchrl binary at $bin (set FETCHRL_BIN)" >&2; exit 2; }
say() { echo "train.sbatch [job ${SLURM_JOB_ID:-?}, restart ${SLURM_RESTART_COUNT:-0}]: $*" >&2; }

# The tokens: made once, kept with the run, so a resumed run keeps its actors and readers.
tokens=$run/tokens
mkdir -p "$tokens"
chmod 0700 "$tokens"
for t in actor status control; do
  [ -s "$tokens/$t.token" ] || (umask 077 && od -An -N24 -tx1 /dev/urandom | tr -d ' \n' > "$tokens/$t.token")
done

# Where the other nodes reach the learner: this node's address as Slurm knows it.
first=${SLURMD_NODENAME:-$(hostname -s)}
addr=${FETCHRL_LEARNER_ADDR:-$(scontrol show node "$first" | sed -n 's/.*NodeAddr=\([^ ]*\).*/\1/p')}
addr=${addr:-$first}

# The learner: a fresh run the first time, from its checkpoint after that.
init=(--init --task "$task" --algo "$algo" --preset "$preset"
      --set "grpc.bind=0.0.0.0:$port" --set "grpc.token_file=$tokens/actor.token"
      --set "grpc.status_token_file=$tokens/status.token"
      --set "grpc.control_token_file=$tokens/control.token")
[ -n "$epochs" ] && init+=(--epochs "$epochs")
[ -n "$seed" ] && init+=(--seed "$seed")
mkdir -p "$run/logs"
"$bin" learner --run-dir "$run" --continue "${init[@]}" "${sets[@]}" >> "$run/logs/learner.log" 2>&1 &
learner=$!
pids=()
"$bin" evaluator --run-dir "$run" --wait-config-s 120 >> "$run/logs/evaluator.log" 2>&1 &
pids+=($!)
for i in $(seq 0 $((local_actors - 1))); do
  "$bin" actor --run-dir "$run" --actor-id "$i" --wait-config-s 120 >> "$run/logs/actor-$i.log" 2>&1 &
  pids+=($!)
done
# gRPC actors on the other nodes, ids after the local ones; each asks the learner for the run's
# config into a scratch directory of its node. --no-kill: a lost node ends its own actors only.
others=$((${SLURM_JOB_NUM_NODES:-1} - 1))
if [ "$others" -gt 0 ] && [ "$per_node" -gt 0 ]; then
  srun --nodes="$others" --ntasks-per-node="$per_node" --exclude="$first" --no-kill \
    --kill-on-bad-exit=0 --output="$run/logs/remote-actor-%t.log" --open-mode=append \
    bash -c 'id=$(('"$local_actors"' + SLURM_PROCID)); dir=${TMPDIR:-/tmp}/fetchrl-$SLURM_JOB_ID-actor-$id
             rm -rf "$dir"; exec "$0" actor --run-dir "$dir" --actor-id "$id" \
               --learner "$1" --token-file "$2" --wait-config-s 120' \
    "$bin" "http://$addr:$port" "$tokens/actor.token" &
  pids+=($!)
fi
say "run $run: learner on $first ($addr:$port), $local_actors local actor(s), $per_node on each of $others other node(s)"

stop_run() {
  "$bin" status --addr "127.0.0.1:$port" --token-file "$tokens/control.token" --stop > /dev/null 2>&1 ||
    kill -TERM "$learner" 2> /dev/null || true
}
warned=0
# Shortly before the time limit: checkpoint and stop now, and come back (requeue) afterwards.
trap 'warned=1; say "time limit near: checkpointing and stopping"; stop_run' USR1
trap 'say "terminated: checkpointing and stopping"; stop_run' TERM
# `wait` returns early for a trapped signal: wait until the learner is gone.
status=0
while kill -0 "$learner" 2> /dev/null; do
  wait "$learner" && status=0 || status=$?
done
say "learner exited ($status)"
# The learner's stop ends its actors and evaluator; any that linger are ended here.
alive() { local p; for p in "${pids[@]}"; do kill -0 "$p" 2> /dev/null && return 0; done; return 1; }
deadline=$((SECONDS + 60))
while [ $SECONDS -lt $deadline ] && alive; do sleep 1; done
kill "${pids[@]}" 2> /dev/null || true
wait || true
if [ "$warned" = 1 ]; then
  say "requeueing: the next start resumes from the checkpoint"
  scontrol requeue "$SLURM_JOB_ID"
fi
exit "$status"
