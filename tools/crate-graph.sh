#!/usr/bin/env bash
# Prints the workspace's crate-dependency picture (Mermaid) from `cargo metadata`: one node per
# workspace crate with the heavy libraries it links directly (ONNX Runtime, candle, iceoryx2),
# one edge per normal dependency between workspace crates. With --write it replaces the block
# between the markers in docs/architecture.md.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
graph="$(cargo metadata --format-version 1 --no-deps | python3 -c '
import json, sys
meta = json.load(sys.stdin)
members = {p["name"]: p for p in meta["packages"]}
heavy = {"ort": "ONNX Runtime", "candle-core": "candle", "iceoryx2": "iceoryx2"}
node = lambda n: n.replace("-", "_")
print("```mermaid")
print("graph TD")
for name in sorted(members):
    libs = [heavy[d["name"]] for d in members[name]["dependencies"]
            if d["name"] in heavy and d["kind"] is None]
    label = name + ("<br/><small>" + ", ".join(libs) + "</small>" if libs else "")
    print("    " + node(name) + "[\"" + label + "\"]")
for name in sorted(members):
    for d in sorted(members[name]["dependencies"], key=lambda d: d["name"]):
        if d["name"] in members and d["kind"] is None:
            print("    " + node(name) + " --> " + node(d["name"]))
print("```")
')"
if [[ "${1:-}" == --write ]]; then
  GRAPH="$graph" python3 - docs/architecture.md <<'PY'
import os, re, sys
path = sys.argv[1]
text = open(path).read()
begin, end = "<!-- crate-graph: begin -->", "<!-- crate-graph: end -->"
block = begin + "\n" + os.environ["GRAPH"] + "\n" + end
if begin not in text:
    sys.exit(f"{path}: no {begin} marker")
text = re.sub(re.escape(begin) + ".*?" + re.escape(end), lambda _: block, text, flags=re.S)
open(path, "w").write(text)
PY
else
  printf '%s\n' "$graph"
fi
