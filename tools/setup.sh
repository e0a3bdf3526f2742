#!/usr/bin/env bash
# Installs what FlowCorrect-rs needs beyond the Rust toolchain, into the project where it can:
#   - .venv/ with the Python packages of tools/requirements.txt (ONNX Runtime's shared library,
#     the onnx checker, the ur-rtde reference client);
#   - Debian packages (rt-tests for cyclictest) when apt is available and we are root.
# Idempotent: a second run checks a stamp and returns in well under a second.
# `--system-only` does the Debian part alone (what the build needs), `--python-only` the .venv
# alone (what the tests need at run time), so tools/test.sh can fill .venv while cargo builds.
set -euo pipefail
part="${1:-all}"
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
req="tools/requirements.txt"
stamp=".venv/.setup-stamp"
want="$(sha256sum "$req" | cut -d' ' -f1)"

python="${PYTHON:-python3}"
if ! command -v "$python" >/dev/null 2>&1; then
  echo "setup: python3 not found; install Python 3.9+ (apt-get install python3 python3-venv)" >&2
  exit 1
fi

if [ "$part" != --system-only ] && { [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || [ ! -x .venv/bin/python ]; }; then
  echo "setup: installing the Python packages of $req into .venv…"
  if [ ! -x .venv/bin/python ]; then
    "$python" -m venv .venv || {
      echo "setup: python3 -m venv failed; install python3-venv (apt-get install python3-venv)" >&2
      exit 1
    }
  fi
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$req"
  .venv/bin/python -c "import onnxruntime, onnx, rtde_receive" 
  echo "$want" > "$stamp"
fi

# Debian packages: fontconfig headers and a font for the report pictures (plotters), and
# rt-tests for cyclictest (the jitter benchmark). Only missing ones are installed.
[ "$part" = --python-only ] && exit 0
need=()
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
pkg-config --exists fontconfig 2>/dev/null || need+=(libfontconfig1-dev)
[ -n "$(fc-list 2>/dev/null | head -n 1)" ] || need+=(fonts-dejavu-core)
command -v cyclictest >/dev/null 2>&1 || need+=(rt-tests)
if [ "${#need[@]}" -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing ${need[*]}…"
    if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null 2>&1; then
      apt-get update -qq >/dev/null 2>&1 || true
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >/dev/null 2>&1 \
        || echo "setup: warning: could not install ${need[*]} (apt-get install ${need[*]})" >&2
    fi
  else
    echo "setup: note: missing Debian packages ${need[*]} (apt-get install ${need[*]}); the report pictures need fontconfig, the jitter benchmark cyclictest" >&2
  fi
fi
