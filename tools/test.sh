#!/usr/bin/env bash
# The whole test suite: set-up (idempotent), then every library's unit tests and every
# integration-test binary of the workspace (the binaries they start are built with them; the
# binaries themselves hold no tests). Every test binary runs even when one fails (--no-fail-fast); the total of passed and failed tests is
# printed at the end, and the exit code is cargo's (non-zero when any test failed).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
bash tools/setup.sh
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
set +e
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
