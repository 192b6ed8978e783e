#!/usr/bin/env bash
# A Slurm cluster of N nodes on this one host, for tests and for trying deploy/slurm/train.sbatch:
# slurmctld on this host (on a bridge of its own), and one slurmd per node, each node a network
# namespace with its own host name, address, spool directory, pid file and log; munge (one
# daemon, a key made for the cluster) authenticates them. The file system is the nodes' shared
# one, as a cluster's home or scratch is.
#
#   deploy/slurm/local.sh up [N]        make it (N nodes, default 3) and wait until they are idle
#   deploy/slurm/local.sh down          stop every daemon and job; remove each namespace, link, state
#   deploy/slurm/local.sh env           the environment that points sbatch, srun, squeue … at it
#   deploy/slurm/local.sh run CMD …     run a Slurm command against it (`run sinfo`, `run sbatch …`)
#   deploy/slurm/local.sh kill I        node loss: SIGKILL node I's slurmd and everything it runs
#   deploy/slurm/local.sh start I       start node I's slurmd again (after kill)
#   deploy/slurm/local.sh cut I | heal I   partition: take node I's link down / up again
#   deploy/slurm/local.sh status        nodes, jobs and links
#
# Settings: FETCHRL_SLURM_NAME (default frlsl: prefix of every name made), FETCHRL_SLURM_SUBNET
# (default 10.235.0: the /24 of the links), FETCHRL_SLURM_STATE (default /tmp/$NAME),
# FETCHRL_SLURM_PORT (default 6817: slurmctld's; slurmd's is the next), FETCHRL_SLURM_CPUS (CPUs
# each node offers, default this host's). Needs root, iproute2, nsenter/unshare and Debian's
# slurmctld, slurmd, slurm-client and munge (scripts/setup.sh --test installs them).
set -euo pipefail
name=${FETCHRL_SLURM_NAME:-frlsl}
subnet=${FETCHRL_SLURM_SUBNET:-10.235.0}
state=${FETCHRL_SLURM_STATE:-/tmp/$name}
port=${FETCHRL_SLURM_PORT:-6817}
cpus=${FETCHRL_SLURM_CPUS:-$(nproc)}
bridge=${name}br
ctl_addr=$subnet.1
conf=$state/slurm.conf

say() { echo "slurm: $*" >&2; }
die() { say "error: $*"; exit 1; }
node() { echo "${name}n$1"; }
node_addr() { echo "$subnet.$((10 + $1))"; }
ns() { echo "$name-n$1"; }
nodes() { cat "$state/nodes" 2> /dev/null || true; }
slurm() { SLURM_CONF=$conf "$@"; }

# wait_until SECONDS WHAT COMMAND...: polls COMMAND until it succeeds.
wait_until() {
  local secs=$1 what=$2 deadline=$((SECONDS + $1))
  shift 2
  until "$@" > /dev/null 2>&1; do
    [ $SECONDS -lt $deadline ] || die "$what: not within ${secs} s"
    sleep 0.5
  done
}

write_conf() {
  local n=$1 list
  list="$(node 1)"
  [ "$n" -gt 1 ] && list="${name}n[1-$n]"
  {
    cat << EOF
# Made by deploy/slurm/local.sh: a cluster of $n nodes on one host.
ClusterName=$name
SlurmctldHost=$(hostname -s)($ctl_addr)
MailProg=/bin/true
SlurmctldPort=$port
SlurmdPort=$((port + 1))
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$state/munge/munge.socket
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$state/ctld
SlurmctldPidFile=$state/ctld/slurmctld.pid
SlurmctldLogFile=$state/ctld/slurmctld.log
SlurmdSpoolDir=$state/%n/spool
SlurmdPidFile=$state/%n/slurmd.pid
SlurmdLogFile=$state/%n/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/linear
SchedulerType=sched/backfill
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
# Every node offers what this host has: they share its cores.
SlurmdParameters=config_overrides
# A node silent for 20 s is DOWN (its jobs' --no-kill steps go on elsewhere); it returns once
# its slurmd answers again.
SlurmdTimeout=20
ReturnToService=2
SlurmctldTimeout=30
MessageTimeout=20
KillWait=15
MinJobAge=600
JobRequeue=1
EOF
    for i in $(seq 1 "$n"); do
      echo "NodeName=$(node "$i") NodeHostname=$(node "$i") NodeAddr=$(node_addr "$i") CPUs=$cpus State=UNKNOWN"
    done
    echo "PartitionName=main Nodes=$list Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO"
  } > "$conf"
}

start_munge() {
  mkdir -p "$state/munge"
  chmod 0755 "$state/munge"
  dd if=/dev/urandom of="$state/munge/munge.key" bs=1024 count=1 status=none
  chmod 0400 "$state/munge/munge.key"
  munged --key-file="$state/munge/munge.key" --socket="$state/munge/munge.socket" \
    --pid-file="$state/munge/munged.pid" --seed-file="$state/munge/munged.seed" \
    --log-file="$state/munge/munged.log" --force
  wait_until 20 "munged answering" munge -S "$state/munge/munge.socket" -n
}

make_link() {
  ip link show "$bridge" > /dev/null 2>&1 && return
  ip link add "$bridge" type bridge
  ip addr add "$ctl_addr/24" dev "$bridge"
  ip link set "$bridge" up
  # Node to node traffic crosses the bridge; where bridged packets pass the firewall (Docker
  # sets FORWARD to DROP), let the bridge's own through.
  if command -v iptables > /dev/null; then
    iptables -I FORWARD -i "$bridge" -o "$bridge" -j ACCEPT 2> /dev/null || true
  fi
}

