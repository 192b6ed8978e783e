#!/usr/bin/env bash
# A Docker Swarm of N engines on this one host, for tests and for trying deploy/stack.yaml: this
# host's engine is the manager; each other engine is a worker "host" of its own — its own network
# namespace (a veth on a private /24 behind a bridge), host name, data and exec roots, socket and
# cgroup — joined to the Swarm, with the fetchrl image loaded from this host (no registry).
#
#   deploy/swarm/local.sh up N        make it (N ≥ 2 engines: 1 manager + N-1 workers)
#   deploy/swarm/local.sh down        remove every engine, namespace, link and state it made
#   deploy/swarm/local.sh docker I …  run `docker …` against worker I (1..N-1)
#   deploy/swarm/local.sh kill I      node loss: SIGKILL worker I's engine and all it runs
#   deploy/swarm/local.sh cut I | heal I   partition: take worker I's link down / up again
#   deploy/swarm/local.sh status      nodes and links
#
# Settings: FETCHRL_SWARM_NAME (default frlsw: prefix of every name made), FETCHRL_SWARM_SUBNET
# (default 10.231.0: the /24 of the links), FETCHRL_SWARM_POOL (default 10.232.0.0/16: overlay
# networks), FETCHRL_SWARM_STATE (default /tmp/$NAME), FETCHRL_IMAGE (default fetchrl:latest),
# FETCHRL_SWARM_HEARTBEAT (default 5s, Docker's: a worker silent for 3 heartbeats is Down and its
# tasks are rescheduled — longer rides out short partitions, shorter reacts sooner to node loss).
# Needs root, iproute2, nsenter/unshare, dockerd and the main engine not already in a Swarm.
set -euo pipefail
name=${FETCHRL_SWARM_NAME:-frlsw}
subnet=${FETCHRL_SWARM_SUBNET:-10.231.0}
pool=${FETCHRL_SWARM_POOL:-10.232.0.0/16}
state=${FETCHRL_SWARM_STATE:-/tmp/$name}
image=${FETCHRL_IMAGE:-fetchrl:latest}
# How often workers report to the manager; one that misses three is Down and its tasks move.
heartbeat=${FETCHRL_SWARM_HEARTBEAT:-5s}
bridge=${name}br
manager_addr=$subnet.1

say() { echo "swarm: $*" >&2; }
die() { say "error: $*"; exit 1; }
worker_addr() { echo "$subnet.$((10 + $1))"; }
wdir() { echo "$state/w$1"; }
wdocker() { local i=$1; shift; docker -H "unix://$(wdir "$i")/docker.sock" "$@"; }
workers() { cat "$state/workers" 2> /dev/null || true; }
# Every process of worker I: its engine and what the engine runs share one cgroup subtree.
worker_pids() { find "/sys/fs/cgroup/pids/$name-w$1" -name cgroup.procs -exec cat {} + 2> /dev/null || true; }

# wait_until SECONDS WHAT COMMAND...: polls COMMAND until it succeeds.
wait_until() {
  local secs=$1 what=$2 deadline=$((SECONDS + $1))
  shift 2
  until "$@" > /dev/null 2>&1; do
    [ $SECONDS -lt $deadline ] || die "$what: not within ${secs} s"
    sleep 0.5
  done
}

make_link() {
  ip link show "$bridge" > /dev/null 2>&1 && return
  ip link add "$bridge" type bridge
  ip addr add "$manager_addr/24" dev "$bridge"
  ip link set "$bridge" up
}

start_worker() {
  local i=$1 dir ns veth addr driver
  dir=$(wdir "$i") ns=$name-w$i veth=${name}w$i addr=$(worker_addr "$i")
  driver=$(docker info -f '{{.Driver}}')
  mkdir -p "$dir/data" "$dir/exec"
  ip netns add "$ns"
  ip link add "$veth" type veth peer name eth0 netns "$ns"
  ip link set "$veth" master "$bridge" up
  ip -n "$ns" addr add "$addr/24" dev eth0
  ip -n "$ns" link set lo up
  ip -n "$ns" link set eth0 up
  ip -n "$ns" route add default via "$manager_addr"
  # Its own config file: the default one names this host's data-root.
  cat > "$dir/daemon.json" << EOF
{"data-root": "$dir/data", "exec-root": "$dir/exec", "pidfile": "$dir/docker.pid",
 "hosts": ["unix://$dir/docker.sock"], "storage-driver": "$driver", "bridge": "none",
 "iptables": false, "ip6tables": false, "cgroup-parent": "/$name-w$i", "log-driver": "json-file"}
EOF
  for c in /sys/fs/cgroup/*/; do
    [ -f "$c/cgroup.procs" ] && [ ! -L "${c%/}" ] && mkdir -p "$c$name-w$i"
  done
  # nsenter, not `ip netns exec` (that remounts /sys and hides the cgroup mounts dockerd needs);
  # a UTS namespace gives the node its own host name. The engine starts inside its cgroup, so
  # its containerd, shims and containers do too.
  setsid nsenter --net="/run/netns/$ns" -- unshare --uts -- sh -c '
    hostname "$1"
    for c in /sys/fs/cgroup/*/"$1"/cgroup.procs; do echo $$ > "$c" 2> /dev/null || true; done
    exec dockerd --config-file "$2/daemon.json"' sh "$ns" "$dir" > "$dir/dockerd.log" 2>&1 < /dev/null &
  wait_until 60 "worker $i's engine answering (see $dir/dockerd.log)" wdocker "$i" info
}

