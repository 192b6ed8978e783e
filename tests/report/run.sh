#!/usr/bin/env bash
# `fetchrl report` from the committed study runs (results/archive/2026-12-14-to-22-study-cells-mixed), read back by independent
# readers: headless Chromium (Debian's `chromium`) opens index.html, reports how many images
# decoded and how many table cells there are, and takes a screenshot; Python's csv and tomllib
# read the tables and the runs' configs; Pillow decodes every PNG; an XML parser every SVG.
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
cd "$here"
bin=target/release/fetchrl
py=.venv-ref/bin/python
browser=$(command -v chromium || command -v chromium-browser || true)
[ -n "$browser" ] || { echo "report test: FAILED: no chromium (scripts/setup.sh --test installs it)" >&2; exit 1; }
work=$(mktemp -d /tmp/fetchrl-report-test.XXXXXX)
trap 'rm -rf "$work"' EXIT
fail() { echo "report test: FAILED: $*" >&2; exit 1; }

"$bin" report results/archive/2026-12-14-to-22-study-cells-mixed --timings results/archive/2026-12-14-to-22-study-cells-mixed/timings --out "$work/report" > "$work/report.out" || fail "report: $(cat "$work/report.out")"
for f in index.html report.md results.csv times.csv success-fast.png success-fast.svg epoch-time.png epoch-time.svg; do
  [ -s "$work/report/$f" ] || fail "no $f"
done

# Chromium as root needs --no-sandbox; a temporary profile keeps runs apart.
chrome() { "$browser" --headless --no-sandbox --disable-gpu --user-data-dir="$work/profile" "$@" 2> /dev/null; }
chrome --virtual-time-budget=10000 --dump-dom "file://$work/report/index.html" > "$work/dom.html" || fail "chromium --dump-dom"
chrome --window-size=1400,2000 --screenshot="$work/shot.png" "file://$work/report/index.html" > /dev/null || fail "chromium --screenshot"

"$py" - "$work" << 'EOF2'
import csv, glob, os, re, sys, tomllib, xml.etree.ElementTree as ET
from PIL import Image
work = sys.argv[1]
rep = os.path.join(work, "report")
# What the committed runs hold, read independently of fetchrl.
groups = set()
for cfg in glob.glob("results/archive/2026-12-14-to-22-study-cells-mixed/*/config.toml"):
    if os.path.getsize(os.path.join(os.path.dirname(cfg), "metrics.jsonl")) == 0:
        continue
    c = tomllib.load(open(cfg, "rb"))
    # Runs with grasped starts (another start-state distribution), another return horizon or
    # relabelling share (replay_k other than 4), other networks than the preset's own (3 x 256;
    # the paper's SAC 2 x 256) or other update counts or batches than the preset's (fast: 5 of
    # 1024 an episode; paper: 40 of 256) are groups of their own.
    g = c.get("grasped_starts", 0.0)
    n = c.get("replay", {}).get("n_step", 1)
    k = c.get("replay", {}).get("replay_k", 4)
    h = c["agent"]["hidden"]
    own = [256, 256] if (c["preset"], c["agent"]["algo"]) == ("paper", "sac") else [256] * 3
    net = (f"{len(h)} × {h[0]}" if len(set(h)) == 1 else "-".join(map(str, h))) + " networks"
    u, b = c["updates_per_episode"], c["agent"]["batch_size"]
    own_u, own_b = (5, 1024) if c["preset"] == "fast" else (40, 256)
    setup = (c["preset"] + (f", grasped starts {g}" if g > 0 else "")
             + (f", {n}-step returns" if n != 1 else "")
             + (f", {k} relabelled goals per real one" if k != 4 else "")
             + (f", {net}" if h != own else "")
             + (f", {u} updates per episode" if u != own_u else "")
             + (f", batches of {b}" if b != own_b else ""))
    groups.add((setup, c["task"], c["agent"]["algo"]))
body = re.search(r"<body([^>]*)>", open(os.path.join(work, "dom.html")).read()).group(1)
attr = dict(re.findall(r'data-([a-z-]+)="(\d+)"', body))
pngs = sorted(glob.glob(os.path.join(rep, "*.png")))
assert attr, f"the page's load script did not run: {body!r}"
assert int(attr["images"]) == len(pngs), (attr, pngs)
assert attr["images-loaded"] == attr["images"], f"images that did not load: {attr}"
rows = list(csv.reader(open(os.path.join(rep, "results.csv"))))
header, rows = rows[0], rows[1:]
assert {(r[0], r[1], r[2]) for r in rows} == groups, (rows, groups)
assert int(attr["result-cells"]) == len(header) * len(groups), attr
times = list(csv.reader(open(os.path.join(rep, "times.csv"))))
assert len(times) == 1 + 12 and int(attr["time-cells"]) == len(times[0]) * 12, attr
# Every task x algorithm has a quiet timing run (results/archive/2026-12-14-to-22-study-cells-mixed/timings), and the table says so.
timed = {(os.path.basename(os.path.dirname(c)).rsplit("-", 2)[0], tomllib.load(open(c, "rb"))["agent"]["algo"])
         for c in glob.glob("results/archive/2026-12-14-to-22-study-cells-mixed/timings/*/config.toml")}
assert all(t[3].startswith("quiet timing run") for t in times[1:] if (t[0], t[1]) in timed), times
assert len(timed) == 12, timed
# The study's own numbers sit beside ours.
assert "study: success" in header and any(t[6] == "3h 13m 41s" for t in times[1:]), times
for p in pngs + [os.path.join(work, "shot.png")]:
    im = Image.open(p); im.load()
    lo, hi = im.convert("L").getextrema()
    assert im.width >= 400 and hi - lo > 100, f"{p}: {im.size}, blank ({lo}..{hi})"
for s in glob.glob(os.path.join(rep, "*.svg")):
    ET.parse(s)
print(f"report test: {len(groups)} groups; Chromium loaded {attr['images-loaded']}/{attr['images']} images, "
      f"{attr['result-cells']} result cells, {attr['time-cells']} time cells; {len(pngs)} PNG and SVG figures decode")
EOF2

# Bad input: a directory with no runs is refused, naming it.
mkdir -p "$work/empty"
if "$bin" report "$work/empty" --out "$work/r2" 2> "$work/err"; then fail "a directory with no runs was accepted"; fi
grep -q "$work/empty" "$work/err" || fail "the error does not name the directory: $(cat "$work/err")"
echo "report test: passed"