drop_link() {
  if command -v iptables > /dev/null; then
    while iptables -D FORWARD -i "$bridge" -o "$bridge" -j ACCEPT 2> /dev/null; do :; done
  fi
  ip link del "$bridge" 2> /dev/null || true
}

make_node() {
  local i=$1 netns veth addr
  netns=$(ns "$i") veth=${name}v$i addr=$(node_addr "$i")
  mkdir -p "$state/$(node "$i")/spool"
  ip netns add "$netns"
  ip link add "$veth" type veth peer name eth0 netns "$netns"
  ip link set "$veth" master "$bridge" up
  ip -n "$netns" addr add "$addr/24" dev eth0
  ip -n "$netns" link set lo up
  ip -n "$netns" link set eth0 up
  ip -n "$netns" route add default via "$ctl_addr"
}

# slurmd of node I in its namespace, under its own host name (a UTS namespace).
start_slurmd() {
  local i=$1
  setsid nsenter --net="/run/netns/$(ns "$i")" -- unshare --uts -- sh -c '
    hostname "$1"
    exec slurmd -D -N "$1" -f "$2"' sh "$(node "$i")" "$conf" \
    > "$state/$(node "$i")/slurmd.out" 2>&1 < /dev/null &
}

node_state() { slurm sinfo -h -n "$(node "$1")" -o %T 2> /dev/null; }
all_idle() {
  local i
  for i in $(nodes); do [ "$(node_state "$i")" = idle ] || return 1; done
}

up() {
  local n=${1:-3} i
  [ "$n" -ge 1 ] || die "up N needs N ≥ 1"
  [ "$(id -u)" -eq 0 ] || die "needs root (network namespaces, Slurm's daemons)"
  for c in slurmctld slurmd sbatch munged; do
    command -v "$c" > /dev/null || die "no $c (apt-get install slurmctld slurmd slurm-client munge)"
  done
  [ ! -e "$state/nodes" ] || die "a cluster made by this script is up ($state); '$0 down' first"
  mkdir -p "$state/ctld"
  : > "$state/nodes"
  write_conf "$n"
  start_munge
  make_link
  setsid slurmctld -D -i -f "$conf" > "$state/ctld/slurmctld.out" 2>&1 < /dev/null &
  wait_until 30 "slurmctld answering (see $state/ctld/slurmctld.log)" slurm scontrol ping
  for i in $(seq 1 "$n"); do
    echo "$i" >> "$state/nodes"
    make_node "$i"
    start_slurmd "$i"
  done
  wait_until 90 "$n nodes idle (see $state/*/slurmd.log)" all_idle
  say "up: $n nodes ($(for i in $(nodes); do printf '%s ' "$(node "$i")=$(node_addr "$i")"; done)); SLURM_CONF=$conf"
}

# Every process in node I's namespace: its slurmd, slurmstepd and the job steps they run.
node_pids() { ip netns pids "$(ns "$1")" 2> /dev/null || true; }

kill_node() {
  local i=$1 pids deadline=$((SECONDS + 30))
  while pids=$(node_pids "$i") && [ -n "$pids" ]; do
    # shellcheck disable=SC2086
    kill -9 $pids 2> /dev/null || true
    [ $SECONDS -lt $deadline ] || die "node $i's processes would not die: $pids"
    sleep 0.2
  done
}

stop_pid_file() {
  local f=$1 pid deadline=$((SECONDS + 20))
  pid=$(cat "$f" 2> /dev/null || true)
  [ -n "$pid" ] || return 0
  kill "$pid" 2> /dev/null || return 0
  while kill -0 "$pid" 2> /dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.2; done
  kill -9 "$pid" 2> /dev/null || true
}

down() {
  local i
  if [ -e "$conf" ]; then
    slurm scancel --full --quiet -p main > /dev/null 2>&1 || true
  fi
  for i in $(nodes); do
    kill_node "$i"
    ip netns del "$(ns "$i")" 2> /dev/null || true
    ip link del "${name}v$i" 2> /dev/null || true
  done
  stop_pid_file "$state/ctld/slurmctld.pid"
  stop_pid_file "$state/munge/munged.pid"
  drop_link
  rm -rf "$state"
  say "down: no daemon, namespace, link or state of $name left"
}

status() {
  slurm sinfo -N -o '%N %T %E'
  slurm squeue -o '%i %j %T %M %R'
  for i in $(nodes); do
    printf '%s: link %s, %s processes\n' "$(node "$i")" \
      "$(ip -br link show "${name}v$i" 2> /dev/null | awk '{print $2}')" "$(node_pids "$i" | wc -w)"
  done
}

cmd=${1:-}
shift || true
case $cmd in
  up) up "$@" ;;
  down) down ;;
  env) echo "export SLURM_CONF=$conf" ;;
  run) slurm "$@" ;;
  kill) kill_node "${1:?node}"; say "node $1 killed (slurmd and everything it ran)" ;;
  start) start_slurmd "${1:?node}"; say "node $1's slurmd started" ;;
  cut) ip link set "${name}v${1:?node}" down; say "node $1 cut off" ;;
  heal) ip link set "${name}v${1:?node}" up; say "node $1 reconnected" ;;
  status) status ;;
  *) sed -n '2,22p' "$0" >&2; exit 2 ;;
esac
