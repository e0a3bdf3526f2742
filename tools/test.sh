#!/usr/bin/env bash
# The whole test suite: set-up (idempotent; its Python part beside the build), then every
# library's unit tests and every integration-test binary of the workspace (the binaries they
# start are built with them; the binaries themselves hold no tests). Every test binary runs
# even when one fails (--no-fail-fast); the total of passed and failed tests is printed at the
# end, and the exit code is cargo's (non-zero when any test failed).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
# The system packages the build needs first; the Python packages the tests need at run time
# (ONNX Runtime's library, onnx, ur-rtde) are installed while cargo builds.
bash tools/setup.sh --system-only
log="$(mktemp)"
setup_log="$(mktemp)"
trap 'rm -f "$log" "$setup_log"' EXIT
bash tools/setup.sh --python-only > "$setup_log" 2>&1 &
setup_pid=$!
set +e
cargo test --workspace --lib --test '*' --no-run 2>&1 | tee "$log"
build_rc="${PIPESTATUS[0]}"
wait "$setup_pid"
setup_rc=$?
cat "$setup_log"
if [ "$setup_rc" -ne 0 ]; then
  echo "test: set-up failed (exit $setup_rc)" >&2
  exit "$setup_rc"
fi
if [ "$build_rc" -ne 0 ]; then
  exit "$build_rc"
fi
cargo test --workspace --lib --test '*' --no-fail-fast "$@" 2>&1 | tee "$log"
rc="${PIPESTATUS[0]}"
set -e
# Totals over every "test result:" line (one per test binary).
awk '/^test result:/ {
       for (i = 1; i <= NF; i++) {
         if ($(i) ~ /^passed;?$/) passed += $(i - 1)
         if ($(i) ~ /^failed;?$/) failed += $(i - 1)
         if ($(i) ~ /^ignored;?$/) ignored += $(i - 1)
       }
       binaries++
     }
     END { printf "tests: %d passed, %d failed, %d ignored in %d test binaries\n", passed, failed, ignored, binaries }' "$log"
if grep -q '^error: [0-9]* targets* failed' "$log"; then
  grep -A100 '^error: [0-9]* targets* failed' "$log" | sed -n '1,40p'
fi
exit "$rc"
