#!/usr/bin/env bash
# `fetchrl report` from the committed study (results/study/), read back by independent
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

# Each cell's config as the preset gives it today, for the reader below to compare with.
for t in reach push slide pick_and_place; do for a in ddpg td3 sac; do for p in fast paper; do
  "$bin" config --task $t --algo $a --preset $p > "$work/preset-$t-$a-$p.toml"
done; done; done
"$bin" report results/study/*/ --out "$work/report" > "$work/report.out" || fail "report: $(cat "$work/report.out")"
for f in index.html report.md results.csv times.csv success-fast.png success-fast.svg stability-fast.png epoch-time.png epoch-time.svg; do
  [ -s "$work/report/$f" ] || fail "no $f"
done

# Chromium as root needs --no-sandbox; a temporary profile keeps runs apart.
chrome() { "$browser" --headless --no-sandbox --disable-gpu --user-data-dir="$work/profile" "$@" 2> /dev/null; }
chrome --virtual-time-budget=10000 --dump-dom "file://$work/report/index.html" > "$work/dom.html" || fail "chromium --dump-dom"
chrome --window-size=1400,2000 --screenshot="$work/shot.png" "file://$work/report/index.html" > /dev/null || fail "chromium --screenshot"

"$py" - "$work" << 'EOF2'
import csv, glob, json, os, re, sys, tomllib, xml.etree.ElementTree as ET
from PIL import Image
work = sys.argv[1]
rep = os.path.join(work, "report")
# What the committed runs hold, read independently of fetchrl: a cell whose config is its
# preset's (but for how it ran: epochs, threads, addresses, the seed) is of the preset's plain
# setup; the study at one commit has no other.
def flat(d, pre=""):
    out = {}
    for k, v in d.items():
        out.update(flat(v, pre + k + ".") if isinstance(v, dict) else {pre + k: v})
    return out
how = ("epochs", "checkpoint_every", "agent.threads", "grpc.", "transport.", "seed")
groups, cells = set(), 0
for cfg in glob.glob("results/study/*/*/config.toml"):
    if os.path.getsize(os.path.join(os.path.dirname(cfg), "metrics.jsonl")) == 0:
        continue
    c = tomllib.load(open(cfg, "rb"))
    t, a, p = c["task"], c["agent"]["algo"], c["preset"]
    own = flat(tomllib.load(open(os.path.join(work, f"preset-{t}-{a}-{p}.toml"), "rb")))
    ran = flat(c)
    # A field the cell's file lacks is newer than the cell's commit (its starts.jsonl names it):
    # nothing to compare (such a field reads as the behaviour before it, e.g. solve.confirm 0).
    differ = [k for k in set(own) | set(ran)
              if not k.startswith(how) and k in ran and own.get(k) != ran.get(k)]
    assert not differ, f"{cfg}: not of its preset: {differ}"
    groups.add((p, t, a))
    cells += 1
assert cells >= 20, cells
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
# No quiet timing runs were given: every time says it is from the runs, on a shared machine.
assert all(t[3].startswith("curve runs") for t in times[1:]), times
# Stability: every tested cell of several seeds has its spread, the max - min of its eval.json.
col = header.index(next(h for h in header if h.startswith("stability")))
for r in rows:
    evals = [json.load(open(e))["success_rate"]
             for e in glob.glob(f"results/study/{r[0]}/{r[1]}-{r[2]}-s*/eval.json")]
    if len(evals) >= 2:
        assert f"spread {max(evals) - min(evals):.2f}" in r[col], (r[col], evals)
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
