#!/usr/bin/env bash
# The main job on the built-in simulator: set-up (idempotent), release build, then the demo.
# Extra arguments go to the demo binary (see `--help`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash tools/setup.sh
# The first build takes about ten minutes on 2 cores: cargo's progress shows it is moving.
# Only the stack's packages: the demo, the simulator, rt-loop, inference, the trainer and the
# simulated-clock tools it runs (scene-demos, scene-anchors); no benchmarks.
packages=(-p demo -p ur-sim -p rt-loop -p inference -p trainer -p sim-eval)
echo "demo: building the stack in release (cargo build --release --bins ${packages[*]})…"
cargo build --release --bins "${packages[@]}"
exec target/release/flowcorrect-demo "$@"
