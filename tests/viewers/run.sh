#!/usr/bin/env bash
# What fetchrl writes, read by independent readers: a short distributed Reach run (learner, actor,
# evaluator), its TensorBoard log through TensorBoard's own reader, its policy through PyTorch +
# gymnasium-robotics (examples/load_policy.py) against `fetchrl eval`, and its video through
# Pillow's GIF decoder (an MP4 too when ffmpeg is on PATH).
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
py="$here/.venv-ref/bin/python"
bin="$here/target/release/fetchrl"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
run="$work/reach"

"$bin" train --task reach --algo ddpg --preset baselines --epochs 20 --until-solved --seed 3 --actors 1 \
  --set episodes_per_epoch=20 --set grpc.bind=127.0.0.1:0 --out "$run" --quiet --json > "$work/train.json"
"$py" -c "import json,sys; d=json.load(open(sys.argv[1])); assert d['solved_epoch'], d" "$work/train.json"
"$py" "$here/tests/viewers/check.py" tensorboard "$run"

"$bin" eval --checkpoint "$run" --episodes 100 > "$work/fetchrl.json"
"$py" "$here/examples/load_policy.py" "$run" --episodes 100 --json 2>/dev/null > "$work/torch.json"
"$py" "$here/tests/viewers/check.py" agree "$work/fetchrl.json" "$work/torch.json"
# The policy the evaluator saved when its solve check passed, read the same way.
"$bin" eval --checkpoint "$run" --solved --episodes 100 > "$work/fetchrl-solved.json"
"$py" "$here/examples/load_policy.py" "$run" --solved --episodes 100 --json 2>/dev/null > "$work/torch-solved.json"
"$py" "$here/tests/viewers/check.py" agree "$work/fetchrl-solved.json" "$work/torch-solved.json"

"$bin" eval --checkpoint "$run" --episodes 2 --video "$work/reach.gif" --video-size 96 > /dev/null
"$py" "$here/tests/viewers/check.py" gif "$work/reach.gif" 102 96
if command -v ffmpeg >/dev/null; then
  "$bin" eval --checkpoint "$run" --episodes 1 --video "$work/reach.mp4" --video-size 96 > /dev/null
  [ -s "$work/reach.mp4" ] || { echo "FAIL: no mp4 written"; exit 1; }
  echo "mp4: written ($(stat -c %s "$work/reach.mp4") bytes)"
else
  echo "mp4: skipped (no ffmpeg on PATH)"
fi
echo "viewers: 5 passed, 0 failed"
