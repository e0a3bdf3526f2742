#!/usr/bin/env bash
# The main job on the built-in simulator: set-up (idempotent), release build, then the demo.
# Extra arguments go to the demo binary (see `--help`).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash tools/setup.sh
# The first build takes about ten minutes on 2 cores: cargo's progress shows it is moving.
echo "demo: building the stack in release (cargo build --release --workspace --bins)…"
cargo build --release --workspace --bins
exec target/release/flowcorrect-demo "$@"