up() {
  local n=${1:?up N}
  [ "$n" -ge 2 ] || die "a Swarm here needs N ≥ 2 engines (1 manager + workers)"
  [ "$(id -u)" -eq 0 ] || die "needs root (network namespaces, a second Docker Engine)"
  docker info > /dev/null 2>&1 || die "no Docker Engine answers on this host"
  docker image inspect "$image" > /dev/null 2>&1 || die "no image $image here (deploy/build-image.sh)"
  [ ! -e "$state/workers" ] || die "a Swarm made by this script is up ($state); '$0 down' first"
  if [ "$(docker info -f '{{.Swarm.LocalNodeState}}')" != inactive ]; then
    die "this host's engine is already in a Swarm; leave it first (docker swarm leave)"
  fi
  mkdir -p "$state"
  : > "$state/workers"
  make_link
  docker swarm init --advertise-addr "$manager_addr" --listen-addr "$manager_addr:2377" \
    --default-addr-pool "$pool" --default-addr-pool-mask-length 24 \
    --dispatcher-heartbeat "$heartbeat" > /dev/null
  touch "$state/manager"
  local token i
  token=$(docker swarm join-token -q worker)
  docker save "$image" > "$state/image.tar"
  for i in $(seq 1 $((n - 1))); do
    echo "$i" >> "$state/workers"
    start_worker "$i"
    wdocker "$i" load -i "$state/image.tar" > /dev/null
    wdocker "$i" swarm join --token "$token" --advertise-addr "$(worker_addr "$i")" \
      --listen-addr "$(worker_addr "$i"):2377" "$manager_addr:2377" > /dev/null
  done
  rm -f "$state/image.tar"
  wait_until 60 "all $n nodes ready" \
    sh -c "[ \$(docker node ls -f role=worker --format '{{.Status}}' | grep -c Ready) -eq $((n - 1)) ]"
  say "up: $n engines (manager $manager_addr; workers $(for i in $(workers); do printf '%s ' "$name-w$i=$(worker_addr "$i")"; done))"
}

stop_worker() {
  local i=$1 dir pid
  dir=$(wdir "$i")
  wdocker "$i" swarm leave --force > /dev/null 2>&1 || true
  pid=$(cat "$dir/docker.pid" 2> /dev/null || true)
  if [ -n "$pid" ] && kill "$pid" 2> /dev/null; then
    local deadline=$((SECONDS + 30))
    while kill -0 "$pid" 2> /dev/null && [ $SECONDS -lt $deadline ]; do sleep 0.5; done
  fi
  kill_worker "$i"
  # What a killed engine could not unmount: its container layers and network namespaces.
  { grep -o " $dir/[^ ]*" /proc/mounts || true; } | sort -r | while read -r m; do umount -l "$m" 2> /dev/null || true; done
  for c in /sys/fs/cgroup/*/"$name-w$i"; do
    [ -d "$c" ] && find "$c" -depth -type d -exec rmdir {} \; 2> /dev/null || true
  done
  ip netns del "$name-w$i" 2> /dev/null || true
  ip link del "${name}w$i" 2> /dev/null || true
  rm -rf "$dir"
}

kill_worker() {
  local i=$1 pids deadline=$((SECONDS + 30))
  while pids=$(worker_pids "$i") && [ -n "$pids" ]; do
    # shellcheck disable=SC2086
    kill -9 $pids 2> /dev/null || true
    [ $SECONDS -lt $deadline ] || die "worker $i's processes would not die: $pids"
    sleep 0.2
  done
}

down() {
  local i
  for i in $(workers); do stop_worker "$i"; done
  if [ -e "$state/manager" ]; then
    docker swarm leave --force > /dev/null 2>&1 || true
  fi
  ip link del "$bridge" 2> /dev/null || true
  rm -rf "$state"
  say "down: no engine, namespace, link or state of $name left"
}

status() {
  docker node ls
  for i in $(workers); do
    printf '%s: link %s, engine %s\n' "$name-w$i" \
      "$(ip -br link show "${name}w$i" 2> /dev/null | awk '{print $2}')" \
      "$(wdocker "$i" info -f '{{.Swarm.LocalNodeState}}' 2> /dev/null || echo down)"
  done
}

cmd=${1:-}
shift || true
case $cmd in
  up) up "$@" ;;
  down) down ;;
  docker) i=${1:?worker}; shift; wdocker "$i" "$@" ;;
  kill) kill_worker "${1:?worker}"; say "worker $1 killed (engine and everything it ran)" ;;
  cut) ip link set "${name}w${1:?worker}" down; say "worker $1 cut off" ;;
  heal) ip link set "${name}w${1:?worker}" up; say "worker $1 reconnected" ;;
  status) status ;;
  *) sed -n '2,19p' "$0" >&2; exit 2 ;;
esac
