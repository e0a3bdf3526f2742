#!/usr/bin/env bash
# Runs every fuzz target for a bounded time (default 60 s each; FUZZ_SECONDS=600 for the
# ten-minute runs) on nightly with cargo-fuzz, starting from the committed corpora, and prints
# each target's executions per second. New inputs that found new paths go to
# target/fuzz-corpus/<target> (not into the committed seeds); a crash leaves its input in
# tests/fuzz/artifacts/<target>/ and makes this script exit non-zero.
#   bash tests/fuzz/run.sh [TARGET ...]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
seconds="${FUZZ_SECONDS:-60}"
if ! cargo +nightly --version >/dev/null 2>&1; then
  echo "fuzz: needs the nightly toolchain (rustup toolchain install nightly)" >&2
  exit 1
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "fuzz: installing cargo-fuzz from crates.io…"
  cargo install cargo-fuzz --locked
fi
targets=("$@")
if [ "${#targets[@]}" -eq 0 ]; then
  mapfile -t targets < <(cd "$here" && cargo +nightly fuzz list --fuzz-dir "$here")
fi
status=0
for t in "${targets[@]}"; do
  work="$root/target/fuzz-corpus/$t"
  mkdir -p "$work"
  log="$root/target/fuzz-$t.log"
  echo "fuzz: $t for $seconds s…"
  if (cd "$here" && cargo +nightly fuzz run --fuzz-dir "$here" "$t" "$work" "$here/corpus/$t" \
        -- -max_total_time="$seconds" -print_final_stats=1) >"$log" 2>&1; then
    runs="$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)"
    echo "fuzz: $t: ${runs:-?} executions in $seconds s ($(( ${runs:-0} / seconds )) per s), no crash"
  else
    echo "fuzz: $t FAILED; see $log and $here/artifacts/$t/" >&2
    tail -30 "$log" >&2
    status=1
  fi
done
exit "$status"
