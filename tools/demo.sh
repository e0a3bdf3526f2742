#!/usr/bin/env bash
# The main job on the built-in simulator: set-up (idempotent), release build, then the demo.
# Extra arguments go to the demo binary (see `--help`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# The system packages the build needs first; the Python packages (ONNX Runtime's library)
# are installed while cargo builds.
bash tools/setup.sh --system-only
setup_log="$(mktemp)"
bash tools/setup.sh --python-only > "$setup_log" 2>&1 &
setup_pid=$!
# The first build takes about ten minutes on 2 cores: cargo's progress shows it is moving.
# Only the stack's packages: the demo, the simulator, rt-loop, inference, the trainer and the
# simulated-clock tools it runs (scene-demos, scene-anchors); no benchmarks.
packages=(-p demo -p ur-sim -p rt-loop -p inference -p trainer -p sim-eval)
echo "demo: building the stack in release (cargo build --release --bins ${packages[*]})…"
cargo build --release --bins "${packages[@]}"
if ! wait "$setup_pid"; then
  cat "$setup_log" >&2
  echo "demo: set-up failed" >&2
  exit 1
fi
cat "$setup_log"
rm -f "$setup_log"
exec target/release/flowcorrect-demo "$@"
