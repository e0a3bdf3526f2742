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
# The longest deterministic test (the simulated-clock correction rate, about 75 s of CPU)
# runs at nice 19 beside the others: the real-time tests (the live story, the fault matrix)
# leave part of a core idle, which it takes without slowing them (nice 19 has about 1/70 of a
# nice-0 process's share). Only for a whole-suite run; with a filter everything runs in turn.
lane_log="$(mktemp)"
trap 'rm -f "$log" "$setup_log" "$lane_log"' EXIT
lane_pid=""
skip=()
if [ "$#" -eq 0 ]; then
  lane_bin="$(cargo test --workspace --lib --test '*' --no-run --message-format=json 2>/dev/null |
    python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if (m.get("reason") == "compiler-artifact" and m.get("executable")
            and m["target"]["name"] == "it" and "/tools/sim-eval" in m["manifest_path"]):
        print(m["executable"])
')"
  if [ -n "$lane_bin" ]; then
    (cd tools/sim-eval && exec nice -n 19 "$lane_bin" --exact \
      correction_rate::flowcorrect_fixes_the_hard_cell_and_keeps_the_easy_one_on_fixed_seeds) \
      > "$lane_log" 2>&1 &
    lane_pid=$!
    skip=(-- --skip correction_rate::flowcorrect_fixes_the_hard_cell_and_keeps_the_easy_one_on_fixed_seeds)
  fi
fi
cargo test --workspace --lib --test '*' --no-fail-fast "$@" "${skip[@]}" 2>&1 | tee "$log"
rc="${PIPESTATUS[0]}"
if [ -n "$lane_pid" ]; then
  wait "$lane_pid"
  lane_rc=$?
  echo "--- beside the suite (nice 19): the correction-rate test"
  cat "$lane_log"
  cat "$lane_log" >> "$log"
  if [ "$lane_rc" -ne 0 ] && [ "$rc" -eq 0 ]; then
    rc="$lane_rc"
  fi
fi
set -e
# Totals over every "test result:" line (one per test binary, one more for the test beside).
awk '/^test result:/ {
       for (i = 1; i <= NF; i++) {
         if ($(i) ~ /^passed;?$/) passed += $(i - 1)
         if ($(i) ~ /^failed;?$/) failed += $(i - 1)
         if ($(i) ~ /^ignored;?$/) ignored += $(i - 1)
       }
       binaries++
     }
     END { printf "tests: %d passed, %d failed, %d ignored in %d test runs\n", passed, failed, ignored, binaries }' "$log"
if grep -q '^error: [0-9]* targets* failed' "$log"; then
  grep -A100 '^error: [0-9]* targets* failed' "$log" | sed -n '1,40p'
fi
exit "$rc"
