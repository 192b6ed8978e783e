#!/usr/bin/env bash
# Copies what study cells produced so far (metrics.jsonl, config.toml, eval.json; not checkpoints)
# from a runs directory kept outside the work tree into results/archive/2026-12-14-to-22-study-cells-mixed/<cell>/.
# Usage: results/archive/2026-12-14-to-22-study-cells-mixed/snapshot.sh RUNS_DIR
set -euo pipefail
runs=${1:?runs directory}
dest=$(cd "$(dirname "$0")" && pwd)
for cell in "$runs"/*-s[0-9]*/; do
  name=$(basename "$cell")
  [ -f "$cell/metrics.jsonl" ] || continue
  mkdir -p "$dest/$name"
  cp "$cell/config.toml" "$cell/metrics.jsonl" "$dest/$name/"
  [ -f "$cell/eval.json" ] && cp "$cell/eval.json" "$dest/$name/"
  echo "$name: $(wc -l < "$cell/metrics.jsonl") epochs$( [ -f "$cell/eval.json" ] && echo ", evaluated")"
done
# The sweep's command and cell states. A sweep of some cells only must not replace the grid's
# record: its cells replace those of the same name, the rest are kept, and its command is added to
# "more_commands".
if [ -f "$runs/sweep.json" ]; then
  python3 - "$runs/sweep.json" "$dest/sweep.json" <<'PY'
import json, os, sys
new = json.load(open(sys.argv[1]))
out = sys.argv[2]
if os.path.exists(out):
    old = json.load(open(out))
    names = {c["name"] for c in new["cells"]}
    if names >= {c["name"] for c in old["cells"]}:
        merged = new
    else:
        merged = dict(old)
        merged["cells"] = [c for c in old["cells"] if c["name"] not in names] + new["cells"]
        more = [c for c in old.get("more_commands", []) if c != new["command"]]
        if new["command"] != old["command"]:
            more.append(new["command"])
        merged["more_commands"] = more
else:
    merged = new
json.dump(merged, open(out, "w"), indent=2)
open(out, "a").write("\n")
PY
fi
true
