#!/usr/bin/env bash
# The PyTorch peer (opt-in; see README.md beside this file): the bundled policy's own weights in
# PyTorch eager mode, checked against ONNX Runtime, timed beside our own binaries in one run.
#
#   bash tools/peers/pytorch/run.sh [peer.py options, e.g. --rounds 5 --chunks 500]
#
# 1. A venv of its own (tools/peers/pytorch/.venv, git-ignored) with torch, safetensors, numpy
#    and onnxruntime from PyPI; a stamp of the requirement files skips this step next time.
# 2. Our release binaries it runs: inference-bench (chunk latency), trainer (FlowCorrect stage 1),
#    eval-correct (the recordings the trainer learns from).
# 3. Recordings of the bundled policy on the simulated clock (once; kept in
#    target/peers/pytorch/data, delete that folder to record them again).
# 4. peer.py: the model, the parity check (fails the run when PyTorch and ONNX Runtime differ by
#    more than 1e-4), the timings and the table.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
cd "$root"
rel_here="tools/peers/pytorch"
venv="$rel_here/.venv"
work="target/peers/pytorch"
python="${PYTHON:-python3}"

# --- 1. the venv -------------------------------------------------------------------------
"$python" -c 'import sys; sys.exit(sys.version_info < (3, 11))' ||
  { echo "peer: needs Python 3.11 or newer (tomllib); set PYTHON" >&2; exit 1; }
ort_pin="$(grep -E '^onnxruntime==' tools/requirements.txt)"
stamp_want="$(cat "$rel_here/requirements.txt" "$rel_here/requirements-torch.txt" <(echo "$ort_pin") | sha256sum | cut -d' ' -f1)"
if [[ "$(cat "$venv/.peer-stamp" 2>/dev/null)" != "$stamp_want" ]]; then
  echo "peer: installing torch (CPU use of PyPI's wheel, about 2.5 GB), safetensors, numpy, $ort_pin into $venv…"
  [[ -x "$venv/bin/python" ]] || "$python" -m venv "$venv"
  "$venv/bin/pip" install --quiet --upgrade pip
  "$venv/bin/pip" install --quiet -r "$rel_here/requirements.txt" "$ort_pin"
  "$venv/bin/pip" install --quiet --no-deps -r "$rel_here/requirements-torch.txt"
  "$venv/bin/python" -c 'import torch, safetensors, onnxruntime, numpy'
  echo "$stamp_want" > "$venv/.peer-stamp"
fi
# Our binaries load the same ONNX Runtime library as the parity check.
ORT_DYLIB_PATH="$(ls "$root/$venv"/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so.1.* | head -n1)"
export ORT_DYLIB_PATH

# --- 2. our release binaries (only these) -------------------------------------------------
echo "peer: cargo build --release -p bench --bin inference-bench"
cargo build --release -p bench --bin inference-bench
echo "peer: cargo build --release -p trainer --bin trainer -p sim-eval --bin eval-correct"
cargo build --release -p trainer --bin trainer -p sim-eval --bin eval-correct

# --- 3. recordings of the bundled policy ------------------------------------------------------
data="$work/data"
if ! ls "$data"/episodes/*.mcap > /dev/null 2>&1; then
  echo "peer: recording 8 corrected rollouts at grid cell 3 and 15 anchors on the simulated clock (eval-correct, about 2 min on 2 cores)…"
  rm -rf "$data"
  mkdir -p "$work"
  target/release/eval-correct --policy policies/pick-place/base --trials 1 --cell 3 \
    --out "$data" > "$work/data.log" 2>&1 ||
    { cat "$work/data.log" >&2; echo "peer: eval-correct failed" >&2; exit 1; }
fi

# --- 4. the peer -------------------------------------------------------------------------------
exec "$venv/bin/python" "$rel_here/peer.py" --policy policies/pick-place/base \
  --episodes "$data/episodes" --work "$work" \
  --inference-bench target/release/inference-bench --trainer target/release/trainer "$@"
