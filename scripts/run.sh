#!/usr/bin/env bash
# Sets up this machine and runs the main job. For now: a short demo of the environments (info, a
# replayed scripted episode, and the stepping benchmark). Training replaces it once it lands.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"
scripts/setup.sh
cargo build --release --locked
bin=target/release/fetchrl
$bin env info push
echo '{"task":"push","object_xy":[1.3,0.8],"goal":[1.35,0.7,0.4247],"actions":[[0,-1,0,0],[0,-1,0,0],[0,-1,-0.5,0]]}' \
  | $bin env replay -
$bin env bench --task push --steps 2000 --rounds 1
