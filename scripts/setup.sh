#!/usr/bin/env bash
# Sets up a fresh machine for fetchrl: Debian packages (MuJoCo 2.2.2), the Fetch assets, and — with
# --test — the Python reference environment used by the conformance and cross-check tests.
# Idempotent; safe to rerun.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
want_test=0
[ "${1:-}" = "--test" ] && want_test=1

need=()
# libegl1 libegl-mesa0 libgl1-mesa-dri: offscreen rendering (videos) on Mesa's software rasteriser.
for pkg in libmujoco-dev python3-venv iproute2 openssl fonts-dejavu-core libegl1 libegl-mesa0 libgl1-mesa-dri; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
if [ ${#need[@]} -gt 0 ]; then
  sudo_=""; [ "$(id -u)" -ne 0 ] && sudo_=sudo
  echo "setup: installing ${need[*]}"
  $sudo_ apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq "${need[@]}" >/dev/null
fi

"$here/scripts/fetch-assets.sh"

if [ $want_test -eq 1 ]; then
  # chromium: the report test opens index.html headless (tests/report/run.sh); Slurm and munge:
  # the three-node cluster of tests/slurm/run.sh (deploy/slurm/local.sh starts its own daemons).
  test_need=()
  for pkg in chromium slurmctld slurmd slurm-client munge; do
    dpkg -s "$pkg" > /dev/null 2>&1 || test_need+=("$pkg")
  done
  if [ ${#test_need[@]} -gt 0 ]; then
    sudo_=""; [ "$(id -u)" -ne 0 ] && sudo_=sudo
    echo "setup: installing ${test_need[*]} (for the report and Slurm tests)"
    $sudo_ apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_ apt-get install -y -qq "${test_need[@]}" > /dev/null
  fi
  venv="$here/.venv-ref"
  reqs=("$here/tests/conformance/requirements.txt" "$here/tests/crosscheck/requirements.txt"
        "$here/tests/viewers/requirements.txt")
  want=$(cat "${reqs[@]}")
  if [ ! -x "$venv/bin/python" ] || [ "$want" != "$(cat "$venv/.requirements" 2>/dev/null)" ]; then
    # pip installs what the pins add or change; a venv that is missing is made first.
    echo "setup: preparing the Python reference venv in $venv (gymnasium-robotics, mujoco, torch, tensorboard)"
    [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check "${reqs[@]/#/-r}"
    printf '%s' "$want" > "$venv/.requirements"
  fi
  # The offline Kubernetes schema check of deploy/k8s (tests/deploy/manifests.sh).
  dvenv="$here/.venv-deploy"
  dreq="$here/tests/deploy/requirements.txt"
  if [ ! -x "$dvenv/bin/kubernetes-validate" ] || [ "$(cat "$dreq")" != "$(cat "$dvenv/.requirements" 2>/dev/null)" ]; then
    rm -rf "$dvenv"
    python3 -m venv "$dvenv"
    "$dvenv/bin/pip" install --quiet --disable-pip-version-check -r "$dreq"
    cp "$dreq" "$dvenv/.requirements"
  fi
fi
