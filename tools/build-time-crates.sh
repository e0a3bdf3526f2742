#!/usr/bin/env bash
# Lists the dependencies that only run at build time (proc macros, build scripts and what only
# they use), from `cargo metadata`: the crates Cargo.toml's dev profile compiles at opt-level 0.
# With --check it exits 1, naming them, when one of them is missing from Cargo.toml or a crate
# at opt-level 0 there is linked at run time (after a dependency update).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
names="$(cargo metadata --format-version 1 | python3 -c '
import json, sys
m = json.load(sys.stdin)
pkg = {p["id"]: p for p in m["packages"]}
nodes = {n["id"]: n for n in m["resolve"]["nodes"]}
ws = set(m["workspace_members"])
proc_macro = lambda i: any("proc-macro" in t["kind"] for t in pkg[i]["targets"])
# What the workspace links at run time: normal dependencies (dev ones of workspace crates),
# never through a proc macro.
run, todo = set(), list(ws)
while todo:
    i = todo.pop()
    if i in run:
        continue
    run.add(i)
    for d in nodes[i]["deps"]:
        kinds = [k["kind"] for k in d["dep_kinds"]]
        if (None in kinds or ("dev" in kinds and i in ws)) and not proc_macro(d["pkg"]):
            todo.append(d["pkg"])
# A profile override names a crate, not a version: a name also linked at run time in another
# version (itertools, for one) stays out.
linked = {pkg[i]["name"] for i in run}
print("\n".join(sorted({pkg[i]["name"] for i in nodes if i not in run} - linked)))
')"
if [[ "${1:-}" == --check ]]; then
  missing="$(while read -r n; do
    grep -q "^${n}\.opt-level = 0$" Cargo.toml || echo "$n"
  done <<< "$names")"
  extra="$(sed -n 's/^\([A-Za-z0-9_-]*\)\.opt-level = 0$/\1/p' Cargo.toml | grep -vxF "$names" || true)"
  if [[ -n "$missing$extra" ]]; then
    [[ -z "$missing" ]] || echo "build-time crates not at opt-level 0 in Cargo.toml:" $missing >&2
    [[ -z "$extra" ]] || echo "at opt-level 0 in Cargo.toml but not (or no longer) a build-time crate of the workspace:" $extra >&2
    exit 1
  fi
  exit 0
fi
echo "$names"
